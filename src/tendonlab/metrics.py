"""Error statistics: the one summary of a set of distances (mm) that every report prints."""

from __future__ import annotations

import numpy as np

__all__ = ["error_stats"]


def error_stats(errors_mm, *, quantiles=(), within=()) -> dict:
    """Summary of distances ``errors_mm`` ``(N,)`` mm (N >= 1), e.g. final tip errors.

    Always ``mean_mm``, ``max_mm``, ``min_mm`` (the thesis's three), ``median_mm``; then for each quantile ``q`` in
    ``quantiles`` (a fraction in [0, 1], linear interpolation) ``p{100 q}_mm`` (``0.99`` gives
    ``p99_mm``); then for each tolerance ``t`` mm in ``within`` the fraction of errors below it,
    ``within_{t}mm`` (``0.5`` gives ``within_0.5mm``). All values are Python floats.
    """
    e = np.asarray(errors_mm, dtype=float)
    if e.ndim != 1 or len(e) == 0:
        raise ValueError(f"error_stats: errors_mm must be a non-empty (N,) array of mm, got shape {e.shape}")
    out = {
        "mean_mm": float(e.mean()),
        "max_mm": float(e.max()),
        "min_mm": float(e.min()),
        "median_mm": float(np.median(e)),
    }
    for q in quantiles:
        if not 0.0 <= q <= 1.0:
            raise ValueError(f"error_stats: quantile {q!r} must be a fraction in [0, 1]")
        out[f"p{round(100 * q, 6):g}_mm"] = float(np.quantile(e, q))
    for t in within:
        if not t > 0:
            raise ValueError(f"error_stats: tolerance within={t!r} mm must be > 0")
        out[f"within_{t:g}mm"] = float(np.mean(e < t))
    return out
