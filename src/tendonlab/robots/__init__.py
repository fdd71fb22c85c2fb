"""Robots: one interface (:class:`Robot`) for simulated robots, data twins and the real bench.

:class:`DataTwin` and :class:`BenchRobot` load on first use (PEP 562), like their SPEC kinds:
building a simulated robot imports neither.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tendonlab._lazy import lazy_names
from tendonlab.rails import RailError, Rails
from tendonlab.robots.base import Robot, RobotError
from tendonlab.robots.simulated import MULTI_SEGMENT, PRESETS, STRUCTURES, NonIdealities, SimulatedRobot, StructurePreset
from tendonlab.robots.spec import ROBOTS, SpecError, make_robot, model_for

#: Public names that load on first use -> the module that defines them.
_LAZY = {
    "BenchRobot": "tendonlab.robots.bench",
    "DataTwin": "tendonlab.robots.twin",
}

__all__ = [
    "MULTI_SEGMENT",
    "PRESETS",
    "ROBOTS",
    "STRUCTURES",
    "BenchRobot",
    "DataTwin",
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


__getattr__, __dir__ = lazy_names(__name__, globals(), _LAZY)


if TYPE_CHECKING:  # for type checkers and IDEs: the lazy names, imported eagerly
    from tendonlab.robots.bench import BenchRobot
    from tendonlab.robots.twin import DataTwin
