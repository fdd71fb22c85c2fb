"""Options and helpers shared by several commands."""

from __future__ import annotations

import argparse
import json
import sys

from tendonlab.jsonutil import to_jsonable
from tendonlab.robots.spec import ROBOTS, make_robot


def add_robot_options(parser: argparse.ArgumentParser, *, required: bool = True, default: str | None = None) -> None:
    kinds = "; ".join(f"{k}: {h}" for k, h in ROBOTS.kinds().items())
    parser.add_argument(
        "--robot",
        required=required and default is None,
        default=default,
        metavar="SPEC",
        help=f"robot to drive ({kinds})",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of everything random: simulated non-idealities, and training where the command trains (default 0)",
    )
    parser.add_argument(
        "--tracker",
        metavar="SPEC",
        default=None,
        help="motion-capture tracker for a bench robot, e.g. natnet:127.0.0.1",
    )


def robot_from_args(args: argparse.Namespace):
    options = {"seed": args.seed}
    if getattr(args, "tracker", None):
        options["tracker"] = args.tracker
    return make_robot(args.robot, **options)


def print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, default=to_jsonable)
    sys.stdout.write("\n")

