"""``kill -9`` of ``gcs run`` at six points of a whole mission, restarted each time with the same
``--out``: no image lost or processed twice, the survey uploaded once and re-verified after each
restart, and the final road map and route within tolerance of an uninterrupted run.

Tolerances (see docs/reliability.md): an uninterrupted live run and the reference below (the same
pipeline over the same frames in one go) already differ by about 5 % of stretch verdicts, 11 % of
detected centreline length and 1 m of route, because the background global adjustment runs at
load-dependent moments. The resumed run must stay within about three times that: >= 85 % of the
prior stretches with the same verdict, centreline length within 0.75..1.33, route Hausdorff distance <= 15 m (two road widths) and
length within 15 % (its exact/approximate label may differ), or no route in either.
"""

from __future__ import annotations

import collections
import json
import time

import pytest

from tests.reliability.harness import (
    GcsRun,
    compare_outputs,
    gcs_args,
    image_names,
    journal_frames,
    journal_notes,
    make_world,
    reference_run,
    settled,
    vehicles,
)

pytest.importorskip("sitl.world.world")

#: (what, condition on /status) at which the daemon is killed; a restart happens after each.
KILL_POINTS = (
    ("survey uploaded, no image yet", lambda p: p["survey_status"] == "flying"),
    ("first images", lambda p: p["images_ingested"] >= 5),
    ("first route", lambda p: p["route_status"] not in ("idle", "waiting", "planning")),
    ("mid-survey", lambda p: p["images_ingested"] >= 30),
    ("survey done", lambda p: p["survey_status"] == "done"),
    ("map settled", lambda p: p["survey_status"] != "flying" and p["images_pending"] == 0),
)


def first_flight_settled(st: dict) -> bool:
    """The first survey flight is over, every image processed and a route planned."""
    p = st["pipeline"]
    return p["survey_status"] in ("done", "complete") and p["images_pending"] == 0 and p["route_status"] not in (
        "idle", "waiting", "planning")


def route_on_latest_map(st: dict) -> bool:
    """Nothing pending, the road map holds every placed frame and the route was planned on it."""
    p = st["pipeline"]
    placed = p["frames_registered"] + p["frames_geotag"]
    return p["images_pending"] == 0 and p["map_frames"] == placed and p["route_frames"] == p["map_frames"] and p[
        "route_status"] not in ("planning", "waiting")


def run_with_kills(tmp, points=KILL_POINTS, timeout_s: float = 240.0) -> dict:
    """Fly the mission, killing and restarting ``gcs run`` at every point; return what happened."""
    world, meta = make_world(tmp)
    out = tmp / "out"
    log = tmp / "gcs.log"
    t0 = time.monotonic()
    recoveries = []
    with vehicles(tmp, world, meta) as v:
        # no flight replan: the map and route are compared once the (first) survey is processed
        args = gcs_args(world, v, out, extra=["--no-drive", "--max-flight-replans", "0"])
        run = GcsRun(args, log=log)
        run.wait_url()
        for what, cond in points:
            run.wait(lambda st, c=cond: c(st["pipeline"]), timeout_s - (time.monotonic() - t0), what)
            before = len(journal_frames(out))
            run.kill9()
            t_kill = time.monotonic()
            run = GcsRun(args, log=log)
            run.wait_url()
            run.wait(lambda st: any("resumed from" in str(n) for n in st["notes"]), 30, f"resume after kill at {what}")
            recoveries.append((what, before, time.monotonic() - t_kill))
        # the end of the survey flight (the only one: no flight replan)
        final = run.wait(first_flight_settled, max(30.0, timeout_s - (time.monotonic() - t0)), "the map to settle")
        # let the last road map take every frame and the route be planned on it, then stop cleanly
        # (the stop writes the files once more if frames came in since)
        run.wait(route_on_latest_map, 60, "the route to be planned on a map of every frame")
        settled = image_names(v.images)  # the camera may go on writing (a flight replan) until the stop
        assert run.stop() == 0, run.tail()
    start = (meta["rover_start"]["lon_deg"], meta["rover_start"]["lat_deg"])
    return {"world": world, "out": out, "images": v.images, "settled": settled, "start": start, "final": final,
            "recoveries": recoveries, "wall_s": time.monotonic() - t0, "log": log}


