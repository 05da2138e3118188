"""``gcs demo`` ends on a few human lines on stdout; ``demo_summary.json`` keeps the whole record."""

from __future__ import annotations

import json
import pathlib
import time
import types

from gcs.commands import demo
from gcs.commands.demo_checks import summary_text
from gcs.store import PipelineStatus

#: The record of a real ``gcs demo`` run (seed 6301) whose rover reached the goal through a
#: blockage and off the road, its track cut to its first 400 points (and track_samples with it).
REAL = pathlib.Path(__file__).parent / "data" / "demo_summary_blockage.json"


def _real() -> dict:
    return json.loads(REAL.read_text())


def _run_report(out: pathlib.Path, summary: dict) -> None:
    """``gcs demo``'s closing step on the figures of a real run (the daemon and observer as it leaves them)."""
    figures = {k: v for k, v in summary.items()
               if k not in ("reached_goal", "timed_out", "stuck_reason", "blockages_crossed", "track_samples",
                            "wall_s", "pipeline", "track_lonlat", "track_t_s")}
    snapshot = types.SimpleNamespace(pipeline=PipelineStatus(**summary["pipeline"]))
    progress = types.SimpleNamespace(daemon=types.SimpleNamespace(store=types.SimpleNamespace(snapshot=snapshot)),
                                     reached=summary["reached_goal"], timed_out=summary["timed_out"],
                                     stuck_reason=summary["stuck_reason"], t0=time.monotonic() - summary["wall_s"])
    track = [tuple(p) for p in summary["track_lonlat"]]
    observer = types.SimpleNamespace(samples=[(t, lon, lat) for t, (lon, lat) in zip(summary["track_t_s"], track)])
    for name in ("mosaic.png", "route.geojson", "roads_overlay.png"):
        (out / name).write_bytes(b"x")
    demo._report(out, progress, summary["blockages_crossed"], track, observer, figures)


def test_the_demo_prints_a_short_summary_and_writes_the_full_record(tmp_path, capsys) -> None:
    summary = _real()
    _run_report(tmp_path, summary)
    stdout = capsys.readouterr().out
    lines = stdout.strip().splitlines()
    assert len(lines) <= 8 and len(stdout) < 1500, stdout
    assert lines[0] == ("gcs demo FAILED: the rover drove through 1 blockage(s); the rover left the road "
                        "(it did reach the goal)")
    assert "blockages crossed: trees #3" in stdout
    assert "4.5 % of the 2021 m track more than 3 m off the true road surface" in stdout and "LEFT THE ROAD" in stdout
    assert "time to goal 1918 s" in stdout and "oracle 591 s" in stdout and "x3.24" in stdout
    assert f"outputs in {tmp_path}: mosaic.png, roads_overlay.png, route.geojson" in stdout
    assert f"full record (figures, track): {tmp_path / 'demo_summary.json'}" in stdout
    assert "track_lonlat" not in stdout and f"{summary['track_lonlat'][7][0]:.8f}"[:12] not in stdout
    # the record on disk: every figure and the whole track, as before
    record = json.loads((tmp_path / "demo_summary.json").read_text())
    assert record["track_lonlat"] == summary["track_lonlat"] and record["track_t_s"] == summary["track_t_s"]
    assert record.pop("wall_s") == summary.pop("wall_s")
    # the pipeline as the daemon now publishes it: the fields the real run had, and those added since
    # (the image-to-map latency, frames placed without road detection), unknown in that run
    added = {k: record["pipeline"].pop(k) for k in set(record["pipeline"]) - set(summary["pipeline"])}
    assert added == {"image_latency_p50_s": None, "image_latency_p95_s": None, "roads_skipped_redundant": 0}
    assert record == summary


def test_summary_of_a_passed_run_and_of_runs_that_did_not_reach_the_goal() -> None:
    record = pathlib.Path("/out/gcs/demo_summary.json")
    passed = {**_real(), "reached_goal": True, "blockages_crossed": [], "left_road": False, "failures": [],
              "track_off_road_share": 0.0, "track_max_excursion_m": 0.4}
    text = summary_text(passed, record, ["/out/gcs/mosaic.png", "/elsewhere/x.geojson"])
    assert text.splitlines()[0] == "gcs demo PASSED: the rover reached the goal, crossed no blockage and stayed on the road"
    assert "blockages crossed: none" in text and "the rover stayed on the road" in text
    assert "outputs in /out/gcs: mosaic.png, /elsewhere/x.geojson" in text

    stuck = {**passed, "reached_goal": False, "failures": ["the rover did not reach the goal"],
             "stuck_reason": "the goal is not reachable on the mapped roads and nothing is left to survey",
             "time_to_goal_s": None, "time_ratio": None}
    assert summary_text(stuck, record, []).splitlines()[0] == (
        "gcs demo FAILED: the rover did not reach the goal: the goal is not reachable on the mapped roads and "
        "nothing is left to survey")
    late = {**stuck, "stuck_reason": None, "timed_out": True}
    assert summary_text(late, record, []).splitlines()[0] == "gcs demo FAILED: the rover did not reach the goal before the timeout"
    # a world without truth files: the checks that could not run say so
    bare = {k: v for k, v in late.items() if not k.startswith(("track_", "left_road", "time_"))}
    text = summary_text({**bare, "blockages_crossed": None}, record, [])
    assert "blockages crossed: not checked" in text and "road check: not run" in text and "time to goal" not in text
    assert "outputs in /out/gcs (none found)" in text
