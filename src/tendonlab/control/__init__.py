"""Controllers: analytic inverse kinematics, learned models, feedback refinement, RL agents."""

from tendonlab.control.base import Controller, ControllerError, Reach
from tendonlab.control.spec import CONTROLLERS, make_controller

__all__ = ["CONTROLLERS", "Controller", "ControllerError", "Reach", "make_controller"]
