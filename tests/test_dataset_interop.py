"""Dataset interop: pandas, plain CSV files with a metadata sidecar, the optional collected
columns in every format, and the check for shifts during a collection."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from tendonlab.control import collect
from tendonlab.data import Dataset, DatasetError
from tendonlab.data.checks import check_shifts
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid
from tendonlab.robots import make_robot
from tendonlab.trajectories import circle_from_model, load_trajectory

MODEL = ConstantCurvature()


def _with_extras(n_markers=2):
    grid = action_grid(3, 2.0, 10.0)
    n = len(grid)
    rng = np.random.default_rng(0)
    extra = {"t": np.arange(n) * 0.25, "frame": np.arange(n) * 3.0 + 7, "home_x": rng.normal(0, 0.05, n)}
    extra["home_y"] = rng.normal(0, 0.05, n)
    extra["home_z"] = 110 + rng.normal(0, 0.05, n)
    for k in range(1, n_markers + 1):
        for a in "xyz":
            extra[f"m{k}_{a}"] = rng.normal(0, 1, n)
    if n_markers >= 2:
        extra["m2_y"][3] = np.nan  # an occluded marker
    return Dataset(grid, MODEL.forward(grid), {"robot": "test", "frame": "base"}, extra)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_optional_columns_round_trip_through_every_format_that_holds_them(tmp_path, suffix):
    ds = _with_extras()
    ds.save(tmp_path / f"d{suffix}")
    back = Dataset.load(tmp_path / f"d{suffix}")
    assert list(back.extra) == ["t", "frame", "home_x", "home_y", "home_z", *[f"m{k}_{a}" for k in (1, 2) for a in "xyz"]]
    for name, values in ds.extra.items():
        assert_allclose(back.extra[name], values, rtol=0, atol=0)
    assert back.markers.shape == (len(ds), 2, 3) and np.isnan(back.markers[3, 1, 1])
    assert back.frames.dtype == np.int64 and back.frames[1] == 10
    assert_allclose(back.home_tips, np.column_stack([ds.extra[f"home_{a}"] for a in "xyz"]))
    assert back.fingerprint() == ds.fingerprint()  # rows only: a model's data stays identified
    assert len(back.subset(np.arange(5)).extra["t"]) == 5
    with pytest.raises(DatasetError, match="ARM-Lab format holds d1,d2,d3,x,y,z only; this dataset also has t, frame"):
        ds.save(tmp_path / "d.txt")
    assert not (tmp_path / "d.txt").exists()


def test_old_files_are_still_read(tmp_path):
    """A CSV of an earlier version (a ``# tendonlab:`` first line, no optional columns)."""
    old = tmp_path / "old.csv"
    old.write_text('# tendonlab: {"robot": "old", "frame": "tracker", "max_displacement": 10.0}\nd1,d2,d3,x,y,z\n0.0,0.0,1.0,1.0,2.0,3.0\n')
    ds = Dataset.load(old)
    assert ds.metadata["robot"] == "old" and ds.frame == "tracker" and ds.extra == {} and ds.home_tips is None
    traj = tmp_path / "old_traj.csv"
    traj.write_text('# tendonlab-trajectory: {"kind": "circle"}\nx,y,z\n1.0,2.0,3.0\n')
    assert load_trajectory(traj).metadata["kind"] == "circle"


def test_bad_optional_columns_are_refused_naming_them(tmp_path, accept_edit):
    ds = _with_extras(0)
    bad = tmp_path / "bad.csv"
    ds.save(bad)
    text = bad.read_text().replace("home_z", "home_w", 1)
    bad.write_text(text)
    accept_edit(bad)
    with pytest.raises(DatasetError, match="unknown column 'home_w'"):
        Dataset.load(bad)
    with pytest.raises(DatasetError, match="row 2: t = -1 must be a finite time >= 0 s"):
        Dataset(ds.actions, ds.tips, {}, {"t": np.where(np.arange(len(ds)) == 2, -1.0, 0.0)})
    with pytest.raises(DatasetError, match="marker 1 has columns"):
        Dataset(ds.actions, ds.tips, {}, {"m1_x": np.zeros(len(ds))})


def test_pandas_round_trip_and_a_plain_read_csv(tmp_path):
    ds = _with_extras()
    df = ds.to_pandas()
    assert list(df.columns)[:6] == ["d1", "d2", "d3", "x", "y", "z"] and df.attrs["tendonlab"]["robot"] == "test"
    back = Dataset.from_pandas(df)
    assert back.fingerprint() == ds.fingerprint() and back.metadata["robot"] == "test"
    assert_allclose(back.markers, ds.markers)
    shuffled = df[["x", "y", "z", "d1", "d2", "d3"]]
    with pytest.raises(DatasetError, match="is not d1..dn,x,y,z"):
        Dataset.from_pandas(shuffled)
    ds.save(tmp_path / "d.csv")
    plain = pd.read_csv(tmp_path / "d.csv")
    assert list(plain.columns) == list(df.columns)
    assert Dataset.from_pandas(plain, {"robot": "again"}).fingerprint() == ds.fingerprint()
    side = json.loads((tmp_path / "d.csv.meta.json").read_text())
    assert side["metadata"]["robot"] == "test" and side["columns"]["home_x"].endswith("mm")


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "tendonlab", *args], capture_output=True, text=True, cwd=cwd)


