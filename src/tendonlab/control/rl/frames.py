"""The frame the agent acts in, and robots that measure in another one (a tracker frame).

The goal agent observes the tip-to-target error and its own displacements, not absolute
positions, so a translation of the measurement frame changes nothing; a rotation does (an
error along the tracker's x is not along the model's x). For a robot with ``frame ==
"tracker"`` (the data twin, the bench) the error is rotated into the model's base frame with
``R_base_to_tracker.T``. ``R`` comes either from a calibration the user has (``frame_rotation=``),
or from :func:`probe_frame`: a few probe moves on the robot, aligned with the same commands on the
model (Kabsch, ``scipy.spatial.transform.Rotation.align_vectors``). Only the rotation is used.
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
    """``tracker = R @ base + t``; ``rms_mm``: residual of the probe tips after the fit."""

    rotation: np.ndarray
    translation: np.ndarray
    rms_mm: float
    probes: int

    def to_dict(self) -> dict:
        return {
            "rotation": self.rotation.round(6).tolist(),
            "translation_mm": self.translation.round(4).tolist(),
            "rms_mm": round(self.rms_mm, 4),
            "probes": self.probes,
        }


def fit_frame(base_points, tracker_points) -> FrameFit:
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
    return FrameFit(R, t, rms, len(a))


def probe_frame(robot, model, commands=None) -> FrameFit:
    """Move ``robot`` through probe commands (homing before each, Algorithm 6) and fit the frame."""
    from tendonlab.robots.base import run_actions

    commands = probe_commands(robot.n_cables) if commands is None else np.asarray(commands, dtype=float)
    measured = run_actions(robot, commands, home_each=True)
    robot.home()
    return fit_frame(np.asarray(model.forward(commands), dtype=float), measured)
