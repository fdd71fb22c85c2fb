"""Model-based inverse kinematics as a controller: ``cc``, ``cc:CALIBRATION.json``, ``pcc`` and ``cosserat[:CALIBRATION.json]``.

``cc`` inverts the nominal constant-curvature model (base frame); ``cc:FILE`` the model calibrated
to measured data by :mod:`tendonlab.kinematics.calibration` (tracker frame), the baseline a user
would pick instead of a learned model. ``pcc`` inverts a piecewise constant-curvature model (a
multi-segment robot's own, or the nominal two-segment one) with the least total pull, or with
``pcc?direction=X,Y,Z`` the tip tangent closest in angle to that direction.
``cosserat[:FILE]`` inverts the Cosserat rod, nominal or calibrated (numerically). Targets off the model's reachable surface get the actions
of their nearest reachable point; targets farther than ``max_distance`` mm from it are refused,
naming the row, unless ``nearest=True``.
"""

from __future__ import annotations

import numpy as np

from tendonlab.control.base import Controller, ControllerError
from tendonlab.frames import frame_of
from tendonlab.kinematics import ConstantCurvature, PiecewiseConstantCurvature
from tendonlab.kinematics.base import InvertibleModel
from tendonlab.kinematics.calibrated import load_calibrated_model, model_kind
from tendonlab.kinematics.reachability import DEFAULT_MAX_DISTANCE_MM, ReachableSurface, check_targets


class AnalyticController(Controller):
    """Inverse kinematics of an invertible model (``inverse(p, on_miss="project")``, ``forward``,
    ``jacobian``): targets ``(N, 3)`` mm in ``frame`` (default the model's, base when it has
    none) -> commands ``(N, n)`` mm; ``max_distance`` mm: the far-target limit the safety gate
    applies for it (:class:`~tendonlab.control.gate.SafetyGate`; None: never). ``inverse_options``: keywords of ``model.inverse`` (e.g.
    ``{"direction": (0, 0, 1)}`` for a piecewise constant-curvature model).

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> controller = AnalyticController(ConstantCurvature())
    >>> target = controller.forward(np.array([[2.0, 0.0, 0.0]]))   # (1, 3) mm, reachable
    >>> np.round(target, 2)
    array([[  0.  ,  14.49, 108.04]])
    >>> np.round(controller.predict(target), 3)                     # (1, 3) mm
    array([[2., 0., 0.]])
    >>> controller.jacobian(np.array([[2.0, 0.0, 0.0]])).shape      # (N, 3, n) mm/mm
    (1, 3, 3)
    """

    def __init__(self, model: InvertibleModel, *, name: str = "cc", frame: str | None = None,
                 max_distance: float | None = DEFAULT_MAX_DISTANCE_MM, inverse_options: dict | None = None) -> None:
        self.model = model
        self.inverse_options = dict(inverse_options or {})
        self.rails = model.rails
        self.name = name
        self.frame = frame or frame_of(model, "base")
        self.max_distance = max_distance
        self._surf: ReachableSurface | None = None  # built on the first target off the surface

    def predict(self, targets) -> np.ndarray:
        """Commands ``(N, n)`` mm for targets ``(N, 3)`` mm (``(3,)`` gives ``(n,)``); a target off
        the surface gets the commands of its nearest reachable point."""
        arr = np.asarray(targets, dtype=float)
        pts = check_targets(np.atleast_2d(arr))
        d = self.model.inverse(pts, on_miss="project", **self.inverse_options)
        miss = np.linalg.norm(self.model.forward(d) - pts, axis=1) > 1e-6
        if miss.any():
            # Off the surface: the polished nearest reachable point (see ReachableSurface.from_model).
            d[miss] = self._surface().nearest_actions(pts[miss])
        return d[0] if arr.ndim == 1 else d

    def workspace(self, robot=None) -> "_ModelReach":
        """The model's reachable surface, in this controller's frame: a target's nearest
        reachable point is the model's tip of :meth:`predict`'s command (exact on the surface,
        the polished projection off it)."""
        return _ModelReach(self)

    def _surface(self) -> ReachableSurface:
        if self._surf is None:
            self._surf = ReachableSurface.from_model(self.model)
        return self._surf

    def forward(self, d) -> np.ndarray:
        """The model's tips ``(N, 3)`` mm of commands ``(N, n)`` mm."""
        return self.model.forward(d)

    def jacobian(self, d) -> np.ndarray:
        """``(N, 3, n)`` d(tip)/d(command) of the model (mm/mm) at commands ``(N, n)`` mm."""
        return self.model.jacobian(d)

    def frame_fix(self, frame: str | None) -> str:
        """The analytic model for the other frame: ``cc:CALIBRATION.json`` for the tracker's, ``cc`` for the base."""
        if frame == "tracker":
            return ("calibrate the model to the robot's measured data (tendonlab calibrate --data FILE --out CAL.json) "
                    "and use --controller cc:CAL.json")
        return "use --controller cc (the nominal model, base frame)"


class _ModelReach:
    """``project(points)``: the model's tips of the controller's commands, ``(N, 3)`` mm."""

    def __init__(self, controller: AnalyticController) -> None:
        self.controller = controller

    def project(self, points) -> np.ndarray:
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        return np.asarray(self.controller.model.forward(self.controller.predict(pts)), dtype=float).reshape(len(pts), 3)


