"""Soak: a full 30,301-move collection through the virtual bench with faults, killed and resumed.

    python benchmarks/soak_bench.py [--step 0.1] [--fault-rate 0.01] [--kills 0.3,0.7] [--transport tcp|pty] [--out DIR]

The virtual bench (PLC on TCP or a pty, instant motors, NatNet stream) runs in this process; the
collection runs as ``tendonlab collect --robot bench:socket://... --tracker natnet:...`` in a
child process, which is killed (SIGKILL) when the journal holds each fraction of ``--kills`` of
the grid, and started again with the same command until it finishes. Every reply line of the
PLC is faulted with probability ``--fault-rate`` (all kinds: garbage, corrupt, truncate, lost,
wrongseq, unknown, stall, disconnect), so about twice that fraction of exchanges (a command and
its ACK + DONE) is hit.

Checks (the run fails loudly if one does not hold): the dataset reads back valid, holds every
grid action exactly once in order; the PLC executed no command twice in a row and at most one
extra move per kill (the move in flight when the process died); every recorded tip is within
1 mm (10 sigma of the 0.1 mm tracker noise) of the true tip of the last execution of its action.
Prints a JSON report.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tendonlab.control.collect import journal_path
from tendonlab.data import read_dataset
from tendonlab.kinematics.grid import action_grid
from tendonlab.virtual.bench import VirtualBench


def _uptime() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--step", type=float, default=0.1, help="grid step, mm (0.1: 30,301 moves)")
    parser.add_argument("--fault-rate", type=float, default=0.01, help="probability a PLC reply line is faulted")
    parser.add_argument("--kills", default="0.3,0.7", help="fractions of the grid at which the collection is killed")
    parser.add_argument("--frame-rate", type=float, default=500.0, help="NatNet frame rate, Hz")
    parser.add_argument("--link", default="ack_timeout=0.15&done_margin=0.2&retries=8", help="bench SPEC link options")
    parser.add_argument("--transport", choices=("tcp", "pty"), default="tcp", help="the PLC's link (default tcp)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="folder for the dataset and report (default: a temporary one)")
    args = parser.parse_args()

    out_dir = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="tendonlab-soak-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / "soak.parquet"
    if out.exists():
        raise SystemExit(f"{out} exists; choose another --out")
    journal = journal_path(out)
    grid = action_grid(3, args.step, 10.0)
    kills = [float(k) for k in args.kills.split(",") if k.strip()]
    load_before = _uptime()
    started = time.perf_counter()
    runs = []
    with VirtualBench(
        "sim:structure1", seed=args.seed, speed=None, fault_rate=args.fault_rate, stall_s=0.3, disconnect_s=0.2,
        frame_rate=args.frame_rate, transport=args.transport,
    ) as bench:
        cmd = [
            sys.executable, "-m", "tendonlab", "collect", "--robot", f"bench:{bench.url}?{args.link}",
            "--tracker", bench.natnet_spec, "--out", str(out), "--no-progress", "--step", str(args.step),
        ]
        pending_kills = list(kills)
        while True:
            t0 = time.perf_counter()
            child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            killed_at = None
            while child.poll() is None:
                time.sleep(0.2)
                if pending_kills and journal.exists():
                    rows = journal.read_text().count("\n") - 1
                    if rows >= pending_kills[0] * len(grid):
                        os.kill(child.pid, signal.SIGKILL)
                        killed_at = rows
                        pending_kills.pop(0)
            stdout, stderr = child.communicate()
            runs.append({"seconds": round(time.perf_counter() - t0, 1), "killed_at_row": killed_at, "returncode": child.returncode})
            print(f"[soak] run {len(runs)}: {runs[-1]}", file=sys.stderr, flush=True)
            if killed_at is None:
                if child.returncode != 0:
                    raise SystemExit(f"collection failed: {stderr.strip()[-2000:]}")
                break
        wall = time.perf_counter() - started
        log = list(bench.plc.log)
        stats = bench.stats()

    ds = read_dataset(out)  # validates: shapes, finite, rails, no action twice
    assert not journal.exists(), "journal left behind"
    assert np.allclose(ds.actions, grid), "dataset actions are not the grid, in order"
    moves = [e for e in log if e.verb == "MOVE"]
    doubles = sum(1 for a, b in zip(log, log[1:]) if a.seq == b.seq)
    assert doubles == 0, f"{doubles} commands executed twice"
    extra = len(moves) - len(grid)
    assert 0 <= extra <= len(kills), f"{extra} extra moves for {len(kills)} kills"
    truth = {tuple(np.round(e.position, 3)): np.array(e.tip) for e in moves}
    err = np.array([np.linalg.norm(t - truth[tuple(np.round(a, 3))]) for a, t in zip(ds.actions, ds.tips)])
    assert err.max() < 1.0, f"row {int(err.argmax())}: tip {err.max():.2f} mm from the pose the PLC was in"
    exchanges = stats["moves_executed"] + stats["homes_executed"]
    report = {
        "transport": args.transport,
        "grid_moves": len(grid),
        "rows": len(ds),
        "runs": runs,
        "wall_s": round(wall, 1),
        "ms_per_move": round(1000 * wall / len(grid), 2),
        "fault_rate_per_reply": args.fault_rate,
        "faults_injected": stats["faults_injected"],
        "faults_total": stats["faults_total"],
        "exchanges": exchanges,
        "faulted_exchange_fraction": round(stats["faults_total"] / exchanges, 4),
        "duplicates_answered": stats["duplicates_answered"],
        "extra_moves_after_kills": extra,
        "commands_executed_twice": doubles,
        "max_tip_error_mm": round(float(err.max()), 3),
        "mean_tip_error_mm": round(float(err.mean()), 3),
        "bench": stats,
        "loadavg_before": load_before,
        "loadavg_after": _uptime(),
        "dataset": str(out),
    }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
