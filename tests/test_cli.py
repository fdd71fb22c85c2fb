"""The foundation's commands, run through ``tendonlab.cli.main`` and once as a real process."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.atomic import check_complete
from tendonlab.cli import build_parser, main
from tendonlab.data import read_dataset
from tendonlab.data.tables import read_table, write_table
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid


def subcommands(parser):
    for action in parser._actions:
        if action.__class__.__name__ == "_SubParsersAction":
            for name, sub in action.choices.items():
                yield name, sub
                for inner_name, inner in subcommands(sub):
                    yield f"{name} {inner_name}", inner


def test_every_command_has_help(capsys):
    parser = build_parser()
    names = [name for name, _ in subcommands(parser)]
    for required in ("collect", "dataset info", "dataset convert", "forward", "workspace", "reproduce"):
        assert required in names
    for name in names:
        with pytest.raises(SystemExit) as exit_info:
            main([*name.split(), "--help"])
        assert exit_info.value.code == 0
        assert "usage: tendonlab" in capsys.readouterr().out


def test_forward_on_cc_matches_the_model(tmp_path):
    actions = np.array([[0, 0, 0], [1, 0, 0], [0, 2.5, 7.5]])
    write_table(tmp_path / "a.csv", actions, ["d1", "d2", "d3"])
    assert main(["forward", "--robot", "cc", "--actions", str(tmp_path / "a.csv"), "--out", str(tmp_path / "p.csv")]) == 0
    assert_allclose(read_table(tmp_path / "p.csv", ["x", "y", "z"]), ConstantCurvature().forward(actions), atol=1e-9)


def test_forward_refuses_an_action_off_the_rail(tmp_path, capsys):
    (tmp_path / "a.csv").write_text("0,0,0\n0,11,0\n")
    code = main(["forward", "--robot", "sim:structure1", "--actions", str(tmp_path / "a.csv"), "--out", str(tmp_path / "p.csv")])
    assert code == 2
    assert "cable 2: 11 mm is above the rail maximum 10 mm" in capsys.readouterr().err
    assert not (tmp_path / "p.csv").exists()


def test_collect_info_and_convert(tmp_path, capsys):
    out = tmp_path / "d.parquet"
    assert main(["collect", "--robot", "sim:structure1", "--out", str(out), "--step", "1", "--no-progress"]) == 0
    assert len(read_dataset(out)) == 11**3 - 10**3
    assert f"wrote 331 rows to {out}" in capsys.readouterr().out
    assert main(["dataset", "info", "--data", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["rows"] == 331 and info["metadata"]["robot"] == "sim:structure1"
    assert main(["dataset", "info", "--data", str(out)]) == 0
    summary = capsys.readouterr().out
    assert summary.startswith("331 rows, 3 cables, base frame") and "robot: sim:structure1" in summary
    # A collection has the optional columns (t, the home tip), which the ARM-Lab format cannot hold.
    assert main(["dataset", "convert", "--data", str(out), "--out", str(tmp_path / "d.txt")]) == 2
    assert "ARM-Lab format holds d1,d2,d3,x,y,z only; this dataset also has t, home_x" in capsys.readouterr().err
    convert = ["dataset", "convert", "--data", str(out), "--out", str(tmp_path / "d.txt"), "--drop-optional"]
    assert main(convert) == 0
    assert_allclose(read_dataset(tmp_path / "d.txt").actions, read_dataset(out).actions)
    capsys.readouterr()
    assert main(convert) == 2  # no overwrite
    assert "pass --overwrite" in capsys.readouterr().err
    assert main([*convert, "--overwrite"]) == 0


def test_workspace_writes_points_and_a_plot(tmp_path, capsys):
    assert main(["workspace", "--step", "2", "--out", str(tmp_path / "ws"), "--json"]) == 0
    table = read_table(tmp_path / "ws" / "workspace.csv")
    assert table.shape == (6**3, 6)
    assert (tmp_path / "ws" / "workspace.png").stat().st_size > 10_000
    assert json.loads(capsys.readouterr().out)["points"] == 216


def test_unknown_robot_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "a.csv").write_text("0,0,0\n")
    assert main(["forward", "--robot", "warp:drive", "--actions", str(tmp_path / "a.csv"), "--out", str(tmp_path / "p.csv")]) == 2
    assert "unknown kind 'warp'" in capsys.readouterr().err


def test_reproduce_foundation_steps_write_a_report(tmp_path):
    out = tmp_path / "rep"
    assert main(["reproduce", "--quick", "--out", str(out), "--only", "model_workspace", "dataset_collection", "--no-progress"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    workspace, collected = metrics["model_workspace"], metrics["dataset_collection"]
    # Algorithm 7's full grid on three cables; Algorithm 6's grid (one cable at zero), every action measured.
    assert workspace["points"] == len(action_grid(3, workspace["grid_step_mm"], 10.0, canonical=False))
    assert collected["moves"] == collected["expected_moves"] == len(action_grid(3, collected["step_mm"], 10.0))
    assert read_dataset(out / collected["dataset"]).actions.shape == (collected["moves"], 3)
    report = (out / "report.md").read_text()
    assert "Fig. 4.3" in report and "fig6_5_collected_workspace.png" in report
    assert (out / "fig4_3_model_workspace.png").exists()


def test_console_script_runs():
    result = subprocess.run([sys.executable, "-m", "tendonlab.cli", "--version"], capture_output=True, text=True)
    assert result.returncode == 0 and "tendonlab" in result.stdout


def test_workspace_of_a_twin_samples_the_twin_itself(tmp_path, armlab_csv):
    assert main(["workspace", "--model", f"twin:{armlab_csv}", "--step", "5", "--out", str(tmp_path / "ws")]) == 0
    table = read_table(tmp_path / "ws" / "workspace.csv")
    data = read_dataset(armlab_csv)
    row = np.flatnonzero((np.abs(data.actions - [0.0, 5.0, 10.0]) < 1e-9).all(axis=1))
    node = np.flatnonzero((np.abs(table[:, :3] - [0.0, 5.0, 10.0]) < 1e-9).all(axis=1))
    assert len(row) == 1 and len(node) == 1  # a measured node: the twin returns the measurement
    assert_allclose(table[node[0], 3:], data.tips[row[0]], atol=1e-9)
    assert table.shape == (27, 6)


def test_reproduce_refuses_a_report_folder_and_resume_merges_into_it(tmp_path, capsys):
    out = tmp_path / "R"
    base = ["reproduce", "--quick", "--out", str(out), "--no-progress"]
    assert main([*base, "--only", "model_workspace"]) == 0
    figure = (out / "fig4_3_model_workspace.png").read_bytes()
    report = (out / "report.md").read_text()
    capsys.readouterr()
    assert main([*base, "--only", "dataset_collection"]) == 2
    err = capsys.readouterr().err
    assert "pass --overwrite" in err and "--resume" in err and (out / "report.md").read_text() == report
    assert main([*base, "--only", "dataset_collection", "--resume"]) == 0
    merged = (out / "report.md").read_text()
    assert "Fig. 4.3" in merged and "fig6_5_collected_workspace.png" in merged  # both sections
    assert list(json.loads((out / "metrics.json").read_text())) == ["model_workspace", "dataset_collection"]
    assert json.loads((out / "config.json").read_text())["kept_from_earlier_run"] == ["model_workspace"]
    assert (out / "fig4_3_model_workspace.png").read_bytes() == figure and check_complete(out) is None
    capsys.readouterr()
    assert main([*base, "--only", "model_workspace", "--resume", "--seed", "1"]) == 2
    assert "made with seed = 0, this run has 1" in capsys.readouterr().err
