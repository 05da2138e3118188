"""``gcs demo --copters N --rovers M``: the mission with a fleet, on the built-in simulation.

The world (``python -m sitl world --copters N --rovers M``) gives every copter a home (40 m apart) and
every rover a start and a goal with a blockage on the prior network's way between them. Each copter
is its own ``python -m sitl copter`` with its own camera folder, each rover its own ``python -m sitl
rover``; the daemon runs them all (:mod:`gcs.fleet`). The demo ends when every rover is at its goal,
when nothing is left to survey for those that are not, or at ``--timeout-s``.

Checked against the world's truth, never shown to the daemon, per rover: blockages crossed, the road
left (:mod:`gcs.commands.demo_checks`), its time to goal against its oracle; for the fleet: the time
until every rover is at its goal against the slowest oracle, the closest two rovers ever came (< 3 m
fails) and the closest two copters came within one altitude band (< 30 m fails), from every vehicle's
own GLOBAL_POSITION_INT on its SERIAL1.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import pathlib
import sys
import time
from typing import Any

from gcs.commands.demo_checks import exit_code, failures, road_fields
from gcs.commands.demo_track import RoverObserver, haversine_m, time_figures

__all__ = ["BAND_M", "COPTER_SEPARATION_M", "ROVER_SEPARATION_M", "closest_approach", "run_fleet"]

#: Two rovers must never come closer than this (issue 22).
ROVER_SEPARATION_M = 3.0
#: ... nor two copters in one altitude band (within ``BAND_M`` of height of each other).
COPTER_SEPARATION_M = 30.0
BAND_M = 5.0


def closest_approach(a: RoverObserver, b: RoverObserver, *, band_m: float | None = None,
                     max_dt_s: float = 0.5) -> float | None:
    """The closest two vehicles came (m), their samples set side by side by arrival time (within
    ``max_dt_s``); with ``band_m``, only while their heights are within ``band_m`` of each other.
    None: no two samples close enough in time (or never in one band)."""
    import numpy as np

    if not a.samples or not b.samples:
        return None
    ta, tb = np.asarray(a.arrived_s), np.asarray(b.arrived_s)
    j = np.clip(np.searchsorted(tb, ta), 1, len(tb) - 1) if len(tb) > 1 else np.zeros(len(ta), int)
    if len(tb) > 1:
        j = np.where(np.abs(tb[j - 1] - ta) < np.abs(tb[j] - ta), j - 1, j)
    best = None
    for i, k in enumerate(j):
        if abs(tb[k] - ta[i]) > max_dt_s:
            continue
        if band_m is not None and abs(a.alt_rel_m[i] - b.alt_rel_m[k]) > band_m:
            continue
        d = haversine_m(a.samples[i][1:], b.samples[k][1:])
        best = d if best is None or d < best else best
    return best


class FleetProgress:
    """One status line every few seconds; done when every rover is at its goal, stuck or out of time."""

    def __init__(self, daemon: Any, goals: dict[str, tuple[float, float]], timeout_s: float, say: Any,
                 goal_radius_m: float):
        self.daemon, self.goals, self.timeout_s, self.say = daemon, goals, timeout_s, say
        self.radius = goal_radius_m
        self.t0 = time.monotonic()
        self.last_print = 0.0
        self.reached: dict[str, bool] = {name: False for name in goals}
        self.timed_out = False
        self.stuck_reason: str | None = None
        self._stuck_since: float | None = None

    async def __call__(self) -> bool:
        s = self.daemon.store.snapshot
        now = time.monotonic()
        dists = {}
        for name, goal in self.goals.items():
            v = s.vehicles.get(name)
            if v is not None and v.lat_deg is not None and v.lon_deg is not None:
                dists[name] = haversine_m((v.lon_deg, v.lat_deg), goal)
                task = s.tasks.get(name)
                if dists[name] < self.radius and task is not None and task.status not in ("idle", "planning"):
                    if not self.reached[name]:
                        self.say(f"{name} reached its goal ({dists[name]:.1f} m)")
                    self.reached[name] = True
        if now - self.last_print >= 5.0:
            self.last_print = now
            p = s.pipeline
            rovers = ", ".join(f"{n} {(s.tasks[n].status if n in s.tasks else 'idle')}"
                               + (f" {dists[n]:.0f} m" if n in dists else "") for n in self.goals)
            copters = ", ".join(f"{n} {t.status}" for n, t in sorted(s.tasks.items()) if t.kind == "survey")
            self.say(f"t={now - self.t0:5.0f}s | survey {p.survey_status} ({copters}) | images {p.images_ingested}"
                     + (f" +{p.images_pending} pending" if p.images_pending else "") + f" | {rovers}")
        if all(self.reached.values()):
            return True
        p = s.pipeline
        waiting = [n for n, ok in self.reached.items() if not ok]
        idle = all((s.tasks[n].status if n in s.tasks else "idle")
                   not in ("exact", "driving", "uploaded", "arrived", "holding", "backing") for n in waiting)
        if p.survey_status == "complete" and p.images_pending == 0 and idle:
            self._stuck_since = self._stuck_since or now
            if now - self._stuck_since > 45.0:
                self.stuck_reason = (f"{', '.join(waiting)}: the goal is not reachable on the mapped roads and "
                                     "nothing is left to survey")
                self.say(self.stuck_reason)
                return True
        else:
            self._stuck_since = None
        if now - self.t0 > self.timeout_s:
            self.timed_out = True
            self.say(f"timeout after {self.timeout_s:.0f} s")
            return True
        return False


def _rover_checks(world: pathlib.Path, meta: dict[str, Any], name: str, obs: RoverObserver, goal, reached: bool,
                  spec: dict[str, Any], check_blockages: Any, radius_m: float) -> dict[str, Any]:
    """One rover's figures from the truth: blockages, road, time against its oracle."""
    track = obs.track_lonlat
    route = spec.get("route") or {}
    crossed = check_blockages(world / "blockages.geojson", track)
    try:
        road = road_fields(world, track)
    except (OSError, ValueError, KeyError):
        road = {}
    shortest = route.get("grid_truth_m")
    times = time_figures(obs.samples, obs.start_s, goal, radius_m, obs.cruise_m_s, shortest)
    reasons = failures(reached, crossed, road.get("left_road"))
    return {"name": name, "reached_goal": reached, "blockages_crossed": crossed, **road, **times,
            "true_shortest_m": shortest, "track_samples": len(track), "failures": reasons,
            "track_lonlat": [[round(a, 8), round(b, 8)] for a, b in track]}


