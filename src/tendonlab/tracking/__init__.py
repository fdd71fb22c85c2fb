"""Motion capture: the :class:`Tracker` interface, OptiTrack over NatNet, and a simulated tracker."""

from tendonlab.tracking.base import OccludedError, StaleFrameError, Tracker, TrackerError
from tendonlab.tracking.simulated import SimulatedTracker
from tendonlab.tracking.spec import TRACKERS, make_tracker

__all__ = [
    "OccludedError",
    "SimulatedTracker",
    "StaleFrameError",
    "TRACKERS",
    "Tracker",
    "TrackerError",
    "make_tracker",
]
