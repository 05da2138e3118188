"""Mission files against real third-party files and pymavlink's reader.

Oracles: pymavlink's ``mavwp.MAVWPLoader`` (an independent WPL reader), the raw
JSON of the real QGC plans, and files Mission Planner itself wrote (byte-exact).
"""

from __future__ import annotations

import json
import math
import pathlib

from pymavlink import mavwp

from autopilot_bridge.missionfile import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    RALLY_POINT,
    MissionFile,
    format_plan,
    format_waypoints,
    load_mission,
    parse_plan,
    parse_waypoints,
    save_mission,
)
from autopilot_bridge.types import MissionItem, MissionType
from tests.conftest import shared_path

WPL_DIR = ("missions_qgc_wpl",)
PLAN_DIR = ("missions_qgc_plan",)

# Files in the shared WPL folder that Mission Planner wrote (8-decimal rows, home "0 1 0 16 0 0 0 0").
MP_EXACT = (
    "ardupilot__ArduCopter_Tests__DO_CHANGE_SPEED__mission.txt",
    "ardupilot__ArduCopter_Tests__TerrainDBPreArm__terrain_wp.txt",
)
MP_ROWS = MP_EXACT + (
    "ardupilot__ArduRover_Tests__DepthFinder__rover1.txt",
    "ardupilot__Generic_Missions__CMAC-copter-navtest.txt",
)


def _wpl_files() -> list[pathlib.Path]:
    files = sorted(shared_path(*WPL_DIR).glob("*.txt"))
    assert len(files) == 57, "SOURCE.md lists 57 files"
    return files


def _plan_files() -> list[pathlib.Path]:
    files = sorted(shared_path(*PLAN_DIR).glob("*.plan"))
    assert len(files) == 2
    return files


def _same(a: float, b: float, tol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= tol


def _assert_matches_pymavlink(items: tuple[MissionItem, ...], path: pathlib.Path, *, tol: float) -> None:
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(path))
    assert n == len(items), path.name
    for it in items:
        w = loader.wp(it.seq)
        got = (w.seq, w.frame, w.command, w.current, w.autocontinue)
        assert got == (it.seq, it.frame, it.command, it.current, it.autocontinue), (path.name, it.seq)
        for name in ("param1", "param2", "param3", "param4", "x", "y", "z"):
            assert _same(getattr(w, name), getattr(it, name), tol), (path.name, it.seq, name)


def _assert_items_same(a, b, *, tol: float = 0.0, fields=None) -> None:
    assert len(a) == len(b)
    for p, q in zip(a, b):
        for name in fields or ("seq", "command", "frame", "autocontinue", "mission_type"):
            assert getattr(p, name) == getattr(q, name), (p.seq, name)
        for name in ("param1", "param2", "param3", "param4", "x", "y", "z"):
            assert _same(getattr(p, name), getattr(q, name), tol), (p.seq, name, getattr(p, name), getattr(q, name))


def test_every_shared_wpl_file_loads_as_pymavlink_reads_it():
    for path in _wpl_files():
        mf = load_mission(path)
        assert mf.source == str(path)
        assert mf.items[0].seq == 0 and mf.items[0].frame == 0
        assert [it.seq for it in mf.items] == list(range(len(mf.items)))
        _assert_matches_pymavlink(mf.items, path, tol=0.0)


def test_every_shared_plan_loads_against_its_raw_json():
    for path in _plan_files():
        raw = json.loads(path.read_text())
        mf = load_mission(path)
        assert mf.firmware_type == raw["mission"]["firmwareType"] == 3
        assert mf.vehicle_type == raw["mission"]["vehicleType"]
        assert mf.cruise_speed_m_s == raw["mission"]["cruiseSpeed"]
        assert mf.hover_speed_m_s == raw["mission"]["hoverSpeed"]
        lat, lon, alt = raw["mission"]["plannedHomePosition"]
        assert (mf.items[0].x, mf.items[0].y, mf.items[0].z) == (lat, lon, alt)
        simple = raw["mission"]["items"]
        assert len(mf.items) == len(simple) + 1
        for it, js in zip(mf.items[1:], simple):
            assert (it.command, it.frame, bool(it.autocontinue)) == (js["command"], js["frame"], js["autoContinue"])
            values = (it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z)
            for v, p in zip(values, js["params"]):
                assert (math.isnan(v) if p is None else v == p), (path.name, it.seq)


