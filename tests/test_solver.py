"""The Gauss-Newton solver against closed forms: one-step least squares, exact recovery of model
points, multi-start, convergence flags and counts, projection, restarts and batch = loop."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.canonical import canonical_step_rule, to_canonical
from tendonlab.kinematics.reachability import reach_floor
from tendonlab.kinematics.solver import backtrack, box_step, forward_differences, solve

MODEL = ConstantCurvature()


def linear_problem(seed: int = 0, n: int = 6):
    """``n`` problems ``min |A x - b_i|`` with one 5x3 ``A``: residual, Jacobian, targets."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(5, 3))
    B = rng.normal(size=(n, 5))
    return (lambda x, rows: x @ A.T - B[rows]), (lambda x, rows: np.broadcast_to(A, (len(x), 5, 3))), A, B


def tip_problem(targets):
    """Canonical commands whose model tip is ``targets`` (N, 3) mm."""
    return lambda d, rows: MODEL.forward(d) - targets[rows]


def test_linear_least_squares_in_one_step():
    residual, jacobian, A, B = linear_problem()
    res = solve(residual, np.zeros((len(B), 1, 3)), jacobian=jacobian, damping=0.0, min_decrease=1e-12)
    expected = np.linalg.lstsq(A, B.T, rcond=None)[0].T
    assert_allclose(res.solution, expected, atol=1e-12)
    assert_allclose(res.residual, expected @ A.T - B, atol=1e-12)
    assert_allclose(res.error, np.linalg.norm(expected @ A.T - B, axis=1), atol=1e-12)
    assert_array_equal(res.iterations, 1)  # the second step cannot improve by 1e-12
    assert_array_equal(res.start, 0)
    assert not res.converged.any()  # inconsistent: a residual is left


def test_finite_differences_solve_a_linear_problem_like_the_jacobian():
    residual, jacobian, _, B = linear_problem(1)
    exact = solve(residual, np.zeros((len(B), 1, 3)), jacobian=jacobian, damping=0.0)
    fd = solve(residual, np.zeros((len(B), 1, 3)), damping=0.0, fd_step=1e-3)
    assert_allclose(fd.solution, exact.solution, atol=1e-8)
    x = np.zeros((len(B), 3))
    J = forward_differences(residual, x, np.arange(len(B)), residual(x, np.arange(len(B))), h=1e-3)
    assert_allclose(J, jacobian(x, None), atol=1e-9)


def test_point_on_the_model_surface_is_recovered_exactly():
    rng = np.random.default_rng(2)
    d = to_canonical(rng.uniform(0.5, 9.5, (20, 3)))
    p = MODEL.forward(d)
    start = to_canonical(np.clip(d + rng.normal(0, 0.5, d.shape), 0, 10))
    res = solve(
        tip_problem(p), start[:, None, :], jacobian=lambda x, rows: MODEL.jacobian(x), project=to_canonical,
        step=canonical_step_rule(MODEL.rails, damping=1e-9), tolerance=1e-10, tries=6,
    )
    assert res.converged.all() and (res.error <= 1e-10).all()
    assert_allclose(res.solution, d, atol=1e-8)
    assert (res.iterations >= 1).all() and (res.iterations < 20).all()
    # The model's own projection lands on reachable points exactly too.
    assert_allclose(MODEL.inverse(p, on_miss="project"), d, atol=1e-8)


def test_multi_start_keeps_the_better_start():
    # Two local minima, x = +1 (error 0.05) and x = -1 (error 0.15).
    def residual(x, rows):
        return np.column_stack([x[:, 0] ** 2 - 1.0, 0.1 * (x[:, 0] - 0.5)])

    for starts, winner in (([-2.0, 2.0], 1), ([2.0, -2.0], 0)):
        res = solve(residual, np.array(starts)[None, :, None], damping=0.0, fd_step=1e-7, max_iterations=100)
        assert res.start[0] == winner
        assert res.solution[0, 0] > 0.9
        assert res.error[0] < 0.06


def test_converged_mask_and_iteration_counts():
    # Per problem: x - a = 0 and x - b = 0; consistent only when a == b.
    ab = np.array([[1.0, 1.0], [1.0, 3.0], [-2.0, -2.0]])

    def residual(x, rows):
        return x - ab[rows]

    def jacobian(x, rows):
        return np.ones((len(x), 2, 1))

    res = solve(residual, np.zeros((3, 1, 1)), jacobian=jacobian, damping=0.0, tolerance=1e-12)
    assert_array_equal(res.converged, [True, False, True])
    assert_array_equal(res.iterations, [1, 1, 1])
    assert_allclose(res.solution[:, 0], ab.mean(axis=1))
    assert_allclose(res.error, [0.0, np.sqrt(2.0), 0.0], atol=1e-15)
    none = solve(residual, np.zeros((3, 1, 1)), jacobian=jacobian, max_iterations=0)
    assert_array_equal(none.iterations, 0)
    assert_array_equal(none.solution, 0.0)
    # A start already within tolerance takes no step.
    done = solve(residual, np.ones((1, 1, 1)), jacobian=jacobian, tolerance=1e-12)
    assert done.converged[0] and done.iterations[0] == 0


