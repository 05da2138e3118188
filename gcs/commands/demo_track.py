"""``gcs demo``'s own record of the rover: its positions on its own clock, and the time it took.

:class:`RoverObserver` is a passive second ground station on the rover's SERIAL1 (no HEARTBEAT,
so the rover does not count it as a GCS; it only asks for GLOBAL_POSITION_INT on its own link and
reads two parameters). Each sample is ``(t_s, lon, lat)`` with ``t_s`` the rover's
``time_boot_ms`` (its simulated clock: right at any speed-up, and even when the machine is too
busy for the simulator to keep its speed-up). The daemon's status snapshot, which the demo polls
every 0.2 wall seconds, is too sparse for a track at a high speed-up (4 m apart at 2 m/s and x10:
chords across every curve); at 5 Hz of the rover's clock the samples are 0.4 m apart at 2 m/s.

The time figures (:func:`time_figures`) are pure: time to goal is the rover clock from the mission
start (the daemon's start) to the first sample within the goal radius; the oracle drives the true
shortest passable route (``world.json`` ``rover_route.grid_truth_m``) from that same start at the
rover's cruise speed (:func:`cruise_speed`: WP_SPEED, or CRUISE_SPEED when WP_SPEED is 0, as
ArduPilot Rover), without accelerating, turning or waiting for the map.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from typing import Any

__all__ = ["RoverObserver", "cruise_speed", "first_time_within", "haversine_m", "time_figures"]

logger = logging.getLogger(__name__)

#: GLOBAL_POSITION_INT rate asked of the rover, per second of its own clock.
TRACK_RATE_HZ = 5.0


def haversine_m(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Great-circle distance (m) between two (lon, lat) points."""
    lon1, lat1, lon2, lat2 = map(math.radians, (*a, *b))
    h = math.sin((lat2 - lat1) / 2) ** 2 + math.cos(lat1) * math.cos(lat2) * math.sin((lon2 - lon1) / 2) ** 2
    return 2 * 6371008.8 * math.asin(math.sqrt(h))


def cruise_speed(wp_speed: float | None, cruise_speed_param: float | None) -> float | None:
    """The speed an ArduPilot rover drives a mission at: WP_SPEED, or CRUISE_SPEED when it is 0.

    >>> cruise_speed(0.0, 2.0), cruise_speed(3.0, 2.0), cruise_speed(None, None)
    (2.0, 3.0, None)
    """
    for v in (wp_speed, cruise_speed_param):
        if v is not None and math.isfinite(v) and v > 0:
            return float(v)
    return None


def first_time_within(samples: list[tuple[float, float, float]], goal_lonlat: tuple[float, float],
                      radius_m: float, after_s: float) -> float | None:
    """``t_s`` of the first sample at or after ``after_s`` within ``radius_m`` of the goal."""
    for t, lon, lat in samples:
        if t >= after_s and haversine_m((lon, lat), goal_lonlat) < radius_m:
            return t
    return None


def time_figures(samples: list[tuple[float, float, float]], start_s: float | None, goal_lonlat: tuple[float, float],
                 radius_m: float, cruise_m_s: float | None, shortest_m: float | None) -> dict[str, float | None]:
    """Time to goal (rover clock, s from ``start_s``), the oracle's time and their ratio (None where unknown).

    >>> s = [(10.0, 0.0, 0.0), (60.0, 0.0, 0.0009), (110.0, 0.0, 0.0018)]      # 0.0018 deg ~ 200 m north
    >>> time_figures(s, 10.0, (0.0, 0.0018), 6.0, 2.0, 200.0)
    {'time_to_goal_s': 100.0, 'oracle_time_s': 100.0, 'time_ratio': 1.0}
    """
    reached = first_time_within(samples, goal_lonlat, radius_m, start_s) if start_s is not None else None
    ttg = None if reached is None else reached - start_s
    oracle = shortest_m / cruise_m_s if cruise_m_s and shortest_m and math.isfinite(shortest_m) else None
    ratio = ttg / oracle if ttg is not None and oracle else None
    return {"time_to_goal_s": ttg, "oracle_time_s": oracle, "time_ratio": ratio}


