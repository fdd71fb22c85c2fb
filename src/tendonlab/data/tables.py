"""Plain CSV tables of the CLI: actions ``d1..dn`` (mm, one column per cable) and points ``x,y,z`` (mm).

Written with a header row; read with or without one. Lines starting with ``#`` are comments.
Bad lines, a wrong column count and a file cut short are refused with the file, line and reason.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tendonlab.atomic import atomic_open
from tendonlab.data.formats import is_number
from tendonlab.data.lines import split_fields, text_lines
from tendonlab.data.validation import DatasetError


def action_columns(n_cables: int = 3) -> list[str]:
    """Displacement columns ``d1..dn`` (mm), cable 1 first.

    Examples
    --------
    >>> action_columns(3)
    ['d1', 'd2', 'd3']
    """
    return [f"d{i + 1}" for i in range(n_cables)]


POINT_COLUMNS = ["x", "y", "z"]


#: The most columns a table without given ``columns`` may have.
MAX_COLUMNS = 256


def read_table(path, columns: list[str] | None = None, *, allow_nan: bool = False) -> np.ndarray:
    """Read a numeric CSV into ``(N, k)``; with ``columns`` given, a header must be exactly them
    and every row must have ``k = len(columns)`` values (more or fewer are refused, never cut).

    The file must be UTF-8 (a byte-order mark is skipped) and end with a newline (a file cut
    short is refused as truncated); errors name the file and line.

    Examples
    --------
    >>> write_table("targets.csv", [[0.0, 0.0, 110.0], [5.0, 0.0, 108.0]], ["x", "y", "z"])
    >>> read_table("targets.csv", ["x", "y", "z"])
    array([[  0.,   0., 110.],
           [  5.,   0., 108.]])
    >>> read_table("targets.csv", ["x", "y"])
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: targets.csv: line 1: 3 columns, at most 2 are accepted (expected x,y)
    """
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file")
    rows: list[list[float]] = []
    width = len(columns) if columns else None
    max_fields = len(columns) if columns else MAX_COLUMNS
    limit_text = f"expected {','.join(columns)}" if columns else ""
    seen_data = False
    for lineno, line in text_lines(path):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = [x.strip() for x in split_fields(path, lineno, line, max_fields=max_fields, limit_text=limit_text)]
        if not any(fields):
            continue
        try:
            values = [float(x) for x in fields]
        except ValueError:
            if seen_data:
                bad = next(x for x in fields if not is_number(x))
                raise DatasetError(f"{path}: line {lineno}: {bad!r} is not a number") from None
            if columns and fields != columns:
                raise DatasetError(f"{path}: line {lineno}: header {fields} is not {','.join(columns)}")
            width = len(fields)
            seen_data = True
            continue
        seen_data = True
        if width is None:
            width = len(values)
        if len(values) != width:
            raise DatasetError(f"{path}: line {lineno}: {len(values)} columns, expected {width}")
        if not allow_nan and not np.isfinite(values).all():
            raise DatasetError(f"{path}: line {lineno}: {fields} holds a value that is not finite")
        rows.append(values)
    return np.asarray(rows, dtype=float).reshape(-1, width or (len(columns) if columns else 0))


def write_table(path, values, columns: list[str], *, overwrite: bool = True) -> None:
    """Write ``(N, k)`` values with a header row, atomically (:mod:`tendonlab.atomic`); the file
    ends with a newline.

    Examples
    --------
    >>> write_table("targets.csv", [[0.0, 0.0, 110.0]], ["x", "y", "z"])
    >>> open("targets.csv").read().splitlines()
    ['x,y,z', '0.0,0.0,110.0']
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise DatasetError(f"{path}: exists already")
    values = np.atleast_2d(np.asarray(values, dtype=float))
    if values.shape[1] != len(columns):
        raise ValueError(f"{path}: {values.shape[1]} columns of values for header {columns}")
    with atomic_open(path, "w", newline="") as f:
        f.write(",".join(columns) + "\n")
        for row in values:
            f.write(",".join(repr(float(v)) for v in row) + "\n")
