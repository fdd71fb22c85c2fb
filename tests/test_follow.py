"""Experiment 4 through the library and the CLI: follow, predict, trajectory, reproduce step."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

import tendonlab
from tendonlab.cli import main
from tendonlab.control import ControllerError, Reach, make_controller
from tendonlab.control.analytic import AnalyticController
from tendonlab.control.feedback import FeedbackController
from tendonlab.control.follow import follow
from tendonlab.data import Dataset
from tendonlab.data.tables import read_table
from tendonlab.jsonutil import to_jsonable
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid
from tendonlab.kinematics.reachability import ReachableSurface
from tendonlab.robots import make_robot
from tendonlab.robots.base import Robot
from tendonlab.trajectories import circle_from_model, load_trajectory, onto_surface


def test_follow_on_the_exact_model_reaches_the_floor():
    model = ConstantCurvature()
    circle = circle_from_model(model)
    ctrl = AnalyticController(model, max_distance=None)
    with make_robot("cc") as robot:
        res = follow(ctrl, robot, circle, surface="auto")
    # Noise-free model, exact inverse: every tip is the target's nearest reachable point.
    assert_allclose(res.measured_errors_to_reachable, 0.0, atol=1e-6)
    assert_allclose(res.measured_errors, res.floor, atol=1e-6)
    on = onto_surface(circle, ReachableSurface.from_model(model))
    with make_robot("cc") as robot:
        res_on = follow(ctrl, robot, on, surface="auto")
    assert res_on.measured_errors.max() < 1e-6
    s = res.summary()
    assert s["points"] == 100 and s["moves_per_point_mean"] == 1.0
    assert s["measured_error"]["mean_above_floor_mm"] == pytest.approx(0.0, abs=1e-6)


def test_follow_records_every_command_with_feedback():
    robot = make_robot("sim:structure3", seed=0)
    ctrl = AnalyticController(ConstantCurvature(), max_distance=None)
    circle = circle_from_model(ConstantCurvature(), points=12)
    open_loop = follow(ctrl, robot, circle, surface="auto")
    closed = follow(FeedbackController(ctrl, ctrl.jacobian, 3), robot, circle, surface="auto")
    assert all(1 <= len(c) <= 5 for c in closed.commands)
    assert closed.true_errors.mean() < 0.5 * open_loop.true_errors.mean()
    js = closed.to_json()
    assert len(js["points"]) == 12 and {"commands", "measured_tip", "measured_error_mm", "true_tip", "true_error_mm"} <= set(js["points"][0])
    # On a noise-free robot the reported tip is the tip of the last command sent.
    exact = make_robot("cc")
    wrong = AnalyticController(ConstantCurvature(cable_radius=6.0), max_distance=None)
    res = follow(FeedbackController(wrong, wrong.jacobian, 2), exact, circle)
    for cmds, tip in zip(res.commands, res.tips):
        exact.home()
        exact.move(cmds[-1])
        assert_allclose(exact.measure(), tip, atol=1e-12)
    assert max(len(c) for c in res.commands) > 1


def test_follow_on_a_model_batches_open_loop_controllers():
    """An open-loop controller on a noise-free model: one batch, equal to the loop on the cc robot."""
    model = ConstantCurvature()
    circle = circle_from_model(model, points=15)
    ctrl = AnalyticController(model, max_distance=None)
    batched = follow(ctrl, model, circle)
    looped = follow(ctrl, make_robot("cc"), circle)
    assert batched.robot == "ConstantCurvature (batched)"
    assert_allclose(batched.tips, looped.tips, atol=1e-12)
    assert_allclose(batched.true_tips, looped.true_tips, atol=1e-12)
    assert_allclose(np.vstack(batched.commands), np.vstack(looped.commands), atol=1e-12)
    assert (batched.steps == 1).all() and (looped.steps == 1).all()
    with pytest.raises(ValueError, match="auto"):
        follow(ctrl, model, circle, surface="auto")
    with_surface = follow(ctrl, model, circle, surface=ReachableSurface.from_model(model))
    assert_allclose(with_surface.measured_errors_to_reachable, 0.0, atol=1e-6)
    # A closed-loop controller has no batched episode: it is refused, not run open loop.
    with pytest.raises(ControllerError, match="no batched episode"):
        follow(FeedbackController(ctrl, ctrl.jacobian, 2), model, circle)
    with pytest.raises(TypeError, match="Robot or a kinematic model"):
        follow(ctrl, object(), circle)


class _NoTruth(Robot):
    """A robot with no ground truth: the base class's ``true_tip`` (None)."""

    name = "no-truth"

    def __init__(self):
        self.model = ConstantCurvature()
        self.rails = self.model.rails
        super().__init__()

    def _home(self):
        pass

    def _move(self, command):
        pass

    def measure(self, frames=None):
        return self.model.forward(self.position)


