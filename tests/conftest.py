"""Shared fixtures. Tests that need the ARM-Lab data skip when ``../shared`` is not beside the clone."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ARMLAB_CSV = REPO.parent / "shared" / "data" / "armlab" / "measured.csv"


@pytest.fixture
def armlab_csv() -> Path:
    if not ARMLAB_CSV.exists():
        pytest.skip(f"ARM-Lab data not found at {ARMLAB_CSV}")
    return ARMLAB_CSV
