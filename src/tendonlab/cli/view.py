"""``tendonlab view``: the live lab console in the browser, or the replay of a recorded run."""

from __future__ import annotations

import json
import sys

from tendonlab.cli._common import (
    add_json_option,
    add_robot_options,
    command_parser,
    robot_from_args,
)
from tendonlab.cli.numbers import NONNEGATIVE, PORT, POSITIVE, Number
from tendonlab.cli.predict import add_controller_option, controller_from_args
from tendonlab.view.safety import remote_policy
from tendonlab.view.serving import serve_until_stopped

#: The safety rules, printed after the examples of ``--help``.
SAFETY = (
    "Safety: the page is served on 127.0.0.1 unless --host is given. On any other address anyone who can reach "
    "the port could move the robot: the page is then read-only unless --allow-remote-control. The emergency stop "
    "halts any motion before its next command and homes; a move already sent to a bench finishes first, so the "
    "bench's own emergency stop stays within reach. See docs/console.md."
)


def register(sub) -> None:
    p = command_parser(
        sub, "view",
        help="the live lab console in the browser (jog, reach, follow, emergency stop), or a replay",
        description=(
            "Serve a web page (viser) that shows the robot live: the backbone of the current command (the robot's model, "
            "or through a calibration for a measured robot), the measured tip and backbone markers, the target, the "
            "trajectory and its progress, the workspace and the error over time; with one slider per cable (mm, on the "
            "rails), Step +-0.1 mm, Canonical, Home, Reach (a typed or picked point, with the controller and --feedback K), "
            "Follow / Pause / Stop, a status pane (PLC identity, state, link statistics, limit switches; tracker rate and "
            "occlusions) and an emergency stop. Every command goes through the same robot interface and rails check as "
            "the other commands; a refused one moves nothing and its message shows on the page. Several viewers see the "
            "same state; one holds control (Take control). With --replay PATH it replays a dataset, a follow run folder "
            "or a collect journal on a time slider instead, coloured by error. Prints the page's address and one line per "
            "command sent or refused, and the session's counts when it stops (--json: the address and the session as "
            "JSON). Runs until Ctrl-C (or --duration); --ready-file is a handshake for scripts, replaced by every start.\n\n"
            + SAFETY
        ),
        examples=[
            "tendonlab view --robot sim:structure1 --controller cc --trajectory circle.csv",
            "tendonlab view --robot bench:socket://127.0.0.1:5020 --tracker natnet:127.0.0.1 --controller cc:cal.json --feedback 3",
            "tendonlab view --replay ../shared/data/armlab/measured.csv --speed 100",
        ],
    )
    add_robot_options(p, required=False)
    add_controller_option(p, required=False)
    p.add_argument("--replay", metavar="PATH", default=None, help="replay a dataset, a follow run folder or a collect journal instead")
    p.add_argument("--trajectory", metavar="FILE", default=None, help="trajectory CSV (x,y,z mm) to show and follow")
    p.add_argument("--feedback", type=Number(int, low=0, high=50), default=0, metavar="K", help="corrective moves per target for Reach and Follow")
    p.add_argument("--calibration", metavar="FILE", default=None,
                   help="calibration JSON: draws a measured robot's backbone; a replay's errors are measured against it")
    p.add_argument("--host", default="127.0.0.1", help="address to serve the page on (127.0.0.1: this computer only)")
    p.add_argument("--port", type=PORT, default=8080, help="TCP port of the page; the next free one if taken, 0: any")
    p.add_argument("--allow-remote-control", action="store_true", help="let a page served on a network address move the robot")
    p.add_argument("--rate", type=Number(float, above=0, high=1000), default=40.0, help="live updates of the page per second")
    p.add_argument("--speed", type=POSITIVE, default=1.0, help="replay: starting play speed, 0.5, 1, 2, 5, 10, 100 or 1000")
    p.add_argument("--duration", type=NONNEGATIVE, default=None, help="stop after this many seconds (none: until Ctrl-C)")
    p.add_argument("--ready-file", metavar="FILE", default=None, help="write the page's address as JSON here once serving")
    add_json_option(p)
    p.set_defaults(func=run)


def run(args) -> int:
    if (args.robot is None) == (args.replay is None):
        raise ValueError("view: give --robot SPEC for the live console or --replay PATH for a replay (one of them)")
    if args.feedback < 0:
        raise ValueError(f"--feedback {args.feedback}: must be >= 0")
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port {args.port}: outside the TCP port range 0..65535")
    import rich  # viser's own messages (its banner, "Server stopped") go to stderr: stdout holds this command's output

    from tendonlab.view import Console, Replay, load_recording  # lazy: viser (the optional extra tendonlab[view])

    rich.reconfigure(stderr=True)

    read_only, warning = remote_policy(args.host, args.allow_remote_control)
    if warning:
        print(warning, file=sys.stderr, flush=True)
    if args.replay is not None:
        replay = Replay(load_recording(args.replay, calibration=args.calibration), host=args.host, port=args.port, speed=args.speed)
        info = {"url": replay.url, "replay": args.replay, "rows": len(replay.recording)}
        _announce(args, info, f"view: replay of {args.replay} ({len(replay.recording)} rows) on {replay.url}")
        serve_until_stopped(replay.close, info, duration=args.duration, ready_file=args.ready_file)
        return 0
    log = None if args.json else (lambda line: print(line, flush=True))
    with robot_from_args(args) as robot:
        controller = controller_from_args(args, robot=robot) if args.controller else None
        console = Console(robot, controller=controller, feedback=args.feedback, trajectory=args.trajectory,
                          calibration=args.calibration, host=args.host, port=args.port,
                          allow_remote_control=args.allow_remote_control, rate=args.rate, log=log)
        info = {"url": console.url, "robot": args.robot, "read_only": console.read_only, "backbone": console.model_source}
        controls = "read-only" if console.read_only else "controls on"
        _announce(args, info, f"view: console of {args.robot} on {console.url} ({controls}; backbone from {console.model_source})")
        serve_until_stopped(console.close, info, duration=args.duration, ready_file=args.ready_file)
    session = {**info, "commands": len(console.commands), "refused": console.refused,
               "last_command_mm": console.command.tolist()}
    if args.json:
        print(json.dumps(session), flush=True)
    else:
        print(f"view: {session['commands']} commands sent, {session['refused']} refused", flush=True)
    return 0


def _announce(args, info: dict, line: str) -> None:
    print(json.dumps(info) if args.json else line, flush=True)
