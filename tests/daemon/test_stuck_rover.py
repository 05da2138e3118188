"""A rover that drives into something the map does not show (a real ``python -m sitl rover`` in a world
with buildings, real MAVLink over TCP): the daemon sees it stand in AUTO short of its item, backs it
out along its own track with DO_SET_REVERSE, closes the place it touched on its map and routes again.

The road map given to the daemon draws a straight road right through a building of the world (as a
map built from pictures might, where a roof looks like tarmac): the first route goes into the wall.
"""

from __future__ import annotations

import asyncio
import json
import math

import numpy as np
import pytest

from gcs.daemon import Daemon, RoadSnapshot
from gcs.geo.crs import LocalFrame
from gcs.geo.georef import GeoReference
from gcs.routing.push import distance_m
from gcs.settings import Settings
from sitl.world import generate_world
from tests.helpers.sitl_proc import start_sitl
from tests.sitl.rover_world_helpers import building_approach


def _road_through(start_ll, heading_deg: float, length_m: float, back_m: float, width_m: float) -> RoadSnapshot:
    """A straight road (0.25 m/px) from ``back_m`` behind ``start_ll`` (lon, lat) to ``length_m`` ahead."""
    frame = LocalFrame.around(*start_ll)
    e0, n0 = (float(v) for v in frame.to_xy(*start_ll))
    gsd, half = 0.25, 60.0
    size = int(2 * half / gsd)
    g = GeoReference.from_origin(epsg=frame.epsg, east_m=e0 - half, north_m=n0 + half, gsd_m=gsd,
                                 width=size, height=size)
    cols, rows = np.meshgrid(np.arange(size), np.arange(size))
    e, n = cols * gsd - half, half - rows * gsd  # metres from the start
    h = math.radians(heading_deg)
    along, across = n * math.cos(h) + e * math.sin(h), -n * math.sin(h) + e * math.cos(h)
    road = (along > -back_m) & (along < length_m) & (np.abs(across) < width_m / 2)
    return RoadSnapshot(road, g, frames=5)


@pytest.mark.slow
@pytest.mark.parametrize("crash_check", [0, 1], ids=["seen-by-the-gcs", "rover-crash-check-holds"])
async def test_rover_stuck_at_a_wall_the_map_missed_backs_out_and_is_not_sent_into_it_again(tmp_path, crash_check):
    """FS_CRASH_CHECK 0 (ArduPilot's default): the daemon sees it stand in AUTO; 1: the rover's own crash
    check says "Crash: Going to HOLD" and holds, and the daemon starts from that text."""
    town = tmp_path / "town"
    generate_world(town, seed=5, size_m=(200.0, 150.0), gsd_m=0.25, blockages=1)
    ap = building_approach(town)
    start_ll = (ap.start[1], ap.start[0])
    wall_ll = (ap.edge[1], ap.edge[0])
    h = math.radians(ap.heading_deg)
    ahead = 30.0  # the goal: on the far side of the building, on the "road" through it
    snap = _road_through(start_ll, ap.heading_deg, ahead + 5.0, 12.0, 3.0)
    frame = LocalFrame.around(*start_ll)
    e0, n0 = (float(v) for v in frame.to_xy(*start_ll))
    goal = tuple(float(v) for v in frame.to_lonlat(e0 + ahead * math.sin(h), n0 + ahead * math.cos(h)))
    home = f"{ap.start[0]:.7f},{ap.start[1]:.7f},584,{ap.heading_deg}"
    parm = tmp_path / "rover.parm"
    parm.write_text(f"FS_CRASH_CHECK {crash_check}\n")
    with start_sitl("rover", speedup=5.0, extra=["--gps-warmup", "0", f"--home={home}", "--sysid", "2",
                                                 "--world", str(town), "--defaults", str(parm)]) as rov:
        # with the crash check on, the daemon's own watch is slower than it (2 s of the rover's clock)
        settings = Settings(out_dir=tmp_path / "out", copter_url=None, rover_url=rov.url, rover_goal_lonlat=goal,
                            rover_start_lonlat=start_ll, api_port=0, telemetry_interval_s=0.1,
                            replan_min_interval_s=0.0, rover_stuck_s=30.0 if crash_check else 1.5)
        daemon = Daemon(settings)
        task = asyncio.create_task(daemon.run())
        track = []
        try:
            await daemon.wait_started()
            await daemon.store.wait_for(lambda s: "rover" in s.vehicles and s.vehicles["rover"].connected, timeout=30)
            daemon.set_road_snapshot(snap)
            await daemon.store.wait_for(lambda s: s.pipeline.route_status == "driving", timeout=60)

            def seen(s):
                r = s.vehicles["rover"]
                if r.lat_deg is not None:
                    track.append((r.lon_deg, r.lat_deg))
                return any("backed" in n for n in s.notes)

            await daemon.store.wait_for(seen, timeout=90)
            state = await daemon.store.wait_for(
                lambda s: s.pipeline.route_status not in ("backing", "planning", "driving", "uploaded")
                or any("route uploaded" in n for n in s.notes[-3:]), timeout=30)
            await asyncio.sleep(3.0)
            state = daemon.store.snapshot
            rover = daemon.agents["rover"].vehicle.state
        finally:
            daemon.stop()
            await asyncio.wait_for(task, 15)
    notes = list(state.notes)
    stuck = [n for n in notes if "stuck at" in n]
    assert stuck and "backing 4 m along its track" in stuck[0], notes[-8:]
    if crash_check:
        assert "'Crash: Going to HOLD'" in stuck[0]
    else:
        assert "armed in AUTO, not moving for 1.5 s" in stuck[0]
    # it was stopped by the wall: the closest it came is its footprint's radius from the wall
    closest = min(distance_m((lon, lat), wall_ll) for lon, lat in track)
    assert closest < 1.5
    # it backed out: it stands clear of the wall, facing it still (it reversed, it did not turn)
    here = (rover.lon_deg, rover.lat_deg)
    assert distance_m(here, wall_ll) > 3.0
    assert abs((rover.heading_deg - ap.heading_deg + 180.0) % 360.0 - 180.0) < 25.0
    # the place it touched is closed on its map: no route into the wall is pushed again
    router = daemon.router
    assert len(router.closed) == 1 and distance_m(router.closed[0][0], wall_ll) < 1.5
    blocked = router.planning_snapshot()
    c, r = (int(round(float(v))) for v in blocked.georef.lonlat_to_pixel(*router.closed[0][0]))
    assert snap.road[r, c] and not blocked.road[r, c]
    assert state.pipeline.route_status != "driving" or all(
        distance_m((it.y, it.x), goal) > 1.0 for it in state.missions["rover_route"].items[1:] if it.command == 16)
    assert not [n for n in notes if "stuck at" in n][1:]  # not stuck a second time
