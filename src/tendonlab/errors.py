"""The error kinds that more than one layer raises, defined once at the bottom of the package.

Every error is a ``ValueError`` (bad input: a file, a SPEC, a target) or a ``RuntimeError``
(a device that failed: a robot, a tracker), so the CLI reports them all as one line. Each
layer re-exports the kinds it owns (``tendonlab.data.DatasetError``,
``tendonlab.robots.RobotError``, ``tendonlab.tracking.TrackerError``).
"""

from __future__ import annotations


class DatasetError(ValueError):
    """A dataset (or a file holding one, or a table of targets) that breaks the rules: names the
    file, line or row and the reason."""


class SpecError(ValueError):
    """A SPEC string that names no known robot, controller or tracker, or has a bad option."""


class RobotError(RuntimeError):
    """A robot that could not carry out a command (a bench fault, a lost link)."""


class TrackerError(RuntimeError):
    """The tracker could not give a valid measurement (no frames, lost link, capability missing)."""


class FrameError(ValueError):
    """Two things in different frames put together (targets, a robot, a model, a controller):
    names both frames and the fix (see :mod:`tendonlab.frames`)."""


class TargetError(ValueError):
    """A target farther than the limit from the reachable workspace: names the row, the point,
    its distance and the limit (see :func:`tendonlab.kinematics.reachability.refuse_far`)."""
