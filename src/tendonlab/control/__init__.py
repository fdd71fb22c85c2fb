"""Controllers: analytic inverse kinematics, learned models, feedback refinement, RL agents."""

from tendonlab.control.base import Controller, ControllerError, Reach
from tendonlab.control.spec import controller_kinds, make_controller, register_controller_kind

__all__ = ["Controller", "ControllerError", "Reach", "controller_kinds", "make_controller", "register_controller_kind"]
