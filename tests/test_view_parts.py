"""The console's parts without a browser: the guarded robot, the backbone's model, the safety
rules, the colour scale, picking, and the live source."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from tendonlab.control import make_controller
from tendonlab.geometry import RigidTransform
from tendonlab.kinematics import ConstantCurvature
from tendonlab.rails import RailError
from tendonlab.robots import NonIdealities, Robot, SimulatedRobot, make_robot
from tendonlab.view import ConsoleRobot, MotionGate, Stopped, is_loopback, remote_policy
from tendonlab.view.backbone import FittedBackbone, backbone_model, backbone_points
from tendonlab.view.live import LiveSource, robot_status, status_markdown
from tendonlab.view.scene import error_colours, pick_point


class Turned(Robot):
    """A noise-free robot measured in a tracker frame, with no model of its own (like a bench)."""

    frame = "tracker"

    def __init__(self, transform: RigidTransform) -> None:
        self.sim = SimulatedRobot(ConstantCurvature(), NonIdealities.ideal())
        self.rails = self.sim.rails
        self.name = "turned"
        self.transform = transform
        super().__init__()

    def _move(self, command) -> None:
        self.sim.move(command)

    def _home(self) -> None:
        self.sim.home()

    def measure(self, frames=None) -> np.ndarray:
        return self.transform.apply(self.sim.measure(frames))


def _rotation(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.array([[1.0, 0, 0], [0, 0.0, -1.0], [0, 1.0, 0.0]])


def test_the_console_robot_checks_the_rails_then_the_gate_and_reports():
    inner = make_robot("sim:structure1", seed=0)
    sent = []
    gate = MotionGate()
    robot = ConsoleRobot(inner, threading.RLock(), gate, on_command=lambda kind, d: sent.append((kind, d.tolist())))
    robot.move([2.0, 0.0, 1.0])
    robot.home()
    with pytest.raises(RailError, match="cable 2: 10.5 mm is above the rail maximum 10 mm"):
        robot.move([0.0, 10.5, 0.0])
    gate.stop()
    with pytest.raises(Stopped):
        robot.move([1.0, 0.0, 0.0])
    with pytest.raises(Stopped):
        robot.home()
    assert sent == [("move", [2.0, 0.0, 1.0]), ("home", [0.0, 0.0, 0.0])]
    assert inner.position.tolist() == [0.0, 0.0, 0.0]
    gate.clear()
    robot.move([1.0, 0.0, 0.0])
    assert inner.position.tolist() == [1.0, 0.0, 0.0] == robot.position.tolist()


def test_a_paused_gate_holds_the_next_command_until_resumed_or_stopped():
    gate = MotionGate()
    gate.pause()
    done = []
    worker = threading.Thread(target=lambda: (gate.check(), done.append("went")))
    worker.start()
    worker.join(0.3)
    assert worker.is_alive() and done == []
    gate.resume()
    worker.join(2.0)
    assert done == ["went"]
    gate.pause()
    failed = []

    def held() -> None:
        try:
            gate.check()
        except Stopped:
            failed.append("stopped")

    worker = threading.Thread(target=held)
    worker.start()
    gate.stop()
    worker.join(2.0)
    assert failed == ["stopped"]


def test_the_backbone_comes_from_the_robots_frame():
    sim = make_robot("sim:structure1", seed=0)
    model, source = backbone_model(sim)
    assert model is sim.model and "sim:structure1" in source
    straight = backbone_points(model, np.zeros(3))
    assert straight.shape == (24, 3)
    np.testing.assert_allclose(straight[-1], [0.0, 0.0, 110.0], atol=1e-9)  # equal cables: straight, 110 mm
    turned = Turned(RigidTransform(_rotation(0.3), np.array([10.0, -50.0, 200.0])))
    model, source = backbone_model(turned)
    assert model is None and "pass a calibration or fit the frame" in source
    # A base-frame controller never draws a tracker-frame robot.
    assert backbone_model(turned, controller=make_controller("cc"))[0] is None


def test_a_frame_fit_draws_a_measured_robot_where_it_is():
    pytest.importorskip("gymnasium")
    from tendonlab.control.rl.frames import probe_frame

    T = RigidTransform(_rotation(0.7), np.array([-40.0, -120.0, 250.0]))
    robot = Turned(T)
    nominal = ConstantCurvature()
    fit = probe_frame(robot, nominal)
    model = FittedBackbone(nominal, fit.rotation, fit.translation, fit.cable_order, fit.rms_mm)
    d = np.array([[3.0, 0.0, 1.5], [0.0, 6.0, 2.0]])
    truth = T.apply(nominal.forward(d))
    np.testing.assert_allclose(model.forward(d), truth, atol=1e-6)
    np.testing.assert_allclose(model.backbone(d)[:, -1], truth, atol=1e-6)
    h = 1e-6
    at = np.array([3.0, 1.0, 1.5])  # inside the rails: the finite differences stay on them
    J = model.jacobian(at[None])[0]
    fd = np.stack([(model.forward(at + h * e) - model.forward(at - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(J, fd, atol=1e-5)


@pytest.mark.parametrize("host, loopback", [("127.0.0.1", True), ("127.3.2.1", True), ("::1", True), ("localhost", True),
                                            ("0.0.0.0", False), ("192.168.1.20", False), ("lab-pc.example", False)])
def test_only_loopback_commands_without_asking(host, loopback):
    assert is_loopback(host) is loopback
    read_only, warning = remote_policy(host, allow_remote_control=False)
    assert read_only is (not loopback)
    if loopback:
        assert warning == ""
    else:
        assert "anyone who can reach this port could move the robot" in warning and "--allow-remote-control" in warning
        read_only, warning = remote_policy(host, allow_remote_control=True)
        assert read_only is False and "can move the robot" in warning


def test_error_colours_and_picking():
    c = error_colours(np.array([0.0, 2.5, 5.0, 10.0, 50.0, np.nan]), 10.0)
    assert c.dtype == np.uint8 and c.shape == (6, 3)
    assert c[0].tolist() == [30, 170, 60] and c[3].tolist() == c[4].tolist() == [220, 40, 40]
    assert c[2].tolist() == [235, 200, 40] and c[5].tolist() == [150, 150, 150]
    assert c[1, 1] > c[0, 1]  # greener to yellower
    with pytest.raises(ValueError, match="scale must be > 0 mm"):
        error_colours([1.0], 0.0)
    cloud = np.array([[0.0, 0.0, -50.0], [3.0, 0.0, 40.0], [0.5, 0.0, 90.0]])
    assert pick_point(np.zeros(3), [0.0, 0.0, 2.0], cloud).tolist() == [0.5, 0.0, 90.0]  # behind the eye: not picked
    assert pick_point(np.zeros(3), [0.0, 0.0, 1.0], None, near=np.array([5.0, 0.0, 30.0])).tolist() == [0.0, 0.0, 30.0]
    with pytest.raises(ValueError, match="not a direction"):
        pick_point(np.zeros(3), [0.0, 0.0, 0.0])


def test_the_live_source_reads_only_an_idle_robot():
    robot = make_robot("sim:structure1", seed=0)
    lock = threading.RLock()
    source = LiveSource(robot, lock)
    sample = source.read()
    assert sample.tip.shape == (3,) and sample.markers.shape == (6, 3) and sample.frame == 1
    held = threading.Event()
    release = threading.Event()

    def hold() -> None:
        with lock:
            held.set()
            release.wait(2.0)

    worker = threading.Thread(target=hold)
    worker.start()
    held.wait(2.0)
    assert source.read() is None  # a command holds the robot: no reading in between
    release.set()
    worker.join()
    assert source.read().frame == 2
    status = robot_status(robot, lock)
    assert status == {"robot": "sim:structure1", "kind": "SimulatedRobot", "frame": "base"}
    text = status_markdown(status, source.status())
    assert "**sim:structure1** (SimulatedRobot, base frame)" in text and "tip occluded in 0 readings" in text
