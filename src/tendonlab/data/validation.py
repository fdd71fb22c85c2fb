"""The rules every dataset obeys, checked in one place: shapes, finite values, displacements on
the rails, no action twice (:func:`validate`), and metadata that can hold the rails check
(:func:`validate_metadata`). Readers call both with their file's name and line numbers."""

from __future__ import annotations

from datetime import datetime, timezone

import numpy as np

from tendonlab.errors import DatasetError

__all__ = ["FRAMES", "MAX_CABLES", "DatasetError", "now_iso", "validate", "validate_metadata"]

#: The most cables a dataset (or a table of commands) may have.
MAX_CABLES = 12
#: The frames a dataset's tips can be in: a model's or simulation's base, or the tracker's.
FRAMES = ("base", "tracker")


def now_iso() -> str:
    """The current UTC time as ISO 8601 to the second (``2026-12-14T23:12:00+00:00``)."""
    return datetime.now(timezone.utc).replace(microsecond=0).isoformat()


def validate_metadata(metadata, *, n_cables: int | None = None, where: str = "dataset") -> None:
    """Refuse metadata that would widen, disable or contradict the rails check.

    ``max_displacement`` (mm) must be a finite number > 0, ``n_cables`` an integer from 3 to
    :data:`MAX_CABLES` equal to ``n_cables`` (the columns of the actions) where given, ``frame`` one
    of :data:`FRAMES`. Each error names ``where``, the field, the value and the limit.
    """
    if not isinstance(metadata, dict):
        raise DatasetError(f"{where}: metadata must be a mapping of names to values, got {type(metadata).__name__}")
    if "max_displacement" in metadata:
        value = metadata["max_displacement"]
        number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
        if not number or not np.isfinite(value) or value <= 0:
            raise DatasetError(f"{where}: metadata max_displacement = {value!r} must be a finite number of mm > 0")
    if "n_cables" in metadata:
        value = metadata["n_cables"]
        integer = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
        if not integer or not 3 <= value <= MAX_CABLES:
            raise DatasetError(f"{where}: metadata n_cables = {value!r} must be an integer from 3 to {MAX_CABLES}")
        if n_cables is not None and value != n_cables:
            raise DatasetError(f"{where}: metadata n_cables = {value!r}, but the actions have {n_cables} columns")
    if "frame" in metadata and metadata["frame"] not in FRAMES:
        raise DatasetError(f"{where}: metadata frame = {metadata['frame']!r} must be one of {', '.join(FRAMES)}")


def validate(
    actions: np.ndarray,
    tips: np.ndarray,
    *,
    max_displacement: float = 10.0,
    where: str = "dataset",
    line_of=lambda i: f"row {i}",
) -> None:
    """Raise :class:`DatasetError` for the first broken rule, naming ``where`` and the line."""
    if actions.ndim != 2 or actions.shape[1] < 3:
        raise DatasetError(f"{where}: actions must be (N, n_cables >= 3), got shape {actions.shape}")
    if tips.ndim != 2 or tips.shape[1] != 3 or tips.shape[0] != actions.shape[0]:
        raise DatasetError(f"{where}: tips must be (N, 3) with N = {actions.shape[0]}, got shape {tips.shape}")
    for name, values in (("displacement", actions), ("tip coordinate", tips)):
        bad = ~np.isfinite(values)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise DatasetError(f"{where}: {line_of(i)}: {name} in column {j + 1} is not a number ({values[i, j]})")
    low = actions < 0
    if low.any():
        i, j = np.argwhere(low)[0]
        raise DatasetError(f"{where}: {line_of(i)}: displacement d{j + 1} = {actions[i, j]:g} mm is negative")
    high = actions > max_displacement + 1e-9
    if high.any():
        i, j = np.argwhere(high)[0]
        raise DatasetError(
            f"{where}: {line_of(i)}: displacement d{j + 1} = {actions[i, j]:g} mm is above the "
            f"maximum {max_displacement:g} mm"
        )
    if actions.shape[0] > 1:
        # Round to a micrometre so that 0.1 + 0.2 and 0.3 count as the same action.
        key = np.round(actions, 6)
        order = np.lexsort(key.T[::-1])
        same = (key[order[1:]] == key[order[:-1]]).all(axis=1)
        if same.any():
            pairs = np.sort(np.stack([order[:-1][same], order[1:][same]], axis=1), axis=1)
            a, b = (int(v) for v in pairs[np.argmin(pairs[:, 1])])  # the repeat met first in the file
            raise DatasetError(
                f"{where}: {line_of(b)}: action {actions[b].tolist()} repeats the action of {line_of(a)}"
            )
