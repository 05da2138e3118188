"""A rover parked at its goal on another rover's only way makes way for it: two real ``python -m sitl
rover`` processes and the daemon over TCP, on a street grid with its prior network.

Rover 1's goal is the grid's middle junction, which rover 2 must drive through to its own goal. Rover
1 gets there first and stands there; no street is wide enough to pass it 3 m off, so without making
way rover 2 would wait for good (a fleet demo world did). It drives into a side street, waits until
rover 2 has gone by, and drives back to its goal.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math

import numpy as np
import pytest

from gcs.daemon import Daemon
from gcs.geo.crs import LocalFrame
from gcs.routing.network import RoadGraph
from gcs.settings import Settings
from tests.daemon.test_daemon_pipeline import _grid_snapshot, _lonlat
from tests.helpers.sitl_proc import start_sitl


def _grid_network_snapshot():
    snap, frame = _grid_snapshot()
    lines = [np.array([[c, 10.0], [c, 190.0]]) for c in (20.0, 100.0, 180.0)]
    lines += [np.array([[10.0, r], [190.0, r]]) for r in (20.0, 100.0, 180.0)]
    return dataclasses.replace(snap, network=RoadGraph.build(lines)), frame


def _home(lonlat, heading_deg):
    return f"{lonlat[1]:.7f},{lonlat[0]:.7f},584,{heading_deg}"


@pytest.mark.slow
async def test_a_rover_parked_at_its_goal_on_the_others_way_makes_way_and_drives_back(tmp_path):
    snap, _ = _grid_network_snapshot()
    g = snap.georef
    start1, goal1 = _lonlat(g, 40, 100), _lonlat(g, 100, 100)  # east to the middle junction (60 m)
    start2, goal2 = _lonlat(g, 100, 20), _lonlat(g, 100, 180)  # south through it (160 m)
    common = ["--gps-warmup", "0"]
    with start_sitl("rover", speedup=5.0, extra=[*common, f"--home={_home(start1, 90)}", "--sysid", "2"]) as r1, \
            start_sitl("rover", speedup=5.0, extra=[*common, f"--home={_home(start2, 180)}", "--sysid", "3"]) as r2:
        settings = Settings(out_dir=tmp_path / "out", copter_url=None, api_port=0, telemetry_interval_s=0.1,
                            replan_min_interval_s=0.0, connect_timeout_s=20.0, rover_width_m=1.0,
                            rovers=[{"link": r1.url, "sysid": 2, "goal": list(goal1), "start": list(start1)},
                                    {"link": r2.url, "sysid": 3, "goal": list(goal2), "start": list(start2)}])
        daemon = Daemon(settings)
        task = asyncio.create_task(daemon.run())
        track: dict[str, list[tuple[float, float]]] = {"rover": [], "rover2": []}

        def record(s):  # both positions as the daemon has them at one moment
            vs = [s.vehicles.get(name) for name in track]
            if all(v is not None and v.lat_deg is not None for v in vs):
                for name, v in zip(track, vs):
                    track[name].append((v.lon_deg, v.lat_deg))

        try:
            await daemon.wait_started()
            await daemon.store.wait_for(lambda s: all(n in s.vehicles and s.vehicles[n].connected
                                                      for n in ("rover", "rover2")), timeout=30)
            daemon.set_road_snapshot(snap)
            frame = LocalFrame.around(*goal1)

            def dist(a, b):
                (xa, ya), (xb, yb) = frame.to_xy(*a), frame.to_xy(*b)
                return math.hypot(xa - xb, ya - yb)

            def done(s):
                record(s)
                v1, v2 = s.vehicles["rover"], s.vehicles["rover2"]
                if v1.lat_deg is None or v2.lat_deg is None:
                    return False
                made_way = any("rover makes way for rover2" in n for n in s.notes)
                return made_way and dist((v1.lon_deg, v1.lat_deg), goal1) < 2.5 \
                    and dist((v2.lon_deg, v2.lat_deg), goal2) < 2.5

            try:
                state = await daemon.store.wait_for(done, timeout=150)
            except TimeoutError:
                s = daemon.store.snapshot
                pytest.fail(f"not both at their goals: {[(n, t.status, t.reason) for n, t in s.tasks.items()]}; "
                            f"at {[dist((v.lon_deg, v.lat_deg), goal) for v, goal in ((s.vehicles['rover'], goal1), (s.vehicles['rover2'], goal2))]} m "
                            f"from their goals; notes {s.notes[-12:]}")
        finally:
            daemon.stop()
            await asyncio.wait_for(task, 15)
    notes = list(state.notes)
    assert any("rover makes way for rover2" in n for n in notes), notes[-10:]
    # rover 1 did leave its goal (into a side street, off rover 2's way) and came back to it
    t1 = np.array([frame.to_xy(*p) for p in track["rover"]])
    gx, gy = frame.to_xy(*goal1)
    assert np.hypot(t1[:, 0] - gx, t1[:, 1] - gy).max() > 6.0
    # never within 3 m of each other's bodies (1 m wide: 4 m centre to centre), as the daemon saw them
    t2 = np.array([frame.to_xy(*p) for p in track["rover2"]])
    assert np.hypot(*(t1 - t2).T).min() >= 4.0
