"""The daemon's imagery, survey and route stages with the project's real modules, and its API."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math

import httpx
import numpy as np
import pytest
from pymavlink import mavwp

from autopilot_bridge.missionfile import load_mission
from gcs.daemon import (
    Daemon,
    DefaultStages,
    RoadSnapshot,
    RoutePlan,
    route_geojson,
    route_mission_items,
)
from gcs.geo.crs import LocalFrame
from gcs.geo.georef import GeoReference
from gcs.settings import Settings
from tests.conftest import shared_path

ORIGIN_LONLAT = (149.165, -35.363)


def _grid_snapshot(size_px: int = 200, gsd_m: float = 1.0) -> tuple[RoadSnapshot, LocalFrame]:
    """A 3x3 street grid (roads 6 px wide every 80 px) georeferenced around ORIGIN_LONLAT."""
    road = np.zeros((size_px, size_px), bool)
    lo, hi = 10, size_px - 10  # the streets end inside the raster (a closed network)
    for c in (20, 100, 180):
        road[lo:hi, c - 3:c + 3] = True
        road[c - 3:c + 3, lo:hi] = True
    frame = LocalFrame.around(*ORIGIN_LONLAT)
    e0, n0 = frame.to_xy(*ORIGIN_LONLAT)
    g = GeoReference.from_origin(epsg=frame.epsg, east_m=float(e0), north_m=float(n0), gsd_m=gsd_m,
                                 width=size_px, height=size_px)
    return RoadSnapshot(road, g, frames=3), frame


def _lonlat(g: GeoReference, col: float, row: float) -> tuple[float, float]:
    lon, lat = g.pixel_to_lonlat(col, row)
    return float(lon), float(lat)


def _assert_on_road(snap: RoadSnapshot, plan: RoutePlan) -> tuple[np.ndarray, np.ndarray]:
    cols, rows = snap.georef.lonlat_to_pixel(*np.array(plan.waypoints_lonlat).T)
    dense = np.linspace(0, 1, 50)
    for (c0, r0), (c1, r1) in zip(zip(cols[:-1], rows[:-1]), zip(cols[1:], rows[1:])):
        cs, rs = c0 + (c1 - c0) * dense, r0 + (r1 - r0) * dense
        assert snap.road[np.round(rs).astype(int), np.round(cs).astype(int)].all()
    return cols, rows


def test_route_on_a_road_snapshot_stays_on_road_and_reaches_the_goal():
    snap, _ = _grid_snapshot()
    start, goal = _lonlat(snap.georef, 20, 188), _lonlat(snap.georef, 180, 20)  # opposite corners
    optimum = None
    for planner in ("astar", "rrt"):
        plan = DefaultStages(Settings(route_planner=planner)).plan_route(snap, start, goal)
        assert plan.ok and plan.status == "exact" and plan.reason is None
        cols, rows = _assert_on_road(snap, plan)
        assert math.hypot(cols[0] - 20, rows[0] - 188) < 2 and math.hypot(cols[-1] - 180, rows[-1] - 20) < 2
        poly_px = float(np.hypot(np.diff(cols), np.diff(rows)).sum())  # gsd 1 m/px
        assert plan.length_m == pytest.approx(poly_px, rel=0.02)
        if planner == "astar":
            # along the centrelines it is 160 + 168 = 328 m; corners may be cut inside the 6 m wide roads
            assert 300 <= plan.length_m <= 335
            optimum = plan.length_m
        else:
            assert plan.length_m <= 1.3 * optimum


def test_route_unreachable_and_approximate_on_incomplete_maps():
    snap, _ = _grid_snapshot()
    stages = DefaultStages(Settings(route_planner="astar"))
    start, goal = _lonlat(snap.georef, 20, 188), _lonlat(snap.georef, 180, 20)
    blocked = snap.road.copy()
    blocked[:, 60:140] = False  # cut every east-west street: the start's block is closed
    res = stages.plan_route(RoadSnapshot(blocked, snap.georef, frames=4), start, goal)
    assert res.status == "unreachable" and not res.ok and res.reason
    far = stages.plan_route(snap, start, _lonlat(snap.georef, 900, 900))  # goal off the map, no road leaves it
    assert far.status == "unreachable"
    known = np.zeros_like(snap.road)
    known[:, :120] = True  # only the west part is mapped: drive to its frontier nearest the goal
    half = RoadSnapshot(snap.road, snap.georef, frames=2, known=known)
    part = stages.plan_route(half, start, goal)
    assert part.status == "approximate" and part.ok and "frontier" in part.reason
    cols, rows = _assert_on_road(half, part)
    assert 115 <= cols[-1] <= 120 and rows[-1] < 30  # the end of the mapped east-west street nearest the goal


def test_route_mission_and_geojson(tmp_path):
    wps = ((149.1650, -35.3630), (149.1660, -35.3630), (149.1660, -35.3620))
    items = route_mission_items(wps, home_alt_msl_m=584.0, speed_m_s=3.0)
    assert [(i.seq, i.command, i.frame) for i in items] == [(0, 16, 0), (1, 178, 2), (2, 16, 3), (3, 16, 3)]
    assert (items[0].x, items[0].y, items[0].z) == (-35.3630, 149.1650, 584.0)
    assert (items[3].x, items[3].y, items[3].z) == (-35.3620, 149.1660, 0.0)
    geo = route_geojson(RoutePlan("exact", wps, 200.0), goal_lonlat=wps[-1])
    assert geo["features"][0]["geometry"]["coordinates"] == [list(p) for p in wps]
    assert geo["features"][1]["geometry"] == {"type": "Point", "coordinates": list(wps[-1])}


def _prior_roads(path, frame: LocalFrame):
    """A 3x3 grid of 400 m streets in the local UTM frame, as lon/lat GeoJSON."""
    e0, n0 = frame.to_xy(*ORIGIN_LONLAT)
    feats = []
    for k in (0, 200, 400):
        for a, b in (((k, 0), (k, 400)), ((0, k), (400, k))):
            lon, lat = frame.to_lonlat(np.array([e0 + a[0], e0 + b[0]]), np.array([n0 + a[1], n0 + b[1]]))
            feats.append({"type": "Feature", "properties": {"width_m": 6},
                          "geometry": {"type": "LineString", "coordinates": [[float(x), float(y)] for x, y in zip(lon, lat)]}})
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    to_ll = lambda x, y: tuple(float(v) for v in frame.to_lonlat(e0 + x, n0 + y))
    return to_ll


def test_survey_stage_plans_an_exportable_mission(tmp_path):
    frame = LocalFrame.around(*ORIGIN_LONLAT)
    to_ll = _prior_roads(tmp_path / "prior.geojson", frame)
    stages = DefaultStages(Settings(prior_roads=tmp_path / "prior.geojson", survey_alt_m=60.0))
    job = stages.plan_survey(to_ll(0, 0), to_ll(400, 400), home_lonlat=to_ll(0, 0), home_alt_msl_m=584.0)
    cmds = [int(i.command) for i in job.items]
    assert cmds[:4] == [16, 22, 178, 206] and cmds[-2:] == [206, 20]
    assert job.items[0].z == 584.0 and job.items[3].param1 > 0
    wps = [i for i in job.items[4:-2]]
    assert len(wps) >= 2 and all(i.command == 16 and i.frame == 3 and i.z == 60.0 for i in wps)
    for i in wps:  # every survey waypoint lies within the 400 m grid (plus a footprint margin)
        x, y = frame.to_xy(i.y, i.x)
        e0, n0 = frame.to_xy(*ORIGIN_LONLAT)
        assert -100 <= x - e0 <= 500 and -100 <= y - n0 <= 500
    assert job.survey["alt_m"] == 60.0 and len(job.survey["polygon_lonlat"]) >= 3


@pytest.mark.slow
async def test_daemon_ingests_images_and_serves_status_and_outputs(tmp_path):
    from tests.imagery import synth

    tiles = shared_path("roads_eth_cil", "images")
    ortho = synth.make_ortho(tiles)
    shots = synth.render_sequence(ortho, tmp_path / "images", synth.lawnmower(ortho, n_lines=1, per_line=6),
                                  rng=np.random.default_rng(0))
    (tmp_path / "images" / "IMG_00098.jpg").write_bytes(shots[0].path.read_bytes()[:4000])  # truncated
    (tmp_path / "images" / "IMG_00099.jpg").write_bytes(b"not a jpeg at all")
    settings = Settings(out_dir=tmp_path / "out", images_dir=tmp_path / "images", copter_url=None, rover_url=None,
                        api_port=0, outputs_every_frames=4, outputs_min_interval_s=0.5, poll_interval_s=0.1)
    daemon = Daemon(settings)
    task = asyncio.create_task(daemon.run())
    try:
        await daemon.wait_started()
        state = await daemon.store.wait_for(
            lambda s: (s.pipeline.images_ingested == 6 and s.pipeline.images_rejected_total == 2
                       and "roads.geojson" in s.artifacts) or s.pipeline.last_error is not None, timeout=60)
        assert state.pipeline.last_error is None, state.pipeline.last_error
        # 4 frames trigger the first outputs; the last 2 are flushed once frames stop arriving
        frames_json = settings.out_dir / "frames.json"
        for _ in range(200):
            with contextlib.suppress(OSError, ValueError):  # the file may be mid-write
                if json.loads(frames_json.read_text())["summary"]["placed"] == 6:
                    break
            await asyncio.sleep(0.1)
        assert json.loads(frames_json.read_text())["summary"]["placed"] == 6
        # the store is updated once the outputs (written just before) are all on disk
        await daemon.store.wait_for(lambda s: s.pipeline.road_km > 0, timeout=20)
        async with httpx.AsyncClient(base_url=daemon.api_url, timeout=10) as client:
            body = (await client.get("/status")).json()
            p = body["pipeline"]
            assert (p["images_ingested"], p["images_rejected"]) == (6, 2)
            assert p["frames_registered"] + p["frames_geotag"] == 6 and p["frames_registered"] >= 4
            assert sum(p["images_rejected_by_reason"].values()) == 2
            assert any("truncated" in r for r in p["images_rejected_by_reason"])
            assert p["road_km"] == daemon.store.snapshot.pipeline.road_km > 0
            r = await client.get("/mosaic.png")
            assert r.status_code == 200 and r.content[:8] == b"\x89PNG\r\n\x1a\n"
            assert r.content == (settings.out_dir / "mosaic.png").read_bytes()
            r = await client.get("/roads.geojson")
            assert r.status_code == 200 and r.json()["type"] == "FeatureCollection"
            r = await client.get("/mission/survey.plan")
            assert r.status_code == 409  # no survey without a goal and a copter
    finally:
        daemon.stop()
        await asyncio.wait_for(task, 15)
    assert daemon.store.closed and daemon.store.snapshot.notes[-1] == "daemon stopped"


def test_exports_written_by_the_daemon_load_in_pymavlink(tmp_path):
    """The daemon's mission export path (save_mission .waypoints + .plan) on a route mission."""
    snap, _ = _grid_snapshot()
    stages = DefaultStages(Settings())
    plan = stages.plan_route(snap, _lonlat(snap.georef, 20, 20), _lonlat(snap.georef, 180, 180))
    assert plan.ok
    items = route_mission_items(plan.waypoints_lonlat, home_alt_msl_m=10.0)
    from autopilot_bridge.missionfile import MissionFile
    from gcs.daemon.types import export_mission

    export_mission(tmp_path, "rover_route", MissionFile.from_items(items), None, 10)
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(tmp_path / "rover_route.waypoints")) == len(items)
    for it in items[1:]:
        w = loader.wp(it.seq)
        assert (w.command, w.frame) == (it.command, it.frame)
        assert abs(w.x - it.x) < 1e-8 and abs(w.y - it.y) < 1e-8
    plan_mf = load_mission(tmp_path / "rover_route.plan")
    assert plan_mf.vehicle_type == 10 and len(plan_mf.items) == len(items)
