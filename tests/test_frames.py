"""Frames everywhere: every controller kind, follow and predict refuse targets, robots and models
in another frame, naming both frames and the fix; far targets are refused by one check."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tendonlab.cli import main
from tendonlab.control import make_controller
from tendonlab.control.feedback import FeedbackController, jacobian_of
from tendonlab.control.follow import follow
from tendonlab.control.gate import SafetyGate
from tendonlab.control.learned.config import PRESETS
from tendonlab.control.learned.residual import train_residual
from tendonlab.control.learned.training import train_supervised
from tendonlab.control.rl.agents import get_preset
from tendonlab.control.rl.training import train_agent
from tendonlab.data import Dataset
from tendonlab.errors import FrameError, TargetError
from tendonlab.frames import check_frame_name, check_frames, frame_of
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.calibrated import CalibratedModel
from tendonlab.kinematics.calibration import calibrate
from tendonlab.kinematics.grid import action_grid
from tendonlab.kinematics.reachability import ReachableSurface, check_targets
from tendonlab.robots import make_robot
from tendonlab.robots.base import Robot
from tendonlab.trajectories import Trajectory, TrajectoryError, circle_from_model, line, load_trajectory

ROT = Rotation.from_euler("xyz", [-92.0, 3.0, 118.0], degrees=True).as_matrix()
TRANS = np.array([-46.0, -33.0, 274.0])
OTHER = {"base": "tracker", "tracker": "base"}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Base- and tracker-frame data of the nominal robot, a calibration, two models and an agent."""
    root = tmp_path_factory.mktemp("frames")
    actions = action_grid(3, 1.0, 10.0)
    tips = ConstantCurvature().forward(actions)
    base = Dataset(actions, tips, {"frame": "base", "source": "cc"})
    tracker = Dataset(actions, tips @ ROT.T + TRANS, {"frame": "tracker", "source": "tracked cc"})
    tracker.save(root / "tracker.csv")
    calibrate(tracker).save(root / "cal.json")
    train_supervised(base, replace(PRESETS["fast"], seed=0)).model.save(root / "base.safetensors")
    train_residual(tracker).save(root / "residual.safetensors")
    preset = get_preset("goal-sac")
    # No learning step: an untrained but deterministic policy is all a frame check needs.
    agent, _ = train_agent(replace(preset, hyper={**preset.hyper, "learning_starts": 1000}), timesteps=20, seed=0, progress=False)
    agent.save(root / "agent")
    return root


class Blind(Robot):
    """The nominal robot seen by a tracker, without a model (as a bench without calibration)."""

    name = "blind"
    frame = "tracker"
    rails = ConstantCurvature().rails

    def _home(self):
        pass

    def _move(self, command):
        pass

    def measure(self, frames=None):
        return ConstantCurvature().forward(self.position) @ ROT.T + TRANS


KINDS = ["cc", "cc:{root}/cal.json", "pcc", "cosserat", "model:{root}/base.safetensors", "model:{root}/residual.safetensors",
         "agent:{root}/agent", "feedback"]


def test_every_registered_controller_kind_is_covered():
    from tendonlab.control.spec import CONTROLLERS

    covered = {k.split(":")[0] for k in KINDS}
    assert set(CONTROLLERS.kinds()) <= covered


def _controller(kind: str, root):
    if kind == "feedback":
        inner = make_controller(f"cc:{root}/cal.json")
        return FeedbackController(inner, jacobian_of(inner), 2)
    if kind == "pcc":
        return make_controller("pcc", robot=make_robot("sim:two-segment", seed=0))
    return make_controller(kind.format(root=root))


def _robot_in(frame: str, root, kind: str = ""):
    """A robot measuring in ``frame`` for the controller kind: the nominal model or the calibrated
    one (noise-free); for ``pcc`` the simulated two-segment robot (its frame relabelled for a
    tracker-frame stand-in)."""
    if kind == "pcc":
        robot = make_robot("sim:two-segment", seed=0)
        robot.frame = frame
        return robot
    return make_robot("cc" if frame == "base" else f"cc:{root}/cal.json")


def _targets_in(frame: str, root, kind: str = "") -> Trajectory:
    """Reachable targets of the robot in ``frame``, recorded as being in ``frame``."""
    robot = _robot_in(frame, root, kind)
    d = np.zeros((2, robot.n_cables))
    d[0, 0], d[0, 2], d[1, 1] = 2.0, 1.0, 3.0
    return Trajectory(robot.model.forward(d), {"frame": frame})


class InFrame:
    """A noise-free model declared in another frame (a stand-in for a calibrated or measured map)."""

    def __init__(self, model, frame: str) -> None:
        self.model, self.frame, self.rails = model, frame, model.rails

    def forward(self, d):
        return self.model.forward(d)