def fleet_figures(rovers: list[dict[str, Any]], rover_obs: list[RoverObserver],
                  copter_obs: list[RoverObserver]) -> dict[str, Any]:
    """Time until every rover is at its goal (against the slowest oracle) and the closest approaches."""
    times = [r.get("time_to_goal_s") for r in rovers]
    oracles = [r.get("oracle_time_s") for r in rovers]
    all_t = max(times) if times and all(t is not None for t in times) else None
    all_o = max(oracles) if oracles and all(o is not None for o in oracles) else None
    pairs = [(a, b) for i, a in enumerate(rover_obs) for b in rover_obs[i + 1:]]
    rover_min = [d for d in (closest_approach(a, b) for a, b in pairs) if d is not None]
    cpairs = [(a, b) for i, a in enumerate(copter_obs) for b in copter_obs[i + 1:]]
    copter_min = [d for d in (closest_approach(a, b, band_m=BAND_M) for a, b in cpairs) if d is not None]
    return {"time_all_s": all_t, "oracle_all_s": all_o,
            "time_ratio_all": all_t / all_o if all_t is not None and all_o else None,
            "min_rover_separation_m": min(rover_min) if rover_min else None,
            "min_copter_separation_same_band_m": min(copter_min) if copter_min else None}


def fleet_failures(rovers: list[dict[str, Any]], fleet: dict[str, Any]) -> list[str]:
    """Why the fleet's run failed (empty: it passed)."""
    out = [f"{r['name']}: {why}" for r in rovers for why in r["failures"]]
    d = fleet.get("min_rover_separation_m")
    if d is not None and d < ROVER_SEPARATION_M:
        out.append(f"two rovers came {d:.1f} m from each other (< {ROVER_SEPARATION_M:g} m)")
    c = fleet.get("min_copter_separation_same_band_m")
    if c is not None and c < COPTER_SEPARATION_M:
        out.append(f"two copters came {c:.0f} m from each other in one altitude band (< {COPTER_SEPARATION_M:g} m)")
    return out


