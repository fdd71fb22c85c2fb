"""A constant-curvature model calibrated to a robot: re-labelled cables, placed in the tracker frame.

:class:`CalibratedModel` composes the nominal :class:`~tendonlab.kinematics.ConstantCurvature`
(fitted length, cable radius and phi offset) with a cable mapping (:class:`~tendonlab.geometry.
CableOrder`) and the rigid transform ``T_tracker_base`` (:class:`~tendonlab.geometry.RigidTransform`),
and offers the same interface (``rails``, ``forward``, ``jacobian``, ``inverse``, ``backbone``,
``pose``, ``canonical``, ``to_dict``) in the tracker frame. It is what the robot and controller
SPEC ``cc:CALIBRATION.json`` loads (:func:`load_calibrated_model`); the fit that makes one is
:func:`tendonlab.kinematics.calibration.calibrate`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from tendonlab.frames import check_frame_name
from tendonlab.geometry import CableOrder, RigidTransform
from tendonlab.kinematics.base import WorkspaceError
from tendonlab.kinematics.constant_curvature import ConstantCurvature
from tendonlab.rails import Rails
from tendonlab.reading import read_capped

__all__ = ["CalibratedModel", "CalibrationError", "load_calibrated_model", "model_kind", "swing_twist"]


class CalibrationError(ValueError):
    """A calibration that cannot be made or a calibration file that cannot be read.

    Examples
    --------
    >>> load_calibrated_model("missing.json")
    Traceback (most recent call last):
    ...
    tendonlab.kinematics.calibrated.CalibrationError: missing.json: no such calibration file
    """


# ------------------------------------------------------------------------------- geometry
def swing_twist(R: np.ndarray) -> tuple[np.ndarray, float]:
    """Split ``R = swing @ Rz(twist)``: ``swing`` is the smallest rotation taking z to ``R @ z``.

    Examples
    --------
    >>> c, s = np.cos(0.3), np.sin(0.3)
    >>> swing, twist = swing_twist(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
    >>> np.round(swing, 6).tolist(), round(twist, 6)
    ([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], 0.3)
    """
    axis = R[:, 2]
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, axis)
    s, c = np.linalg.norm(v), float(axis @ z)
    if s < 1e-12:
        swing = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        k = v / s
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        swing = np.eye(3) + s * K + (1 - c) * (K @ K)  # Rodrigues
    rest = swing.T @ R  # a rotation about z
    twist = math.atan2(rest[1, 0], rest[0, 0])
    return swing, twist


# ------------------------------------------------------------------------- calibrated model
@dataclass(frozen=True)
class CalibratedModel:
    """The constant-curvature model (or a Cosserat rod), re-labelled and placed in the tracker frame.

    ``model``: base-frame :class:`ConstantCurvature` with the fitted length, cable radius and phi
    offset, or a calibrated :class:`~tendonlab.kinematics.cosserat.CosseratRod`. ``cable_order[k]``: the data column (0-based) that drives model cable ``k + 1``.
    ``rotation`` ``(3, 3)`` and ``translation`` ``(3,)`` mm: ``p_tracker = R @ p_base + t``.

    Every method takes displacements in the *data's* column order (mm) and gives points in the
    tracker frame (mm), batch-first like the nominal model.

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> cal = CalibratedModel(ConstantCurvature(), cable_order=(0, 1, 2), rotation=np.eye(3), translation=np.array([0.0, 0.0, 10.0]))
    >>> cal.forward([[0.0, 0.0, 0.0]]).round(3)
    array([[  0.,   0., 120.]])
    >>> cal.frame
    'tracker'
    """

    model: ConstantCurvature
    rotation: np.ndarray
    translation: np.ndarray
    cable_order: tuple[int, ...]
    frame: str = "tracker"
    slack: tuple[float, ...] | None = None
    rails: Rails = field(init=False, repr=False, compare=False)
    transform: RigidTransform = field(init=False, repr=False, compare=False)
    order: CableOrder = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        R = np.asarray(self.rotation, dtype=float)
        t = np.asarray(self.translation, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise CalibrationError(f"rotation must be a proper 3x3 rotation matrix, got {R.tolist()}")
        if t.shape != (3,) or not np.isfinite(t).all():
            raise CalibrationError(f"translation must be 3 finite mm, got {t.tolist()}")
        order = tuple(int(k) for k in self.cable_order)
        if sorted(order) != list(range(self.model.n_cables)):
            raise CalibrationError(
                f"cable_order {list(order)} is not an ordering of the {self.model.n_cables} data columns 0..{self.model.n_cables - 1}"
            )
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "cable_order", order)
        object.__setattr__(self, "rails", self.model.rails)
        object.__setattr__(self, "transform", RigidTransform(R, t))
        object.__setattr__(self, "order", CableOrder(order))
        if self.slack is not None:
            slack = tuple(float(v) for v in self.slack)
            if len(slack) != self.model.n_cables or not all(0.0 <= v < self.model.max_displacement for v in slack):
                raise CalibrationError(
                    f"slack must be {self.model.n_cables} values in [0, {self.model.max_displacement:g}) mm, got {list(self.slack)}"
                )
            object.__setattr__(self, "slack", slack if any(slack) else None)

    # ------------------------------------------------------------------ frames and orders
    @property
    def n_cables(self) -> int:
        """Number of cables (the nominal model's)."""
        return self.model.n_cables

    def to_model_order(self, d) -> np.ndarray:
        """Displacements in data column order -> in model cable order (same shape)."""
        return self.order.to_model(d)

    def to_data_order(self, m) -> np.ndarray:
        """Displacements in model cable order -> in data column order (same shape)."""
        return self.order.to_robot(m)

    def to_tracker(self, p_base) -> np.ndarray:
        """Points ``(..., 3)`` in the base frame -> tracker frame (mm)."""
        return self.transform.apply(p_base)

    def to_base(self, p_tracker) -> np.ndarray:
        """Points ``(..., 3)`` in the tracker frame -> base frame (mm)."""
        return self.transform.apply_inverse(p_tracker)

    @property
    def T_tracker_base(self) -> np.ndarray:
        """``(4, 4)`` homogeneous transform from the base frame to the tracker frame."""
        return self.transform.matrix

    # --------------------------------------------------------------- the model interface
    def effective(self, d) -> np.ndarray:
        """The pull that acts, in model cable order: ``max(d - slack, 0)`` reordered (mm)."""
        arr = np.asarray(d, dtype=float)
        if self.slack is not None:
            arr = np.maximum(arr - np.asarray(self.slack), 0.0)
        return self.to_model_order(arr)

    def forward(self, d, *, extrapolate: bool = False) -> np.ndarray:
        """Tip in the tracker frame: ``(N, n)`` mm (data order) -> ``(N, 3)`` mm; off the rails a
        RailError unless ``extrapolate`` (:meth:`ConstantCurvature.forward`)."""
        return self.to_tracker(self.model.forward(self.effective(d), extrapolate=extrapolate))

    def jacobian(self, d, *, extrapolate: bool = False) -> np.ndarray:
        """d(tip, tracker frame)/d(displacements, data order): ``(N, n)`` -> ``(N, 3, n)``.

        Inside a cable's slack its column is zero (the one-sided derivative from above elsewhere).
        Off the rails a RailError unless ``extrapolate``.
        """
        J = self.model.jacobian(self.effective(d), extrapolate=extrapolate)  # (..., 3, n) in model order
        J = self.order.jacobian_to_robot(np.einsum("ij,...jk->...ik", self.rotation, J))
        if self.slack is not None:
            J = J * (np.asarray(d, dtype=float) > np.asarray(self.slack))[..., None, :]
        return J

    def backbone(self, d, points: int = 20) -> np.ndarray:
        """Points along the arc, tracker frame: ``(N, n)`` mm -> ``(N, points, 3)`` mm."""
        return self.to_tracker(self.model.backbone(self.effective(d), points=points))

    def pose(self, d) -> np.ndarray:
        """``T_tracker_tip``: ``(N, n)`` mm -> ``(N, 4, 4)``."""
        return self.T_tracker_base @ self.model.pose(self.effective(d))

    def canonical(self, d) -> np.ndarray:
        """The same bend with the smallest displacement at zero."""
        return self.model.canonical(d)

    def inverse(self, p, *, tol: float = 1e-3, on_miss: str = "raise") -> np.ndarray:
        """Canonical displacements (data order, mm) whose tip reaches ``p`` ``(N, 3)`` (tracker frame).

        Same contract as :meth:`ConstantCurvature.inverse`: points off the reachable surface by
        more than ``tol`` mm or beyond the rails raise :class:`~tendonlab.kinematics.WorkspaceError`
        with ``on_miss="raise"``, or give the nearest reachable point's actions with ``"project"``.
        """
        if self.slack is None:
            return self.to_data_order(self.model.inverse(self.to_base(p), tol=tol, on_miss=on_miss))
        # With slack, a cable that acts needs its slack on top; one that does not stays at 0.
        slack = np.asarray(self.slack)
        q = self.to_base(p)
        m = self.to_data_order(self.model.inverse(q, tol=tol, on_miss=on_miss))
        d = np.where(m > 0, m + slack, 0.0)
        limit = self.model.max_displacement
        over = d > limit + 1e-9
        if not over.any():
            return d
        if on_miss == "raise":
            row, col = (int(v) for v in np.argwhere(np.atleast_2d(over))[0])
            value = np.atleast_2d(d)[row, col]
            raise WorkspaceError(
                f"tip position row {row} needs {value:.3f} mm on cable {col + 1} (with its "
                f"{slack[col]:.3f} mm slack), above the rail maximum {limit:g} mm"
            )
        # Projection: onto the rail shortened by the largest slack (conservative by at most that).
        limited = replace(self.model, max_displacement=limit - float(slack.max()))
        rows = np.atleast_2d(over).any(axis=1)
        d2 = np.atleast_2d(d)
        m2 = self.to_data_order(limited.inverse(np.atleast_2d(q)[rows], tol=tol, on_miss="project"))
        d2[rows] = np.where(m2 > 0, m2 + slack, 0.0)
        return d2[0] if d.ndim == 1 else d2

    # --------------------------------------------------------------------- persistence
    @property
    def phi_offset(self) -> float:
        """The fitted bending-plane offset (rad): the nominal model's ``cable_angle_offset`` (a
        Cosserat rod's: the angle of its first tendon less the nominal pi/2)."""
        if hasattr(self.model, "cable_angle_offset"):
            return float(self.model.cable_angle_offset)
        x, y = self.model.segments[0].offsets()[0]
        return math.remainder(math.atan2(y, x) - math.pi / 2, 2 * math.pi)

    def to_dict(self) -> dict:
        """Model, cable order, rotation, translation (mm) and slack (mm), with their meanings; JSON-ready."""
        return {
            "type": "CalibratedModel",
            "frame": self.frame,
            "model": self.model.to_dict(),
            "cable_order": list(self.cable_order),
            "cable_order_meaning": "model cable k+1 is driven by data column cable_order[k]+1",
            "rotation": self.rotation.tolist(),
            "translation_mm": self.translation.tolist(),
            "transform_meaning": "p_tracker = rotation @ p_base + translation_mm",
            "slack_mm": None if self.slack is None else list(self.slack),
            "slack_meaning": "per data column: pull that does not act yet; effective pull = max(d - slack, 0)",
        }

    @classmethod
    def from_dict(cls, data: dict, *, where: str = "calibration") -> "CalibratedModel":
        """The model that :meth:`to_dict` wrote; :class:`CalibrationError` naming ``where`` and the field."""
        try:
            m = data["model"]
            n, order = m["n_cables"] if "n_cables" in m else _cables_of(m), data["cable_order"]
            if not isinstance(n, int) or isinstance(n, bool) or not isinstance(order, list) or not 3 <= n == len(order):
                raise CalibrationError(
                    f"field 'model.n_cables': {n!r} must be an integer >= 3 equal to the number of "
                    f"'cable_order' entries ({len(order) if isinstance(order, list) else order!r})"
                )
            kind = m.get("type", "ConstantCurvature")
            if kind == "CosseratRod":
                from tendonlab.kinematics.cosserat import CosseratRod  # lazy: torch

                model = CosseratRod.from_dict(m)
            elif kind == "ConstantCurvature":
                model = ConstantCurvature(
                    n_cables=n,
                    cable_radius=float(m["cable_radius"]),
                    length=float(m["length"]),
                    max_displacement=float(m["max_displacement"]),
                    cable_angle_offset=float(m["cable_angle_offset"]),
                )
            else:
                raise CalibrationError(f"field 'model.type': {kind!r} is not 'ConstantCurvature' or 'CosseratRod'")
            return cls(
                model,
                np.asarray(data["rotation"], dtype=float),
                np.asarray(data["translation_mm"], dtype=float),
                tuple(data["cable_order"]),
                frame=check_frame_name(data.get("frame", "tracker"), "field 'frame'"),
                slack=data.get("slack_mm"),
            )
        except KeyError as exc:
            raise CalibrationError(f"{where}: missing field {exc.args[0]!r}") from None
        except (TypeError, ValueError, OverflowError) as exc:
            raise CalibrationError(f"{where}: {exc}") from None


def _cables_of(model: dict):
    """The tendon count of a stored Cosserat rod (its segments' ``n_tendons``), else None."""
    segs = model.get("segments")
    if isinstance(segs, list) and all(isinstance(s, dict) and isinstance(s.get("n_tendons"), int) for s in segs):
        return sum(s["n_tendons"] for s in segs)
    return None


def model_kind(model) -> str:
    """``"cc"`` or ``"cosserat"``: the kind of a calibrated model's base-frame model.

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> cal = CalibratedModel(ConstantCurvature(), cable_order=(0, 1, 2), rotation=np.eye(3), translation=np.zeros(3))
    >>> model_kind(cal)
    'cc'
    """
    return "cosserat" if type(model.model).__name__ == "CosseratRod" else "cc"


def load_calibrated_model(path) -> CalibratedModel:
    """The :class:`CalibratedModel` of a calibration JSON written by :meth:`Calibration.save`.

    Examples
    --------
    >>> from tendonlab.data import Dataset
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> from tendonlab.kinematics.calibration import calibrate
    >>> from tendonlab.kinematics.grid import action_grid
    >>> d = action_grid(3, 10.0)
    >>> data = Dataset(d, ConstantCurvature().forward(d) + [1.0, 2.0, 3.0], {"frame": "tracker"})
    >>> path = calibrate(data).save("cal.json")
    >>> model = load_calibrated_model(path)
    >>> model.forward([[0.0, 0.0, 0.0]]).round(2)
    array([[  1.,   2., 113.]])
    """
    path = Path(path)
    if not path.exists():
        raise CalibrationError(f"{path}: no such calibration file")
    try:
        data = json.loads(read_capped(path, what="calibration", error=CalibrationError).decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: not valid JSON ({exc}; a calibration is a UTF-8 JSON file)") from None
    if not isinstance(data, dict) or "calibrated_model" not in data:
        raise CalibrationError(f"{path}: not a tendonlab calibration (no 'calibrated_model' field)")
    return CalibratedModel.from_dict(data["calibrated_model"], where=str(path))
