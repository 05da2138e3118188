#!/usr/bin/env python3
"""How long a freshly booted vehicle keeps refusing to arm, and what the bridge does meanwhile.

Per seed it starts ``python -m sitl copter`` (and, with ``ARDUPILOT_DIR`` set, real
``arducopter`` once as the peer), connects the bridge at once, switches to GUIDED and calls
``Vehicle.arm_when_ready``; it prints the wall and simulated time to armed, the number of
arm commands sent and the distinct reasons the vehicle gave, at each speedup.

Usage::

    python bench/arming.py --seeds 5 --speedups 1,10
"""

from __future__ import annotations

import argparse
import asyncio
import pathlib
import sys
import tempfile
import time

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from autopilot_bridge import connect
from tests.sitl.ardupilot import ardupilot_dir, start_vehicle


async def _one(url: str) -> dict:
    async with await connect(url) as link:
        v = await link.wait_vehicle(timeout=30)
        await v.request_telemetry(5)
        await v.set_message_rate("SYSTEM_TIME", 5)
        await v.set_mode("GUIDED")
        reasons: list[str] = []
        sent = 0
        start_sim = None
        async for m in v.messages("SYSTEM_TIME"):
            start_sim = m.time_boot_ms / 1000.0
            break
        t0 = time.monotonic()

        def seen(reason: str) -> None:
            reasons.append(reason)

        async def count() -> None:
            nonlocal sent
            async for _ in v.messages("COMMAND_ACK"):
                sent += 1

        counter = asyncio.create_task(count())
        await v.arm_when_ready(timeout_s=300, on_wait=seen)
        wall = time.monotonic() - t0
        counter.cancel()
        sim = None
        async for m in v.messages("SYSTEM_TIME"):
            sim = m.time_boot_ms / 1000.0
            break
        await v.disarm()
    return {"wall_s": wall, "sim_armed_s": sim, "sim_connected_s": start_sim, "acks": sent,
            "reasons": reasons}


def _row(backend: str, seed: int | str, speedup: float, r: dict) -> str:
    why = " | ".join(dict.fromkeys(x.split(";")[0] for x in r["reasons"]))
    return (f"{backend:9s} {seed!s:>5} {speedup:>7g} {r['wall_s']:8.1f} {r['sim_armed_s']:9.1f} "
            f"{r['acks']:5d}  {why}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--speedups", default="10", help="comma-separated, e.g. 1,10")
    args = ap.parse_args()
    speedups = [float(x) for x in args.speedups.split(",")]
    print(f"{'backend':9s} {'seed':>5} {'speedup':>7} {'wall_s':>8} {'sim_armed':>9} {'acks':>5}  reasons")
    with tempfile.TemporaryDirectory() as tmp:
        for speedup in speedups:
            for seed in range(args.seeds):
                with start_vehicle("sitl", "copter", pathlib.Path(tmp), speedup=speedup,
                                   sitl_args=["--seed", str(seed)]) as veh:
                    print(_row("sitl", seed, speedup, asyncio.run(_one(veh.url))), flush=True)
            if ardupilot_dir() is not None:
                with start_vehicle("ardupilot", "copter", pathlib.Path(tmp), speedup=speedup) as veh:
                    print(_row("ardupilot", "-", speedup, asyncio.run(_one(veh.url))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
