"""What every kinematic model offers: displacements in, tip positions out, batch-first."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from tendonlab.rails import Rails


@runtime_checkable
class KinematicModel(Protocol):
    """A forward map from cable displacements to tip positions.

    ``rails``: the travel limits the model is meant for.
    ``forward(d)``: ``(N, n_cables)`` mm -> ``(N, 3)`` mm (a ``(n_cables,)`` input gives ``(3,)``).
    """

    rails: Rails

    def forward(self, d) -> np.ndarray: ...


class WorkspaceError(ValueError):
    """A tip position the model cannot reach on its rails."""


def as_batch(values, width: int, what: str) -> tuple[np.ndarray, bool]:
    """``values`` as a float ``(N, width)`` batch, and whether it came as a single ``(width,)`` row.

    The one shape check of batch-first inputs (``what`` names them in the error, e.g. "targets").
    """
    arr = np.asarray(values, dtype=float)
    single = arr.ndim == 1
    arr = np.atleast_2d(arr)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{what}: expected shape (N, {width}), got {np.shape(values)}")
    return arr, single
