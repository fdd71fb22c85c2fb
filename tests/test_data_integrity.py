"""Nothing on disk lies: a damaged dataset file is refused, never read with other values or other
metadata, and a failed overwrite leaves the old file and its metadata as they were."""

from __future__ import annotations

import errno
import os

import numpy as np
import pytest

from tendonlab import atomic
from tendonlab.data import Dataset, read_dataset
from tendonlab.data import formats as F
from tendonlab.data import sidecar as S
from tendonlab.errors import DatasetError
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid


def _dataset(frame: str, robot: str, shift: float = 0.0) -> Dataset:
    actions = action_grid(3, 2.5, 10.0)
    tips = ConstantCurvature().forward(actions) + shift
    extra = {"t": np.arange(len(actions), dtype=float) * 0.1}
    return Dataset(actions, tips, {"frame": frame, "robot": robot, "max_displacement": 10.0}, extra)


def _same(a: Dataset, b: Dataset) -> bool:
    meta = [{k: v for k, v in d.metadata.items() if k != "source"} for d in (a, b)]  # the reader adds the path read
    return (np.array_equal(a.actions, b.actions) and np.array_equal(a.tips, b.tips) and meta[0] == meta[1]
            and a.extra.keys() == b.extra.keys() and all(np.array_equal(a.extra[k], b.extra[k]) for k in a.extra))


def _flips(path, count: int, seed: int):
    """``count`` copies of the file's bytes, each with one bit flipped (seeded positions)."""
    data = path.read_bytes()
    rng = np.random.default_rng(seed)
    for position, bit in zip(rng.integers(0, len(data), count), rng.integers(0, 8, count)):
        damaged = bytearray(data)
        damaged[position] ^= 1 << int(bit)
        yield int(position), bytes(damaged)


@pytest.mark.parametrize("suffix", ["parquet", "csv"])
def test_a_flipped_bit_anywhere_is_refused_or_changes_nothing(tmp_path, suffix):
    """The probe: 150 single-bit flips of a Parquet dataset, 112 of them read as other values. Now
    every flip is refused, or reads back exactly what was written; the same for a CSV and its sidecar."""
    original = _dataset("tracker", "bench:socket://127.0.0.1:5020")
    path = tmp_path / f"d.{suffix}"
    original.save(path)
    files = [path] + ([S.sidecar_path(path)] if suffix == "csv" else [])
    refused = 0
    for target in files:
        pristine = target.read_bytes()
        for position, damaged in _flips(target, 150 if target == path else 60, seed=7):
            target.write_bytes(damaged)
            try:
                back = read_dataset(path)
            except DatasetError:
                refused += 1
                continue
            assert _same(back, original), f"a flip at byte {position} of {target.name} was read as other data"
        target.write_bytes(pristine)
    # Most flips are caught; the others land where they change nothing read (a column's description,
    # Parquet statistics and padding): 118 of 150 for Parquet, all but the descriptions for CSV.
    assert refused >= 0.5 * (150 + 60 * (len(files) - 1))
    assert _same(read_dataset(path), original)


def test_four_zero_bytes_in_the_values_are_refused(tmp_path):
    """The probe: four zero bytes changed a z from 95.30 to 92.00, read without complaint."""
    original = _dataset("tracker", "bench")
    path = tmp_path / "d.parquet"
    original.save(path)
    data = bytearray(path.read_bytes())
    z = np.float64(original.tips[5, 2]).tobytes()
    at = bytes(data).find(z)
    assert at > 0
    data[at + 4 : at + 8] = b"\0\0\0\0"
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="page|SHA-256|not a readable Parquet"):
        read_dataset(path)


def test_a_disk_full_during_an_overwrite_leaves_the_old_pair_as_it_was(tmp_path, monkeypatch):
    """The probe: the new sidecar was written before the CSV, and when the CSV failed (ENOSPC) the
    old bench dataset in the tracker frame read back labelled "sim:structure1, base frame"."""
    old = _dataset("tracker", "bench:socket://127.0.0.1:5020")
    new = _dataset("base", "sim:structure1", shift=3.0)
    path = tmp_path / "d.csv"
    old.save(path)

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    for where, name in ((F.os, "fsync"), (S, "atomic_open")):  # the CSV's bytes, then its sidecar
        with monkeypatch.context() as m:
            m.setattr(where, name, full)
            with pytest.raises(OSError, match="No space left"):
                new.save(path, overwrite=True)
        back = read_dataset(path)
        assert _same(back, old) and back.metadata["robot"].startswith("bench") and back.frame == "tracker"
        assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv", "d.csv.meta.json"]  # no temporary file left


def test_a_crash_between_the_two_renames_leaves_a_pair_that_is_refused(tmp_path, monkeypatch):
    old = _dataset("tracker", "bench")
    path = tmp_path / "d.csv"
    old.save(path)
    real = os.replace
    calls = []

    def replace(src, dst):
        calls.append(os.path.basename(dst))
        if os.path.basename(dst) == "d.csv":  # the sidecar is in place, the CSV's rename never happens
            raise KeyboardInterrupt("the process died here")
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        _dataset("base", "sim:structure1", shift=3.0).save(path, overwrite=True)
    monkeypatch.undo()
    assert calls == ["d.csv.meta.json", "d.csv"]
    with pytest.raises(DatasetError, match="does not match its sidecar d.csv.meta.json .*recorded 61 rows"):
        read_dataset(path)