def test_written_waypoints_load_item_for_item_in_mavwploader(tmp_path):
    for path in _wpl_files() + _plan_files():
        mf = load_mission(path)
        out = save_mission(tmp_path / (path.stem + ".waypoints"), mf)
        text = out.read_bytes()
        assert b"\r" not in text and text.endswith(b"\n") and b"," not in text
        assert text.splitlines()[0] == b"QGC WPL 110"
        assert all(len(line.split(b"\t")) == 12 for line in text.splitlines()[1:])
        # home is written as Mission Planner does (0 1 0 16 0 0 0 0 lat lon alt 1); rows with current 0
        home = dict(_fields(mf.items[0]), command=16, frame=0, current=1, autocontinue=1,
                    param1=0.0, param2=0.0, param3=0.0, param4=0.0)
        expected = (MissionItem(**home),) + tuple(
            MissionItem(**{**_fields(it), "current": 0}) for it in mf.items[1:]
        )
        # lat/lon at 7 (home) / 8 decimals, alt at 6 decimals
        _assert_matches_pymavlink(expected, out, tol=5e-7)


def _fields(it: MissionItem) -> dict:
    return {f: getattr(it, f) for f in it.__dataclass_fields__}


def test_output_is_byte_identical_to_mission_planner_files():
    for name in MP_EXACT:
        path = shared_path(*WPL_DIR, name)
        original = path.read_bytes().replace(b"\r\n", b"\n")
        assert format_waypoints(load_mission(path)).encode() == original, name
    for name in MP_ROWS:
        path = shared_path(*WPL_DIR, name)
        rows = path.read_bytes().replace(b"\r\n", b"\n").splitlines()[2:]
        assert format_waypoints(load_mission(path)).encode().splitlines()[2:] == rows, name


def test_home_line_format():
    items = [
        MissionItem(seq=0, command=16, frame=0, x=-35.363262, y=149.165237, z=584.09),
        MissionItem(seq=1, command=22, frame=3, z=20.0),
        MissionItem(seq=2, command=206, frame=2, param1=25.0, param3=1.0, autocontinue=1),
    ]
    assert format_waypoints(items) == (
        "QGC WPL 110\n"
        "0\t1\t0\t16\t0\t0\t0\t0\t-35.3632620\t149.1652370\t584.090000\t1\n"
        "1\t0\t3\t22\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t20.000000\t1\n"
        "2\t0\t2\t206\t25.00000000\t0.00000000\t1.00000000\t0.00000000\t0.00000000\t0.00000000\t0.000000\t1\n"
    )


def test_waypoints_plan_round_trips(tmp_path):
    for path in _wpl_files() + _plan_files():
        mf = load_mission(path)
        plan = save_mission(tmp_path / "m.plan", mf)
        back = load_mission(plan)
        _assert_items_same(back.items[1:], mf.items[1:])
        home, home_back = mf.items[0], back.items[0]
        assert (home_back.x, home_back.y, home_back.z) == (home.x, home.y, home.z)
        wpl = save_mission(tmp_path / "m.waypoints", back)
        again = save_mission(tmp_path / "m2.plan", load_mission(wpl))
        _assert_items_same(load_mission(again).items[1:], mf.items[1:], tol=5e-7)


def test_first_index_not_zero_gets_a_blank_home():
    text = "QGC WPL 110\n1\t0\t3\t16\t0\t0\t0\t0\t-35.1\t149.2\t30\t1\n2\t0\t3\t21\t0\t0\t0\t0\t-35.2\t149.3\t0\t1\n"
    mf = parse_waypoints(text)
    assert [(it.seq, it.command) for it in mf.items] == [(0, 16), (1, 16), (2, 21)]
    assert (mf.items[0].x, mf.items[0].y, mf.items[0].z) == (0.0, 0.0, 0.0)
    assert (mf.items[1].x, mf.items[1].y, mf.items[1].z) == (-35.1, 149.2, 30.0)


