"""How long a frozen program holds the bench: the session lease's release time, line protocol and Modbus.

    python benchmarks/bench_lease.py [--lease 5] [--repeats 3]

Program A (a bench robot) moves once and then freezes: it keeps its connection open and sends
nothing, as a process stopped by SIGSTOP or a debugger does. Program B starts right after A's last
command and tries to take the bench, as ``tendonlab bench home`` from another terminal would
(line protocol: ``OPEN`` retried every 50 ms; Modbus: the owner register read every 50 ms). The
time from A's last command to B's first executed HOME is the release time; the lease is the
PLC's (``bench serve --lease S``). Both PLCs run in this process, on TCP loopback, instant motors.
Prints a JSON report.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from tendonlab.robots.bench import BenchRobot, ModbusBenchRobot
from tendonlab.virtual.bench import VirtualBench
from tendonlab.virtual.modbus_bench import ModbusBench


def _loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


def release_time(transport: str, lease: float) -> float:
    """Seconds from a frozen program's last command to another program's executed HOME."""
    if transport == "line":
        bench, make = VirtualBench("cc", speed=None, natnet=False, lease=lease), BenchRobot
        options = {"session_wait": lease + 2.0}
    else:
        bench, make = ModbusBench("cc", speed=None, natnet=False, lease=lease), ModbusBenchRobot
        options = {"owner_wait": lease + 2.0}
    with bench:
        frozen = make(bench.url)
        frozen.connect()
        frozen.move([1.0, 0.0, 0.0])
        last = time.monotonic()  # A's last line; from here it sends nothing
        homes = len([e for e in bench.plc.log if e.verb == "HOME"])
        with make(bench.url, **options) as other:
            other.home()
        done = [e for e in bench.plc.log if e.verb == "HOME"]
        assert len(done) == homes + 1, "the second program's HOME was not executed"
        seconds = time.monotonic() - last
        frozen.link.close()  # never resumed
    return seconds


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--lease", type=float, default=5.0, help="the PLCs' lease, s (default 5, the virtual bench's)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    report = {"lease_s": args.lease, "loadavg_before": _loadavg()}
    for transport in ("line", "modbus"):
        times = [release_time(transport, args.lease) for _ in range(args.repeats)]
        report[transport] = {"release_s": [round(t, 3) for t in times], "mean_s": round(sum(times) / len(times), 3),
                             "after_the_lease_s": round(sum(times) / len(times) - args.lease, 3)}
    report["loadavg_after"] = _loadavg()
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
