"""Every script in ``examples/`` runs, as a user runs it: a fresh process, ``--quick``.

Each example prints what it found; the checks here look for the lines that show it did its job
(a figure written, rows collected, a replayed trial) rather than only for a zero exit code.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"


def run_example(name: str, tmp_path: Path, *args: str) -> str:
    done = subprocess.run([sys.executable, str(EXAMPLES / name), "--quick", *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def test_every_example_is_tested():
    tested = {"forward_kinematics.py", "follow_with_feedback.py", "virtual_bench_session.py", "optuna_two_workers.py",
              "gymnasium_sb3.py", "dataset_pandas_supervised.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_forward_kinematics(tmp_path):
    out = run_example("forward_kinematics.py", tmp_path, "--out", "fk.png")
    assert (tmp_path / "fk.png").stat().st_size > 10_000
    assert "[  0.   0. 110.]" in out   # the straight robot's tip, 110 mm up


def test_follow_with_feedback(tmp_path, armlab_csv):
    out = run_example("follow_with_feedback.py", tmp_path, "--data", str(armlab_csv))
    lines = [line for line in out.splitlines() if "measured:" in line]
    assert len(lines) == 2
    open_loop, closed = (float(line.split("mean ")[1].split(" mm")[0]) for line in lines)
    assert closed < open_loop


def test_virtual_bench_session(tmp_path):
    out = run_example("virtual_bench_session.py", tmp_path, "--out", "s")
    assert "collected 61 rows" in out and "homing: 10 random moves" in out
    assert (tmp_path / "s" / "grid.parquet").exists()


def test_optuna_two_workers(tmp_path):
    out = run_example("optuna_two_workers.py", tmp_path, "--out", "study")
    assert "4 trials from 2 workers" in out
    best = float(out.split("best ")[1].split(" mm")[0])
    again = float(out.split("trained again: ")[1].split(" mm")[0])
    assert again == pytest.approx(best, abs=1e-4)


def test_gymnasium_sb3(tmp_path):
    out = run_example("gymnasium_sb3.py", tmp_path)
    assert "tendonlab/GoalReach-v0: observation (9,), action (3,), 100 steps an episode" in out
    distance = float(out.split("mean final distance ")[1].split(" mm")[0])
    assert 0 <= distance < 200   # a 600-step agent has learnt little; the run shows the API works end to end


def test_dataset_pandas_supervised(tmp_path):
    out = run_example("dataset_pandas_supervised.py", tmp_path, "--out", "p")
    assert "columns ['d1', 'd2', 'd3', 'x', 'y', 'z']" in out
    gap = float(out.split("by ")[1].split(" mm")[0])
    assert gap < 0.2   # the fast preset on a noise-0.05 mm model grid recovers the commands
