"""Settings: typed, validated, loaded from JSON with errors naming the setting and the file."""

from __future__ import annotations

import json
import pathlib

import pytest

from gcs.settings import Settings, SettingsError, load_settings


def test_defaults_and_coercion():
    s = Settings()
    assert s.copter_url == "tcp:127.0.0.1:5760" and s.rover_url == "tcp:127.0.0.1:5770"
    s = Settings.from_mapping({"images_dir": "imgs", "rover_goal_lonlat": [149.17, -35.36], "api_port": 0,
                               "survey_alt_m": 50})
    assert s.images_dir == pathlib.Path("imgs") and s.rover_goal_lonlat == (149.17, -35.36)
    assert isinstance(s.survey_alt_m, float) and s.api_port == 0
    assert Settings.from_mapping(s.as_dict()) == s
    assert s.replace(copter_url=None).copter_url is None


@pytest.mark.parametrize(
    ("data", "field", "words"),
    [
        ({"api_port": "8080"}, "api_port", "integer"),
        ({"api_port": 70000}, "api_port", "0..65535"),
        ({"survey_alt_m": 0}, "survey_alt_m", "> 0"),
        ({"overlap": 60}, "overlap", "fraction"),
        ({"rover_goal_lonlat": [1.0]}, "rover_goal_lonlat", "[lon, lat]"),
        ({"rover_goal_lonlat": [-35.3, 149.1]}, "rover_goal_lonlat", "(lon, lat)"),
        ({"fly_survey": "yes"}, "fly_survey", "true/false"),
        ({"out_dir": None}, "out_dir", "null"),
        ({"copter_port": 5760}, "copter_port", "unknown setting"),
    ],
)
def test_invalid_values_name_the_setting(data, field, words):
    with pytest.raises(SettingsError) as info:
        Settings.from_mapping(data, source="gcs.json")
    assert info.value.field == field
    assert words in str(info.value) and "gcs.json" in str(info.value)


def test_load_settings_resolves_paths_relative_to_the_file(tmp_path):
    cfg = tmp_path / "conf" / "gcs.json"
    cfg.parent.mkdir()
    cfg.write_text(json.dumps({"images_dir": "imgs", "out_dir": "/abs/out", "prior_roads": "roads.geojson"}))
    s = load_settings(cfg, api_port=0)
    assert s.images_dir == cfg.parent / "imgs" and s.out_dir == pathlib.Path("/abs/out")
    assert s.prior_roads == cfg.parent / "roads.geojson" and s.api_port == 0
    bad = tmp_path / "bad.json"
    bad.write_text('{"api_port": 1,\n  "x": }')
    with pytest.raises(SettingsError) as info:
        load_settings(bad)
    assert info.value.field == "json" and "line 2" in str(info.value)
    with pytest.raises(SettingsError) as info:
        load_settings(tmp_path / "missing.json")
    assert info.value.field == "file"


def test_settings_for_a_sitl_world(tmp_path):
    from sitl.world import generate_world

    meta = generate_world(tmp_path / "w", seed=0, size_m=(300, 200), gsd_m=0.5)
    s = Settings.for_world(tmp_path / "w", api_port=0, images_dir=str(tmp_path / "imgs"))
    assert s.rover_start_lonlat == (meta["rover_start"]["lon_deg"], meta["rover_start"]["lat_deg"])
    assert s.rover_goal_lonlat == (meta["rover_goal"]["lon_deg"], meta["rover_goal"]["lat_deg"])
    assert s.prior_roads == tmp_path / "w" / "prior_roads.geojson" and s.api_port == 0
    with pytest.raises(SettingsError) as info:
        Settings.for_world(tmp_path / "nowhere")
    assert info.value.field == "world" and "world.json" in str(info.value)
