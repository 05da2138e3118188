"""Fault suite: run whole-mission fault scenarios against sitl and print a table.

    python bench/faults.py                 # every scenario once; journal write cost
    python bench/faults.py --runs 3        # repeated (the loss rows with other fault seeds)
    python bench/faults.py --only kill,cut # some rows: kill, loss10, loss1, cut, reboot, gcs2
    python bench/faults.py --journal-only  # only the journal write cost (seconds)

Rows: kill -9 of ``gcs run`` at six points (tests/reliability/test_kill_resume.py), and the link
faults of tests/reliability/test_link_faults.py (30 % loss + 5 % dup + 5 % reorder on both links
at speedup 10 and 1, a 20 s copter link cut through a relay, a forced rover reboot mid-drive, a
second GCS stalling the rover's mission then uploading its own), each with its test's checks.

Columns: fault, runs, survived (every check of the scenario's test held), mission items lost (kill
rows: re-verifications that found the vehicle's mission different from the journal's after a
restart; link rows: items of the journal's last survey and route that the vehicles did not hold
at the end, read back over SERIAL1), images lost (files in the images folder missing from the
journal, or in it twice; must be 0), recovery time (s, median and max; kill: kill -> the restarted
daemon has resumed; cut: link back -> survey re-verified; reboot: reboot command -> rover armed in
AUTO again; second GCS: it lets go -> route uploaded and verified; loss: none).

The journal write cost compares ``synchronous=FULL`` (the daemon's choice) with ``NORMAL`` in the
same process, on the same file system, with frame rows of the size the daemon writes.
"""
from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import tempfile
import time

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def journal_cost(n: int = 200) -> list[tuple[str, float, float]]:
    """Mean and p95 ms per record_frame for FULL and NORMAL."""
    from gcs.journal import Journal

    rows = []
    placement = {"tag": {"lat_deg": -35.36, "lon_deg": 149.16}, "result": {"H": [[1.0] * 3] * 3, "pad": "x" * 3000}}
    links = bytes(20_000)
    for sync in ("FULL", "NORMAL"):
        with tempfile.TemporaryDirectory(dir=REPO) as d:
            j = Journal.open(pathlib.Path(d) / "state.sqlite", synchronous=sync)
            ts = []
            for i in range(n):
                t0 = time.perf_counter()
                j.record_frame(f"IMG_{i:05d}.jpg", "registered", placement=placement, links=links)
                ts.append((time.perf_counter() - t0) * 1000)
            j.close()
        ts.sort()
        rows.append((sync, statistics.mean(ts), ts[int(0.95 * (len(ts) - 1))]))
    return rows


def kill_resume_run(tmp: pathlib.Path) -> dict:
    """One kill -9 scenario (six kills); the figures of the table."""
    from tests.reliability.harness import image_names, journal_frames, journal_notes
    from tests.reliability.test_kill_resume import run_with_kills

    try:
        res = run_with_kills(tmp, timeout_s=240.0)
    except AssertionError as exc:
        return {"survived": False, "error": str(exc).splitlines()[0], "images_lost": None, "items_lost": None,
                "recovery_s": []}
    names = [n for n, _ in journal_frames(res["out"])]
    lost = len(set(image_names(res["images"])) - set(names)) + (len(names) - len(set(names)))
    notes = journal_notes(res["out"])
    # a mission found different on the vehicle after a restart would have lost items: count those notes
    differs = sum("differs from the one uploaded" in n for n in notes)
    return {"survived": lost == 0 and differs == 0, "images_lost": lost, "items_lost": differs,
            "recovery_s": [r[2] for r in res["recoveries"]]}


def _link_recovery(key: str, res: dict) -> float | None:
    from tests.reliability.link_scenarios import CUT_S, first_note_after

    m, seen = res["marks"], res["seen"]
    if key == "cut":
        return first_note_after(res, m["cut"] + CUT_S, lambda n: "copter mission verified (link regained)" in n)
    if key == "reboot":
        return seen["rover_driving_again"] - m["reboot"] if "rover_driving_again" in seen else None
    if key == "gcs2":
        return first_note_after(res, m["release"], lambda n: n.startswith("rover route uploaded"))
    return None


