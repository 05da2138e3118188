"""What the protocol drivers need of a link: send a message, subscribe to the replies, a clock.

:mod:`~autopilot_bridge.command`, :mod:`~autopilot_bridge.params` and
:mod:`~autopilot_bridge.mission_transfer` run request/reply exchanges on a :class:`Channel`
and never import the link: :class:`autopilot_bridge.link.MavLink` is one (structurally),
and so is any test double with these members. That keeps the bridge's imports one way,
from :mod:`~autopilot_bridge.vehicle` down.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol, Self

from autopilot_bridge.clock import Clock
from autopilot_bridge.codec import Message

__all__ = ["Channel", "Inbox"]


class Inbox(Protocol):
    """A subscription's queue of received messages (:class:`autopilot_bridge.link.Subscription`)."""

    async def get(self, timeout: float | None = None) -> Message | None:
        """Next message, or ``None`` after ``timeout`` seconds (raises LinkClosed once closed)."""
        ...

    def get_nowait(self) -> Message | None:
        """Next queued message, or ``None``."""
        ...

    async def __aenter__(self) -> Self: ...

    async def __aexit__(self, *exc: object) -> None: ...


class Channel(Protocol):
    """Something that sends MAVLink messages and hands out subscriptions to what comes back.

    Attributes
    ----------
    sysid : int
        Our own MAVLink system id (replies addressed elsewhere are not ours).
    clock : Clock
        The time source the exchanges' timers use.
    """

    sysid: int
    clock: Clock

    async def send(self, msg: Message) -> None:
        """Encode and send one message."""
        ...

    def subscribe(self, types: Iterable[str] | str | None = None, *, sysid: int | None = None,
                  maxsize: int = 256) -> Inbox:
        """Subscribe (before sending the request) to messages by type name(s) and source sysid."""
        ...