def cc_controller(argument: str | None, options: dict) -> AnalyticController:
    """Factory of the controller SPEC ``cc[:CALIBRATION.json]``: no ``argument`` gives the nominal
    model (base frame, rails of ``options["robot"]`` if given, else 10 mm), a calibration JSON path
    the calibrated model (tracker frame). ``options``: ``nearest`` (never refuse far targets),
    ``max_distance`` (mm).

    Examples
    --------
    >>> from tendonlab import make_robot
    >>> controller = cc_controller(None, {"robot": make_robot("sim:structure1", seed=0)})
    >>> controller.name, controller.frame, controller.rails
    ('cc', 'base', Rails(n_cables=3, max_displacement=10.0))
    >>> cc_controller(None, {"nearest": True}).max_distance is None
    True
    """
    max_distance = None if options.get("nearest") else options.get("max_distance", DEFAULT_MAX_DISTANCE_MM)
    if argument is None:
        robot = options.get("robot")
        limit = robot.rails.max_displacement if robot is not None else 10.0
        return AnalyticController(ConstantCurvature(max_displacement=limit), name="cc", max_distance=max_distance)
    model = load_calibrated_model(argument)
    if model_kind(model) != "cc":
        raise ControllerError(f"cc:{argument}: a {model_kind(model)} calibration; use {model_kind(model)}:{argument}")
    return AnalyticController(model, name=f"cc:{argument}", max_distance=max_distance)



def pcc_controller(argument: str | None, options: dict) -> AnalyticController:
    """Factory of the controller SPEC ``pcc[?direction=X,Y,Z]``: the least-pull inverse of the
    piecewise constant-curvature model of ``options["robot"]`` when it has one
    (``sim:two-segment``), else of the nominal two-segment model on that robot's rails (base
    frame); with ``direction`` (a unit vector, base frame) the least-angle inverse instead, with
    ``taut`` (a margin, mm) the least pull among the commands that keep every cable taut.
    ``options``: ``direction``, ``taut`` (mm), ``nearest``, ``max_distance`` (mm).

    Examples
    --------
    >>> controller = pcc_controller(None, {})   # the nominal two-segment model
    >>> controller.name, controller.rails
    ('pcc', Rails(n_cables=6, max_displacement=10.0))
    >>> target = controller.forward(np.array([[2.0, 0, 0, 0, 0, 0]]))   # (1, 3) mm
    >>> np.round(controller.predict(target), 3)                         # (1, 6) mm
    array([[2., 0., 0., 0., 0., 0.]])
    >>> aimed = pcc_controller(None, {"direction": (0.0, 0.0, 1.0)})   # the least angle to z instead
    >>> d = aimed.predict(np.array([[0.0, 0.0, 104.0]]))
    >>> np.round(aimed.model.pose(d)[0, :3, 2], 6) + 0.0                  # the tip points along z
    array([0., 0., 1.])
    >>> taut = pcc_controller(None, {"taut": 0.0})   # the least pull with every cable taut
    >>> float(taut.model.slack(taut.predict(np.array([[20.0, 0.0, 100.0]]))).max())
    0.0
    """
    max_distance = None if options.get("nearest") else options.get("max_distance", DEFAULT_MAX_DISTANCE_MM)
    robot = options.get("robot")
    model = getattr(robot, "model", None)
    if not isinstance(model, PiecewiseConstantCurvature):
        model = PiecewiseConstantCurvature(max_displacement=robot.rails.max_displacement if robot is not None else 10.0)
    inverse_options = {key: options[key] for key in ("direction", "taut") if options.get(key) is not None}
    return AnalyticController(model, name="pcc", max_distance=max_distance, inverse_options=inverse_options)


def cosserat_controller(argument: str | None, options: dict) -> AnalyticController:
    """Factory of the controller SPEC ``cosserat[:CALIBRATION.json]``: the nominal Cosserat rod
    (base frame) or one calibrated by ``tendonlab calibrate --model cosserat`` (tracker frame);
    ``options`` as for :func:`cc_controller`.

    Examples
    --------
    >>> controller = cosserat_controller(None, {"nearest": True})   # loads torch
    >>> controller.name, controller.frame, controller.rails, controller.max_distance
    ('cosserat', 'base', Rails(n_cables=3, max_displacement=10.0), None)
    """
    max_distance = None if options.get("nearest") else options.get("max_distance", DEFAULT_MAX_DISTANCE_MM)
    if argument is None:
        from tendonlab.kinematics.cosserat import CosseratRod  # lazy: torch

        robot = options.get("robot")
        limit = robot.rails.max_displacement if robot is not None else 10.0
        return AnalyticController(CosseratRod(max_displacement=limit), name="cosserat", max_distance=max_distance)
    model = load_calibrated_model(argument)
    if model_kind(model) != "cosserat":
        raise ControllerError(f"cosserat:{argument}: a {model_kind(model)} calibration; use {model_kind(model)}:{argument}")
    return AnalyticController(model, name=f"cosserat:{argument}", max_distance=max_distance)
