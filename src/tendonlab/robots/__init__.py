"""Robots: one interface (:class:`Robot`) for simulated robots, data twins and the real bench.

:class:`DataTwin` and :class:`BenchRobot` load on first use (PEP 562), like their SPEC kinds:
building a simulated robot imports neither.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from tendonlab.rails import RailError, Rails
from tendonlab.robots.base import Robot, RobotError
from tendonlab.robots.simulated import STRUCTURES, NonIdealities, SimulatedRobot, StructurePreset
from tendonlab.robots.spec import ROBOTS, SpecError, make_robot, model_for

#: Public names that load on first use -> the module that defines them.
_LAZY = {
    "BenchRobot": "tendonlab.robots.bench",
    "DataTwin": "tendonlab.robots.twin",
}

__all__ = [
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


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'tendonlab.robots' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


if TYPE_CHECKING:  # for type checkers and IDEs: the lazy names, imported eagerly
    from tendonlab.robots.bench import BenchRobot
    from tendonlab.robots.twin import DataTwin
