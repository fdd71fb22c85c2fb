"""Grids of cable displacements: the one builder of every actuation grid in tendonlab."""

from __future__ import annotations

import itertools

import numpy as np

__all__ = ["action_grid"]


def action_grid(n_cables: int = 3, step: float = 0.1, max_displacement: float = 10.0, *, canonical: bool = True) -> np.ndarray:
    """``(N, n)`` mm: every combination of ``0, step, ..., max`` on ``n_cables`` cables.

    ``canonical=True`` keeps the combinations with at least one cable at zero (Algorithm 6, the
    dataset grid: for 3 cables, 0.1 mm and 10 mm, ``101**3 - 100**3 = 30301`` actions);
    ``canonical=False`` keeps them all (Algorithm 7's three loops). Lexicographic order (cable 1
    slowest), as in the ARM-Lab file. ``max`` must be a whole number (>= 1) of steps.

    >>> action_grid(3, 5.0, 10.0).shape
    (19, 3)
    """
    if not step > 0:
        raise ValueError(f"step must be > 0 mm, got {step}")
    k = max_displacement / step
    if abs(k - round(k)) > 1e-9 or round(k) < 1:
        raise ValueError(f"max {max_displacement} mm is not a whole number (>= 1) of steps of {step} mm")
    k = int(round(k))
    idx = np.array(list(itertools.product(range(k + 1), repeat=n_cables)), dtype=np.int64)
    if canonical:
        idx = idx[(idx == 0).any(axis=1)]
    return np.round(idx * step, 9)