def test_projection_keeps_every_evaluated_point_feasible():
    # Separable: x_j + 0.1 x_j^3 = t_j; the first target of each problem is outside [0, 1].
    free = np.array([0.5, 0.25])
    target = np.column_stack([[3.0, -1.0], free + 0.1 * free**3])
    seen = []

    def residual(x, rows):
        seen.append(x.copy())
        return x + 0.1 * x**3 - target[rows]

    res = solve(residual, np.full((2, 2, 2), 0.5), project=lambda x: np.clip(x, 0.0, 1.0), step=box_step(0.0, 1.0), fd_step=1e-6, upper=1.0, max_iterations=50)
    evaluated = np.vstack(seen)
    assert (evaluated >= 0.0).all() and (evaluated <= 1.0).all()
    # The nearest feasible point: the first unknown on its bound, the second free.
    assert_allclose(res.solution[:, 0], [1.0, 0.0])
    assert_allclose(res.solution[:, 1], free, atol=1e-6)


def test_finite_differences_step_back_at_the_upper_bound():
    x = np.array([[0.0, 9.99, 10.0]])
    moved = []

    def residual(d, rows):
        moved.append(d.copy())
        return MODEL.forward(d)

    J = forward_differences(residual, x, np.zeros(1, int), MODEL.forward(x), h=0.02, project=to_canonical, upper=10.0)
    assert max(m.max() for m in moved) <= 10.0
    assert_allclose(J[0, :, 1:], MODEL.jacobian(x)[0][:, 1:], atol=0.01)


def test_restarts_run_only_where_the_first_starts_miss():
    # Minima at x = +1 (error 0.05) and x = -1 (error 0.15): start near -1, restart near +1.
    def residual(x, rows):
        return np.column_stack([x[:, 0] ** 2 - 1.0, 0.1 * (x[:, 0] - 0.5)])

    asked = []

    def restarts(problems):
        asked.append(problems)
        return np.full((len(problems), 2, 1), 2.0)

    res = solve(residual, np.full((2, 1, 1), -2.0), fd_step=1e-7, damping=0.0, restarts=restarts, restart_above=0.1, max_iterations=100)
    assert_array_equal(asked[0], [0, 1])
    assert_array_equal(res.start, [1, 1])  # the first restart (index S + 0) wins
    assert (res.solution[:, 0] > 0.9).all()
    asked.clear()
    solve(residual, np.full((2, 1, 1), 2.0), fd_step=1e-7, damping=0.0, restarts=restarts, restart_above=0.1)
    assert asked == []  # both problems already below the restart threshold


def test_batch_equals_loop():
    rng = np.random.default_rng(3)
    targets = MODEL.forward(to_canonical(rng.uniform(0, 10, (12, 3)))) + rng.normal(0, 1.0, (12, 3))
    starts = to_canonical(rng.uniform(0, 10, (12, 3, 3)).reshape(-1, 3)).reshape(12, 3, 3)
    kw = {"project": to_canonical, "step": canonical_step_rule(MODEL.rails), "fd_step": 0.02, "upper": 10.0, "tries": 6, "max_iterations": 8}
    batch = solve(tip_problem(targets), starts, **kw)
    for i in range(12):
        one = solve(tip_problem(targets[i : i + 1]), starts[i : i + 1], **kw)
        assert_allclose(one.solution[0], batch.solution[i], atol=1e-12)
        assert one.start[0] == batch.start[i] and one.iterations[0] == batch.iterations[i]


def test_backtrack_halves_until_accepted():
    x = np.zeros((3, 1))
    step = np.ones((3, 1))
    limits = np.array([1.0, 0.3, -1.0])  # full step fits, a quarter step fits, nothing fits
    out, moved = backtrack(x, step, lambda trial, idx: trial[:, 0] <= limits[idx], tries=5)
    assert_allclose(out[:, 0], [1.0, 0.25, 0.0])
    assert_array_equal(moved, [True, True, False])
    exact = np.array([[0.7], [0.7], [0.7]])
    out, _ = backtrack(x, step, lambda trial, idx: np.ones(len(trial), bool), full=exact)
    assert_array_equal(out, exact)  # the exact full point, not x + step


def test_bad_input_is_refused_with_the_value():
    residual, _, _, _ = linear_problem()
    with pytest.raises(ValueError, match=r"starts must be \(N, S, m\).*\(6, 3\)"):
        solve(residual, np.zeros((6, 3)))
    with pytest.raises(ValueError, match="tries must be an integer >= 1.*got 0"):
        solve(residual, np.zeros((6, 1, 3)), tries=0)
    with pytest.raises(ValueError, match="damping must be >= 0, got -1"):
        solve(residual, np.zeros((6, 1, 3)), damping=-1.0)


def test_reach_floor_closed_forms():
    # Straight above the tip: the straight tip is nearest, 5 mm away, with any command.
    above = [[0.0, 0.0, MODEL.length + 5.0]]
    assert_allclose(reach_floor(MODEL, above), [5.0], atol=1e-9)
    assert_allclose(reach_floor(MODEL, above, canonical=True), [5.0], atol=1e-9)
    # An equal pull compresses the backbone: reachable in the rail cube, not canonically.
    d = np.array([[2.0, 2.0, 2.0], [3.0, 4.0, 5.0]])
    floor = reach_floor(MODEL, MODEL.forward(d))
    assert_allclose(floor, 0.0, atol=1e-9)
    assert (reach_floor(MODEL, MODEL.forward(d), canonical=True) > 1.0).all()
