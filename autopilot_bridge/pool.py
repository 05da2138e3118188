"""LinkPool: one shared, started link per connection string, for several users (one per vehicle).

One link may carry several vehicles (a radio, or a MAVLink router in front of several
autopilots with distinct ``SYSID_THISMAV``); the link tells them apart by system id
(:attr:`MavLink.vehicles`, :meth:`MavLink.wait_vehicle`, ``subscribe(sysid=...)``). Several
users of such a link (one agent per vehicle) cannot each open it: a ``udpin:`` port binds once,
and a serial port opens once. They share it through a pool::

    pool = LinkPool()
    async with pool.acquire("udpin:0.0.0.0:14550", sysid=255) as link:
        rover = await link.wait_vehicle(2, timeout=15)
        ...

* One link per key (the normalised connection string and the signing key), opened by the first
  user (concurrent first users wait for that one opening), reference counted, and closed when the
  last user leaves.
* If the shared link dies (its transport closed; :attr:`MavLink.closed`), every user sees it
  closed (``LinkClosed`` from sends and subscriptions) and the next :meth:`LinkPool.acquire`
  opens a new one; the users of the dead one release it as usual.
* Every user of a key must ask for the same link: other connect arguments raise
  :class:`LinkPoolConflict` naming the differing ones (``connect_timeout_s`` excepted, which
  is only how long the opening user retries).
* Per-vehicle state (readiness, mission, telemetry) lives on the per-sysid vehicle objects of
  the link, so users of different vehicles never touch each other's state. Do not
  ``aclose()`` a pooled link yourself: that closes it for every user.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import inspect
import logging
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

from autopilot_bridge.errors import BridgeError
from autopilot_bridge.link import MavLink
from autopilot_bridge.url import parse_url
from autopilot_bridge.vehicle import connect

__all__ = ["LinkPool", "LinkPoolConflict", "pool_key"]

logger = logging.getLogger(__name__)

#: Connect arguments that do not make a different link (only how long the opening user retries).
_OPENING_ONLY = frozenset({"connect_timeout_s"})

Opener = Callable[..., Awaitable[MavLink[Any]]]


class LinkPoolConflict(BridgeError, ValueError):
    """A link is already pooled under this key with other connect arguments."""


def pool_key(url: str, signing_key: bytes | None = None) -> tuple[str, bytes | None]:
    """The pool key of a connection string: its normalised form and the signing key.

    >>> pool_key("udp:0.0.0.0:14550")
    ('udpin:0.0.0.0:14550', None)
    >>> pool_key("tcp://127.0.0.1:5760") == pool_key("tcp:127.0.0.1:5760")
    True

    Raises
    ------
    ValueError
        Malformed connection string (see :func:`autopilot_bridge.url.parse_url`).
    """
    return str(parse_url(url)), signing_key


@dataclasses.dataclass(eq=False)
class _Entry:
    link: MavLink[Any]
    kwargs: dict[str, Any]
    users: int = 0


def _with_defaults(opener: Opener, kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` with the opener's keyword defaults filled in (``sysid=255`` given or not is one link)."""
    try:
        params = inspect.signature(opener).parameters.values()
    except (TypeError, ValueError):
        return dict(kwargs)
    full = {p.name: p.default for p in params
            if p.kind is p.KEYWORD_ONLY and p.default is not p.empty}
    return full | kwargs


def _conflicts(have: dict[str, Any], want: dict[str, Any]) -> list[str]:
    names = (set(have) | set(want)) - _OPENING_ONLY - {"signing_key"}
    return sorted(n for n in names if have.get(n) != want.get(n))


class LinkPool:
    """Shared, reference-counted links, one per (connection string, signing key).

    Parameters
    ----------
    opener : callable
        ``await opener(url, **connect_kwargs)`` opens and starts a link; default
        :func:`autopilot_bridge.connect` (vehicles are :class:`~autopilot_bridge.Vehicle`).
        :func:`autopilot_bridge.link.open_link` with a ``vehicle_factory`` works too.

    Examples
    --------
    >>> async def two_agents(pool):                                          # doctest: +SKIP
    ...     async with pool.acquire("tcp:127.0.0.1:5800") as a, \\
    ...                pool.acquire("tcp:127.0.0.1:5800") as b:
    ...         assert a is b
    ...         copter, rover = await a.wait_vehicle(1), await b.wait_vehicle(2)
    """

    def __init__(self, opener: Opener = connect):
        self._opener = opener
        self._entries: dict[tuple[str, bytes | None], _Entry] = {}
        self._locks: dict[tuple[str, bytes | None], asyncio.Lock] = {}
        #: Links opened so far (a dead link's replacement counts again).
        self.opened = 0

    def users(self, url: str, signing_key: bytes | None = None) -> int:
        """How many users hold the live link of ``url`` (0: none pooled)."""
        entry = self._entries.get(pool_key(url, signing_key))
        return 0 if entry is None or entry.link.closed else entry.users

    def _lock(self, key: tuple[str, bytes | None]) -> asyncio.Lock:
        lock = self._locks.get(key)
        if lock is None:
            lock = self._locks[key] = asyncio.Lock()
        return lock

    async def _enter(self, key: tuple[str, bytes | None], url: str,
                     kwargs: dict[str, Any]) -> _Entry:
        async with self._lock(key):
            entry = self._entries.get(key)
            if entry is not None and entry.link.closed:
                logger.info("link pool: %s died; opening a new one", key[0])
                del self._entries[key]                      # its users still hold (and release) it
                entry = None
            if entry is None:
                link = await self._opener(url, **kwargs)
                self.opened += 1
                entry = self._entries[key] = _Entry(link, dict(kwargs))
            elif bad := _conflicts(entry.kwargs, kwargs):
                shown = ", ".join(f"{n}={entry.kwargs.get(n)!r} (asked {kwargs.get(n)!r})" for n in bad)
                raise LinkPoolConflict(f"link pool: {key[0]} is already open with other "
                                       f"connect arguments: {shown}")
            entry.users += 1
            return entry

    async def _leave(self, key: tuple[str, bytes | None], entry: _Entry) -> None:
        async with self._lock(key):
            entry.users -= 1
            if entry.users > 0:
                return
            if self._entries.get(key) is entry:
                del self._entries[key]
            await entry.link.aclose()

    @contextlib.asynccontextmanager
    async def acquire(self, url: str, **connect_kwargs: Any) -> AsyncIterator[MavLink[Any]]:
        """Use the shared link of ``url`` for the ``async with`` block.

        Parameters
        ----------
        url : str
            Connection string (``tcp:``, ``udpin:``/``udp:``, ``udpout:``, ``serial:``);
            ``udp:`` and ``udpin:`` (and ``tcp://`` and ``tcp:``) name the same link.
        **connect_kwargs
            The opener's keyword arguments (:func:`autopilot_bridge.connect`: ``sysid``,
            ``compid``, ``heartbeat_interval_s``, ``connect_timeout_s``, ``signing_key``, ...).

        Yields
        ------
        MavLink
            Started and shared; closed when the last user's block ends.

        Raises
        ------
        LinkPoolConflict
            The link is already pooled with other connect arguments.
        LinkError, ValueError
            The opener's errors (cannot connect, malformed string); nothing is pooled then.
        """
        key = pool_key(url, connect_kwargs.get("signing_key"))
        entry = await self._enter(key, url, _with_defaults(self._opener, connect_kwargs))
        try:
            yield entry.link
        finally:
            await asyncio.shield(self._leave(key, entry))
