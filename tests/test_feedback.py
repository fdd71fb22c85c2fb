"""Feedback that accounts for measurement noise (noise band, trust weight, stop on no improvement),
continuous following, and the measured and true errors kept apart."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.cli import main
from tendonlab.control.analytic import AnalyticController
from tendonlab.control.base import ControllerError
from tendonlab.control.feedback import FeedbackController
from tendonlab.control.follow import follow
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.canonical import canonical_step
from tendonlab.kinematics.reachability import ReachableSurface
from tendonlab.robots import make_robot
from tendonlab.robots.simulated import NonIdealities, SimulatedRobot
from tendonlab.trajectories import Trajectory, circle_from_model, onto_surface

MODEL = ConstantCurvature()
TARGET = MODEL.forward(np.array([3.0, 0.0, 1.0]))


class Offset(SimulatedRobot):
    """The exact model, measured with a known offset instead of random noise; ``noise_std``
    declares the noise the feedback should assume; ``offset(moves)`` gives the offset after the
    robot's ``moves``-th move (1: the first command)."""

    def __init__(self, offset, noise_std: float) -> None:
        super().__init__(MODEL, NonIdealities.ideal())
        self._offset_of = offset
        self._declared = noise_std
        self.moves = 0
        self.measures: list[int] = []

    @property
    def noise_std(self) -> float:
        return self._declared

    def _move(self, command):
        super()._move(command)
        self.moves += 1

    def measure(self, frames=None):
        self.measures.append(frames)
        return self.true_tip() + np.asarray(self._offset_of(self.moves), dtype=float)


def _exact() -> AnalyticController:
    return AnalyticController(MODEL, max_distance=None)


def _rms(noise_std: float, frames: int = 1) -> float:
    """The RMS length of one measurement's noise: sqrt(3) sigma / sqrt(frames)."""
    return np.sqrt(3.0) * noise_std / np.sqrt(frames)


@pytest.mark.parametrize("frames", [1, 16])
def test_no_move_while_the_measured_error_is_within_the_noise_band(frames):
    # An exact command, measured 0.95 noise lengths off: inside the band (1 noise length), no move.
    sigma = 0.1
    inside = np.array([0.95 * _rms(sigma, frames), 0.0, 0.0])
    robot = Offset(lambda k: inside, sigma)
    reach = FeedbackController(_exact(), MODEL.jacobian, 3).reach(robot, TARGET, frames=frames)
    assert len(reach.commands) == 1 and robot.moves == 1
    assert robot.measures == [frames]  # measured once, with the frames asked for
    # Just outside the band it corrects; without noise (sigma 0) any error above tol is corrected.
    outside = Offset(lambda k: 1.1 * inside, sigma)
    assert len(FeedbackController(_exact(), MODEL.jacobian, 3, band=2.0).reach(outside, TARGET, frames=frames).commands) == 1
    assert len(FeedbackController(_exact(), MODEL.jacobian, 3).reach(outside, TARGET, frames=frames).commands) > 1
    noise_free = Offset(lambda k: inside, 0.0)
    assert len(FeedbackController(_exact(), MODEL.jacobian, 3).reach(noise_free, TARGET, frames=frames).commands) > 1


def test_a_correction_is_weighted_by_how_much_the_measurement_is_trusted():
    sigma = 0.1
    offset = np.array([0.0, 0.5, 0.0])
    robot = Offset(lambda k: offset if k == 1 else np.zeros(3), sigma)
    reach = FeedbackController(_exact(), MODEL.jacobian, 1).reach(robot, TARGET)
    d0 = reach.commands[0]
    weight = 1.0 - _rms(sigma) ** 2 / (offset @ offset)
    assert 0.0 < weight < 1.0
    expected = canonical_step(d0[None], MODEL.jacobian(d0[None]), -weight * offset[None], MODEL.rails)[0]
    assert_allclose(reach.commands[1], expected, atol=1e-12)
    # The same error on a noise-free robot is corrected in full.
    full = Offset(lambda k: offset if k == 1 else np.zeros(3), 0.0)
    d1 = FeedbackController(_exact(), MODEL.jacobian, 1).reach(full, TARGET).commands[1]
    assert_allclose(d1, canonical_step(d0[None], MODEL.jacobian(d0[None]), -offset[None], MODEL.rails)[0], atol=1e-12)


