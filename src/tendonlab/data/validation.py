"""The rules every dataset obeys, checked in one place: shapes, finite values, displacements on
the rails, no action twice (:func:`validate`), and metadata that can hold the rails check
(:func:`validate_metadata`). Readers call both with their file's name and line numbers."""

from __future__ import annotations

import re
from datetime import datetime, timezone

import numpy as np

from tendonlab.errors import DatasetError
from tendonlab.frames import FRAMES
from tendonlab.rails import ROUNDOFF_MM

__all__ = [
    "TIP_LIMIT_MM",
    "check_tip",
    "FRAMES",
    "MAX_CABLES",
    "OPTIONAL_COLUMNS",
    "DatasetError",
    "describe_column",
    "extra_columns",
    "now_iso",
    "validate",
    "validate_extra",
    "validate_metadata",
]

#: The most cables a dataset (or a table of commands) may have.
MAX_CABLES = 12
#: Optional columns of collected rows, after ``d1..dn,x,y,z``: ``t`` seconds since the start of
#: the collection, ``frame`` the tracker's frame number of the measurement, ``home_x/y/z`` the
#: tip (mm) measured at home before the move; then ``m1_x, m1_y, m1_z, ..., mK_z``, backbone
#: marker k (mm, base to tip; NaN where occluded).
OPTIONAL_COLUMNS = ("t", "frame", "home_x", "home_y", "home_z")
#: The most backbone markers a dataset may hold.
MAX_MARKERS = 64
_MARKER = re.compile(r"m([1-9][0-9]{0,2})_([xyz])")
_DOCS = {
    "t": "s since the start of the collection",
    "frame": "tracker frame number of the measurement",
    "home_x": "tip x at home before the move, mm",
    "home_y": "tip y at home before the move, mm",
    "home_z": "tip z at home before the move, mm",
}


def describe_column(name: str) -> str:
    """A short description of a dataset column with its unit (``"d2"`` -> ``"pull of cable 2, mm"``).

    Examples
    --------
    >>> describe_column("d2"), describe_column("z")
    ('pull of cable 2, mm', 'tip z, mm')
    """
    if name in _DOCS:
        return _DOCS[name]
    if name in ("x", "y", "z"):
        return f"tip {name}, mm"
    marker = _MARKER.fullmatch(name)
    if marker:
        return f"backbone marker {marker.group(1)} {marker.group(2)}, mm (NaN: occluded)"
    return f"pull of cable {name[1:]}, mm"


def extra_columns(names, *, where: str = "dataset") -> list[str]:
    """``names`` of optional columns in their order (:data:`OPTIONAL_COLUMNS`, then the markers
    by number, x y z each), checked: DatasetError naming an unknown or repeated column, or a
    marker without all of x, y, z, or markers not numbered 1..K.

    Examples
    --------
    >>> extra_columns(["home_x", "t", "home_y", "home_z"])
    ['t', 'home_x', 'home_y', 'home_z']
    >>> extra_columns(["speed"], where="a.csv")
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: a.csv: unknown column 'speed'; after d1..dn,x,y,z come only t, frame, home_x, home_y, home_z and m1_x..mK_z
    """
    names = list(names)
    seen = set()
    markers: dict[int, set[str]] = {}
    for name in names:
        if name in seen:
            raise DatasetError(f"{where}: column {name!r} appears twice")
        seen.add(name)
        marker = _MARKER.fullmatch(str(name))
        if marker:
            markers.setdefault(int(marker.group(1)), set()).add(marker.group(2))
        elif name not in OPTIONAL_COLUMNS:
            known = ", ".join(OPTIONAL_COLUMNS)
            raise DatasetError(f"{where}: unknown column {name!r}; after d1..dn,x,y,z come only {known} and m1_x..mK_z")
    if len(markers) > MAX_MARKERS:
        raise DatasetError(f"{where}: {len(markers)} markers; at most {MAX_MARKERS} are accepted")
    if markers and sorted(markers) != list(range(1, len(markers) + 1)):
        raise DatasetError(f"{where}: markers {sorted(markers)} are not numbered 1..{len(markers)}")
    for k, axes in markers.items():
        if axes != {"x", "y", "z"}:
            raise DatasetError(f"{where}: marker {k} has columns {sorted(axes)}, needs m{k}_x, m{k}_y and m{k}_z")
    ordered = [c for c in OPTIONAL_COLUMNS if c in seen]
    return ordered + [f"m{k}_{a}" for k in sorted(markers) for a in "xyz"]