class RoverObserver:
    """Record the rover's GLOBAL_POSITION_INT on a link of our own (``async with``; see the module doc).

    Every failure is logged and leaves the observer empty (``ok`` False): the demo then falls back
    to the daemon's snapshots for the track and reports no time to goal.
    """

    def __init__(self, url: str, *, sysid: int = 2, rate_hz: float = TRACK_RATE_HZ, timeout_s: float = 15.0):
        self.url, self.sysid, self.rate_hz, self.timeout_s = url, sysid, rate_hz, timeout_s
        #: (rover boot time s, lon, lat), in arrival order.
        self.samples: list[tuple[float, float, float]] = []
        #: Beside each sample: when it arrived (``time.monotonic()``, to set vehicles side by side) and the
        #: vehicle's height above home (m; a copter's altitude band).
        self.arrived_s: list[float] = []
        self.alt_rel_m: list[float] = []
        self.cruise_m_s: float | None = None
        #: The rover's clock at its latest GLOBAL_POSITION_INT (with or without a position).
        self.clock_s: float | None = None
        #: Rover time at the mission start (:meth:`mark_start`).
        self.start_s: float | None = None
        self._link: Any = None
        self._task: asyncio.Task | None = None
        self._first = asyncio.Event()
        self._clock_offset_s = 0.0

    @property
    def ok(self) -> bool:
        """The rover's GLOBAL_POSITION_INT arrive (its clock is known)."""
        return self.clock_s is not None

    async def __aenter__(self) -> RoverObserver:
        from autopilot_bridge import BridgeError, connect

        try:
            self._link = await connect(self.url, sysid=254, compid=191, heartbeat_interval_s=None,
                                       connect_timeout_s=self.timeout_s)
            vehicle = await self._link.wait_vehicle(self.sysid, timeout=self.timeout_s)
            self._task = asyncio.create_task(self._record(vehicle))
            await vehicle.set_message_rate("GLOBAL_POSITION_INT", self.rate_hz)
            params = []
            for name in ("WP_SPEED", "CRUISE_SPEED"):
                with contextlib.suppress(BridgeError, TimeoutError):
                    params.append(await vehicle.get_param(name))
                    continue
                params.append(None)
            self.cruise_m_s = cruise_speed(*params)
            await asyncio.wait_for(self._first.wait(), self.timeout_s)
        except (BridgeError, OSError, TimeoutError) as exc:
            logger.warning("rover observer on %s: %s: %s", self.url, type(exc).__name__, exc)
            await self._close()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self._close()

    def mark_start(self) -> None:
        """The mission starts now: the rover's clock at its latest message, or 0 (its boot) before any.

        The rover boots when its first client connects to SERIAL0 (ArduPilot SITL's ``tcp:0:wait``,
        and ``python -m sitl``), which is the daemon at the mission's start."""
        self.start_s = self.clock_s if self.clock_s is not None else 0.0

    @property
    def track_lonlat(self) -> list[tuple[float, float]]:
        return [(lon, lat) for _, lon, lat in self.samples]

    async def _record(self, vehicle: Any) -> None:
        async for msg in vehicle.messages("GLOBAL_POSITION_INT", maxsize=4096):
            t = msg.time_boot_ms / 1000.0 + self._clock_offset_s
            last = self.clock_s
            if last is not None and t <= last:
                if t > last - 1.0:  # a duplicate or late frame
                    continue
                # the rover rebooted: its clock restarts; keep ours going from the last message
                logger.warning("rover clock went back (%.1f -> %.1f s): a reboot?", last, t)
                self._clock_offset_s += last - t + 1e-3
                t = last + 1e-3
            self.clock_s = t
            self._first.set()
            if msg.lat != 0 or msg.lon != 0:  # 0, 0: ArduPilot's "no position yet"
                self.samples.append((t, msg.lon / 1e7, msg.lat / 1e7))
                self.arrived_s.append(time.monotonic())
                self.alt_rel_m.append(getattr(msg, "relative_alt", 0) / 1000.0)

    async def _close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
            self._task = None
        if self._link is not None:
            with contextlib.suppress(Exception):
                await self._link.aclose()
            self._link = None