@pytest.mark.parametrize("patience", [1, 2])
def test_no_improvement_stops_and_goes_back_to_the_last_command_kept(patience):
    # Every correction measures worse than the first command: after `patience` failures the
    # feedback stops (of its 5 allowed) and returns to the first command.
    first = _exact().predict(TARGET)
    robot = Offset(lambda k: np.array([0.5, 0.0, 0.0]), 0.01)
    robot._offset_of = lambda k: np.array([0.5, 0.0, 0.0]) * (1 if np.allclose(robot.position, first) else 3)
    reach = FeedbackController(_exact(), MODEL.jacobian, 5, patience=patience).reach(robot, TARGET)
    assert len(reach.commands) == 1 + patience + 1
    assert_allclose(reach.commands[-1], reach.commands[0], atol=0)
    assert_allclose(reach.tip, robot.true_tip() + [0.5, 0.0, 0.0], atol=1e-12)  # measured there again


def test_bad_feedback_settings_are_refused_naming_the_field():
    for kwargs, field in (({"noise": -0.1}, "noise"), ({"band": float("nan")}, "band"), ({"patience": 0}, "patience")):
        with pytest.raises(ControllerError, match=f"feedback: {field} must be"):
            FeedbackController(_exact(), MODEL.jacobian, 3, **kwargs)


def test_averaged_noise_aware_feedback_beats_open_loop_in_true_error():
    """Seeded: a model 10 % off in cable radius, tracker noise 0.1 mm per axis."""
    wrong = AnalyticController(ConstantCurvature(cable_radius=5.5), max_distance=None)
    circle = onto_surface(circle_from_model(MODEL, points=12), ReachableSurface.from_model(MODEL))
    open_loop = follow(wrong, SimulatedRobot(MODEL, NonIdealities(noise_std=0.1), seed=0), circle)
    fb = FeedbackController(wrong, wrong.jacobian, 3)
    closed = follow(fb, SimulatedRobot(MODEL, NonIdealities(noise_std=0.1), seed=0), circle, frames=16)
    assert open_loop.true_errors.mean() > 1.0
    assert closed.true_errors.mean() < 0.1 * open_loop.true_errors.mean()
    assert closed.metadata["frames_per_measurement"] == 16 and closed.metadata["tracker_noise_std_mm"] == 0.1
    assert fb.measurement_noise(make_robot("sim:structure3"), 4) == pytest.approx(0.2 / 2)


# ------------------------------------------------------------------------ continuous following
class CountingHomes(SimulatedRobot):
    """A simulated structure that counts its homings (the real Robot.home code path)."""

    def __init__(self, structure: str = "structure2") -> None:
        robot = make_robot(f"sim:{structure}", seed=0)
        super().__init__(robot.model, robot.nonideal, seed=0, name=robot.name)
        self.homes = 0

    def _home(self):
        self.homes += 1
        super()._home()


@pytest.mark.parametrize("feedback", [0, 2])
def test_continuous_following_never_homes(feedback):
    circle = circle_from_model(MODEL, points=6)
    ctrl = _exact() if not feedback else FeedbackController(_exact(), MODEL.jacobian, feedback)
    robot = CountingHomes()
    res = follow(ctrl, robot, circle, continuous=True)
    assert robot.homes == 0 and res.home_tips is None
    assert res.metadata["mode"] == "continuous"
    assert res.point_seconds.shape == (6,) and (res.point_seconds > 0).all()
    assert res.summary()["seconds_per_point_mean"] == pytest.approx(res.point_seconds.mean())
    homing = CountingHomes()
    follow(ctrl, homing, circle)
    assert homing.homes == 6 + 1  # before every point and once at the end
    with pytest.raises(ValueError, match="continuous and frames need a Robot"):
        follow(_exact(), MODEL, circle, continuous=True)