@pytest.mark.parametrize("kind", KINDS)
def test_every_controller_kind_refuses_a_wrong_frame_target_naming_both_frames(kind, files):
    ctrl = _controller(kind, files)
    own, other = ctrl.frame, OTHER[ctrl.frame]
    # Open loop (predict): the targets must be in the controller's frame.
    with pytest.raises(FrameError) as info:
        SafetyGate(ctrl, open_loop=True).check_frame(other)
    message = str(info.value)
    assert f"frame {other!r}" in message and f"frame {own!r}" in message and ctrl.name in message
    SafetyGate(ctrl, open_loop=True).check_frame(own)
    SafetyGate(ctrl, open_loop=True).check_frame(None)  # not recorded: not checked
    # Following on a robot in the controller's frame: targets in the other frame are refused
    # before anything moves, naming both frames (not a distance to the workspace).
    robot = _robot_in(own, files, kind)
    wrong = _targets_in(other, files, kind)
    with pytest.raises(FrameError) as info:
        follow(ctrl, robot, wrong)
    message = str(info.value)
    assert f"frame {other!r}" in message and f"frame {own!r}" in message and robot.name in message
    assert "reachable workspace" not in message and not robot.position.any()
    result = follow(ctrl, robot, _targets_in(own, files, kind))
    assert len(result.tips) == 2


@pytest.mark.parametrize("kind", [k for k in KINDS if not k.startswith("agent")])
def test_a_controller_refuses_a_robot_and_a_model_in_another_frame(kind, files):
    ctrl = _controller(kind, files)
    other = OTHER[ctrl.frame]
    robot = _robot_in(other, files, kind)
    with pytest.raises(FrameError, match=f"robot .* measures in frame '{other}' but controller .* works in frame '{ctrl.frame}'"):
        ctrl.check_robot(robot)
    model = InFrame(_robot_in(ctrl.frame, files, kind).model, other)
    with pytest.raises(FrameError, match=f"model .* is in frame '{other}'"):
        follow(ctrl, model, _targets_in(other, files, kind))


def test_the_agent_fits_any_robot_frame_but_predicts_in_its_own(files):
    agent = _controller("agent:{root}/agent", files)
    assert agent.frame == "base"
    agent.check_robot(_robot_in("tracker", files))  # closed loop: the frame is fitted by probing
    with pytest.raises(FrameError, match="the model .* is in frame 'tracker' but controller agent:.* works in frame 'base'"):
        agent.reach_many(_robot_in("tracker", files).model, _targets_in("tracker", files).points)