def validate_extra(extra: dict, n_rows: int, *, where: str = "dataset", line_of=lambda i: f"row {i}") -> None:
    """Refuse optional columns (``{name: (N,) array}``) of the wrong length or with bad values:
    ``t`` finite and >= 0 s, ``frame`` whole numbers >= 0, home tips finite; markers finite or
    NaN (occluded; for ``frame``: not numbered). Errors name ``where``, the row and the column.

    Examples
    --------
    >>> validate_extra({"t": np.array([0.0, 0.5])}, 2)
    >>> validate_extra({"t": np.array([0.0, -0.5])}, 2, where="a.csv")
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: a.csv: row 1: t = -0.5 must be a finite time >= 0 s
    """
    extra_columns(extra, where=where)
    for name, values in extra.items():
        if values.shape != (n_rows,):
            raise DatasetError(f"{where}: column {name} has shape {values.shape}, expected ({n_rows},)")
        if _MARKER.fullmatch(name):
            bad = np.isinf(values)
        elif name == "frame":  # NaN: a measurement without a frame number
            bad = np.isinf(values) | (values < 0) | (values != np.round(values)) & ~np.isnan(values)
        elif name == "t":
            bad = ~np.isfinite(values) | (values < 0)
        else:
            bad = ~np.isfinite(values)
        if bad.any():
            i = int(np.argmax(bad))
            rule = {"t": "a finite time >= 0 s", "frame": "a whole frame number >= 0 (or NaN)"}.get(name, "a finite number of mm")
            raise DatasetError(f"{where}: {line_of(i)}: {name} = {values[i]:g} must be {rule}")


def now_iso() -> str:
    """The current UTC time as ISO 8601 to the second (``2026-12-14T23:12:00+00:00``).

    Examples
    --------
    >>> stamp = now_iso()
    >>> len(stamp), stamp.endswith("+00:00")
    (25, True)
    """
    return datetime.now(timezone.utc).replace(microsecond=0).isoformat()


def validate_metadata(metadata, *, n_cables: int | None = None, where: str = "dataset") -> None:
    """Refuse metadata that would widen, disable or contradict the rails check.

    ``max_displacement`` (mm) must be a finite number > 0, ``n_cables`` an integer from 3 to
    :data:`MAX_CABLES` equal to ``n_cables`` (the columns of the actions) where given, ``frame`` one
    of :data:`FRAMES`. Each error names ``where``, the field, the value and the limit.

    Examples
    --------
    >>> validate_metadata({"max_displacement": 10.0, "frame": "base"}, n_cables=3)
    >>> validate_metadata({"max_displacement": -1.0}, where="a.csv")
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: a.csv: metadata max_displacement = -1.0 must be a finite number of mm > 0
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
    """Raise :class:`DatasetError` for the first broken rule, naming ``where`` and the line.

    Examples
    --------
    >>> validate(np.array([[0.0, 0.0, 0.0], [0.0, 5.0, 0.0]]), np.array([[0.0, 0.0, 110.0], [-8.1, -4.7, 107.1]]))
    >>> validate(np.array([[0.0, 12.0, 0.0]]), np.array([[0.0, 0.0, 110.0]]), where="a.csv", line_of=lambda i: f"line {i + 2}")
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: a.csv: line 2: displacement d2 = 12 mm is above the maximum 10 mm
    """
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
    high = actions > max_displacement + ROUNDOFF_MM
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


#: Largest tip coordinate a row may hold, mm: no tracker volume or robot reaches 100 m.
TIP_LIMIT_MM = 1e5


def check_tip(tip, what: str) -> np.ndarray:
    """``tip`` as a ``(3,)`` float array in mm; DatasetError naming ``what`` unless it is three
    finite coordinates within :data:`TIP_LIMIT_MM`.

    Examples
    --------
    >>> check_tip([0, 0, 110], "action 0")
    array([  0.,   0., 110.])
    >>> check_tip([0.0, float("nan"), 110.0], "action 0")
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: action 0: tip [0.0, nan, 110.0] is not finite
    """
    tip = np.asarray(tip, dtype=float)
    if tip.shape != (3,):
        raise DatasetError(f"{what}: tip has shape {tip.shape}, expected (3,) (x, y, z in mm)")
    if not np.isfinite(tip).all():
        raise DatasetError(f"{what}: tip {tip.tolist()} is not finite")
    if np.abs(tip).max() > TIP_LIMIT_MM:
        raise DatasetError(f"{what}: tip {tip.tolist()} mm is beyond the limit of {TIP_LIMIT_MM:g} mm per coordinate")
    return tip
