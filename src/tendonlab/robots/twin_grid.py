"""The measured grid of a data twin: nodes on the faces of the actuation cube, bilinear lookup
on a face, and the fill of missing nodes (see :mod:`tendonlab.robots.twin` for the method).

:class:`GridTwinData` holds the canonical grid of a dataset (every combination of ``0, step, ...,
max`` with at least one cable at zero): its measured nodes, the filled ones, and the bilinear
interpolation of a canonical command's tip on its face. It knows nothing of robots.
"""

from __future__ import annotations

import numpy as np

from tendonlab.data import Dataset, DatasetError

__all__ = ["GridTwinData"]

#: Nodes of the neighbourhood fit: quadratic in 2-D has 6 coefficients; ask for margin.
_MIN_FIT_NODES = 9
#: Neighbourhood radii tried in turn, in grid steps of the bending vector: 1.75 holds the 12
#: nearest lattice nodes (distances 1 and sqrt 3), the best of those tried on the ARM-Lab leave-out.
_FIT_RADII = (1.75, 2.01, 3.01, 4.01, 6.01, 10.01)
#: A fill whose residual RMS exceeds this many times the typical one straddles a step in the data.
_STEP_FACTOR = 2.0
#: Measured nodes sampled to learn the typical roughness of a fill.
_TYPICAL_SAMPLE = 500
#: Radius (grid steps) of the half-plane fits tried for those: a half of it holds ~19 nodes.
_HALF_PLANE_RADIUS = 3.01
#: Below this fraction of measured grid nodes the data is not a grid with gaps: refuse it.
_MIN_MEASURED_FRACTION = 0.5
#: Tolerance (in steps) for an action to count as a grid node.
_GRID_TOL = 1e-6


def _grid_step(actions: np.ndarray) -> float:
    """The grid step of canonical actions: the smallest gap between distinct displacement values."""
    values = np.unique(np.round(actions, 9))
    if len(values) < 2:
        raise DatasetError("data twin: the dataset holds a single displacement value; no grid to interpolate")
    # Rounded to a nanometre so that 100 steps of 0.1 mm end at 10 mm, not 10.000000000000002.
    return round(float(np.min(np.diff(values))), 9)


