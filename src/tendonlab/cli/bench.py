"""``tendonlab bench``: the virtual bench (``serve``) and direct commands to a bench PLC."""

from __future__ import annotations

import argparse
import json

from tendonlab.bench import protocol as P
from tendonlab.cli._common import (
    add_config_option,
    add_json_option,
    add_robot_options,
    command_parser,
    report,
    robot_from_args,
    spec_help,
    subcommands,
)
from tendonlab.cli.numbers import NONNEGATIVE, POSITIVE, SEED, Number
from tendonlab.jsonutil import to_jsonable
from tendonlab.robots.bench import BenchRobot
from tendonlab.virtual.bench import VirtualBench
from tendonlab.virtual.faults import FAULT_KINDS
from tendonlab.virtual.modbus_bench import MODBUS_FAULT_KINDS, ModbusBench
from tendonlab.virtual.serve import serve


def _speed(text: str):
    if text == "instant":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speed: {text!r} is neither a number of mm/s nor 'instant'") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"--speed: must be > 0 mm/s, got {value}")
    return value


def _port(option: str):
    """An argparse type: a TCP port number 0..65535 (0: a free one), named ``option`` in errors."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option}: {text!r} is not a port number") from None
        if not 0 <= value <= 65535:
            raise argparse.ArgumentTypeError(f"{option}: {value} is outside the TCP port range 0..65535 (0: a free one)")
        return value

    return parse


def register(sub) -> None:
    p = command_parser(
        sub, "bench",
        help="the test bench: run a virtual bench, or query / home a bench PLC",
        description="The test bench: `bench serve` plays the PLC and Motive with a simulated robot (the virtual "
                    "bench); `bench identify` and `bench home` talk to a bench PLC (real or virtual).",
        examples=["tendonlab bench serve --port 5020", "tendonlab bench identify --robot bench:socket://127.0.0.1:5020"],
    )
    inner = subcommands(p, "bench_command")

    s = command_parser(
        inner, "serve",
        help="play the bench's PLC (pty or TCP) and Motive (NatNet) with a simulated robot",
        description=(
            "Run a virtual test bench until Ctrl-C: a PLC speaking the bench protocol "
            "(docs/bench-protocol.md) over a pseudo-terminal or a TCP port on HOST, moving a "
            "simulated robot with realistic timing, and a NatNet server streaming its tip (rigid body 1) "
            "and backbone markers (model 2). With --modbus-tcp or --modbus-rtu --pty the PLC implements the "
            "Modbus register map (docs/bench-modbus.md) on a pymodbus server instead, with the same motors and "
            "limit switches. Prints where it serves, and its statistics when it stops "
            "(--json: both as JSON lines). --ready-file is a handshake for scripts: it is replaced by "
            "every serve (it holds the address of the bench now running), so it takes no --overwrite."
        ),
        examples=[
            "tendonlab bench serve --port 5020",
            "tendonlab bench serve --port 0 --natnet-port 0 --speed instant --fault-rate 0.05 --ready-file ready.json --json",
            "tendonlab bench serve --modbus-tcp 127.0.0.1:5020 --fault-rate 0.02",
            "tendonlab bench serve --modbus-rtu --pty --map my_map.toml",
            "tendonlab collect --robot bench:modbus-tcp://127.0.0.1:5020 --tracker natnet:127.0.0.1 --out d.parquet",
            "tendonlab -v collect --robot bench:socket://127.0.0.1:5020 --tracker natnet:127.0.0.1 --step 2.5 --out bench.parquet",
        ],
    )
    where = s.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="serve on a new pseudo-terminal (its path is printed)")
    where.add_argument("--port", type=_port("--port"), default=0, help="TCP port on HOST (default 0: a free one, printed)")
    s.add_argument("--host", default="127.0.0.1", help="address to listen on")
    modbus = s.add_mutually_exclusive_group()
    modbus.add_argument(
        "--modbus-tcp", nargs="?", const="", default=None, metavar="HOST:PORT",
        help="serve the Modbus register map over Modbus TCP (default: --host and --port)",
    )
    modbus.add_argument("--modbus-rtu", action="store_true", help="serve the Modbus register map over Modbus RTU (needs --pty)")
    s.add_argument("--map", default=None, metavar="MAP.toml", help="Modbus register map (default: the reference map of docs/bench-modbus.md)")
    s.add_argument("--heartbeat-ms", type=Number(int, low=1, high=65535), default=10, help="Modbus: period of the heartbeat counter, ms")
    s.add_argument("--freeze", type=POSITIVE, default=0.3, help="Modbus: seconds a 'heartbeat' fault freezes the heartbeat")
    s.add_argument("--robot", default="sim:structure1", metavar="SPEC", help=spec_help("simulated robot behind the PLC"))
    s.add_argument("--seed", type=SEED, default=0, help="seed of the robot, the faults and the tracker noise")
    s.add_argument("--speed", type=_speed, default=5.0, help="runner speed, mm/s, or 'instant' (default 5)")
    s.add_argument("--fault-rate", type=Number(float, low=0, high=0.5), default=0.0, help="probability that a reply line is faulted")
    s.add_argument(
        "--faults", default=None,
        help=f"fault kinds to draw from, comma-separated (default all: {','.join(FAULT_KINDS)}; "
        f"Modbus: {','.join(MODBUS_FAULT_KINDS)})",
    )
    s.add_argument("--stall", type=POSITIVE, default=1.0, help="seconds a 'stall' fault freezes the PLC")
    s.add_argument("--disconnect", type=POSITIVE, default=0.5, help="seconds a 'disconnect' fault unplugs a pty")
    s.add_argument("--switch-at", type=POSITIVE, default=None, help="limit switches at +-MM from home (default: just beyond the range)")
    s.add_argument("--range", type=POSITIVE, default=None, help="travel the PLC accepts, +-MM (default: the robot's rail)")
    s.add_argument("--natnet-port", type=_port("--natnet-port"), default=1510, help="NatNet command port (default 1510, as Motive; 0: a free one)")
    s.add_argument("--no-natnet", action="store_true", help="do not stream NatNet frames")
    s.add_argument("--frame-rate", type=Number(float, above=0, high=10000), default=240.0, help="NatNet frames per second")
    s.add_argument("--dropout", type=Number(float, low=0, high=0.99), default=0.0, help="probability a marker is occluded in a frame")
    s.add_argument("--lease", type=Number(float, above=0, high=65.535), default=P.LEASE_S, metavar="S",
                   help=f"seconds the PLC keeps a session whose program sends nothing (default {P.LEASE_S:g}): a program "
                        "that vanished or froze releases the bench after it, never during a motion")
    s.add_argument("--duration", type=NONNEGATIVE, default=None, help="stop after this many seconds (default: run until Ctrl-C)")
    s.add_argument("--ready-file", default=None, metavar="FILE", help="write the URL and NatNet SPEC as JSON here once serving")
    add_config_option(s)
    add_json_option(s)
    s.set_defaults(func=run_serve)

    i = command_parser(
        inner, "identify",
        help="ask a bench PLC who it is and where its runners are (ID, STATUS)",
        description="Connect to a bench PLC, ask ID and STATUS, and print its identity (firmware, protocol, "
                    "cables, rails) and the runners' positions.",
        examples=["tendonlab bench identify --robot bench:socket://127.0.0.1:5020",
                  "tendonlab bench identify --robot 'bench:/dev/ttyUSB0?baud=115200' --json"],
    )
    add_robot_options(i, seed_help="seed of a simulated robot's non-idealities (not used by a bench)")
    add_json_option(i)
    i.set_defaults(func=run_identify)
    h = command_parser(
        inner, "home",
        help="send a bench robot home (also clears a limit-switch FAULT)",
        description="Send the robot home and wait until it is there; on a bench this also clears a limit-switch FAULT.",
        examples=["tendonlab bench home --robot bench:socket://127.0.0.1:5020", "tendonlab bench home --robot bench:/dev/ttyUSB0 --json"],
    )
    add_robot_options(h, seed_help="seed of a simulated robot's non-idealities (not used by a bench)")
    add_json_option(h)
    h.set_defaults(func=run_home)


def _modbus_options(args) -> dict | None:
    """The transport options of a Modbus bench, or None for the line protocol; refuses bad combinations."""
    if args.modbus_rtu:
        if not args.pty:
            raise ValueError("--modbus-rtu: the virtual bench serves Modbus RTU on a pseudo-terminal; add --pty")
        return {"transport": "modbus-rtu"}
    if args.modbus_tcp is None:
        for flag, value in (("--map", args.map), ("--heartbeat-ms", args.heartbeat_ms != 10 or None), ("--freeze", args.freeze != 0.3 or None)):
            if value:
                raise ValueError(f"{flag} applies to a Modbus bench only (add --modbus-tcp or --modbus-rtu --pty)")
        return None
    if args.pty:
        raise ValueError("--modbus-tcp serves TCP; for a pseudo-terminal use --modbus-rtu --pty")
    host, port = args.host, args.port
    if args.modbus_tcp:
        host, sep, text = args.modbus_tcp.rpartition(":")
        if not sep or not host or not text.isdigit() or not 0 <= int(text) <= 65535:
            raise ValueError(f"--modbus-tcp {args.modbus_tcp!r}: expected HOST:PORT with a port 0..65535 (0: a free one)")
        if args.port:
            raise ValueError(f"--modbus-tcp {args.modbus_tcp} names the port; leave out --port {args.port}")
        port = int(text)
    return {"transport": "modbus-tcp", "host": host, "port": port}


def run_serve(args) -> int:
    modbus = _modbus_options(args)
    faults = None if args.faults is None else [k.strip() for k in args.faults.split(",") if k.strip()]
    common = dict(
        seed=args.seed, speed=args.speed, fault_rate=args.fault_rate, faults=faults, disconnect_s=args.disconnect,
        natnet=not args.no_natnet, natnet_port=args.natnet_port, frame_rate=args.frame_rate, dropout=args.dropout,
        range_mm=args.range, switch_mm=args.switch_at, lease=args.lease,
        keep_log=False,  # the audit log is for in-process tests; a served bench may run for days
    )
    if modbus is None:
        bench = VirtualBench(
            args.robot, transport="pty" if args.pty else "tcp", host=args.host, port=args.port, stall_s=args.stall, **common
        )
    else:
        bench = ModbusBench(
            args.robot, register_map=args.map, heartbeat_ms=args.heartbeat_ms, freeze_s=args.freeze, **modbus, **common
        )
    announce = _announce_json if args.json else _announce
    stats = serve(bench, duration=args.duration, ready_file=args.ready_file,
                  about={"robot": args.robot, "speed_mm_s": args.speed}, on_ready=announce)
    if args.json:
        print(json.dumps({"stats": stats}, default=to_jsonable), flush=True)
    else:
        shown = ", ".join(f"{k} {v}" for k, v in stats.items() if isinstance(v, (int, float)))
        print(f"virtual bench stopped: {shown}", flush=True)
    return 0


def _announce(info: dict) -> None:
    print(f"virtual bench: PLC on {info['url']} (robot SPEC bench:{info['url']})", flush=True)
    if info["natnet"]:
        print(f"virtual bench: NatNet on {info['natnet']} (tracker SPEC {info['natnet']})", flush=True)


def _announce_json(info: dict) -> None:
    print(json.dumps({"ready": info}, default=to_jsonable), flush=True)


def run_identify(args) -> int:
    robot = robot_from_args(args)
    if not isinstance(robot, BenchRobot):
        raise ValueError(f"--robot {args.robot}: not a bench robot (use bench:URL)")
    with robot:
        result = {"identity": robot.identity.__dict__, "status": robot.link.status()}
    return report(result, args, lambda r: "\n".join(f"{k}: {v}" for k, v in {**r["identity"], "status": r["status"]}.items()))


def run_home(args) -> int:
    with robot_from_args(args) as robot:
        robot.home()
        name = robot.name
    return report({"robot": name, "home": True}, args, f"{args.robot}: home")