async def run_fleet(args: argparse.Namespace, h: Any) -> int:
    """The fleet demo (``h``: :mod:`gcs.commands.demo`'s helpers: world, vehicles, checks)."""
    from gcs.commands.run import run_daemon_until
    from gcs.daemon import Daemon
    from gcs.settings import Settings

    out = args.out.resolve()
    world = out / "world"
    out.mkdir(parents=True, exist_ok=True)
    py = sys.executable
    if not (args.keep_world and (world / "world.json").is_file()):
        h.say(f"generating a {args.size_m} m world for {args.copters} copters and {args.rovers} rovers ...")
        await h.run_checked([py, "-m", "sitl", "world", "--out", str(world), "--seed", str(args.seed),
                             "--size-m", args.size_m, "--gsd-m", str(args.gsd_m), "--copters", str(args.copters),
                             "--rovers", str(args.rovers)], "world generation")
    meta = json.loads((world / "world.json").read_text())
    ground = float(meta["ground_alt_m"])
    homes = [c["home"] for c in meta["copters"]][:args.copters]
    rovers = meta["rovers"][:args.rovers]
    if len(homes) < args.copters or len(rovers) < args.rovers:
        raise RuntimeError(f"the world has {len(homes)} copter homes and {len(rovers)} rovers; make it again "
                           "without --keep-world")
    parm = out / "copter_camera.parm"
    parm.write_text(h.CAMERA_PARAMS)
    names_c = ["copter" if i == 0 else f"copter{i + 1}" for i in range(args.copters)]
    names_r = ["rover" if i == 0 else f"rover{i + 1}" for i in range(args.rovers)]
    image_dirs = [out / ("images" if i == 0 else f"images_{n}") for i, n in enumerate(names_c)]
    for d in image_dirs:
        d.mkdir(exist_ok=True)
        for old in d.glob("*.jpg"):
            old.unlink()
    speed = str(args.speedup)

    def commands(inst: list[int]) -> list[list[str]]:
        cmds = []
        for i, home in enumerate(homes):
            cmds.append([py, "-m", "sitl", "copter", "-I", str(inst[i]), "--speedup", speed, "--seed",
                         str(args.seed + i), "--home", f"{home['lat_deg']},{home['lon_deg']},{ground},0",
                         "--defaults", str(parm), "--world", str(world), "--images", str(image_dirs[i])])
        for j, r in enumerate(rovers):
            st = r["start"]
            cmds.append([py, "-m", "sitl", "rover", "-I", str(inst[len(homes) + j]), "--sysid", "2", "--speedup",
                         speed, "--seed", str(args.seed + j), "--home", f"{st['lat_deg']},{st['lon_deg']},{ground},0",
                         "--world", str(world)])
        return cmds

    logs = [out / f"sitl_{n}.log" for n in names_c + names_r]
    procs: list[asyncio.subprocess.Process] = []
    try:
        procs, inst = await h.start_many(commands, logs)
        ci, ri = inst[:len(homes)], inst[len(homes):]
        h.say("started " + ", ".join(f"{n} (tcp:127.0.0.1:{5760 + 10 * i})" for n, i in zip(names_c + names_r, inst))
              + f" at speedup {args.speedup:g}")
        port = args.api_port if args.api_port == 0 or h.port_free(args.api_port) else 0
        goals = {n: (r["goal"]["lon_deg"], r["goal"]["lat_deg"]) for n, r in zip(names_r, rovers)}
        settings = Settings.for_world(
            world, out_dir=out / "gcs", survey_alt_m=args.altitude_m, api_port=port, seed=args.seed,
            telemetry_interval_s=0.2, images_dir=image_dirs[0],
            copters=[{"link": f"tcp:127.0.0.1:{5760 + 10 * i}", "name": n, "images_dir": str(d)}
                     for n, i, d in zip(names_c, ci, image_dirs)],
            rovers=[{"link": f"tcp:127.0.0.1:{5760 + 10 * i}", "name": n, "goal": r["goal"], "start": r["start"]}
                    for n, i, r in zip(names_r, ri, rovers)])
        daemon = Daemon(settings)
        progress = FleetProgress(daemon, goals, args.timeout_s, h.say, h.GOAL_RADIUS_M)
        rover_obs = [RoverObserver(f"tcp:127.0.0.1:{5762 + 10 * i}", timeout_s=h.OBSERVER_WAIT_S) for i in ri]
        copter_obs = [RoverObserver(f"tcp:127.0.0.1:{5762 + 10 * i}", sysid=1, timeout_s=h.OBSERVER_WAIT_S)
                      for i in ci]
        for o in rover_obs:
            o.mark_start()
        done = asyncio.Event()
        watches = [asyncio.create_task(h.observe(o, done)) for o in rover_obs + copter_obs]
        try:
            await run_daemon_until(daemon, progress, poll_s=0.2,
                                   announce=lambda url: h.say(f"status API: {url}/status (dashboard: {url}/)"))
        finally:
            done.set()
            await asyncio.gather(*watches, return_exceptions=True)
    finally:
        await h.stop_all(procs)
    per_rover = [_rover_checks(world, meta, n, o, goals[n], progress.reached[n], r,
                               h.check_blockages, h.GOAL_RADIUS_M)
                 for n, o, r in zip(names_r, rover_obs, rovers)]
    fleet = fleet_figures(per_rover, rover_obs, copter_obs)
    reasons = fleet_failures(per_rover, fleet)
    s = daemon.store.snapshot
    first = {k: v for k, v in per_rover[0].items() if k not in ("name", "failures")}
    summary = {**first, "reached_goal": all(progress.reached.values()), "timed_out": progress.timed_out,
               "stuck_reason": progress.stuck_reason, "copters": args.copters, "rovers": per_rover,
               **fleet, "failures": reasons, "wall_s": round(time.monotonic() - progress.t0, 1),
               "pipeline": {k: (dict(v) if isinstance(v, dict) or hasattr(v, "items") else v)
                            for k, v in vars(s.pipeline).items() if not k.startswith("_")}}
    record = out / "gcs" / "demo_summary.json"
    record.parent.mkdir(parents=True, exist_ok=True)
    record.write_text(json.dumps(summary, indent=2, default=str))
    print(fleet_text(summary, record), flush=True)
    return exit_code(reasons)


