"""The ``model:PATH`` controller: a learned model's inverse (refined) as commands.

:func:`model_controller` is the factory of the controller SPEC ``model:PATH[?refine=K]``.
"""

from __future__ import annotations

import numpy as np

from tendonlab.control.base import Controller, ControllerError
from tendonlab.control.learned.model import SupervisedModel, load_model
from tendonlab.control.learned.residual import ResidualModel
from tendonlab.kinematics.reachability import DEFAULT_MAX_DISTANCE_MM, check_targets


class SupervisedController(Controller):
    """A :class:`SupervisedModel` (or residual model) as a controller: targets ``(N, 3)`` mm ->
    commands ``(N, n)`` mm. ``max_distance`` mm: the far-target limit the safety gate applies for
    it (:class:`~tendonlab.control.gate.SafetyGate`), judged by the model's tip of its command
    (None: never refused).

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.control.learned.config import NetConfig, TrainConfig
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                              # (61, 3) mm
    >>> data = Dataset(actions, ConstantCurvature().forward(actions))     # tips (61, 3) mm, base frame
    >>> tiny = TrainConfig(inverse=NetConfig(1, 16), forward=NetConfig(1, 64, init_scale=5.0), inverse_epochs=1, val_fraction=0)
    >>> from tendonlab.control.learned.training import train_supervised
    >>> model = train_supervised(data, tiny).model
    >>> controller = SupervisedController(model, name="tiny")
    >>> target = ConstantCurvature().forward(np.array([2.0, 0.0, 0.0]))           # (3,) mm
    >>> np.round(controller.predict(target)), controller.frame      # (3,) mm, near [2, 0, 0] for so tiny a model
    (array([2., 0., 0.]), 'base')
    >>> from tendonlab.control.gate import SafetyGate
    >>> SafetyGate(controller).check_targets([0.0, 0.0, 300.0])
    Traceback (most recent call last):
    ...
    tendonlab.errors.TargetError: tiny: target row 0 [0.0, 0.0, 300.0] is ... mm from the reachable workspace (limit 10 mm); ...
    """

    def __init__(self, model: SupervisedModel | ResidualModel, *, refine: int | None = None, name: str = "model",
                 max_distance: float | None = DEFAULT_MAX_DISTANCE_MM) -> None:
        self.model = model
        self.max_distance = max_distance
        self.rails = model.rails
        self.frame = model.frame
        self.refine = refine
        self.name = name

    def predict(self, targets) -> np.ndarray:
        """Commands ``(N, n)`` mm for targets ``(N, 3)`` mm (``(3,)`` gives ``(n,)``)."""
        arr = np.asarray(targets, dtype=float)
        pts = check_targets(np.atleast_2d(arr))
        d = self.model.inverse(pts, refine=self.refine)
        return d[0] if arr.ndim == 1 else d

    def workspace(self, robot=None) -> "_LearnedReach":
        """What the model reaches, in its frame: a target's nearest reachable point is the
        model's tip of the command it gives for it (the refined inverse)."""
        return _LearnedReach(self)

    def jacobian(self, d) -> np.ndarray:
        """``(N, 3, n)`` d(tip)/d(command) of the model (mm/mm)."""
        return self.model.jacobian(d)

    def forward(self, d) -> np.ndarray:
        """The model's tips ``(N, 3)`` mm of commands ``(N, n)`` mm."""
        return self.model.forward(d)

    def frame_fix(self, frame: str | None) -> str:
        """A model for the other frame: trained on data measured in it."""
        where = "measured on the robot (tracker frame)" if frame == "tracker" else "of a model or simulated robot (base frame)"
        return f"train a model on data {where}: tendonlab train supervised --data FILE --out MODEL"


class _LearnedReach:
    """``project(points)``: the learned model's tips of its own commands, ``(N, 3)`` mm."""

    def __init__(self, controller: SupervisedController) -> None:
        self.controller = controller

    def project(self, points) -> np.ndarray:
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        return self.controller.model.inverse(pts, refine=self.controller.refine, with_tips=True)[1]


def model_controller(argument: str | None, options: dict) -> SupervisedController:
    """The controller of the SPEC ``model:PATH[?refine=K]``: ``PATH`` is a model file; ``options``
    holds the SPEC's typed ``refine`` (steps, default the model's own) and what the caller passes:
    ``nearest`` (never refuse far targets) and ``max_distance`` (mm).

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.control.learned.config import NetConfig, TrainConfig
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                              # (61, 3) mm
    >>> data = Dataset(actions, ConstantCurvature().forward(actions))     # tips (61, 3) mm, base frame
    >>> tiny = TrainConfig(inverse=NetConfig(1, 16), forward=NetConfig(1, 64, init_scale=5.0), inverse_epochs=1, val_fraction=0)
    >>> from tendonlab.control.learned.training import train_supervised
    >>> model = train_supervised(data, tiny).model
    >>> path = model.save("model.safetensors")
    >>> controller = model_controller("model.safetensors", {"refine": 5, "nearest": True})
    >>> controller.name, controller.refine, controller.max_distance, controller.rails
    ('model:model.safetensors', 5, None, Rails(n_cables=3, max_displacement=10.0))
    """
    if not argument:
        raise ControllerError("controller SPEC 'model': needs a checkpoint path, e.g. model:runs/sl/model.safetensors")
    path = argument
    refine = options.get("refine")
    max_distance = None if options.get("nearest") else options.get("max_distance", DEFAULT_MAX_DISTANCE_MM)
    return SupervisedController(load_model(path), refine=refine, name=options.get("name", f"model:{argument}"), max_distance=max_distance)
