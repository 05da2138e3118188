"""What every part of the daemon shares: the settings, the store, the stop signal and two helpers.

A :class:`Context` is made once by the composition root (:class:`gcs.daemon.core.Daemon`) and
handed to each part; a test makes its own to run one part alone.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any

from gcs.settings import Settings
from gcs.store import StateStore

__all__ = ["Context"]


class Context:
    """The settings, the store, the stop event and counters shared by the daemon's parts.

    Attributes
    ----------
    settings : Settings
    store : StateStore
    stop : asyncio.Event
        Set when the daemon is to finish; every task ends soon after.
    fault_counts : dict
        Counters for the bench: missions restored on a vehicle, missions verified, reboots seen,
        frames restored.
    """

    def __init__(self, settings: Settings, store: StateStore | None = None):
        self.settings = settings
        self.store = store or StateStore()
        self.stop = asyncio.Event()
        #: The vehicle links, one per connection string, shared by the vehicles on it (a radio or
        #: mavlink-router carrying several system ids).
        from autopilot_bridge import LinkPool

        self.link_pool = LinkPool()
        self.fault_counts: dict[str, Any] = {"missions_restored": 0, "missions_verified": 0, "reboots": 0,
                                             "frames_restored": 0}

    @property
    def stopping(self) -> bool:
        return self.stop.is_set()

    def error(self, message: str) -> None:
        """Publish a failure (``pipeline.last_error`` and the notes); never raises."""
        with contextlib.suppress(Exception):
            self.store.update_pipeline(last_error=message)
            self.store.note(message)

    async def sleep(self, seconds: float) -> bool:
        """Sleep unless stopping; True if stop was requested."""
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self.stop.wait(), seconds)
        return self.stop.is_set()
