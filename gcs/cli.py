"""The ``gcs`` command line: one sub-command per module in :mod:`gcs.commands`.

Each module in ``gcs.commands`` exposes ``register(subparsers)``, which adds its
parser and sets ``func`` (``args -> int`` exit code) as the handler. Errors a
user can act on are printed as one line on stderr with a non-zero exit code.
"""

from __future__ import annotations

import argparse
import importlib
import logging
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


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``gcs`` command; return its exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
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