def link_run(key: str, tmp: pathlib.Path, i: int) -> dict:
    """One link-fault scenario (the test's run and checks); the figures of the table."""
    from tests.reliability import link_scenarios as ls

    run, check = {
        "loss10": (lambda t: ls.run_loss(t, speedup=10, seed=7 + i), ls.check_loss),
        "loss1": (lambda t: ls.run_loss(t, speedup=1, seed=7 + i), ls.check_loss),
        "cut": (ls.run_cut, ls.check_cut),
        "reboot": (ls.run_reboot, ls.check_reboot),
        "gcs2": (ls.run_second_gcs, ls.check_second_gcs),
    }[key]
    try:
        res = run(tmp)
    except AssertionError as exc:
        return {"survived": False, "error": str(exc).splitlines()[0][:300], "images_lost": None, "items_lost": None,
                "recovery_s": []}
    out = {"images_lost": res["images_lost"], "items_lost": sum(v or 0 for v in res["items_lost"].values()),
           "wall_s": round(res["wall_s"], 1)}
    try:
        check(res)
        out["survived"] = True
    except AssertionError as exc:
        out.update(survived=False, error=str(exc).splitlines()[0][:300])
    rec = _link_recovery(key, res)
    out["recovery_s"] = [rec] if rec is not None else []
    return out


#: key -> row label, for --only.
ROWS = {"kill": "kill -9 x6 + restart (gcs run)", "loss10": "30% loss+5% dup+5% reord, x10",
        "loss1": "30% loss+5% dup+5% reord, x1", "cut": "copter link cut 20 s (relay)",
        "reboot": "rover forced reboot mid-drive", "gcs2": "2nd GCS stalls, then own mission"}


def _row(label: str, results: list[dict]) -> str:
    rec = [t for r in results for t in r["recovery_s"]]
    surv = sum(r["survived"] for r in results)
    items = sum(r["items_lost"] or 0 for r in results)
    imgs = sum(r["images_lost"] or 0 for r in results)
    rtxt = f"{statistics.median(rec):.1f} (max {max(rec):.1f})" if rec else "-"
    return f"{label:<34} {len(results):>4} {surv:>8} {items:>10} {imgs:>11} {rtxt:>16}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--journal-only", action="store_true")
    ap.add_argument("--only", default=",".join(ROWS), help=f"comma-separated rows of {', '.join(ROWS)}")
    args = ap.parse_args(argv)
    keys = [k for k in args.only.split(",") if k]
    if unknown := [k for k in keys if k not in ROWS]:
        ap.error(f"--only: unknown rows {unknown}; known: {', '.join(ROWS)}")
    print("journal write cost per frame row (ms)")
    print(f"{'synchronous':<12} {'mean':>8} {'p95':>8}")
    for sync, mean, p95 in journal_cost():
        print(f"{sync:<12} {mean:8.2f} {p95:8.2f}")
    if args.journal_only:
        return 0
    table = {}
    for key in keys:
        table[key] = []
        for i in range(args.runs):
            with tempfile.TemporaryDirectory(prefix=f"faults-{key}-") as d:
                r = kill_resume_run(pathlib.Path(d)) if key == "kill" else link_run(key, pathlib.Path(d), i)
            table[key].append(r)
            print(f"{key} run {i + 1}: {r}", file=sys.stderr, flush=True)
    print()
    print(f"{'fault':<34} {'runs':>4} {'survived':>8} {'items lost':>10} {'images lost':>11} {'recovery s':>16}")
    for key, results in table.items():
        print(_row(ROWS[key], results))
    ok = all(r["survived"] and not r["images_lost"] for rs in table.values() for r in rs)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
