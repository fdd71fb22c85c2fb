"""The rails of a cable-driven robot: how far each cable may be pulled, and the one check of it.

A displacement is how far a cable is pulled (shortened) from home, in mm, ``>= 0``. Every command
that leaves the library for a robot (simulated, twin or bench) goes through :meth:`Rails.check`,
which refuses, never clips: float round-off of at most :data:`ROUNDOFF_MM` past a rail (a sum
like ``0.1 + 0.2``, a canonical shift) is the only thing it lets pass, returned on the rail.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Float round-off (mm) past a rail that is not a command off it: the one tolerance of the rails.
ROUNDOFF_MM = 1e-9


class RailError(ValueError):
    """A displacement command outside the rails, not finite, or of the wrong shape.

    Examples
    --------
    >>> Rails(3, 10.0).check([[0.0, 5.0, 12.0]])
    Traceback (most recent call last):
    ...
    tendonlab.rails.RailError: command: row 0, cable 3: 12 mm is above the rail maximum 10 mm
    """


@dataclass(frozen=True)
class Rails:
    """Travel limits of ``n_cables`` cables: each may be pulled ``0 .. max_displacement`` mm.

    Example::

        rails = Rails(3, 10.0)
        rails.check([[0.0, 5.0, 10.0]])                 # returned as a float array
        rails.check([[0.0, 5.0, 12.0]])                 # RailError naming cable 3, 12 mm and the 10 mm limit
        rails.check([[0.0, 5.0, 10.0 + 1e-12]])         # round-off: returned as [0, 5, 10]
    """

    n_cables: int = 3
    max_displacement: float = 10.0

    def __post_init__(self) -> None:
        if int(self.n_cables) != self.n_cables or self.n_cables < 3:
            raise ValueError(f"n_cables must be an integer >= 3, got {self.n_cables}")
        if not np.isfinite(self.max_displacement) or self.max_displacement <= 0:
            raise ValueError(f"max_displacement must be a positive number of mm, got {self.max_displacement}")

    def check(self, d, *, what: str = "command") -> np.ndarray:
        """Return ``d`` as a float array if every displacement is on the rails, else raise.

        ``d``: ``(n_cables,)`` or ``(N, n_cables)`` mm (an array, a list or a torch tensor). Values
        within :data:`ROUNDOFF_MM` past a rail are float round-off, returned on the rail. The
        error names the row (for a batch), the cable (1-based, as on the bench), the value and the
        limit it breaks.
        """
        arr = d.detach().cpu().numpy().astype(float) if hasattr(d, "detach") else np.asarray(d, dtype=float)
        if arr.ndim not in (1, 2) or arr.shape[-1] != self.n_cables:
            raise RailError(
                f"{what}: expected {self.n_cables} displacements (one per cable), got shape {arr.shape}"
            )
        if arr.size == 0:
            return arr
        low, high = arr.min(), arr.max()  # NaN makes both comparisons below fail
        if low >= 0.0 and high <= self.max_displacement:
            return arr
        bad = ~np.isfinite(arr) | (arr < -ROUNDOFF_MM) | (arr > self.max_displacement + ROUNDOFF_MM)
        if bad.any():
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            value = arr[index]
            cable = index[-1] + 1
            row = f"row {index[0]}, " if arr.ndim == 2 else ""
            if not np.isfinite(value):
                reason = f"{value} is not a finite displacement"
            elif value < 0:
                reason = f"{value:.12g} mm is below the rail minimum 0 mm"
            else:
                reason = f"{value:.12g} mm is above the rail maximum {self.max_displacement:g} mm"
            raise RailError(f"{what}: {row}cable {cable}: {reason}")
        return np.clip(arr, 0.0, self.max_displacement)  # round-off only: everything else was refused

    def to_dict(self) -> dict:
        """``{"n_cables", "max_displacement"}`` (mm), JSON-ready."""
        return {"n_cables": int(self.n_cables), "max_displacement": float(self.max_displacement)}
