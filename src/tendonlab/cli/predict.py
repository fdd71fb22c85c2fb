"""``tendonlab predict``: commands (d1..dn, mm) for targets (x,y,z, mm) from any controller SPEC."""

from __future__ import annotations

import time

from tendonlab.cli._common import (
    add_json_option,
    add_output_option,
    command_parser,
    refuse_existing,
    report,
    spec_help,
)
from tendonlab.cli.numbers import NONNEGATIVE
from tendonlab.control import make_controller
from tendonlab.control.base import ControllerError
from tendonlab.control.gate import SafetyGate, check_limit
from tendonlab.data.tables import action_columns, write_table
from tendonlab.kinematics.reachability import DEFAULT_MAX_DISTANCE_MM
from tendonlab.rails import Rails
from tendonlab.robots.spec import make_robot
from tendonlab.trajectories import load_trajectory


def add_controller_option(parser, *, required: bool = True) -> None:
    """``--controller SPEC``, ``--nearest`` and ``--max-distance`` (targets far from the workspace)."""
    parser.add_argument(
        "--controller", required=required, metavar="SPEC",
        help=spec_help("controller: model:PATH (learned model, option ?refine=K), cc (nominal constant-curvature IK, base frame), "
                       "cc:CALIBRATION.json (calibrated IK, tracker frame), agent:PATH (RL agent) ..."),
    )
    parser.add_argument("--nearest", action="store_true",
                        help="aim targets far outside the workspace at their nearest reachable point instead of refusing them")
    parser.add_argument("--max-distance", type=NONNEGATIVE, default=DEFAULT_MAX_DISTANCE_MM,
                        help="refuse targets farther than this from the reachable workspace, mm")


def controller_from_args(args, robot=None):
    """The controller a SPEC names (each kind's module loads only when it is built); its far-target
    limit is --max-distance (NaN, infinite or negative refused), none with --nearest."""
    options = {"nearest": args.nearest, "max_distance": None if args.nearest else check_limit(args.max_distance, "--max-distance")}
    if robot is not None:
        options["robot"] = robot
    return make_controller(args.controller, **options)


def check_nominal_rails(controller) -> None:
    """Refuse a controller for other rails than the nominal robot's (commands with no --robot)."""
    if controller.rails != Rails():
        rails, nominal = controller.rails, Rails()
        raise ControllerError(
            f"{controller.name} was made for {rails.n_cables} cables on 0..{rails.max_displacement:g} mm rails; "
            f"the nominal robot has {nominal.n_cables} cables on 0..{nominal.max_displacement:g} mm "
            "(pass --robot SPEC for the robot the commands are for)"
        )


def register(sub) -> None:
    p = command_parser(
        sub, "predict",
        help="cable displacements for target points from a controller",
        description=(
            "Read targets (CSV x,y,z in mm, in the frame of the data the controller was made for; header optional) "
            "and write the commands (CSV d1..dn in mm, one per cable of the controller, one row per target). NaN targets and targets farther than "
            "--max-distance from the reachable workspace are refused naming the row, unless --nearest. A controller made for "
            "other cables or rails than --robot's (default: the nominal robot), or for another frame than the targets "
            "file names, is refused. --targets is a table of points, not a dataset (hence not --data)."
        ),
        examples=[
            "tendonlab predict --controller cc --targets targets.csv --out commands.csv",
            "tendonlab predict --controller model:model.safetensors --robot sim:structure1 --targets circle.csv --out d.csv --json",
        ],
    )
    add_controller_option(p)
    p.add_argument("--robot", metavar="SPEC", default=None,
                   help=spec_help("robot the commands are for: the controller must have its cables, rails and frame, as in follow "
                                  f"(default: the nominal robot, {Rails().n_cables} cables on 0..{Rails().max_displacement:g} mm rails)"))
    p.add_argument("--targets", required=True, metavar="FILE", help="CSV of targets x,y,z (mm)")
    add_output_option(p, metavar="FILE", help="CSV to write: d1..dn (mm)")
    add_json_option(p)
    p.set_defaults(func=run)


def run(args) -> int:
    out = refuse_existing(args.out, args.overwrite)
    trajectory = load_trajectory(args.targets)
    # Open loop: the commands answer targets in the controller's frame (an agent's too), and
    # the one gate checks them (frame, rails, far targets) as for any command sent to a robot.
    if args.robot:
        with make_robot(args.robot) as robot:
            controller = controller_from_args(args, robot=robot)
            gate = SafetyGate(controller, robot, open_loop=True)
    else:
        controller = controller_from_args(args)
        check_nominal_rails(controller)
        gate = SafetyGate(controller, None, open_loop=True)
    targets = gate.check_targets(trajectory.points, frame=trajectory.frame)
    started = time.perf_counter()
    commands = gate.check_command(controller.predict(targets))
    seconds = time.perf_counter() - started
    write_table(out, commands, action_columns(commands.shape[1]))
    result = {"controller": controller.name, "targets": len(targets), "out": str(out), "seconds": round(seconds, 4),
              "per_target_ms": round(1e3 * seconds / len(targets), 4)}
    return report(result, args, lambda r: f"wrote {r['targets']} commands of {r['controller']} to {r['out']} "
                                          f"({r['per_target_ms']:.3g} ms per target)")
