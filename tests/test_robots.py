"""Robot interface, rails and the simulated robot's non-idealities."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.control.collect import run_actions
from tendonlab.kinematics import ConstantCurvature
from tendonlab.rails import ROUNDOFF_MM, RailError, Rails
from tendonlab.robots import STRUCTURES, NonIdealities, SimulatedRobot, SpecError, make_robot


@pytest.mark.parametrize(
    "command, message",
    [
        ([12.0, 0.0, 0.0], "cable 1: 12 mm is above the rail maximum 10 mm"),
        ([0.0, -0.5, 0.0], "cable 2: -0.5 mm is below the rail minimum 0 mm"),
        ([0.0, 0.0, np.nan], "cable 3: nan is not a finite displacement"),
        ([1.0, 2.0], r"expected 3 displacements \(one per cable\), got shape \(2,\)"),
    ],
)
def test_commands_off_the_rails_are_refused_and_nothing_moves(command, message):
    robot = make_robot("cc")
    robot.home()
    robot.move([1.0, 0.0, 0.0])
    before = robot.measure()
    with pytest.raises(RailError, match=message):
        robot.move(command)
    assert_allclose(robot.measure(), before)
    assert_allclose(robot.position, [1.0, 0.0, 0.0])


def test_batch_rail_error_names_the_row():
    with pytest.raises(RailError, match="row 2, cable 3: 10.5 mm"):
        Rails().check([[0, 0, 0], [1, 1, 1], [0, 0, 10.5]])


def test_one_rails_tolerance_round_off_passes_on_the_rail_and_more_is_refused_everywhere():
    rails = Rails(3, 10.0)
    tiny = ROUNDOFF_MM / 10
    # Round-off is returned on the rail, by the robots' check and the models' alike.
    assert_allclose(rails.check([10.0 + tiny, 5.0, -tiny]), [10.0, 5.0, 0.0], atol=0)
    model = ConstantCurvature()
    assert_allclose(model.forward([10.0 + tiny, 0.0, 0.0]), model.forward([10.0, 0.0, 0.0]), atol=1e-9)
    # Ten times the tolerance is a command off the rails for every one of them.
    past = [10.0 + 10 * ROUNDOFF_MM, 0.0, 0.0]
    for check in (rails.check, model.forward, make_robot("cc").move):
        with pytest.raises(RailError, match="cable 1: 10.00000001 mm is above the rail maximum 10 mm"):
            check(past)


def test_move_returns_the_command_sent_and_cc_is_the_model():
    model = ConstantCurvature()
    with make_robot("cc") as robot:
        robot.home()
        sent = robot.move(np.array([3.0, 0.0, 1.0]))
        assert_allclose(sent, [3.0, 0.0, 1.0])
        assert_allclose(robot.measure(), model.forward(sent), atol=1e-12)
        robot.home()
        assert_allclose(robot.position, 0.0)


def test_simulated_robot_is_seeded():
    actions = np.random.default_rng(0).uniform(0, 10, (20, 3))
    a = run_actions(make_robot("sim:structure2", seed=3), actions)
    b = run_actions(make_robot("sim:structure2", seed=3), actions)
    c = run_actions(make_robot("sim:structure2", seed=4), actions)
    assert_allclose(a, b)
    assert not np.allclose(a, c)


def test_mocap_noise_has_the_configured_spread():
    robot = SimulatedRobot(ConstantCurvature(), NonIdealities(noise_std=0.2), seed=0)
    robot.home()
    robot.move([2.0, 0.0, 0.0])
    samples = np.array([robot.measure() for _ in range(4000)])
    assert_allclose(samples.mean(axis=0), robot.true_tip(), atol=0.02)
    assert_allclose(samples.std(axis=0), 0.2, rtol=0.07)


def test_backlash_is_direction_dependent():
    model = ConstantCurvature()
    robot = SimulatedRobot(model, NonIdealities(noise_std=0.0, backlash=0.4), seed=0)
    robot.home()
    robot.move([5.0, 0.0, 0.0])  # approached from below: ends half the dead band short
    from_below = robot.true_tip()
    robot.move([8.0, 0.0, 0.0])
    robot.move([5.0, 0.0, 0.0])  # approached from above: half the dead band long
    from_above = robot.true_tip()
    assert_allclose(from_below, model.forward([4.8, 0.0, 0.0]), atol=1e-12)
    assert_allclose(from_above, model.forward([5.2, 0.0, 0.0]), atol=1e-12)


def test_homing_residual_keeps_part_of_the_last_bend():
    model = ConstantCurvature()
    robot = SimulatedRobot(model, NonIdealities(noise_std=0.0, homing_residual=0.5), seed=0)
    robot.home()
    straight = robot.true_tip()
    robot.move([6.0, 0.0, 0.0])
    robot.home()
    # Half of the bend of (6, 0, 0), as a canonical-free pull (4, -2, -2): same bend as (6, 0, 0)/2.
    assert_allclose(robot.true_tip(), model.forward([2.0, -1.0, -1.0], extrapolate=True), atol=1e-12)
    assert robot.true_tip()[1] > straight[1] + 1.0  # still bent towards cable 1


def test_ideal_robot_repeats_exactly():
    robot = SimulatedRobot(ConstantCurvature(), NonIdealities.ideal())
    robot.home()
    first = robot.measure()
    robot.move([4.0, 2.0, 0.0])
    robot.home()
    assert_allclose(robot.measure(), first, atol=0)


def _homing_errors(spec: str, moves: int = 100, seed: int = 0) -> np.ndarray:
    """Errors of the home positions to the first home after random moves (Experiment 1)."""
    from tendonlab.experiments.repeatability import homing_test

    return homing_test(make_robot(spec, seed=seed), moves, seed=seed).errors


def test_presets_order_their_homing_errors_like_the_thesis():
    means = {name: _homing_errors(f"sim:{name}").mean() for name in STRUCTURES}
    assert means["structure1"] < 1.5
    assert 10.0 < means["structure2"] < means["structure3"] < 45.0
    for name, preset in STRUCTURES.items():
        # Tuned settings: within 35 % of the thesis's mean homing error for the seeded run.
        assert means[name] == pytest.approx(preset.targets["homing_mean_mm"], rel=0.35)


def test_presets_have_different_kinematics():
    d = np.array([5.0, 0.0, 0.0])
    tips = [STRUCTURES[name].model().forward(d) for name in STRUCTURES]
    assert np.linalg.norm(tips[0] - tips[1]) > 5.0
    assert np.linalg.norm(tips[0] - tips[2]) > 5.0


def test_markers_lie_on_the_backbone_ending_at_the_tip():
    robot = SimulatedRobot(ConstantCurvature(), NonIdealities.ideal(), markers=6)
    robot.home()
    robot.move([0.0, 4.0, 0.0])
    markers = robot.measure_markers()
    assert markers.shape == (6, 3)
    assert_allclose(markers[-1], robot.measure(), atol=1e-12)


def test_unknown_specs_list_the_known_kinds():
    with pytest.raises(SpecError, match="unknown kind 'nope'.*cc"):
        make_robot("nope")
    with pytest.raises(SpecError, match="structure1"):
        make_robot("sim:structure9")


def test_nonidealities_refuse_negative_settings():
    with pytest.raises(ValueError, match="noise_std"):
        NonIdealities(noise_std=-0.1)
