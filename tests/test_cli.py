"""The top-level ``gcs`` command: help, sub-commands, and values with a leading minus sign."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest

from gcs.cli import COMMANDS, join_negative_values, main

REPO = pathlib.Path(__file__).resolve().parents[1]


def test_help_lists_every_sub_command() -> None:
    out = subprocess.run([sys.executable, "-m", "gcs", "--help"], capture_output=True, text=True,
                         cwd=REPO, timeout=60)
    assert out.returncode == 0
    for name in COMMANDS:
        assert f"    {name} " in out.stdout, name


def test_negative_values_join_their_option_and_nothing_else() -> None:
    assert join_negative_values(["route", "--start", "-3,4", "--goal", "5,6"]) == \
        ["route", "--start=-3,4", "--goal", "5,6"]
    assert join_negative_values(["x", "--json", "-v"]) == ["x", "--json", "-v"]
    assert join_negative_values(["x", "--a=-1", "-2"]) == ["x", "--a=-1", "-2"]


def test_southern_latitudes_can_be_typed_as_separate_words(tmp_path, capsys) -> None:
    roads = REPO / "missions" / "cmac_prior_roads.geojson"
    rc = main(["plan", "--roads", str(roads), "--start", "-35.36422557,149.16401965",
               "--goal", "-35.36368377,149.16657658", "--out", str(tmp_path), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["waypoints"] > 0 and summary["trigger_distance_m"] > 0
    assert (tmp_path / "survey.waypoints").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("argv", [["plan", "--roads", "nope.geojson", "--start", "1,2", "--goal", "1,2",
                                   "--out", "x"]])
def test_errors_end_in_one_line_that_names_the_file(argv, tmp_path) -> None:
    out = subprocess.run([sys.executable, "-m", "gcs", *argv], capture_output=True, text=True,
                         cwd=REPO, timeout=60)
    assert out.returncode != 0
    errors = [ln for ln in out.stderr.splitlines() if "error" in ln]
    assert len(errors) == 1 and "nope.geojson" in errors[0] and "not found" in errors[0]
    assert "Traceback" not in out.stderr


def test_example_settings_in_missions_load() -> None:
    from gcs.settings import load_settings

    s = load_settings(REPO / "missions" / "gcs.example.json")
    assert s.prior_roads == REPO / "missions" / "cmac_prior_roads.geojson" and s.prior_roads.is_file()
    assert s.rover_goal_lonlat == (149.16657658, -35.36368377)
