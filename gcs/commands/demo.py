"""``gcs demo``: the whole mission on the built-in simulation, end to end.

1. generate a synthetic disaster world (``python -m sitl world``) with a blocked road;
2. start a simulated ArduPilot copter (with the world camera) and rover (``python -m sitl``);
3. run the live daemon (:mod:`gcs.daemon`) against them over MAVLink/TCP: plan the
   survey over the prior roads, fly it, mosaic the images as they arrive, detect roads,
   route the rover on them and push the route while it drives, replanning as the map grows;
4. stop when the rover reaches the goal (or at ``--timeout-s``) and print where the
   outputs are; the rover's track (its own GLOBAL_POSITION_INT, :mod:`gcs.commands.demo_track`) is
   checked against the world's ground truth, never shown to the daemon
   (:mod:`gcs.commands.demo_checks`): a run that drove through a blockage (``blockages.geojson``)
   or left the road (``roads_truth.png``) fails; its time to goal is set against an oracle's.

The simulator runs as separate processes: the GCS talks to it exactly as it would to
real ArduPilot SITL (``gcs run`` is the same daemon without the simulator).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import pathlib
import socket
import sys
import time
from typing import Any, Callable

from gcs.commands.demo_checks import exit_code, failures, road_fields, road_line, summary_text, time_line
from gcs.commands.demo_track import RoverObserver, haversine_m, time_figures

#: How long the track observer waits for the rover's first message (it boots once the daemon connects).
OBSERVER_WAIT_S = 120.0
from gcs.commands.run import run_daemon_until
from gcs.geo.track_truth import MAX_EXCURSION_M, MAX_OFF_ROAD_SHARE, ROAD_TOL_M

__all__ = ["blockages_crossed", "load_blockages", "register", "run"]

#: The rover is at the goal within this distance.
GOAL_RADIUS_M = 6.0

CAMERA_PARAMS = "# enable distance-triggered pictures, as on ArduPilot (protocol.md §8)\nCAM1_TYPE 1\nSERVO9_FUNCTION 10\n"


def register(sub: Any) -> None:
    """Add the ``demo`` sub-command."""
    p = sub.add_parser(
        "demo",
        help="run the whole pipeline on the built-in simulation (world, copter, rover)",
        description=(
            "Generate a synthetic disaster world, start a simulated ArduPilot copter and rover, and run "
            "the GCS daemon against them: survey flight, live mosaic, road detection, rover routing and "
            "route pushes until the rover reaches the goal. Outputs (mosaic.png, roads_overlay.png, "
            "route.geojson, survey.waypoints/.plan, ...) go to --out."
        ),
        epilog=(
            f"Exit status: 0 when the rover reached the goal (within {GOAL_RADIUS_M:g} m) without driving through a "
            "blockage of the world's blockages.geojson and without leaving the road (roads_truth.png: more than "
            f"{MAX_OFF_ROAD_SHARE:.0%} of its track, sampled every 1 m, farther than {ROAD_TOL_M:g} m from the true "
            f"road surface, or any point farther than {MAX_EXCURSION_M:g} m); 1 otherwise (not reached, a blockage "
            "crossed, the road left, or an error). OUT/gcs/demo_summary.json holds the figures."
        ),
    )
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("demo_out"), help="output folder")
    p.add_argument("--seed", type=int, default=1, help="world and planner seed (default 1)")
    p.add_argument("--size-m", default="700x500", help="world size WxH in metres (default 700x500)")
    p.add_argument("--gsd-m", type=float, default=0.15, help="world ortho resolution (m/px)")
    p.add_argument("--speedup", type=float, default=10.0, help="simulation speed-up (default 10)")
    p.add_argument("--altitude-m", type=float, default=60.0, help="survey height above home")
    p.add_argument("--timeout-s", type=float, default=600.0, help="give up after this many wall seconds")
    p.add_argument("--api-port", type=int, default=8080, help="status API port (0 = any free port)")
    p.add_argument("--keep-world", action="store_true", help="reuse an existing world in OUT/world")
    p.add_argument("--copters", type=int, default=1, metavar="N",
                   help="survey copters sharing the survey (default 1; each its own altitude band and camera)")
    p.add_argument("--rovers", type=int, default=1, metavar="M",
                   help="rovers, each to its own goal with a blockage on its way (default 1)")
    p.add_argument("--resume", action="store_true",
                   help="resume an interrupted demo: reuse OUT/world, OUT/images and the daemon's OUT/gcs "
                        "(its state.sqlite); the simulators start afresh")
    p.set_defaults(func=run)


def _say(msg: str) -> None:
    print(f"[demo {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _free_instances(n: int, skip: set[int] = frozenset()) -> list[int]:
    """``n`` simulator instances whose ports are all free (never past 255, where ArduPilot's 8-bit
    instance wraps: :mod:`sitl.ports`)."""
    from sitl.ports import free_instances

    try:
        return free_instances(n, start=0, stop=200, skip=skip)
    except RuntimeError:
        raise RuntimeError("no free simulator ports (5760 + 10*I)") from None


async def _run_checked(cmd: list[str], what: str) -> None:
    proc = await asyncio.create_subprocess_exec(*cmd, stdout=asyncio.subprocess.PIPE,
                                                stderr=asyncio.subprocess.STDOUT)
    out, _ = await proc.communicate()
    if proc.returncode != 0:
        tail = out.decode(errors="replace").strip().splitlines()[-3:]
        raise RuntimeError(f"{what} failed (exit {proc.returncode}): {' | '.join(tail)}")


async def _start_vehicle(cmd: list[str], log: pathlib.Path, port: int) -> asyncio.subprocess.Process | None:
    """Start a simulator and wait until it says it listens on ``port`` (its own "Serial port 0 on TCP
    port P" line: a port that merely accepts may be another program's). None: the port was taken
    meanwhile (another demo on this machine); the caller tries the next one."""
    fh = await asyncio.to_thread(open, log, "wb")  # the child process writes its log there
    proc = await asyncio.create_subprocess_exec(*cmd, stdout=fh, stderr=asyncio.subprocess.STDOUT)
    fh.close()
    deadline = time.monotonic() + 20
    said = f"on TCP port {port}".encode()
    while time.monotonic() < deadline:
        text = await asyncio.to_thread(log.read_bytes)
        if said in text:
            return proc
        if proc.returncode is not None:
            if b"address already in use" in text:
                return None
            tail = text.decode(errors="replace").strip().splitlines()[-3:]
            raise RuntimeError(f"simulator exited early ({log}): {' / '.join(tail)}")
        await asyncio.sleep(0.1)
    proc.kill()
    raise RuntimeError(f"simulator did not open port {port} ({log})")


async def _start_many(build: Callable[[list[int]], list[list[str]]],
                      logs: list[pathlib.Path]) -> tuple[list[asyncio.subprocess.Process], list[int]]:
    """Start ``len(logs)`` simulators on free instances (``build(instances)`` -> their commands);
    instances another program takes between the check and the bind are skipped."""
    taken: set[int] = set()
    procs: list[asyncio.subprocess.Process] = []
    for _ in range(5):
        inst = _free_instances(len(logs), skip=taken)
        for proc in procs:
            proc.kill()
        procs = []
        for cmd, log, i in zip(build(inst), logs, inst):
            proc = await _start_vehicle(cmd, log, 5760 + 10 * i)
            if proc is None:
                taken.add(i)
                break
            procs.append(proc)
        if len(procs) == len(logs):
            return procs, inst
    for proc in procs:
        proc.kill()
    raise RuntimeError(f"no free simulator ports: instances {sorted(taken)} were taken while starting")


async def _start_vehicles(build: Callable[[int, int], tuple[list[str], list[str]]],
                          logs: tuple[pathlib.Path, pathlib.Path]) -> tuple[list[asyncio.subprocess.Process], int, int]:
    """Start the copter and the rover on free instances (5760 + 10*I); instances another program
    takes between the check and the bind are skipped. Returns the processes and the instances."""
    taken: set[int] = set()
    procs: list[asyncio.subprocess.Process] = []
    for _ in range(5):
        ci, ri = _free_instances(2, skip=taken)
        cmds = build(ci, ri)
        for proc in procs:
            proc.kill()
        procs = []
        for cmd, log, inst in zip(cmds, logs, (ci, ri)):
            proc = await _start_vehicle(cmd, log, 5760 + 10 * inst)
            if proc is None:
                taken.add(inst)
                break
            procs.append(proc)
        if len(procs) == 2:
            return procs, ci, ri
    for proc in procs:
        proc.kill()
    raise RuntimeError(f"no free simulator ports: instances {sorted(taken)} were taken while starting")


async def _stop_all(procs: list[asyncio.subprocess.Process]) -> None:
    """Terminate the simulators and wait (up to 10 s each) for them to end."""
    for proc in procs:
        if proc.returncode is None:
            proc.terminate()
    for proc in procs:
        with contextlib.suppress(Exception):
            await asyncio.wait_for(proc.wait(), 10)


def load_blockages(path: pathlib.Path) -> list[dict[str, Any]]:
    """The world's blockages (``blockages.geojson``, lon/lat) as ``{"id", "kind", "geometry"}`` (shapely).

    Points get a 3 m buffer (converted to degrees at their latitude); other geometries are kept as they are.
    """
    import shapely.geometry

    doc = json.loads(path.read_text())
    out = []
    for i, feat in enumerate(doc.get("features", [])):
        try:
            geom = shapely.geometry.shape(feat["geometry"])
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"{path}: feature {i}: bad geometry ({exc})") from exc
        if geom.geom_type == "Point":
            geom = geom.buffer(3.0 / (111_320.0 * max(0.1, math.cos(math.radians(geom.y)))))
        props = feat.get("properties") or {}
        out.append({"id": props.get("id", i), "kind": props.get("kind", "?"), "geometry": geom})
    return out


def blockages_crossed(track_lonlat: list[tuple[float, float]], blockages: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The blockages the rover's track ``[(lon, lat), ...]`` (the polyline through the samples) enters.

    Returns
    -------
    list of dict
        ``{"id", "kind"}`` per blockage touched, in the order of ``blockages``.
    """
    import shapely.geometry

    pts = [p for p in track_lonlat if all(math.isfinite(v) for v in p)]
    if not pts:
        return []
    geom = shapely.geometry.Point(pts[0]) if len(pts) == 1 else shapely.geometry.LineString(pts)
    return [{"id": b["id"], "kind": b["kind"]} for b in blockages if geom.intersects(b["geometry"])]


class _Progress:
    """Prints one status line every few seconds and decides when the demo is done."""

    def __init__(self, daemon: Any, goal_lonlat: tuple[float, float], timeout_s: float):
        self.daemon = daemon
        self.goal = goal_lonlat
        self.t0 = time.monotonic()
        self.timeout_s = timeout_s
        self.last_print = 0.0
        self.reached = False
        self.timed_out = False
        self.stuck_reason: str | None = None
        self._stuck_since: float | None = None
        #: Rover positions (lon, lat) in the daemon's snapshots (the checks' track when the observer has none).
        self.track: list[tuple[float, float]] = []

    def _line(self, s: Any, dist: float | None) -> str:
        p = s.pipeline
        c = s.vehicles.get("copter")
        r = s.vehicles.get("rover")
        parts = [f"t={time.monotonic() - self.t0:5.0f}s", f"survey {p.survey_status}"]
        if c is not None:
            parts.append(f"copter {c.mode or '?'} wp {c.mission_seq}/{c.mission_total}")
        parts.append(f"images {p.images_ingested} (reg {p.frames_registered}, geotag {p.frames_geotag},"
                     f" rejected {p.images_rejected_total})")
        if p.images_pending:
            parts[-1] += f" +{p.images_pending} pending"
        st = p.stretches
        parts.append(f"roads {p.road_km:.2f} km" + (f" (stretches {st.get('passable', 0)} passable,"
                                                      f" {st.get('blocked', 0)} blocked, {st.get('unknown', 0)} unknown)"
                                                      if st else ""))
        parts.append(f"route {p.route_status}")
        if r is not None:
            parts.append(f"rover {r.mode or '?'}" + (f" {dist:.0f} m to goal" if dist is not None else ""))
        return " | ".join(parts)

    def _stuck(self, s: Any, now: float, grace_s: float = 45.0) -> bool:
        """Survey exhausted and the route no longer exact for ``grace_s`` seconds."""
        p = s.pipeline
        if (p.survey_status == "complete" and p.images_pending == 0
                and p.route_status not in ("exact", "driving", "uploaded", "arrived", "backing")):
            self._stuck_since = self._stuck_since or now
            return now - self._stuck_since > grace_s
        self._stuck_since = None
        return False

    async def __call__(self) -> bool:
        s = self.daemon.store.snapshot
        r = s.vehicles.get("rover")
        dist = None
        if r is not None and r.lat_deg is not None and r.lon_deg is not None:
            dist = haversine_m((r.lon_deg, r.lat_deg), self.goal)
            if not self.track or self.track[-1] != (r.lon_deg, r.lat_deg):
                self.track.append((r.lon_deg, r.lat_deg))
        now = time.monotonic()
        if now - self.last_print >= 5.0:
            self.last_print = now
            _say(self._line(s, dist))
        if dist is not None and dist < GOAL_RADIUS_M and s.pipeline.route_status not in ("idle", "planning"):
            self.reached = True
            _say(f"rover reached the goal ({dist:.1f} m)")
            return True
        if self._stuck(s, now):
            self.stuck_reason = (f"the goal is not reachable on the mapped roads and nothing is left to survey "
                                 f"(route {s.pipeline.route_status}: {s.pipeline.route_reason})")
            _say(self.stuck_reason)
            return True
        if now - self.t0 > self.timeout_s:
            self.timed_out = True
            _say(f"timeout after {self.timeout_s:.0f} s")
            return True
        return False


async def _demo(args: argparse.Namespace) -> int:
    from gcs.daemon import Daemon
    from gcs.settings import Settings

    out = args.out.resolve()
    world = out / "world"
    images = out / "images"
    out.mkdir(parents=True, exist_ok=True)
    py = sys.executable
    if not ((args.keep_world or args.resume) and (world / "world.json").is_file()):
        _say(f"generating a {args.size_m} m world at {args.gsd_m} m/px in {world} ...")
        await _run_checked([py, "-m", "sitl", "world", "--out", str(world), "--seed", str(args.seed),
                            "--size-m", args.size_m, "--gsd-m", str(args.gsd_m)], "world generation")
    meta = json.loads((world / "world.json").read_text())
    home = meta["home"]
    start = meta["rover_start"]
    goal = (meta["rover_goal"]["lon_deg"], meta["rover_goal"]["lat_deg"])
    ground = float(meta["ground_alt_m"])
    images.mkdir(exist_ok=True)
    for old in () if args.resume else images.glob("*.jpg"):  # a resumed demo keeps its pictures
        old.unlink()
    parm = out / "copter_camera.parm"
    parm.write_text(CAMERA_PARAMS)
    speed = str(args.speedup)

    def commands(ci: int, ri: int) -> tuple[list[str], list[str]]:
        copter_cmd = [py, "-m", "sitl", "copter", "-I", str(ci), "--speedup", speed, "--seed", str(args.seed),
                      "--home", f"{home['lat_deg']},{home['lon_deg']},{ground},0", "--defaults", str(parm),
                      "--world", str(world), "--images", str(images)]
        rover_cmd = [py, "-m", "sitl", "rover", "-I", str(ri), "--sysid", "2", "--speedup", speed,
                     "--seed", str(args.seed), "--home", f"{start['lat_deg']},{start['lon_deg']},{ground},0"]
        if (world / "obstacles.png").is_file():  # the rover gets stuck on the world's obstacles
            rover_cmd += ["--world", str(world)]
        return copter_cmd, rover_cmd

    procs: list[asyncio.subprocess.Process] = []
    try:
        procs, ci, ri = await _start_vehicles(commands, (out / "sitl_copter.log", out / "sitl_rover.log"))
        _say(f"started simulated copter (tcp:127.0.0.1:{5760 + 10 * ci}) and rover "
             f"(tcp:127.0.0.1:{5760 + 10 * ri}) at speedup {args.speedup:g}")
        port = args.api_port if args.api_port == 0 or _port_free(args.api_port) else 0
        settings = Settings.for_world(
            world, out_dir=out / "gcs", images_dir=images, copter_url=f"tcp:127.0.0.1:{5760 + 10 * ci}",
            rover_url=f"tcp:127.0.0.1:{5760 + 10 * ri}", survey_alt_m=args.altitude_m, api_port=port,
            seed=args.seed, telemetry_interval_s=0.2,
        )
        daemon = Daemon(settings)
        progress = _Progress(daemon, goal, args.timeout_s)
        # the rover's SERIAL1; the rover boots only once the daemon is on its SERIAL0 (as ArduPilot SITL
        # waits for its first client), so the observer waits for it alongside the daemon
        observer = RoverObserver(f"tcp:127.0.0.1:{5762 + 10 * ri}", timeout_s=OBSERVER_WAIT_S)
        observer.mark_start()
        done = asyncio.Event()
        watch = asyncio.create_task(_observe(observer, done))
        try:
            await run_daemon_until(daemon, progress, poll_s=0.2,
                                   announce=lambda url: _say(f"status API: {url}/status (dashboard: {url}/)"))
        finally:
            done.set()
            await watch
    finally:
        await _stop_all(procs)
    track = observer.track_lonlat if observer.samples else progress.track
    crossed = _check_blockages(world / "blockages.geojson", track)
    checks = {"track_source": (f"rover GLOBAL_POSITION_INT on SERIAL1 at {observer.rate_hz:g} Hz of its clock"
                               if observer.samples else "daemon status snapshots every 0.2 wall s"),
              **_check_road(world, track), **_times(observer, meta, goal)}
    reasons = failures(progress.reached, crossed, checks.get("left_road"))
    _report(out / "gcs", progress, crossed, track, observer, {**checks, "failures": reasons})
    return exit_code(reasons)


async def _observe(observer: RoverObserver, done: asyncio.Event) -> None:
    """Record the rover's track on its SERIAL1 until ``done`` (see :class:`RoverObserver`)."""
    async with observer:
        if not observer.ok:
            _say("rover observer: no GLOBAL_POSITION_INT on SERIAL1; the track comes from the daemon's "
                 "status (sparse) and no time to goal is measured")
        await done.wait()


def _check_road(world: pathlib.Path, track: list[tuple[float, float]]) -> dict[str, Any]:
    """The road figures (:func:`gcs.commands.demo_checks.road_fields`); empty when the world has no readable truth."""
    try:
        fields = road_fields(world, track)
    except (OSError, ValueError, KeyError) as exc:
        _say(f"road check skipped: {exc}")
        return {}
    _say(road_line(fields))
    return fields


def _times(observer: RoverObserver, meta: dict[str, Any], goal: tuple[float, float]) -> dict[str, Any]:
    """Time to goal on the rover's clock vs the oracle's (the true shortest route at cruise speed, on the
    world's picture: the operating area the rover is fenced to, ``Settings.for_world``)."""
    shortest = (meta.get("rover_route") or {}).get("grid_truth_m")
    fields = {"time_source": "rover GLOBAL_POSITION_INT.time_boot_ms (simulated s)",
              "mission_start_rover_s": observer.start_s, "cruise_speed_m_s": observer.cruise_m_s,
              "true_shortest_m": shortest,
              **time_figures(observer.samples, observer.start_s, goal, GOAL_RADIUS_M, observer.cruise_m_s, shortest)}
    _say(time_line(fields))
    return fields


def _check_blockages(path: pathlib.Path, track: list[tuple[float, float]]) -> list[dict[str, Any]] | None:
    """Blockages the rover drove through (None when the world has no readable blockages file)."""
    try:
        crossed = blockages_crossed(track, load_blockages(path))
    except (OSError, ValueError) as exc:
        _say(f"blockage check skipped: {exc}")
        return None
    if crossed:
        _say("the rover drove through blockage(s): " + ", ".join(f"{c['kind']} #{c['id']}" for c in crossed))
    return crossed


def _report(out: pathlib.Path, progress: _Progress, crossed: list[dict[str, Any]] | None,
            track: list[tuple[float, float]], observer: RoverObserver, checks: dict[str, Any]) -> None:
    names = ("mosaic.png", "roads_overlay.png", "roads.png", "roads.geojson", "route.geojson",
             "survey.waypoints", "survey.plan", "rover_route.waypoints", "georef.json", "frames.json")
    found = [str(p) for n in names for p in sorted(out.rglob(n))[:1]]
    _say("outputs:\n  " + "\n  ".join(found) if found else f"no outputs in {out}")
    s = progress.daemon.store.snapshot
    summary = {"reached_goal": progress.reached, "timed_out": progress.timed_out,
               "stuck_reason": progress.stuck_reason,
               "blockages_crossed": crossed, **checks, "track_samples": len(track),
               "wall_s": round(time.monotonic() - progress.t0, 1),
               "pipeline": {k: v for k, v in vars(s.pipeline).items() if not k.startswith("_")}}
    for key in ("images_rejected", "stretches", "stretch_km"):
        summary["pipeline"][key] = dict(summary["pipeline"].get(key) or {})
    summary["track_lonlat"] = [[round(a, 8), round(b, 8)] for a, b in track]
    if observer.samples:
        summary["track_t_s"] = [round(t, 2) for t, _, _ in observer.samples]
    record = out / "demo_summary.json"
    record.write_text(json.dumps(summary, indent=2, default=str))
    print(summary_text(summary, record, found), flush=True)  # a few lines; the record holds the rest


def _fleet_helpers() -> Any:
    """What the fleet demo (:mod:`gcs.commands.demo_fleet`) shares with this one."""
    import types

    return types.SimpleNamespace(say=_say, run_checked=_run_checked, start_many=_start_many, stop_all=_stop_all,
                                 port_free=_port_free,
                                 observe=_observe, check_blockages=_check_blockages, CAMERA_PARAMS=CAMERA_PARAMS,
                                 GOAL_RADIUS_M=GOAL_RADIUS_M, OBSERVER_WAIT_S=OBSERVER_WAIT_S)


def run(args: argparse.Namespace) -> int:
    """Handle ``gcs demo``."""
    if args.copters < 1 or args.rovers < 1:
        print("gcs demo: --copters and --rovers must be >= 1", file=sys.stderr)
        return 2
    try:
        if args.copters > 1 or args.rovers > 1:
            if args.resume:
                print("gcs demo: --resume is for the one-copter, one-rover demo", file=sys.stderr)
                return 2
            from gcs.commands.demo_fleet import run_fleet

            return asyncio.run(run_fleet(args, _fleet_helpers()))
        return asyncio.run(_demo(args))
    except RuntimeError as exc:
        print(f"gcs demo: {exc}", file=sys.stderr)
        return 1
