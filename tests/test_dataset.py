"""Dataset formats: round trips, the ARM-Lab layout, and malformed files refused with the line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.cli import main
from tendonlab.data import Dataset, DatasetError, detect_format, read_dataset
from tendonlab.data.tables import read_table, write_table


def small_dataset(n=40, seed=0) -> Dataset:
    rng = np.random.default_rng(seed)
    actions = np.round(rng.uniform(0, 10, (n, 3)), 1)
    actions[:, 0] = 0.0
    actions = np.unique(actions, axis=0)
    tips = rng.normal(0, 50, (len(actions), 3))
    return Dataset(actions, tips, {"robot": "test", "structure": "structure1", "source": "unit test", "created": "2024-05-01T12:00:00+00:00"})


@pytest.mark.parametrize("name", ["d.parquet", "d.csv", "d.txt"])
def test_round_trip_keeps_rows_and_metadata(tmp_path, name):
    ds = small_dataset()
    path = tmp_path / name
    ds.save(path)
    back = read_dataset(path)
    assert_allclose(back.actions, ds.actions, atol=1e-12)
    assert_allclose(back.tips, ds.tips, rtol=1e-9)
    if name != "d.txt":  # the ARM-Lab text format has no place for metadata
        for key in ("robot", "structure", "units", "source", "created"):
            assert back.metadata[key] == ds.metadata[key]
        assert back.fingerprint() == ds.fingerprint()


def test_never_overwrites_a_dataset(tmp_path):
    ds = small_dataset()
    path = tmp_path / "d.parquet"
    ds.save(path)
    with pytest.raises(DatasetError, match="exists already"):
        ds.save(path)
    ds.save(path, overwrite=True)


def test_armlab_layout_is_detected_and_converted_from_tenths(tmp_path):
    path = tmp_path / "armlab.csv"
    path.write_text("0,0,1,-43.06682,-144.2242,276.5916\n0,0,2,-42.27864,-144.2162,275.8995\n3,0,0,1,2,3\n")
    assert detect_format(path) == "armlab"
    ds = read_dataset(path)
    assert_allclose(ds.actions, [[0, 0, 0.1], [0, 0, 0.2], [0.3, 0, 0]])
    assert ds.actions[2, 0] == 0.3  # divided, not multiplied by 0.1: exact
    assert ds.metadata["frame"] == "tracker"


def test_armlab_export_refuses_what_tenths_cannot_hold(tmp_path):
    ds = Dataset([[0.0, 0.0, 0.25]], [[1.0, 2.0, 3.0]])
    with pytest.raises(DatasetError, match="not a multiple of 0.1 mm"):
        ds.save(tmp_path / "x.txt")


def test_real_armlab_file_reads(armlab_csv):
    ds = read_dataset(armlab_csv)
    assert len(ds) == 27225
    assert ds.actions.max() == 10.0 and ds.actions.min() == 0.0
    assert (ds.actions.min(axis=1) == 0).all()
    assert_allclose(ds.tips[0], [-43.06682, -144.2242, 276.5916])


@pytest.mark.parametrize(
    "content, fmt, message",
    [
        ("0,0,1,1,2,3\n0,0,2,1,2\n", "armlab", "line 2: 5 columns, expected 6"),
        ("0,0,1,1,2,3\n0,0,2,1,nan,3\n", "armlab", "line 2: tip coordinate in column 2 is not a number"),
        ("0,0,1,1,2,3\n0,-1,2,1,2,3\n", "armlab", "line 2: displacement d2 = -0.1 mm is negative"),
        ("0,0,1,1,2,3\n0,0,101,1,2,3\n", "armlab", "line 2: displacement d3 = 10.1 mm is above the maximum 10 mm"),
        ("0,0,1,1,2,3\n0,0,2,1,2,3\n0,0,1,4,5,6\n", "armlab", "line 3: action .* repeats the action of line 1"),
        ("d1,d2,d3,x,y,z\n0,0,1,1,2,3\n0,0,x,1,2,3\n", "csv", "line 3: 'x' is not a number"),
        ("a,b,c,x,y,z\n0,0,1,1,2,3\n", "csv", "line 1: header"),
    ],
)
def test_malformed_files_are_refused_with_file_line_and_reason(tmp_path, content, fmt, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(DatasetError, match=message) as info:
        read_dataset(path, format=fmt)
    assert str(path) in str(info.value)


def test_csv_with_or_without_header_and_with_comments(tmp_path):
    ds = small_dataset(10)
    ds.save(tmp_path / "a.csv")
    lines = (tmp_path / "a.csv").read_text().splitlines()
    assert lines[0] == "d1,d2,d3,x,y,z"  # the header first: the metadata are in a.csv.meta.json
    (tmp_path / "b.csv").write_text("\n".join(lines[1:]) + "\n")  # rows only, as 6 columns: ARM-Lab layout
    assert detect_format(tmp_path / "b.csv") == "armlab"
    back = read_dataset(tmp_path / "b.csv", format="csv")
    assert_allclose(back.actions, ds.actions)


def test_dataset_split_is_seeded_and_disjoint():
    ds = small_dataset(100)
    a, b = ds.split(0.2, seed=1)
    a2, _ = ds.split(0.2, seed=1)
    assert len(a) + len(b) == len(ds)
    assert_allclose(a.actions, a2.actions)
    keys = {tuple(r) for r in a.actions} & {tuple(r) for r in b.actions}
    assert not keys


def test_dataset_constructor_validates():
    with pytest.raises(DatasetError, match="repeats"):
        Dataset([[0, 0, 1.0], [0, 0, 1.0]], np.zeros((2, 3)))
    with pytest.raises(DatasetError, match="tips must be"):
        Dataset([[0, 0, 1.0]], np.zeros((2, 3)))


def test_tables_accept_header_or_not(tmp_path):
    write_table(tmp_path / "p.csv", [[1, 2, 3], [4, 5, 6]], ["x", "y", "z"])
    assert (tmp_path / "p.csv").read_text().startswith("x,y,z\n")
    assert_allclose(read_table(tmp_path / "p.csv", ["x", "y", "z"]), [[1, 2, 3], [4, 5, 6]])
    (tmp_path / "q.csv").write_text("1,2,3\n4,5,6\n")
    assert_allclose(read_table(tmp_path / "q.csv", ["x", "y", "z"]), [[1, 2, 3], [4, 5, 6]])
    (tmp_path / "r.csv").write_text("x,y,z\n1,2,3\n4,5\n")
    with pytest.raises(DatasetError, match="line 3: 2 columns, expected 3"):
        read_table(tmp_path / "r.csv", ["x", "y", "z"])
    (tmp_path / "s.csv").write_text("x,y,z\n1,nan,3\n")
    with pytest.raises(DatasetError, match="line 2"):
        read_table(tmp_path / "s.csv", ["x", "y", "z"])


def test_rails_and_frame_come_from_the_metadata():
    from tendonlab.rails import Rails

    actions = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 2.5]])
    tips = np.array([[0.0, 0.0, 110.0], [1.0, 2.0, 109.0]])
    measured = Dataset(actions, tips, {"frame": "tracker", "max_displacement": 2.5})
    assert measured.rails == Rails(3, 2.5) and measured.frame == "tracker"
    default = Dataset(actions, tips)
    assert default.rails == Rails(3, 10.0) and default.frame == "base"


def test_created_is_the_files_own_or_absent(tmp_path, capsys):
    lab = tmp_path / "lab.txt"
    lab.write_text("0,0,1,1,2,3\n0,0,2,1,2,3\n")
    assert "created" not in read_dataset(lab).metadata  # the ARM-Lab format has no such field: none is made up
    ds = small_dataset()
    ds.save(tmp_path / "d.parquet")
    for _ in range(2):  # read twice, later: the time the rows were made, never the time of reading
        assert read_dataset(tmp_path / "d.parquet").metadata["created"] == "2024-05-01T12:00:00+00:00"
    assert main(["dataset", "info", "--data", str(tmp_path / "d.parquet"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["metadata"]["created"] == "2024-05-01T12:00:00+00:00"
    assert main(["dataset", "info", "--data", str(lab), "--json"]) == 0
    assert "created" not in json.loads(capsys.readouterr().out)["metadata"]
