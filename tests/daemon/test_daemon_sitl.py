"""The daemon against ``python -m sitl`` copter and rover (real processes, real TCP, ArduPilot's protocol)."""

from __future__ import annotations

import asyncio

import httpx
import numpy as np

from gcs.daemon import Daemon, RoadSnapshot
from gcs.geo.crs import LocalFrame
from gcs.geo.georef import GeoReference
from gcs.settings import Settings
from tests.daemon.test_daemon_pipeline import ORIGIN_LONLAT, _prior_roads
from tests.helpers.sitl_proc import start_sitl
import pytest

SPEEDUP = 5.0


def _survives(sent, got) -> bool:
    """Compare what ArduPilot's AP_Mission keeps of an item (DO items come back in frame 0, x=y=z=0;
    NAV_WAYPOINT keeps only param1 of its params)."""
    if sent.command != got.command:
        return False
    if sent.command in (16, 22, 21):  # location commands
        return (abs(sent.x - got.x) < 1.5e-7 and abs(sent.y - got.y) < 1.5e-7 and abs(sent.z - got.z) < 0.011
                and got.frame == sent.frame)
    return abs(sent.param1 - got.param1) < 1e-4


def _road_snapshot_over_prior(frame: LocalFrame) -> RoadSnapshot:
    """A road raster (1 m/px) of the prior grid's south-west block: streets x, y in {0, 200} m."""
    e0, n0 = (float(v) for v in frame.to_xy(*ORIGIN_LONLAT))
    road = np.zeros((240, 240), bool)
    for k in (20, 220):  # px of 0 m and 200 m
        road[:, k - 3:k + 4] = True
        road[k - 3:k + 4, :] = True
    g = GeoReference.from_origin(epsg=frame.epsg, east_m=e0 - 20.0, north_m=n0 + 220.0, gsd_m=1.0,
                                 width=240, height=240)
    return RoadSnapshot(road, g, frames=5)


@pytest.mark.slow
async def test_daemon_flies_survey_and_drives_route_on_sitl(tmp_path):
    frame = LocalFrame.around(*ORIGIN_LONLAT)
    to_ll = _prior_roads(tmp_path / "prior.geojson", frame)
    start, goal = to_ll(0.0, 0.0), to_ll(200.0, 200.0)
    home = f"{start[1]:.7f},{start[0]:.7f},584,0"
    common = ["--gps-warmup", "0", f"--home={home}"]
    with start_sitl("copter", speedup=SPEEDUP, extra=common) as cop, \
            start_sitl("rover", speedup=SPEEDUP, extra=[*common, "--sysid", "2"]) as rov:
        settings = Settings(out_dir=tmp_path / "out", copter_url=cop.url, rover_url=rov.url,
                            prior_roads=tmp_path / "prior.geojson", rover_goal_lonlat=goal, api_port=0,
                            telemetry_interval_s=0.2, replan_min_interval_s=0.0, survey_alt_m=40.0)
        daemon = Daemon(settings)
        task = asyncio.create_task(daemon.run())
        try:
            await daemon.wait_started()
            state = await daemon.store.wait_for(lambda s: s.pipeline.survey_status in ("flying", "failed"),
                                                timeout=60)
            assert state.pipeline.survey_status == "flying", (state.pipeline.last_error, state.notes[-5:])
            copter = daemon.agents["copter"].vehicle
            on_vehicle = await copter.download_mission()
            planned = state.missions["survey"].items
            assert len(on_vehicle) == len(planned)
            assert all(_survives(a, b) for a, b in zip(planned[1:], on_vehicle[1:]))
            # the copter climbs in AUTO: the API shows it armed with a rising relative altitude
            state = await daemon.store.wait_for(
                lambda s: (s.vehicles["copter"].alt_rel_m or 0.0) > 3.0 and s.vehicles["copter"].mode == "AUTO",
                timeout=30)
            assert state.vehicles["copter"].armed

            daemon.set_road_snapshot(_road_snapshot_over_prior(frame))
            state = await daemon.store.wait_for(lambda s: s.pipeline.route_status in ("driving", "unreachable", "failed"),
                                                timeout=30)
            assert state.pipeline.route_status == "driving", (state.pipeline.route_reason, state.notes[-5:])
            rover = daemon.agents["rover"].vehicle
            route = state.missions["rover_route"].items
            got = await rover.download_mission()
            assert len(got) == len(route) >= 3
            assert all(_survives(a, b) for a, b in zip(route[1:], got[1:]))
            await daemon.store.wait_for(lambda s: (s.vehicles["rover"].groundspeed_m_s or 0.0) > 0.3
                                        and s.vehicles["rover"].mode == "AUTO", timeout=30)
            async with httpx.AsyncClient(base_url=daemon.api_url, timeout=10) as client:
                body = (await client.get("/status")).json()
                assert body["vehicles"]["rover"]["mission"]["total"] == len(route) - 1 or \
                    body["vehicles"]["rover"]["mission"]["total"] == len(route)
                assert (await client.get("/mission/survey.plan")).json()["mission"]["items"][0]["command"] == 22
        finally:
            daemon.stop()
            await asyncio.wait_for(task, 15)
