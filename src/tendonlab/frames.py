"""Named frames of points, and the one check that two things put together share one.

Every point in tendonlab is in a named frame: ``"base"`` (a model's or a simulated robot's: z
along the straight robot) or ``"tracker"`` (the motion-capture frame that measured robots, data
twins and calibrated models answer in). Datasets, trajectory files, calibrations and checkpoints
record theirs; robots, models and controllers say theirs in a ``frame`` attribute.

:func:`frame_of` reads the frame a thing declares, :func:`check_frames` refuses two things in
different frames with a :class:`FrameError` that names both frames and the fix. A frame that is
not known (a trajectory CSV without a metadata line) is not checked.

Examples
--------
>>> check_frames("base", "base", what="the targets are", against="robot cc measures")
>>> check_frames("tracker", "base", what="the targets are", against="robot cc measures",
...              fix="make the targets in the base frame")
Traceback (most recent call last):
...
tendonlab.errors.FrameError: the targets are in frame 'tracker' but robot cc measures in frame 'base'; make the targets in the base frame
"""

from __future__ import annotations

from tendonlab.errors import FrameError

__all__ = ["FRAMES", "FrameError", "check_frame_name", "check_frames", "frame_of"]

#: The frames points can be in: a model's or simulation's base, or the tracker's.
FRAMES = ("base", "tracker")


def check_frame_name(frame, where: str = "frame") -> str:
    """``frame`` if it is one of :data:`FRAMES`, else a :class:`FrameError` naming ``where``.

    Examples
    --------
    >>> check_frame_name("tracker", "cal.json: field 'frame'")
    'tracker'
    >>> check_frame_name("world", "cal.json: field 'frame'")
    Traceback (most recent call last):
    ...
    tendonlab.errors.FrameError: cal.json: field 'frame': 'world' is not a frame; use one of base, tracker
    """
    if not isinstance(frame, str) or frame not in FRAMES:
        raise FrameError(f"{where}: {frame!r} is not a frame; use one of {', '.join(FRAMES)}")
    return frame


def frame_of(thing, default: str | None = None) -> str | None:
    """The frame ``thing`` declares, or ``default`` when it declares none.

    ``thing``: a frame name, a metadata mapping (its ``"frame"``), an object with a ``frame``
    attribute (a robot, model or controller) or with a ``metadata`` mapping (a trajectory, a
    dataset); anything else (an array of points) declares none. Models without a ``frame``
    attribute (the nominal constant-curvature model) are in their base frame: pass
    ``default="base"`` for them.

    Examples
    --------
    >>> frame_of({"frame": "tracker"})
    'tracker'
    >>> print(frame_of(np.zeros((2, 3))))
    None
    >>> frame_of(np.zeros((2, 3)), default="base")
    'base'
    """
    if isinstance(thing, str):
        return thing
    if isinstance(thing, dict):
        value = thing.get("frame")
    else:
        value = getattr(thing, "frame", None)
        if value is None and isinstance(getattr(thing, "metadata", None), dict):
            value = thing.metadata.get("frame")
    return value if isinstance(value, str) else default


def check_frames(frame: str | None, expected: str | None, *, what: str, against: str, fix: str = "") -> None:
    """Refuse ``frame`` when it is not ``expected`` (either None: not known, not checked).

    ``what`` and ``against`` describe the two things, each with its verb (``"the targets are"``,
    ``"controller cc works"``); ``fix`` says what to do instead. Raises :class:`FrameError`:
    ``"{what} in frame 'tracker' but {against} in frame 'base'; {fix}"``.

    Examples
    --------
    >>> check_frames("base", "base", what="the targets are", against="robot cc measures")
    >>> check_frames("tracker", None, what="the targets are", against="robot cc measures")
    >>> check_frames("tracker", "base", what="the targets are", against="robot cc measures")
    Traceback (most recent call last):
    ...
    tendonlab.errors.FrameError: the targets are in frame 'tracker' but robot cc measures in frame 'base'
    """
    if frame is None or expected is None or frame == expected:
        return
    message = f"{what} in frame {frame!r} but {against} in frame {expected!r}"
    raise FrameError(f"{message}; {fix}" if fix else message)
