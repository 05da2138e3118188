"""The daemon drives two vehicles over real MAVLink TCP links.

The vehicles are the bridge tests' ArduPilot-faithful peer (``tests/bridge/ap_peer.py``:
MISSION_REQUEST-driven uploads, seq 0 as home, DO_SET_MODE and arming confirmed by
HEARTBEAT) on real sockets; the daemon connects through ``autopilot_bridge`` exactly as
it connects to ArduPilot SITL.
"""

from __future__ import annotations

import asyncio

import httpx

from autopilot_bridge.codec import message
from autopilot_bridge.types import items_equal
from gcs.daemon import Daemon, RoadSnapshot
from gcs.geo.crs import LocalFrame
from gcs.settings import Settings
from tests.bridge.ap_peer import PeerVehicle
from tests.daemon.test_daemon_pipeline import ORIGIN_LONLAT, _grid_snapshot, _lonlat, _prior_roads
import pytest

COPTER_AUTO, ROVER_AUTO = 3, 10


@pytest.mark.slow
async def test_daemon_uploads_and_starts_survey_and_route(tmp_path):
    copter = PeerVehicle(sysid=1, mav_type=2)
    rover = PeerVehicle(sysid=2, mav_type=10)
    copter_port, rover_port = await copter.serve_tcp(), await rover.serve_tcp()
    frame = LocalFrame.around(*ORIGIN_LONLAT)
    _prior_roads(tmp_path / "prior.geojson", frame)
    snap, _ = _grid_snapshot()
    start, goal = _lonlat(snap.georef, 20, 188), _lonlat(snap.georef, 180, 20)
    settings = Settings(out_dir=tmp_path / "out", copter_url=f"tcp:127.0.0.1:{copter_port}",
                        rover_url=f"tcp:127.0.0.1:{rover_port}", prior_roads=tmp_path / "prior.geojson",
                        rover_start_lonlat=start, rover_goal_lonlat=goal, api_port=0,
                        telemetry_interval_s=0.1, replan_min_interval_s=0.0, connect_timeout_s=5.0)
    daemon = Daemon(settings)
    task = asyncio.create_task(daemon.run())
    try:
        await daemon.wait_started()
        state = await daemon.store.wait_for(
            lambda s: all(v in s.vehicles and s.vehicles[v].connected for v in ("copter", "rover"))
            and s.pipeline.survey_status == "flying", timeout=30)
        assert state.vehicles["copter"].kind == "copter" and state.vehicles["rover"].kind == "rover"
        assert (state.vehicles["copter"].sysid, state.vehicles["rover"].sysid) == (1, 2)
        planned = state.missions["survey"].items
        on_copter = copter.mission.items
        assert len(on_copter) == len(planned)
        assert all(items_equal(a, b) for a, b in zip(on_copter[1:], planned[1:]))
        assert copter.armed and copter.custom_mode == COPTER_AUTO
        assert (tmp_path / "out" / "survey.waypoints").is_file() and (tmp_path / "out" / "survey.plan").is_file()

        # CAMERA_FEEDBACK from the copter reaches the imagery stage (geotags matched by img_idx)
        copter._emit([message("CAMERA_FEEDBACK", time_usec=1_700_000_007_000_000, target_system=255, cam_idx=0,
                              img_idx=7, lat=-353630000, lng=1491650000, alt_msl=644.5, alt_rel=60.5, roll=1.5,
                              pitch=-2.0, yaw=91.0, foc_len=4.0, flags=0, completed_captures=7)])
        await daemon.store.wait_for(lambda s: s.pipeline.camera_feedback == 1, timeout=5)
        ev = daemon.stages._feedback_book().match("IMG_00007.jpg")
        assert (ev.img_idx, ev.lat_deg, ev.lon_deg, ev.alt_rel_m, ev.yaw_deg) == (7, -35.363, 149.165, 60.5, 91.0)

        daemon.set_road_snapshot(snap)
        state = await daemon.store.wait_for(lambda s: s.pipeline.route_status == "driving", timeout=20)
        route = state.missions["rover_route"].items
        assert len(rover.mission.items) == len(route) >= 3
        assert all(items_equal(a, b) for a, b in zip(rover.mission.items[1:], route[1:]))
        assert rover.armed and rover.custom_mode == ROVER_AUTO
        # telemetry is published every telemetry_interval_s from the vehicles' HEARTBEATs
        await daemon.store.wait_for(lambda s: s.vehicles["copter"].mode == "AUTO" and s.vehicles["copter"].armed,
                                    timeout=5)
        async with httpx.AsyncClient(base_url=daemon.api_url, timeout=10) as client:
            vehicles = {v["name"]: v for v in (await client.get("/vehicles")).json()}
            assert vehicles["copter"]["mode"] == "AUTO" and vehicles["copter"]["armed"] is True
            assert vehicles["rover"]["link"]["connected"] is True
            wpl = (await client.get("/mission/rover_route.waypoints")).text
            assert wpl.count("\n") == len(route) + 1
            assert (await client.get("/route.geojson")).json()["features"][0]["properties"]["status"] == "exact"

        # the goal cut off on the map while the survey still flies: unreachable, but no flight
        # replan yet (the map is still growing)
        blocked = snap.road.copy()
        blocked[:, 60:140] = False
        daemon.set_road_snapshot(RoadSnapshot(blocked, snap.georef, frames=99, mapped_lonlat=()))
        state = await daemon.store.wait_for(lambda s: s.pipeline.route_status == "unreachable", timeout=20)
        assert state.pipeline.replans == 0
        # once the survey has been flown: a new survey from the rover, mapped area left out
        daemon.store.update_pipeline(survey_status="done")
        daemon.set_road_snapshot(RoadSnapshot(blocked, snap.georef, frames=100, mapped_lonlat=()))
        state = await daemon.store.wait_for(lambda s: s.pipeline.route_status == "unreachable"
                                            and s.pipeline.replans == 1, timeout=20)
        assert "connected" in state.pipeline.route_reason
        await daemon.store.wait_for(lambda s: s.pipeline.survey_status == "flying"
                                    and any("replanning the survey" in n for n in s.notes), timeout=20)
    finally:
        daemon.stop()
        await asyncio.wait_for(task, 15)
        await copter.aclose()
        await rover.aclose()


async def test_unreachable_vehicle_is_reported_and_the_daemon_keeps_serving(tmp_path):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    settings = Settings(out_dir=tmp_path, copter_url=f"tcp:127.0.0.1:{port}", rover_url=None, api_port=0,
                        connect_timeout_s=0.3, retry_delay_s=0.1)
    daemon = Daemon(settings)
    task = asyncio.create_task(daemon.run())
    try:
        await daemon.wait_started()
        state = await daemon.store.wait_for(lambda s: "copter" in s.vehicles, timeout=10)
        copter = state.vehicles["copter"]
        assert copter.connected is False and str(port) in (copter.url or "") and copter.error
        async with httpx.AsyncClient(base_url=daemon.api_url, timeout=5) as client:
            body = (await client.get("/vehicles/copter")).json()
            assert body["link"]["connected"] is False and body["error"]
    finally:
        daemon.stop()
        await asyncio.wait_for(task, 10)
    assert not task.exception()
