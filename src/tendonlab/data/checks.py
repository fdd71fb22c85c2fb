"""Checks of a collected dataset: shifts of the robot or of the tip marker during a collection.

A collection homes the robot before every move, so the tip at home should stay where it was.
If the robot's base or the tip marker moves during a collection, every row measured afterwards
is offset by the same vector: not robot behaviour, but nothing in a single row shows it.
:func:`check_shifts` finds such steps in *collection order* (the order of the rows in the file):

* with the ``home_x/y/z`` columns (collected by :func:`tendonlab.control.collect`), as a jump of
  the home tip: the median of the ``window`` home tips after a row against the median of the
  ``window`` before it;
* without them (the ARM-Lab data, older files), from the grid itself: along a line of the grid
  (consecutive rows that differ in one cable) the tip moves smoothly, so a row is predicted by
  extrapolating the two rows before it, and the row before it by extrapolating the two after.
  A step of ``o`` between rows ``r - 1`` and ``r`` misses both predictions by ``+o`` and
  ``-o``; a single bad row (an outlier) misses them unequally and is not a shift. A step is
  kept only if it persists: the rows collected after it, compared with their grid neighbours
  collected before it (one and two steps lower on a cable), are offset by more than ``jump_mm``
  (a noisy stretch of rows is not). A dataset that is not a grid has no lines to check.

Both report each shift with its first row, the offset vector and the rows collected from it on
(to the next shift or the end). Nothing in the data is changed. Example::

    report = check_shifts(Dataset.load("measured.csv"))
    for shift in report.shifts:
        print(shift.row, shift.size_mm, shift.rows_after)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["Shift", "ShiftReport", "check_shifts"]

#: A jump of the home tip (or a grid step's miss) above this is a shift, mm.
DEFAULT_JUMP_MM = 2.0
#: Home tips on each side of a row whose medians are compared.
DEFAULT_WINDOW = 5


@dataclass
class Shift:
    """One shift: ``row`` the first row (0-based, collection order) measured after it, its
    ``action`` (mm), the ``offset_mm`` vector (after minus before, mm) and its ``size_mm``, and
    ``rows_after``: the rows from ``row`` to the next shift or the end of the data.

    Examples
    --------
    >>> from tendonlab.data import Dataset
    >>> home = np.zeros((8, 3)); home[4:, 0] = 3.0
    >>> actions = np.arange(8.0)[:, None] * [1.0, 0.0, 0.0]
    >>> data = Dataset(actions, home + [0.0, 0.0, 110.0], extra={"home_x": home[:, 0], "home_y": home[:, 1], "home_z": home[:, 2] + 110.0})
    >>> shift = check_shifts(data, window=2).shifts[0]
    >>> shift.row, shift.offset_mm, shift.size_mm, shift.rows_after
    (4, [3.0, 0.0, 0.0], 3.0, 4)
    """

    row: int
    action: list[float]
    offset_mm: list[float]
    size_mm: float
    rows_after: int


@dataclass
class ShiftReport:
    """What :func:`check_shifts` found: ``method`` (``"home tips"`` or ``"grid neighbours"``),
    the threshold ``jump_mm``, the ``rows`` checked, the ``shifts`` and the rows that looked like
    single outliers on a grid line (``outliers``, not shifts).

    Examples
    --------
    >>> from tendonlab.data import Dataset
    >>> home = np.zeros((8, 3)); home[4:, 0] = 3.0
    >>> actions = np.arange(8.0)[:, None] * [1.0, 0.0, 0.0]
    >>> data = Dataset(actions, home + [0.0, 0.0, 110.0], extra={"home_x": home[:, 0], "home_y": home[:, 1], "home_z": home[:, 2] + 110.0})
    >>> report = check_shifts(data, window=2)
    >>> report.method, report.rows, report.ok, len(report.shifts)
    ('home tips', 8, False, 1)
    """

    method: str
    jump_mm: float
    rows: int
    shifts: list[Shift] = field(default_factory=list)
    outliers: list[int] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when no shift was found."""
        return not self.shifts

    def to_dict(self) -> dict:
        """The report, JSON-ready."""
        return {**asdict(self), "ok": self.ok}


def check_shifts(dataset, *, jump_mm: float = DEFAULT_JUMP_MM, window: int = DEFAULT_WINDOW) -> ShiftReport:
    """Find steps of the robot or the tip marker during a collection (see the module docstring).

    ``dataset``: a :class:`~tendonlab.data.Dataset`, rows in collection order; ``jump_mm``: the
    smallest offset reported (mm, > 0); ``window``: home tips compared on each side (>= 1).

    Examples
    --------
    >>> from tendonlab.data import Dataset
    >>> home = np.zeros((8, 3)); home[4:, 0] = 3.0
    >>> actions = np.arange(8.0)[:, None] * [1.0, 0.0, 0.0]
    >>> data = Dataset(actions, home + [0.0, 0.0, 110.0], extra={"home_x": home[:, 0], "home_y": home[:, 1], "home_z": home[:, 2] + 110.0})
    >>> [(s.row, s.size_mm) for s in check_shifts(data, window=2).shifts]
    [(4, 3.0)]
    >>> check_shifts(data, jump_mm=5.0, window=2).ok
    True
    """
    if not (np.isfinite(jump_mm) and jump_mm > 0):
        raise ValueError(f"jump_mm must be a positive number of mm, got {jump_mm}")
    if int(window) != window or window < 1:
        raise ValueError(f"window must be a whole number >= 1, got {window}")
    home = dataset.home_tips
    if home is not None:
        found, outliers = _home_jumps(home, jump_mm, int(window)), []
        method = "home tips"
    else:
        found, outliers = _grid_steps(dataset.actions, dataset.tips, jump_mm)
        method = "grid neighbours"
    rows, offsets = [r for r, _ in found], [o for _, o in found]
    ends = rows[1:] + [len(dataset)]
    shifts = [
        Shift(int(r), dataset.actions[r].round(6).tolist(), np.round(o, 4).tolist(), round(float(np.linalg.norm(o)), 4), int(e - r))
        for r, o, e in zip(rows, offsets, ends)
    ]
    return ShiftReport(method, float(jump_mm), len(dataset), shifts, [int(i) for i in outliers])


