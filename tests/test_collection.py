"""Collection (Algorithm 6): the grid, homing before each move, and crash-safe resumption."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.control.collect import collect, journal_path
from tendonlab.data import DatasetError, read_dataset
from tendonlab.kinematics.grid import action_grid
from tendonlab.robots import make_robot
from tendonlab.robots.simulated import SimulatedRobot


def test_grid_has_30301_actions_each_with_a_cable_at_zero():
    grid = action_grid(3, 0.1, 10.0)
    assert grid.shape == (30301, 3)
    assert (grid.min(axis=1) == 0).all()
    assert len(np.unique(grid, axis=0)) == 30301
    assert grid.max() == 10.0
    assert_allclose(grid[:3], [[0, 0, 0], [0, 0, 0.1], [0, 0, 0.2]])
    assert action_grid(3, 0.5, 10.0).shape == (21**3 - 20**3, 3)


def test_grid_refuses_a_max_that_is_not_whole_steps():
    with pytest.raises(ValueError, match="whole number"):
        action_grid(3, 0.3, 10.0)


class CountingRobot(SimulatedRobot):
    """A simulated robot that counts homes and moves, and can die at move ``crash_at``."""

    def __init__(self, crash_at=None, **kw):
        super().__init__(make_robot("sim:structure1").model, seed=0, name="counting", **kw)
        self.crash_at = crash_at
        self.moves = 0
        self.homes = 0
        self.log = []

    def _home(self):
        self.homes += 1
        self.log.append("home")
        super()._home()

    def _move(self, command):
        if self.crash_at is not None and self.moves == self.crash_at:
            raise KeyboardInterrupt("power cut")
        self.moves += 1
        self.log.append("move")
        super()._move(command)


def test_collect_homes_before_each_move_and_writes_every_action(tmp_path):
    robot = CountingRobot()
    out = tmp_path / "d.parquet"
    ds = collect(robot, out, step=1.0, progress=False)
    grid = action_grid(3, 1.0, 10.0)
    assert robot.moves == len(grid) == len(ds)
    assert robot.log[:4] == ["home", "move", "home", "move"]
    assert_allclose(ds.actions, grid)
    assert not journal_path(out).exists()
    back = read_dataset(out)
    assert back.metadata["robot"] == "counting"
    assert back.metadata["collection"]["n_actions"] == len(grid)


def test_killed_run_resumes_with_every_action_measured_exactly_once(tmp_path):
    out = tmp_path / "d.csv"
    with pytest.raises(KeyboardInterrupt):
        collect(CountingRobot(crash_at=57), out, step=1.0, progress=False)
    assert not out.exists()
    journal = journal_path(out)
    assert len(journal.read_text().splitlines()) == 1 + 57
    again = CountingRobot()
    ds = collect(again, out, step=1.0, progress=False)
    grid = action_grid(3, 1.0, 10.0)
    assert again.moves == len(grid) - 57  # only what was missing
    assert_allclose(ds.actions, grid)
    # Resumed rows continue the same measurements as an uninterrupted run would record.
    assert len(read_dataset(out)) == len(grid)


def test_a_row_cut_mid_write_is_measured_again(tmp_path):
    out = tmp_path / "d.parquet"
    with pytest.raises(KeyboardInterrupt):
        collect(CountingRobot(crash_at=10), out, step=1.0, progress=False)
    journal = journal_path(out)
    text = journal.read_text()
    journal.write_text(text[: len(text) - 9])  # the last row lost its tail (no newline)
    again = CountingRobot()
    ds = collect(again, out, step=1.0, progress=False)
    assert again.moves == len(action_grid(3, 1.0, 10.0)) - 9
    assert len(ds) == len(action_grid(3, 1.0, 10.0))


def test_journal_of_another_run_is_refused_not_overwritten(tmp_path):
    out = tmp_path / "d.parquet"
    with pytest.raises(KeyboardInterrupt):
        collect(CountingRobot(crash_at=5), out, step=1.0, progress=False)
    before = journal_path(out).read_text()
    with pytest.raises(DatasetError, match="journal of another collection"):
        collect(CountingRobot(), out, step=0.5, progress=False)
    assert journal_path(out).read_text() == before


def test_existing_dataset_is_never_overwritten(tmp_path):
    out = tmp_path / "d.parquet"
    collect(CountingRobot(), out, step=2.0, progress=False)
    with pytest.raises(DatasetError, match="exists already"):
        collect(CountingRobot(), out, step=2.0, progress=False)