def _quadratic_fit(rel: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Least-squares quadratic through ``values`` ``(m, 3)`` at 2-D offsets ``rel`` ``(m, 2)``.

    Returns its value at the origin and the RMS of the residual norms (mm), or None when the
    offsets do not determine a quadratic (rank-deficient).
    """
    X = np.column_stack([np.ones(len(rel)), rel, rel[:, 0] ** 2, rel[:, 0] * rel[:, 1], rel[:, 1] ** 2])
    coef, _, rank, _ = np.linalg.lstsq(X, values, rcond=1e-8)
    if rank < X.shape[1]:
        return None
    resid = X @ coef - values
    return coef[0], float(np.sqrt(np.mean(np.sum(resid * resid, axis=1))))


class GridTwinData:
    """The filled face grids of a canonical 3-cable grid dataset (the part of the twin without noise).

    ``faces[k]``: ``(K+1, K+1, 3)`` tips on the face where cable ``k`` is zero, indexed by the
    other two cables in increasing cable order, in grid steps. ``nodes`` ``(M, 3)``: every grid
    node (in steps); ``measured_nodes`` ``(M,)`` marks those that had a row; the others were filled.

    Examples
    --------
    >>> from tendonlab.data import Dataset
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> from tendonlab.kinematics.grid import action_grid
    >>> d = action_grid(3, 5.0)
    >>> grid = GridTwinData(Dataset(d, ConstantCurvature().forward(d)))
    >>> grid.step, grid.K, len(grid.faces), grid.faces[0].shape, bool(grid.measured_nodes.all())
    (5.0, 2, 3, (3, 3, 3), True)
    """

    def __init__(self, dataset: Dataset, *, step: float | None = None) -> None:
        actions = dataset.actions
        if dataset.n_cables != 3:
            raise DatasetError(f"data twin: needs a 3-cable grid dataset, this one has {dataset.n_cables} cables")
        if len(dataset) < 4:
            raise DatasetError(f"data twin: {len(dataset)} rows; a grid needs at least 4")
        lowest = actions.min(axis=1)
        if (lowest > 1e-9).any():
            row = int(np.argmax(lowest > 1e-9))
            raise DatasetError(
                f"data twin: row {row}: action {actions[row].tolist()} has no cable at zero; a data twin "
                "needs the ARM-Lab grid layout (every row with at least one cable at zero)"
            )
        self.step = float(step) if step is not None else _grid_step(actions)
        units = actions / self.step
        idx = np.round(units)
        off = np.abs(units - idx) > _GRID_TOL * max(1.0, float(np.abs(units).max()))
        if off.any():
            row = int(np.argmax(off.any(axis=1)))
            raise DatasetError(
                f"data twin: row {row}: action {actions[row].tolist()} is not on a {self.step:g} mm grid"
            )
        idx = idx.astype(np.int64)
        self.K = int(idx.max())
        if self.K < 1:
            raise DatasetError("data twin: the grid has no step in any cable")
        self.max_displacement = round(self.K * self.step, 9)
        K1 = self.K + 1
        # Every node of the grid, once: integer triples with at least one zero.
        g = np.arange(K1)
        all_nodes = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
        self.nodes = all_nodes[(all_nodes == 0).any(axis=1)]
        node_id = np.full((K1, K1, K1), -1, dtype=np.int64)
        node_id[self.nodes[:, 0], self.nodes[:, 1], self.nodes[:, 2]] = np.arange(len(self.nodes))
        self._node_id = node_id
        tips = np.full((len(self.nodes), 3), np.nan)
        tips[node_id[idx[:, 0], idx[:, 1], idx[:, 2]]] = dataset.tips
        self.measured_nodes = np.isfinite(tips[:, 0])
        if self.measured_nodes.mean() < _MIN_MEASURED_FRACTION:
            raise DatasetError(
                f"data twin: only {int(self.measured_nodes.sum())} of the {len(self.nodes)} nodes of the "
                f"{self.step:g} mm grid have a row (at least {_MIN_MEASURED_FRACTION:.0%} needed); is this a grid dataset?"
            )
        self.node_tips = self._fill(tips)
        self.faces = []
        for k in range(3):
            others = [j for j in range(3) if j != k]
            ii, jj = np.meshgrid(g, g, indexing="ij")
            trip = np.zeros((K1, K1, 3), dtype=np.int64)
            trip[..., others[0]] = ii
            trip[..., others[1]] = jj
            self.faces.append(self.node_tips[node_id[trip[..., 0], trip[..., 1], trip[..., 2]]])

    # ------------------------------------------------------------------------- filling
    def _bend_coords(self, nodes: np.ndarray) -> np.ndarray:
        """Bending vector of integer grid triples, in steps: ``sum_i n_i e_i`` (``e_i`` 120 deg apart)."""
        angles = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
        dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        return nodes @ dirs

    def _fill(self, tips: np.ndarray) -> np.ndarray:
        """Fill the missing nodes; see the module docstring (step 3) for the method."""
        from scipy.spatial import cKDTree

        missing = np.flatnonzero(~np.isfinite(tips[:, 0]))
        self.fill_kind = np.zeros(0, dtype="<U10")
        if len(missing) == 0:
            return tips
        have = np.flatnonzero(np.isfinite(tips[:, 0]))
        if len(have) < _MIN_FIT_NODES:
            raise DatasetError(f"data twin: only {len(have)} measured grid nodes; cannot fill {len(missing)} missing ones")
        b = self._bend_coords(self.nodes)
        tree = cKDTree(b[have])
        filled = tips.copy()
        rms = np.full(len(missing), np.nan)
        kind = np.full(len(missing), "quadratic", dtype="<U10")
        for n, node in enumerate(missing):
            fit = None
            for radius in _FIT_RADII:
                near = tree.query_ball_point(b[node], radius)
                if len(near) < _MIN_FIT_NODES:
                    continue
                fit = _quadratic_fit(b[have[near]] - b[node], tips[have[near]])
                if fit is not None:  # None: the neighbours do not pin a quadratic down (all on a line)
                    break
            if fit is None:
                _, near = tree.query(b[node], k=min(len(have), 3))
                filled[node] = tips[have[np.atleast_1d(near)]].mean(axis=0)  # last resort: the 3 nearest nodes
                kind[n] = "nearest"
                continue
            filled[node], rms[n] = fit
        # A neighbourhood that straddles a step in the data (see docs/results-realdata.md) fits
        # far worse than the typical one. For those, fit each closed half-plane through the node
        # (bounded by a grid line, six of them) and keep the best: the side without the step.
        typical = self._typical_rms(tree, b, have, tips)
        rough = np.flatnonzero(rms > _STEP_FACTOR * typical)
        normals = self._bend_coords(np.eye(3, dtype=np.int64)) @ np.array([[0.0, -1.0], [1.0, 0.0]])  # perpendicular to each e_k
        for n in rough:
            node = missing[n]
            near = np.asarray(tree.query_ball_point(b[node], _HALF_PLANE_RADIUS))
            rel = b[have[near]] - b[node]
            best = (rms[n], filled[node])
            for normal in np.concatenate([normals, -normals]):
                side = rel @ normal >= -1e-9
                if side.sum() < _MIN_FIT_NODES:
                    continue
                fit = _quadratic_fit(rel[side], tips[have[near[side]]])
                if fit is not None and fit[1] < best[0]:
                    best = (fit[1], fit[0])
            if best[0] < rms[n]:
                filled[node], rms[n], kind[n] = best[1], best[0], "one-sided"
        self.fill_kind = kind
        return filled

    @staticmethod
    def _typical_rms(tree, b: np.ndarray, have: np.ndarray, tips: np.ndarray) -> float:
        """Median residual RMS of the same fit at (up to 500, evenly spread) measured nodes, each left out."""
        rms = []
        for k in range(0, len(have), max(1, len(have) // _TYPICAL_SAMPLE)):
            node = have[k]
            near = [j for j in tree.query_ball_point(b[node], _FIT_RADII[0]) if j != k]
            if len(near) >= _MIN_FIT_NODES:
                fit = _quadratic_fit(b[have[near]] - b[node], tips[have[near]])
                if fit is not None:
                    rms.append(fit[1])
        return float(np.median(rms)) if rms else float("nan")

    @property
    def filled_nodes(self) -> np.ndarray:
        """``(M, 3)`` mm: the grid actions that had no row and were filled."""
        return self.nodes[~self.measured_nodes] * self.step

    # --------------------------------------------------------------------- interpolation
    def face_tips(self, c: np.ndarray) -> np.ndarray:
        """Bilinear interpolation on the faces: canonical ``(N, 3)`` mm -> ``(N, 3)`` mm."""
        k = np.argmin(c, axis=1)
        others = np.array([[1, 2], [0, 2], [0, 1]])[k]
        rows = np.arange(len(c))
        u = c[rows, others[:, 0]] / self.step
        v = c[rows, others[:, 1]] / self.step
        i = np.clip(np.floor(u).astype(np.int64), 0, self.K - 1)
        j = np.clip(np.floor(v).astype(np.int64), 0, self.K - 1)
        fu = (u - i)[:, None]
        fv = (v - j)[:, None]
        out = np.empty((len(c), 3))
        for face in range(3):
            sel = k == face
            if not sel.any():
                continue
            F = self.faces[face]
            a, bb, uu, vv = i[sel], j[sel], fu[sel], fv[sel]
            out[sel] = (
                (1 - uu) * (1 - vv) * F[a, bb]
                + uu * (1 - vv) * F[a + 1, bb]
                + (1 - uu) * vv * F[a, bb + 1]
                + uu * vv * F[a + 1, bb + 1]
            )
        return out
