"""DataTwin: exact at measured nodes, bilinear between them, filled nodes, equal pull, SPEC, noise."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.control.collect import run_actions
from tendonlab.data import Dataset, DatasetError
from tendonlab.errors import SpecError
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid
from tendonlab.rails import RailError
from tendonlab.robots import ROBOTS, make_robot
from tendonlab.robots.twin import DataTwin

MODEL = ConstantCurvature()


def grid_dataset(step: float = 0.5, drop: np.ndarray | None = None) -> Dataset:
    actions = action_grid(3, step, 10.0)
    keep = np.ones(len(actions), bool) if drop is None else ~drop
    return Dataset(actions[keep], MODEL.forward(actions[keep]), {"source": "test grid"})


@pytest.fixture(scope="module")
def full_twin() -> DataTwin:
    return DataTwin(grid_dataset(), model=MODEL)


def test_exact_at_measured_nodes(full_twin):
    ds = full_twin.dataset
    assert_allclose(full_twin.forward(ds.actions), ds.tips, atol=1e-12)
    assert full_twin.fill_report()["filled_nodes"] == 0


def test_bilinear_between_nodes_is_close_to_the_model(full_twin):
    rng = np.random.default_rng(1)
    d = rng.uniform(0, 10, (500, 3))
    d[np.arange(500), rng.integers(0, 3, 500)] = 0.0  # on the faces
    err = np.linalg.norm(full_twin.forward(d) - MODEL.forward(d), axis=1)
    # Bilinear error on a 0.5 mm grid of a smooth map: well under the data noise.
    assert err.max() < 0.1


def test_bilinear_is_exactly_linear_along_an_edge(full_twin):
    a, b = np.array([0.0, 0.0, 2.0]), np.array([0.0, 0.0, 2.5])
    mid = full_twin.forward((a + b) / 2)
    assert_allclose(mid, (full_twin.forward(a) + full_twin.forward(b)) / 2, atol=1e-12)


def test_equal_pull_comes_from_the_model(full_twin):
    d = np.array([[3.0, 5.0, 1.5], [2.0, 2.0, 2.0], [4.0, 9.5, 7.0]])
    # At grid-aligned canonical parts, the twin is the model's equal-pull difference on top of the measurement.
    assert_allclose(full_twin.forward(d), MODEL.forward(d), atol=1e-9)


def test_missing_nodes_are_filled_and_reported():
    actions = action_grid(3, 0.5, 10.0)
    drop = np.zeros(len(actions), bool)
    drop[np.random.default_rng(0).choice(len(actions), 80, replace=False)] = True
    twin = DataTwin(grid_dataset(drop=drop), model=MODEL)
    report = twin.fill_report()
    assert report["filled_nodes"] == 80
    assert report["measured_nodes"] + 80 == report["grid_nodes"] == len(actions)
    filled = np.array(report["filled_actions_mm"])
    assert_allclose(np.sort(filled, axis=0), np.sort(actions[drop], axis=0))
    # The quadratic fill of a smooth map is accurate to well under a grid step of motion (~4 mm).
    err = np.linalg.norm(twin.forward(actions[drop]) - MODEL.forward(actions[drop]), axis=1)
    assert err.max() < 0.2


def test_calibrates_by_default_and_lands_in_the_data_frame():
    from tendonlab.kinematics.calibrated import CalibratedModel

    rot = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # tracker: robot axis along -y
    actions = action_grid(3, 1.0, 10.0)
    tips = MODEL.forward(actions) @ rot.T + [-43.0, -30.0, 276.0]
    twin = DataTwin(Dataset(actions, tips, {"frame": "tracker"}))
    assert isinstance(twin.calibration_model, CalibratedModel)
    assert twin.model is twin  # the twin is its own noise-free map
    assert twin.frame == "tracker"
    d = np.array([2.0, 3.0, 4.0])
    assert_allclose(twin.forward(d), MODEL.forward(d) @ rot.T + [-43.0, -30.0, 276.0], atol=1e-6)


def test_robot_interface_and_rails(full_twin):
    tips = run_actions(full_twin, [[1.0, 0.0, 0.0], [0.0, 2.5, 5.0]])
    assert_allclose(tips, MODEL.forward(np.array([[1.0, 0, 0], [0, 2.5, 5.0]])), atol=0.05)
    with pytest.raises(RailError, match="cable 2.*10.5 mm is above the rail maximum 10 mm"):
        full_twin.move([0.0, 10.5, 0.0])
    assert_allclose(full_twin.position, [0.0, 2.5, 5.0])  # nothing moved


def test_noise_and_repeatability_are_seeded():
    ds = grid_dataset(1.0)
    a = DataTwin(ds, model=MODEL, noise_std=0.1, repeat_std=0.2, seed=3)
    b = DataTwin(ds, model=MODEL, noise_std=0.1, repeat_std=0.2, seed=3)
    acts = np.random.default_rng(0).uniform(0, 10, (200, 3))
    ta, tb = run_actions(a, acts), run_actions(b, acts)
    assert_allclose(ta, tb)
    spread = (ta - a.forward(acts)).std(axis=0)
    assert_allclose(spread, np.sqrt(0.1**2 + 0.2**2), rtol=0.25)


def test_refuses_datasets_that_are_not_a_grid():
    actions = np.array([[0.0, 1.0, 2.0], [1.0, 1.0, 1.0], [0.0, 0.0, 1.0], [2.0, 0.0, 0.0], [0, 2.0, 0]])
    with pytest.raises(DatasetError, match="row 1.*no cable at zero"):
        DataTwin(Dataset(actions, MODEL.forward(actions)), model=MODEL)
    actions = np.array([[0.0, 1.0, 2.0], [0.0, 0.0, 1.0], [2.0, 0.0, 0.0], [0, 2.0, 0], [0, 0.35, 1.0]])
    with pytest.raises(DatasetError, match="row 0.*not on a 0.35 mm grid"):
        DataTwin(Dataset(actions, MODEL.forward(actions)), model=MODEL)
    actions = np.array([[0.0, 1.0, 2.0], [0.0, 0.0, 1.0], [2.0, 0.0, 0.0], [0, 2.0, 0], [0, 0.05, 1.0]])
    with pytest.raises(DatasetError, match="only 5 of the 4921 nodes of the 0.05 mm grid"):
        DataTwin(Dataset(actions, MODEL.forward(actions)), model=MODEL)


def test_spec_options():
    spec = ROBOTS.parse("twin:a/b.csv?noise=0.1&repeat=0.05")
    assert (spec.argument, spec.options) == ("a/b.csv", {"noise_std": 0.1, "repeat_std": 0.05})
    with pytest.raises(SpecError, match="unknown option 'nois'"):
        make_robot("twin:a.csv?nois=1")
    with pytest.raises(SpecError, match="noise='x' must be a number"):
        make_robot("twin:a.csv?noise=x")


def test_spec_builds_a_twin_from_a_file(tmp_path):
    ds = grid_dataset(1.0)
    path = tmp_path / "grid.parquet"
    ds.save(path)
    robot = make_robot(f"twin:{path}", seed=0)
    assert robot.name == f"twin:{path}"
    with robot:
        robot.home()
        robot.move([0.0, 3.0, 0.0])
        assert_allclose(robot.measure(), MODEL.forward([0.0, 3.0, 0.0]), atol=1e-4)


def test_real_data_twin_reproduces_measurements(armlab_csv):
    twin = make_robot(f"twin:{armlab_csv}")
    ds = twin.dataset
    assert twin.frame == "tracker"
    assert_allclose(twin.forward(ds.actions[::50]), ds.tips[::50], atol=1e-9)
    report = twin.fill_report(list_limit=0)
    assert report["grid_nodes"] == 30301
    assert report["measured_nodes"] == len(ds) == 27225
    assert report["filled_nodes"] == 30301 - 27225


def test_cli_twin_reports_filled_nodes(tmp_path, capsys):
    import json

    from tendonlab.cli import main
    from tendonlab.data.tables import read_table

    actions = action_grid(3, 1.0, 10.0)
    drop = np.zeros(len(actions), bool)
    drop[[5, 40, 200]] = True
    path = tmp_path / "g.parquet"
    Dataset(actions[~drop], MODEL.forward(actions[~drop])).save(path)
    filled = tmp_path / "filled.csv"
    assert main(["twin", "--data", str(path), "--out", str(filled), "--list", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["filled_nodes"] == 3 and report["grid_nodes"] == len(actions)
    table = read_table(filled, ["d1", "d2", "d3", "x", "y", "z"])
    assert_allclose(np.sort(table[:, :3], axis=0), np.sort(actions[drop], axis=0))
    assert np.linalg.norm(table[:, 3:] - MODEL.forward(table[:, :3]), axis=1).max() < 0.5
    assert main(["twin", "--data", str(path), "--out", str(filled)]) == 2  # refuses without --overwrite
    assert "pass --overwrite" in capsys.readouterr().err
    assert main(["twin", "--data", str(path)]) == 0
    summary = capsys.readouterr().out
    assert f"{len(actions)} nodes, {len(actions) - 3} measured, 3 filled" in summary


def test_fill_does_not_smear_a_step_in_the_data():
    # A grid whose rows with d1 >= 5 mm are all offset by 5 mm in x (like a marker that moved).
    actions = action_grid(3, 0.5, 10.0)
    offset = np.where(actions[:, :1] >= 5.0 - 1e-9, [5.0, 0.0, 0.0], 0.0)
    tips = MODEL.forward(actions) + offset
    gone = [i for i, a in enumerate(actions) if a[2] == 0 and a[1] == 3.0 and a[0] in (4.5, 5.0)]
    keep = np.ones(len(actions), bool)
    keep[gone] = False
    twin = DataTwin(Dataset(actions[keep], tips[keep]), model=MODEL)
    report = twin.fill_report()
    assert report["filled_nodes"] == 2 and report["one_sided_fills"] >= 1
    # Each filled node takes its own side of the step (a two-sided fit would be ~2.5 mm off).
    err = np.linalg.norm(twin.forward(actions[gone]) - tips[gone], axis=1)
    assert err.max() < 0.3
