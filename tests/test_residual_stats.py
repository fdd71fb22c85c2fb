"""Residual statistics: the calibration report's summary of (N, 3) residual vectors."""

from __future__ import annotations

import numpy as np
import pytest

from tendonlab.metrics import error_stats, residual_stats


def test_residual_stats_keys_and_values_agree_with_error_stats():
    r = np.random.default_rng(3).normal(0.0, 0.4, (200, 3))
    s = residual_stats(r)
    assert list(s) == ["n", "mean", "median", "max", "rms", "p95", "per_axis"]
    e = np.linalg.norm(r, axis=1)
    base = error_stats(e, quantiles=(0.95,))
    assert (s["mean"], s["median"], s["max"], s["p95"]) == (base["mean_mm"], base["median_mm"], base["max_mm"], base["p95_mm"])
    assert s["p95"] == float(np.percentile(e, 95)) and s["rms"] == pytest.approx(np.sqrt(np.mean(e**2)))
    assert s["n"] == 200 and list(s["per_axis"]) == ["x", "y", "z"]
    assert s["per_axis"]["y"]["bias"] == pytest.approx(r[:, 1].mean())


def test_residual_stats_of_no_rows_and_of_one_vector():
    assert residual_stats(np.zeros((0, 3))) == {"n": 0}
    one = residual_stats([3.0, 4.0, 0.0])
    assert one["n"] == 1 and one["mean"] == one["max"] == one["rms"] == 5.0


def test_residual_stats_refuses_vectors_that_are_not_3d():
    with pytest.raises(ValueError, match=r"residual_stats: residuals_mm must be \(N, 3\).*shape \(4, 2\)"):
        residual_stats(np.zeros((4, 2)))
