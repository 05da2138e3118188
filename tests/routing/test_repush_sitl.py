"""The daemon's push protocol against ``python -m sitl rover`` over real TCP: a route re-pushed while the
rover is mid-curve is driven on the road (the rover's own track, judged against the true centreline).

The re-push was planned from where the rover stood some time before the upload (a large map takes
seconds to plan on, and the rover drives on). Started at item 1 as before, the rover turned back
across the inside of the curve towards where it had been; held and started at the item it can
reach on the road from where it stands, it drives on round the curve.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from gcs.daemon import Daemon
from gcs.daemon.route_plan import plan_rover_route
from gcs.daemon.types import VEHICLE_TYPE_ROVER, route_mission_items
from gcs.settings import Settings
from tests.helpers.sitl_proc import start_sitl
from tests.routing.roadscene import GSD_M, Scene, arc, excursion_m

SPEEDUP = 10


def _scene() -> tuple[Scene, np.ndarray]:
    """A 6 m road bending through 180 degrees round a block (radius 40 m), the rover's start at its
    west end, in a map the GCS holds whole."""
    road = arc(400, 420, 200, 180, 0, n=80)
    return Scene([(road, 6.0)], (480, 800)), road


async def _track(vehicle, scene, out: list, stop: asyncio.Event) -> None:
    while not stop.is_set():
        st = vehicle.state
        if math.isfinite(st.lat_deg):
            out.append(scene.px([(st.lon_deg, st.lat_deg)])[0])
        await asyncio.sleep(0.02)


def _heading_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Compass heading (deg) of the step a -> b in image pixels (y down = south)."""
    return math.degrees(math.atan2(b[0] - a[0], -(b[1] - a[1]))) % 360


@pytest.mark.slow
@pytest.mark.timeout(150)
async def test_a_route_repushed_mid_curve_keeps_the_sitl_rover_on_the_road(tmp_path):
    scene, road = _scene()
    start = scene.lonlat(road[0])
    home = f"{start[1]:.7f},{start[0]:.7f},584,{_heading_deg(road[0], road[1]):.0f}"
    settings = Settings(out_dir=tmp_path, copter_url=None, rover_url=None, route_planner="astar",
                        arm_timeout_s=60.0)
    with start_sitl("rover", speedup=SPEEDUP, extra=["--home", home]) as sim:
        d = Daemon(settings, serve_api=False)
        d.run_journal.open()  # the mission journal the uploads go through (as in Daemon.run)
        agent = d.agents["rover"]
        agent.url = sim.url
        link_task = asyncio.create_task(agent.run())
        try:
            await asyncio.wait_for(agent.ready.wait(), 30)
            rover = agent.vehicle
            await rover.set_param("WP_SPEED", 2.0)
            await rover.request_telemetry(10.0)
            for _ in range(200):
                if math.isfinite(rover.state.lat_deg):
                    break
                await asyncio.sleep(0.05)
            d.router.snapshot = scene.snapshot()
            samples: list = []
            stop = asyncio.Event()
            tracker = asyncio.create_task(_track(rover, scene, samples, stop))

            async def push(goal_xy, planning_s: float = 0.0) -> None:
                here = (rover.state.lon_deg, rover.state.lat_deg)
                plan = plan_rover_route(d.router.snapshot, here, scene.lonlat(goal_xy), settings)
                assert plan.ok and plan.refused is None, plan
                items = route_mission_items(plan.waypoints_lonlat, home_lonlat=here, home_alt_msl_m=584.0)
                await asyncio.sleep(planning_s)  # the time a large map takes to plan on: the rover drives on
                await d.router.push_route(items, plan)

            await push(road[-1])  # along the whole curve
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 60
            while loop.time() < deadline:  # until it is a third of the way round, mid-curve
                if samples and math.degrees(math.atan2(420 - samples[-1][1], samples[-1][0] - 400)) < 120:
                    break
                await asyncio.sleep(0.05)
            else:
                pytest.fail("the rover never got round the first third of the curve")
            # re-pushed mid-curve, planned from where the rover was 3 s (30 s of its time) before the upload
            await push(road[-8], planning_s=3.0)  # (a goal a little short of the end: another route)
            notes = list(d.store.snapshot.notes)
            while loop.time() < deadline + 60:
                st = rover.state
                if math.dist(scene.px([(st.lon_deg, st.lat_deg)])[0], road[-8]) * GSD_M < 3.0:
                    break
                await asyncio.sleep(0.1)
            else:
                pytest.fail(f"the rover did not reach the end of the curve: {notes[-6:]}")
            stop.set()
            await tracker
        finally:
            link_task.cancel()
            await asyncio.gather(link_task, return_exceptions=True)
    track = np.asarray(samples)
    assert len(track) > 50
    # the rover's body (1 m wide) on the 6 m road, with 0.5 m for its own tracking error
    assert excursion_m(scene, scene.lines, track) <= 0.5
    assert sum("rover route uploaded" in n for n in notes) == 2
