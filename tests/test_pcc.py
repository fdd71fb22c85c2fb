"""Piecewise constant curvature against constant curvature, closed forms of the cable coupling,
finite differences, and the least-pull resolution of its redundancy."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.control.analytic import AnalyticController
from tendonlab.kinematics import ConstantCurvature, PiecewiseConstantCurvature, WorkspaceError
from tendonlab.kinematics.redundancy import feasible_alternatives, least_pull, pull_starts, total_pull
from tendonlab.rails import RailError

ATOL_MM = 1e-9
FD_STEP = 1e-6
ATOL_FD = 1e-6  # central differences of step 1e-6 mm on ~100 mm tips

TWO = PiecewiseConstantCurvature()  # 2 x 55 mm, 3 cables each, interleaved
THREE = PiecewiseConstantCurvature(lengths=(40.0, 35.0, 30.0), cables_per_segment=4, cable_radius=(6.0, 5.0, 4.0),
                                   segment_offsets=(0.0, 0.4, -0.3))


def _rz(phi):
    c, s = np.cos(phi), np.sin(phi)
    R = np.zeros((len(phi), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


def _actions(rng, n, cables):
    d = rng.uniform(0.0, 10.0, (n, cables))
    d[:3] = 0.0
    d[3] = 1e-9 * np.arange(cables)  # next to the straight pose
    return d


def test_one_segment_of_three_cables_is_constant_curvature():
    cc, one = ConstantCurvature(), PiecewiseConstantCurvature(lengths=(110.0,))
    d = _actions(np.random.default_rng(0), 500, 3)
    d[4] = [6.0, 6.0, 6.0]
    assert_allclose(one.forward(d), cc.forward(d), atol=ATOL_MM)
    assert_allclose(one.backbone(d, 9), cc.backbone(d, 9), atol=ATOL_MM)
    assert_allclose(one.jacobian(d), cc.jacobian(d), atol=ATOL_MM)
    # Same translation; the constant-curvature pose (eq. 4.2) carries the tip twisted by phi.
    phi = cc.arc_parameters(d).phi
    assert_allclose(cc.pose(d)[:, :3, :3], one.pose(d)[:, :3, :3] @ _rz(phi), atol=1e-12)
    assert_allclose(one.pose(d)[:, :3, 3], cc.forward(d), atol=ATOL_MM)
    for offset in (0.3, -1.0):  # the cable layout offset carries over too
        assert_allclose(PiecewiseConstantCurvature(lengths=(110.0,), segment_offsets=(offset,)).forward(d),
                        ConstantCurvature(cable_angle_offset=offset).forward(d), atol=ATOL_MM)


@pytest.mark.parametrize("model", [TWO, THREE], ids=["2x3", "3x4"])
def test_jacobian_matches_central_differences(model):
    d = _actions(np.random.default_rng(1), 200, model.n_cables)
    d = np.clip(d, FD_STEP, 10.0 - FD_STEP)
    # Next to the straight pose, each segment's cables pulled 1e-3 mm more than the one before (taut,
    # off the kink where a segment goes slack).
    d[:4] = 2 * FD_STEP + 1e-3 * (np.arange(model.n_cables) // model.cables_per_segment) + 1e-9 * np.arange(model.n_cables)
    J = model.jacobian(d)
    for j in range(model.n_cables):
        e = np.zeros(model.n_cables)
        e[j] = FD_STEP
        fd = (model.forward(d + e) - model.forward(d - e)) / (2 * FD_STEP)
        assert_allclose(J[:, :, j], fd, atol=ATOL_FD)


def test_equal_pull_compresses_the_first_segment_only():
    for pull in (0.0, 2.5, 10.0):
        d = np.full(6, pull)
        assert_allclose(TWO.forward(d), [0.0, 0.0, 110.0 - pull], atol=ATOL_MM)
        beta, c = TWO.segment_parameters(d)
        assert_allclose(beta, 0.0, atol=1e-15)
        assert_allclose(c, [[pull, 0.0]], atol=1e-12)


def test_second_segment_alone_is_a_constant_curvature_segment_on_a_straight_one():
    d2 = np.array([[4.0, 0.0, 1.5], [0.0, 7.0, 0.0], [2.0, 3.0, 9.0]])
    d = np.hstack([np.zeros_like(d2), d2])
    distal = ConstantCurvature(length=55.0, cable_angle_offset=np.pi / 3)
    assert_allclose(TWO.forward(d), distal.forward(d2) + [0.0, 0.0, 55.0], atol=ATOL_MM)


def test_distal_cables_that_follow_the_proximal_bend_keep_the_distal_segment_straight():
    # Pull each segment-2 cable by exactly what segment 1 shortens its path: c_1 + r beta_1 . e(psi).
    d1 = np.array([[5.0, 0.0, 2.0], [0.0, 3.0, 8.0]])
    beta, c = TWO.segment_parameters(np.hstack([d1, np.zeros_like(d1)]))
    psi2 = TWO.cable_angles[3:]
    d2 = c[:, :1] + 5.0 * (beta[:, 0, :1] * np.cos(psi2) + beta[:, 0, 1:] * np.sin(psi2))
    d = np.hstack([d1, d2])  # a cable on the outside of segment 1's bend is let out: below zero
    beta, c = TWO.segment_parameters(d)
    assert_allclose(beta[:, 1], 0.0, atol=1e-12)
    assert_allclose(c[:, 1], 0.0, atol=1e-12)
    proximal = ConstantCurvature(length=55.0)
    T = proximal.pose(d1)
    tips = TWO.forward(d, extrapolate=True)
    assert_allclose(tips, T[:, :3, 3] + 55.0 * T[:, :3, 2], atol=ATOL_MM)  # straight along the tangent
    assert_allclose(TWO.slack(d), 0.0, atol=1e-12)  # every cable taut


def test_batch_equals_loop_and_single_rows_keep_their_shape():
    d = _actions(np.random.default_rng(2), 20, 6)
    batch = TWO.forward(d)
    assert_allclose(batch, np.array([TWO.forward(row) for row in d]), atol=1e-12)
    assert TWO.forward(d[0]).shape == (3,) and TWO.jacobian(d[0]).shape == (3, 6)
    assert TWO.pose(d[0]).shape == (4, 4) and TWO.backbone(d[0], 5).shape == (5, 3)


def test_backbone_runs_base_to_tip_through_the_disk_between_the_segments():
    d = np.array([[3.0, 0.0, 0.0, 0.0, 0.0, 6.0]])
    pts = TWO.backbone(d, 201)[0]
    assert_allclose(pts[0], 0.0, atol=ATOL_MM)
    assert_allclose(pts[-1], TWO.forward(d)[0], atol=ATOL_MM)
    beta, c = TWO.segment_parameters(d)
    s = np.array(TWO.lengths) - c[0]
    assert np.linalg.norm(np.diff(pts, axis=0), axis=1).sum() == pytest.approx(s.sum(), rel=1e-4)
    # With both arcs equally long (c_1 = c_2 = 1 mm), the middle point is the disk between them.
    even = np.array([[3.0, 0.0, 0.0, 3.0, 0.0, 3.0]])
    first = PiecewiseConstantCurvature(lengths=(55.0,)).forward(even[:, :3])
    assert_allclose(TWO.segment_parameters(even)[1], [[1.0, 1.0]], atol=1e-12)
    assert_allclose(TWO.backbone(even, 21)[0, 10], first[0], atol=ATOL_MM)


def test_bad_parameters_and_inputs_are_refused():
    with pytest.raises(ValueError, match="lengths"):
        PiecewiseConstantCurvature(lengths=(55.0, -1.0))
    with pytest.raises(ValueError, match="cables_per_segment"):
        PiecewiseConstantCurvature(cables_per_segment=2)
    with pytest.raises(ValueError, match="segment_offsets"):
        PiecewiseConstantCurvature(segment_offsets=(0.0,))
    with pytest.raises(ValueError, match=r"displacements: expected shape \(N, 6\)"):
        TWO.forward(np.zeros((2, 3)))
    restored = PiecewiseConstantCurvature(**{k: v for k, v in THREE.to_dict().items() if k != "type"})
    assert restored == THREE


def test_least_pull_reaches_the_target_with_less_pull_than_any_alternative():
    rng = np.random.default_rng(3)
    d = rng.uniform(0.0, 10.0, (12, 6))
    d[np.arange(12), rng.integers(0, 6, 12)] = 0.0
    targets = TWO.forward(d)
    found = TWO.inverse(targets)
    assert_allclose(TWO.forward(found), targets, atol=1e-6)
    assert found.min() >= 0.0 and found.max() <= 10.0
    assert (found.min(axis=1) <= 1e-6).all()  # least pull leaves a cable (all but) at zero
    assert (total_pull(found) <= total_pull(d) + 1e-9).all()  # the commands the targets came from
    alternatives, ok = feasible_alternatives(TWO, targets, 4, count=12)
    assert ok.mean() > 0.5
    cheaper = ok & (alternatives.sum(axis=2) < total_pull(found)[:, None] - 1e-6)
    assert not cheaper.any()


def test_the_analytic_controller_uses_the_least_pull_inverse():
    target = TWO.forward([[4.0, 0.0, 1.0, 6.0, 0.0, 2.0]])
    ctrl = AnalyticController(TWO, name="pcc")
    d = ctrl.predict(target)
    assert_allclose(TWO.forward(d), target, atol=1e-6)
    assert total_pull(d)[0] == pytest.approx(total_pull(least_pull(TWO, target).solution)[0], abs=1e-6)


def test_unreachable_targets_are_named_or_projected():
    far = np.array([[0.0, 0.0, 100.0], [0.0, 0.0, 130.0]])
    with pytest.raises(WorkspaceError, match=r"target row 1 \[0.0, 0.0, 130.0\] is 20.000 mm"):
        TWO.inverse(far)
    d = TWO.inverse(far, on_miss="project")
    assert_allclose(TWO.forward(d)[1], [0.0, 0.0, 110.0], atol=1e-6)  # the straight tip is the nearest
    assert_allclose(d[1], 0.0, atol=1e-9)  # and reached with no pull at all


def test_pull_starts_take_the_nearest_then_the_cheapest():
    actions = np.array([[5.0, 5.0, 5.0], [1.0, 0.0, 0.0], [0.0, 0.0, 9.0]])
    tips = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.5], [0.0, 0.0, 9.0]])
    starts = pull_starts(actions, tips, [[0.0, 0.0, 0.9]], 2)
    assert_allclose(starts, [[[5.0, 5.0, 5.0], [1.0, 0.0, 0.0]]])
    with pytest.raises(ValueError, match="count"):
        pull_starts(actions, tips, [[0.0, 0.0, 0.9]], 0)


# ------------------------------------------------------------------------------------ slack
PUSH = PiecewiseConstantCurvature(tendons_push=True)  # the linear map: every segment taut


def test_distal_cables_pulled_less_than_the_proximal_compression_are_slack():
    # Segment 1 compressed by 3 mm; segment 2's cables, not pulled, would have to stretch it: slack.
    d = np.array([3.0, 3.0, 3.0, 0.0, 0.0, 0.0])
    assert_allclose(TWO.forward(d), [0.0, 0.0, 107.0], atol=ATOL_MM)
    assert_allclose(TWO.slack(d), [0.0, 0.0, 0.0, 3.0, 3.0, 3.0], atol=1e-12)
    assert_allclose(PUSH.forward(d), [0.0, 0.0, 110.0], atol=ATOL_MM)  # pushing: segment 2 stretched by 3 mm
    assert_allclose(PUSH.segment_parameters(d)[1], [[3.0, -3.0]], atol=1e-12)


def test_a_slack_segment_bends_by_the_least_its_taut_cables_allow():
    # Cable 1 pulled 5 mm bends segment 1 towards 90 degrees (c_1 = 5/3 mm, r beta_1 = 10/3 mm):
    # in segment 1 the path of cable 5 (270 degrees) lengthens by 5/3 mm, those of cables 4 and 6
    # (150, 30 degrees) shorten by 10/3 mm. Not pulled, cable 5 bends segment 2 back towards 270
    # degrees by 1/3 rad (5/3 mm at 5 mm) at its rest length; cables 4 and 6 are 2.5 mm slack.
    d = np.array([5.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    beta, c = TWO.segment_parameters(d)
    assert_allclose(beta[0, 1], [0.0, -1.0 / 3.0], atol=1e-12)
    assert_allclose(c[0], [5.0 / 3.0, 0.0], atol=1e-12)
    assert_allclose(TWO.slack(d), [0.0, 0.0, 0.0, 2.5, 0.0, 2.5], atol=1e-12)
    # Pulling the slack cables up to their slack changes nothing; it is the taut command of that shape.
    for pull in (0.5, 1.7, 2.5):
        assert_allclose(TWO.forward(d + [0, 0, 0, pull, 0, pull]), TWO.forward(d), atol=ATOL_MM)
    taut = d + [0, 0, 0, 2.5, 0, 2.5]
    assert_allclose(PUSH.forward(taut), TWO.forward(d), atol=ATOL_MM)
    assert_allclose(TWO.slack(taut), 0.0, atol=1e-12)
    # Letting a slack cable out, past home too, changes nothing either.
    assert_allclose(TWO.forward(d - [0, 0, 0, 2.0, 0, 0], extrapolate=True), TWO.forward(d), atol=ATOL_MM)


def test_slack_cables_change_nothing_and_the_map_is_continuous_at_the_slack_edge():
    rng = np.random.default_rng(4)
    d = rng.uniform(0.0, 10.0, (400, 6))
    slack = TWO.slack(d)
    rows, cables = np.nonzero(slack > 1e-3)
    assert 50 < len(np.unique(rows)) < 400  # some segments slack, some taut
    moved = d.copy()
    moved[rows, cables] += 0.9 * slack[rows, cables]  # every slack cable pulled, short of taut
    assert_allclose(TWO.forward(moved, extrapolate=True), TWO.forward(d), atol=ATOL_MM)  # past the rail, some
    assert_allclose(TWO.forward(d[~(slack > 0).any(axis=1)]), PUSH.forward(d[~(slack > 0).any(axis=1)]), atol=ATOL_MM)
    # Through the edge where segment 2 goes slack (equal pulls) the tip moves by O(step).
    up = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])
    edge = np.array([4.0, 1.0, 2.0, 2.0, 4.0, 1.0])  # mean pulls 7/3 and 7/3: c_2 = 0
    line = edge + np.linspace(-1e-3, 1e-3, 21)[:, None] * up
    steps = np.linalg.norm(np.diff(TWO.forward(line), axis=0), axis=1)
    assert abs(steps[0] - steps[-1]) > 1e-4  # slack, then taut: a kink, two slopes
    assert steps.max() <= max(steps[0], steps[-1]) * (1 + 1e-6)  # and no jump between them


def test_commands_off_the_rails_are_refused_unless_extrapolated():
    with pytest.raises(RailError, match=r"forward kinematics: row 0, cable 2: -1 mm is below the rail minimum 0 mm"):
        TWO.forward([[0.0, -1.0, 0.0, 0.0, 0.0, 0.0]])
    with pytest.raises(RailError, match="jacobian: row 0, cable 6: 12 mm is above"):
        TWO.jacobian([0.0, 0.0, 0.0, 0.0, 0.0, 12.0])
    with pytest.raises(RailError, match="pose"):
        TWO.pose([0.0, 0.0, 0.0, 0.0, 0.0, 12.0])
    # A cable let out past home on the straight robot is slack: nothing moves; never a push.
    assert_allclose(TWO.forward([0.0, -1.0, 0.0, 0.0, 0.0, 0.0], extrapolate=True), [0.0, 0.0, 110.0], atol=ATOL_MM)
    assert_allclose(TWO.slack([0.0, -1.0, 0.0, 0.0, 0.0, 0.0]), [0.0, 1.0, 0.0, 0.0, 0.0, 0.0], atol=1e-12)
    assert PUSH.to_dict()["tendons_push"] and not TWO.to_dict()["tendons_push"]
