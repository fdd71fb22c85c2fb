"""The Tracker interface: where the motion-capture system sees the tip (and the backbone).

A tracker reports, in its own frame (``frame = "tracker"``), in mm:

* :meth:`Tracker.measure`: the tip ``(3,)``, the mean of ``frames`` frames taken after the call
  began (a stale frame would show the robot before it moved); an occluded tip raises
  :class:`OccludedError`, it is never returned as a number;
* :meth:`Tracker.measure_markers`: ``(k, 3)`` markers along the backbone, base to tip, with a
  NaN row for each occluded marker.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from tendonlab.errors import TrackerError


def check_frames(frames, what: str) -> int:
    """``frames``, the number of frames one measurement averages, as an ``int >= 1``; anything else
    (0, a fraction, NaN, a bool) raises ``ValueError`` naming ``what``, the value and the limit.

    Examples
    --------
    >>> check_frames(8, "measure on sim:structure1")
    8
    >>> check_frames(0.5, "measure on sim:structure1")
    Traceback (most recent call last):
    ...
    ValueError: measure on sim:structure1: frames must be a whole number of frames >= 1, got 0.5
    """
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
        raise ValueError(f"{what}: frames must be a whole number of frames >= 1, got {frames!r}")
    return int(frames)


class OccludedError(TrackerError):
    """The tracked tip was occluded in every fresh frame until the timeout.

    Examples
    --------
    A simulated tracker whose cameras lose the tip in almost every frame:

    >>> from tendonlab.robots import make_robot
    >>> from tendonlab.virtual.tracker import SimulatedTracker
    >>> tracker = SimulatedTracker(make_robot("sim:structure1", seed=0), dropout=0.99, max_frames=3, seed=0)
    >>> tracker.measure()
    Traceback (most recent call last):
    ...
    tendonlab.tracking.base.OccludedError: simulated tracker on sim:structure1: tip occluded in 3 consecutive frames
    """


class StaleFrameError(TrackerError):
    """No frame newer than the request arrived in time (the stream stopped or stalled).

    Examples
    --------
    A NatNet stream on loopback that stops after the first measurement:

    >>> from tendonlab.tracking.natnet import NatNetTracker
    >>> from tendonlab.virtual.natnet_server import NatNetServer
    >>> server = NatNetServer(lambda: (np.array([0.0, 0.0, 110.0]), np.empty((0, 3)))).start()
    >>> tracker = NatNetTracker(port=server.port, timeout=0.2, reconnects=0)
    >>> tracker.connect()
    >>> tracker.measure().round(3).tolist()
    [0.0, 0.0, 110.0]
    >>> server.stop()
    >>> tracker.measure()
    Traceback (most recent call last):
    ...
    tendonlab.tracking.base.StaleFrameError: natnet:127.0.0.1:...: no new NatNet frame within 0.2 s (last frame ...)
    >>> tracker.close()
    """


class Tracker(ABC):
    """Base class of every tracker: implement :meth:`measure` (and :meth:`measure_markers` if it
    tracks the backbone); ``frame`` names the frame of the points, ``name`` the tracker in
    messages. Use it as a context manager (:meth:`connect` / :meth:`close`).

    ``noise_std``: the per-axis standard deviation (mm) of the tip in one frame, None when not
    known; a measurement of ``frames`` independent frames has ``noise_std / sqrt(frames)``.

    Examples
    --------
    A tracker that always sees the tip at the same point:

    >>> class Fixed(Tracker):
    ...     name = "fixed"
    ...     def measure(self, frames=None):
    ...         return np.array([0.0, 0.0, 110.0])
    >>> with Fixed() as tracker:
    ...     print(tracker.measure().tolist(), tracker.default_frames, tracker.describe())
    [0.0, 0.0, 110.0] 1 {'tracker': 'fixed', 'frame': 'tracker', 'noise_std_mm': None}
    """

    frame = "tracker"
    name = "tracker"
    #: The number of the newest frame the last :meth:`measure` used (None: the tracker does not
    #: number its frames, or nothing was measured yet); collections record it per row.
    frame_number: int | None = None
    noise_std: float | None = None

    @property
    def default_frames(self) -> int:
        """Frames :meth:`measure` averages when not told (1; NatNet: its ``average``)."""
        return 1

    def connect(self) -> None:
        """Open the link to the motion-capture system (a no-op for simulated trackers)."""

    def close(self) -> None:
        """Close the link."""

    def __enter__(self) -> "Tracker":
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @abstractmethod
    def measure(self, frames: int | None = None) -> np.ndarray:
        """Tip position ``(3,)`` mm: the mean of ``frames`` fresh frames (None:
        :attr:`default_frames`); raises :class:`OccludedError` if hidden."""

    def measure_markers(self) -> np.ndarray:
        """Backbone markers ``(k, 3)`` mm, base to tip; NaN rows are occluded markers."""
        raise TrackerError(f"{self.name} tracks no backbone markers")

    def describe(self) -> dict:
        """Metadata that identifies this tracker in a dataset or a report."""
        return {"tracker": self.name, "frame": self.frame, "noise_std_mm": self.noise_std}
