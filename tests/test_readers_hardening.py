"""Readers refuse what would widen the rails, change the cable count, pass a file cut short or
end in a traceback: each case names the file, the line or field, the value and the limit."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.cli import main
from tendonlab.data import Dataset, DatasetError, read_dataset
from tendonlab.data.tables import read_table, write_table
from tendonlab.data.validation import MAX_CABLES, MAX_MARKERS, OPTIONAL_COLUMNS
from tendonlab.kinematics.constant_curvature import ConstantCurvature
from tendonlab.kinematics.grid import MAX_GRID_ACTIONS, action_grid
from tendonlab.trajectories import Trajectory, load_trajectory

ROW = "0.0,0.0,1.0,1.0,2.0,100.0\n"


def small(n: int = 5, meta: dict | None = None) -> Dataset:
    actions = action_grid(3, 2.5, 10.0)[:n]
    return Dataset(actions, ConstantCurvature().forward(actions), {"frame": "base", **(meta or {})})


# ------------------------------------------------------------------------------ metadata
@pytest.mark.parametrize(
    "meta, message",
    [
        ({"max_displacement": float("nan")}, "max_displacement = nan must be a finite number of mm > 0"),
        ({"max_displacement": float("inf")}, "max_displacement = inf"),
        ({"max_displacement": -5}, "max_displacement = -5"),
        ({"max_displacement": 0}, "max_displacement = 0"),
        ({"max_displacement": "10"}, "max_displacement = '10'"),
        ({"max_displacement": True}, "max_displacement = True"),
        ({"n_cables": 4}, "n_cables = 4"),
        ({"n_cables": 3.5}, "n_cables = 3.5 must be an integer from 3 to 12"),
        ({"frame": "world"}, "frame = 'world' must be one of base, tracker"),
    ],
)
def test_bad_metadata_is_refused_in_every_format(tmp_path, meta, message):
    with pytest.raises(DatasetError, match=message):
        Dataset(small().actions, small().tips, meta)
    with pytest.raises(DatasetError, match="n_cables = 4, but the actions have 3 columns"):
        Dataset(small().actions, small().tips, {"n_cables": 4})
    good = small()
    for name in ("d.csv", "d.parquet"):
        path = tmp_path / name
        good.save(path)
        if name.endswith(".csv"):
            lines = path.read_text().splitlines(keepends=True)
            lines[0] = "# tendonlab: " + json.dumps({**good.metadata, **meta}) + "\n"
            path.write_text("".join(lines))
        else:
            import pyarrow.parquet as pq

            table = pq.read_table(path)
            raw = json.dumps({**good.metadata, **meta}).encode()
            pq.write_table(table.replace_schema_metadata({b"tendonlab": raw}), path)
        with pytest.raises(DatasetError, match=message) as info:
            read_dataset(path)
        assert str(path) in str(info.value)


def test_nan_rails_no_longer_accept_a_1e300_displacement(tmp_path):
    path = tmp_path / "nan.csv"
    path.write_text('# tendonlab: {"max_displacement": NaN}\nd1,d2,d3,x,y,z\n0,0,1e300,1,2,3\n')
    with pytest.raises(DatasetError, match="max_displacement = nan"):
        read_dataset(path)


def test_metadata_that_is_not_an_object_is_refused(tmp_path):
    path = tmp_path / "list.csv"
    path.write_text("# tendonlab: [1, 2]\nd1,d2,d3,x,y,z\n" + ROW)
    with pytest.raises(DatasetError, match="line 1: metadata must be a JSON object, got list"):
        read_dataset(path)
    with pytest.raises(DatasetError, match="metadata must be a mapping"):
        Dataset(small().actions, small().tips, [1, 2])


def test_wide_rails_are_refused_where_the_dataset_meets_a_robot(tmp_path, capsys):
    """A model trained on 0..1000 mm rails (500 mm rows) is refused by predict as by follow."""
    actions = action_grid(3, 2.5, 10.0)
    data = tmp_path / "wide.parquet"
    wide = Dataset(np.vstack([actions, [[500.0, 0.0, 0.0]]]),
                   np.vstack([ConstantCurvature().forward(actions), [[0.0, 0.0, 50.0]]]),
                   {"frame": "base", "max_displacement": 1000})
    assert wide.rails.max_displacement == 1000.0  # the dataset itself is consistent
    wide.save(data)
    ckpt = tmp_path / "wide.safetensors"
    assert main(["train", "supervised", "--data", str(data), "--out", str(ckpt), "--preset", "fast", "--epochs", "2",
                 "--no-progress"]) == 0
    capsys.readouterr()
    targets = tmp_path / "t.csv"
    write_table(targets, [[0.0, 0.0, 100.0]], ["x", "y", "z"])
    out = tmp_path / "d.csv"
    assert main(["predict", "--controller", f"model:{ckpt}", "--targets", str(targets), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "0..1000 mm" in err and "0..10 mm" in err and "--robot" in err
    assert not out.exists()
    assert main(["predict", "--controller", f"model:{ckpt}", "--robot", "cc", "--targets", str(targets),
                 "--out", str(out)]) == 2
    assert "0..1000 mm" in capsys.readouterr().err and not out.exists()
    assert main(["follow", "--controller", f"model:{ckpt}", "--robot", "cc", "--trajectory", str(targets),
                 "--no-progress"]) == 2
    assert "0..1000 mm" in capsys.readouterr().err


def test_predict_refuses_targets_in_another_frame(tmp_path, capsys):
    targets = tmp_path / "tracker.csv"
    Trajectory(np.array([[0.0, 0.0, 100.0]]), {"frame": "tracker"}).save(targets)
    out = tmp_path / "d.csv"
    assert main(["predict", "--controller", "cc", "--targets", str(targets), "--out", str(out)]) == 2
    assert "the targets are in frame 'tracker' but controller cc works in frame 'base'" in capsys.readouterr().err
    base = tmp_path / "base.csv"
    Trajectory(np.array([[0.0, 0.0, 100.0]]), {"frame": "base"}).save(base)
    assert main(["predict", "--controller", "cc", "--robot", "cc", "--targets", str(base), "--out", str(out)]) == 0


# ------------------------------------------------------------------------- column counts
def test_headerless_csv_with_10_columns_is_not_a_7_cable_dataset(tmp_path):
    path = tmp_path / "ten.csv"
    path.write_text("0,0,0,0,0,0,1,1,2,3\n")
    with pytest.raises(DatasetError, match="line 1: 10 columns without a header; a headerless dataset holds 3 cables"):
        read_dataset(path)
    # Declared by a header or the metadata, 7 cables are fine.
    path.write_text("d1,d2,d3,d4,d5,d6,d7,x,y,z\n0,0,0,0,0,0,1,1,2,3\n")
    assert read_dataset(path).n_cables == 7
    path.write_text('# tendonlab: {"n_cables": 7}\n0,0,0,0,0,0,1,1,2,3\n')
    assert read_dataset(path).n_cables == 7
    path.write_text('# tendonlab: {"n_cables": 4}\nd1,d2,d3,d4,d5,d6,d7,x,y,z\n0,0,0,0,0,0,1,1,2,3\n')
    with pytest.raises(DatasetError, match="line 2: the header gives 7 cables, the metadata says n_cables = 4"):
        read_dataset(path)


def test_five_million_columns_are_refused_quickly_with_the_limit(tmp_path):
    path = tmp_path / "wide.csv"
    path.write_text(",".join(["0"] * 400_000) + "\n")  # 800 KB: under the line cap, far over the columns
    started = time.perf_counter()
    limit = MAX_CABLES + 3 + len(OPTIONAL_COLUMNS) + 3 * MAX_MARKERS
    with pytest.raises(DatasetError, match=f"line 1: 400000 columns, at most {limit} are accepted "
                                           f"\\(at most {MAX_CABLES} cables, x,y,z and the optional columns\\)"):
        read_dataset(path)
    assert time.perf_counter() - started < 5.0
    path.write_text(",".join(["0"] * 5_000_000) + "\n")  # 10 MB in one line: refused by the line cap, at once
    with pytest.raises(DatasetError, match="line 1 is longer than 1 MiB without a line end"):
        read_dataset(path)
    header = ",".join(f"d{i + 1}" for i in range(13)) + ",x,y,z\n"
    path.write_text(header + ",".join(["0"] * 16) + "\n")
    with pytest.raises(DatasetError, match="line 1: the header gives 13 cables; at most 12 are accepted"):
        read_dataset(path)
    with pytest.raises(DatasetError, match="400000 columns, at most 3"):
        (tmp_path / "t.csv").write_text(",".join(["0"] * 400_000) + "\n")
        read_table(tmp_path / "t.csv", ["x", "y", "z"])


def test_endless_and_huge_text_input_is_refused_before_it_fills_the_memory(tmp_path, monkeypatch):
    """The probe: ``dataset info --data /dev/zero`` grew to 9.5 GB in 15 s; a 2 GB sparse CSV used
    4.2 GB before its refusal."""
    from tendonlab.data import lines

    sparse = tmp_path / "sparse.csv"
    with open(sparse, "wb") as f:
        f.truncate(2 << 30)  # 2 GiB of holes: zero bytes, no line end
    started = time.perf_counter()
    for path in ([Path("/dev/zero")] if Path("/dev/zero").exists() else []) + [sparse]:
        with pytest.raises(DatasetError, match="line 1 is longer than 1 MiB without a line end"):
            read_dataset(path, format="csv")
    assert time.perf_counter() - started < 10.0
    monkeypatch.setattr(lines, "MAX_TEXT_BYTES", 3 << 20)  # a file of many short lines over the cap
    big = tmp_path / "big.csv"
    big.write_text("d1,d2,d3,x,y,z\n" + "0,0,0,0,0,110\n" * 300_000)
    with pytest.raises(DatasetError, match="larger than 3 MiB: too large for a text file here; write such a dataset as .parquet"):
        read_dataset(big)


def test_forward_refuses_a_fourth_column_on_a_3_cable_robot(tmp_path, capsys):
    actions = tmp_path / "a.csv"
    actions.write_text("d1,d2,d3,d4\n0,0,1,2\n")
    out = tmp_path / "p.csv"
    assert main(["forward", "--robot", "cc", "--actions", str(actions), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "line 1: 4 columns, at most 3 are accepted (expected d1,d2,d3)" in err and not out.exists()
    actions.write_text("0,0,1,2\n")  # headerless: not cut to three columns either
    assert main(["forward", "--robot", "cc", "--actions", str(actions), "--out", str(out)]) == 2
    assert "4 columns" in capsys.readouterr().err and not out.exists()
    actions.write_text("d1,d2\n0,1\n")
    with pytest.raises(DatasetError, match="header \\['d1', 'd2'\\] is not d1,d2,d3"):
        read_table(actions, ["d1", "d2", "d3"])


# ------------------------------------------------------------------------ truncated files
def test_a_last_line_without_newline_is_a_truncated_file(tmp_path, capsys, accept_edit):
    ds = small(5)
    path = tmp_path / "d.csv"
    ds.save(path)
    text = path.read_text()
    path.write_text(text[:-4])  # "100.0987\n" -> "100.0"
    accept_edit(path)
    with pytest.raises(DatasetError, match="line 6: the last line .* ends without a newline; the file looks truncated"):
        read_dataset(path)
    tips = tmp_path / "p.csv"
    write_table(tips, [[1.0, 2.0, 263.9871], [1.0, 2.0, 263.9871]], ["x", "y", "z"])
    tips.write_text(tips.read_text()[:-3])
    with pytest.raises(DatasetError, match="line 3: the last line '1.0,2.0,263.98' ends without a newline"):
        read_table(tips, ["x", "y", "z"])
    out = tmp_path / "d_out.csv"
    assert main(["predict", "--controller", "cc", "--targets", str(tips), "--out", str(out)]) == 2
    assert "truncated" in capsys.readouterr().err and not out.exists()
    # ARM-Lab files come from the lab: their last newline is optional.
    lab = tmp_path / "lab.txt"
    lab.write_text("0,0,1,1,2,3\n0,0,2,1,2,3")
    assert len(read_dataset(lab)) == 2


# ------------------------------------------------------------------ clear errors, not tracebacks
def test_a_field_over_128_kib_names_file_and_line(tmp_path):
    long = "1" * (128 * 1024 + 1)
    for reader, text in (
        (read_dataset, f"d1,d2,d3,x,y,z\n0,0,1,1,2,3\n0,0,2,1,2,{long}\n"),
        (lambda p: read_table(p, ["x", "y", "z"]), f"x,y,z\n1,2,3\n1,2,{long}\n"),
        (load_trajectory, f"x,y,z\n1,2,3\n1,2,{long}\n"),
        (lambda p: read_dataset(p, format="armlab"), f"0,0,1,1,2,3\n0,0,3,1,2,3\n0,0,2,1,2,\"{long}\"\n"),
    ):
        path = tmp_path / "long.csv"
        path.write_text(text)
        with pytest.raises(DatasetError, match="line 3: a field of more than 131072 characters") as info:
            reader(path)
        assert str(path) in str(info.value)


def test_non_utf8_bytes_name_file_line_and_byte(tmp_path):
    for reader, data in (
        (read_dataset, b"d1,d2,d3,x,y,z\n0,0,1,1,2,3\n0,0,2,1,\xff,3\n"),
        (lambda p: read_dataset(p, format="armlab"), b"0,0,1,1,2,3\n0,0,3,1,2,3\n0,0,2,1,\x80,3\n"),
        (lambda p: read_table(p, ["x", "y", "z"]), b"x,y,z\n1,2,3\n1,2,\xe9\n"),
        (load_trajectory, b"x,y,z\n1,2,3\n1,\xc3(,3\n"),
    ):
        path = tmp_path / "bytes.csv"
        path.write_bytes(data)
        with pytest.raises(DatasetError, match=r"line 3: byte 0x[0-9a-f]{2} at column \d+ is not UTF-8 text") as info:
            reader(path)
        assert str(path) in str(info.value)


def test_a_utf8_bom_is_accepted_by_every_text_reader(tmp_path, accept_edit):
    bom = b"\xef\xbb\xbf"
    ds = small(5, {"max_displacement": 10.0})
    path = tmp_path / "d.csv"
    ds.save(path)
    path.write_bytes(bom + path.read_bytes())
    accept_edit(path)  # a spreadsheet saved it again: its own edit
    back = read_dataset(path)
    assert_allclose(back.actions, ds.actions) and back.metadata["frame"] == "base"
    headerless = tmp_path / "h.csv"
    headerless.write_bytes(bom + b"0,0,1,1,2,3\n0,0,2,1,2,3\n")
    assert len(read_dataset(headerless)) == 2  # ARM-Lab, detected through the BOM
    table = tmp_path / "t.csv"
    table.write_bytes(bom + b"x,y,z\n1,2,3\n")
    assert_allclose(read_table(table, ["x", "y", "z"]), [[1, 2, 3]])
    traj = tmp_path / "traj.csv"
    Trajectory(np.array([[0.0, 0.0, 100.0]]), {"frame": "base", "kind": "line"}).save(traj)
    traj.write_bytes(bom + traj.read_bytes())
    accept_edit(traj)
    loaded = load_trajectory(traj)
    assert loaded.metadata["kind"] == "line" and loaded.points.shape == (1, 3)


def test_grids_above_the_stated_size_are_refused_with_the_count(tmp_path, capsys):
    with pytest.raises(ValueError, match=f"has 300,000,000,030,000,000,001 actions; at most {MAX_GRID_ACTIONS:,}"):
        action_grid(3, 1e-9, 10.0)
    with pytest.raises(ValueError, match="not a finite number of steps"):
        action_grid(3, 5e-324, 10.0)
    out = tmp_path / "d.parquet"
    assert main(["collect", "--robot", "cc", "--step", "1e-9", "--out", str(out), "--no-progress"]) == 2
    assert "actions; at most" in capsys.readouterr().err and not out.exists()
    assert action_grid(3, 0.1, 10.0).shape == (30301, 3)  # the dataset grid is untouched
