"""JSON for numpy-holding results: the one ``default=`` hook every writer of JSON uses."""

from __future__ import annotations

import numpy as np


def to_jsonable(value):
    """``json.dumps(..., default=to_jsonable)``: numpy arrays and scalars as lists and numbers,
    anything else (paths, enums) as its string.

    Examples
    --------
    >>> import json
    >>> json.dumps({"tip_mm": np.array([1.5, 0.0]), "n": np.int64(3)}, default=to_jsonable)
    '{"tip_mm": [1.5, 0.0], "n": 3}'
    """
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)
