"""The ``tendonlab`` command: thin commands over the library.

Each module of :data:`COMMANDS` defines ``register(subparsers)`` that adds its command there;
the command's function gets the parsed arguments and returns an exit code. Known errors (bad
input, unknown SPEC, a robot fault) print one line and exit with 2 (set ``TENDONLAB_DEBUG=1``
for the traceback).
"""

from __future__ import annotations

import argparse
import os
import sys

from tendonlab._version import __version__
from tendonlab.cli import (
    bench,
    calibrate,
    collect,
    dataset,
    follow,
    forward,
    predict,
    repeatability,
    reproduce,
    train,
    trajectory,
    twin,
    workspace,
)

#: The command modules, in the order ``tendonlab --help`` lists them.
COMMANDS = (bench, calibrate, collect, dataset, follow, forward, predict, repeatability, reproduce, train, trajectory, twin, workspace)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tendonlab",
        description=(
            "Toolkit for cable-driven continuum robots: models, simulated / data-twin / bench "
            "robots, datasets, learned controllers, and the thesis's experiments. Units: mm, rad, s."
        ),
    )
    parser.add_argument("--version", action="version", version=f"tendonlab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in COMMANDS:
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, RuntimeError, OSError) as exc:
        if os.environ.get("TENDONLAB_DEBUG"):
            raise
        # ValueError covers DatasetError, RailError, SpecError, WorkspaceError; RuntimeError
        # covers RobotError. The message names the thing and the limit; a traceback adds nothing.
        print(f"tendonlab {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"tendonlab {args.command}: interrupted", file=sys.stderr)
        return 130
