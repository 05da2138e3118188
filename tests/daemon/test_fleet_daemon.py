"""The daemon with a fleet: two rovers on ONE link (a real ``python -m sitl router`` subprocess in front of
two ArduPilot-faithful peers with their own system ids), each routed to its own goal on the shared map.

The peers are the bridge tests' (``tests/bridge/ap_peer.py``: MISSION_REQUEST-driven uploads, DO_SET_MODE
and arming confirmed by HEARTBEAT) on real TCP sockets; the router forwards real MAVLink bytes by
mavlink-router's rules, so each vehicle sees only the transfers meant for it.
"""

from __future__ import annotations

import asyncio

import httpx
import pytest

from autopilot_bridge.types import items_equal
from gcs.daemon import Daemon
from gcs.settings import Settings
from tests.bridge.ap_peer import PeerVehicle
from tests.daemon.test_daemon_pipeline import _grid_snapshot, _lonlat
from tests.helpers.router_proc import start_router

ROVER_AUTO = 10


def _nav(items):
    return [(round(it.x, 6), round(it.y, 6)) for it in items[1:] if it.command == 16]


@pytest.mark.slow
async def test_two_rovers_on_one_link_each_get_their_own_route_to_their_own_goal(tmp_path):
    rover1, rover2 = PeerVehicle(sysid=2, mav_type=10), PeerVehicle(sysid=3, mav_type=10)
    p1, p2 = await rover1.serve_tcp(), await rover2.serve_tcp()
    snap, _ = _grid_snapshot()
    g = snap.georef
    # rover 1 up the west avenue, rover 2 up the east one: 160 m apart, their ways never meet
    start1, goal1 = _lonlat(g, 20, 188), _lonlat(g, 20, 20)
    start2, goal2 = _lonlat(g, 180, 188), _lonlat(g, 180, 20)
    # the peers serve in this loop: the router's start (it connects to them) waits in a thread
    cm = start_router("--listen", "tcp:127.0.0.1:0", "--to", f"tcp:127.0.0.1:{p1}", "--to", f"tcp:127.0.0.1:{p2}")
    router = await asyncio.to_thread(cm.__enter__)
    try:
        link = router.listening[0]
        settings = Settings(out_dir=tmp_path / "out", copter_url=None, api_port=0, telemetry_interval_s=0.1,
                            replan_min_interval_s=0.0, connect_timeout_s=10.0,
                            rovers=[{"link": link, "sysid": 2, "goal": list(goal1), "start": list(start1)},
                                    {"link": link, "sysid": 3, "goal": list(goal2), "start": list(start2)}])
        daemon = Daemon(settings)
        task = asyncio.create_task(daemon.run())
        try:
            await daemon.wait_started()
            await daemon.store.wait_for(lambda s: all(n in s.vehicles and s.vehicles[n].connected
                                                      for n in ("rover", "rover2")), timeout=30)
            assert daemon.ctx.link_pool.users(link) == 2  # one link for both
            daemon.set_road_snapshot(snap)
            state = await daemon.store.wait_for(
                lambda s: all(n in s.tasks and s.tasks[n].status == "driving" for n in ("rover", "rover2")),
                timeout=30)
            r1, r2 = state.missions["rover_route"].items, state.missions["rover_route_rover2"].items
            # each vehicle holds its own route, not the other's
            assert len(rover1.mission.items) == len(r1) and all(items_equal(a, b)
                                                                for a, b in zip(rover1.mission.items[1:], r1[1:]))
            assert len(rover2.mission.items) == len(r2) and all(items_equal(a, b)
                                                                for a, b in zip(rover2.mission.items[1:], r2[1:]))
            assert _nav(r1) != _nav(r2)
            # ... each ending at its own goal
            for items, goal in ((r1, goal1), (r2, goal2)):
                last = [it for it in items if it.command == 16][-1]
                assert abs(last.y - goal[0]) < 2e-5 and abs(last.x - goal[1]) < 2e-5
            assert rover1.armed and rover1.custom_mode == ROVER_AUTO
            assert rover2.armed and rover2.custom_mode == ROVER_AUTO
            # the pipeline's route fields are the first rover's; every rover's task is in /status
            assert state.pipeline.route_status == "driving"
            async with httpx.AsyncClient(base_url=daemon.api_url, timeout=10) as client:
                body = (await client.get("/status")).json()
                assert body["tasks"]["rover2"]["status"] == "driving"
                assert body["tasks"]["rover2"]["mission"] == "rover_route_rover2"
                assert body["tasks"]["rover2"]["goal"]["lon_deg"] == pytest.approx(goal2[0])
                wpl = (await client.get("/mission/rover_route_rover2.waypoints")).text
                assert wpl.startswith("QGC WPL 110") and wpl.count("\n") == len(r2) + 1
            out = tmp_path / "out"
            assert (out / "route.geojson").is_file() and (out / "route_rover2.geojson").is_file()
            assert (out / "rover_route_rover2.waypoints").is_file()
        finally:
            daemon.stop()
            await asyncio.wait_for(task, 15)
            await rover1.aclose()
            await rover2.aclose()
    finally:
        await asyncio.to_thread(cm.__exit__, None, None, None)
    assert not task.exception()


