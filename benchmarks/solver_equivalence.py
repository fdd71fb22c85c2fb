"""The one Gauss-Newton solver against the separate searches it replaced: same results, same speed.

    python benchmarks/solver_equivalence.py [--timing-points 10000] [--repeats 5] [--save FILE] [--against FILE]

On fixed seeded inputs, compares the library (``tendonlab.kinematics.solver`` behind each caller)
with a frozen copy of the earlier algorithms (the REFERENCE section below, kept only for this
comparison):

* ``ConstantCurvature.inverse(p, on_miss="project")`` on 2000 points in and around the workspace;
* ``ReachableSurface.from_model(ConstantCurvature())``: ``project`` and ``nearest_actions``;
* ``ReachableSurface.from_forward`` of a data twin measured on ``sim:structure1`` (1 mm grid);
* ``canonical_step`` on random commands, Jacobians and errors (batched and one row at a time);
* ``reach_floor`` on Algorithm 7's model circle and on points around the workspace.

For each, the largest difference of the distances to the targets (mm; positive = the library is
farther) and of the results. Then the wall time of ``ConstantCurvature().inverse(P,
on_miss="project")`` on ``--timing-points`` random points, best of ``--repeats``, both versions
in this process. ``--save FILE`` writes the library's outputs (``.npz``); ``--against FILE``
also compares with such a file (e.g. one saved from an earlier version of the library).
Prints JSON; about half a minute on one core.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from tendonlab.control.collect import run_actions
from tendonlab.data import Dataset
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.canonical import canonical_step
from tendonlab.kinematics.grid import action_grid
from tendonlab.kinematics.reachability import ReachableSurface, reach_floor
from tendonlab.robots import make_robot
from tendonlab.robots.twin import DataTwin
from tendonlab.trajectories import circle_from_model


# ------------------------------------------------------------------------------------ inputs
def around_workspace(model: ConstantCurvature, n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 3)`` mm: tips of commands in and beyond the rail cube, 1.5 mm of scatter, and a tenth
    of them near the straight tip (where the faces of the canonical surface meet)."""
    k = n // 10
    d = rng.uniform(-3.0, 13.0, (n - k, 3))
    around = model.forward(d, extrapolate=True) + rng.normal(0.0, 1.5, (n - k, 3))  # beyond the rails on purpose
    straight = np.column_stack([rng.normal(0.0, 1.0, (k, 2)), model.length + rng.normal(0.0, 2.0, k)])
    return np.vstack([around, straight])


def sim_twin() -> DataTwin:
    """A data twin of ``sim:structure1`` (seed 0) measured on the 1 mm canonical grid."""
    robot = make_robot("sim:structure1", seed=0)
    actions = action_grid(3, 1.0, 10.0)
    tips = run_actions(robot, actions)
    return DataTwin(Dataset(actions, tips, {"frame": robot.frame, "source": "sim:structure1 1 mm grid"}))


