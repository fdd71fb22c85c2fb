"""Learned models: small seeded training runs with asserted accuracy, valid outputs, checkpoints,
feedback, residual model, fine-tuning and two Optuna workers sharing one study."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.control.base import ControllerError
from tendonlab.control.feedback import FeedbackController
from tendonlab.control.gate import SafetyGate
from tendonlab.control.learned.config import PRESETS
from tendonlab.control.learned.controller import SupervisedController
from tendonlab.control.learned.mlp import NumpyMLP
from tendonlab.control.learned.model import load_model
from tendonlab.control.learned.training import train_supervised
from tendonlab.data import Dataset
from tendonlab.errors import FrameError, TargetError
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.canonical import canonical_step
from tendonlab.kinematics.grid import action_grid
from tendonlab.rails import Rails
from tendonlab.robots.simulated import NonIdealities, SimulatedRobot

FAST = replace(PRESETS["fast"], seed=0)


def cc_dataset(step=0.25, noise=0.05, seed=0, model=None):
    model = model or ConstantCurvature()
    actions = action_grid(3, step, 10.0)
    tips = model.forward(actions) + np.random.default_rng(seed).normal(0, noise, (len(actions), 3))
    return Dataset(actions, tips, {"frame": "base", "robot": "cc"})


@pytest.fixture(scope="module")
def trained():
    data = cc_dataset()
    train_set, test_set = data.split(0.9, seed=1)
    return train_supervised(train_set, FAST), test_set


def test_small_training_run_is_accurate(trained):
    result, test = trained
    model = ConstantCurvature()
    # Held-out measured targets, through the noise-free model: the tip error of the commands.
    d = result.model.inverse(test.tips)
    err = np.linalg.norm(model.forward(d) - test.tips, axis=1)
    assert err.mean() < 0.15, err.mean()
    raw = np.linalg.norm(model.forward(result.model.inverse_raw(test.tips)) - test.tips, axis=1)
    assert raw.mean() > err.mean()  # the refinement on the forward network helps
    fwd = np.linalg.norm(result.model.forward(test.actions) - model.forward(test.actions), axis=1)
    assert fwd.mean() < 0.1, fwd.mean()
    assert result.history["inverse_train"][-1] < result.history["inverse_train"][0]
    assert len(result.history["inverse_val"]) == FAST.inverse_epochs


def test_outputs_are_valid_commands_by_construction(trained):
    result, _ = trained
    rng = np.random.default_rng(3)
    targets = np.concatenate([rng.uniform(-200, 200, (200, 3)), [[0.0, 0.0, 1e4], [1e4, -1e4, 0.0]]])
    for d in (result.model.inverse_raw(targets), result.model.inverse(targets)):
        assert (d.min(axis=1) == 0.0).all()
        assert (d >= 0).all() and (d <= 10.0).all()


def test_normalisation_comes_from_the_training_split_only():
    data = cc_dataset(step=1.0)
    cfg = replace(FAST, inverse_epochs=1, val_fraction=0.2)
    result = train_supervised(data, cfg)
    train_part, _ = data.split(0.8, seed=cfg.seed)
    assert_allclose(result.model.tip_norm.mean, train_part.tips.mean(axis=0))
    assert result.model.metadata["train_rows"] == len(train_part)


def test_seeded_training_is_reproducible():
    data = cc_dataset(step=1.0)
    cfg = replace(FAST, inverse_epochs=3)
    a, b = train_supervised(data, cfg).model, train_supervised(data, cfg).model
    pts = data.tips[:20]
    assert_allclose(a.inverse(pts), b.inverse(pts), atol=0)


def test_numpy_mlp_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    for act in ("tanh", "silu", "gelu", "softplus"):
        net = NumpyMLP([(rng.normal(size=(8, 3)), rng.normal(size=8)), (rng.normal(size=(5, 8)), rng.normal(size=5)),
                        (rng.normal(size=(3, 5)), rng.normal(size=3))], act)
        x = rng.normal(size=(4, 3))
        h = 1e-6
        fd = np.stack([(net(x + h * e) - net(x - h * e)) / (2 * h) for e in np.eye(3)], axis=2)
        assert_allclose(net.jacobian(x), fd, atol=1e-6)


def test_checkpoint_round_trip_without_pickle(trained, tmp_path):
    result, test = trained
    path = result.model.save(tmp_path / "m.safetensors")
    back = load_model(path)
    assert_allclose(back.inverse(test.tips[:50]), result.model.inverse(test.tips[:50]), atol=1e-12)
    assert back.config == result.model.config
    assert back.metadata["dataset_fingerprint"] == result.model.metadata["dataset_fingerprint"]
    assert back.frame == "base" and back.rails == Rails(3, 10.0)
    with pytest.raises(ControllerError, match="exists already"):
        result.model.save(path)
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x80\x04not a model")
    with pytest.raises(ControllerError, match="not a readable"):
        load_model(junk)


def test_model_refuses_other_robots(trained):
    result, _ = trained
    ctrl = SupervisedController(result.model)
    with pytest.raises(ControllerError, match="3 cables on 0..10 mm"):
        ctrl.check_robot(SimulatedRobot(ConstantCurvature(max_displacement=8.0), NonIdealities.ideal()))
    with pytest.raises(ControllerError, match="4 cables"):
        ctrl.check_robot(SimulatedRobot(ConstantCurvature(n_cables=4), NonIdealities.ideal()))
    with pytest.raises(FrameError, match="frame 'tracker' but controller model works in frame 'base'"):
        twin_like = SimulatedRobot(ConstantCurvature(), NonIdealities.ideal())
        twin_like.frame = "tracker"
        ctrl.check_robot(twin_like)


def test_far_and_nan_targets_are_refused_naming_the_row(trained):
    result, test = trained
    ctrl = SupervisedController(result.model, max_distance=10.0)
    targets = np.vstack([test.tips[:3], [[0.0, 0.0, 400.0]]])
    with pytest.raises(TargetError, match="row 3"):  # judged by the model's own reach, at the gate
        SafetyGate(ctrl, open_loop=True).check_targets(targets)
    assert SafetyGate(SupervisedController(result.model, max_distance=None)).check_targets(targets).shape == (4, 3)
    assert ctrl.predict(targets).shape == (4, 3)  # computing commands sends nothing: the gate refuses
    with pytest.raises(TargetError, match="row 1"):
        ctrl.predict([[0.0, 0.0, 100.0], [np.nan, 0.0, 100.0]])


def test_canonical_step_stays_on_the_rails():
    model = ConstantCurvature()
    d = np.array([[9.9, 0.0, 2.0]])
    target = model.forward([[12.0, 0.0, 2.0]]) if False else model.forward(d) + np.array([[-30.0, 0.0, 0.0]])
    new = canonical_step(d, model.jacobian(d), target - model.forward(d), model.rails)
    assert new.min() == 0.0 and new.max() <= 10.0


def test_feedback_corrects_a_wrong_model():
    # The controller believes the nominal model; the robot bends less (larger cable radius).
    from tendonlab.control.analytic import AnalyticController

    robot = SimulatedRobot(ConstantCurvature(cable_radius=6.0), NonIdealities.ideal())
    ctrl = AnalyticController(ConstantCurvature(), max_distance=None)
    targets = robot.model.forward(np.array([[4.0, 0.0, 1.0], [0.0, 6.0, 2.0], [3.0, 3.0, 0.0]]))
    fb = FeedbackController(ctrl, ctrl.jacobian, 3)
    open_err, fb_err = [], []
    for t in targets:
        robot.home()
        open_err.append(np.linalg.norm(ctrl.reach(robot, t).tip - t))
        robot.home()
        reach = fb.reach(robot, t)
        fb_err.append(np.linalg.norm(reach.tip - t))
        assert len(reach.commands) <= 3 + 2
        assert (reach.commands >= 0).all() and (reach.commands <= 10).all()
    assert np.mean(open_err) > 1.0
    assert np.mean(fb_err) < 0.05 * np.mean(open_err)


def test_residual_model_learns_from_300_rows():
    from tendonlab.control.learned.residual import load_residual, train_residual  # noqa: F401

    truth = ConstantCurvature(cable_radius=5.6, length=112.0)
    data = cc_dataset(step=0.2, noise=0.1, model=truth)
    rng = np.random.default_rng(0)
    idx = rng.permutation(len(data))
    small, test = data.subset(np.sort(idx[:300])), data.subset(np.sort(idx[300:1300]))
    model = train_residual(small)
    err = np.linalg.norm(truth.forward(model.inverse(test.tips)) - test.tips, axis=1)
    assert err.mean() < 0.5, err.mean()
    assert (model.inverse(test.tips).min(axis=1) == 0).all()


def test_fine_tuning_on_a_new_structure(trained):
    result, _ = trained
    new = ConstantCurvature(cable_radius=6.5)
    small = cc_dataset(step=1.0, noise=0.05, model=new, seed=4)
    tuned = train_supervised(small, replace(FAST, ridge=1e-3, val_fraction=0.0), init=result.model).model
    assert tuned.metadata["fine_tuned_from"] is not None
    targets = new.forward(np.random.default_rng(5).uniform(0, 8, (100, 3)) * np.array([1, 1, 0]))
    before = np.linalg.norm(new.forward(result.model.inverse(targets)) - targets, axis=1).mean()
    after = np.linalg.norm(new.forward(tuned.inverse(targets)) - targets, axis=1).mean()
    assert after < 0.5 * before, (before, after)


def test_thesis_preset_is_algorithm5(tmp_path, capsys):
    from tendonlab.cli import main

    cfg = PRESETS["thesis"]
    assert (cfg.inverse.depth, cfg.inverse_epochs, cfg.readout, cfg.refine) == (3, 2000, "adam", 0)
    data = cc_dataset(step=1.0)
    path = tmp_path / "d.parquet"
    data.save(path)
    out = tmp_path / "t.safetensors"
    assert main(["train", "supervised", "--data", str(path), "--out", str(out), "--preset", "thesis", "--epochs", "1", "--no-progress", "--json"]) == 0
    report = __import__("json").loads(capsys.readouterr().out)
    assert any("29600" in note for note in report["notes"])
    m = load_model(out)
    assert m.config.refine == 0 and m.config.inverse.activation == "relu"


def test_canonical_step_property_valid_for_any_input():
    from hypothesis import given, settings
    from hypothesis import strategies as st
    from hypothesis.extra.numpy import arrays

    rails = Rails(3, 10.0)
    finite = st.floats(-50, 50, allow_nan=False)

    @settings(max_examples=200, deadline=None)
    @given(arrays(float, (4, 3), elements=st.floats(0, 10)), arrays(float, (4, 3, 3), elements=finite), arrays(float, (4, 3), elements=finite))
    def check(d, J, e):
        d = d - d.min(axis=1, keepdims=True)
        for out in (canonical_step(d, J, e, rails), canonical_step(d[:1], J[:1], e[:1], rails)):
            assert np.isfinite(out).all()
            assert (out.min(axis=1) == 0).all() and (out <= 10.0).all()

    check()


def test_residual_model_through_the_cli_and_model_spec(tmp_path, capsys):
    import json

    from tendonlab.cli import main
    from tendonlab.control import make_controller

    truth = ConstantCurvature(cable_radius=5.6)
    data = cc_dataset(step=0.5, noise=0.05, model=truth)
    path = tmp_path / "d.parquet"
    data.save(path)
    out = tmp_path / "r.safetensors"
    assert main(["train", "supervised", "--data", str(path), "--residual", "--rows", "300", "--out", str(out), "--no-progress", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["validation"]["rows"] > 0
    ctrl = make_controller(f"model:{out}")
    targets = data.tips[:50]
    d = ctrl.predict(targets)
    assert (d.min(axis=1) == 0).all() and (d <= 10).all()
    assert np.linalg.norm(truth.forward(d) - targets, axis=1).mean() < 0.5


def test_loading_a_model_for_inference_does_not_import_torch(trained, tmp_path):
    result, test = trained
    path = result.model.save(tmp_path / "m.safetensors")
    code = (
        "import sys, numpy as np\n"
        "from tendonlab.control.learned.controller import model_controller\n"
        f"ctrl = model_controller({str(path)!r}, {{}})\n"
        f"ctrl.predict(np.array({test.tips[:3].tolist()!r}))\n"
        "print('torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "False"


def test_checkpoint_files_name_their_format_and_newer_versions_are_refused(tmp_path):
    from safetensors import safe_open

    from tendonlab.control.learned.checkpoint import SUPERVISED, CheckpointFormat, read_checkpoint, write_checkpoint

    path = write_checkpoint(tmp_path / "a.safetensors", SUPERVISED, {"frame": "base"}, {"w": np.eye(2)})
    with safe_open(str(path), framework="numpy") as f:
        header = __import__("json").loads(f.metadata()["tendonlab"])
    assert list(header)[:2] == ["format", "version"] and header["format"] == "tendonlab-supervised"
    fmt, back, tensors = read_checkpoint(path)
    assert fmt == SUPERVISED and back["frame"] == "base" and np.array_equal(tensors["w"], np.eye(2))
    newer = CheckpointFormat(SUPERVISED.name, SUPERVISED.version + 1, SUPERVISED.what)
    write_checkpoint(tmp_path / "b.safetensors", newer, {}, {"w": np.eye(2)})
    with pytest.raises(ControllerError, match="newer than this tendonlab reads"):
        load_model(tmp_path / "b.safetensors")
    other = CheckpointFormat("something-else", 1, "thing")
    write_checkpoint(tmp_path / "c.safetensors", other, {}, {"w": np.eye(2)})
    with pytest.raises(ControllerError, match="not a tendonlab supervised model"):
        load_model(tmp_path / "c.safetensors")


def test_run_rows_keep_the_validation_rows_apart_and_fine_tuning_raises_the_ridge(trained):
    from tendonlab.control.learned.runs import fine_tuning_config, select_rows

    result, _ = trained
    data = cc_dataset(step=1.0)
    _, val_all, _ = select_rows(data, FAST)
    train_set, val_set, notes = select_rows(data, FAST, rows=50)
    assert len(train_set) == 50 and val_set.fingerprint() == val_all.fingerprint() and notes == []
    assert not set(map(tuple, train_set.tips)) & set(map(tuple, val_set.tips))
    _, _, notes = select_rows(data, FAST, thesis=True)
    assert any("29600" in note for note in notes)
    with pytest.raises(ValueError, match="--rows 5: must be between 10"):
        select_rows(data, FAST, rows=5)
    tuned, notes = fine_tuning_config(FAST, result.model)
    assert tuned.ridge == 1e-3 and notes
    assert fine_tuning_config(FAST, None) == (FAST, [])
