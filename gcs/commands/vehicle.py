"""``gcs vehicle CONN [--json]``: what a vehicle reports (type, mode, position, GPS, mission)."""

from __future__ import annotations

import argparse
import asyncio
import json
import math

from gcs.commands.mission import add_connection_args, with_vehicle

__all__ = ["register", "run"]


def _fmt(state) -> str:
    s = state
    pos = ("no position" if math.isnan(s.lat_deg) else
           f"{s.lat_deg:.7f}, {s.lon_deg:.7f}  alt {s.alt_msl_m:.1f} m AMSL "
           f"({s.alt_rel_m:.1f} m rel)")
    mission = (f"item {s.mission_seq} of {s.mission_total}" if s.mission_seq >= 0
               else "no MISSION_CURRENT")
    batt = "?" if math.isnan(s.battery_pct) else f"{s.battery_pct:.0f} %"
    return "\n".join([
        f"sysid {s.sysid}  {s.kind}  mode {s.mode}  {'ARMED' if s.armed else 'disarmed'}",
        f"position  {pos}",
        f"GPS       fix type {s.gps_fix_type}, {s.satellites} satellites",
        f"mission   {mission}",
        (f"battery   {batt}   heartbeat age {s.last_heartbeat_age_s:.1f} s   "
         f"link loss {s.link_loss_pct:.1f} %"),
    ])


def run(args: argparse.Namespace) -> int:
    """Connect, ask for telemetry, wait briefly for it and print the snapshot."""
    async def op(v) -> int:
        await asyncio.gather(*(v.set_message_rate(n, args.rate) for n in
                               ("GLOBAL_POSITION_INT", "GPS_RAW_INT", "MISSION_CURRENT",
                                "SYS_STATUS", "ATTITUDE", "VFR_HUD")))
        loop = asyncio.get_running_loop()
        end = loop.time() + args.wait
        while loop.time() < end:
            st = v.state
            if not math.isnan(st.lat_deg) and st.mission_seq >= 0 and st.gps_fix_type:
                break
            await asyncio.sleep(0.05)
        state = v.state
        if args.json:
            print(json.dumps(state.as_dict()))
        else:
            print(_fmt(state))
        return 0
    return with_vehicle(args, op)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``gcs vehicle``."""
    p = subparsers.add_parser(
        "vehicle", help="show a vehicle's type, mode, arming, position, GPS and mission progress",
        description="Connect, find the vehicle by HEARTBEAT, request its telemetry "
                    "(SET_MESSAGE_INTERVAL, falling back to REQUEST_DATA_STREAM) and print it.")
    add_connection_args(p)
    p.add_argument("--json", action="store_true", help="print the snapshot as JSON on stdout")
    p.add_argument("--wait", type=float, default=3.0,
                   help="seconds to wait for position/GPS/mission telemetry (default 3)")
    p.add_argument("--rate", type=float, default=4.0, help="telemetry rate to request, Hz")
    p.set_defaults(func=run, timeout=20.0)
