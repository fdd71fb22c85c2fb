"""Calibration: closed-form registration, recovery of known parameters, the calibrated model's interface."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from tendonlab.cli import main
from tendonlab.data import Dataset, read_dataset
from tendonlab.kinematics import ConstantCurvature, WorkspaceError
from tendonlab.kinematics.calibrated import CalibratedModel, CalibrationError, load_calibrated_model, swing_twist
from tendonlab.kinematics.calibration import calibrate
from tendonlab.kinematics.grid import action_grid
from tendonlab.metrics import residual_stats
from tendonlab.robots import make_robot

ROT = Rotation.from_euler("xyz", [-92.0, 3.0, 118.0], degrees=True).as_matrix()  # axis roughly along -y
TRANS = np.array([-46.0, -33.0, 274.0])
TRUE = ConstantCurvature(cable_radius=4.4, length=106.0, cable_angle_offset=0.2)
MIRROR = (0, 2, 1)


def synthetic(step=1.0, noise=0.0, seed=0) -> Dataset:
    """Data of a known robot: mirrored cables, in a tracker frame, with optional noise."""
    actions = action_grid(3, step, 10.0)
    tips = TRUE.forward(actions[:, list(MIRROR)]) @ ROT.T + TRANS
    tips = tips + np.random.default_rng(seed).normal(0.0, noise, tips.shape)
    return Dataset(actions, tips, {"frame": "tracker", "source": "synthetic"})


@pytest.fixture(scope="module")
def cal():
    return calibrate(synthetic(noise=0.05), holdout=0.2, seed=1)


def test_swing_twist_splits_a_rotation():
    swing, twist = swing_twist(ROT)
    c, s = math.cos(twist), math.sin(twist)
    assert_allclose(swing @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]), ROT, atol=1e-12)
    assert_allclose(swing @ [0, 0, 1], ROT[:, 2], atol=1e-12)
    # The swing is the smallest rotation doing so: its axis is perpendicular to z.
    assert abs(Rotation.from_matrix(swing).as_rotvec()[2]) < 1e-12


def test_calibration_recovers_the_robot(cal):
    p = cal.report["parameters"]
    assert p["length_mm"] == pytest.approx(106.0, abs=0.3)
    assert p["cable_radius_mm"] == pytest.approx(4.4, abs=0.02)
    assert p["handedness"] == "mirrored" and p["cable_order"] == list(MIRROR)
    # The same map as the true robot everywhere on the rails (not only at the fitted rows).
    d = np.random.default_rng(5).uniform(0, 10, (300, 3))
    truth = TRUE.forward(d[:, list(MIRROR)]) @ ROT.T + TRANS
    assert np.linalg.norm(cal.model.forward(d) - truth, axis=1).max() < 0.1
    # Residuals: the noise floor after, far more before.
    after, before = cal.report["after"]["held_out_rows"], cal.report["before"]["held_out_rows"]
    assert after["mean"] < 0.12 < before["mean"]
    assert after["n"] == cal.report["rows_held_out"] == round(0.2 * len(synthetic()))
    assert set(after["per_axis"]) == {"x", "y", "z"}


def test_residual_stats_closed_form():
    s = residual_stats(np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]]))
    assert (s["mean"], s["median"], s["max"], s["n"]) == (3.0, 3.0, 5.0, 2)
    assert s["per_axis"]["x"]["mean_abs"] == 1.5 and s["per_axis"]["z"]["bias"] == 0.5


def test_calibrated_model_interface(cal):
    m = cal.model
    d = np.array([[1.0, 0.0, 4.0], [0.0, 7.5, 2.0], [3.0, 3.0, 0.0]])
    # batch equals loop
    assert_allclose(m.forward(d), np.stack([m.forward(x) for x in d]), atol=1e-12)
    # inverse then forward (tracker-frame targets -> canonical displacements, data order)
    assert_allclose(m.inverse(m.forward(d)), d, atol=1e-9)
    # Jacobian against central differences
    eps = 1e-6
    fwd = lambda x: m.forward(x, extrapolate=True)  # noqa: E731  (central differences step past the rails)
    num = np.stack([(fwd(d + eps * e) - fwd(d - eps * e)) / (2 * eps) for e in np.eye(3)], axis=-1)
    assert_allclose(m.jacobian(d), num, atol=1e-6)
    # backbone ends at the tip, starts at the base origin; pose translation is the tip
    bb = m.backbone(d, points=10)
    assert_allclose(bb[:, -1], m.forward(d), atol=1e-9)
    assert_allclose(bb[:, 0], np.broadcast_to(m.translation, (3, 3)), atol=1e-9)
    assert_allclose(m.pose(d)[:, :3, 3], m.forward(d), atol=1e-9)
    with pytest.raises(WorkspaceError):
        m.inverse(m.translation + [0.0, 500.0, 0.0])
    far = m.forward([[10.0, 0.0, 0.0]]) + 30 * m.rotation[:, 0]
    assert m.inverse(far, on_miss="project").max() <= 10.0


def test_save_load_and_spec(cal, tmp_path):
    path = cal.save(tmp_path / "cal.json")
    with pytest.raises(CalibrationError, match="exists already"):
        cal.save(path)
    loaded = load_calibrated_model(path)
    d = np.random.default_rng(2).uniform(0, 10, (20, 3))
    assert_allclose(loaded.forward(d), cal.model.forward(d), atol=1e-12)
    robot = make_robot(f"cc:{path}")
    assert robot.frame == "tracker"
    robot.home()
    robot.move([0.0, 2.0, 5.0])
    assert_allclose(robot.measure(), cal.model.forward([0.0, 2.0, 5.0]), atol=1e-12)
    data = json.loads(path.read_text())
    del data["calibrated_model"]["rotation"]
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(CalibrationError, match="missing field 'rotation'"):
        load_calibrated_model(tmp_path / "bad.json")
    (tmp_path / "notjson.json").write_text("{")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        load_calibrated_model(tmp_path / "notjson.json")


def test_refuses_bad_requests():
    ds = synthetic(step=2.0)
    with pytest.raises(CalibrationError, match="unknown parameter"):
        calibrate(ds, fit=("length", "stiffness"))
    with pytest.raises(CalibrationError, match="holdout"):
        calibrate(ds, holdout=1.5)
    with pytest.raises(CalibrationError, match="cable_order"):
        CalibratedModel(ConstantCurvature(), np.eye(3), np.zeros(3), (0, 0, 1))
    with pytest.raises(CalibrationError, match="rotation"):
        CalibratedModel(ConstantCurvature(), np.diag([1.0, 1.0, -1.0]), np.zeros(3), (0, 1, 2))


def test_fixed_parameters_stay_fixed():
    cal = calibrate(synthetic(step=2.0), fit=("cable_radius",))
    assert cal.report["parameters"]["length_mm"] == 110.0
    assert cal.report["fitted_parameters"] == ["cable_radius"]


def test_cli_calibrate(tmp_path, capsys):
    data = tmp_path / "d.parquet"
    synthetic(step=2.0, noise=0.02).save(data)
    out = tmp_path / "cal.json"
    assert main(["calibrate", "--data", str(data), "--out", str(out), "--plot", str(tmp_path / "r.png"), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["after"]["fitted_rows"]["mean"] < 0.05
    assert printed["after"]["held_out_rows"]["n"] > 0  # the one default holdout, as workspace compare's
    assert load_calibrated_model(out).model.length == pytest.approx(106.0, abs=0.5)
    assert (tmp_path / "r.png").stat().st_size > 1000
    before = out.read_bytes()
    assert main(["calibrate", "--data", str(data), "--out", str(out)]) == 2  # refuses without --overwrite
    assert "pass --overwrite" in capsys.readouterr().err and out.read_bytes() == before
    assert main(["calibrate", "--data", str(data), "--out", str(out), "--holdout", "0", "--overwrite", "--plot", str(tmp_path / "r.png")]) == 0
    summary = capsys.readouterr().out
    assert summary.startswith(f"calibrated on {len(read_dataset(data))} rows: mean residual") and "held-out" not in summary


def test_real_data_calibration(armlab_csv):
    ds = read_dataset(armlab_csv)
    cal = calibrate(ds, holdout=0.1)
    r = cal.report
    assert r["parameters"]["handedness"] == "mirrored"
    # The robot axis points about along -y in the tracker frame (data README).
    assert r["parameters"]["robot_axis_in_tracker"][1] < -0.95
    assert_allclose(r["parameters"]["straight_tip_in_tracker_mm"], [-43.1, -144.2, 276.6], atol=3.0)
    assert r["after"]["held_out_rows"]["mean"] < 0.5 * r["before"]["held_out_rows"]["mean"]
    assert r["after"]["held_out_rows"]["mean"] < 3.0


def test_slack_is_recovered_and_the_interface_holds():
    slack = np.array([0.3, 0.0, 0.5])  # per data column
    actions = action_grid(3, 0.5, 10.0)
    eff = np.maximum(actions - slack, 0.0)
    tips = TRUE.forward(eff[:, list(MIRROR)]) @ ROT.T + TRANS
    ds = Dataset(actions, tips + np.random.default_rng(0).normal(0, 0.02, tips.shape), {"frame": "tracker"})
    cal = calibrate(ds, fit=("length", "cable_radius", "slack"))
    assert_allclose(cal.report["parameters"]["slack_mm"], slack, atol=0.03)
    assert cal.report["after"]["fitted_rows"]["mean"] < 0.05
    m = cal.model
    d = np.array([[1.0, 0.0, 4.0], [0.0, 7.5, 2.0], [3.0, 3.0, 0.0], [10.0, 0.0, 0.0]])
    assert_allclose(m.forward(m.inverse(m.forward(d))), m.forward(d), atol=1e-9)
    inside = np.array([[1.0, 0.2, 4.0], [0.6, 7.5, 2.0]])  # away from the kinks at d = slack
    eps = 1e-6
    num = np.stack([(m.forward(inside + eps * e) - m.forward(inside - eps * e)) / (2 * eps) for e in np.eye(3)], axis=-1)
    assert_allclose(m.jacobian(inside), num, atol=1e-6)
    # Inside its slack a cable does nothing.
    assert_allclose(m.forward([0.0, 0.0, 0.4]), m.forward([0.0, 0.0, 0.0]), atol=1e-12)
    assert_allclose(CalibratedModel.from_dict(m.to_dict()).forward(d), m.forward(d), atol=1e-12)
