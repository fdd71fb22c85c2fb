"""Controllers: analytic inverse kinematics, learned models, feedback refinement, RL agents.

The main types import with the package; the learned and RL controllers load on first use
(PEP 562), like their SPEC kinds: ``import tendonlab.control`` and ``make_controller("cc")``
load neither the learned models nor gymnasium.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tendonlab._lazy import lazy_names
from tendonlab.control.analytic import AnalyticController
from tendonlab.control.base import BatchReach, Controller, ControllerError, Reach
from tendonlab.control.collect import collect
from tendonlab.control.feedback import FeedbackController
from tendonlab.control.follow import FollowResult, follow
from tendonlab.control.gate import SafetyGate
from tendonlab.control.spec import CONTROLLERS, make_controller

#: Public names that load on first use -> the module that defines them.
_LAZY = {
    "AgentController": "tendonlab.control.rl.controller",
    "SupervisedController": "tendonlab.control.learned.controller",
}

__all__ = [
    "CONTROLLERS",
    "AgentController",
    "AnalyticController",
    "BatchReach",
    "Controller",
    "ControllerError",
    "FeedbackController",
    "FollowResult",
    "Reach",
    "SafetyGate",
    "SupervisedController",
    "collect",
    "follow",
    "make_controller",
]


__getattr__, __dir__ = lazy_names(__name__, globals(), _LAZY)


if TYPE_CHECKING:  # for type checkers and IDEs: the lazy names, imported eagerly
    from tendonlab.control.learned.controller import SupervisedController
    from tendonlab.control.rl.controller import AgentController