def test_continuous_moves_feel_the_backlash_and_feedback_removes_it():
    backlash = NonIdealities(noise_std=0.0, backlash=0.6)
    there = MODEL.forward(np.array([[6.0, 0.0, 0.0], [3.0, 0.0, 0.0], [6.0, 0.0, 3.0], [3.0, 0.0, 0.0]]))
    open_loop = follow(_exact(), SimulatedRobot(MODEL, backlash), there, continuous=True)
    # Each runner's play (0.3 mm either way) leaves the cables short of a pull and long of a release.
    assert (open_loop.true_errors > 1.0).all()
    closed = follow(FeedbackController(_exact(), MODEL.jacobian, 3), SimulatedRobot(MODEL, backlash), there, continuous=True)
    assert (closed.true_errors < open_loop.true_errors).all()
    assert closed.true_errors.mean() < 0.3 * open_loop.true_errors.mean()


def test_continuous_follow_cli_never_homes(tmp_path, capsys):
    circle = tmp_path / "circle.csv"
    Trajectory(circle_from_model(MODEL, points=5).points, {"frame": "base"}).save(circle)
    argv = ["follow", "--controller", "cc", "--robot", "sim:structure1", "--trajectory", str(circle), "--continuous",
            "--feedback", "2", "--frames", "4", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["summary"]["mode"] == "continuous" and out["summary"]["frames_per_measurement"] == 4
    assert all("home_tip" not in p and p["seconds"] > 0 for p in out["points"])


# --------------------------------------------------------------------- measured and true errors
def test_measured_and_true_errors_are_both_reported_on_a_simulated_robot(tmp_path, capsys):
    circle = circle_from_model(MODEL, points=10)
    res = follow(_exact(), make_robot("sim:structure1", seed=0), circle)
    true = np.linalg.norm(res.true_tips - res.targets, axis=1)
    assert_allclose(res.true_errors, true)
    assert not np.allclose(res.measured_errors, res.true_errors)  # tracker noise 0.1 mm per axis
    s = res.summary()
    assert s["measured_error"]["mean_mm"] == pytest.approx(res.measured_errors.mean())
    assert s["true_error"]["mean_mm"] == pytest.approx(true.mean())
    p = res.to_json()["points"][0]
    assert p["measured_error_mm"] == pytest.approx(res.measured_errors[0]) and p["true_error_mm"] == pytest.approx(true[0])
    # The command's summary names both, each with its own numbers.
    path = tmp_path / "c.csv"
    Trajectory(circle.points, {"frame": "base"}).save(path)
    assert main(["follow", "--controller", "cc", "--robot", "sim:structure1", "--trajectory", str(path), "--no-progress",
                 "--out", str(tmp_path / "run")]) == 0
    text = capsys.readouterr().out
    assert "measured error (tracker, its noise included): mean" in text and "true error (noise-free tip):" in text
    saved = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert saved["true_error"]["mean_mm"] == pytest.approx(true.mean())
    assert main(["follow", "--controller", "cc", "--robot", "sim:structure1", "--trajectory", str(path), "--no-progress",
                 "--out", str(tmp_path / "run")]) == 2
    assert "--overwrite" in capsys.readouterr().err


def test_a_robot_without_ground_truth_reports_no_true_error():
    from tendonlab.virtual.bench import VirtualBench

    circle = circle_from_model(MODEL, points=3)
    with VirtualBench("sim:structure1", seed=0, speed=None, frame_rate=500.0, keep_log=False) as bench:
        with make_robot(f"bench:{bench.url}", tracker=bench.natnet_spec) as robot:
            # The virtual bench streams the simulated robot's base frame as its tracker frame.
            ctrl = AnalyticController(MODEL, frame="tracker", max_distance=None)
            res = follow(ctrl, robot, circle.points, continuous=True, frames=2)  # bare points: no frame to check
    assert res.true_tips is None and res.summary()["true_error"] is None
    assert "true_error_mm" not in res.to_json()["points"][0]
