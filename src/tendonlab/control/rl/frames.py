"""The frame the agent acts in, and robots that measure in another one (a tracker frame).

The goal agent observes the tip-to-target error and its own displacements, not absolute
positions, so a translation of the measurement frame changes nothing; a rotation does (an
error along the tracker's x is not along the model's x), and so does the labelling of the
cables (which motor drives the model's cable 1; a swap of two cables mirrors the bends, which
no rotation can undo). For a robot with ``frame == "tracker"`` (the data twin, the bench) the
error is rotated into the model's base frame with ``R.T`` and commands are relabelled.

Both come from :func:`probe_frame`: 13 probe moves on the robot (home, one and two cables pulled
3 and 6 mm), aligned with the same commands on the nominal model for every labelling of the
cables (Kabsch, :meth:`tendonlab.geometry.RigidTransform.fit`); the labelling with the least
residual wins (equal fits, which the model's 3-fold symmetry makes come in threes, are broken
by lexicographic order). Only the rotation and the labelling are used; the residual (which also holds the
model's shape error) is reported. Probing costs 13 moves once per robot; a known calibration
can be passed instead (``AgentController(frame_fit=FrameFit(...))``).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from tendonlab.control.collect import run_actions
from tendonlab.geometry import CableOrder, RigidTransform
from tendonlab.kinematics.base import ForwardMap
from tendonlab.robots.base import Robot


def probe_commands(n_cables: int = 3, pulls=(3.0, 6.0)) -> np.ndarray:
    """Probe commands ``(1 + 2 n len(pulls), n)`` mm: home, then one and two cables pulled by each
    of ``pulls`` mm (for 3 cables and two pulls, 12 bends in 6 directions).

    Examples
    --------
    >>> commands = probe_commands()
    >>> commands.shape, commands[:3]
    ((13, 3), array([[0., 0., 0.], [3., 0., 0.], [0., 3., 3.]]))
    """
    rows = [np.zeros(n_cables)]
    for p in pulls:
        for i in range(n_cables):
            one = np.zeros(n_cables)
            one[i] = p
            rows.append(one)
            two = np.full(n_cables, p)
            two[i] = 0.0
            rows.append(two)
    return np.array(rows)


@dataclass(frozen=True)
class FrameFit:
    """``tracker = R @ model(m) + t`` with ``m = d[list(cable_order)]``: model cable ``k`` is the
    robot's cable ``cable_order[k]`` (0-based). ``rms_mm``: residual of the probe tips.

    Examples
    --------
    >>> fit = FrameFit(np.eye(3), np.array([10.0, 0.0, 0.0]), rms_mm=0.0, probes=13, cable_order=(0, 2, 1))
    >>> fit.transform.apply(np.array([[0.0, 0.0, 110.0]]))              # model tip -> tracker frame, mm
    array([[ 10.,   0., 110.]])
    >>> fit.to_model_order(np.array([1.0, 2.0, 3.0])), fit.to_robot_order(np.array([1.0, 3.0, 2.0]))
    (array([1., 3., 2.]), array([1., 2., 3.]))
    """

    rotation: np.ndarray
    translation: np.ndarray
    rms_mm: float
    probes: int
    cable_order: tuple[int, ...] = (0, 1, 2)
    order: CableOrder = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "order", CableOrder(self.cable_order))
        object.__setattr__(self, "cable_order", self.order.order)

    @property
    def transform(self) -> RigidTransform:
        """``tracker = transform.apply(model tip)``."""
        return RigidTransform(self.rotation, self.translation)

    def to_model_order(self, d: np.ndarray) -> np.ndarray:
        """Displacements ``(..., n)`` mm in the robot's cable order -> the model's."""
        return self.order.to_model(d)

    def to_robot_order(self, m: np.ndarray) -> np.ndarray:
        """Displacements ``(..., n)`` mm in the model's cable order -> the robot's."""
        return self.order.to_robot(m)

    def to_dict(self) -> dict:
        """Rotation, translation (mm), cable order, residual (mm) and probe count, JSON-ready."""
        return {
            "rotation": self.rotation.round(6).tolist(),
            "translation_mm": self.translation.round(4).tolist(),
            "cable_order": list(self.cable_order),
            "rms_mm": round(self.rms_mm, 4),
            "probes": self.probes,
        }


def fit_frame(base_points, tracker_points, cable_order=(0, 1, 2)) -> FrameFit:
    """Rigid transform base -> tracker from matched points ``(N, 3)`` mm (N >= 3, not collinear).

    Examples
    --------
    >>> R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])   # 90 degrees about z
    >>> base = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> fit = fit_frame(base, base @ R.T + [10.0, 0.0, 0.0])
    >>> bool(np.allclose(fit.rotation, R)), np.round(fit.translation, 6) + 0.0, round(fit.rms_mm, 6), fit.probes
    (True, array([10.,  0.,  0.]), 0.0, 4)
    """
    T = RigidTransform.fit(base_points, tracker_points)
    return FrameFit(T.rotation, T.translation, T.rms(base_points, tracker_points), len(np.asarray(base_points)), tuple(int(k) for k in cable_order))


def probe_frame(robot: Robot, model: ForwardMap, commands=None) -> FrameFit:
    """Move ``robot`` through probe commands (homing before each, Algorithm 6) and fit the frame
    and the cable labelling (every permutation of the cables; the least residual wins).

    ``model``: the map the agent acts in (base frame); ``commands``: ``(M, n)`` mm, default
    :func:`probe_commands`.

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, make_robot
    >>> fit = probe_frame(make_robot("cc"), ConstantCurvature())          # a base-frame robot: identity
    >>> bool(np.allclose(fit.rotation, np.eye(3))), fit.cable_order, round(fit.rms_mm, 6), fit.probes
    (True, (0, 1, 2), 0.0, 13)
    """
    commands = probe_commands(robot.n_cables) if commands is None else np.asarray(commands, dtype=float)
    measured = run_actions(robot, commands, home_each=True)
    robot.home()
    fits = [
        fit_frame(np.asarray(model.forward(commands[:, list(order)]), dtype=float), measured, order)
        for order in itertools.permutations(range(robot.n_cables))
    ]
    # The nominal model is 3-fold symmetric: a cyclic relabelling fits exactly as well (with R
    # turned 120 degrees about z). Among equal fits take the first labelling in lexicographic
    # order, so the choice is deterministic.
    best = min(f.rms_mm for f in fits)
    return next(f for f in fits if f.rms_mm <= best * (1 + 1e-6) + 1e-9)