def test_follow_records_steps_and_true_tips_where_the_robot_has_them():
    circle = circle_from_model(ConstantCurvature(), points=8)
    ctrl = FeedbackController(AnalyticController(ConstantCurvature(cable_radius=6.0), max_distance=None), ConstantCurvature().jacobian, 2)
    res = follow(ctrl, make_robot("sim:structure2", seed=1), circle)
    assert_array_equal(res.steps, [len(c) for c in res.commands])  # Reach.steps defaults to the commands sent
    assert res.true_tips is not None and res.true_tips.shape == (8, 3)
    assert res.summary(steps=True)["steps_mean"] == res.summary()["moves_per_point_mean"]
    assert "steps_mean" not in res.summary()
    bare = follow(ctrl, _NoTruth(), circle)
    assert bare.true_tips is None and bare.true_errors is None
    assert Reach(np.zeros((2, 3)), np.zeros(3)).steps == 2 and Reach(np.zeros((0, 3)), np.zeros(3), steps=5).steps == 5


def test_follow_cli_is_the_library_follow(tmp_path, capsys):
    """The command prints what follow() gives for the same controller, robot and trajectory."""
    circle = tmp_path / "circle.csv"
    assert main(["trajectory", "circle", "--points", "10", "--out", str(circle)]) == 0
    capsys.readouterr()
    argv = ["follow", "--controller", "cc", "--robot", "sim:structure2", "--seed", "4", "--feedback", "1", "--trajectory", str(circle), "--json"]
    assert main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    ctrl = make_controller("cc")
    with make_robot("sim:structure2", seed=4) as robot:
        res = follow(FeedbackController(ctrl, ctrl.jacobian, 1), robot, load_trajectory(circle), surface="auto")
    direct = json.loads(json.dumps(res.to_json(), default=to_jsonable))
    for js in (printed, direct):  # wall times differ from run to run
        for key in ("seconds", "seconds_per_point_mean", "seconds_per_point_max"):
            js["summary"].pop(key)
        for point in js["points"]:
            point.pop("seconds")
    assert printed == direct


def test_only_follow_runs_a_controller_over_targets():
    """No module but control/follow.py calls ``reach`` / ``reach_many`` (the controller's own
    ``predict`` is its batched episode on its model)."""
    src = Path(tendonlab.__file__).parent
    callers = set()
    for path in src.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in ("reach", "reach_many"):
                callers.add((path.relative_to(src).as_posix(), ast.unparse(node.func)))
    assert callers == {
        ("control/follow.py", "controller.reach"),
        ("control/follow.py", "controller.reach_many"),
        ("control/rl/controller.py", "self.reach_many"),
    }