def test_lenient_header_comments_spaces_and_crlf():
    text = "\ufeffQGC WPL 110 \r\n# a comment\r\n0 1 0 16 0 0 0 0 1.5 2.5 10 1\r\n\r\n1  0  3  16 0 0 0 0 1.6 2.6 20 1\r\n"
    mf = parse_waypoints(text)
    assert len(mf.items) == 2 and mf.items[1].z == 20.0


def test_plan_fence_and_rally_round_trip(tmp_path):
    items = [MissionItem(seq=0, command=16, frame=0, x=47.39, y=8.54, z=488.0),
             MissionItem(seq=1, command=22, frame=3, x=47.391, y=8.541, z=30.0)]
    square = [(47.390, 8.540), (47.392, 8.540), (47.392, 8.543), (47.390, 8.543)]
    fence = [MissionItem(seq=i, command=FENCE_POLYGON_INCLUSION, frame=0, param1=4.0, x=lat, y=lon,
                         mission_type=int(MissionType.FENCE)) for i, (lat, lon) in enumerate(square)]
    fence.append(MissionItem(seq=4, command=FENCE_CIRCLE_EXCLUSION, frame=0, param1=35.5, x=47.391, y=8.541,
                             mission_type=int(MissionType.FENCE)))
    rally = [MissionItem(seq=0, command=RALLY_POINT, frame=3, x=47.3915, y=8.5415, z=25.0,
                         mission_type=int(MissionType.RALLY))]
    mf = MissionFile(items=tuple(items), fence=tuple(fence), rally=tuple(rally), vehicle_type=2)
    out = save_mission(tmp_path / "f.plan", mf)
    raw = json.loads(out.read_text())
    assert raw["geoFence"]["polygons"] == [
        {"inclusion": True, "polygon": [list(v) for v in square], "version": 1}]
    assert raw["geoFence"]["circles"] == [
        {"circle": {"center": [47.391, 8.541], "radius": 35.5}, "inclusion": False, "version": 1}]
    assert raw["rallyPoints"]["points"] == [[47.3915, 8.5415, 25]]
    back = load_mission(out)
    _assert_items_same(back.fence, mf.fence)
    _assert_items_same(back.rally, mf.rally)
    assert back.vehicle_type == 2


COMPLEX_PLAN = """{
  "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
  "mission": {"version": 2, "firmwareType": 3, "vehicleType": 2, "cruiseSpeed": 15, "hoverSpeed": 5,
    "plannedHomePosition": [47.398, 8.545, 483.4],
    "items": [
      {"type": "SimpleItem", "command": 22, "frame": 3, "params": [0,0,0,null,47.398,8.545,50],
       "autoContinue": true, "doJumpId": 1},
      {"type": "ComplexItem", "complexItemType": "survey", "version": 5,
       "polygon": [[47.3979,8.5457],[47.3979,8.5462],[47.3974,8.5462]],
       "TransectStyleComplexItem": {"version": 1, "CameraCalc": {"DistanceToSurface": 50},
         "Items": [
           {"type":"SimpleItem","command":16,"frame":3,"params":[0,0,0,null,47.3977,8.5463,50],"autoContinue":true,"doJumpId":2},
           {"type":"SimpleItem","command":206,"frame":2,"params":[25,0,1,0,0,0,0],"autoContinue":true,"doJumpId":3},
           {"type":"SimpleItem","command":16,"frame":3,"params":[0,0,0,null,47.3978,8.5462,50],"autoContinue":true,"doJumpId":4}
         ]}},
      {"type": "ComplexItem", "complexItemType": "CorridorScan", "version": 3,
       "TransectStyleComplexItem": {"Items": [
           {"type":"SimpleItem","command":16,"frame":3,"params":[0,0,0,null,47.3990,8.5470,60],"autoContinue":true,"doJumpId":5}
       ]}},
      {"type": "SimpleItem", "command": 20, "frame": 2, "params": [0,0,0,0,0,0,0], "autoContinue": true, "doJumpId": 6}
    ]}
}"""


def test_complex_items_are_flattened_on_import():
    mf = parse_plan(COMPLEX_PLAN)
    assert [(it.seq, it.command) for it in mf.items] == [(0, 16), (1, 22), (2, 16), (3, 206), (4, 16), (5, 16), (6, 20)]
    assert math.isnan(mf.items[2].param4)
    assert (mf.items[3].param1, mf.items[3].param3) == (25.0, 1.0)
    assert (mf.items[5].x, mf.items[5].y, mf.items[5].z) == (47.3990, 8.5470, 60.0)
    assert mf.fence == () and mf.rally == ()


