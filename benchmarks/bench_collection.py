"""Wall time of collecting the full 30,301-move grid on a simulated robot (with homing, measuring).

    python benchmarks/bench_collection.py [--robot sim:structure1] [--step 0.1]

Runs the same code as ``tendonlab collect`` (journal, flush per row, final Parquet) in a temporary
folder. Target: under 30 s on sim:structure1.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from tendonlab.control.collect import collect
from tendonlab.robots import make_robot


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="sim:structure1")
    parser.add_argument("--step", type=float, default=0.1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        robot = make_robot(args.robot, seed=0)
        started = time.perf_counter()
        dataset = collect(robot, Path(tmp) / "d.parquet", step=args.step, progress=False)
        seconds = time.perf_counter() - started
    print(json.dumps({"robot": args.robot, "moves": len(dataset), "seconds": round(seconds, 2), "moves_per_s": round(len(dataset) / seconds)}, indent=2))


if __name__ == "__main__":
    main()
