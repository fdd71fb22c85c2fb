"""Error statistics: the one summary of a set of distances (mm) that every report prints.

:func:`error_stats` summarises distances ``(N,)`` mm; :func:`residual_stats` summarises residual
vectors ``(N, 3)`` mm (the calibration report's format) on top of it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["error_stats", "residual_stats"]


def error_stats(errors_mm, *, quantiles=(), within=()) -> dict:
    """Summary of distances ``errors_mm`` ``(N,)`` mm (N >= 1), e.g. final tip errors.

    Always ``mean_mm``, ``max_mm``, ``min_mm`` (the thesis's three), ``median_mm``; then for each quantile ``q`` in
    ``quantiles`` (a fraction in [0, 1], linear interpolation) ``p{100 q}_mm`` (``0.99`` gives
    ``p99_mm``); then for each tolerance ``t`` mm in ``within`` the fraction of errors below it,
    ``within_{t}mm`` (``0.5`` gives ``within_0.5mm``). All values are Python floats.

    Examples
    --------
    >>> stats = error_stats([0.2, 0.4, 1.2], quantiles=(0.5,), within=(0.5,))
    >>> {k: round(v, 3) for k, v in stats.items()}
    {'mean_mm': 0.6, 'max_mm': 1.2, 'min_mm': 0.2, 'median_mm': 0.4, 'p50_mm': 0.4, 'within_0.5mm': 0.667}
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


def residual_stats(residuals_mm) -> dict:
    """Summary of residual vectors ``residuals_mm`` ``(N, 3)`` mm (model - measured), e.g. a calibration's.

    ``n`` rows; ``mean``, ``median``, ``max``, ``p95`` (from :func:`error_stats`) and ``rms`` of
    their Euclidean lengths, mm; ``per_axis``: for ``x``, ``y``, ``z`` the mean absolute error,
    the RMS and the mean (``bias``), mm. A ``(3,)`` vector is one row; no rows give ``{"n": 0}``.
    The keys are those of the calibration file's report (``before`` / ``after``).

    Examples
    --------
    >>> s = residual_stats([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]])
    >>> s["n"], round(s["mean"], 3), round(s["max"], 3), round(s["rms"], 3)
    (2, 3.0, 5.0, 3.606)
    >>> {k: round(v, 3) for k, v in s["per_axis"]["x"].items()}
    {'mean_abs': 1.5, 'rms': 2.121, 'bias': 1.5}
    """
    r = np.atleast_2d(np.asarray(residuals_mm, dtype=float))
    if r.ndim != 2 or r.shape[1] != 3:
        raise ValueError(f"residual_stats: residuals_mm must be (N, 3) vectors of mm, got shape {r.shape}")
    e = np.linalg.norm(r, axis=1)
    if len(e) == 0:
        return {"n": 0}
    s = error_stats(e, quantiles=(0.95,))
    return {
        "n": int(len(e)),
        "mean": s["mean_mm"],
        "median": s["median_mm"],
        "max": s["max_mm"],
        "rms": float(np.sqrt(np.mean(e * e))),
        "p95": s["p95_mm"],
        "per_axis": {
            axis: {
                "mean_abs": float(np.abs(r[:, k]).mean()),
                "rms": float(np.sqrt(np.mean(r[:, k] ** 2))),
                "bias": float(r[:, k].mean()),
            }
            for k, axis in enumerate("xyz")
        },
    }
