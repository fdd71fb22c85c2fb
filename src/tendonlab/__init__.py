"""tendonlab: a toolkit for cable-driven continuum robots.

Millimetres for lengths and displacements, radians for angles, seconds for time, at every public
function. Arrays are batch-first: actions ``(N, n_cables)``, points ``(N, 3)``.

The names below are the public API; each is imported on first use, so ``import tendonlab`` is
cheap and loads neither torch nor gymnasium::

    from tendonlab import ConstantCurvature, make_robot, make_controller, follow, circle_from_model

    circle = circle_from_model(ConstantCurvature())
    with make_robot("sim:structure1", seed=0) as robot:
        result = follow(make_controller("cc", robot=robot), robot, circle, surface="auto")
    print(result.summary()["measured_error"]["mean_mm"])
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tendonlab._lazy import lazy_names
from tendonlab._version import __version__

#: Public name -> the module that defines it (imported lazily, PEP 562).
_EXPORTS = {
    # models
    "ConstantCurvature": "tendonlab.kinematics.constant_curvature",
    "ReachableSurface": "tendonlab.kinematics.reachability",
    "Rails": "tendonlab.rails",
    "RigidTransform": "tendonlab.geometry",
    "calibrate": "tendonlab.kinematics.calibration",
    # data
    "Dataset": "tendonlab.data.dataset",
    # robots and trackers
    "Robot": "tendonlab.robots.base",
    "make_robot": "tendonlab.robots.spec",
    "make_tracker": "tendonlab.tracking.spec",
    # control
    "Controller": "tendonlab.control.base",
    "make_controller": "tendonlab.control.spec",
    "follow": "tendonlab.control.follow",
    "FollowResult": "tendonlab.control.follow",
    "collect": "tendonlab.control.collect",
    # trajectories
    "Trajectory": "tendonlab.trajectories",
    "circle_from_model": "tendonlab.trajectories",
    "circle_from_data": "tendonlab.trajectories",
    "load_trajectory": "tendonlab.trajectories",
}

__all__ = ["__version__", *sorted(_EXPORTS)]


__getattr__, __dir__ = lazy_names(__name__, globals(), _EXPORTS)


if TYPE_CHECKING:  # for type checkers and IDEs: the same names, imported eagerly
    from tendonlab.control.base import Controller
    from tendonlab.control.collect import collect
    from tendonlab.control.follow import FollowResult, follow
    from tendonlab.control.spec import make_controller
    from tendonlab.data.dataset import Dataset
    from tendonlab.geometry import RigidTransform
    from tendonlab.kinematics.calibration import calibrate
    from tendonlab.kinematics.constant_curvature import ConstantCurvature
    from tendonlab.kinematics.reachability import ReachableSurface
    from tendonlab.rails import Rails
    from tendonlab.robots.base import Robot
    from tendonlab.robots.spec import make_robot
    from tendonlab.tracking.spec import make_tracker
    from tendonlab.trajectories import Trajectory, circle_from_data, circle_from_model, load_trajectory
