"""Robots: one interface (:class:`Robot`) for simulated robots, data twins and the real bench."""

from tendonlab.rails import RailError, Rails
from tendonlab.robots.base import Robot, RobotError
from tendonlab.robots.simulated import STRUCTURES, NonIdealities, SimulatedRobot, StructurePreset
from tendonlab.robots.spec import ROBOTS, SpecError, make_robot, model_for

__all__ = [
    "ROBOTS",
    "STRUCTURES",
    "NonIdealities",
    "RailError",
    "Rails",
    "Robot",
    "RobotError",
    "SimulatedRobot",
    "SpecError",
    "StructurePreset",
    "make_robot",
    "model_for",
]
