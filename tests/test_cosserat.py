"""Cosserat rod: closed forms (constant curvature, Euler-Bernoulli), Jacobian, batch, interface."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.base import BackboneModel, InvertibleModel, KinematicModel
from tendonlab.kinematics.cosserat import CosseratRod, RodSegment

L = 110.0
#: Agreement with a closed form: 1e-6 of the rod's length (mm).
CLOSED = 1e-6 * L
#: Commands whose three tendons all stay taut on the default rod (EA r^2 / EI > 2).
TAUT = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [3.0, 2.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 10.0], [2.0, 7.0, 0.0], [0.0, 1.0, 9.5]])


@pytest.fixture(scope="module")
def rod():
    return CosseratRod()


def test_the_rod_offers_every_model_interface(rod):
    for proto in (KinematicModel, InvertibleModel, BackboneModel):
        assert isinstance(rod, proto)
    assert rod.rails.n_cables == 3 and rod.rails.max_displacement == 10.0
    assert CosseratRod.from_dict(rod.to_dict()) == rod


def test_no_load_gives_constant_curvature_the_cc_tip_and_arc(rod):
    """Parallel tendons, inextensible, no external load: exactly constant curvature, the same tip
    and arc as the constant-curvature model (its arc length L - mean(d), bend 2|b|/(n r))."""
    cc = ConstantCurvature()
    assert_allclose(rod.forward(TAUT), cc.forward(TAUT), atol=CLOSED, rtol=0)
    assert_allclose(rod.backbone(TAUT, points=12), cc.backbone(TAUT, points=12), atol=CLOSED, rtol=0)
    assert (rod.tensions(TAUT)[1:] > 0).all()


def test_tensions_are_the_closed_form_of_the_linear_rod(rod):
    """tau = C^-1 d with C_ij = L (1/EA + r_i.r_j/EI): the rod is exactly linear without loads."""
    seg = rod.segments[0]
    r = seg.offsets()
    C = L * (1.0 / seg.axial_stiffness + (r @ r.T) / seg.bending_stiffness)
    assert_allclose(rod.tensions(TAUT), np.linalg.solve(C, TAUT.T).T, rtol=1e-9, atol=1e-9)


def test_a_single_taut_tendon_bends_with_its_closed_form_curvature():
    """Soft in compression, pulling one cable slackens the other two: one tendon at r acts alone,
    tau = d / (L (1/EA + r^2/EI)), curvature tau r / EI, arc length L (1 - tau/EA)."""
    seg = RodSegment(axial_stiffness=500.0)
    rod = CosseratRod(segments=(seg,))
    d = np.array([4.0, 0.0, 0.0])
    tau = 4.0 / (L * (1 / 500.0 + 25.0 / seg.bending_stiffness))
    assert_allclose(rod.tensions(d), [tau, 0.0, 0.0], atol=1e-9)
    kappa = tau * 5.0 / seg.bending_stiffness  # per unit reference length
    s = L * (1 - tau / 500.0)
    theta = kappa * L
    # Cable 1 sits at +y: the arc bends in the y-z plane towards +y.
    expected = [0.0, s / theta * (1 - math.cos(theta)), s / theta * math.sin(theta)]
    assert_allclose(rod.forward(d), expected, atol=CLOSED)


def test_cantilever_under_a_small_tip_load_is_euler_bernoulli():
    """Slack tendons, stiff in shear: tip deflection F L^3 / (3 EI), slope F L^2 / (2 EI)."""
    seg = RodSegment(shear_stiffness=1e12)
    F = 1e-3  # N: a deflection of ~1.5e-2 mm, far in the linear range
    rod = CosseratRod(segments=(seg,), slack=5.0, tip_force=(F, 0.0, 0.0))
    tip = rod.forward([0.0, 0.0, 0.0])
    EI = seg.bending_stiffness
    assert_allclose(tip[0], F * L**3 / (3 * EI), atol=CLOSED * 1e-2, rtol=0)
    assert_allclose(tip[2], L, atol=CLOSED)
    slope = rod.pose([0.0, 0.0, 0.0])[0, 2]
    assert_allclose(slope, F * L**2 / (2 * EI), rtol=1e-5)


def test_self_weight_sags_as_the_uniform_load_closed_form():
    """Uniform load w on a cantilever: tip deflection w L^4 / (8 EI) (shear-stiff, tendons slack)."""
    seg = RodSegment(shear_stiffness=1e12, weight=1e-5)
    rod = CosseratRod(segments=(seg,), slack=5.0, gravity=(0.0, -1.0, 0.0))
    tip = rod.forward([0.0, 0.0, 0.0])
    assert_allclose(tip[1], -1e-5 * L**4 / (8 * seg.bending_stiffness), atol=CLOSED * 1e-2, rtol=0)


@pytest.fixture(scope="module")
def loaded():
    return CosseratRod(segments=(RodSegment(weight=7e-4),), gravity=(0.0, -1.0, 0.0), tip_force=(0.0, -0.02, 0.0), steps=12)


def test_jacobian_matches_central_differences(loaded):
    d = np.array([[1.0, 4.0, 0.0], [0.0, 2.5, 7.0]])
    J = loaded.jacobian(d)
    # h = 1e-3 mm: the solver's round-off divided by h stays far below the check (an h of 1e-5
    # amplified it to 5.7e-6 on one CPU); the truncation error is O(h**2). Measured: 1.9e-8 at
    # 1e-3, 1.3e-8 at 1e-4, 5.7e-6 at 1e-5 (AMD EPYC).
    h = 1e-3
    fd = np.stack([(loaded.forward(d + h * e, extrapolate=True) - loaded.forward(d - h * e, extrapolate=True)) / (2 * h)
                   for e in np.eye(3)], axis=2)
    assert_allclose(J, fd, atol=1e-6)


def test_batch_equals_loop_and_single_rows_keep_their_shape(loaded):
    d = np.array([[1.0, 4.0, 0.0], [0.0, 2.5, 7.0], [6.0, 0.0, 0.5]])
    batch = loaded.forward(d)
    assert_allclose(batch, np.stack([loaded.forward(row) for row in d]), atol=1e-9)
    assert loaded.forward(d[0]).shape == (3,) and loaded.jacobian(d[0]).shape == (3, 3)


def test_disk_routing_approaches_full_routing_with_many_disks():
    """Chords between many disks approach a tendon held along the backbone."""
    seg = RodSegment(disks=16)
    fully = CosseratRod(segments=(seg,), steps=16)
    disks = CosseratRod(segments=(seg,), routing="disks", steps=16)
    d = np.array([[6.0, 0.0, 0.0], [3.0, 5.0, 0.0]])
    gap = np.linalg.norm(disks.forward(d) - fully.forward(d), axis=1)
    assert (gap < 0.2).all() and (gap > 0).all()


def test_bad_parameters_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="bending_stiffness"):
        RodSegment(bending_stiffness=-1.0)
    with pytest.raises(ValueError, match="gravity"):
        CosseratRod(gravity=(0.0, 0.0, 2.0))
    with pytest.raises(ValueError, match="routing"):
        CosseratRod(routing="sometimes")


# ----------------------------------------------------------------------------- two segments
def _arc(u, vz, length):
    """Closed-form arc of constant curvature vector ``u`` (in the xy plane, 1/mm of reference
    length) and stretch ``vz``: (rotation, position) at reference length ``length``."""
    k = np.linalg.norm(u)
    if k == 0:
        return np.eye(3), np.array([0.0, 0.0, vz * length])
    a = u / k
    th = k * length
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    R = np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K
    p = vz * (math.sin(th) / k * np.array([0.0, 0.0, 1.0]) + (1 - math.cos(th)) / k * np.cross(a, [0.0, 0.0, 1.0]))
    return R, p


def test_two_segments_bend_as_two_closed_form_arcs():
    """Without load each segment bends with constant curvature: segment 1 under all six tendons
    (the distal ones pass through it), segment 2 under its own; tensions tau = C^-1 d."""
    s1 = RodSegment(length=60.0)
    s2 = RodSegment(length=50.0, bending_stiffness=1.5e4, axial_stiffness=2.0e3, tendon_radius=4.0, angle_offset=math.pi / 3)
    rod = CosseratRod(segments=(s1, s2), tendons_push=True)
    assert rod.n_cables == 6 and rod.rails.n_cables == 6
    d = np.array([2.0, 0.0, 0.5, 0.0, 3.0, 1.0])
    tau = rod.tensions(d)
    r = np.concatenate([s1.offsets(), s2.offsets()])
    r3 = np.c_[r, np.zeros(6)]
    ends = np.array([0, 0, 0, 1, 1, 1])
    C = np.zeros((6, 6))
    for k, s in enumerate((s1, s2)):
        both = (ends[:, None] >= k) & (ends[None, :] >= k)
        C += both * s.length * (1 / s.axial_stiffness + r @ r.T / s.bending_stiffness)
    assert_allclose(tau, np.linalg.solve(C, d), rtol=1e-8, atol=1e-9)
    R, p = np.eye(3), np.zeros(3)
    for k, s in enumerate((s1, s2)):
        act = ends >= k
        u = -(tau[act] @ np.cross(r3[act], [0.0, 0.0, 1.0])) / s.bending_stiffness
        vz = 1 - tau[act].sum() / s.axial_stiffness
        Rk, pk = _arc(u, vz, s.length)
        p, R = p + R @ pk, R @ Rk
    assert_allclose(rod.forward(d), p, atol=CLOSED)
    assert_allclose(rod.pose(d)[:3, :3], R, atol=1e-6)


def test_two_segment_jacobian_matches_central_differences_under_load():
    s1, s2 = RodSegment(length=60.0, weight=5e-4), RodSegment(length=50.0, weight=5e-4, angle_offset=math.pi / 3)
    rod = CosseratRod(segments=(s1, s2), gravity=(0.0, -1.0, 0.0), steps=8)
    d = np.array([[2.0, 0.0, 0.5, 0.0, 3.0, 1.0]])
    J = rod.jacobian(d)
    h = 1e-5
    fd = np.stack([(rod.forward(d + h * e, extrapolate=True) - rod.forward(d - h * e, extrapolate=True)) / (2 * h)
                   for e in np.eye(6)], axis=2)
    assert_allclose(J, fd, atol=1e-6)
    # Disk routing of the same robot: a different model, the same interface and a close tip.
    disks = CosseratRod(segments=(replace(s1, disks=6), replace(s2, disks=5)), routing="disks", gravity=(0.0, -1.0, 0.0), steps=12)
    assert np.linalg.norm(disks.forward(d) - rod.forward(d)) < 0.5


def test_a_heavily_loaded_rod_is_solved_by_continuation():
    """A hanging rod under far more load than its stiffness (load number ~20) needs continuation
    in the loads; every row converges, and the solution does not depend on the batch around it."""
    rod = CosseratRod(segments=(RodSegment(weight=0.3),), gravity=(0.0, 0.6, 0.8), tip_force=(0.3, -0.2, 5.0), steps=8)
    assert rod.load_number() > 10
    d = np.array([[0.0, 1.2, 0.1], [3.0, 0.0, 0.0], [0.0, 6.0, 2.0], [9.0, 0.0, 9.0]])
    sol = rod.solve(d)
    assert sol.converged.all() and np.abs(sol.residual).max() < 1e-9
    alone = CosseratRod(segments=rod.segments, gravity=rod.gravity, tip_force=rod.tip_force, steps=8)
    assert_allclose(alone.forward(d[2]), sol.tip[2], atol=1e-8)


def test_warm_starts_along_a_path_give_the_cold_solution_in_fewer_newton_steps():
    """Along a path each command starts from the last one solved (within WARM_RADIUS): the same
    tips as from the closed-form start, in fewer Newton steps."""
    loaded = dict(segments=(RodSegment(weight=2e-3),), gravity=(1.0, 0.0, 0.0), tip_force=(0.0, 0.05, 0.0), steps=8)
    path = np.column_stack([np.linspace(2.0, 6.0, 9), np.zeros(9), np.linspace(0.0, 1.0, 9)])
    warm = CosseratRod(**loaded)
    steps_warm, tips_warm = [], []
    for d in path:
        sol = warm.solve(d[None])
        steps_warm.append(int(sol.iterations[0]))
        tips_warm.append(sol.tip[0])
    steps_cold, tips_cold = [], []
    for d in path:
        fresh = CosseratRod(**loaded)  # nothing remembered: the closed-form start
        sol = fresh.solve(d[None])
        steps_cold.append(int(sol.iterations[0]))
        tips_cold.append(sol.tip[0])
    assert_allclose(tips_warm, tips_cold, atol=1e-8)
    assert sum(steps_warm[1:]) < sum(steps_cold[1:]), (steps_warm, steps_cold)


def test_the_nominal_rod_is_a_robot_and_a_controller():
    from tendonlab.control import make_controller
    from tendonlab.robots import make_robot

    robot = make_robot("cosserat")
    assert isinstance(robot.model, CosseratRod) and robot.frame == "base"
    ctrl = make_controller("cosserat", robot=robot)
    target = robot.model.forward([[4.0, 0.0, 1.5], [0.0, 7.0, 2.0]])
    d = ctrl.predict(target)
    assert_allclose(robot.model.forward(d), target, atol=1e-4)
    assert (d.min(axis=1) == 0).all()  # canonical: the smallest pull at zero
