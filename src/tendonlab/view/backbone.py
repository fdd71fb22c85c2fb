"""Which model draws the backbone of a robot, in the frame the robot measures in.

A simulated robot draws its own model. A measured robot (a data twin, the bench) answers in the
tracker frame, so its backbone comes through a calibration: a calibration JSON the user names,
the twin's own calibration, the controller's calibrated model (``cc:CAL.json``), or a frame fit
made on the robot (:class:`FittedBackbone`, the console's "Fit frame" button). The nominal model
in the base frame would be drawn in the wrong place next to tracker-frame tips, so it is never
used for a measured robot::

    model, source = backbone_model(make_robot("sim:structure1", seed=0))
    model.backbone(np.zeros((1, 3)), points=20).shape    # (1, 20, 3) mm
"""

from __future__ import annotations

import numpy as np

from tendonlab.kinematics.base import BackboneModel
from tendonlab.kinematics.calibrated import load_calibrated_model
from tendonlab.kinematics.constant_curvature import ConstantCurvature
from tendonlab.kinematics.grid import action_grid
from tendonlab.rails import Rails
from tendonlab.robots.base import Robot

#: Points drawn along the backbone.
BACKBONE_POINTS = 24


class FittedBackbone:
    """The nominal model placed in the tracker frame by a frame fit: ``p = R @ nominal(m) + t``
    with ``m = d[cable_order]`` (a :class:`~tendonlab.control.rl.frames.FrameFit`'s rotation,
    translation and cable order; ``rms_mm`` its residual).

    Examples
    --------
    >>> fit = FittedBackbone(ConstantCurvature(), np.eye(3), np.array([0.0, 0.0, 5.0]))
    >>> float(fit.forward(np.zeros(3))[2])
    115.0
    """

    def __init__(self, nominal: ConstantCurvature, rotation, translation, cable_order=(0, 1, 2), rms_mm: float = 0.0) -> None:
        self.nominal = nominal
        self.rails: Rails = nominal.rails
        self.rotation = np.asarray(rotation, dtype=float)
        self.translation = np.asarray(translation, dtype=float)
        self.cable_order = tuple(int(k) for k in cable_order)
        self.rms_mm = float(rms_mm)

    def _place(self, points: np.ndarray) -> np.ndarray:
        return points @ self.rotation.T + self.translation

    def forward(self, d) -> np.ndarray:
        """Tips ``(N, 3)`` mm (tracker frame) of displacements ``(N, n)`` mm (robot's cable order)."""
        arr = np.asarray(d, dtype=float)
        return self._place(np.asarray(self.nominal.forward(arr[..., list(self.cable_order)])))

    def backbone(self, d, points: int = BACKBONE_POINTS) -> np.ndarray:
        """Points along the backbone ``(N, points, 3)`` mm (tracker frame) of ``(N, n)`` mm."""
        arr = np.asarray(d, dtype=float)
        return self._place(np.asarray(self.nominal.backbone(arr[..., list(self.cable_order)], points=points)))

    def jacobian(self, d) -> np.ndarray:
        """d(tip)/d(displacements) ``(N, 3, n)`` mm/mm, tracker frame, robot's cable order."""
        arr = np.atleast_2d(np.asarray(d, dtype=float))
        J = np.asarray(self.nominal.jacobian(arr[:, list(self.cable_order)]))
        out = np.empty_like(J)
        out[..., list(self.cable_order)] = J
        return self.rotation @ out

    def to_dict(self) -> dict:
        """The fit as JSON: rotation, translation (mm), cable order, residual (mm)."""
        return {
            "type": "frame fit of the nominal model",
            "rotation": self.rotation.round(6).tolist(),
            "translation_mm": self.translation.round(4).tolist(),
            "cable_order": list(self.cable_order),
            "rms_mm": round(self.rms_mm, 4),
        }


def backbone_model(robot: Robot, *, controller=None, calibration=None) -> tuple[BackboneModel | None, str]:
    """``(model, where it comes from)`` for drawing ``robot``'s backbone in ``robot.frame``.

    In order: ``calibration`` (a calibration JSON path, tracker frame), the robot's own model if it
    draws a backbone in the robot's frame, a data twin's calibration, the controller's model when
    it is a backbone model in the robot's frame (``cc:CAL.json`` on a bench). ``(None, why)``
    when none fits: the console then offers a frame fit.

    Examples
    --------
    A simulated robot draws its own model; its backbone ``(N, points, 3)`` mm:

    >>> from tendonlab.robots import make_robot
    >>> model, source = backbone_model(make_robot("sim:structure1", seed=0))
    >>> type(model).__name__, source
    ('ConstantCurvature', 'the model of sim:structure1')
    >>> model.backbone(np.zeros((1, 3)), points=20).shape
    (1, 20, 3)
    """
    if calibration is not None:
        model = load_calibrated_model(calibration)
        if robot.frame != model.frame:
            raise ValueError(
                f"calibration {calibration}: gives points in the {model.frame!r} frame; {robot.name} measures in the {robot.frame!r} frame"
            )
        return model, f"calibration {calibration}"
    own = robot.model
    if isinstance(own, BackboneModel):
        return own, f"the model of {robot.name}"
    twin_cal = getattr(robot, "calibration_model", None)
    if isinstance(twin_cal, BackboneModel):
        return twin_cal, "the twin's calibration"
    inner = getattr(controller, "inner", controller)  # a feedback controller's open-loop part
    model = getattr(inner, "model", None)
    if isinstance(model, BackboneModel) and getattr(inner, "frame", None) == robot.frame and model.rails == robot.rails:
        return model, f"the model of controller {inner.name}"
    return None, f"{robot.name} has no model in its {robot.frame!r} frame: pass a calibration or fit the frame"


def backbone_points(model: BackboneModel | None, command, points: int = BACKBONE_POINTS) -> np.ndarray | None:
    """``(points, 3)`` mm along the backbone at ``command`` ``(n,)`` mm, or None without a model.

    Examples
    --------
    >>> backbone_points(ConstantCurvature(), np.zeros(3))[-1].tolist()
    [0.0, 0.0, 110.0]
    """
    if model is None:
        return None
    out = np.asarray(model.backbone(np.asarray(command, dtype=float)[None, :], points=points), dtype=float)
    return out.reshape(-1, 3)


def workspace_points(robot: Robot, model: BackboneModel | None = None) -> np.ndarray | None:
    """Reachable tips ``(N, 3)`` mm to draw the workspace with: the robot's reachable surface,
    else ``model``'s tips on the canonical 0.5 mm grid, else None (a bench without a model).

    Examples
    --------
    >>> from tendonlab.robots import make_robot
    >>> workspace_points(make_robot("sim:structure1", seed=0)).shape
    (1261, 3)
    """
    try:
        return np.asarray(robot.reachable_surface().tips, dtype=float)
    except (RuntimeError, ValueError):
        if model is None:
            return None
        grid = action_grid(robot.n_cables, 0.5, robot.rails.max_displacement)
        return np.asarray(model.forward(grid), dtype=float)
