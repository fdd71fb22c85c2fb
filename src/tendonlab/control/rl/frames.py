"""The frame the agent acts in, and robots that measure in another one (a tracker frame).

The goal agent observes the tip-to-target error and its own displacements, not absolute
positions, so a translation of the measurement frame changes nothing; a rotation does (an
error along the tracker's x is not along the model's x), and so does the labelling of the
cables (which motor drives the model's cable 1; a swap of two cables mirrors the bends, which
no rotation can undo). For a robot with ``frame == "tracker"`` (the data twin, the bench) the
error is rotated into the model's base frame with ``R.T`` and commands are relabelled.

Both come from :func:`probe_frame`: 13 probe moves on the robot (home, one and two cables pulled
3 and 6 mm), aligned with the same commands on the nominal model for every labelling of the
cables (Kabsch, ``scipy.spatial.transform.Rotation.align_vectors``); the labelling with the least
residual wins (equal fits, which the model's 3-fold symmetry makes come in threes, are broken
by lexicographic order). Only the rotation and the labelling are used; the residual (which also holds the
model's shape error) is reported. Probing costs 13 moves once per robot; a known calibration
can be passed instead (``AgentController(frame=FrameFit(...))``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


#: Probe commands (mm): home, then one and two cables pulled 3 and 6 mm (12 bends in 6 directions).
def probe_commands(n_cables: int = 3, pulls=(3.0, 6.0)) -> np.ndarray:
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
    robot's cable ``cable_order[k]`` (0-based). ``rms_mm``: residual of the probe tips."""

    rotation: np.ndarray
    translation: np.ndarray
    rms_mm: float
    probes: int
    cable_order: tuple[int, ...] = (0, 1, 2)

    def to_model_order(self, d: np.ndarray) -> np.ndarray:
        return np.asarray(d)[..., list(self.cable_order)]

    def to_robot_order(self, m: np.ndarray) -> np.ndarray:
        return np.asarray(m)[..., np.argsort(self.cable_order)]

    def to_dict(self) -> dict:
        return {
            "rotation": self.rotation.round(6).tolist(),
            "translation_mm": self.translation.round(4).tolist(),
            "cable_order": list(self.cable_order),
            "rms_mm": round(self.rms_mm, 4),
            "probes": self.probes,
        }


def fit_frame(base_points, tracker_points, cable_order=(0, 1, 2)) -> FrameFit:
    """Rigid transform base -> tracker from matched points ``(N, 3)`` mm (N >= 3, not collinear)."""
    from scipy.spatial.transform import Rotation

    a = np.asarray(base_points, dtype=float)
    b = np.asarray(tracker_points, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3 or len(a) < 3:
        raise ValueError(f"frame fit needs two matching (N >= 3, 3) point sets, got {a.shape} and {b.shape}")
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    rot, _ = Rotation.align_vectors(b - cb, a - ca)
    R = rot.as_matrix()
    t = cb - R @ ca
    rms = float(np.sqrt(np.mean(np.sum((a @ R.T + t - b) ** 2, axis=1))))
    return FrameFit(R, t, rms, len(a), tuple(int(k) for k in cable_order))


def probe_frame(robot, model, commands=None) -> FrameFit:
    """Move ``robot`` through probe commands (homing before each, Algorithm 6) and fit the frame
    and the cable labelling (every permutation of the cables; the least residual wins)."""
    import itertools

    from tendonlab.control.collect import run_actions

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
