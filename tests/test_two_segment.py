"""The simulated two-segment, six-cable robot: its preset, data tooling with six cables, and a small
seeded supervised run that reaches held-out targets with the least total pull."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.cli import main
from tendonlab.control import make_controller
from tendonlab.control.collect import collect
from tendonlab.control.follow import follow
from tendonlab.control.learned.config import PRESETS, NetConfig, TrainConfig
from tendonlab.control.learned.controller import SupervisedController
from tendonlab.control.learned.model import load_model
from tendonlab.control.learned.training import train_supervised
from tendonlab.data import Dataset, DatasetError
from tendonlab.data.tables import action_columns, read_table, write_table
from tendonlab.kinematics import PiecewiseConstantCurvature
from tendonlab.kinematics.grid import action_grid
from tendonlab.kinematics.redundancy import feasible_alternatives, least_pull, taut_margins, total_pull
from tendonlab.robots import make_robot

#: The small run: a forward network narrower than the preset's, a 5 mm grid, 300 least-pull rows.
SMALL = replace(PRESETS["redundant"], forward=NetConfig(depth=1, width=600, activation="tanh", init_scale=1.5),
                inverse_epochs=15, val_fraction=0.0)


def _targets(model, seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.0, 10.0, (n, 6))
    d[np.arange(n), rng.integers(0, 6, n)] = 0.0
    return model.forward(d)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("two-segment")
    robot = make_robot("sim:two-segment", seed=0)
    model = robot.model
    least = least_pull(model, _targets(model, 1, 300), starts=4, on_miss="project").solution
    rows = collect(robot, tmp / "least_pull.parquet", actions=least, progress=False)
    grid = collect(robot, tmp / "grid.parquet", actions=action_grid(6, 5.0, 10.0), progress=False)
    return train_supervised(rows, SMALL, forward_data=grid), rows, grid, tmp


def test_the_preset_is_a_six_cable_pcc_robot_with_noise():
    robot = make_robot("sim:two-segment", seed=3)
    assert isinstance(robot.model, PiecewiseConstantCurvature) and robot.rails.n_cables == 6
    assert robot.describe()["model"]["type"] == "PiecewiseConstantCurvature"
    robot.home()
    robot.move([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    assert 0.0 < np.linalg.norm(robot.measure() - robot.true_tip()) < 1.0
    assert robot.true_tip()[2] < 110.0 - 1.0  # the distal segment bends
    with pytest.raises(ValueError, match="expected 6 displacements"):
        robot.move([1.0, 0.0, 0.0])


def test_six_cable_tables_and_the_forward_command(tmp_path, capsys):
    d = np.array([[0.0, 2.0, 0.0, 4.0, 0.0, 1.0], [3.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    write_table(tmp_path / "a.csv", d, action_columns(6))
    assert_allclose(read_table(tmp_path / "a.csv", action_columns(6)), d)
    assert main(["forward", "--robot", "sim:two-segment", "--seed", "0", "--actions", str(tmp_path / "a.csv"),
                 "--out", str(tmp_path / "p.csv")]) == 0
    tips = read_table(tmp_path / "p.csv", ["x", "y", "z"])
    assert_allclose(tips, PiecewiseConstantCurvature().forward(d), atol=1.0)  # tracker noise and backlash


def test_collected_six_cable_datasets_round_trip(trained):
    _, rows, grid, tmp = trained
    assert grid.n_cables == 6 and len(grid) == 3**6 - 2**6
    again = Dataset.load(tmp / "least_pull.parquet")
    assert again.n_cables == 6 and again.fingerprint() == rows.fingerprint()
    again.save(tmp / "least_pull.csv")
    assert Dataset.load(tmp / "least_pull.csv").fingerprint() == rows.fingerprint()


def test_forward_rows_must_match_the_dataset():
    rows = Dataset(np.random.default_rng(0).uniform(0.0, 10.0, (12, 6)), np.zeros((12, 3)), {"max_displacement": 10.0})
    other = Dataset(np.eye(3) * 2.0, np.zeros((3, 3)), {"max_displacement": 10.0})
    with pytest.raises(DatasetError, match="forward_data has 3 cables"):
        train_supervised(rows, replace(SMALL, val_fraction=0.0), forward_data=other)
    with pytest.raises(ValueError, match="objective must be one of none, least-pull, least-taut-pull"):
        TrainConfig(objective="least-effort")


def test_small_run_reaches_held_out_targets_with_the_least_pull(trained, tmp_path):
    # Spread over training seeds 0-4 on 40 held-out targets (AMD EPYC; the same settings):
    # true mean 1.44-1.70 mm, median gap to the least pull 0.014-0.41 mm (the network alone
    # 5.7-7.6 mm), cheaper feasible alternatives 2-9 of 252-265 (at most 3.5 %). With 12
    # targets the median gap ranged 0.01-1.0 mm over the same seeds: too few to judge.
    result, *_ = trained
    net = result.model
    model = PiecewiseConstantCurvature()
    heldout = _targets(model, 2, 40)
    outcome = follow(SupervisedController(net, max_distance=None), make_robot("sim:two-segment", seed=5), heldout)
    assert outcome.true_errors.mean() < 2.5  # slack cables kink the map the forward net learns
    commands = np.vstack([c[-1] for c in outcome.commands])
    tips = model.forward(commands)
    gap = total_pull(commands) - total_pull(least_pull(model, tips, on_miss="project").solution)
    assert np.median(gap) < 1.0  # near the least pull of the tip reached
    alternatives, ok = feasible_alternatives(model, tips, 7, count=8)
    cheaper = ok & (alternatives.sum(axis=2) < total_pull(commands)[:, None] - 1e-6)
    assert ok.sum() > 150 and cheaper.sum() <= 0.08 * ok.sum()
    # The network alone, without the least-pull refinement, is far from the objective.
    raw = net.inverse_raw(heldout)
    raw_gap = total_pull(raw) - total_pull(least_pull(model, model.forward(raw), on_miss="project").solution)
    assert np.median(raw_gap) > 4 * np.median(gap)
    # The objective is part of the checkpoint.
    net.save(tmp_path / "m.safetensors")
    loaded = load_model(tmp_path / "m.safetensors")
    assert loaded.config.objective == "least-pull"
    assert_allclose(loaded.inverse(heldout[:3]), net.inverse(heldout[:3]), atol=1e-9)


def test_the_taut_objective_refines_the_learned_commands_to_taut_ones(trained):
    net = copy.copy(trained[0].model)
    net.config = replace(net.config, objective="least-taut-pull")
    model = PiecewiseConstantCurvature()
    heldout = _targets(model, 2, 12)
    d = net.inverse(heldout)
    assert (taut_margins(d, 3) >= 0.0).all() and model.slack(d).max() == 0.0
    assert np.linalg.norm(model.forward(d) - heldout, axis=1).mean() < 2.0


def test_the_pcc_controller_spec_drives_the_robot_with_its_own_model():
    robot = make_robot("sim:two-segment", seed=0)
    ctrl = make_controller("pcc", robot=robot)
    assert ctrl.model is robot.model and ctrl.rails == robot.rails
    target = robot.model.forward([[3.0, 0.0, 0.0, 0.0, 0.0, 7.0]])
    outcome = follow(ctrl, robot.model, target)
    assert outcome.measured_errors[0] < 1e-6
    assert total_pull(outcome.commands[0])[0] <= 10.0 + 1e-4  # no more than the command it came from


def test_least_pull_rows_from_the_command_line(tmp_path, capsys):
    model = PiecewiseConstantCurvature()
    write_table(tmp_path / "t.csv", _targets(model, 9, 4), ["x", "y", "z"])
    assert main(["predict", "--controller", "pcc", "--robot", "sim:two-segment", "--targets", str(tmp_path / "t.csv"),
                 "--out", str(tmp_path / "least.csv")]) == 0
    least = read_table(tmp_path / "least.csv", action_columns(6))
    assert_allclose(least, least_pull(model, _targets(model, 9, 4)).solution, atol=1e-9)
    assert main(["collect", "--robot", "sim:two-segment", "--seed", "1", "--actions", str(tmp_path / "least.csv"),
                 "--out", str(tmp_path / "least.parquet"), "--no-progress"]) == 0
    rows = Dataset.load(tmp_path / "least.parquet")
    assert_allclose(rows.actions, least) and rows.metadata["actions_file"] == str(tmp_path / "least.csv")
