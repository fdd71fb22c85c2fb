"""Plain CSV tables of the CLI: actions ``d1,d2,d3`` (mm) and points ``x,y,z`` (mm).

Written with a header row; read with or without one. Lines starting with ``#`` are comments.
Bad lines are refused with the file, line and reason.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from tendonlab.atomic import atomic_open
from tendonlab.data.formats import is_number
from tendonlab.data.validation import DatasetError


def action_columns(n_cables: int = 3) -> list[str]:
    """Displacement columns ``d1..dn`` (mm), cable 1 first."""
    return [f"d{i + 1}" for i in range(n_cables)]


POINT_COLUMNS = ["x", "y", "z"]


def read_table(path, columns: list[str] | None = None, *, allow_nan: bool = False) -> np.ndarray:
    """Read a numeric CSV into ``(N, k)``; with ``columns`` given, a header must match them."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file")
    rows: list[list[float]] = []
    width = len(columns) if columns else None
    seen_data = False
    with open(path, newline="") as f:
        for lineno, fields in enumerate(csv.reader(f), start=1):
            fields = [x.strip() for x in fields]
            if not fields or not any(fields) or fields[0].startswith("#"):
                continue
            try:
                values = [float(x) for x in fields]
            except ValueError:
                if seen_data:
                    bad = next(x for x in fields if not is_number(x))
                    raise DatasetError(f"{path}: line {lineno}: {bad!r} is not a number") from None
                if columns and fields[: len(columns)] != columns:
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
    if columns and width is not None and width < len(columns):
        raise DatasetError(f"{path}: {width} columns, expected {','.join(columns)}")
    arr = np.asarray(rows, dtype=float).reshape(-1, width or (len(columns) if columns else 0))
    return arr[:, : len(columns)] if columns else arr


def write_table(path, values, columns: list[str], *, overwrite: bool = True) -> None:
    """Write ``(N, k)`` values with a header row, atomically (:mod:`tendonlab.atomic`); the file
    ends with a newline."""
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
