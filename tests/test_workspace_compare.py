"""Experiment 2: the thesis's set comparison, per-action errors, outputs, CLI and reproduce step."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from tendonlab.cli import main
from tendonlab.data import Dataset, read_dataset
from tendonlab.experiments.reproduce import reproduce
from tendonlab.experiments.workspace_compare import (
    THESIS,
    compare_workspaces,
    highest_point_alignment,
    nearest_distances,
    write_outputs,
)
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid

ROT = Rotation.from_euler("x", -90.0, degrees=True).as_matrix()  # robot axis along -y
SHIFT = np.array([-43.0, -34.0, 276.0])


def measured(model: ConstantCurvature, step=1.0, noise=0.0, seed=0) -> Dataset:
    actions = action_grid(3, step, 10.0)
    tips = model.forward(actions) @ ROT.T + SHIFT + np.random.default_rng(seed).normal(0, noise, (len(actions), 3))
    return Dataset(actions, tips, {"frame": "tracker", "source": "synthetic"})


def test_nearest_and_highest_point_closed_forms():
    cloud = np.array([[0.0, 0, 0], [0, 0, 10], [3, 4, 5]])
    assert_allclose(nearest_distances(np.array([[0.0, 0, 1], [3, 4, 7]]), cloud), [1.0, 2.0])
    moved = cloud + [1.0, 2.0, 3.0]
    assert_allclose(highest_point_alignment(moved, cloud, [0, 0, 1]), [1.0, 2.0, 3.0])


def test_the_nominal_robot_matches_its_model():
    ds = measured(ConstantCurvature(), noise=0.05)
    r = compare_workspaces(ds)
    methods = {m["key"]: m for m in r.summary["methods"]}
    for key in ("thesis", "set_rigid", "rigid", "calibrated", "calibrated_all"):
        assert {"method", "mean", "median", "max", "n"} <= set(methods[key])
    # Noise of 0.05 mm per axis: about 0.08 mm of 3-D error.
    assert methods["rigid"]["mean"] < 0.12
    assert methods["calibrated"]["mean"] < 0.12
    assert methods["thesis"]["mean"] < 0.3  # one noisy highest point sets the translation
    assert methods["calibrated"]["n"] == round(0.1 * len(ds))


def test_a_different_robot_is_caught_per_action_and_fixed_by_calibration():
    ds = measured(ConstantCurvature(cable_radius=6.0, length=104.0), noise=0.05)
    r = compare_workspaces(ds)
    m = {x["key"]: x for x in r.summary["methods"]}
    assert m["rigid"]["mean"] > 2.0  # the nominal model bends more than this robot
    assert m["calibrated"]["mean"] < 0.12
    # Set distances flatter the model: never above the per-action errors after the same registration.
    assert m["set_rigid"]["mean"] <= m["rigid"]["mean"] + 1e-9
    assert r.summary["calibration"]["parameters"]["cable_radius_mm"] == pytest.approx(6.0, abs=0.05)


def test_outputs(tmp_path):
    r = compare_workspaces(measured(ConstantCurvature(), step=2.0, noise=0.05))
    files = write_outputs(r, tmp_path)
    for name in files.values():
        assert (tmp_path / name).stat().st_size > 500
    summary = json.loads((tmp_path / files["json"]).read_text())
    assert summary["methods"] == r.summary["methods"] and summary["thesis"] == THESIS
    calibration = json.loads((tmp_path / files["calibration"]).read_text())
    assert calibration["report"]["parameters"] == summary["calibration"]["parameters"]


def test_cli_compare_and_plain_workspace(tmp_path, capsys):
    data = tmp_path / "m.parquet"
    measured(ConstantCurvature(cable_radius=5.5), step=2.0, noise=0.05).save(data)
    out = tmp_path / "cmp"
    assert main(["workspace", "compare", "--data", str(data), "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads((out / "workspace_compare.json").read_text())
    assert {k: v for k, v in printed.items() if k != "files"} == written
    assert all(Path(path).exists() for path in printed["files"].values())
    assert (out / "fig6_7_distance_histogram.png").exists()
    # Without the subcommand, ``workspace`` still samples the model.
    assert main(["workspace", "--out", str(tmp_path / "ws"), "--step", "2.5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["points"] == 5**3


def test_real_data_comparison(armlab_csv):
    r = compare_workspaces(read_dataset(armlab_csv))
    m = {x["key"]: x for x in r.summary["methods"]}
    assert m["thesis"]["n"] == 27225
    # Same order of magnitude as the thesis's 2.93 mm; calibration beats rigid registration.
    assert 1.0 < m["thesis"]["mean"] < 5.0
    assert m["calibrated"]["mean"] < 0.5 * m["rigid"]["mean"]


def test_reproduce_step_on_real_data(tmp_path, armlab_csv):
    metrics = reproduce(tmp_path, quick=True, only=["workspace_compare"], data=armlab_csv, progress=False)
    m = metrics["workspace_compare"]
    assert m["data"] == str(armlab_csv)
    assert m["twin_leaveout"]["mean"] < 0.25  # the twin's accuracy target, on the real data
    assert m["calibrated"]["mean"] < m["rigid"]["mean"]
    assert json.loads((tmp_path / "exp2_workspace_compare.json").read_text())["dataset"]["rows"] == 27225
