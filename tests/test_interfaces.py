"""The model interfaces (ForwardMap, KinematicModel, InvertibleModel, BackboneModel) and what
each consumer does with a model that offers less."""

from __future__ import annotations

import importlib
import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.control import Controller, ControllerError, FeedbackController, make_controller
from tendonlab.control.feedback import jacobian_of
from tendonlab.control.rl.targets import MixedTargets, ReachableTargets
from tendonlab.data import Dataset
from tendonlab.errors import FrameError, RobotError, SpecError
from tendonlab.experiments.repeatability import cable_angles
from tendonlab.kinematics import (
    BackboneModel,
    ConstantCurvature,
    ForwardMap,
    InvertibleModel,
    KinematicModel,
    PiecewiseConstantCurvature,
)
from tendonlab.kinematics.calibrated import CalibratedModel
from tendonlab.kinematics.constant_curvature import cable_layout
from tendonlab.kinematics.grid import action_grid
from tendonlab.kinematics.reachability import ReachableSurface, reach_floor
from tendonlab.rails import Rails
from tendonlab.robots import NonIdealities, SimulatedRobot, make_robot
from tendonlab.robots.base import Robot
from tendonlab.robots.twin import DataTwin
from tendonlab.tracking.natnet import NatNetTracker
from tendonlab.trajectories import circle_from_model
from tendonlab.virtual.bench import VirtualBench
from tendonlab.virtual.plc import VirtualPLC
from tendonlab.virtual.tracker import SimulatedTracker

CC = ConstantCurvature()
INTERFACES = (ForwardMap, KinematicModel, InvertibleModel, BackboneModel)