def test_survey_export_is_a_complex_item_with_items(tmp_path):
    home = MissionItem(seq=0, command=16, frame=0, x=47.0, y=8.0, z=400.0)
    body = [MissionItem(seq=1, command=22, frame=3, x=47.0, y=8.0, z=60.0),
            MissionItem(seq=2, command=16, frame=3, x=47.001, y=8.001, z=60.0),
            MissionItem(seq=3, command=206, frame=2, param1=25.0, param3=1.0),
            MissionItem(seq=4, command=16, frame=3, x=47.002, y=8.001, z=60.0),
            MissionItem(seq=5, command=16, frame=3, x=47.002, y=8.002, z=60.0),
            MissionItem(seq=6, command=206, frame=2, param1=0.0, param3=1.0),
            MissionItem(seq=7, command=20, frame=2)]
    survey = {"polygon_lonlat": [(8.0, 47.0), (8.003, 47.0), (8.003, 47.003)], "angle_deg": 90.0,
              "alt_m": 60.0, "trigger_distance_m": 25.0, "lane_spacing_m": 45.0, "camera_name": "SimCam 640",
              "focal_length_mm": 8.8, "sensor_width_mm": 13.2, "sensor_height_mm": 8.8,
              "image_width_px": 5472, "image_height_px": 3648, "front_overlap_pct": 75, "side_overlap_pct": 70}
    out = save_mission(tmp_path / "s.plan", [home] + body, survey=survey)
    raw = json.loads(out.read_text())
    kinds = [it["type"] for it in raw["mission"]["items"]]
    assert kinds == ["SimpleItem", "SimpleItem", "ComplexItem", "SimpleItem"]
    cx = raw["mission"]["items"][2]
    assert cx["complexItemType"] == "survey"
    assert cx["polygon"] == [[47.0, 8.0], [47.0, 8.003], [47.003, 8.003]]
    tsci = cx["TransectStyleComplexItem"]
    assert [it["command"] for it in tsci["Items"]] == [206, 16, 16, 206]
    assert tsci["CameraCalc"]["AdjustedFootprintFrontal"] == 25
    assert tsci["CameraCalc"]["AdjustedFootprintSide"] == 45
    assert tsci["CameraCalc"]["FocalLength"] == 8.8
    assert raw["mission"]["vehicleType"] == 2  # has a takeoff
    _assert_items_same(load_mission(out).items[1:], tuple(body))


def test_txt_extension_holding_a_plan_is_sniffed(tmp_path):
    p = tmp_path / "looks_like_text.txt"
    p.write_text(COMPLEX_PLAN)
    assert len(load_mission(p).items) == 7
    q = tmp_path / "mission.plan"
    q.write_text(format_waypoints(parse_plan(COMPLEX_PLAN)))
    assert len(load_mission(q).items) == 7


def test_plan_export_matches_qgroundcontrols_item_layout():
    for path in _plan_files():
        raw = json.loads(path.read_text())
        ours = json.loads(format_plan(load_mission(path)))
        assert ours["fileType"] == "Plan" and ours["version"] == 1 and ours["mission"]["version"] == 2
        for key in ("firmwareType", "vehicleType", "cruiseSpeed", "hoverSpeed", "plannedHomePosition"):
            assert ours["mission"][key] == raw["mission"][key], key
        assert ours["geoFence"] == raw["geoFence"] and ours["rallyPoints"] == raw["rallyPoints"]
        for mine, theirs in zip(ours["mission"]["items"], raw["mission"]["items"], strict=True):
            assert set(mine) == set(theirs), theirs["doJumpId"]
            for key in ("type", "command", "frame", "autoContinue", "doJumpId", "params"):
                assert mine[key] == theirs[key], (theirs["doJumpId"], key)
            if theirs.get("AltitudeMode") in (1, 2, 4):  # 3 = "calc above terrain": QGC keeps its own input
                assert (mine["Altitude"], mine["AltitudeMode"]) == (theirs["Altitude"], theirs["AltitudeMode"])
