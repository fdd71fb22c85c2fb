"""The numerical inverse of a :class:`~tendonlab.kinematics.cosserat.CosseratRod`.

Gauss-Newton on the canonical commands (:func:`~tendonlab.kinematics.canonical.canonical_step_rule`,
kept on the rails, through :func:`tendonlab.kinematics.solver.solve`) from the nearest tip of a
grid of the rod's commands (0.5 mm steps on a 10 mm rail for three cables, coarser for more,
solved once per rod), with the rod's cheap Jacobian (``jacobian(d, exact=False)``).
"""

from __future__ import annotations

import numpy as np

from tendonlab.kinematics.base import WorkspaceError, as_batch
from tendonlab.kinematics.canonical import canonical_step_rule, to_canonical
from tendonlab.kinematics.grid import action_grid
from tendonlab.kinematics.solver import solve

__all__ = ["command_table", "rod_inverse"]


def command_table(rod) -> tuple[np.ndarray, np.ndarray]:
    """Canonical commands ``(M, n)`` mm of a grid and the rod's tips ``(M, 3)`` mm there (kept
    in the rod's memory: solved once).

    Solving the grid (1261 commands for three cables) takes seconds, so the example is not run
    with the others. Example::

        grid, tips = command_table(CosseratRod())
        grid.shape, tips.shape              # (1261, 3) mm, (1261, 3) mm
    """
    mem = rod._memory
    if "table" not in mem:
        n = rod.n_cables
        parts = {3: 20, 4: 8, 5: 5}.get(n, 3)
        grid = action_grid(n, rod.max_displacement / parts, rod.max_displacement)
        if len(rod.segments) > 1:
            grid = np.unique(rod.canonical(grid), axis=0)
        mem["table"] = (grid, rod.solve(grid).tip)
    return mem["table"]


def rod_inverse(rod, p, *, tol: float = 1e-3, on_miss: str = "raise") -> np.ndarray:
    """Canonical commands ``(N, n)`` mm of ``rod`` whose tips reach ``p`` ``(N, 3)`` mm (base
    frame), see the module docstring. A target farther than ``tol`` mm from what the rod reaches
    raises :class:`~tendonlab.kinematics.WorkspaceError` (``on_miss="raise"``) or gets the
    commands of the nearest reachable point (``on_miss="project"``).

    The first call solves the rod's :func:`command_table` (seconds), so the example is not run
    with the others. Example::

        rod = CosseratRod()
        rod_inverse(rod, rod.forward([[0.0, 2.0, 0.0]]))      # [[0., 2., 0.]] mm
        rod_inverse(rod, [[0.0, 0.0, 200.0]])                 # WorkspaceError: ... mm off the rod's reachable surface
    """
    from scipy.spatial import cKDTree

    if on_miss not in ("raise", "project"):
        raise ValueError(f"on_miss must be 'raise' or 'project', got {on_miss!r}")
    pts, single = as_batch(p, 3, "tip positions")
    if not np.isfinite(pts).all():
        row = int(np.argwhere(~np.isfinite(pts))[0][0])
        raise WorkspaceError(f"tip position row {row}: {pts[row]} is not finite")
    grid, tips = command_table(rod)
    _, idx = cKDTree(tips).query(pts)
    result = solve(
        lambda d, rows: rod.forward(d) - pts[rows],
        grid[idx][:, None, :],
        jacobian=lambda d, rows: rod.jacobian(d, exact=False),
        project=to_canonical if len(rod.segments) == 1 else rod.canonical,
        step=canonical_step_rule(rod.rails, damping=1e-9),
        max_iterations=30,
        tolerance=min(tol, 1e-3) * 1e-3,
        min_decrease=1e-7,  # a target off the surface: stop where the tip no longer gets closer
        tries=8,
    )
    d = np.clip(result.solution, 0.0, rod.max_displacement)  # float round-off only
    miss = result.error > tol
    if miss.any() and on_miss == "raise":
        row = int(np.argmax(miss))
        raise WorkspaceError(
            f"tip position row {row} {pts[row].round(3).tolist()} is {result.error[row]:.3f} mm off the rod's "
            f"reachable surface (tolerance {tol:g} mm)"
        )
    return d[0] if single else d
