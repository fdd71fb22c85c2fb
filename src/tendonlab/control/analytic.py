"""Analytic inverse kinematics as a controller: ``cc`` and ``cc:CALIBRATION.json``.

``cc`` inverts the nominal constant-curvature model (base frame); ``cc:FILE`` the model calibrated
to measured data by :mod:`tendonlab.kinematics.calibration` (tracker frame), the baseline a user
would pick instead of a learned model. Targets off the model's reachable surface get the actions
of their nearest reachable point; targets farther than ``max_distance`` mm from it are refused,
naming the row, unless ``nearest=True``.
"""

from __future__ import annotations

import numpy as np

from tendonlab.control.base import Controller, ControllerError

#: Targets farther than this from the reachable workspace are refused by default (mm).
DEFAULT_MAX_DISTANCE = 10.0


def refuse_far(targets: np.ndarray, reached: np.ndarray, max_distance: float | None, name: str) -> None:
    """Raise naming the first target whose nearest reachable point is farther than ``max_distance``."""
    if max_distance is None:
        return
    miss = np.linalg.norm(np.atleast_2d(reached) - np.atleast_2d(targets), axis=1)
    far = miss > max_distance
    if far.any():
        row = int(np.argmax(far))
        raise ControllerError(
            f"{name}: target row {row} {np.atleast_2d(targets)[row].round(3).tolist()} is {miss[row]:.2f} mm from the "
            f"reachable workspace (limit {max_distance:g} mm); use the nearest-reachable option to aim at its projection"
        )


class AnalyticController(Controller):
    """Inverse kinematics of a model with ``inverse(p, on_miss="project")``, ``forward``, ``jacobian``."""

    def __init__(self, model, *, name: str = "cc", frame: str = "base", max_distance: float | None = DEFAULT_MAX_DISTANCE) -> None:
        self.model = model
        self.rails = model.rails
        self.name = name
        self.frame = frame
        self.max_distance = max_distance

    def predict(self, targets) -> np.ndarray:
        from tendonlab.kinematics.reachability import check_targets

        arr = np.asarray(targets, dtype=float)
        pts = check_targets(np.atleast_2d(arr))
        d = self.model.inverse(pts, on_miss="project")
        miss = np.linalg.norm(self.model.forward(d) - pts, axis=1) > 1e-6
        if miss.any():
            # Off the surface: the polished nearest reachable point (see ReachableSurface.from_model).
            d[miss] = self._surface().nearest_actions(pts[miss])
        refuse_far(pts, self.model.forward(d), self.max_distance, self.name)
        return d[0] if arr.ndim == 1 else d

    def _surface(self):
        if getattr(self, "_surf", None) is None:
            from tendonlab.kinematics.reachability import ReachableSurface

            self._surf = ReachableSurface.from_model(self.model)
        return self._surf

    def forward(self, d) -> np.ndarray:
        return self.model.forward(d)

    def jacobian(self, d) -> np.ndarray:
        return self.model.jacobian(d)

    def check_robot(self, robot) -> None:
        super().check_robot(robot)
        if getattr(robot, "frame", self.frame) != self.frame:
            raise ControllerError(
                f"{self.name} works in the {self.frame!r} frame; {robot.name} measures in the {robot.frame!r} frame "
                "(use cc:CALIBRATION.json, calibrated to the robot's data, for a measured robot)"
            )


def _cc_kind(argument: str | None, options: dict) -> Controller:
    max_distance = None if options.get("nearest") else options.get("max_distance", DEFAULT_MAX_DISTANCE)
    if argument is None:
        from tendonlab.kinematics import ConstantCurvature

        robot = options.get("robot")
        limit = robot.rails.max_displacement if robot is not None else 10.0
        return AnalyticController(ConstantCurvature(max_displacement=limit), name="cc", frame="base", max_distance=max_distance)
    from tendonlab.kinematics.calibrated import load_calibrated_model

    model = load_calibrated_model(argument)
    return AnalyticController(model, name=f"cc:{argument}", frame="tracker", max_distance=max_distance)

