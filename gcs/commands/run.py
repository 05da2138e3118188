"""``gcs run``: the live daemon against real vehicles (ArduPilot SITL, radios or ``sitl/``).

Settings come from an optional JSON file (``--config``, see :mod:`gcs.settings`) and
the flags, which win. While it runs, the status API serves ``/status`` and the
outputs appear in ``--out``; Ctrl-C stops it cleanly.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import pathlib
import signal
import sys
from typing import Any

__all__ = ["parse_latlon", "register", "run", "run_daemon_until"]


def parse_latlon(text: str) -> tuple[float, float]:
    """Parse ``LAT,LON`` into ``(lon, lat)`` (the order the settings use)."""
    try:
        lat_s, lon_s = text.split(",")
        lat, lon = float(lat_s), float(lon_s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON in degrees, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"LAT,LON out of range: {text!r}")
    return lon, lat


def register(sub: Any) -> None:
    """Add the ``run`` sub-command."""
    p = sub.add_parser(
        "run",
        help="run the live GCS daemon (survey -> mosaic -> roads -> rover route) against vehicles",
        description=(
            "Connect to a copter and a rover, plan and fly the survey over the prior road network, "
            "mosaic the images as they arrive, detect passable roads, and drive the rover to the goal "
            "on them, replanning as the map grows. Status API on --api-port."
        ),
        epilog=(
            "example (real ArduPilot SITL: arducopter -I0, ardurover -I1):\n"
            "  gcs run --copter tcp:127.0.0.1:5760 --rover tcp:127.0.0.1:5770 \\\n"
            "      --prior-roads roads.geojson --goal -35.3600,149.1700 --images flight/images --out run\n"
            "\n"
            "a fleet: give --copter (with its --images) and --rover (with its --goal) once per vehicle,\n"
            "in order; LINK@SYSID picks one vehicle of several on one link (a radio, mavlink-router):\n"
            "  gcs run --copter tcp:127.0.0.1:5760 --images img1 --copter tcp:127.0.0.1:5790 --images img2 \\\n"
            "      --rover tcp:127.0.0.1:5800@2 --goal -35.3600,149.1700 --rover tcp:127.0.0.1:5800@3 \\\n"
            "      --goal -35.3620,149.1650 --prior-roads roads.geojson --out run"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", type=pathlib.Path, help="settings JSON (keys of gcs.settings.Settings)")
    p.add_argument("--world", type=pathlib.Path, help="a 'python -m sitl world' folder: start, goal and prior roads")
    p.add_argument("--copter", metavar="CONN", action="append",
                   help="copter link, e.g. tcp:127.0.0.1:5760 (LINK@SYSID: that vehicle of a shared link); "
                        "once per copter")
    p.add_argument("--rover", metavar="CONN", action="append",
                   help="rover link, e.g. tcp:127.0.0.1:5770 (LINK@SYSID as for --copter); once per rover")
    p.add_argument("--prior-roads", type=pathlib.Path, help="prior road network (GeoJSON / .osm / .osm.pbf)")
    p.add_argument("--start", type=parse_latlon, metavar="LAT,LON", action="append",
                   help="rover start (else its position); with several rovers, once per rover")
    p.add_argument("--goal", type=parse_latlon, metavar="LAT,LON", action="append",
                   help="rover goal; with several rovers, once per rover, in the order of --rover")
    p.add_argument("--images", type=pathlib.Path, action="append",
                   help="folder the geotagged images arrive in; with several copters once per copter, in the "
                        "order of --copter (given once: DIR/copter, DIR/copter2, ...)")
    p.add_argument("--area", type=pathlib.Path, metavar="GEOJSON",
                   help="area of operations: a GeoJSON Polygon (or a Feature / FeatureCollection holding one); "
                        "rover routes stay inside it (default: anywhere; --world: the world's picture)")
    p.add_argument("--out", type=pathlib.Path, help="output folder (default gcs_out)")
    p.add_argument("--altitude-m", type=float, help="survey height above home (default 60)")
    p.add_argument("--speed-ms", type=float, help="survey ground speed (default 8)")
    p.add_argument("--planner", choices=("rrt", "astar", "thesis-rrt"), help="rover route planner")
    p.add_argument("--api-port", type=int, help="status API port (default 8080; 0 = any free port)")
    p.add_argument("--signing-key-file", type=pathlib.Path, metavar="FILE",
                   help="MAVLink2 signing key for both links (64 hex digits or a passphrase; mode 0600)")
    p.add_argument("--arm-timeout-s", type=float, metavar="S",
                   help="how long to wait for a vehicle to accept arming after its boot (default 120)")
    p.add_argument("--max-flight-replans", type=int, metavar="N",
                   help="send the aircraft out again from the rover at most N times (default: no limit)")
    p.add_argument("--no-fly", action="store_true", help="upload the survey but do not start it")
    p.add_argument("--no-drive", action="store_true", help="upload rover routes but do not start them")
    p.set_defaults(func=run)


def read_area(path: pathlib.Path) -> list[list[float]]:
    """The outer ring (lon, lat) of the one Polygon in a GeoJSON file (raises ValueError naming the file)."""
    import json

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"--area {path}: cannot read: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"--area {path}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
    geoms = []
    if isinstance(doc, dict) and doc.get("type") == "FeatureCollection":
        geoms = [f.get("geometry") for f in doc.get("features") or [] if isinstance(f, dict)]
    elif isinstance(doc, dict) and doc.get("type") == "Feature":
        geoms = [doc.get("geometry")]
    elif isinstance(doc, dict):
        geoms = [doc]
    polys = [g for g in geoms if isinstance(g, dict) and g.get("type") == "Polygon"]
    if len(polys) != 1:
        raise ValueError(f"--area {path}: expected one GeoJSON Polygon, found {len(polys)}")
    rings = polys[0].get("coordinates") or []
    if not rings or not isinstance(rings[0], list) or len(rings[0]) < 3:
        raise ValueError(f"--area {path}: the Polygon has no outer ring of at least 3 corners")
    return [list(pt[:2]) if isinstance(pt, list) else pt for pt in rings[0]]


def _link(text: str) -> tuple[str, int | None]:
    """``LINK`` or ``LINK@SYSID``."""
    link, at, sysid = text.rpartition("@")
    if not at:
        return text, None
    if not sysid.isdigit() or not 1 <= int(sysid) <= 255:
        raise ValueError(f"expected LINK@SYSID with SYSID 1..255, got {text!r}")
    return link, int(sysid)


def _fleet(args: argparse.Namespace) -> dict[str, Any]:
    """The ``copters`` / ``rovers`` settings from repeated flags (empty for one plain vehicle of each)."""
    copters, rovers = args.copter or [], args.rover or []
    images, goals, starts = args.images or [], args.goal or [], args.start or []
    out: dict[str, Any] = {}
    one_copter = len(copters) <= 1 and "@" not in "".join(copters)
    if not one_copter:
        if len(images) not in (0, 1, len(copters)):
            raise ValueError(f"give --images once, or once per --copter ({len(copters)}), not {len(images)} times")
        entries = []
        for i, text in enumerate(copters):
            link, sysid = _link(text)
            entries.append({"link": link, **({"sysid": sysid} if sysid else {}),
                            **({"images_dir": str(images[i])} if len(images) == len(copters) > 1 else {})})
        out["copters"] = entries
    elif len(images) > 1:
        raise ValueError("--images is given once per --copter: one copter, one folder")
    one_rover = len(rovers) <= 1 and "@" not in "".join(rovers)
    if not one_rover:
        if len(goals) != len(rovers):
            raise ValueError(f"give one --goal per --rover ({len(rovers)} rovers, {len(goals)} goals)")
        if len(starts) not in (0, len(rovers)):
            raise ValueError(f"give --start once per --rover or not at all ({len(rovers)} rovers, {len(starts)})")
        entries = []
        for i, text in enumerate(rovers):
            link, sysid = _link(text)
            entries.append({"link": link, "goal": list(goals[i]), **({"sysid": sysid} if sysid else {}),
                            **({"start": list(starts[i])} if starts else {})})
        out["rovers"] = entries
    elif len(goals) > 1 or len(starts) > 1:
        raise ValueError("several --goal / --start need as many --rover")
    return out


def _settings(args: argparse.Namespace):
    from gcs.settings import Settings, load_settings

    overrides: dict[str, Any] = _fleet(args)
    single = {"copter": args.copter, "rover": args.rover, "start": args.start, "goal": args.goal,
              "images": args.images}
    for key, value in single.items():  # one of each: the one-vehicle keys
        if value is not None and len(value) == 1 and not ({"copter": "copters", "rover": "rovers",
                                                           "images": "copters", "start": "rovers",
                                                           "goal": "rovers"}[key] in overrides):
            setattr(args, key, value[0])
        elif value is not None:
            setattr(args, key, None)
    if "copters" in overrides and args.images is None and len(single["images"] or []) == 1:
        overrides["images_dir"] = single["images"][0]
    for key, name in (("copter", "copter_url"), ("rover", "rover_url"), ("prior_roads", "prior_roads"),
                      ("start", "rover_start_lonlat"), ("goal", "rover_goal_lonlat"),
                      ("images", "images_dir"), ("out", "out_dir"), ("altitude_m", "survey_alt_m"),
                      ("speed_ms", "survey_speed_m_s"), ("planner", "route_planner"),
                      ("api_port", "api_port"), ("signing_key_file", "signing_key_file"),
                      ("arm_timeout_s", "arm_timeout_s"), ("max_flight_replans", "flight_replans_max")):
        value = getattr(args, key)
        if value is not None:
            overrides[name] = value
    if args.area is not None:
        overrides["operating_area_lonlat"] = read_area(args.area)
    if args.no_fly:
        overrides["fly_survey"] = False
    if args.no_drive:
        overrides["drive_rover"] = False
    if args.config is not None and args.world is not None:
        raise ValueError("give --config or --world, not both")
    if args.config is not None:
        return load_settings(args.config, **overrides)
    if args.world is not None:
        return Settings.for_world(args.world, **overrides)
    return Settings(**overrides)


def announce_api(url: str | None) -> None:
    """Print where the status API listens (stderr)."""
    print(f"status API: {url}/status  (dashboard and exports under {url}/)", file=sys.stderr, flush=True)


async def _announce_when_started(daemon: Any, announce: Any) -> None:
    with contextlib.suppress(TimeoutError, asyncio.TimeoutError):
        await daemon.wait_started(timeout=30.0)
        if getattr(daemon, "api_url", None):
            announce(daemon.api_url)


async def run_daemon_until(daemon: Any, done: Any = None, *, poll_s: float = 1.0, announce: Any = announce_api) -> None:
    """Run ``daemon`` until SIGINT/SIGTERM, or until ``done()`` (polled) returns true.

    ``announce(url)`` is called once the status API listens.
    """
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, daemon.stop)
    task = asyncio.create_task(daemon.run(), name="gcs.daemon")
    announcer = asyncio.create_task(_announce_when_started(daemon, announce), name="gcs.announce")
    try:
        while not task.done():
            await asyncio.wait({task}, timeout=poll_s)
            if done is not None and not task.done() and await done():
                daemon.stop()
        await task
    finally:
        announcer.cancel()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)


def run(args: argparse.Namespace) -> int:
    """Handle ``gcs run``."""
    from autopilot_bridge.signing import load_key_file
    from gcs.daemon import Daemon
    from gcs.settings import SettingsError

    try:
        settings = _settings(args)
        if settings.signing_key_file is not None:
            load_key_file(settings.signing_key_file)  # refuse a bad or world-readable key now, not per link
    except (SettingsError, ValueError) as exc:
        print(f"gcs run: {exc}", file=sys.stderr)
        return 2
    from gcs.journal import JournalError

    daemon = Daemon(settings)
    print(f"gcs run: outputs in {settings.out_dir}; Ctrl-C stops", file=sys.stderr, flush=True)
    try:
        asyncio.run(run_daemon_until(daemon))
    except (JournalError, PermissionError) as exc:  # e.g. a read-only --out: nothing was started
        print(f"gcs run: {exc}", file=sys.stderr)
        return 2
    return 0
