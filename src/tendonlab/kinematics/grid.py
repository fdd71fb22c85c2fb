"""Grids of cable displacements: the one builder of every actuation grid in tendonlab."""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_GRID_ACTIONS", "action_grid", "coarse_step", "grid_size", "spread_indices"]

#: The largest grid :func:`action_grid` builds (actions); a finer step or more cables is refused.
MAX_GRID_ACTIONS = 20_000_000


def grid_size(n_cables: int, steps: int, *, canonical: bool = True) -> int:
    """Number of actions of a grid of ``steps + 1`` values per cable on ``n_cables`` cables
    (``canonical``: at least one cable at zero), as an exact integer.

    Examples
    --------
    >>> grid_size(3, 2), grid_size(3, 2, canonical=False)
    (19, 27)
    >>> len(action_grid(3, 5.0, 10.0))
    19
    """
    full = (steps + 1) ** n_cables
    return full - steps**n_cables if canonical else full


def action_grid(n_cables: int = 3, step: float = 0.1, max_displacement: float = 10.0, *, canonical: bool = True) -> np.ndarray:
    """``(N, n)`` mm: every combination of ``0, step, ..., max`` on ``n_cables`` cables.

    ``canonical=True`` keeps the combinations with at least one cable at zero (Algorithm 6, the
    dataset grid: for 3 cables, 0.1 mm and 10 mm, ``101**3 - 100**3 = 30301`` actions);
    ``canonical=False`` keeps them all (Algorithm 7's three loops). Lexicographic order (cable 1
    slowest), as in the ARM-Lab file. ``max`` must be a whole number (>= 1) of steps, and the
    grid at most :data:`MAX_GRID_ACTIONS` actions (a larger one is refused with its count).

    Examples
    --------
    >>> action_grid(3, 5.0, 10.0).shape
    (19, 3)
    """
    if not step > 0:
        raise ValueError(f"step must be > 0 mm, got {step}")
    k = max_displacement / step
    if not np.isfinite(k):
        raise ValueError(f"max {max_displacement} mm over steps of {step} mm is not a finite number of steps")
    if abs(k - round(k)) > 1e-9 or round(k) < 1:
        raise ValueError(f"max {max_displacement} mm is not a whole number (>= 1) of steps of {step} mm")
    k = int(round(k))
    count = grid_size(n_cables, k, canonical=canonical)
    if count > MAX_GRID_ACTIONS:
        raise ValueError(
            f"a grid of step {step:g} mm on 0..{max_displacement:g} mm and {n_cables} cables has {count:,} actions; "
            f"at most {MAX_GRID_ACTIONS:,} are built (choose a coarser step)"
        )
    # Row-major order of the index grid is itertools.product's: cable 1 slowest.
    idx = np.indices((k + 1,) * n_cables, dtype=np.int64).reshape(n_cables, -1).T
    if canonical:
        idx = idx[(idx == 0).any(axis=1)]
    return np.round(idx * step, 9)


def coarse_step(n_cables: int, max_displacement: float, max_actions: int) -> float:
    """The finest step ``max_displacement / k`` mm (``k`` a whole number >= 1) whose canonical grid
    on ``n_cables`` cables has at most ``max_actions`` actions (one step of the whole rail if
    even that has more).

    Examples
    --------
    >>> coarse_step(3, 10.0, 30301), coarse_step(6, 10.0, 40000)
    (0.1, 2.0)
    """
    k = 1
    while grid_size(n_cables, k + 1) <= max_actions:
        k += 1
    return max_displacement / k


def spread_indices(points, count: int, *, seed: int = 0) -> np.ndarray:
    """Indices (sorted, ``(count,)``) of ``count`` rows of ``points`` ``(N, k)`` spread as evenly
    as a greedy farthest-point choice makes them: a seeded random first row, then each time the
    row farthest from all chosen ones (Euclidean, in the units of ``points``: mm for commands).

    A well-spread design is what makes a few hundred measured rows worth a few thousand random
    ones when a model is fitted to them (``tendonlab collect --spread K``; the learning-curve
    benchmarks compare both).

    Examples
    --------
    >>> grid = action_grid(3, 1.0, 10.0)
    >>> grid[spread_indices(grid, 4)].tolist()
    [[0.0, 9.0, 0.0], [0.0, 10.0, 10.0], [5.0, 0.0, 10.0], [8.0, 3.0, 0.0]]
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or len(pts) == 0:
        raise ValueError(f"points must be a non-empty (N, k) array, got shape {pts.shape}")
    if not 1 <= count <= len(pts):
        raise ValueError(f"count must be 1..{len(pts)} (the number of points), got {count}")
    first = int(np.random.default_rng(seed).integers(len(pts)))
    chosen = [first]
    nearest = np.linalg.norm(pts - pts[first], axis=1)
    for _ in range(count - 1):
        i = int(nearest.argmax())
        chosen.append(i)
        np.minimum(nearest, np.linalg.norm(pts - pts[i], axis=1), out=nearest)
    return np.sort(np.asarray(chosen, dtype=np.int64))
