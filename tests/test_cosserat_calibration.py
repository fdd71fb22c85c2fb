"""Cosserat calibration: recovery of a known loaded rod, the file, SPECs, CLI, residual prior."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tendonlab.cli import main
from tendonlab.control import make_controller
from tendonlab.control.learned.checkpoint import read_checkpoint
from tendonlab.control.learned.residual import ResidualModel, load_residual, train_residual
from tendonlab.data import Dataset
from tendonlab.errors import SpecError
from tendonlab.kinematics.calibrated import CalibratedModel, load_calibrated_model, model_kind
from tendonlab.kinematics.cosserat import CosseratRod, RodSegment
from tendonlab.kinematics.cosserat_calibration import calibrate_cosserat
from tendonlab.kinematics.grid import action_grid
from tendonlab.robots import make_robot

ROT = Rotation.from_euler("xyz", [-92.0, 3.0, 118.0], degrees=True).as_matrix()
TRANS = np.array([-46.0, -33.0, 274.0])
MIRROR = (0, 2, 1)
#: A horizontal robot that sags: weight along base -x, a marker weight at the tip.
TRUE = CosseratRod(segments=(RodSegment(length=106.0, tendon_radius=4.4, weight=4e-3),), gravity=(-1.0, 0.0, 0.0),
                   tip_force=(-0.1, 0.0, 0.0), steps=8)
FIT = ("length", "radii", "gravity", "tip_load")


def synthetic(noise=0.01, seed=0) -> Dataset:
    actions = action_grid(3, 2.0, 10.0)
    tips = TRUE.forward(actions[:, list(MIRROR)]) @ ROT.T + TRANS
    tips = tips + np.random.default_rng(seed).normal(0.0, noise, tips.shape)
    return Dataset(actions, tips, {"frame": "tracker", "source": "synthetic"})


@pytest.fixture(scope="module")
def cal():
    return calibrate_cosserat(synthetic(), fit=FIT, holdout=0.2, seed=1, max_evaluations=25)


def test_calibration_recovers_a_sagging_rod_that_constant_curvature_cannot(cal):
    after = cal.report["after"]["held_out_rows"]
    before = cal.report["before"]["held_out_rows"]  # the constant-curvature calibration
    assert before["mean"] > 0.2
    assert after["mean"] < 0.03  # the noise floor (0.01 mm per axis)
    p = cal.report["parameters"]
    assert p["length_mm"] == pytest.approx(106.0, abs=0.2)
    assert np.allclose(p["tendon_radius_mm"], 4.4, atol=0.05)
    assert p["cable_order"] == list(MIRROR)
    # Gravity found where it acts, in the tracker frame.
    assert np.dot(p["gravity_in_tracker"], ROT @ [-1.0, 0.0, 0.0]) > 0.95


def test_the_file_says_its_kind_and_loads_as_the_same_model(cal, tmp_path):
    path = cal.save(tmp_path / "cosserat.json")
    data = json.loads(path.read_text())
    assert data["model_kind"] == "cosserat" and data["calibrated_model"]["model"]["type"] == "CosseratRod"
    loaded = load_calibrated_model(path)
    assert isinstance(loaded, CalibratedModel) and model_kind(loaded) == "cosserat"
    d = np.array([[2.0, 5.0, 0.0], [0.0, 1.0, 7.0]])
    assert np.allclose(loaded.forward(d), cal.model.forward(d), atol=1e-9)
    # The SPECs: a cosserat robot and controller of the file; cc: refuses it, naming the kind.
    robot = make_robot(f"cosserat:{path}")
    assert robot.frame == "tracker" and np.allclose(robot.model.forward(d), loaded.forward(d), atol=1e-9)
    with pytest.raises(SpecError, match="cosserat calibration"):
        make_robot(f"cc:{path}")
    ctrl = make_controller(f"cosserat:{path}", nearest=True)
    target = loaded.forward(d)
    assert np.linalg.norm(loaded.forward(ctrl.predict(target)) - target, axis=1).max() < 1e-3


def test_residual_model_on_a_cosserat_prior_round_trips(cal, tmp_path):
    ds = synthetic(noise=0.01, seed=3)
    res = train_residual(ds, prior=cal.model)
    path = res.save(tmp_path / "res.safetensors")
    _, header, tensors = read_checkpoint(path)
    again = load_residual(path, header, tensors)
    assert isinstance(again, ResidualModel) and model_kind(again.prior) == "cosserat"
    d = ds.actions[:5]
    assert np.allclose(again.forward(d), res.forward(d), atol=1e-9)
    assert np.linalg.norm(res.forward(ds.actions) - ds.tips, axis=1).mean() < 0.03


def test_cli_calibrates_the_cosserat_rod(tmp_path, capsys):
    data = tmp_path / "d.csv"
    synthetic().save(data)
    out = tmp_path / "cal.json"
    args = ["calibrate", "--model", "cosserat", "--data", str(data), "--out", str(out), "--fit", "length,gravity,tip_load",
            "--rows", "30", "--evaluations", "4"]  # the wiring, not the fit (test_calibration_recovers_... checks that)
    assert main(args) == 0
    assert "calibrated the Cosserat rod" in capsys.readouterr().out
    assert model_kind(load_calibrated_model(out)) == "cosserat"
    assert main(args) == 2  # refuses to overwrite
    assert main([*args, "--overwrite", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["model"] == "cosserat"


def test_workspace_compare_takes_a_cosserat_calibration(cal, tmp_path, capsys):
    data = tmp_path / "d.csv"
    synthetic().save(data)
    path = cal.save(tmp_path / "cosserat.json")
    out = tmp_path / "cmp"
    assert main(["workspace", "compare", "--data", str(data), "--model", f"cosserat:{path}", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    methods = {m["key"]: m for m in summary["methods"]}
    assert summary["model"]["type"] == "CalibratedModel" and summary["model"]["model"]["type"] == "CosseratRod"
    # The file's own model, as it is, fits its data; the constant-curvature calibration does not.
    assert methods["model_all"]["mean"] < 0.05 < methods["calibrated"]["mean"]
