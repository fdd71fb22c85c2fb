"""Motion capture: the :class:`Tracker` interface and OptiTrack over NatNet. The simulated tracker
that watches a simulated robot is :class:`tendonlab.virtual.tracker.SimulatedTracker`."""

from tendonlab.tracking.base import OccludedError, StaleFrameError, Tracker, TrackerError
from tendonlab.tracking.spec import TRACKERS, make_tracker

__all__ = [
    "OccludedError",
    "StaleFrameError",
    "TRACKERS",
    "Tracker",
    "TrackerError",
    "make_tracker",
]
