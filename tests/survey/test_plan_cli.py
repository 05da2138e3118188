"""`gcs plan` end to end on a shared OSM extract: files, mission sequence, pymavlink round trip, errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from pymavlink import mavwp

from autopilot_bridge.missionfile import load_mission
from autopilot_bridge.types import MavCmd
from gcs.cli import main
from tests.conftest import REPO, shared_path

OAKLAND = ("--start", "37.8065,-122.3020", "--goal", "37.8088,-122.2988")


def _plan(tmp_path, capsys, *extra):
    roads = shared_path("osm", "West-Oakland.osm.bz2")
    out = tmp_path / "out"
    rc = main(["plan", "--roads", str(roads), *OAKLAND, "--out", str(out), "--json", *extra])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    return out, json.loads(captured.out)


def test_plan_writes_the_four_files_and_the_summary(tmp_path, capsys):
    out, summary = _plan(tmp_path, capsys)
    for name in ("survey.waypoints", "survey.plan", "survey.geojson", "summary.json"):
        assert (out / name).is_file(), name
    for key in ("waypoints", "length_m", "trigger_distance_m", "gsd_cm", "bands", "global_tour_m", "ms"):
        assert key in summary
    assert summary == {k: v for k, v in json.loads((out / "summary.json").read_text()).items()}
    # sitl camera at 60 m, 50 % overlap: along-track 480 px x 12.854 cm/px = 61.7 m -> 30.85 m
    assert summary["trigger_distance_m"] == pytest.approx(30.85, abs=0.01)
    assert summary["gsd_cm"] == pytest.approx(60 * 6.17 * 100 / (640 * 4.5), abs=1e-3)
    assert 1 <= summary["bands"] <= 8
    assert summary["global_tour_m"] <= summary["length_m"]
    gj = json.loads((out / "survey.geojson").read_text())
    kinds = {f["properties"]["kind"] for f in gj["features"]}
    assert {"corridor_point", "waypoint", "band", "flight_path", "road_path", "start", "goal"} <= kinds


def test_mission_loads_item_for_item_in_pymavlink(tmp_path, capsys):
    out, summary = _plan(tmp_path, capsys)
    ours = load_mission(out / "survey.waypoints").items
    wp = mavwp.MAVWPLoader()
    n = wp.load(str(out / "survey.waypoints"))
    assert n == len(ours) == summary["waypoints"] + 6  # home, takeoff, speed, trigger on ... off, RTL
    for k in range(n):
        m, it = wp.wp(k), ours[k]
        assert (m.seq, m.command, m.frame) == (it.seq, it.command, it.frame)
        assert m.x == pytest.approx(it.x, abs=1e-7) and m.y == pytest.approx(it.y, abs=1e-7)
        assert m.z == pytest.approx(it.z, abs=1e-6)
        assert [m.param1, m.param2, m.param3, m.param4] == pytest.approx([it.param1, it.param2, it.param3, it.param4])
    cmds = [wp.wp(k).command for k in range(n)]
    assert cmds[:4] == [MavCmd.NAV_WAYPOINT, MavCmd.NAV_TAKEOFF, MavCmd.DO_CHANGE_SPEED, MavCmd.DO_SET_CAM_TRIGG_DIST]
    assert cmds[-2:] == [MavCmd.DO_SET_CAM_TRIGG_DIST, MavCmd.NAV_RETURN_TO_LAUNCH]
    assert set(cmds[4:-2]) == {MavCmd.NAV_WAYPOINT}
    start, stop = wp.wp(3), wp.wp(n - 2)
    assert (start.param1, start.param2, start.param3) == pytest.approx((summary["trigger_distance_m"], 0, 1))
    assert (stop.param1, stop.param2, stop.param3) == (0, 0, 1)
    assert wp.wp(2).param2 == 8.0 and wp.wp(1).z == 60.0


def test_plan_file_carries_the_survey_parameters(tmp_path, capsys):
    out, summary = _plan(tmp_path, capsys, "--camera", "DJI FC6310", "--altitude-m", "100", "--overlap", "0.75",
                         "--sidelap", "0.7")
    assert summary["trigger_distance_m"] == pytest.approx(25.0, abs=1e-3)
    plan = json.loads((out / "survey.plan").read_text())
    complex_items = [i for i in plan["mission"]["items"] if i.get("type") == "ComplexItem"]
    assert len(complex_items) == 1 and complex_items[0]["complexItemType"] == "survey"
    calc = complex_items[0]["TransectStyleComplexItem"]["CameraCalc"]
    assert calc["CameraName"] == "DJI FC6310" and calc["AdjustedFootprintFrontal"] == pytest.approx(25.0)
    assert calc["AdjustedFootprintSide"] == pytest.approx(45.0) and calc["DistanceToSurface"] == 100.0
    flat = load_mission(out / "survey.plan").items
    wpl = load_mission(out / "survey.waypoints").items
    assert [i.command for i in flat] == [i.command for i in wpl]
    for a, b in zip(flat, wpl):
        assert (a.x, a.y, a.z, a.param1) == pytest.approx((b.x, b.y, b.z, b.param1), abs=2e-7)


def test_one_band_without_pruning_is_a_plain_open_tour(tmp_path, capsys):
    _, summary = _plan(tmp_path, capsys, "--bands", "1", "--no-prune")
    assert summary["bands"] == 1
    assert summary["waypoints"] == summary["corridor_points"]
    assert summary["length_m"] == pytest.approx(summary["global_tour_m"], rel=0.01)


def test_custom_camera_and_patterns(tmp_path, capsys):
    _, lawn = _plan(tmp_path, capsys, "--sensor-mm", "6.17,4.55", "--focal-mm", "4.5", "--image-px", "640,480",
                    "--pattern", "lawnmower")
    assert lawn["pattern"] == "lawnmower" and lawn["camera"] == "Custom Camera"
    _, auto = _plan(tmp_path, capsys, "--pattern", "auto")
    assert auto["length_m"] == pytest.approx(min(auto["wave_length_m"], auto["lawnmower_length_m"]))


@pytest.mark.parametrize("args, match", [
    (["--start", "37.7,-122.3020", "--goal", "37.8088,-122.2988"], "start is"),
    (["--start", "north", "--goal", "37.8088,-122.2988"], "--start"),
    ([*OAKLAND, "--camera", "Leica"], "unknown camera"),
    ([*OAKLAND, "--overlap", "60"], "overlap"),
    ([*OAKLAND, "--focal-mm", "4.5"], "custom camera needs"),
    ([*OAKLAND, "--highways", "motorway"], "no highway=motorway ways"),
])
def test_errors_are_one_line_on_stderr(tmp_path, capsys, args, match):
    roads = shared_path("osm", "West-Oakland.osm.bz2")
    rc = main(["plan", "--roads", str(roads), *args, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1
    assert match in err[-1] and err[-1].startswith("gcs plan: error:")
    assert not (tmp_path / "o" / "survey.waypoints").exists()


@pytest.mark.slow
def test_cli_entry_point_runs_as_a_process(tmp_path):
    roads = shared_path("osm", "planet_10.068_48.135_10.071_48.137.osm")
    proc = subprocess.run([sys.executable, "-m", "gcs", "plan", "--roads", str(roads), "--start", "48.1352,10.0685",
                           "--goal", "48.1365,10.0705", "--out", str(tmp_path), "--json"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["waypoints"] >= 1