def _rotation(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


class ForwardOnly:
    """A map with rails and forward only (like a data twin)."""

    def __init__(self, model: ConstantCurvature = CC) -> None:
        self.rails = model.rails
        self._model = model

    def forward(self, d):
        return self._model.forward(d)


class JacobianOnly(ForwardOnly):
    """A kinematic model without inverse or backbone (like a learned forward model)."""

    def jacobian(self, d):
        return self._model.jacobian(d)

    def to_dict(self):
        return {"type": "JacobianOnly"}


class Frozen(Robot):
    """A robot that is not simulated: it stays where it is."""

    name = "frozen"

    def __init__(self) -> None:
        self.rails = Rails(3, 10.0)
        super().__init__()

    def _home(self):
        pass

    def _move(self, command):
        pass

    def measure(self, frames=None):
        return np.zeros(3)


@pytest.mark.parametrize(
    "model",
    [
        CC,
        ConstantCurvature(n_cables=4, cable_radius=6.0, cable_angle_offset=0.3),
        CalibratedModel(CC, _rotation(0.4), np.array([1.0, -2.0, 3.0]), (0, 2, 1)),
        CalibratedModel(CC, np.eye(3), np.zeros(3), (0, 1, 2), slack=(0.1, 0.0, 0.2)),
        PiecewiseConstantCurvature(),
    ],
    ids=["cc", "cc4", "calibrated", "calibrated-slack", "pcc"],
)
def test_every_kinematics_model_offers_every_interface(model):
    assert all(isinstance(model, interface) for interface in INTERFACES)
    d = np.array([[2.0, 0.0, 1.0] + [0.5] * (model.rails.n_cables - 3)])
    assert model.forward(d).shape == (1, 3)
    assert model.jacobian(d).shape == (1, 3, model.rails.n_cables)
    assert model.backbone(d, points=5).shape == (1, 5, 3)
    assert model.canonical(d).min() == 0.0
    assert model.inverse(model.forward(d), on_miss="project").shape == d.shape
    assert model.to_dict()["type"] == type(model).__name__


def test_lesser_maps_offer_only_what_they_have():
    assert isinstance(ForwardOnly(), ForwardMap) and not isinstance(ForwardOnly(), KinematicModel)
    partial = JacobianOnly()
    assert isinstance(partial, KinematicModel)
    assert not isinstance(partial, InvertibleModel) and not isinstance(partial, BackboneModel)


def test_a_data_twin_is_a_forward_map_but_not_a_kinematic_model():
    actions = action_grid(3, 2.0, 10.0)
    twin = DataTwin(Dataset(actions, CC.forward(actions), {"source": "grid"}), model=CC)
    assert isinstance(twin, ForwardMap)
    assert not isinstance(twin, KinematicModel)
    # Its metadata names its type, where a model gives its parameters.
    assert circle_from_model(twin, points=12).metadata["model"] == "DataTwin"
    assert circle_from_model(CC, points=12).metadata["model"] == CC.to_dict()


# --------------------------------------------------------------------------- reachable surface
def test_from_model_needs_an_invertible_model():
    with pytest.raises(TypeError, match="invertible model"):
        ReachableSurface.from_model(JacobianOnly())


def test_from_model_searches_from_the_models_own_projection():
    surf = ReachableSurface.from_model(CC, step=2.0)
    assert surf.model_inverse == CC.inverse and surf.jacobian == CC.jacobian
    target = CC.forward(np.array([[3.3, 0.0, 7.1]]))
    assert_allclose(surf.project(target), target, atol=1e-6)
    assert_allclose(surf.nearest_actions(target), [[3.3, 0.0, 7.1]], atol=1e-4)


def test_a_point_sample_takes_no_forward_map_arguments():
    tips = CC.forward(action_grid(3, 2.0, 10.0))
    with pytest.raises(ValueError, match="need forward="):
        ReachableSurface(tips=tips, model_inverse=CC.inverse)
    with pytest.raises(ValueError, match="actions= of its tips"):
        ReachableSurface(tips=tips, forward=CC.forward)
    with pytest.raises(ValueError, match="one per tip"):
        ReachableSurface(tips=tips, forward=CC.forward, actions=np.zeros((3, 3)), rails=CC.rails)
    with pytest.raises(ValueError, match="nearest_actions"):
        ReachableSurface.from_points(tips).nearest_actions(tips[:1])


def test_a_robot_on_a_model_without_inverse_gets_a_point_sampled_surface():
    robot = SimulatedRobot(JacobianOnly(), NonIdealities.ideal())
    surf = robot.reachable_surface(step=0.5)
    assert surf.forward is None
    on = CC.forward(np.array([[4.0, 0.0, 2.0], [0.0, 6.0, 0.0]]))
    assert (surf.distance(on) < 0.5).all()  # a plane through sampled neighbours, not the exact surface


def test_reach_floor_takes_a_calibrated_model_in_its_own_frame():
    cal = CalibratedModel(CC, _rotation(0.7), np.array([5.0, 0.0, -1.0]), (0, 1, 2))
    above = np.array([[0.0, 0.0, 115.0]])  # 5 mm beyond the straight tip
    assert_allclose(reach_floor(CC, above), [5.0], atol=1e-9)
    assert_allclose(reach_floor(cal, cal.to_tracker(above)), [5.0], atol=1e-9)


# ------------------------------------------------------------------------------ robots, bench
def test_a_simulated_robot_needs_a_kinematic_model():
    with pytest.raises(TypeError, match="kinematic model"):
        SimulatedRobot(ForwardOnly(), NonIdealities.ideal(), name="bad")


def test_a_model_without_backbone_has_no_markers():
    robot = SimulatedRobot(JacobianOnly(), NonIdealities.ideal())
    robot.move([2.0, 0.0, 0.0])
    with pytest.raises(RobotError, match="no backbone markers"):
        robot.measure_markers()
    assert SimulatedTracker(robot, seed=0).measure_markers().shape == (0, 3)
    assert robot.describe()["model"] == {"type": "JacobianOnly"}


def test_cable_angles_come_from_a_constant_curvature_model_else_the_thesis_layout():
    turned = ConstantCurvature(cable_angle_offset=0.25)
    assert_allclose(SimulatedRobot(turned, NonIdealities.ideal()).cable_angles, turned.cable_angles)
    assert_allclose(SimulatedRobot(JacobianOnly(), NonIdealities.ideal()).cable_angles, np.deg2rad([90.0, 210.0, 330.0]))
    assert_allclose(cable_angles(SimulatedRobot(turned, NonIdealities.ideal())), turned.cable_angles)
    assert_allclose(cable_angles(Frozen()), cable_layout(3))


def test_the_virtual_plc_drives_only_a_simulated_robot(tmp_path):
    with pytest.raises(TypeError, match="simulated robot"):
        VirtualPLC(Frozen())
    actions = action_grid(3, 2.0, 10.0)
    path = tmp_path / "grid.csv"
    Dataset(actions, CC.forward(actions), {"source": "grid"}).save(path)
    with pytest.raises(SpecError, match="simulated robot"):
        VirtualBench(f"twin:{path}", natnet=False)


def test_target_samplers_record_their_model():
    targets = ReachableTargets(CC)
    assert targets.to_dict()["model"] == CC.to_dict()
    assert ReachableTargets(ForwardOnly()).to_dict()["model"] == "ForwardOnly"
    assert targets.sample(np.random.default_rng(0), 4).shape == (4, 3)
    assert MixedTargets(ForwardOnly()).sample(np.random.default_rng(0), 4).shape == (4, 3)


def test_natnet_tracker_names_its_server_only_once_connected():
    tracker = NatNetTracker("127.0.0.1")
    assert tracker.server is None and "server" not in tracker.describe()
    assert make_robot("cc").describe()["model"] == CC.to_dict()


# ------------------------------------------------------------------------ controllers, exports
class Lookup(Controller):
    """An open-loop controller with no forward model: the home command for every target."""

    name = "lookup"

    def __init__(self) -> None:
        self.rails = Rails(3, 10.0)

    def predict(self, targets):
        return np.zeros((len(np.atleast_2d(targets)), 3)) if np.ndim(targets) == 2 else np.zeros(3)


def test_every_controller_names_its_frame_and_says_whether_it_has_a_forward_model():
    cc = make_controller("cc")
    fb = FeedbackController(cc, jacobian_of(cc), 2)
    assert cc.frame == fb.frame == Lookup().frame == "base"
    assert cc.has_forward_model and fb.has_forward_model and not Lookup().has_forward_model
    d = np.array([[2.0, 0.0, 1.0]])
    assert_allclose(fb.jacobian(d), CC.jacobian(d)) and jacobian_of(cc)(d).shape == (1, 3, 3)
    with pytest.raises(ControllerError, match="lookup has no forward model"):
        Lookup().jacobian(d)
    with pytest.raises(ControllerError, match="feedback: lookup has no forward model"):
        jacobian_of(Lookup())


def test_a_controller_refuses_a_robot_in_another_frame():
    robot = make_robot("cc")
    robot.frame = "tracker"
    with pytest.raises(FrameError, match="robot cc measures in frame 'tracker' but controller cc works in frame 'base'"):
        make_controller("cc").check_robot(robot)


@pytest.mark.parametrize("package", ["tendonlab.control", "tendonlab.robots"])
def test_the_exported_names_resolve(package):
    module = importlib.import_module(package)
    for name in module.__all__:
        value = getattr(module, name)
        assert getattr(value, "__name__", name) == name or name.isupper(), name
    assert set(module.__all__) <= set(dir(module))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        getattr(module, "nope")


def test_lazy_exports_load_their_module_on_first_use_only():
    code = (
        "import sys\n"
        "import tendonlab.control as control, tendonlab.robots as robots\n"
        "mods = ('gymnasium', 'tendonlab.control.learned.controller', 'tendonlab.robots.twin', 'tendonlab.robots.bench')\n"
        "before = [m for m in mods if m in sys.modules]\n"
        "names = [control.AgentController.__module__, control.SupervisedController.__module__,\n"
        "         robots.DataTwin.__module__, robots.BenchRobot.__module__]\n"
        "print(before, names, [m for m in mods if m in sys.modules] == list(mods))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == (
        "[] ['tendonlab.control.rl.controller', 'tendonlab.control.learned.controller', "
        "'tendonlab.robots.twin', 'tendonlab.robots.bench'] True"
    )
