"""Trajectories: circles (Algorithm 7, section 5.5), lines, CSV, reachability distances."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

import tendonlab
from tendonlab.data import Dataset, DatasetError
from tendonlab.errors import TargetError
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid
from tendonlab.kinematics.reachability import ReachableSurface, check_targets
from tendonlab.trajectories import (
    Trajectory,
    TrajectoryError,
    circle_from_data,
    circle_from_model,
    circle_points,
    line,
    load_trajectory,
    onto_surface,
)

TOL = 1e-9


def test_circle_points_closed_form():
    c = np.array([1.0, -2.0, 3.0])
    n = np.array([0.0, 1.0, 1.0])
    pts = circle_points(c, 7.5, n, 100)
    assert pts.shape == (100, 3)
    assert_allclose(np.linalg.norm(pts - c, axis=1), 7.5, atol=TOL)
    assert_allclose((pts - c) @ (n / np.linalg.norm(n)), 0.0, atol=TOL)
    assert_allclose(pts.mean(axis=0), c, atol=TOL)
    # No repeated first point, evenly spaced
    gaps = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    assert_allclose(gaps, 2 * 7.5 * np.sin(np.pi / 100), atol=1e-9)


def test_circle_refuses_bad_input():
    with pytest.raises(TrajectoryError, match="radius"):
        circle_points([0, 0, 0], -1.0, [0, 0, 1])
    with pytest.raises(TrajectoryError, match="at least 3"):
        circle_points([0, 0, 0], 1.0, [0, 0, 1], points=2)


def test_circle_from_model_algorithm7():
    model = ConstantCurvature()
    traj = circle_from_model(model, plane=8.0)
    meta = traj.metadata
    assert len(traj) == 100
    # The straight tip is the top: the plane lies 8 mm below the length.
    assert_allclose(traj.points[:, 2], model.length - 8.0, atol=TOL)
    # Three-fold symmetric workspace: the centre of the saved ring is on the axis.
    assert_allclose(meta["centre_mm"][:2], [0.0, 0.0], atol=1e-6)
    # The saved grid tips really are at the plane, and the radius is their mean distance.
    actions = action_grid(3, 0.5, 10.0)
    tips = model.forward(actions)
    near = np.abs(tips[:, 2] - (model.length - 8.0)) <= meta["plane_tolerance_mm"]
    assert near.sum() == meta["saved_points"] >= 6
    assert_allclose(meta["radius_mm"], np.hypot(tips[near, 0], tips[near, 1]).mean(), rtol=1e-12)
    with pytest.raises(TrajectoryError, match="workspace spans"):
        circle_from_model(model, plane=500.0)


def test_circle_from_data_section55_on_simulated_data():
    model = ConstantCurvature()
    actions = action_grid(3, 0.25, 10.0)
    ds = Dataset(actions, model.forward(actions), {"frame": "base"})
    traj = circle_from_data(ds, height=95.0, tol=0.3)
    meta = traj.metadata
    assert meta["axis"] == "z"  # the axis the data spans least
    assert_allclose(traj.points[:, 2], 95.0, atol=TOL)
    ext = np.array(meta["extreme_points_mm"])
    centre = np.array(meta["centre_mm"])
    assert_allclose(centre[:2], ext[:, :2].mean(axis=0), atol=TOL)
    assert_allclose(meta["radius_mm"], np.linalg.norm(ext[:, :2] - centre[:2], axis=1).mean(), rtol=1e-12)
    with pytest.raises(TrajectoryError, match="only 0 measured tips"):
        circle_from_data(ds, height=500.0)


def test_reachable_surface_closed_forms():
    model = ConstantCurvature()
    surf = ReachableSurface.from_model(model)
    # Above the straight tip: the nearest reachable point is the straight tip itself.
    assert_allclose(surf.distance([[0.0, 0.0, model.length + 5.0]]), [5.0], atol=1e-6)
    # Reachable points are at distance zero.
    d = np.array([[3.0, 0.0, 1.0], [0.0, 7.5, 0.0], [10.0, 2.0, 0.0]])
    assert_allclose(surf.distance(model.forward(d)), 0.0, atol=1e-6)


def test_sampled_surface_agrees_with_exact():
    model = ConstantCurvature()
    exact = ReachableSurface.from_model(model)
    sampled = ReachableSurface.from_points(model.forward(action_grid(3, 0.2, 10.0)))
    traj = circle_from_model(model)
    grid_tips = model.forward(action_grid(3, 0.2, 10.0))
    exact_d = exact.distance(traj.points)
    nearest_sample = np.min(np.linalg.norm(grid_tips[None, :, :] - traj.points[:, None, :], axis=2), axis=1)
    # The exact nearest point is never farther than any reachable sample...
    assert (exact_d <= nearest_sample + 1e-9).all()
    # ...and the plane fit through samples agrees with it (it extends the surface a little
    # beyond the rail edge, so only the median is tight).
    diff = np.abs(sampled.distance(traj.points) - exact_d)
    assert np.median(diff) < 0.03 and diff.max() < 0.15
    moved = onto_surface(traj, exact)
    assert exact.distance(moved.points).max() < 1e-6
    assert moved.metadata["projection_mean_mm"] > 0.1


def test_twin_surface_projection_is_exact():
    from tendonlab.robots.twin import DataTwin

    model = ConstantCurvature()
    actions = action_grid(3, 0.5, 10.0)
    rng = np.random.default_rng(0)
    tips = model.forward(actions) + rng.normal(0, 0.1, (len(actions), 3))
    twin = DataTwin(Dataset(actions, tips, {"frame": "base"}))
    surf = twin.reachable_surface()
    d = rng.uniform(0, 10, (40, 3))
    d = d - d.min(axis=1, keepdims=True)
    p = twin.forward(d)
    assert np.percentile(surf.distance(p), 90) < 1e-3


def test_line_and_csv_round_trip(tmp_path):
    traj = line([0, 0, 100], [10, -5, 90], 11)
    assert_allclose(traj.points[0], [0, 0, 100])
    assert_allclose(traj.points[-1], [10, -5, 90])
    path = traj.save(tmp_path / "line.csv")
    back = load_trajectory(path)
    assert_allclose(back.points, traj.points, atol=0)
    assert back.metadata["kind"] == "line"
    with pytest.raises(TrajectoryError, match="exists"):
        traj.save(path)


def test_bad_csv_and_nan_targets(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,z\n1,2,3\n1,2\n")
    with pytest.raises(DatasetError, match="line 3"):
        load_trajectory(bad)
    nan = tmp_path / "nan.csv"
    nan.write_text("x,y,z\n1,2,3\nnan,2,3\n")
    pts = load_trajectory(nan).points
    with pytest.raises(TargetError, match="row 1"):
        check_targets(pts)
    surf = ReachableSurface.from_model(ConstantCurvature())
    with pytest.raises(TargetError, match="row 0.*from the reachable workspace"):
        check_targets([[0.0, 0.0, 300.0]], surf, max_distance=10.0)
    with pytest.raises(TrajectoryError, match="not finite"):
        Trajectory([[0.0, np.nan, 1.0]])


def test_floor_column_round_trip(tmp_path):
    model = ConstantCurvature()
    traj = circle_from_model(model, points=30).with_floor(ReachableSurface.from_model(model), what="model")
    assert traj.floor.shape == (30,) and traj.floor.mean() == pytest.approx(traj.metadata["floor_mean_mm"])
    back = load_trajectory(traj.save(tmp_path / "c.csv"))
    assert_allclose(back.floor, traj.floor, atol=0)
    assert_allclose(back.points, traj.points, atol=0)
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,q\n1,2,3\n")
    with pytest.raises(DatasetError, match="header"):
        load_trajectory(bad)


def test_the_circles_are_public_names():
    assert tendonlab.circle_from_model is circle_from_model and tendonlab.circle_from_data is circle_from_data


def test_a_calibrated_models_circle_lies_across_the_robots_own_axis():
    """A calibrated model hanging along the tracker's y (as the ARM-Lab robot): Algorithm 7's
    plane is across the robot's axis, carried into the tracker frame."""
    from tendonlab.kinematics.calibrated import CalibratedModel

    hang = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # base z -> tracker -y
    cal = CalibratedModel(ConstantCurvature(), rotation=hang, translation=np.array([3.0, -2.0, 50.0]), cable_order=(0, 1, 2))
    circle = circle_from_model(cal, points=24)
    base = circle_from_model(ConstantCurvature(), points=24)
    assert circle.frame == "tracker"
    assert_allclose(circle.points, cal.to_tracker(base.points), atol=1e-9)
    assert_allclose(circle.metadata["normal"], [0.0, -1.0, 0.0], atol=1e-12)
    # As far from the reachable set as the nominal circle from the nominal model's (a rigid move).
    assert_allclose(ReachableSurface.from_model(cal).distance(circle.points),
                    ReachableSurface.from_model(ConstantCurvature()).distance(base.points), atol=1e-3)
