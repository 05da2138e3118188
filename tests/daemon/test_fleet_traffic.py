"""The daemon's traffic control sees every rover it knows the position of, with or without a route."""

from __future__ import annotations

import asyncio
import math

import numpy as np

from gcs.daemon.context import Context
from gcs.daemon.traffic import FleetTraffic
from gcs.geo.crs import LocalFrame
from gcs.settings import Settings
from gcs.store import StateStore

ORIGIN = (149.165, -35.363)


def _lonlat(frame: LocalFrame, x: float, y: float) -> tuple[float, float]:
    lon, lat = frame.to_lonlat(x, y)
    return float(lon), float(lat)


def test_a_rover_without_a_route_is_kept_clear_of():
    """Rover 2 stands on the road planning its first route (it has none); rover 1's route runs past
    it 0.5 m off. Rover 1 may drive only up to a hold point clear of rover 2 (3 m between bodies and
    more), and is told why. (A demo rover drove by such a rover 1.4 m off.) Once rover 2 has a route
    away from rover 1's way, rover 1 may drive all of it."""
    frame = LocalFrame.around(*ORIGIN)
    where = {"rover": _lonlat(frame, 0.0, 0.0), "rover2": _lonlat(frame, 50.0, 0.5)}
    traffic = FleetTraffic(Context(Settings(rover_width_m=1.0), StateStore()),
                           [(n, (lambda n=n: where[n])) for n in where], snapshot=lambda: None,
                           replan=lambda name: None)
    route = [_lonlat(frame, x, 0.0) for x in (0.0, 25.0, 50.0, 75.0, 100.0)]
    prefix, why = traffic.allow("rover", where["rover"], route)
    assert why is not None and "rover2" in why
    end = frame.to_xy(*prefix[-1])
    assert math.hypot(end[0] - 50.0, end[1] - 0.5) >= 3.0 + 1.0 and end[0] < 50.0
    # rover 2 gets its route: north, away from rover 1's way
    traffic.allow("rover2", where["rover2"], [where["rover2"], _lonlat(frame, 50.0, 6.0), _lonlat(frame, 50.0, 80.0)])
    where["rover2"] = _lonlat(frame, 50.0, 60.0)
    prefix, why = traffic.allow("rover", where["rover"], route)
    assert why is None and prefix == route


async def test_a_new_conflict_stops_the_rover_at_once_then_asks_for_a_plan():
    """Rover 1 was pushed its whole route; then rover 2 comes to stand on it. The next check stops
    rover 1 where it is (``hold``) before it asks for a new plan (which may take many seconds on a
    big map, while the rover would drive on into rover 2), and says so once, not on every check."""
    frame = LocalFrame.around(*ORIGIN)
    where = {"rover": _lonlat(frame, 0.0, 0.0), "rover2": _lonlat(frame, 50.0, 60.0)}
    calls: list[tuple[str, str]] = []
    ctx = Context(Settings(rover_width_m=1.0), StateStore())
    traffic = FleetTraffic(ctx, [(n, (lambda n=n: where[n])) for n in where], snapshot=lambda: None,
                           replan=lambda name: calls.append(("replan", name)),
                           hold=lambda name, why: calls.append(("hold", name)), check_s=0.05)
    route = [_lonlat(frame, x, 0.0) for x in (0.0, 25.0, 50.0, 75.0, 100.0)]
    assert traffic.allow("rover", where["rover"], route) == (route, None)
    traffic.allow("rover2", where["rover2"], [where["rover2"], _lonlat(frame, 50.0, 100.0)])
    task = asyncio.create_task(traffic.run())
    await asyncio.sleep(0.3)
    assert calls == []  # nobody in anybody's way
    where["rover2"] = _lonlat(frame, 50.0, 0.5)  # it drove onto rover 1's road
    traffic.routes["rover2"] = np.array([[50.0, 0.5], [50.0, 0.6]])
    async with asyncio.timeout(20):  # a check every 0.05 s (each in a worker thread: slower on a loaded machine)
        while len(calls) < 2:
            await asyncio.sleep(0.05)
    await asyncio.sleep(0.3)  # a few more checks: the stop is not asked for again
    ctx.stop.set()
    await asyncio.wait_for(task, 5)
    assert calls[:2] == [("hold", "rover"), ("replan", "rover")]
    assert calls.count(("hold", "rover")) == 1 and traffic.gates["rover"].full is False
