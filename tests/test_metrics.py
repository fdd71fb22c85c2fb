"""The one error-statistics function."""

from __future__ import annotations

import numpy as np
import pytest

from tendonlab.metrics import error_stats


def test_error_stats_closed_form_and_key_names():
    e = np.array([0.05, 0.2, 0.4, 1.0, 3.0])
    s = error_stats(e, quantiles=(0.95, 0.99), within=(0.5, 0.1))
    assert list(s) == ["mean_mm", "max_mm", "min_mm", "median_mm", "p95_mm", "p99_mm", "within_0.5mm", "within_0.1mm"]
    assert s["mean_mm"] == pytest.approx(0.93) and s["median_mm"] == 0.4
    assert s["max_mm"] == 3.0 and s["min_mm"] == 0.05
    assert s["p95_mm"] == pytest.approx(1.0 + 0.8 * 2.0) and s["p95_mm"] == float(np.percentile(e, 95))
    assert s["p99_mm"] == float(np.quantile(e, 0.99))
    assert s["within_0.5mm"] == 0.6 and s["within_0.1mm"] == 0.2
    assert all(type(v) is float for v in s.values())
    assert list(error_stats(e)) == ["mean_mm", "max_mm", "min_mm", "median_mm"]


def test_error_stats_refuses_bad_input_naming_it():
    with pytest.raises(ValueError, match=r"non-empty \(N,\).*shape \(0,\)"):
        error_stats([])
    with pytest.raises(ValueError, match=r"shape \(2, 3\)"):
        error_stats(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="quantile 95"):
        error_stats([1.0], quantiles=(95,))
    with pytest.raises(ValueError, match="within=0"):
        error_stats([1.0], within=(0,))