def fleet_text(summary: dict[str, Any], record: pathlib.Path) -> str:
    """The few lines ``gcs demo`` ends on for a fleet."""
    ok = not summary["failures"]
    lines = [f"gcs demo: {'PASSED' if ok else 'FAILED'} ({summary['copters']} copters, "
             f"{len(summary['rovers'])} rovers)" + ("" if ok else ": " + "; ".join(summary["failures"]))]
    for r in summary["rovers"]:
        t, o = r.get("time_to_goal_s"), r.get("oracle_time_s")
        lines.append(f"  {r['name']}: {'at its goal' if r['reached_goal'] else 'not at its goal'}, "
                     f"{len(r['blockages_crossed'] or [])} blockages crossed, off road "
                     f"{100 * (r.get('track_off_road_share') or 0):.1f} %, largest excursion "
                     f"{r.get('track_max_excursion_m') or 0:.1f} m"
                     + (f", {t:.0f} s to goal (oracle {o:.0f} s, x{t / o:.2f})" if t and o else ""))
    ta, oa = summary.get("time_all_s"), summary.get("oracle_all_s")
    if ta and oa:
        lines.append(f"  every rover at its goal after {ta:.0f} s (slowest oracle {oa:.0f} s, x{ta / oa:.2f})")
    d, c = summary.get("min_rover_separation_m"), summary.get("min_copter_separation_same_band_m")
    lines.append("  closest rovers " + ("-" if d is None else f"{d:.1f} m")
                 + ", closest copters in one band " + ("never in one band" if c is None else f"{c:.0f} m"))
    p = summary.get("pipeline") or {}
    if p.get("image_latency_p95_s") is not None:
        lines.append(f"  images {p.get('images_ingested')}: file to road map p50 {p['image_latency_p50_s']:.2f} s, "
                     f"p95 {p['image_latency_p95_s']:.2f} s")
    lines.append(f"  summary: {record}")
    return "\n".join(lines)

