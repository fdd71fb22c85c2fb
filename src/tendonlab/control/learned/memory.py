"""The residual memory of a learned forward model: the network's residuals at its training commands
and their Gaussian-weighted mean near a command.

The forward network is smooth; the measured map is not everywhere (the ARM-Lab data has steps of
several mm where the collection drifted). :class:`ResidualMemory` keeps the residuals ``(M, 3)`` mm
at the training commands ``(M, n)`` mm and gives, at commands ``d``, the weighted mean of the
residuals of the :data:`NEIGHBOURS` nearest training commands within ``3 * scale`` mm, weights
``exp(-(distance / scale)^2)``, pulled towards zero where only far rows weigh in (``+ 0.05`` in the
denominator).

The nearest training commands come from a k-d tree (``scipy.spatial.cKDTree``). With the optional
``fast`` extra (numba) installed, a compiled lookup on a grid of cells of ``3 * scale`` mm gives the
same neighbours for a few microseconds a call (the k-d tree's own lookup costs tens of microseconds
for one command); where the eighth and ninth nearest are at the same distance (the tree's choice
between them depends on its traversal), that command goes to the tree, so both give the same
result to the last bits of the sums.
"""

from __future__ import annotations

from functools import cache

import numpy as np

from tendonlab.extras import require

__all__ = ["AUTO_ROWS", "NEIGHBOURS", "ResidualMemory", "compiled_available", "use_compiled"]

#: Training commands that weigh in at one command (the nearest within ``3 * scale``).
NEIGHBOURS = 8
#: The lookup radius in units of the memory's scale.
RADIUS_SCALES = 3.0
#: Rows up to which a call runs compiled by default (``compiled=None``): one target and small
#: batches. A larger batch runs in numpy: its matrix products over many rows at once come close
#: (as fast from about a thousand rows), and a process that only predicts batches (``tendonlab
#: predict --targets FILE``) does not pay for loading numba (about a second).
AUTO_ROWS = 32
#: Most grid cells the compiled lookup indexes (a table of as many offsets; beyond, the k-d tree).
_MAX_CELLS = 2**22


@cache
def compiled_available() -> bool:
    """Whether the compiled lookup can be used (numba importable).

    Examples
    --------
    >>> isinstance(compiled_available(), bool)
    True
    """
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def use_compiled(compiled: bool | None, rows: int) -> bool:
    """Whether a call of ``rows`` rows runs compiled: ``compiled`` True always (an error without
    numba), False never, None for at most :data:`AUTO_ROWS` rows where numba is installed.

    Examples
    --------
    >>> use_compiled(False, 1), use_compiled(None, AUTO_ROWS + 1)
    (False, False)
    """
    if compiled is True and not compiled_available():
        require("numba", "compiled=True")  # raises, naming the extra to install
    if compiled is None:
        return rows <= AUTO_ROWS and compiled_available()
    return bool(compiled)


class ResidualMemory:
    """Residuals ``(M, 3)`` mm of a forward network at training commands ``(M, n)`` mm, and their
    weighted mean near commands (:meth:`term`).

    ``scale``: mm of command, the length scale of the weights. ``compiled``: use the compiled
    lookup (:func:`use_compiled`: True always, an error without numba; False: the k-d tree alone;
    None: for calls of at most :data:`AUTO_ROWS` commands where numba is installed).

    Examples
    --------
    >>> mem = ResidualMemory(np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]]), 0.1)
    >>> mem.term(np.array([[0.0, 0.0, 0.0], [0.0, 0.5, 0.0]])).round(4).tolist()
    [[0.9524, 0.0, 0.0], [0.0, 0.0, 0.0]]
    """

    def __init__(self, actions: np.ndarray, residuals: np.ndarray, scale: float, *, compiled: bool | None = None) -> None:
        from scipy.spatial import cKDTree

        self.actions = np.ascontiguousarray(actions, dtype=float)
        self.residuals = np.ascontiguousarray(residuals, dtype=float)
        self.scale = float(scale)
        self.radius = RADIUS_SCALES * self.scale
        self._tree = cKDTree(self.actions)
        # A zero row after the residuals: the index cKDTree gives a neighbour it did not find.
        self._padded = np.vstack([self.residuals, np.zeros((1, 3))])
        if compiled is True:
            use_compiled(True, 0)  # refuses True without numba
        self.compiled = compiled  # None: decided per call (numba is imported only then)
        self._grid = None  # the compiled lookup's cells, built on first use

    def term(self, d: np.ndarray, *, compiled: bool | None | str = "own") -> np.ndarray:
        """The weighted mean residual ``(N, 3)`` mm at commands ``d`` ``(N, n)`` mm (zero where no
        training command is within ``3 * scale``); ``compiled`` overrides the memory's own."""
        if use_compiled(self.compiled if compiled == "own" else compiled, len(d)):
            grid = self._grid_cells()
            if grid:
                from tendonlab.control.learned import _kernels  # lazy: numba compiles it

                out, ambiguous = _kernels.memory_term(np.ascontiguousarray(d, dtype=float), *grid, self.actions, self.residuals,
                                                            self.scale, self.radius, NEIGHBOURS)
                if ambiguous.any():
                    out[ambiguous] = self._tree_term(d[ambiguous])
                return out
        return self._tree_term(d)

    def _tree_term(self, d: np.ndarray) -> np.ndarray:
        """:meth:`term` from the k-d tree."""
        h = self.scale
        dist, idx = self._tree.query(d, k=NEIGHBOURS, distance_upper_bound=self.radius)
        w = np.exp(-((dist / h) ** 2))  # 0 where no neighbour was found (an infinite distance)
        r = self._padded[idx]  # (N, k, 3); the zero row where none was found
        # The +0.05 pulls the correction towards zero where only far rows weigh in.
        return np.einsum("nk,nkj->nj", w, r) / (w.sum(axis=1, keepdims=True) + 0.05)

    def _grid_cells(self):
        """The compiled lookup's cells: ``(low, cell, counts, starts, order)`` (cell ``c``
        holds the training rows ``order[starts[c]:starts[c + 1]]``); ``()`` when the
        cells would not fit an integer id (the k-d tree alone is used then)."""
        # A cell a little wider than the radius: every training command within the radius of a
        # command is in its cell or a neighbouring one, rounding of the cell coordinates included.
        if self._grid is not None:
            return self._grid
        cell = self.radius * (1.0 + 1e-9)
        low = self.actions.min(axis=0) - cell
        counts = np.floor((self.actions.max(axis=0) + cell - low) / cell).astype(np.int64) + 2
        if not cell > 0 or float(np.prod(counts.astype(float))) > _MAX_CELLS:
            self._grid = ()
            return self._grid
        coords = np.floor((self.actions - low) / cell).astype(np.int64)
        ids = np.zeros(len(coords), dtype=np.int64)
        for j in range(coords.shape[1]):
            ids = ids * counts[j] + coords[:, j]
        order = np.argsort(ids, kind="stable").astype(np.int64)
        starts = np.searchsorted(ids[order], np.arange(int(np.prod(counts)) + 1)).astype(np.int64)
        self._grid = (low, cell, counts, starts, order)
        return self._grid
