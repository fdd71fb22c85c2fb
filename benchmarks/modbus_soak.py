"""Modbus soak: a full 30,301-move collection through the virtual Modbus bench with faults, killed
and resumed, and the driver's overhead per move on loopback.

    python benchmarks/modbus_soak.py [--step 0.1] [--fault-rate 0.02] [--kills 0.3,0.7]
                                     [--transport modbus-tcp|modbus-rtu] [--overhead 2000] [--out DIR]

The virtual bench (the pymodbus server of ``tendonlab bench serve --modbus-tcp`` or
``--modbus-rtu --pty``, instant motors, NatNet stream) runs in this process, so its PLC's own log
of executed commands can be audited; the collection runs as ``tendonlab collect --robot
bench:modbus-tcp://...`` in a child process, killed with SIGKILL when the journal holds each
fraction of ``--kills`` of the grid and started again until it finishes (the kill and resume loop
of ``soak_bench.py``). Every Modbus request is faulted with probability ``--fault-rate``, the kind
drawn from timeout (request or response lost), exception response, dropped connection (RTU: a dead
line), stale status block and frozen heartbeat. On TCP a second program (``--intrude-s``) writes a
HOME with its own owner id while the collection owns the bench, as ``tendonlab bench home`` from
another terminal would: every write must be refused (exception 03), and no row may be wrong.

Checks (the run fails loudly if one does not hold): the dataset reads back valid and holds every
grid action exactly once, in order; the PLC executed no command number twice and at most one
extra move per kill (the move in flight when the process died); every recorded tip is within 1 mm
of the true tip of the last execution of its action; at least 1 % of the requests were faulted.

Then ``--overhead`` MOVE commands (fault-free, instant motors) are timed from a separate process
against the same kind of server, Modbus and, for comparison, the line protocol: wall time and the
driver's CPU time per move. Prints a JSON report.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
from soak_bench import _uptime, check_collection, collect_command, run_killed_and_resumed, soak_setup

from tendonlab.bench import modbus_map as M
from tendonlab.robots import make_robot
from tendonlab.virtual.bench import VirtualBench
from tendonlab.virtual.modbus_bench import ModbusBench


class ModbusIntruder(threading.Thread):
    """Every ``period`` s, while the collection owns the bench (``bench.plc.owner``), a client with
    its own owner id writes a HOME block; counts the writes and the refusals (exception 03)."""

    OWNER = 4242

    def __init__(self, bench: ModbusBench, period: float) -> None:
        super().__init__(name="modbus-intruder", daemon=True)
        self.bench, self.period, self.stop = bench, period, threading.Event()
        self.writes = self.refused = 0
        self.obeyed: list[str] = []

    def run(self) -> None:
        from pymodbus.client import ModbusTcpClient

        m, seq = self.bench.register_map, 40000
        client = ModbusTcpClient(self.bench.host, port=self.bench.port, timeout=1.0, retries=0)
        while not self.stop.wait(self.period):
            # While the collection owns the bench with time left on its lease (a free bench, or one whose
            # killed owner's lease is about to end, another program may take: that is not an intrusion).
            held = lambda: (self.bench.plc.owner not in (0, self.OWNER)  # noqa: E731
                            and self.bench.plc.lease_left(time.monotonic()) > self.bench.plc.lease / 2)
            if not held() or not (client.connected or client.connect()):
                continue
            seq += 1
            try:
                reply = client.write_registers(m.command.start, m.encode_command([0, 0, 0], M.HOME, seq, self.OWNER), device_id=1)
            except Exception:  # noqa: BLE001 - a faulted request (timeout, dropped connection): try again later
                continue
            self.writes += 1
            if reply.isError() and reply.exception_code == M.E_OWNED:
                self.refused += 1
            elif not reply.isError() and held():
                self.obeyed.append(f"HOME seq {seq} written while owner {self.bench.plc.owner} held the bench")
        client.close()


def overhead_client(url: str, moves: int) -> dict:
    """In a child process: ``moves`` MOVE commands to ``url`` (no tracker); wall and CPU ms per move."""
    rng = np.random.default_rng(0)
    targets = np.round(rng.uniform(0, 10, (moves, 3)), 3)
    with make_robot(f"bench:{url}") as robot:
        robot.home()
        wall, cpu = time.perf_counter(), time.process_time()
        for d in targets:
            robot.move(d)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return {"url": url, "moves": moves, "wall_ms_per_move": round(1000 * wall / moves, 3), "driver_cpu_ms_per_move": round(1000 * cpu / moves, 3)}


def measure_overhead(moves: int, transport: str) -> list[dict]:
    """Time ``moves`` MOVEs from a child process against a fault-free Modbus bench and a line bench."""
    out = []
    for bench in (ModbusBench("cc", transport=transport, speed=None, natnet=False),
                  VirtualBench("cc", transport="pty" if transport == "modbus-rtu" else "tcp", speed=None, natnet=False)):
        with bench:
            url = bench.url
            code = f"import json, sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import modbus_soak; " \
                   f"print(json.dumps(modbus_soak.overhead_client({url!r}, {moves})))"
            result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
            if result.returncode:
                raise SystemExit(f"overhead client failed: {result.stderr[-2000:]}")
            out.append(json.loads(result.stdout.strip().splitlines()[-1]))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--step", type=float, default=0.1, help="grid step, mm (0.1: 30,301 moves)")
    parser.add_argument("--fault-rate", type=float, default=0.02, help="probability a Modbus request is faulted (default 0.02)")
    parser.add_argument("--kills", default="0.3,0.7", help="fractions of the grid at which the collection is killed")
    parser.add_argument("--transport", choices=("modbus-tcp", "modbus-rtu"), default="modbus-tcp")
    parser.add_argument("--frame-rate", type=float, default=500.0, help="NatNet frame rate, Hz")
    parser.add_argument("--link", default="ack_timeout=0.15&done_margin=0.2&retries=8&heartbeat_timeout=1",
                        help="bench SPEC link options")
    parser.add_argument("--intrude-s", type=float, default=0.5, help="s between a second program's HOME writes (TCP; 0: none)")
    parser.add_argument("--overhead", type=int, default=2000, help="MOVEs timed for the driver overhead (0: skip)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="folder for the dataset (default: a temporary one)")
    args = parser.parse_args()

    out, journal, grid, kills = soak_setup(args, "tendonlab-modbus-soak-")
    load_before = _uptime()
    started = time.perf_counter()
    with ModbusBench(
        "sim:structure1", transport=args.transport, seed=args.seed, speed=None, fault_rate=args.fault_rate,
        disconnect_s=0.2, freeze_s=0.3, frame_rate=args.frame_rate,
    ) as bench:
        intruder = ModbusIntruder(bench, args.intrude_s) if args.transport == "modbus-tcp" and args.intrude_s > 0 else None
        if intruder is not None:
            intruder.start()
        try:
            runs = run_killed_and_resumed(collect_command(bench, args, out), journal, len(grid), kills)
        finally:
            if intruder is not None:
                intruder.stop.set()
                intruder.join(5)
        wall = time.perf_counter() - started
        log = list(bench.plc.log)
        stats = bench.stats()
    load_after = _uptime()

    seen: dict[int, int] = {}
    doubles = 0
    for i, entry in enumerate(log):  # a number repeats only after 65,535 commands (it wraps)
        if entry.seq in seen and i - seen[entry.seq] < 30000:
            doubles += 1
        seen[entry.seq] = i
    assert doubles == 0, f"{doubles} command numbers executed twice"
    if intruder is not None:
        assert not intruder.obeyed, f"a second program was obeyed: {intruder.obeyed[:3]}"
    checks = check_collection(out, journal, grid, [e for e in log if e.verb == "MOVE"], kills)
    fraction = stats["faults_total"] / max(stats["requests"], 1)
    if args.fault_rate >= 0.01:
        assert fraction >= 0.01, f"only {fraction:.4f} of the requests were faulted"
    report = {
        "transport": args.transport,
        "grid_moves": len(grid),
        **checks,
        "runs": runs,
        "wall_s": round(wall, 1),
        "ms_per_action": round(1000 * wall / len(grid), 2),
        "fault_rate_per_request": args.fault_rate,
        "requests": stats["requests"],
        "faults_injected": stats["faults_injected"],
        "faults_total": stats["faults_total"],
        "faulted_request_fraction": round(fraction, 4),
        "commands_executed": stats["commands_executed"],
        "repeats_not_executed": stats["repeats_not_executed"],
        "old_ignored": stats["old_ignored"],
        "commands_executed_twice": doubles,
        "second_program": None if intruder is None else {"home_writes": intruder.writes, "refused": intruder.refused,
                                                          "writes_refused_by_the_plc": stats["writes_refused"]},
        "loadavg_before": load_before,
        "loadavg_after": load_after,
        "dataset": str(out),
    }
    if args.overhead:
        report["overhead"] = measure_overhead(args.overhead, args.transport)
        report["loadavg_after_overhead"] = _uptime()
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
