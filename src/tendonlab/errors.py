"""The error kinds that more than one layer raises, defined once at the bottom of the package.

Every error is a ``ValueError`` (bad input: a file, a SPEC, a target) or a ``RuntimeError``
(a device that failed: a robot, a tracker), so the CLI reports them all as one line. Each
layer re-exports the kinds it owns (``tendonlab.data.DatasetError``,
``tendonlab.robots.RobotError``, ``tendonlab.tracking.TrackerError``).
"""

from __future__ import annotations


class DatasetError(ValueError):
    """A dataset (or a file holding one, or a table of targets) that breaks the rules: names the
    file, line or row and the reason.

    Examples
    --------
    >>> from tendonlab.data import Dataset
    >>> Dataset(np.zeros((3, 3)), np.zeros((2, 3)))
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: dataset: tips must be (N, 3) with N = 3, got shape (2, 3)
    """


class SpecError(ValueError):
    """A SPEC string that names no known robot, controller or tracker, or has a bad option.

    Examples
    --------
    >>> from tendonlab.robots import make_robot
    >>> make_robot("nope")
    Traceback (most recent call last):
    ...
    tendonlab.errors.SpecError: robot SPEC 'nope': unknown kind 'nope'; known kinds: cc (...
    """


class RobotError(RuntimeError):
    """A robot that could not carry out a command (a bench fault, a lost link).

    Examples
    --------
    >>> issubclass(RobotError, RuntimeError)
    True
    """


class TrackerError(RuntimeError):
    """The tracker could not give a valid measurement (no frames, lost link, capability missing).

    Examples
    --------
    >>> issubclass(TrackerError, RuntimeError)
    True
    """


class FrameError(ValueError):
    """Two things in different frames put together (targets, a robot, a model, a controller):
    names both frames and the fix (see :mod:`tendonlab.frames`).

    Examples
    --------
    >>> from tendonlab.frames import check_frames
    >>> check_frames("tracker", "base", what="the targets are", against="robot cc measures")
    Traceback (most recent call last):
    ...
    tendonlab.errors.FrameError: the targets are in frame 'tracker' but robot cc measures in frame 'base'
    """


class TargetError(ValueError):
    """A target that may not be sent: not finite, of the wrong shape, or farther than the limit
    from the reachable workspace; names the row, the point and, for a far one, its distance and
    the limit (see :func:`tendonlab.kinematics.reachability.check_targets` and ``refuse_far``).

    Examples
    --------
    >>> issubclass(TargetError, ValueError)
    True
    """
