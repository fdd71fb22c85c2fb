"""The library functions behind the commands: floored circles, run folders, a served virtual bench."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.data import Dataset
from tendonlab.experiments.circles import circle_from_data_with_floor, circle_from_model_with_floor, dataset_surface
from tendonlab.experiments.repeatability import run_to_folder
from tendonlab.experiments.workspace import sample_to_folder
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid
from tendonlab.kinematics.reachability import ReachableSurface
from tendonlab.robots import make_robot
from tendonlab.robots.twin import DataTwin
from tendonlab.virtual.bench import VirtualBench
from tendonlab.virtual.serve import serve

CC = ConstantCurvature()


def _grid_data(step=1.0, noise=0.05):
    actions = action_grid(3, step, 10.0)
    tips = CC.forward(actions) + np.random.default_rng(0).normal(0, noise, (len(actions), 3))
    return Dataset(actions, tips, {"frame": "base"})


def test_model_circle_floor_is_the_distance_to_the_model_surface():
    circle = circle_from_model_with_floor(CC, points=16)
    assert_allclose(circle.floor, ReachableSurface.from_model(CC).distance(circle.points))
    assert circle.metadata["floor_against"] == "the model's surface"
    moved = circle_from_model_with_floor(CC, points=16, on_surface=True)
    assert moved.floor.max() < 1e-6 and moved.metadata["projection_mean_mm"] == pytest.approx(circle.floor.mean())


def test_a_model_without_inverse_gives_the_circle_without_floor():
    circle = circle_from_model_with_floor(DataTwin(_grid_data()), points=12)
    assert circle.floor is None and "floor_against" not in circle.metadata


def test_dataset_surface_is_the_twin_for_a_grid_and_a_plane_fit_otherwise():
    grid = _grid_data()
    probe = grid.tips[::40] + [0.0, 0.0, 3.0]
    assert_allclose(dataset_surface(grid).distance(probe), DataTwin(grid).reachable_surface().distance(probe))
    scattered = Dataset(np.random.default_rng(1).uniform(0, 10, (300, 3)), grid.tips[:300], {"frame": "base"})
    assert_allclose(dataset_surface(scattered).distance(probe), ReachableSurface.from_points(scattered.tips).distance(probe))
    circle = circle_from_data_with_floor(grid, points=20, on_surface=True)
    assert circle.metadata["floor_against"] == "the data's surface" and circle.floor.max() < 1e-3


def test_repeatability_run_folder_refuses_a_second_run(tmp_path):
    summary = run_to_folder(lambda: make_robot("cc"), tmp_path / "run", label="cc", moves=3, config={"robot": "cc"})
    results = json.loads((tmp_path / "run" / "results.json").read_text())
    assert summary["homing"] == {k: results["homing"][k] for k in summary["homing"]}
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["robot"] == "cc" and config["moves"] == 3 and config["shape"] is True
    assert (tmp_path / "run" / "homing.png").exists() and (tmp_path / "run" / "shapes.png").exists()
    with pytest.raises(ValueError, match="refuses to overwrite a run"):
        run_to_folder(lambda: make_robot("cc"), tmp_path / "run", label="cc", moves=3)


def test_workspace_folder_holds_the_grid_and_its_extents(tmp_path):
    summary = sample_to_folder(CC, tmp_path / "ws", step=5.0, title="cc")
    table = np.loadtxt(tmp_path / "ws" / "workspace.csv", delimiter=",", skiprows=1)
    assert summary["points"] == len(table) == 27
    assert_allclose(table[:, 3:], CC.forward(table[:, :3]))
    assert_allclose(summary["span_mm"], np.round(table[:, 3:].max(axis=0) - table[:, 3:].min(axis=0), 3))


def test_serve_runs_for_its_duration_writes_the_ready_file_and_returns_the_stats(tmp_path):
    seen = []
    bench = VirtualBench("sim:structure1", speed=None, natnet=False, keep_log=False)
    stats = serve(bench, duration=0.3, ready_file=tmp_path / "ready.json", about={"robot": "sim:structure1"}, on_ready=seen.append)
    info = json.loads((tmp_path / "ready.json").read_text())
    assert seen == [info] and info["url"].startswith("socket://127.0.0.1:") and info["natnet"] is None
    assert info["robot"] == "sim:structure1"
    assert stats["commands_received"] == 0 and stats["natnet_frames"] == 0