def inputs(seed: int = 0) -> dict:
    """The fixed inputs of every comparison."""
    rng = np.random.default_rng(seed)
    model = ConstantCurvature()
    cc = around_workspace(model, 2000, rng)
    n = 2000
    d = rng.uniform(0.0, 10.0, (n, 3))
    d[: n // 4, 1] = 10.0  # a quarter on a rail edge: steps outwards are shortened or refused
    d -= d.min(axis=1, keepdims=True)
    twin = sim_twin()
    tips = twin.dataset.tips
    twin_points = tips[rng.choice(len(tips), 300, replace=False)] + rng.normal(0.0, 1.0, (300, 3))
    return {
        "cc_points": cc,
        "surface_points": cc[::2],
        "step_d": d,
        "step_J": rng.normal(0.0, 1.0, (n, 3, 3)),
        "step_error": rng.normal(0.0, 2.0, (n, 3)),
        "twin": twin,
        "twin_points": twin_points,
        "floor_points": np.vstack([circle_from_model().points, cc[:200]]),
    }


def library(inp: dict) -> dict:
    """Outputs of the library on the inputs."""
    model = ConstantCurvature()
    surf = ReachableSurface.from_model(model)
    twin_surf = inp["twin"].reachable_surface()
    d, J, e = inp["step_d"], inp["step_J"], inp["step_error"]
    return {
        "cc_inverse": model.inverse(inp["cc_points"], on_miss="project"),
        "model_project": surf.project(inp["surface_points"]),
        "model_actions": surf.nearest_actions(inp["surface_points"]),
        "twin_project": twin_surf.project(inp["twin_points"]),
        "twin_actions": twin_surf.nearest_actions(inp["twin_points"]),
        "step_batch": canonical_step(d, J, e, model.rails),
        "step_batch_damped": canonical_step(d, J, e, model.rails, damping=1e-9, gain=0.7),
        "step_one": np.vstack([canonical_step(d[i : i + 1], J[i : i + 1], e[i : i + 1], model.rails) for i in range(300)]),
        "floor": reach_floor(model, inp["floor_points"]),
        "floor_canonical": reach_floor(model, inp["floor_points"], canonical=True),
    }


# --------------------------------------------------------------------------------- REFERENCE
# Frozen copies of the earlier algorithms, for this comparison only: the library has one solver.
# The earlier models evaluated their formulas beyond the rails without a word; the models now refuse
# that (RailError) unless asked with extrapolate=True, so the frozen code asks wherever it evaluated
# a model (the library's solver does the same where it may step past a rail).
from tendonlab.rails import ROUNDOFF_MM as _RAIL_ROUNDOFF_MM


def ref_canonical_step(d, J, error, rails, *, damping=1e-3, gain=1.0):
    d = np.atleast_2d(np.asarray(d, dtype=float))
    J = np.asarray(J, dtype=float).reshape(len(d), 3, d.shape[1])
    error = np.atleast_2d(error)
    N, n = d.shape
    if N == 1:
        return _ref_canonical_step_one(d[0], J[0], error[0], rails, damping, gain)[None, :]
    keep = np.ones((N, n))
    keep[np.arange(N), np.argmin(d, axis=1)] = 0.0
    A = J * keep[:, None, :]
    AtA = np.matmul(A.transpose(0, 2, 1), A)
    lam = damping * np.trace(AtA, axis1=1, axis2=2) / (n - 1) + 1e-12
    AtA = AtA + lam[:, None, None] * np.eye(n)
    step = np.linalg.solve(AtA, np.matmul(A.transpose(0, 2, 1), error[:, :, None]))[..., 0] * gain * keep
    alpha = np.ones(N)
    out = d.copy()
    todo = np.ones(N, dtype=bool)
    for _ in range(30):
        new = d[todo] + alpha[todo, None] * step[todo]
        new = new - new.min(axis=1, keepdims=True)
        ok = new.max(axis=1) <= rails.max_displacement
        rows = np.flatnonzero(todo)
        out[rows[ok]] = new[ok]
        todo[rows[ok]] = False
        if not todo.any():
            break
        alpha[todo] *= 0.5
    return out


def _ref_canonical_step_one(d, J, error, rails, damping, gain):
    low = int(np.argmin(d))
    A = J.copy()
    A[:, low] = 0.0
    AtA = A.T @ A
    n = len(d)
    AtA[np.diag_indices(n)] += damping * np.trace(AtA) / (n - 1) + 1e-12
    step = np.linalg.solve(AtA, A.T @ error) * gain
    step[low] = 0.0
    alpha = 1.0
    for _ in range(30):
        new = d + alpha * step
        new = new - new.min()
        if new.max() <= rails.max_displacement:
            return new
        alpha *= 0.5
    return d.copy()


def ref_cc_inverse_project(m: ConstantCurvature, pts: np.ndarray) -> np.ndarray:
    rho = np.hypot(pts[:, 0], pts[:, 1])
    u = np.arctan2(rho, pts[:, 2])
    phi = np.arctan2(pts[:, 1], pts[:, 0])
    bnorm = u * m.n_cables * m.cable_radius
    b = bnorm[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    d = m._bend_to_canonical(b)
    miss = np.linalg.norm(m.forward(d, extrapolate=True) - pts, axis=1)
    over = d.max(axis=1) > m.max_displacement + _RAIL_ROUNDOFF_MM
    bad = (miss > 1e-3) | over
    d = np.where(over[:, None], d, np.minimum(d, m.max_displacement))
    if bad.any():
        d[bad] = _ref_cc_project(m, pts[bad], b[bad])
    return d


def _ref_cc_project(m, pts, b, iterations=50):
    N = len(pts)
    starts = np.concatenate([b, np.zeros_like(b)])
    targets = np.concatenate([pts, pts])
    bend = _ref_clamp_bend(m, starts)
    dist = np.linalg.norm(m.forward(m._bend_to_canonical(bend), extrapolate=True) - targets, axis=1)
    for _ in range(iterations):
        step = _ref_gauss_newton_step(m, bend, targets)
        moved = np.zeros(len(bend), dtype=bool)
        for _halving in range(12):
            trial = _ref_clamp_bend(m, bend - step)
            trial_dist = np.linalg.norm(m.forward(m._bend_to_canonical(trial), extrapolate=True) - targets, axis=1)
            better = (trial_dist < dist - 1e-13) & ~moved
            bend[better], dist[better] = trial[better], trial_dist[better]
            moved |= better
            step = np.where(moved[:, None], 0.0, 0.5 * step)
            if moved.all():
                break
        if not moved.any():
            break
    best = np.where((dist[:N] <= dist[N:])[:, None], bend[:N], bend[N:])
    return np.minimum(m._bend_to_canonical(best), m.max_displacement)


def _ref_gauss_newton_step(m, b, pts):
    n = m.n_cables
    d = m._bend_to_canonical(b)
    r = m.forward(d, extrapolate=True) - pts
    v = (2.0 / n) * (b @ m._cable_dirs.T)
    lowest = v.argmin(axis=1)
    dd_db = (2.0 / n) * (m._cable_dirs[None, :, :] - m._cable_dirs[lowest][:, None, :])
    Jb = m.jacobian(d, extrapolate=True) @ dd_db
    JtJ = Jb.transpose(0, 2, 1) @ Jb + 1e-9 * np.eye(2)
    return np.linalg.solve(JtJ, (Jb.transpose(0, 2, 1) @ r[:, :, None]))[..., 0]


def _ref_clamp_bend(m, b):
    span = m._bend_to_canonical(b).max(axis=1)
    scale = np.where(span > m.max_displacement, m.max_displacement / np.maximum(span, 1e-300), 1.0)
    return b * scale[:, None]


def ref_project_forward(surf, pts, iterations=8, h=0.02, actions=False, model_inverse=None):
    """``ReachableSurface._project_forward`` (uses the surface's samples, forward map and Jacobian)."""
    _, idx = surf._tree.query(pts, k=surf.k)
    idx = np.atleast_2d(idx.reshape(len(pts), -1))
    d = surf.actions[idx].copy()
    if model_inverse is not None:
        d = np.concatenate([d, np.asarray(ref_cc_inverse_project(model_inverse, pts))[:, None, :]], axis=1)
    starts = d.shape[1]
    n = d.shape[2]
    d = d.reshape(-1, n)
    target = np.repeat(pts, starts, axis=0)
    limit = surf.rails.max_displacement
    for _ in range(iterations):
        tip = surf.forward(d)
        if surf.jacobian is not None:
            new = ref_canonical_step(d, np.asarray(surf.jacobian(d)), target - tip, surf.rails, damping=1e-9)
            d = _ref_backtrack(surf, d, new, tip, target)
            continue
        J = np.empty((len(d), 3, n))
        for j in range(n):
            e = np.zeros(n)
            e[j] = h
            sign = np.where(d[:, j] + h <= limit, 1.0, -1.0)
            moved = d + sign[:, None] * e
            moved = moved - moved.min(axis=1, keepdims=True)
            J[:, :, j] = (surf.forward(moved) - tip) / (sign[:, None] * h)
        d = _ref_backtrack(surf, d, ref_canonical_step(d, J, target - tip, surf.rails), tip, target)
    reached = surf.forward(d).reshape(len(pts), starts, 3)
    best = np.argmin(np.linalg.norm(reached - pts[:, None, :], axis=2), axis=1)
    if actions:
        return d.reshape(len(pts), starts, n)[np.arange(len(pts)), best]
    return reached[np.arange(len(pts)), best]


def _ref_backtrack(surf, d, new, tip, target, tries=6):
    old = np.linalg.norm(tip - target, axis=1)
    out = d.copy()
    todo = np.ones(len(d), dtype=bool)
    for _ in range(tries):
        cand = new[todo]
        cand = cand - cand.min(axis=1, keepdims=True)
        better = np.linalg.norm(surf.forward(cand) - target[todo], axis=1) < old[todo]
        rows = np.flatnonzero(todo)
        out[rows[better]] = cand[better]
        todo[rows[better]] = False
        if not todo.any():
            break
        new = new.copy()
        new[todo] = 0.5 * (new[todo] + d[todo])
    return out


def ref_reach_floor(model, pts, *, canonical=False):
    from scipy.optimize import least_squares

    limit = model.rails.max_displacement
    start = ref_cc_inverse_project(model, pts)
    out = np.empty(len(pts))
    for i, (p, d0) in enumerate(zip(pts, start)):
        if canonical:
            out[i] = np.linalg.norm(model.forward(d0, extrapolate=True) - p)
            continue
        best = np.inf
        for shift in (0.0, 0.3, 1.0):
            x0 = np.clip(d0 + shift, 0.0, limit)
            r = least_squares(lambda x: model.forward(x) - p, x0, bounds=(0.0, limit), xtol=1e-12, ftol=1e-12)  # noqa: B023 (called at once)
            best = min(best, float(np.linalg.norm(r.fun)))
        out[i] = best
    return out


def reference(inp: dict) -> dict:
    """Outputs of the frozen earlier algorithms on the inputs."""
    model = ConstantCurvature()
    surf = ReachableSurface.from_model(model)
    twin_surf = inp["twin"].reachable_surface()
    d, J, e = inp["step_d"], inp["step_J"], inp["step_error"]
    sp, tp = inp["surface_points"], inp["twin_points"]
    return {
        "cc_inverse": ref_cc_inverse_project(model, inp["cc_points"]),
        "model_project": ref_project_forward(surf, sp, model_inverse=model),
        "model_actions": ref_project_forward(surf, sp, actions=True, model_inverse=model),
        "twin_project": ref_project_forward(twin_surf, tp),
        "twin_actions": ref_project_forward(twin_surf, tp, actions=True),
        "step_batch": ref_canonical_step(d, J, e, model.rails),
        "step_batch_damped": ref_canonical_step(d, J, e, model.rails, damping=1e-9, gain=0.7),
        "step_one": np.vstack([ref_canonical_step(d[i : i + 1], J[i : i + 1], e[i : i + 1], model.rails) for i in range(300)]),
        "floor": ref_reach_floor(model, inp["floor_points"]),
        "floor_canonical": ref_reach_floor(model, inp["floor_points"], canonical=True),
    }


# -------------------------------------------------------------------------------- comparison
def distances(inp: dict, out: dict) -> dict:
    """``(N,)`` mm distance to the target of each output that has one."""
    model = ConstantCurvature()
    twin = inp["twin"]
    sp, tp = inp["surface_points"], inp["twin_points"]
    return {
        "cc_inverse": np.linalg.norm(model.forward(out["cc_inverse"]) - inp["cc_points"], axis=1),
        "model_project": np.linalg.norm(out["model_project"] - sp, axis=1),
        "model_actions": np.linalg.norm(model.forward(out["model_actions"]) - sp, axis=1),
        "twin_project": np.linalg.norm(out["twin_project"] - tp, axis=1),
        "twin_actions": np.linalg.norm(twin.forward(out["twin_actions"]) - tp, axis=1),
        "floor": out["floor"],
        "floor_canonical": out["floor_canonical"],
    }


def compare(inp: dict, new: dict, old: dict) -> dict:
    """Per output: the largest |difference| of values, and of distances (largest increase too)."""
    dn, do = distances(inp, new), distances(inp, old)
    report = {}
    for key, value in new.items():
        row = {"max_abs_diff": float(np.abs(np.asarray(value) - np.asarray(old[key])).max())}
        if key in dn:
            diff = dn[key] - do[key]
            row["distance_max_abs_diff_mm"] = float(np.abs(diff).max())
            row["distance_max_increase_mm"] = float(diff.max())
            row["distance_mean_mm"] = float(dn[key].mean())
        report[key] = row
    return report


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timing-points", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--save", help="write the library's outputs to this .npz")
    parser.add_argument("--against", help="also compare with outputs saved by --save")
    args = parser.parse_args()
    inp = inputs()
    new = library(inp)
    report = {"machine": platform.processor() or platform.machine(), "against_reference": compare(inp, new, reference(inp))}
    if args.save:
        np.savez(args.save, **new)
    if args.against:
        saved = np.load(args.against)
        report["against_saved"] = compare(inp, new, {k: saved[k] for k in new})
    model = ConstantCurvature()
    P = around_workspace(model, args.timing_points, np.random.default_rng(1))
    t_new = best_of(lambda: model.inverse(P, on_miss="project"), args.repeats)
    t_old = best_of(lambda: ref_cc_inverse_project(model, P), args.repeats)
    same = float(np.abs(model.inverse(P, on_miss="project") - ref_cc_inverse_project(model, P)).max())
    report["cc_inverse_timing"] = {
        "points": args.timing_points,
        "library_s": round(t_new, 4),
        "reference_s": round(t_old, 4),
        "ratio": round(t_new / t_old, 3),
        "max_abs_diff_mm": same,
    }
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