def test_the_three_wrong_frame_cases_are_refused_by_the_cli(files, tmp_path, capsys):
    tracker_circle = tmp_path / "tracker.csv"
    _targets_in("tracker", files).save(tracker_circle)
    out = tmp_path / "d.csv"
    # predict with an agent on tracker-frame targets: refused, nothing written.
    assert main(["predict", "--controller", f"agent:{files}/agent", "--targets", str(tracker_circle), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "the targets are in frame 'tracker' but controller agent:" in err and "works in frame 'base'" in err
    assert "tendonlab follow --controller agent:" in err and not out.exists()
    # follow with an agent on the base-frame model robot, tracker-frame circle.
    assert main(["follow", "--controller", f"agent:{files}/agent", "--robot", "cc", "--trajectory", str(tracker_circle),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "the targets are in frame 'tracker' but robot cc measures in frame 'base'" in err
    # A model circle (base frame in its metadata line) followed on the data twin.
    model_circle = tmp_path / "model.csv"
    circle_from_model(points=12).save(model_circle)
    assert load_trajectory(model_circle).frame == "base"
    for spec in (f"model:{files}/residual.safetensors", f"cc:{files}/cal.json"):
        assert main(["follow", "--controller", spec, "--robot", f"twin:{files}/tracker.csv", "--trajectory", str(model_circle),
                     "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert "the targets are in frame 'base' but robot twin:" in err and "measures in frame 'tracker'" in err
        assert "from the reachable workspace" not in err and "tendonlab trajectory circle --data FILE --out circle.csv" in err
    # predict: a robot whose frame is not the controller's is refused too (open loop).
    base_line = tmp_path / "base.csv"
    line([0, 0, 105], [5, 0, 105], 3, frame="base").save(base_line)
    assert main(["predict", "--controller", f"agent:{files}/agent", "--robot", f"twin:{files}/tracker.csv",
                 "--targets", str(base_line), "--out", str(out)]) == 2
    assert "robot twin:" in capsys.readouterr().err


def test_the_one_gate_refuses_far_targets_for_every_controller(files):
    far = np.array([[0.0, 0.0, 105.0], [0.0, 0.0, 300.0]])
    for kind in ("cc", "agent:{root}/agent"):
        ctrl = make_controller(kind.format(root=files), max_distance=10.0)
        with pytest.raises(TargetError, match=r"row 1 \[0.0, 0.0, 300.0\] is 190.00 mm from the reachable workspace \(limit 10 mm\)"):
            SafetyGate(ctrl, open_loop=True).check_targets(far)
    agent = make_controller(f"agent:{files}/agent", max_distance=10.0)
    robot = make_robot("cc")
    with pytest.raises(TargetError, match="row 0 .* from the reachable workspace"):
        follow(agent, robot, far[1:])
    assert not robot.position.any()  # refused before any move
    assert SafetyGate(make_controller(f"agent:{files}/agent", nearest=True)).check_targets(far).shape == (2, 3)
    # A robot known only by measuring it, in a tracker frame: judged through the agent's frame fit.
    blind = Blind()
    with pytest.raises(TargetError, match="row 0 .* 190.00 mm from the reachable workspace"):
        follow(agent, blind, far[1:] @ ROT.T + TRANS)
    assert agent.frame_for(blind).rms_mm < 1e-6 and not blind.position.any()
    # NaN is one error kind wherever it enters, and a NaN limit does not switch the check off.
    for ctrl in (make_controller("cc"), agent):
        with pytest.raises(TargetError, match="target row 1: \\[nan, 0.0, 100.0\\] is not a finite point"):
            SafetyGate(ctrl, make_robot("cc")).check_targets([[0.0, 0.0, 105.0], [np.nan, 0.0, 100.0]])
    with pytest.raises(ValueError, match="max_distance nan: must be a finite number"):
        SafetyGate(make_controller("cc"), make_robot("cc"), max_distance=float("nan"))
    # The one refusal: a surface's check and the gate name the same distance.
    with pytest.raises(TargetError, match="row 1 .* is 190.00 mm from the reachable workspace"):
        check_targets(far, ReachableSurface.from_model(ConstantCurvature()), max_distance=10.0)


def test_frames_are_recorded_and_checked_once(files, tmp_path):
    cal = make_robot(f"cc:{files}/cal.json")
    assert cal.frame == "tracker" and make_robot("cc").frame == "base" and ConstantCurvature().frame == "base"
    shifted = CalibratedModel(ConstantCurvature(), np.eye(3), np.array([0.0, 0.0, 5.0]), (0, 1, 2))
    assert circle_from_model(shifted, points=8).frame == "tracker"  # the model's frame, not always base
    assert frame_of({"frame": "tracker"}) == "tracker" and frame_of(np.zeros((2, 3))) is None
    assert frame_of(ConstantCurvature(), "base") == "base" and line([0, 0, 0], [1, 0, 0], 2).frame is None
    with pytest.raises(FrameError, match="'world' is not a frame; use one of base, tracker"):
        check_frame_name("world", "somewhere")
    with pytest.raises(FrameError, match="^a are in frame 'base' but b works in frame 'tracker'; do this$"):
        check_frames("base", "tracker", what="a are", against="b works", fix="do this")
    bad = tmp_path / "bad.csv"
    bad.write_text('# tendonlab-trajectory: {"frame": "world"}\nx,y,z\n0,0,100\n')
    with pytest.raises(FrameError, match="bad.csv: metadata frame: .world. is not a frame"):
        load_trajectory(bad)
    assert issubclass(FrameError, ValueError) and not issubclass(FrameError, TrajectoryError)


def test_the_console_refuses_a_trajectory_in_another_frame(files, tmp_path):
    pytest.importorskip("viser", reason="the console needs the optional extra tendonlab[view]")
    from tendonlab.view import Console  # lazy: viser

    path = tmp_path / "tracker.csv"
    _targets_in("tracker", files).save(path)
    robot = make_robot("cc")
    with pytest.raises(FrameError, match="the targets are in frame 'tracker' but robot cc measures in frame 'base'"):
        Console(robot, controller="cc", trajectory=path, port=0, live=False)  # refused before the page is served
    assert not robot.position.any()


def test_a_nan_limit_never_switches_the_far_target_check_off(tmp_path, capsys):
    """``--max-distance nan`` once disabled the check (a target 446 mm out got a command)."""
    far = tmp_path / "far.csv"
    line([0, 0, 400], [5, 0, 400], 2, frame="base").save(far)
    for value, message in (("nan", "--max-distance: 'nan' is not a finite number (>= 0)"),
                           ("-1", "--max-distance: -1 is out of range: must be a number >= 0")):
        with pytest.raises(SystemExit) as info:  # a usage error, before anything is read or sent
            main(["predict", "--controller", "cc", "--targets", str(far), "--out", str(tmp_path / "d.csv"),
                  "--max-distance", value])
        assert info.value.code == 2 and message in capsys.readouterr().err
    assert main(["predict", "--controller", "cc", "--targets", str(far), "--out", str(tmp_path / "d.csv")]) == 2
    assert "from the reachable workspace (limit 10 mm)" in capsys.readouterr().err
    assert not (tmp_path / "d.csv").exists()
