"""Model-based robots (cc, cosserat, pcc, a deterministic twin) answer many commands in one
batch: ``forward``, ``collect`` and ``follow`` use it and give what homing, moving and measuring
one command at a time gives; robots whose tip depends on more than the command do not batch."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.cli import main
from tendonlab.control import make_controller
from tendonlab.control.collect import collect, run_actions
from tendonlab.control.follow import follow
from tendonlab.data import Dataset
from tendonlab.data.tables import action_columns, read_table, write_table
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.cosserat import CosseratRod
from tendonlab.kinematics.grid import action_grid
from tendonlab.robots import make_robot
from tendonlab.robots.simulated import NonIdealities, SimulatedRobot
from tendonlab.trajectories import circle_from_model


def _actions(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.0, 10.0, (n, 3))
    d[np.arange(n), rng.integers(0, 3, n)] = 0.0
    return d


class OneByOne(SimulatedRobot):
    """The same robot, made to home, move and measure one command at a time."""

    def measure_many(self, actions):
        return None


def _one_by_one(robot, actions) -> np.ndarray:
    tips = []
    for a in actions:
        robot.home()
        robot.move(a)
        tips.append(robot.measure())
    return np.array(tips)


def _robot(kind: str):
    if kind == "pcc":
        from tendonlab.kinematics import PiecewiseConstantCurvature

        return SimulatedRobot(PiecewiseConstantCurvature(), NonIdealities.ideal(), name="pcc")
    return make_robot(kind)


def _counting(monkeypatch, cls) -> list[int]:
    """Rows of each call of ``cls.forward`` from now on."""
    calls: list[int] = []
    original = cls.forward

    def forward(self, d, *args, **kw):
        calls.append(len(np.atleast_2d(d)))
        return original(self, d, *args, **kw)

    monkeypatch.setattr(cls, "forward", forward)
    return calls


@pytest.mark.parametrize("kind", ["cc", "cosserat", "pcc"])
def test_a_noise_free_model_robot_answers_a_batch_as_one_call(kind, monkeypatch):
    robot = _robot(kind)
    actions = np.random.default_rng(0).uniform(0, 10, (40, robot.n_cables))
    actions[np.arange(40), np.random.default_rng(1).integers(0, robot.n_cables, 40)] = 0.0
    expected = _one_by_one(_robot(kind), actions)
    calls = _counting(monkeypatch, type(robot.model))
    tips = run_actions(robot, actions)
    assert calls == [40]
    assert_allclose(tips, expected, atol=1e-9)
    assert_allclose(robot.position, actions[-1])  # left at the last action, as moving one by one leaves it


def test_robots_whose_tip_depends_on_more_than_the_command_do_not_batch(tmp_path):
    assert make_robot("sim:structure1", seed=0).measure_many(_actions(3)) is None  # noise, backlash, homing
    data = tmp_path / "d.csv"
    grid = action_grid(3, 1.0, 10.0)
    Dataset(grid, ConstantCurvature().forward(grid), {"frame": "tracker"}).save(data)
    assert make_robot(f"twin:{data}?noise=0.1", seed=0).measure_many(_actions(3)) is None
    twin = make_robot(f"twin:{data}")
    assert_allclose(twin.measure_many(_actions(30)), _one_by_one(make_robot(f"twin:{data}"), _actions(30)), atol=1e-9)
    with pytest.raises(ValueError, match="cable 2: 12 mm is above the rail maximum"):
        twin.measure_many([[0.0, 12.0, 0.0]])  # checked against the rails like any move


def test_the_forward_command_on_a_cosserat_robot_runs_one_batch(tmp_path, monkeypatch):
    actions = _actions(25)
    write_table(tmp_path / "a.csv", actions, action_columns(3))
    expected = CosseratRod().forward(actions)
    calls = _counting(monkeypatch, CosseratRod)
    assert main(["forward", "--robot", "cosserat", "--actions", str(tmp_path / "a.csv"), "--out", str(tmp_path / "p.csv")]) == 0
    assert calls == [25]  # one batch, not 25 moves
    assert_allclose(read_table(tmp_path / "p.csv", ["x", "y", "z"]), expected, atol=1e-9)


def test_collect_on_a_model_robot_writes_the_rows_of_one_at_a_time_in_batches(tmp_path, monkeypatch):
    import importlib

    monkeypatch.setattr(importlib.import_module("tendonlab.control.collect"), "BATCH_ROWS", 100)
    grid = action_grid(3, 0.5, 10.0)  # 1261 rows: 13 batches
    robot = make_robot("cc")
    calls = _counting(monkeypatch, ConstantCurvature)
    ds = collect(robot, tmp_path / "cc.parquet", actions=grid, progress=False)
    assert len(calls) == 2 * 13 and sum(calls) == len(grid) + 13  # each batch and its tip at home
    assert_allclose(ds.actions, grid)
    assert_allclose(ds.tips, ConstantCurvature().forward(grid), atol=1e-9)
    assert np.isfinite(ds.extra["t"]).all()
    assert_allclose(ds.home_tips, np.tile(ConstantCurvature().forward(np.zeros(3)), (len(grid), 1)), atol=1e-9)
    looped = collect(OneByOne(ConstantCurvature(), NonIdealities.ideal(), name="cc"), tmp_path / "loop.parquet",
                     actions=grid, progress=False)
    assert_allclose(looped.tips, ds.tips, atol=1e-9)
    assert_allclose(looped.home_tips, ds.home_tips, atol=1e-9)


def test_follow_on_a_model_robot_is_one_batch_with_the_same_result():
    circle = circle_from_model(ConstantCurvature(), points=30)
    robot = make_robot("cc")
    batched = follow(make_controller("cc", robot=robot), robot, circle, surface="auto")
    assert "batched on the robot's model" in batched.summary()["mode"]
    on_model = follow(make_controller("cc"), ConstantCurvature(), circle)
    assert_allclose(batched.tips, on_model.tips, atol=1e-9)
    assert_allclose(batched.true_tips, batched.tips)
    assert batched.home_tips.shape == (30, 3) and (batched.steps == 1).all()
    assert not robot.position.any()  # homed at the end, as point by point
    # A closed-loop controller (feedback) is not batched: it measures between its moves.
    from tendonlab.control.feedback import FeedbackController, jacobian_of

    ctrl = make_controller("cc", robot=robot)
    looped = follow(FeedbackController(ctrl, jacobian_of(ctrl), 2), robot, circle)
    assert "batched" not in looped.summary()["mode"]
    assert_allclose(looped.true_tips, batched.tips, atol=1e-6)