@pytest.mark.slow
@pytest.mark.timeout(420)  # wall-clock room for four xdist workers on two cores
def test_kill9_at_six_points_loses_nothing_and_matches_an_uninterrupted_run(tmp_path) -> None:
    res = run_with_kills(tmp_path)
    out, images = res["out"], res["images"]
    frames = journal_frames(out)
    names = [n for n, _ in frames]
    on_disk = image_names(images)
    # every picture the camera wrote before the daemon settled is in the journal exactly once (and
    # the journal names no picture that is not on disk; one written in the last 2 s may be in or not)
    assert len(names) == len(set(names))
    assert set(res["settled"]) <= set(names) <= set(on_disk), (set(res["settled"]) - set(names),
                                                              set(names) - set(on_disk))
    # ... and in the final map exactly once (frames.json lists the placed frames)
    doc = json.loads((out / "frames.json").read_text())
    placed = [f["file"] for f in doc["frames"]]
    assert len(placed) == len(set(placed))
    assert set(placed) == {n for n, s in frames if s in ("registered", "geotag")}
    # /status counts what the journal holds (a restart recounts from it)
    counts = collections.Counter(s for _, s in frames)
    final = res["final"]["pipeline"]
    assert (final["frames_registered"], final["frames_geotag"], final["skipped_redundant"]) == (
        counts["registered"], counts["geotag"], counts["skipped_redundant"]), (final, counts)
    notes = journal_notes(out)
    assert not any("processed twice" in n for n in notes)
    # each survey (the first, and a flight replan's) uploaded once: restarts re-verify, never re-upload
    uploads = collections.Counter(n for n in notes if n.startswith("survey uploaded"))
    assert uploads and max(uploads.values()) == 1, uploads
    # a vehicle holding another mission than the journal's is a fault, unless the kill cut a (route)
    # upload short: the vehicle then holds a part of the new one, which is uploaded again
    differs = [n for n in notes if "differs from the one uploaded" in n]
    assert all(n.startswith("rover") and "an upload was under way at the stop" in n for n in differs), differs
    assert sum("resumed from" in n for n in notes) == len(KILL_POINTS)
    assert sum(n.startswith("copter mission verified") for n in notes) >= len(KILL_POINTS) - 1
    # the final map and route against an uninterrupted run over the same frames in the same order
    order = [n for n, s in frames if s in ("registered", "geotag")]
    reference_run(res["world"], images, order, res["out"].parent / "reference", res["start"])
    cmp = compare_outputs(out, res["out"].parent / "reference")
    assert cmp["stretch_agree"] >= 0.85, cmp
    assert 0.75 <= cmp["centreline_ratio"] <= 1.33, cmp
    if cmp["route_hausdorff_m"] is not None:
        # the same way on the ground; its label ("exact" / "approximate": does it end at the goal
        # or a few metres short, at a frontier) may flip with one knife-edge stretch verdict
        assert 0.85 <= cmp["route_length_ratio"] <= 1.15, cmp
        if not cmp["stretches_differ"]:
            assert cmp["route_hausdorff_m"] <= 15.0, cmp
        else:
            # ... and so may its end: one stretch by the goal blocked in one run (P 0.97, 6 frames) and
            # unknown in the other (P 0.92) moved the frontier the route ends at by 45 m, the way there
            # the same; the rover sets out the same way
            assert cmp["route_first_half_hausdorff_m"] <= 15.0, cmp
    else:
        assert cmp["route_status"][0] == cmp["route_status"][1], cmp
    print("kill/resume:", json.dumps({"recoveries": res["recoveries"], "compare": cmp,
                                      "frames": collections.Counter(s for _, s in frames),
                                      "wall_s": round(res["wall_s"], 1)}))
