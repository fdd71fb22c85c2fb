"""Every fault kind of the virtual bench ends in a retry or a clear error, never a double move or
a wrong row: through the real serial path (socket:// and pty), and a collection with faults."""

from __future__ import annotations

import numpy as np
import pytest

from tendonlab.bench.link import BenchTimeout
from tendonlab.control.collect import collect
from tendonlab.kinematics.grid import action_grid
from tendonlab.robots.bench import BenchRobot
from tendonlab.virtual.bench import VirtualBench
from tendonlab.virtual.faults import FAULT_KINDS

FAST = dict(ack_timeout=0.1, done_margin=0.15, retries=8, reconnect_timeout=3.0)


def drive(bench: VirtualBench, robot: BenchRobot, moves: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for i in range(moves):
        robot.home()
        d = np.round(rng.uniform(0, 10, 3), 1)
        d[i % 3] = 0.0
        robot.move(d)
        # What the driver believes is what the PLC did.
        np.testing.assert_allclose(bench.plc.position_mm, d, atol=1e-3)


def assert_each_command_executed_once(bench: VirtualBench, moves: int) -> None:
    seqs = [entry.seq for entry in bench.plc.log]
    assert len(seqs) == len(set(seqs)), "a command was executed twice"
    assert bench.plc.stats.executed_moves == moves
    assert bench.plc.stats.executed_homes == moves


@pytest.mark.parametrize("kind", FAULT_KINDS)
def test_each_fault_kind_over_socket(kind):
    moves = 20
    with VirtualBench(
        "cc", speed=None, natnet=False, fault_rate=0.2, faults=[kind], stall_s=0.25, disconnect_s=0.2, seed=11
    ) as bench:
        with BenchRobot(bench.url, **FAST) as robot:
            drive(bench, robot, moves)
            stats = robot.link.stats
        assert bench.fault_stats.injected.get(kind, 0) >= 3
        assert_each_command_executed_once(bench, moves)
    if kind == "garbage":
        assert stats.garbage_bytes > 0
    elif kind == "disconnect":
        assert stats.reconnects > 0
    elif kind == "wrongseq":
        assert stats.stale_replies > 0
    elif kind == "unknown":
        assert stats.unknown_replies > 0
    elif kind in ("corrupt", "truncate"):
        assert stats.bad_lines > 0
    elif kind == "noise_in":
        assert bench.bad_lines > 0 and stats.resends > 0  # the PLC said CHECKSUM, the PC resent


@pytest.mark.parametrize("kind", ["garbage", "truncate", "disconnect", "stall"])
def test_faults_over_a_pty(kind):
    moves = 12
    with VirtualBench(
        "cc", speed=None, natnet=False, transport="pty", fault_rate=0.2, faults=[kind], stall_s=0.25,
        disconnect_s=0.2, seed=5,
    ) as bench:
        with BenchRobot(bench.url, **FAST) as robot:
            drive(bench, robot, moves)
        assert bench.fault_stats.injected.get(kind, 0) >= 2
        assert_each_command_executed_once(bench, moves)


def test_a_plc_that_never_answers_ends_in_a_clear_timeout():
    with VirtualBench("cc", speed=None, natnet=False, seed=0) as bench:
        with BenchRobot(bench.url, ack_timeout=0.05, done_margin=0.05, retries=2) as robot:
            bench._draw_fault = lambda: "lost"  # from now on every reply is lost
            with pytest.raises(BenchTimeout, match="MOVE seq \\d+ \\(travel \\+1.0000.*no valid final reply after 3 tries"):
                robot.move([1.0, 0.0, 0.0])
        assert bench.plc.stats.executed_moves == 1  # sent three times, executed once


def test_collection_with_faults_records_every_action_once_and_right():
    """All kinds at 5 % of replies, tracker on NatNet: every row is the pose the PLC was in."""
    with VirtualBench(
        "sim:structure1", speed=None, fault_rate=0.05, stall_s=0.25, disconnect_s=0.2, seed=2, frame_rate=500.0
    ) as bench:
        grid = action_grid(3, 2.5, 10.0)  # 61 actions
        with BenchRobot(bench.url, tracker=bench.natnet_spec, **FAST) as robot:
            import tempfile
            from pathlib import Path

            with tempfile.TemporaryDirectory() as tmp:
                ds = collect(robot, Path(tmp) / "d.csv", step=2.5, progress=False)
        assert bench.fault_stats.faults >= 3
        np.testing.assert_allclose(ds.actions, grid)
        moves = [e for e in bench.plc.log if e.verb == "MOVE"]
        assert len(moves) == len(grid)  # no move executed twice
        true = np.array([e.tip for e in moves])
        np.testing.assert_allclose([e.position for e in moves], grid, atol=1e-3)
        err = np.linalg.norm(ds.tips - true, axis=1)
        assert err.max() < 1.0, f"row {err.argmax()} is {err.max():.2f} mm from the pose measured"
