"""The least-angle secondary objective: a desired tip direction at a position, on the one search
of the least pull (closed forms, directions the model takes, random feasible alternatives)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.control import make_controller
from tendonlab.errors import SpecError
from tendonlab.kinematics import PiecewiseConstantCurvature, WorkspaceError
from tendonlab.kinematics.redundancy import feasible_alternatives, least_angle, least_pull, tip_angle, tip_tangent
from tendonlab.robots import make_robot

TWO = PiecewiseConstantCurvature()


def _commands(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.0, 10.0, (n, 6))
    d[np.arange(n), rng.integers(0, 6, n)] = 0.0
    return d


def test_a_direction_the_robot_takes_at_the_position_is_met():
    d = _commands(0, 8)
    targets, directions = TWO.forward(d), tip_tangent(TWO, d)
    found = least_angle(TWO, targets, directions)
    assert found.error.max() < 1e-6  # the position, to the polish's tolerance
    assert found.angle.max() < 1e-6  # rad
    assert_allclose(found.angle, tip_angle(TWO, found.solution, directions), atol=1e-12)
    assert found.solution.min() >= 0.0 and found.solution.max() <= 10.0
    # The least pull of the same targets does not care about the direction.
    assert tip_angle(TWO, least_pull(TWO, targets).solution, directions).mean() > 0.1


def test_closed_forms_straight_up():
    # 100 mm straight up: any compression of 10 mm, no bend: the tangent is z.
    found = least_angle(TWO, [[0.0, 0.0, 100.0]], [0.0, 0.0, 5.0])  # normalised
    assert found.angle[0] < 1e-6 and found.error[0] < 1e-6
    assert_allclose(TWO.segment_parameters(found.solution)[0], 0.0, atol=1e-6)
    # The straight tip at rest length is reached by no pull only: its direction is z, whatever is asked.
    found = least_angle(TWO, [[0.0, 0.0, 110.0]], [[1.0, 0.0, 0.0]])
    assert_allclose(found.solution, 0.0, atol=1e-6)
    assert found.angle[0] == pytest.approx(np.pi / 2, abs=1e-6)


def test_the_angle_is_no_worse_than_random_commands_that_reach_the_position():
    d = _commands(1, 6)
    targets = TWO.forward(d)
    # Directions tilted 0.4 rad off the model's: mostly out of reach at that position.
    rng = np.random.default_rng(2)
    tilt = tip_tangent(TWO, d) + 0.4 * rng.normal(size=(6, 3))
    directions = tilt / np.linalg.norm(tilt, axis=1, keepdims=True)
    found = least_angle(TWO, targets, directions)
    assert found.error.max() < 1e-6
    alternatives, ok = feasible_alternatives(TWO, targets, 3, count=12)
    assert ok.mean() > 0.5
    angles = tip_angle(TWO, alternatives.reshape(-1, 6), np.repeat(directions, 12, axis=0)).reshape(6, 12)
    assert (np.where(ok, angles, np.inf) >= found.angle[:, None] - 1e-9).all()


def test_the_inverse_the_controller_and_the_spec_take_a_direction():
    d = _commands(3, 2)
    targets, directions = TWO.forward(d), tip_tangent(TWO, d)
    assert tip_angle(TWO, TWO.inverse(targets, direction=directions), directions).max() < 1e-6
    robot = make_robot("sim:two-segment", seed=0)
    ctrl = make_controller("pcc?direction=0,0,1", robot=robot)
    commands = ctrl.predict([[0.0, 0.0, 104.0], [0.0, 0.0, 102.0]])
    assert_allclose(robot.model.forward(commands), [[0.0, 0.0, 104.0], [0.0, 0.0, 102.0]], atol=1e-6)
    assert tip_angle(robot.model, commands, [0.0, 0.0, 1.0]).max() < 1e-6
    with pytest.raises(SpecError, match=r"option direction='1,0' must be three numbers X,Y,Z, not all zero"):
        make_controller("pcc?direction=1,0", robot=robot)


def test_bad_directions_and_unreachable_targets_are_refused():
    with pytest.raises(ValueError, match=r"directions row 1: \[0.0, 0.0, 0.0\] is not a direction"):
        least_angle(TWO, [[0.0, 0.0, 100.0]] * 2, [[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"expected one \(3,\) or \(1, 3\)"):
        least_angle(TWO, [[0.0, 0.0, 100.0]], [[0.0, 0.0, 1.0]] * 2)
    with pytest.raises(WorkspaceError, match=r"target row 0 \[0.0, 0.0, 130.0\] is 20.000 mm"):
        least_angle(TWO, [[0.0, 0.0, 130.0]], [0.0, 0.0, 1.0])
    far = least_angle(TWO, [[0.0, 0.0, 130.0]], [0.0, 0.0, 1.0], on_miss="project")
    assert_allclose(TWO.forward(far.solution), [[0.0, 0.0, 110.0]], atol=1e-6)
