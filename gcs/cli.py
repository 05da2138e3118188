"""The ``gcs`` command line: one sub-command per module in :mod:`gcs.commands`.

Each module in ``gcs.commands`` exposes ``register(subparsers)``, which adds its
parser and sets ``func`` (``args -> int`` exit code) as the handler. Errors a
user can act on are printed as one line on stderr with a non-zero exit code.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import sys
from collections.abc import Sequence

__all__ = ["main", "build_parser", "COMMANDS"]

#: Sub-command modules, in the order ``--help`` lists them.
COMMANDS: tuple[str, ...] = (
    "demo",
    "run",
    "plan",
    "mission",
    "vehicle",
    "mosaic",
    "roads",
    "route",
)


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every sub-command registered."""
    parser = argparse.ArgumentParser(
        prog="gcs",
        description=(
            "Ground-control station for UAV road mapping and UGV routing: plan a survey over a "
            "prior road network, fly it, mosaic the geotagged images, detect passable roads and "
            "drive an ArduPilot rover to its goal on them."
        ),
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"gcs.commands.{name}")
        except ModuleNotFoundError as exc:  # a command still being built
            if exc.name != f"gcs.commands.{name}":
                raise
            continue
        module.register(sub)
    return parser


_NEGATIVE_VALUE = re.compile(r"^-[0-9.]")


def join_negative_values(argv: Sequence[str]) -> list[str]:
    """Attach values that start with a minus sign to their option (``--start -35.3,149.1``).

    argparse takes ``-35.3,149.1`` for an unknown option, so southern latitudes and
    western longitudes could only be given as ``--start=-35.3,149.1``. No option of
    ours starts with a digit, so a ``-<digit>`` word after a long option is its value.

    Examples
    --------
    >>> join_negative_values(["plan", "--start", "-35.36,149.16", "--json"])
    ['plan', '--start=-35.36,149.16', '--json']
    """
    out: list[str] = []
    args = list(argv)
    i = 0
    while i < len(args):
        a = args[i]
        if (a.startswith("--") and "=" not in a and i + 1 < len(args)
                and _NEGATIVE_VALUE.match(args[i + 1])):
            out.append(f"{a}={args[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``gcs`` command; return its exit code."""
    parser = build_parser()
    args = parser.parse_args(join_negative_values(sys.argv[1:] if argv is None else argv))
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