def test_every_csv_tendonlab_writes_reads_plainly_with_pandas(tmp_path):
    """Datasets (collected), trajectories, forward and predict tables: ``pd.read_csv`` gives the
    documented columns, the metadata sit in the sidecar."""
    with make_robot("sim:structure1", seed=0) as robot:
        collected = collect(robot, tmp_path / "c.csv", actions=action_grid(3, 5.0, 10.0), progress=False)
    assert list(pd.read_csv(tmp_path / "c.csv").columns) == ["d1", "d2", "d3", "x", "y", "z", "t", "home_x", "home_y", "home_z"]
    assert len(pd.read_csv(tmp_path / "c.csv")) == len(collected)
    circle_from_model(MODEL).save(tmp_path / "circle.csv")
    assert list(pd.read_csv(tmp_path / "circle.csv").columns) == ["x", "y", "z"]
    assert load_trajectory(tmp_path / "circle.csv").metadata["kind"] == circle_from_model(MODEL).metadata["kind"]
    pd.DataFrame({"d1": [1.0, 0.0], "d2": [0.0, 2.0], "d3": [0.0, 0.0]}).to_csv(tmp_path / "a.csv", index=False)
    out = _cli("forward", "--robot", "cc", "--actions", str(tmp_path / "a.csv"), "--out", str(tmp_path / "tips.csv"), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    tips = pd.read_csv(tmp_path / "tips.csv")
    assert list(tips.columns) == ["x", "y", "z"] and len(tips) == 2


def test_collect_records_time_home_tips_and_markers(tmp_path):
    with make_robot("sim:structure1", seed=0) as robot:
        ds = collect(robot, tmp_path / "c.parquet", actions=action_grid(3, 5.0, 10.0), progress=False, markers=6)
    assert list(ds.extra)[:4] == ["t", "home_x", "home_y", "home_z"] and ds.markers.shape == (len(ds), 6, 3)
    assert np.all(np.diff(ds.t) >= 0) and ds.t[0] >= 0
    assert np.linalg.norm(ds.home_tips - [0, 0, 110], axis=1).max() < 3.0  # home: nearly straight
    assert_allclose(ds.markers[:, -1], ds.tips, atol=1.0)  # the last marker is at the tip (noise apart)
    assert check_shifts(ds).ok


def test_check_finds_a_jump_of_the_home_tip(tmp_path):
    ds = _with_extras(0)
    home = ds.home_tips.copy()
    home[40:] += [3.0, -2.0, 0.5]  # the tip marker slid after row 40
    extra = dict(ds.extra, home_x=home[:, 0], home_y=home[:, 1], home_z=home[:, 2])
    shifted = Dataset(ds.actions, ds.tips, ds.metadata, extra)
    report = check_shifts(shifted)
    assert report.method == "home tips" and [s.row for s in report.shifts] == [40]
    assert_allclose(report.shifts[0].offset_mm, [3.0, -2.0, 0.5], atol=0.2)
    assert report.shifts[0].rows_after == len(ds) - 40
    spiky = dict(ds.extra, home_x=np.where(np.arange(len(ds)) == 30, 9.0, ds.extra["home_x"]))
    assert check_shifts(Dataset(ds.actions, ds.tips, ds.metadata, spiky)).ok  # one bad row is not a shift


def test_check_finds_a_step_along_the_grid_without_home_columns():
    grid = action_grid(3, 0.5, 10.0)
    tips = MODEL.forward(grid) + np.random.default_rng(1).normal(0, 0.05, (len(grid), 3))
    tips[700:] += [0.0, 4.0, -1.0]
    tips[300] += [5.0, 0.0, 0.0]  # a single outlier: not a shift
    report = check_shifts(Dataset(grid, tips))
    assert report.method == "grid neighbours" and [s.row for s in report.shifts] == [700]
    assert_allclose(report.shifts[0].offset_mm, [0.0, 4.0, -1.0], atol=0.3)
    assert 300 in report.outliers


def test_dataset_check_reports_the_armlab_marker_shift(armlab_csv, tmp_path):
    out = _cli("dataset", "check", "--data", str(armlab_csv), "--json", cwd=tmp_path)
    assert out.returncode == 1, out.stderr  # a shift was found
    report = json.loads(out.stdout)
    assert [s["row"] for s in report["shifts"]] == [25848]  # line 25849: the first row measured after it
    shift = report["shifts"][0]
    assert shift["action"] == [9.3, 0.0, 8.5] and shift["rows_after"] == 1377 and 4.0 < shift["size_mm"] < 7.0
    text = _cli("dataset", "check", "--data", str(armlab_csv), cwd=tmp_path).stdout
    assert "shift at row 25848" in text and "1377 rows" in text
