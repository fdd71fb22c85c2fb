"""ConstantCurvature against closed forms, round trips, finite differences and properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_allclose

from tendonlab.kinematics import ConstantCurvature, WorkspaceError

ATOL_MM = 1e-9
RTOL_J = 1e-6

model = ConstantCurvature()


def textbook_forward(d, L=110.0, r=5.0):
    """Eq. 4.2-4.5 as printed (cable lengths, arctan2, kappa): valid away from the straight pose."""
    l1, l2, l3 = (L - d).T
    phi = np.arctan2(np.sqrt(3) * (l2 + l3 - 2 * l1), 3 * (l2 - l3))
    q = np.sqrt(l1**2 + l2**2 + l3**2 - l1 * l2 - l1 * l3 - l2 * l3)
    kappa = 2 * q / (r * (l1 + l2 + l3))
    theta = 2 * q / (3 * r)
    return np.stack(
        [np.cos(phi) * (1 - np.cos(theta)) / kappa, np.sin(phi) * (1 - np.cos(theta)) / kappa, np.sin(theta) / kappa], axis=1
    )


def test_equal_cables_give_a_straight_backbone():
    for pull in (0.0, 3.0, 10.0):
        tip = model.forward(np.full(3, pull))
        assert_allclose(tip, [0.0, 0.0, 110.0 - pull], atol=ATOL_MM)
        arc = model.arc_parameters(np.full((1, 3), pull))
        assert_allclose(arc.theta, 0.0, atol=1e-15)
        assert_allclose(arc.kappa, 0.0, atol=1e-15)
        assert not np.isnan(model.jacobian(np.full(3, pull))).any()


def test_straight_pose_has_no_nan_and_no_floor():
    tiny = np.array([[1e-12, 0, 0], [1e-9, 0, 0], [1e-7, 2e-7, 0], [1e-5, 0, 3e-5]])
    tips = model.forward(tiny)
    assert np.isfinite(tips).all()
    # Small pulls bend linearly: the tip moves by the straight-pose Jacobian times the pull.
    J0 = model.jacobian(np.zeros(3))
    assert_allclose(tips - [0, 0, 110.0], (J0 @ tiny.T).T, atol=1e-12, rtol=1e-4)


def test_single_cable_bends_towards_it_with_closed_form_arc():
    # Pulling cable 1 (at 90 degrees) by d: |b| = d, theta = 2d/(3r), phi = pi/2, s = L - d/3.
    d = 6.0
    arc = model.arc_parameters([[d, 0, 0]])
    theta, s = 2 * d / 15.0, 110.0 - d / 3
    assert_allclose(arc.phi, np.pi / 2)
    assert_allclose(arc.theta, theta)
    assert_allclose(arc.length, s)
    assert_allclose(arc.kappa, theta / s)
    radius = s / theta  # a planar bend has radius s/theta
    assert_allclose(model.forward([d, 0, 0]), [0.0, radius * (1 - np.cos(theta)), radius * np.sin(theta)], atol=1e-12)


def test_cable_angles_follow_eq_4_3():
    # Pulling cable i alone bends towards psi_i: 90, 210, 330 degrees.
    for i, deg in enumerate((90.0, -150.0, -30.0)):  # atan2 range
        d = np.zeros((1, 3))
        d[0, i] = 4.0
        assert_allclose(np.rad2deg(model.arc_parameters(d).phi), deg, atol=1e-9)


def test_matches_textbook_form_away_from_straight():
    d = np.random.default_rng(0).uniform(0.5, 10, (200, 3))
    d[:, 0] = 0.0
    assert_allclose(model.forward(d), textbook_forward(d), atol=1e-9)


def test_symmetry_rotating_cables_rotates_the_tip():
    d = np.array([[2.0, 5.0, 0.0]])
    rolled = np.roll(d, 1, axis=1)  # cable i's pull moves to cable i+1: a turn of +120 degrees
    c, s = np.cos(2 * np.pi / 3), np.sin(2 * np.pi / 3)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert_allclose(model.forward(rolled)[0], R @ model.forward(d)[0], atol=1e-12)


def test_batch_equals_loop_and_single_point_shape():
    d = np.random.default_rng(1).uniform(0, 10, (50, 3))
    batch = model.forward(d)
    loop = np.array([model.forward(row) for row in d])
    assert_allclose(batch, loop, atol=1e-12)
    assert model.forward(d[0]).shape == (3,)
    assert model.pose(d[0]).shape == (4, 4)
    assert model.jacobian(d[0]).shape == (3, 3)
    assert model.backbone(d[0], points=7).shape == (7, 3)
    assert_allclose(model.pose(d)[:, :3, 3], batch, atol=1e-12)
    assert_allclose(np.array([model.jacobian(row) for row in d]), model.jacobian(d), atol=1e-12)


def test_pose_is_a_rigid_transform_whose_z_axis_is_the_tip_tangent():
    d = np.random.default_rng(2).uniform(0, 10, (20, 3))
    T = model.pose(d)
    R = T[:, :3, :3]
    assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    bb = model.backbone(d, points=2001)
    tangent = bb[:, -1] - bb[:, -2]
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    assert_allclose(R[:, :, 2], tangent, atol=1e-3)


def test_backbone_runs_from_base_to_tip_with_the_arc_length():
    d = np.array([[7.0, 0.0, 2.0]])
    bb = model.backbone(d, points=5001)[0]
    assert_allclose(bb[0], 0.0, atol=1e-15)
    assert_allclose(bb[-1], model.forward(d)[0], atol=1e-12)
    length = np.linalg.norm(np.diff(bb, axis=0), axis=1).sum()
    assert_allclose(length, model.arc_parameters(d).length[0], rtol=1e-6)


def test_jacobian_matches_finite_differences_including_straight():
    rng = np.random.default_rng(3)
    d = np.vstack([np.zeros(3), [1e-6, 0, 0], rng.uniform(0, 10, (30, 3))])
    eps = 1e-6
    # Central differences step eps past the rails at 0 and 10 mm: the formula is smooth there.
    fd = np.stack(
        [(model.forward(d + eps * e, extrapolate=True) - model.forward(d - eps * e, extrapolate=True)) / (2 * eps) for e in np.eye(3)],
        axis=2,
    )
    assert_allclose(model.jacobian(d), fd, atol=1e-6, rtol=RTOL_J)


def test_inverse_round_trip_and_canonical_form():
    d = model.canonical(np.random.default_rng(4).uniform(0, 10, (500, 3)))
    back = model.inverse(model.forward(d))
    assert_allclose(back, d, atol=1e-9)
    assert_allclose(back.min(axis=1), 0.0, atol=1e-12)
    assert_allclose(model.inverse([0, 0, 110.0]), [0, 0, 0], atol=1e-12)


def test_inverse_refuses_points_outside_the_workspace():
    with pytest.raises(WorkspaceError, match="row 0 .* off the reachable surface"):
        model.inverse([0.0, 0.0, 120.0])
    far = model.forward([0.0, 0.0, 0.0]) + [0.0, 200.0, 0.0]
    with pytest.raises(WorkspaceError, match="row 1"):
        model.inverse(np.vstack([model.forward([1.0, 0, 0]), far]))
    with pytest.raises(WorkspaceError, match="not finite"):
        model.inverse([np.nan, 0, 100])


def test_inverse_refuses_bends_beyond_the_rail():
    # A bend that needs 12 mm on cable 1: reachable on a 15 mm rail, not on 10 mm.
    wide = ConstantCurvature(max_displacement=15.0)
    p = wide.forward([12.0, 0.0, 0.0])
    with pytest.raises(WorkspaceError, match="cable 1, above the rail maximum 10 mm"):
        model.inverse(p)


def test_project_gives_the_nearest_reachable_point():
    rng = np.random.default_rng(5)
    d = rng.uniform(1.0, 8.0, (40, 3))
    d[:, 0] = 0.0  # on the face where cable 1 is slack: cables 2 and 3 span its tangent plane
    surface = model.forward(d)
    J = model.jacobian(d)
    normal = np.cross(J[:, :, 1], J[:, :, 2])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    off = surface + 0.5 * normal  # half a millimetre off the surface, along its normal
    projected = model.inverse(off, on_miss="project")
    assert_allclose(model.forward(projected), surface, atol=2e-3)
    assert (projected >= 0).all() and (projected <= 10).all()


def test_n_cables_generalise():
    m5 = ConstantCurvature(n_cables=5)
    assert_allclose(m5.forward(np.full(5, 2.0)), [0, 0, 108.0], atol=1e-12)
    # Inverse returns the cosine distribution of pulls: round trip on that family.
    rng = np.random.default_rng(6)
    amplitude, phi = rng.uniform(0, 3, 20), rng.uniform(-np.pi, np.pi, 20)
    d = amplitude[:, None] * np.cos(m5.cable_angles[None, :] - phi[:, None])
    d -= d.min(axis=1, keepdims=True)
    p = m5.forward(d)
    assert_allclose(m5.inverse(p), d, atol=1e-9)
    with pytest.raises(ValueError):
        ConstantCurvature(n_cables=2)


@settings(max_examples=200, deadline=None)
@given(arrays(float, 3, elements=st.floats(0.0, 10.0, allow_nan=False)))
def test_property_forward_is_finite_on_a_sphere_of_the_arc_length(d):
    tip = model.forward(d)
    arc = model.arc_parameters(d[None])
    assert np.isfinite(tip).all()
    # The tip is never farther from the base than the arc is long, and the chord obeys the arc.
    chord = np.linalg.norm(tip)
    assert chord <= arc.length[0] + 1e-9
    assert_allclose(chord, arc.length[0] * np.sinc(arc.theta[0] / (2 * np.pi)), rtol=1e-9)


@settings(max_examples=200, deadline=None)
@given(arrays(float, 3, elements=st.floats(0.0, 10.0, allow_nan=False)))
def test_property_inverse_of_forward_is_canonical(d):
    canonical = model.canonical(d)
    back = model.inverse(model.forward(canonical))
    assert_allclose(model.forward(back), model.forward(canonical), atol=1e-8)
    assert_allclose(back, canonical, atol=1e-6)


@settings(max_examples=100, deadline=None)
@given(
    arrays(float, 3, elements=st.floats(0.0, 10.0, allow_nan=False)),
    st.floats(0.0, 5.0, allow_nan=False),
)
def test_property_equal_pull_only_shortens_the_arc(d, extra):
    a = model.arc_parameters(d[None])
    b = model.arc_parameters((d + extra)[None])
    assert_allclose(b.theta, a.theta, atol=1e-12)
    assert_allclose(b.length, a.length - extra, atol=1e-9)


def test_project_above_the_straight_tip_stays_straight():
    # The straight pose is a kink where three faces meet: no step off it comes closer.
    for height in (115.0, 130.0):
        d = model.inverse([0.0, 0.0, height], on_miss="project")
        assert_allclose(d, 0.0, atol=1e-12)
    d = model.inverse([0.5, 0.0, 115.0], on_miss="project")
    assert np.linalg.norm(model.forward(d) - [0.5, 0.0, 115.0]) <= np.hypot(0.5, 5.0) + 1e-9