def _home_jumps(home: np.ndarray, jump_mm: float, w: int) -> list[tuple[int, np.ndarray]]:
    """``[(row, offset)]``: rows where the median home tip of the ``w`` rows from it differs by
    more than ``jump_mm`` from the median of the ``w`` rows before it (the largest of each run)."""
    n = len(home)
    jumps = np.zeros(n)
    offsets = np.zeros((n, 3))
    for r in range(1, n):
        offset = np.median(home[r : r + w], axis=0) - np.median(home[max(0, r - w) : r], axis=0)
        offsets[r] = offset
        jumps[r] = np.linalg.norm(offset)
    found = []
    r = 1
    while r < n:
        if jumps[r] > jump_mm:
            stop = r
            while stop + 1 < n and jumps[stop + 1] > jump_mm:
                stop += 1
            # Of the rows whose windows straddle the jump, the one where the means split best.
            split = [np.linalg.norm(home[c : c + w].mean(axis=0) - home[max(0, c - w) : c].mean(axis=0)) for c in range(r, stop + 1)]
            best = r + int(np.argmax(split))
            found.append((best, offsets[best]))
            r = stop + 1
        else:
            r += 1
    return found


def _line_step(actions: np.ndarray, i: int, j: int) -> tuple[int, float] | None:
    """``(cable, step mm)`` when rows ``i`` and ``j`` differ in exactly one cable, else None."""
    diff = actions[j] - actions[i]
    moved = np.flatnonzero(np.abs(diff) > 1e-9)
    if len(moved) != 1:
        return None
    return int(moved[0]), float(diff[moved[0]])


def _grid_steps(actions: np.ndarray, tips: np.ndarray, jump_mm: float) -> tuple[list[tuple[int, np.ndarray]], list[int]]:
    """Shifts ``[(row, offset)]`` and outlier rows from extrapolation along grid lines."""
    n = len(actions)
    steps = [None] + [_line_step(actions, i - 1, i) for i in range(1, n)]  # steps[i]: from row i-1 to i

    def along(i: int, j: int, k: int) -> bool:  # rows i, j, k consecutive on one grid line
        a, b = steps[j], steps[k]
        return a is not None and b is not None and a[0] == b[0] and j == i + 1 and k == j + 1

    found, outliers = [], []
    grid = None
    for r in range(2, n - 1):
        if not (along(r - 2, r - 1, r) and along(r - 1, r, r + 1)):
            continue
        h0, h1, h2 = steps[r - 1][1], steps[r][1], steps[r + 1][1]
        left = tips[r] - (tips[r - 1] + (tips[r - 1] - tips[r - 2]) * (h1 / h0))  # r against the line before it
        right = tips[r - 1] - (tips[r] + (tips[r] - tips[r + 1]) * (h1 / h2))  # r-1 against the line after
        size_l, size_r = np.linalg.norm(left), np.linalg.norm(right)
        if size_l <= jump_mm or size_r <= jump_mm:
            continue
        grid = grid or _grid_index(actions, steps)
        if np.linalg.norm(left + right) < 0.5 * min(size_l, size_r) and _persists(actions, tips, grid, r, jump_mm):
            found.append((r, (left - right) / 2.0))
        else:
            outliers.append(r)
    return found, sorted(set(outliers))


#: Rows after a candidate shift that are compared with rows collected before it.
_PERSIST_ROWS = 100


def _grid_index(actions: np.ndarray, steps: list) -> tuple[float, dict]:
    """The grid step (mm, the median single-cable step between rows) and row by grid point."""
    sizes = [abs(s[1]) for s in steps if s is not None]
    step = float(np.median(sizes)) if sizes else 1.0
    return step, {tuple(p): i for i, p in enumerate(np.round(actions / step).astype(np.int64).tolist())}


def _persists(actions: np.ndarray, tips: np.ndarray, grid: tuple[float, dict], r: int, jump_mm: float) -> bool:
    """Whether the rows collected after row ``r`` are offset against rows collected before it.

    For rows ``i`` after ``r`` whose grid neighbours one and two steps lower on some cable
    (``j``, ``k``) were collected before ``r``, the second difference
    ``(tip_i - tip_j) - (tip_j - tip_k)`` is the offset where the step persists and about zero
    where the rows near ``r`` were only noisy; the median over them decides.
    """
    step, key = grid
    misses = []
    for i in range(r, min(len(actions), r + _PERSIST_ROWS)):
        grid = np.round(actions[i] / step).astype(np.int64)
        for cable in range(actions.shape[1]):
            one, two = grid.copy(), grid.copy()
            one[cable] -= 1
            two[cable] -= 2
            j, k = key.get(tuple(one)), key.get(tuple(two))
            if j is not None and k is not None and j < r and k < r:
                misses.append((tips[i] - tips[j]) - (tips[j] - tips[k]))
    return len(misses) >= 5 and float(np.linalg.norm(np.median(misses, axis=0))) > jump_mm
