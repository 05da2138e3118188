"""``python -m sitl copter|rover [options]``, the ``world``/``camera``/``render`` tools and ``router``."""

from __future__ import annotations

import argparse
import logging
import sys

WORLD_COMMANDS = ("world", "camera", "render")

EPILOG = """\
examples:
  python -m sitl copter                       # TCP 5760 (+5762, 5763), home CMAC
  python -m sitl rover -I1 --sysid 2          # TCP 5770, like 'ardurover --model rover -I1'
  python -m sitl copter --speedup 10 --defaults copter_camera.parm
  python -m sitl copter --world W --images W/images   # render a JPEG per CAMERA_FEEDBACK
  python -m sitl rover --world W               # the rover gets stuck on W's buildings, woods ...
  python -m sitl world --out W                # world tools (see python -m sitl world --help)
  python -m sitl router --listen tcp:127.0.0.1:5800 --to tcp:127.0.0.1:5760 --to tcp:127.0.0.1:5770
                                              # both vehicles on one link (python -m sitl router --help)
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sitl", epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
        description="ArduPilot-compatible simulated copter/rover speaking MAVLink2 on TCP "
                    "5760+10*I (and 5762/5763+10*I), like ArduPilot SITL.")
    p.add_argument("kind", choices=("copter", "rover"), help="vehicle type")
    p.add_argument("-I", "--instance", type=int, default=0,
                   help="instance N: ports 5760+10*N ... (kept in 8 bits, as by ArduPilot)")
    p.add_argument("--home", default=None, metavar="LAT,LON,ALT_M,HDG",
                   help="start location and heading (default CMAC -35.363261,149.165230,584,353)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--defaults", default="", metavar="FILE[,FILE]",
                   help="ArduPilot parameter files ('NAME VALUE' lines) applied as defaults")
    p.add_argument("--sysid", type=int, default=None, help="SYSID_THISMAV")
    p.add_argument("--seed", type=int, default=0, help="seed of all randomness (deterministic)")
    p.add_argument("--loss", type=float, default=0.0, help="drop probability per frame, both directions")
    p.add_argument("--dup", type=float, default=0.0, help="duplicate probability per frame")
    p.add_argument("--reorder", type=float, default=0.0, help="reorder probability per frame")
    p.add_argument("--delay-ms", type=float, default=0.0, help="added latency per frame (wall ms)")
    p.add_argument("--jitter-ms", type=float, default=0.0, help="random extra latency 0..J ms")
    p.add_argument("--out", action="append", default=[], metavar="udpout:HOST:PORT",
                   help="extra UDP link to HOST:PORT (repeatable)")
    p.add_argument("--world", default=None, metavar="DIR",
                   help="world folder (sitl world --out): the copter's camera photographs it (with "
                        "--images); the rover cannot drive through its buildings, woods, water and blockages")
    p.add_argument("--images", default=None, metavar="OUT", help="write a JPEG per picture here")
    p.add_argument("--gps-warmup", type=float, default=4.0, help="simulated s before the 3-D fix")
    p.add_argument("--ekf-gps", type=float, default=10.0, metavar="S",
                   help="simulated s of good GPS EKF3 waits for before it uses GPS (ArduPilot: 10; "
                        "plus 0-6 s seeded jitter unless 0)")
    p.add_argument("--init", type=float, default=None, metavar="S",
                   help="simulated s of the start-up (init_ardupilot: MISSION_COUNT gets NO_SPACE "
                        "until near its end, a mode set in it is replaced); default 2-3.5 seeded")
    p.add_argument("--gps-noise", type=float, default=None, metavar="M", help="SIM_GPS_NOISE (m)")
    p.add_argument("--wind", default=None, metavar="SPD,DIR", help="SIM_WIND_SPD (m/s), SIM_WIND_DIR (deg from)")
    p.add_argument("--bind", default="0.0.0.0", help="address the TCP ports listen on")
    p.add_argument("--signing-key-file", default=None, metavar="FILE",
                   help="MAVLink2 signing key (64 hex digits or a passphrase; mode 0600): sign every frame "
                        "and drop unsigned ones except on SERIAL0 and RADIO_STATUS, as ArduPilot does")
    p.add_argument("--no-wait", action="store_true",
                   help="boot at once instead of waiting for a client on SERIAL0 (as arducopter "
                        "--serial0 tcp:0; its default tcp:0:wait waits)")
    p.add_argument("--log-level", default="WARNING", help="logging level (INFO shows STATUSTEXT)")
    return p


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    parts = text.split(",")
    if len(parts) != n:
        raise ValueError(f"{what}: expected {n} comma-separated numbers, got {text!r}")
    try:
        return tuple(float(x) for x in parts)
    except ValueError:
        raise ValueError(f"{what}: not a number in {text!r}") from None


def _udp_out(spec: str) -> tuple[str, int]:
    parts = spec.split(":")
    if len(parts) != 3 or parts[0] not in ("udpout", "udp"):
        raise ValueError(f"--out: expected udpout:HOST:PORT, got {spec!r}")
    try:
        return parts[1], int(parts[2])
    except ValueError:
        raise ValueError(f"--out: bad port in {spec!r}") from None


def _config(args: argparse.Namespace):  # noqa: ANN202 - SitlConfig
    from sitl.autopilot.faults import FaultParams
    from sitl.autopilot.runner import CMAC, SitlConfig
    from sitl.ports import instance_of

    home = _floats(args.home, 4, "--home") if args.home else CMAC
    if not (-90 <= home[0] <= 90 and -180 <= home[1] <= 180):
        raise ValueError(f"--home: latitude/longitude out of range: {args.home}")
    for name in ("loss", "dup", "reorder"):
        v = getattr(args, name)
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"--{name}: probability must be in [0, 1], got {v}")
    if args.ekf_gps < 0:
        raise ValueError(f"--ekf-gps must be >= 0, got {args.ekf_gps}")
    if args.speedup <= 0:
        raise ValueError(f"--speedup must be > 0, got {args.speedup}")
    if args.images and not args.world:
        raise ValueError("--images needs --world")
    if args.kind == "copter" and args.world and not args.images:
        raise ValueError("--world and --images must be given together")
    if args.init is not None and args.init <= 0:
        raise ValueError(f"--init must be > 0, got {args.init}")
    if args.instance < 0:
        raise ValueError(f"-I: instance must be >= 0, got {args.instance}")
    instance = instance_of(args.instance)
    if instance != args.instance:  # as arducopter does: SITL_State keeps the instance in a uint8_t
        print(f"sitl: -I {args.instance}: ArduPilot keeps the instance in 8 bits; using instance "
              f"{instance} (TCP {5760 + 10 * instance})", file=sys.stderr)
    wind = _floats(args.wind, 2, "--wind") if args.wind else None
    return SitlConfig(
        kind=args.kind, instance=instance, home=home, speedup=args.speedup,  # type: ignore[arg-type]
        defaults=tuple(f for f in args.defaults.split(",") if f), sysid=args.sysid, seed=args.seed,
        faults=FaultParams(args.loss, args.dup, args.reorder, args.delay_ms, args.jitter_ms),
        udp_out=tuple(_udp_out(s) for s in args.out), world_dir=args.world, images_dir=args.images,
        gps_warmup_s=args.gps_warmup, ekf_gps_s=args.ekf_gps, init_s=args.init,
        gps_noise_m=args.gps_noise, wind=wind,  # type: ignore[arg-type]
        bind_host=args.bind, signing_key_file=args.signing_key_file, wait_serial0=not args.no_wait)


def _join_negative_values(argv: list[str]) -> list[str]:
    """Let ``--home -35.36,149.16,584,353`` work as with arducopter (argparse would see an option)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] in ("--home", "--wind") and i + 1 < len(argv) and argv[i + 1][:1] == "-":
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in WORLD_COMMANDS:
        from sitl.tools import main as world_main

        return int(world_main(argv))
    if argv and argv[0] == "router":
        from sitl.router import main as router_main

        return int(router_main(argv[1:]))
    args = _parser().parse_args(_join_negative_values(argv))
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s: %(message)s")
    from sitl.autopilot.params import ParamFileError
    from sitl.autopilot.runner import run_sitl

    try:
        cfg = _config(args)
        return run_sitl(cfg)
    except (ValueError, ParamFileError) as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"sitl: cannot open links: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":
    sys.exit(main())