def test_fleet_settings_need_a_sysid_for_each_of_two_vehicles_of_one_kind_on_one_link():
    from gcs.settings import SettingsError

    with pytest.raises(SettingsError, match="sysid"):
        Settings(rovers=[{"link": "tcp:127.0.0.1:5800", "goal": [149.1, -35.3]},
                         {"link": "tcp:127.0.0.1:5800", "goal": [149.2, -35.3]}])
    s = Settings(rovers=[{"link": "tcp:127.0.0.1:5800", "sysid": 2, "goal": [149.1, -35.3]},
                         {"link": "tcp:127.0.0.1:5800", "sysid": 3, "goal": {"lat_deg": -35.3, "lon_deg": 149.2}}])
    assert [(r.name, r.sysid, r.goal_lonlat, r.mission) for r in s.rover_specs] == [
        ("rover", 2, (149.1, -35.3), "rover_route"), ("rover2", 3, (149.2, -35.3), "rover_route_rover2")]
    assert s.rover_url == "tcp:127.0.0.1:5800" and s.rover_goal_lonlat == (149.1, -35.3)


@pytest.mark.slow
async def test_two_rovers_crossing_one_junction_one_drives_the_other_stops_clear_of_its_way(tmp_path):
    """Two routes cross at the middle junction of the grid, each rover 80 m from it: the first rover
    holds the crossing (a tie goes to the first), the second is pushed only the part of its route that
    ends clear of the first one's way (3 m between the rovers' bodies and more), and says why."""
    rover1, rover2 = PeerVehicle(sysid=2, mav_type=10), PeerVehicle(sysid=3, mav_type=10)
    p1, p2 = await rover1.serve_tcp(), await rover2.serve_tcp()
    snap, _ = _grid_snapshot()
    g = snap.georef
    start1, goal1 = _lonlat(g, 20, 100), _lonlat(g, 180, 100)  # east along the middle street
    start2, goal2 = _lonlat(g, 100, 20), _lonlat(g, 100, 180)  # south along the middle avenue
    settings = Settings(out_dir=tmp_path / "out", copter_url=None, api_port=0, telemetry_interval_s=0.1,
                        replan_min_interval_s=0.0, connect_timeout_s=10.0, rover_width_m=1.0,
                        rovers=[{"link": f"tcp:127.0.0.1:{p1}", "goal": list(goal1), "start": list(start1)},
                                {"link": f"tcp:127.0.0.1:{p2}", "goal": list(goal2), "start": list(start2)}])
    daemon = Daemon(settings)
    task = asyncio.create_task(daemon.run())
    try:
        await daemon.wait_started()
        await daemon.store.wait_for(lambda s: all(n in s.vehicles and s.vehicles[n].connected
                                                  for n in ("rover", "rover2")), timeout=30)
        daemon.set_road_snapshot(snap)
        state = await daemon.store.wait_for(
            lambda s: all(n in s.tasks and s.tasks[n].status == "driving" for n in ("rover", "rover2"))
            and (s.tasks["rover2"].reason or "").startswith("traffic"), timeout=30)
        r1, r2 = state.missions["rover_route"].items, state.missions["rover_route_rover2"].items
        end1 = [it for it in r1 if it.command == 16][-1]
        assert g.lonlat_to_pixel(end1.y, end1.x) == pytest.approx((180, 100), abs=1.5)  # all the way
        end2 = [it for it in r2 if it.command == 16][-1]
        col, row = g.lonlat_to_pixel(end2.y, end2.x)
        assert col == pytest.approx(100, abs=1.5)
        # before the crossing, its body 3 m and more from the first rover's way (row 100, 1 m per pixel):
        # centre distance >= 3 m + both half-widths
        assert 100 - row >= 3.0 + 0.5 + 0.5 and row > 20 + 5  # and it does drive some way towards it
        assert "rover" in state.tasks["rover2"].reason
        assert daemon.traffic is not None and daemon.traffic.gates["rover2"].full is False
    finally:
        daemon.stop()
        await asyncio.wait_for(task, 15)
        await rover1.aclose()
        await rover2.aclose()
    assert not task.exception()
