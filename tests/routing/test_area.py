"""The area of operations fences the rover's routes (gcs.routing.area, Settings.operating_area_lonlat)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from gcs.daemon import DefaultStages
from gcs.routing.area import area_mask, keep_inside
from gcs.settings import Settings, SettingsError
from tests.daemon.test_daemon_pipeline import _grid_snapshot, _lonlat


def test_the_mask_is_the_polygon_on_the_raster():
    snap, _ = _grid_snapshot()
    g = snap.georef
    ring = [_lonlat(g, c, r) for c, r in ((10, 10), (110, 10), (110, 60), (10, 60))]
    m = area_mask(snap.road.shape, g, ring)
    assert m[30, 50] and m[11, 11] and m[59, 109]
    assert not m[70, 50] and not m[30, 120] and not m[5, 5]
    assert abs(int(m.sum()) - 100 * 50) < 300
    assert keep_inside(snap.road, g, None) is snap.road
    kept = keep_inside(snap.road, g, ring)
    assert kept.sum() == (snap.road & m).sum() and snap.road.sum() > kept.sum()


def test_a_route_stays_inside_the_area_even_where_the_short_way_leaves_it():
    snap, _ = _grid_snapshot()  # streets at x, y = 20, 100, 180 (1 m/px)
    g = snap.georef
    start, goal = _lonlat(g, 20, 100), _lonlat(g, 180, 100)
    short = DefaultStages(Settings()).plan_route(snap, start, goal)
    assert short.status == "exact" and short.length_m < 175  # straight along the middle street
    # the area leaves out a notch from the north over the middle street's centre (x 60-140, y < 110)
    ring = [_lonlat(g, c, r) for c, r in ((0, 0), (60, 0), (60, 110), (140, 110), (140, 0), (200, 0),
                                          (200, 200), (0, 200))]
    fenced = dataclasses.replace(snap, road=keep_inside(snap.road, g, ring))
    plan = DefaultStages(Settings(operating_area_lonlat=tuple(ring))).plan_route(fenced, start, goal)
    assert plan.status == "exact" and 300 < plan.length_m < 335  # round by the south street
    cols, rows = g.lonlat_to_pixel(*np.asarray(plan.waypoints_lonlat).T)
    for c0, r0, c1, r1 in zip(cols[:-1], rows[:-1], cols[1:], rows[1:]):
        for t in np.linspace(0.0, 1.0, 40):
            c, r = c0 + t * (c1 - c0), r0 + t * (r1 - r0)
            assert not (60 < c < 140 and r < 110), (c, r)


def test_for_world_fences_the_demo_to_the_world_picture_and_bad_polygons_are_refused(tmp_path):
    from gcs.geo.georef import GeoReference

    g = GeoReference.from_origin(epsg=32755, east_m=696000.0, north_m=6085000.0, gsd_m=0.5, width=400, height=200)
    meta = {"epsg": 32755, "gsd_m": 0.5, "size_px": [400, 200], "ortho_px_to_crs": [list(r) for r in g.px_to_crs],
            "rover_start": {"lat_deg": -35.36, "lon_deg": 149.16}, "rover_goal": {"lat_deg": -35.361, "lon_deg": 149.161}}
    (tmp_path / "world.json").write_text(json.dumps(meta))
    s = Settings.for_world(tmp_path, copter_url=None, rover_url=None)
    ring = np.asarray(s.operating_area_lonlat)
    cols, rows = g.lonlat_to_pixel(ring[:, 0], ring[:, 1])
    # 2 m (4 px) past the picture's edge (its pixels span -0.5 .. 399.5, -0.5 .. 199.5)
    assert np.allclose(sorted(set(np.round(cols, 3))), [-4.5, 403.5]) and np.allclose(sorted(set(np.round(rows, 3))), [-4.5, 203.5])
    # the whole picture is in the area, and a road bending 1 m past its edge (world 9400), but not 3 m past it
    wide = GeoReference.from_origin(epsg=32755, east_m=696000.0 - 5.0, north_m=6085000.0 + 5.0, gsd_m=0.5,
                                    width=420, height=220)  # the picture and 5 m round it
    inside = area_mask((220, 420), wide, s.operating_area_lonlat)
    assert inside[10:210, 10:410].all() and inside[8, 10:410].all() and not inside[4, :].any()
    for bad in ([[149.0, -35.0], [149.1, -35.0]], [[149.0, -35.0], "x", [149.1, -35.1]], "nope"):
        with pytest.raises(SettingsError, match="operating_area_lonlat"):
            Settings.from_mapping({"operating_area_lonlat": bad})
    assert Settings.from_mapping({"operating_area_lonlat": [[149.0, -35.0], [149.1, -35.0], [149.1, -35.1]]}
                                 ).operating_area_lonlat[2] == (149.1, -35.1)


def test_the_daemon_routes_on_the_map_inside_its_area(tmp_path):
    from gcs.daemon import Daemon

    snap, _ = _grid_snapshot()
    g = snap.georef
    ring = [_lonlat(g, c, r) for c, r in ((0, 0), (120, 0), (120, 200), (0, 200))]
    d = Daemon(Settings(out_dir=tmp_path, copter_url=None, rover_url=None, api_port=0,
                        rover_goal_lonlat=_lonlat(g, 20, 20), operating_area_lonlat=tuple(ring)))
    d.set_road_snapshot(snap)
    road = d.router.planning_snapshot().road
    assert road[:, :119].sum() == snap.road[:, :119].sum() and not road[:, 121:].any()
    assert snap.road[:, 121:].any()


@pytest.mark.parametrize(("text", "words"), [
    ('{"type": "Point", "coordinates": [149.0, -35.0]}', ["area.geojson", "expected one GeoJSON Polygon, found 0"]),
    ('{"type": "Polygon", "coordinates": [[[149.0, -35.0], [149.1, -35.0]]]}', ["area.geojson", "at least 3 corners"]),
    ('{"type": "Polygon", "coordinates": ', ["area.geojson", "invalid JSON at line 1"]),
])
def test_gcs_run_area_reads_a_geojson_polygon_and_refuses_a_bad_one(tmp_path, capsys, text, words):
    from gcs.cli import build_parser, main
    from gcs.commands.run import _settings as run_settings

    good = tmp_path / "good.geojson"
    good.write_text(json.dumps({"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {},
                    "geometry": {"type": "Polygon", "coordinates": [[[149.0, -35.0], [149.1, -35.0], [149.1, -35.1],
                                                                      [149.0, -35.0]]]}}]}))
    args = build_parser().parse_args(["run", "--rover", "tcp:127.0.0.1:5770", "--goal=-35.05,149.05",
                                      "--area", str(good)])
    assert run_settings(args).operating_area_lonlat[1] == (149.1, -35.0)
    bad = tmp_path / "area.geojson"
    bad.write_text(text)
    assert main(["run", "--rover", "tcp:127.0.0.1:5770", "--goal=-35.05,149.05", "--area", str(bad)]) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err, err
