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
