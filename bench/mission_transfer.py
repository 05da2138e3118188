"""Benchmark: mission upload + verify to ``sitl/`` over loopback TCP with packet loss.

For 100 and 500 items at 0, 10 and 30 % loss in both directions (sitl's ``--loss``), upload
with the bridge (streaming window, own resend timers, verify by download), then read the
mission back once more and compare item by item ("intact"). A naive client (answers each
MISSION_REQUEST once, no own timers, no window: what the pymavlink loop of protocol.md §8
does) runs in the same process on the same vehicles as the baseline (its own items, the
mission cleared before every run), capped at ``--cap`` s; the ratio compares upload times
(the naive client does not verify).

    python bench/mission_transfer.py                 # full table
    python bench/mission_transfer.py --sizes 100 --losses 0,0.3 --no-baseline
"""

from __future__ import annotations

import argparse
import asyncio
import math
import pathlib
import sys
import time

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from autopilot_bridge import MissionTransferError, TransferParams, connect, items_equal
from autopilot_bridge import mission_transfer as mt
from autopilot_bridge.types import MissionItem
from tests.helpers.sitl_proc import start_sitl

NAIVE = TransferParams(window=0, handshake_retry_s=1e3, min_retry_s=1e3, max_retry_s=1e3,
                       dup_suppress_s=0.0, fast_retransmit=False, max_restarts=0,
                       stall_timeout_s=12.0)


def make_items(n: int, home: tuple[float, float], alt0_m: float = 20.0) -> list[MissionItem]:
    """Home placeholder + waypoints around ``home`` (lat, lon)."""
    lat0, lon0 = home
    items = [MissionItem(seq=0, command=16, frame=0, x=lat0, y=lon0, z=584.0)]
    for k in range(1, n):
        items.append(MissionItem(seq=k, command=16, frame=3, param1=float(k % 4),
                                 x=lat0 + 1e-5 * (k % 50), y=lon0 + 1e-5 * (k // 50),
                                 z=alt0_m + k % 30))
    return items


async def _run_once(url: str, items, params: TransferParams, cap_s: float) -> dict:
    row: dict = {}
    async with await connect(url) as link:
        v = await link.wait_vehicle(timeout=15)
        await mt.clear(link, v.sysid)              # nothing of an earlier run may look intact
        await asyncio.sleep(0.3)                   # let late answers of earlier runs drain
        t0 = time.monotonic()
        try:
            async with asyncio.timeout(cap_s):
                if params is NAIVE:
                    up = mt.UploadMachine(items, target_system=v.sysid, params=params)
                    await mt.run_machine(link, up)
                    row.update(upload_s=time.monotonic() - t0, verify_s=float("nan"))
                else:
                    rep = await mt.upload(link, v.sysid, items, params=params)
                    row.update(upload_s=rep.upload_s, verify_s=rep.verify_s,
                               retransmits=rep.stats["retransmits"], attempts=rep.attempts)
            row["total_s"] = time.monotonic() - t0
        except (MissionTransferError, TimeoutError) as exc:
            row.update(total_s=float("nan"), error=type(exc).__name__)
        try:
            async with asyncio.timeout(60):
                got = await mt.download(link, v.sysid)
            row["intact"] = len(got) == len(items) and all(
                items_equal(a, b) for a, b in zip(items, got))
        except (MissionTransferError, TimeoutError):
            row["intact"] = False
    return row


def bench(sizes, losses, *, speedup: float, baseline: bool, cap_s: float, seed: int) -> list:
    rows = []
    for loss in losses:
        extra = ["--loss", str(loss), "--seed", str(seed)]
        with start_sitl("copter", speedup=speedup, extra=extra) as sim:
            for n in sizes:
                items = make_items(n, (-35.363261, 149.165230))
                r = asyncio.run(_run_once(sim.url, items, TransferParams(), cap_s=120.0))
                r.update(n=n, loss=loss, client="bridge")
                rows.append(r)
                print(_fmt(r), file=sys.stderr, flush=True)
                if baseline:
                    other = make_items(n, (-35.363261, 149.165230), alt0_m=55.0)
                    b = asyncio.run(_run_once(sim.url, other, NAIVE, cap_s=cap_s))
                    b.update(n=n, loss=loss, client="naive")
                    rows.append(b)
                    print(_fmt(b), file=sys.stderr, flush=True)
                    if "error" in b:            # vehicle still receiving: let its 8 s cancel run
                        time.sleep(9.0 / speedup)
    return rows


def _fmt(r: dict) -> str:
    def f(x):
        return "   -  " if math.isnan(x) else f"{x:6.2f}"
    err = r.get("error", "")
    return (f"{r['client']:6s} {r['n']:5d} {100 * r['loss']:5.0f} % {f(r.get('upload_s', float('nan')))}"
            f" {f(r.get('verify_s', float('nan')))} {f(r.get('total_s', float('nan')))}"
            f" {r.get('retransmits', '-')!s:>7} {'yes' if r['intact'] else 'NO':>6} {err}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100,500")
    ap.add_argument("--losses", default="0,0.1,0.3")
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cap", type=float, default=30.0, help="time cap of the naive baseline, s")
    ap.add_argument("--no-baseline", action="store_true")
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",")]
    losses = [float(s) for s in a.losses.split(",")]
    print(f"mission upload+verify to sitl copter over TCP, speedup {a.speedup:g}, loss both "
          "directions (sitl --loss); naive = answer each request once, capped at "
          f"{a.cap:g} s", file=sys.stderr)
    header = "client     n   loss  upload  verify   total  resent intact"
    print(header, file=sys.stderr)
    rows = bench(sizes, losses, speedup=a.speedup, baseline=not a.no_baseline, cap_s=a.cap,
                 seed=a.seed)
    print("\n| client | items | loss | upload s | verify s | total s | resent | intact | "
          "naive upload s / bridge upload s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ratio = ""
        if r["client"] == "bridge":
            nv = next((b for b in rows if b["client"] == "naive" and b["n"] == r["n"]
                       and b["loss"] == r["loss"]), None)
            if nv is not None:
                nt = nv.get("upload_s", float("nan"))
                ratio = (f"{nt / r['upload_s']:.1f}" if not math.isnan(nt) and r["upload_s"] > 0
                         else f"naive: {nv.get('error', 'failed')}")
        cells = [r["client"], r["n"], f"{100 * r['loss']:.0f} %",
                 *(f"{r.get(k, float('nan')):.2f}" for k in ("upload_s", "verify_s", "total_s")),
                 r.get("retransmits", "-"), "yes" if r["intact"] else "NO", ratio]
        print("| " + " | ".join(str(c) for c in cells) + " |")
    return 0 if all(r["intact"] for r in rows if r["client"] == "bridge") else 1


if __name__ == "__main__":
    raise SystemExit(main())
