"""``gcs route`` end to end: JSON, lat/lon, files, errors, and a push to a sitl rover."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image

from autopilot_bridge.missionfile import load_mission
from gcs.cli import main
from gcs.geo.crs import LocalFrame, utm_epsg_for
from gcs.geo.georef import GeoReference
from tests.helpers.sitl_proc import start_sitl
from tests.routing.onroad import assert_on_road

HOME = (149.165230, -35.363261)


@pytest.fixture()
def files(tmp_path):
    m = np.zeros((80, 120), bool)
    m[10:16, 5:120] = True   # top road, leaves the raster at the right edge
    m[10:70, 100:106] = True  # right road
    m[64:70, 5:106] = True   # bottom road
    Image.fromarray(m.astype(np.uint8) * 255).save(tmp_path / "mask.png")
    epsg = utm_epsg_for(*HOME)
    e, n = LocalFrame(epsg).to_xy(*HOME)
    g = GeoReference.from_origin(epsg=epsg, east_m=float(e) - 8 * 0.5, north_m=float(n) + 12 * 0.5,
                                 gsd_m=0.5, width=120, height=80)
    (tmp_path / "georef.json").write_text(g.dumps())
    return tmp_path, m, g


def test_json_route_on_road(files, capsys):
    d, m, _ = files
    rc = main(["route", "--mask", str(d / "mask.png"), "--start", "8,12", "--goal", "10,67", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert set(out) >= {"status", "path", "length_px", "goal", "planner", "ms"}
    assert out["status"] == "exact" and out["planner"] == "rrt" and out["goal"] == [10, 67]
    assert_on_road(m, out["path"])
    assert out["path"][0] == [8, 12] and out["path"][-1] == [10, 67]
    # round the loop: at least 92 + 52 + 90 px
    assert out["length_px"] > 92 + 52 + 90 - 10


def test_georef_lonlat_and_files(files, capsys):
    d, _m, _g = files
    rc = main(["route", "--mask", str(d / "mask.png"), "--start", "8,12", "--goal", "10,67", "--planner",
               "astar", "--georef", str(d / "georef.json"), "--json",
               "--out", str(d / "route.waypoints"), "--out", str(d / "route.geojson")])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert math.isclose(out["path_lonlat"][0][0], HOME[0], abs_tol=1e-7)
    assert math.isclose(out["path_lonlat"][0][1], HOME[1], abs_tol=1e-7)
    assert math.isclose(out["length_m"], out["length_px"] * 0.5, abs_tol=0.01)
    mf = load_mission(d / "route.waypoints")
    assert len(mf.items) == len(out["path"]) + 1 and mf.items[1].command == 16 and mf.items[1].frame == 3
    lat_lon = [(i.x, i.y) for i in mf.items[1:]]
    assert all(abs(a - q[1]) < 1e-7 and abs(b - q[0]) < 1e-7 for (a, b), q in zip(lat_lon, out["path_lonlat"]))
    gj = json.loads((d / "route.geojson").read_text())
    assert gj["features"][0]["geometry"]["coordinates"][0] == pytest.approx(out["path_lonlat"][0])


def test_goal_off_map_is_approximate(files, capsys):
    d, _, _ = files
    rc = main(["route", "--mask", str(d / "mask.png"), "--start", "8,12", "--goal", "400,12", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["status"] == "approximate" and out["goal"] == [119, 12]


def test_unreachable_exit_code_and_reason(files, capsys):
    d, _, _ = files
    rc = main(["route", "--mask", str(d / "mask.png"), "--start=-100,-100", "--goal", "10,67", "--json"])
    cap = capsys.readouterr()
    assert rc == 3 and json.loads(cap.out)["status"] == "unreachable"
    assert cap.err.count("\n") == 1 and "start" in cap.err


@pytest.mark.parametrize("argv, words", [
    (["--mask", "nope.png", "--start", "1,1", "--goal", "2,2"], ["--mask", "not found"]),
    (["--start", "1;1", "--goal", "2,2"], ["--start", "X,Y"]),
    (["--start", "1,1", "--goal", "2,2", "--out", "r.waypoints"], ["--out", "--georef"]),
    (["--start", "1,1", "--goal", "2,2", "--lonlat"], ["--lonlat", "--georef"]),
])
def test_bad_input_one_line_error(files, capsys, argv, words):
    d, _, _ = files
    if "--mask" not in argv:
        argv = ["--mask", str(d / "mask.png"), *argv]
    rc = main(["route", *argv])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert all(w in err for w in words), err


@pytest.mark.slow
@pytest.mark.timeout(60)
def test_push_to_sitl_rover(files, capsys):
    d, _, _ = files
    home = f"{HOME[1]:.7f},{HOME[0]:.7f},584,0"
    with start_sitl("rover", speedup=10, extra=["--gps-warmup", "0", f"--home={home}"]) as sim:
        rc = main(["route", "--mask", str(d / "mask.png"), "--start", "8,12", "--goal", "10,67",
                   "--georef", str(d / "georef.json"), "--push", sim.url, "--force-arm", "--timeout", "30"])
        err = capsys.readouterr().err
        assert rc == 0, err
        assert "uploaded and verified" in err
