"""Malformed mission files give a MissionFileError naming the file, the line and the field."""

from __future__ import annotations

import json

import pytest

from autopilot_bridge.missionfile import MissionFileError, load_mission, save_mission
from autopilot_bridge.types import MissionItem

GOOD_WPL = (
    "QGC WPL 110\n"
    "0\t1\t0\t16\t0\t0\t0\t0\t-35.3632620\t149.1652370\t584.090000\t1\n"
    "1\t0\t3\t22\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t20.000000\t1\n"
    "2\t0\t3\t16\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t-35.36\t149.16\t20.000000\t1\n"
)

GOOD_PLAN = {
    "fileType": "Plan",
    "version": 1,
    "groundStation": "QGroundControl",
    "geoFence": {"circles": [], "polygons": [], "version": 2},
    "rallyPoints": {"points": [], "version": 2},
    "mission": {
        "version": 2,
        "firmwareType": 3,
        "vehicleType": 10,
        "plannedHomePosition": [-35.363261, 149.16523, 584.0],
        "items": [
            {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True, "doJumpId": 1,
             "params": [0, 0, 0, None, -35.36, 149.16, 0]},
            {"type": "SimpleItem", "command": 20, "frame": 2, "autoContinue": True, "doJumpId": 2,
             "params": [0, 0, 0, 0, 0, 0, 0]},
        ],
    },
}


def _err(tmp_path, name: str, text: str) -> MissionFileError:
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(MissionFileError) as info:
        load_mission(p)
    e = info.value
    assert e.path == str(p)
    assert str(p) in str(e) and e.field in str(e)
    if e.line is not None:
        assert f"{p}:{e.line}:" in str(e)
    return e


def test_good_inputs_load(tmp_path):
    (tmp_path / "a.waypoints").write_text(GOOD_WPL)
    (tmp_path / "a.plan").write_text(json.dumps(GOOD_PLAN, indent=4))
    assert len(load_mission(tmp_path / "a.waypoints").items) == 3
    assert len(load_mission(tmp_path / "a.plan").items) == 3


def test_bad_header(tmp_path):
    e = _err(tmp_path, "x.waypoints", GOOD_WPL.replace("QGC WPL 110", "MISSION 1"))
    assert (e.line, e.field) == (1, "header")
    e = _err(tmp_path, "empty.waypoints", "")
    assert (e.line, e.field) == (1, "header")


def test_wrong_field_count(tmp_path):
    lines = GOOD_WPL.splitlines()
    lines[2] = "\t".join(lines[2].split("\t")[:11])
    e = _err(tmp_path, "x.waypoints", "\n".join(lines) + "\n")
    assert (e.line, e.field) == (3, "field count")
    assert "found 11" in e.message


def test_non_numeric_field(tmp_path):
    lines = GOOD_WPL.splitlines()
    row = lines[3].split("\t")
    row[8] = "-35,36"  # a locale's decimal comma in the latitude
    lines[3] = "\t".join(row)
    e = _err(tmp_path, "x.waypoints", "\n".join(lines) + "\n")
    assert (e.line, e.field) == (4, "9 (x/lat)")
    assert "'-35,36'" in e.message
    row = GOOD_WPL.splitlines()[2].split("\t")
    row[3] = "TAKEOFF"
    e = _err(tmp_path, "y.txt", "QGC WPL 110\n" + "\t".join(row) + "\n")
    assert (e.line, e.field) == (2, "4 (command)")


def test_truncated_json(tmp_path):
    text = json.dumps(GOOD_PLAN, indent=4)
    cut = text[: text.index('"rallyPoints"') + 5]
    e = _err(tmp_path, "t.plan", cut)
    assert e.field == "json"
    assert e.line == cut.count("\n") + 1


def _mutated_plan_text(mutate) -> str:
    plan = json.loads(json.dumps(GOOD_PLAN))
    mutate(plan)
    return json.dumps(plan, indent=4)


def _line_of(text: str, needle: str, nth: int = 0) -> int:
    pos = -1
    for _ in range(nth + 1):
        pos = text.index(needle, pos + 1)
    return text.count("\n", 0, pos) + 1


def test_missing_keys(tmp_path):
    text = _mutated_plan_text(lambda p: p["mission"].pop("plannedHomePosition"))
    e = _err(tmp_path, "h.plan", text)
    assert e.field == "mission.plannedHomePosition"
    assert e.line == _line_of(text, '"mission"')  # the object that lacks the key starts here

    text = _mutated_plan_text(lambda p: p["mission"]["items"][1].pop("params"))
    e = _err(tmp_path, "p.plan", text)
    assert e.field == "mission.items[1].params"
    assert e.line == _line_of(text, '"type": "SimpleItem"', 1) - 1  # the item's opening brace

    text = _mutated_plan_text(lambda p: p.pop("mission"))
    e = _err(tmp_path, "m.plan", text)
    assert (e.field, e.line) == ("mission", 1)

    text = _mutated_plan_text(lambda p: p.pop("fileType"))
    assert _err(tmp_path, "f.plan", text).field == "fileType"


def test_wrong_types_and_shapes(tmp_path):
    text = _mutated_plan_text(lambda p: p["mission"]["items"][0]["params"].__setitem__(4, "north"))
    e = _err(tmp_path, "a.plan", text)
    assert e.field == "mission.items[0].params[4]" and "'north'" in e.message
    assert e.line == _line_of(text, '"params"')

    text = _mutated_plan_text(lambda p: p["mission"]["items"][0]["params"].pop())
    e = _err(tmp_path, "b.plan", text)
    assert e.field == "mission.items[0].params" and "found 6" in e.message

    text = _mutated_plan_text(lambda p: p["mission"]["items"][0].__setitem__("type", "Fancy"))
    assert _err(tmp_path, "c.plan", text).field == "mission.items[0].type"

    text = _mutated_plan_text(
        lambda p: p["mission"]["items"].insert(1, {"type": "ComplexItem", "complexItemType": "StructureScan"}))
    e = _err(tmp_path, "d.plan", text)
    assert e.field == "mission.items[1].TransectStyleComplexItem.Items"


def test_unknown_content_and_extension(tmp_path):
    e = _err(tmp_path, "notes.txt", "hello\nworld\n")
    assert (e.line, e.field) == (1, "header")
    with pytest.raises(MissionFileError) as info:
        save_mission(tmp_path / "m.kml", [MissionItem(seq=0, command=16)])
    assert info.value.field == "extension" and "m.kml" in str(info.value)
    with pytest.raises(MissionFileError) as info:
        load_mission(tmp_path / "missing.waypoints")
    assert info.value.field == "file"