def test_trajectory_predict_follow_cli(tmp_path, capsys):
    circle = tmp_path / "circle.csv"
    assert main(["trajectory", "circle", "--points", "20", "--out", str(circle), "--json"]) == 0
    meta = json.loads(capsys.readouterr().out)
    assert meta["points"] == 20 and meta["floor_mean_mm"] > 0
    out = tmp_path / "d.csv"
    assert main(["predict", "--controller", "cc", "--targets", str(circle), "--out", str(out)]) == 0
    capsys.readouterr()
    d = read_table(out, ["d1", "d2", "d3"])
    assert d.shape == (20, 3) and (d.min(axis=1) == 0).all()
    assert main(["follow", "--controller", "cc", "--robot", "cc", "--trajectory", str(circle), "--json", "--out", str(tmp_path / "f")]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["summary"]["points"] == 20
    assert_allclose(res["summary"]["measured_error"]["reachable_mean_mm"], 0.0, atol=1e-6)
    assert_allclose(np.array(res["points"][0]["commands"][-1]), d[0], atol=1e-9)
    for name in ("follow.csv", "summary.json", "points.json", "path.png", "errors.png"):
        assert (tmp_path / "f" / name).stat().st_size > 0


def test_predict_refuses_nan_and_far_targets_naming_the_row(tmp_path, capsys):
    targets = tmp_path / "t.csv"
    targets.write_text("x,y,z\n0,0,105\n0,0,400\n")
    out = tmp_path / "d.csv"
    assert main(["predict", "--controller", "cc", "--targets", str(targets), "--out", str(out)]) == 2
    assert "row 1" in capsys.readouterr().err
    assert main(["predict", "--controller", "cc", "--targets", str(targets), "--out", str(out), "--nearest"]) == 0
    capsys.readouterr()
    d = read_table(out, ["d1", "d2", "d3"])
    assert_allclose(d[1], 0.0, atol=1e-9)  # straight up: the nearest reachable point is home
    nan = tmp_path / "nan.csv"
    nan.write_text("x,y,z\n0,0,105\n0,nan,105\n")
    assert main(["predict", "--controller", "cc", "--targets", str(nan), "--out", str(tmp_path / "e.csv")]) == 2
    assert "row 1" in capsys.readouterr().err


def test_train_predict_follow_with_a_learned_model(tmp_path, capsys):
    model = ConstantCurvature()
    actions = action_grid(3, 0.5, 10.0)
    tips = model.forward(actions) + np.random.default_rng(0).normal(0, 0.05, (len(actions), 3))
    data = tmp_path / "data.parquet"
    Dataset(actions, tips, {"frame": "base"}).save(data)
    ckpt = tmp_path / "m.safetensors"
    assert main(["train", "supervised", "--data", str(data), "--out", str(ckpt), "--preset", "fast", "--no-progress", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    run = tmp_path / "m.run"
    for name in ("config.json", "metrics.json", "history.json", "loss.png"):
        assert (run / name).stat().st_size > 0
    assert report["validation"]["rows"] > 0
    assert main(["train", "supervised", "--data", str(data), "--out", str(ckpt), "--preset", "fast", "--no-progress"]) == 2
    assert "exists" in capsys.readouterr().err
    circle = tmp_path / "c.csv"
    main(["trajectory", "circle", "--on-surface", "--points", "30", "--out", str(circle)])
    capsys.readouterr()
    assert main(["follow", "--controller", f"model:{ckpt}", "--robot", "cc", "--trajectory", str(circle), "--feedback", "2", "--no-progress", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)["summary"]
    assert summary["measured_error"]["mean_mm"] < 0.3, summary["measured_error"]
    # A model trained on base-frame data refuses a robot that measures in the tracker frame.
    tracker = tmp_path / "tracker.parquet"
    Dataset(actions, tips, {"frame": "tracker"}).save(tracker)
    assert main(["follow", "--controller", f"model:{ckpt}", "--robot", f"twin:{tracker}", "--trajectory", str(circle), "--no-progress"]) == 2
    assert "frame" in capsys.readouterr().err


def test_data_circle_cli_and_trajectory_file(tmp_path, capsys):
    model = ConstantCurvature()
    actions = action_grid(3, 0.25, 10.0)
    data = tmp_path / "data.parquet"
    Dataset(actions, model.forward(actions), {"frame": "base"}).save(data)
    out = tmp_path / "dc.csv"
    assert main(["trajectory", "circle", "--data", str(data), "--height", "95", "--tol", "0.3", "--out", str(out), "--json"]) == 0
    meta = json.loads(capsys.readouterr().out)
    assert meta["axis"] == "z" and meta["source"].startswith("measured data")
    traj = load_trajectory(out)
    assert_allclose(traj.points[:, 2], 95.0, atol=1e-9)
    assert main(["trajectory", "circle", "--data", str(data), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


def test_reproduce_experiment4_runs_after_the_dataset_collection_it_needs():
    from tendonlab.experiments.reproduce import load_steps, plan

    planned = [(s.key, asked) for s, asked in plan(load_steps(), ["sl_following"])]
    assert planned == [("dataset_collection", False), ("workspace_compare", False), ("sl_following", True)]


def test_armlab_twin_heldout_accuracy(armlab_csv):
    """Real data: the fast preset on 90 % of the rows, held-out targets through the data twin."""
    from dataclasses import replace

    from tendonlab.control.learned.config import PRESETS
    from tendonlab.control.learned.training import train_supervised
    from tendonlab.robots.twin import DataTwin

    data = Dataset.load(armlab_csv)
    train_set, test_set = data.split(0.9, seed=0)
    model = train_supervised(train_set, replace(PRESETS["fast"], val_fraction=0.0)).model
    twin = DataTwin(data)
    test = test_set.subset(np.arange(500))
    err = np.linalg.norm(twin.forward(model.inverse(test.tips)) - test.tips, axis=1)
    assert err.mean() < 0.3, err.mean()
