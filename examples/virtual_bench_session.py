"""A session on the virtual bench from Python: serve the bench, collect a small grid over the bench
protocol and NatNet, and run the repeatability test (Experiment 1) on it.

Everything a real bench does runs here: a PLC speaking the line protocol over TCP (with
optional injected faults), runners with limit switches, and a NatNet stream of the tip.

    python examples/virtual_bench_session.py --out bench-session
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tendonlab import collect
from tendonlab.experiments.repeatability import homing_test
from tendonlab.robots.bench import BenchRobot
from tendonlab.virtual.bench import VirtualBench


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench-session", help="folder for the dataset (must not hold one already)")
    parser.add_argument("--fault-rate", type=float, default=0.02, help="share of PLC replies faulted (default 0.02)")
    parser.add_argument("--quick", action="store_true", help="a coarser grid and fewer homing moves")
    args = parser.parse_args(argv)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    step, moves = (2.5, 10) if args.quick else (1.0, 50)
    # Instant runners keep the example short; speed=5.0 is the thesis bench's 5 mm/s.
    with VirtualBench("sim:structure1", seed=0, speed=None, fault_rate=args.fault_rate) as bench:
        print(f"PLC at {bench.url}, NatNet at {bench.natnet_spec}")
        with BenchRobot(bench.url, tracker=bench.natnet_spec) as robot:
            data = collect(robot, out / "grid.parquet", step=step, progress=False)
            print(f"collected {len(data)} rows into {out / 'grid.parquet'}")
            homing = homing_test(robot, moves=moves, seed=0)
            print(f"homing: {moves} random moves, home error mean {homing.errors.mean():.3f} mm, max {homing.errors.max():.3f} mm")
        stats = bench.stats()
    print(f"the PLC executed {stats['moves_executed']} moves and {stats['homes_executed']} homes; "
          f"faults injected: {bench.fault_stats.faults}")


if __name__ == "__main__":
    main()
