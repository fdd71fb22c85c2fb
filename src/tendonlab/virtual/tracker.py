"""A simulated motion-capture system watching a :class:`~tendonlab.robots.SimulatedRobot`: the
Motive side of the virtual bench (its NatNet server streams this tracker's frames).

It reads the robot's noise-free tip and backbone and adds its own seeded Gaussian noise and
dropouts (a marker hidden from the cameras in a frame), so it does not draw from the robot's
random generator: the robot's mechanics stay reproducible however often the tracker samples
(the virtual bench samples it at the NatNet frame rate, from another thread).
"""

from __future__ import annotations

import threading

import numpy as np

from tendonlab.kinematics.base import BackboneModel
from tendonlab.robots.simulated import SimulatedRobot
from tendonlab.tracking.base import OccludedError, Tracker, check_frames

__all__ = ["SimulatedTracker"]


class SimulatedTracker(Tracker):
    """A tracker watching ``robot``, a :class:`SimulatedRobot`, in the robot's frame.

    ``noise_std`` mm per axis (default: the robot's motion-capture noise), ``dropout`` the
    probability that a marker is occluded in a frame; ``max_frames`` frames are tried before an
    occluded tip raises :class:`OccludedError`. ``markers`` backbone markers (default the
    robot's) when the robot's model is a :class:`~tendonlab.kinematics.BackboneModel`, else none.
    ``lock``: shared with whatever moves the robot from another thread (the virtual PLC).

    Examples
    --------
    Noise-free cameras on the thesis robot: the tip ``(3,)`` mm is the robot's true tip and
    the backbone markers ``(markers, 3)`` mm end at it:

    >>> from tendonlab.robots import make_robot
    >>> robot = make_robot("sim:structure1", seed=0)
    >>> tracker = SimulatedTracker(robot, noise_std=0.0, seed=0)
    >>> _ = robot.move([2.0, 0.0, 0.0])
    >>> bool(np.allclose(tracker.measure(frames=4), robot.true_tip()))
    True
    >>> markers = tracker.measure_markers()
    >>> markers.shape, bool(np.allclose(markers[-1], robot.true_tip()))
    ((6, 3), True)
    """

    def __init__(
        self,
        robot: SimulatedRobot,
        *,
        noise_std: float | None = None,
        dropout: float = 0.0,
        seed: int | np.random.Generator | None = None,
        markers: int | None = None,
        max_frames: int = 50,
        lock: threading.RLock | None = None,
    ) -> None:
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be a probability in [0, 1), got {dropout}")
        if not isinstance(robot, SimulatedRobot):
            raise TypeError(f"a simulated tracker needs a simulated robot (with a true tip), got {type(robot).__name__}")
        self.robot = robot
        self.noise_std = float(noise_std if noise_std is not None else robot.nonideal.noise_std)
        if not self.noise_std >= 0:
            raise ValueError(f"noise_std must be >= 0 mm, got {self.noise_std}")
        self.dropout = float(dropout)
        self.markers = int(markers if markers is not None else robot.markers)
        # The protocol check is slow (tens of microseconds): once here, not in every frame.
        self._backbone: BackboneModel | None = robot.model if isinstance(robot.model, BackboneModel) else None
        self.max_frames = int(max_frames)
        self.name = f"simulated tracker on {robot.name}"
        self.frame = robot.frame
        self._rng = np.random.default_rng(seed)
        self._lock = lock or threading.RLock()

    # ----------------------------------------------------------------- what the cameras see
    def _true_markers(self, pull: np.ndarray) -> np.ndarray:
        """Noise-free markers ``(markers, 3)`` mm of the pull ``(n,)`` mm; ``(0, 3)`` without a backbone."""
        if self._backbone is None:
            return np.empty((0, 3))
        return np.asarray(self._backbone.backbone(pull, points=self.markers + 1)[1:], dtype=float)

    def sample(self, moving=None) -> tuple[np.ndarray | None, np.ndarray]:
        """One frame: ``(tip or None if occluded, markers (k, 3) with NaN rows)``, mm.

        ``moving``: a callable giving the extra pull ``(n,)`` mm of a motion in progress (or
        None when still), so frames taken during a move show the robot on its way.
        """
        with self._lock:
            # The noise-free pull the structure feels (not measure(): that would draw noise from
            # the robot's own generator).
            pull = np.asarray(self.robot.effective_pull(), dtype=float)
            extra = moving() if moving is not None else None
            if extra is not None:
                # On its way the structure feels its pull before the move plus the runners' travel
                # so far: with the bend it holds from homing that can add up to a little more than
                # the rail, so the tip comes from the robot's own rule for its pull.
                pull = np.maximum(pull + extra, 0.0)
                tip = self.robot.tip_of(pull)
            else:
                tip = np.asarray(self.robot.true_tip(), dtype=float)
            markers = self._true_markers(pull)
        rng = self._rng
        if self.noise_std:
            tip = tip + rng.normal(0.0, self.noise_std, 3)
            markers = markers + rng.normal(0.0, self.noise_std, markers.shape)
        if self.dropout:
            hidden = rng.random(len(markers)) < self.dropout
            markers = markers.copy()
            markers[hidden] = np.nan
            if rng.random() < self.dropout:
                tip = None
        return tip, markers

    def measure(self, frames: int | None = None) -> np.ndarray:
        """The tip ``(3,)`` mm: the mean of ``frames`` (default 1) frames in which it is visible,
        each with its own noise; more than ``max_frames`` occluded frames in a row raise
        :class:`OccludedError`."""
        n = 1 if frames is None else check_frames(frames, f"measure on {self.name}")
        tips, hidden = [], 0
        while len(tips) < n:
            tip, _ = self.sample()
            if tip is not None:
                tips.append(tip)
                hidden = 0
                continue
            hidden += 1
            if hidden >= self.max_frames:
                raise OccludedError(f"{self.name}: tip occluded in {self.max_frames} consecutive frames")
        return np.mean(tips, axis=0)

    def measure_markers(self) -> np.ndarray:
        """Backbone markers ``(markers, 3)`` mm of one frame, NaN rows where occluded."""
        return self.sample()[1]

    def describe(self) -> dict:
        """The tracker's metadata with its noise (mm), dropout probability and marker count."""
        return {**super().describe(), "noise_std_mm": self.noise_std, "dropout": self.dropout, "markers": self.markers}
