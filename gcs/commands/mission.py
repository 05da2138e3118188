"""``gcs mission upload|download|clear|convert``: mission files to and from a vehicle.

Examples::

    gcs mission upload tcp:127.0.0.1:5760 survey.waypoints      # verified by read-back
    gcs mission download tcp:127.0.0.1:5760 onboard.plan
    gcs mission clear udpin:0.0.0.0:14550 --sysid 2
    gcs mission convert survey.waypoints survey.plan
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import sys
import time
from collections.abc import Awaitable, Callable
from typing import Any

from autopilot_bridge import BridgeError, MissionTransferError, MissionType, connect
from autopilot_bridge.errors import LinkTimeout, MissionTransferTimeout, MissionVerifyError

__all__ = ["add_connection_args", "fail", "register", "run", "with_vehicle"]

logger = logging.getLogger(__name__)


def fail(message: str, code: int = 1) -> int:
    """Print one line on stderr and return the exit code."""
    print(message, file=sys.stderr)
    return code


def progress(message: str) -> None:
    """Progress line on stderr."""
    print(message, file=sys.stderr, flush=True)


def add_connection_args(p: argparse.ArgumentParser) -> None:
    """Options shared by the commands that talk to a vehicle."""
    p.add_argument("conn", metavar="CONN",
                   help="connection string: tcp:HOST:PORT (ArduPilot SITL: tcp:127.0.0.1:5760 + "
                        "10*instance), udpin:HOST:PORT, udp:HOST:PORT, udpout:HOST:PORT, "
                        "serial:DEVICE:BAUD")
    p.add_argument("--sysid", type=int, default=None,
                   help="target vehicle sysid (default: the first vehicle heard)")
    p.add_argument("--timeout", type=float, default=60.0,
                   help="give up after this many seconds in total (default 60)")
    p.add_argument("--source-system", type=int, default=255, help="our MAVLink sysid (255)")
    p.add_argument("--source-component", type=int, default=190,
                   help="our MAVLink compid (190 = mission planner)")


def with_vehicle(args: argparse.Namespace, op: Callable[[Any], Awaitable[int]]) -> int:
    """Connect, wait for the vehicle and run ``op(vehicle)`` under ``--timeout``."""
    async def main() -> int:
        t_end = time.monotonic() + args.timeout
        async with asyncio.timeout(args.timeout):
            async with await connect(args.conn, sysid=args.source_system,
                                     compid=args.source_component,
                                     connect_timeout_s=min(5.0, args.timeout)) as link:
                left = t_end - time.monotonic()
                v = await link.wait_vehicle(args.sysid, timeout=max(0.1, left - 0.1))
                progress(f"vehicle sysid {v.sysid} ({v.kind}) on {args.conn}")
                return await op(v)
    what = " ".join(filter(None, [args.command, getattr(args, "action", None)]))
    try:
        return asyncio.run(main())
    except TimeoutError:
        return fail(f"{what} timed out after {args.timeout:g} s on {args.conn}")
    except ValueError as exc:                       # bad connection string
        return fail(str(exc), 2)
    except MissionTransferError as exc:
        return fail(describe_transfer_error(exc))
    except LinkTimeout as exc:
        return fail(f"no vehicle: {exc}")
    except BridgeError as exc:
        return fail(f"{what} failed: {exc}")


def describe_transfer_error(exc: MissionTransferError) -> str:
    """One line such as ``upload rejected: MAV_MISSION_NO_SPACE at item 12``."""
    if isinstance(exc, MissionVerifyError):
        return f"upload not verified: read-back differs at item {exc.item_seq} ({exc.detail})"
    at = f" at item {exc.item_seq}" if exc.item_seq is not None else ""
    if isinstance(exc, MissionTransferTimeout) or exc.result is None:
        return f"{exc.phase} timed out{at}: {exc.detail or 'vehicle stopped answering'}"
    verb = {"count": "upload", "upload": "upload"}.get(exc.phase, exc.phase)
    name = getattr(exc.result, "name", exc.result)
    return f"{verb} rejected: MAV_MISSION_{name}{at}"


def _load(path: str):
    from autopilot_bridge.missionfile import load_mission
    return load_mission(path)


def _upload(args: argparse.Namespace) -> int:
    from autopilot_bridge.missionfile import MissionFileError
    try:
        mf = _load(args.file)
    except MissionFileError as exc:
        return fail(str(exc))
    if not mf.items:
        return fail(f"{args.file}: no mission items")

    async def op(v) -> int:
        summary: dict[str, Any] = {"sysid": v.sysid, "kind": v.kind, "file": args.file}
        parts = [("mission", MissionType.MISSION, list(mf.items))]
        if not args.no_fence:
            parts += [("fence", MissionType.FENCE, list(mf.fence)),
                      ("rally", MissionType.RALLY, list(mf.rally))]
        for name, mtype, items in parts:
            if not items:
                continue
            progress(f"uploading {len(items)} {name} items ...")
            rep = await v.upload_mission(items, mission_type=mtype)
            summary[name] = {"count": rep.count, "seconds": round(rep.duration_s, 3),
                             "verified": True, "retransmits": rep.stats.get("retransmits", 0)}
            progress(f"{name}: {rep.count} items uploaded and verified in {rep.duration_s:.2f} s")
        if args.json:
            print(json.dumps(summary))
        else:
            print(f"uploaded {len(mf.items)} items to sysid {v.sysid} ({v.kind}), verified")
        return 0
    return with_vehicle(args, op)


def _download(args: argparse.Namespace) -> int:
    from autopilot_bridge.missionfile import MissionFile, MissionFileError, save_mission

    async def op(v) -> int:
        items = await v.download_mission()
        progress(f"downloaded {len(items)} mission items")
        extra: dict[str, Any] = {}
        if args.fence:
            extra["fence"] = await v.download_mission(mission_type=MissionType.FENCE)
        if args.rally:
            extra["rally"] = await v.download_mission(mission_type=MissionType.RALLY)
        vtype = {"copter": 2, "rover": 10}.get(v.kind)
        if not items:
            progress("vehicle has no mission items (not even home): writing an empty mission")
        try:
            out = save_mission(args.out, MissionFile(items=tuple(items), vehicle_type=vtype,
                                                     **extra))
        except (MissionFileError, OSError) as exc:
            return fail(f"cannot write {args.out}: {exc}")
        if args.json:
            print(json.dumps({"sysid": v.sysid, "count": len(items), "out": str(out)}))
        else:
            print(f"saved {len(items)} items to {out}")
        return 0
    return with_vehicle(args, op)


def _clear(args: argparse.Namespace) -> int:
    async def op(v) -> int:
        await v.clear_mission()
        print(f"mission cleared on sysid {v.sysid}")
        return 0
    return with_vehicle(args, op)


def _convert(args: argparse.Namespace) -> int:
    from autopilot_bridge.missionfile import MissionFileError, save_mission
    try:
        mf = _load(args.input)
        out = save_mission(args.output, mf)
    except MissionFileError as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(f"cannot write {args.output}: {exc}")
    print(f"converted {len(mf.items)} items: {args.input} -> {out}")
    return 0


def run(args: argparse.Namespace) -> int:
    """Dispatch to the chosen action."""
    return {"upload": _upload, "download": _download, "clear": _clear,
            "convert": _convert}[args.action](args)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``gcs mission``."""
    p = subparsers.add_parser(
        "mission", help="upload/download/clear a vehicle's mission; convert mission files",
        description="Mission transfer with any ArduPilot vehicle (ours in sitl/ or real SITL). "
                    "Uploads are driven by the vehicle's requests, stream ahead, survive "
                    "packet loss and are always verified by downloading them again.")
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    up = sub.add_parser("upload", help="upload FILE (.waypoints or .plan) and verify it")
    add_connection_args(up)
    up.add_argument("file", metavar="FILE", help="QGC WPL 110 (.waypoints/.txt) or QGC .plan")
    up.add_argument("--no-fence", action="store_true", help="skip the file's fence/rally items")
    up.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    dn = sub.add_parser("download", help="download the mission into OUT (.waypoints or .plan)")
    add_connection_args(dn)
    dn.add_argument("out", metavar="OUT", help="output file; the extension picks the format")
    dn.add_argument("--fence", action="store_true", help="also download the fence")
    dn.add_argument("--rally", action="store_true", help="also download rally points")
    dn.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    cl = sub.add_parser("clear", help="clear the mission (MISSION_CLEAR_ALL)")
    add_connection_args(cl)
    cv = sub.add_parser("convert", help="convert between .waypoints and .plan (no vehicle)")
    cv.add_argument("input", metavar="IN")
    cv.add_argument("output", metavar="OUT")
    p.set_defaults(func=run)
