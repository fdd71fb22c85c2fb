"""Run folders carry log.txt and config.toml, and a config.toml runs the same run again.

A short ``train supervised`` run is trained a second time from its own ``config.toml``: the
checkpoint's SHA-256 (its fingerprint, over header and tensors) is the same; a flag given beside
``--config`` wins over the file. Bad config files are refused naming the file and the key.
"""

from __future__ import annotations

import json
import logging
import tomllib

import numpy as np
import pytest

from tendonlab._version import __version__
from tendonlab.cli import build_parser, console_level, main
from tendonlab.control.learned.checkpoint import checkpoint_sha256
from tendonlab.data import Dataset, read_dataset
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid
from tendonlab.progress import NOTE
from tendonlab.runfolder import git_revision, versions


@pytest.fixture
def data(tmp_path):
    path = tmp_path / "d.csv"
    actions = action_grid(3, 1.0, 10.0)
    tips = ConstantCurvature().forward(actions) + np.random.default_rng(0).normal(0, 0.05, (len(actions), 3))
    Dataset(actions, tips).save(path)
    return path


def test_a_training_run_reproduces_its_checkpoint_from_its_config_toml(tmp_path, data, capsys):
    first = tmp_path / "m.safetensors"
    assert main(["train", "supervised", "--data", str(data), "--out", str(first), "--preset", "fast", "--seed", "2",
                 "--no-progress", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    run = tmp_path / "m.run"
    config = tomllib.loads((run / "config.toml").read_text())
    assert config["command"] == "train supervised" and config["seed"] == 2 and config["preset"] == "fast"
    assert config["data"] == str(data) and "overwrite" not in config  # a setting, not an action
    assert config["run"]["versions"] == versions() and config["run"]["versions"]["tendonlab"] == __version__
    assert {"numpy", "torch", "python"} <= set(config["run"]["versions"])
    git = git_revision()
    assert config["run"].get("git") == git  # absent outside a git checkout
    assert config["run"]["settings"]["sha256"] == report["sha256"] == checkpoint_sha256(first)
    assert "inverse network: 15 epochs" in (run / "log.txt").read_text()  # a training milestone, logged

    again = tmp_path / "again.safetensors"
    assert main(["train", "supervised", "--config", str(run / "config.toml"), "--out", str(again), "--no-progress"]) == 0
    assert "SHA-256 " + report["sha256"][:16] in capsys.readouterr().out
    assert checkpoint_sha256(again) == checkpoint_sha256(first)
    assert again.read_bytes() == first.read_bytes()

    other = tmp_path / "seed3.safetensors"  # a flag beside --config wins over the file
    assert main(["train", "supervised", "--config", str(run / "config.toml"), "--seed", "3", "--out", str(other), "--no-progress"]) == 0
    assert checkpoint_sha256(other) != checkpoint_sha256(first)
    assert tomllib.loads((tmp_path / "seed3.run" / "config.toml").read_text())["seed"] == 3


def test_a_collection_runs_again_from_its_config_toml(tmp_path, capsys):
    out = tmp_path / "d.parquet"
    assert main(["collect", "--robot", "sim:structure2", "--seed", "5", "--step", "2.5", "--out", str(out), "--no-progress"]) == 0
    config = tmp_path / "d.run" / "config.toml"
    assert tomllib.loads(config.read_text())["robot"] == "sim:structure2" and (tmp_path / "d.run" / "log.txt").exists()
    assert main(["collect", "--config", str(config), "--out", str(tmp_path / "again.parquet")]) == 0
    np.testing.assert_array_equal(read_dataset(tmp_path / "again.parquet").tips, read_dataset(out).tips)


@pytest.mark.parametrize("text, message", [
    ('command = "collect"\nrobot = "cc"\n', "written for `tendonlab collect`, not `tendonlab train supervised`"),
    ('epochz = 3\n', "unknown option 'epochz' for `tendonlab train supervised`"),
    ('epochs = "many"\n', "epochs = 'many': 'many' is not an integer (>= 1)"),
    ('residual = 1\n', "residual = 1: must be true or false"),
    ('preset = "slow"\n', "preset = 'slow': choose from default, fast, thesis"),
    ('seed = [1, 2]\n', "seed = [1, 2]: expected one value"),
    ('data = "x.csv"\n[oops\n', "not a valid TOML file"),
])
def test_a_bad_config_file_is_refused_naming_the_key(tmp_path, capsys, text, message):
    path = tmp_path / "c.toml"
    path.write_text(text)
    assert main(["train", "supervised", "--config", str(path), "--data", "d.csv", "--out", str(tmp_path / "m.safetensors")]) == 2
    err = capsys.readouterr().err
    assert message in err and str(path) in err, err
    assert not (tmp_path / "m.safetensors").exists()


def test_verbosity_flags_set_the_stderr_level():
    parser = build_parser()
    level = {flags: console_level(parser.parse_args([*flags, "dataset", "info", "--data", "x"]))
             for flags in [(), ("-v",), ("-vv",), ("-q",), ("-qq",), ("--log-level", "INFO")]}
    assert level == {(): NOTE, ("-v",): logging.INFO, ("-vv",): logging.DEBUG, ("-q",): logging.WARNING,
                     ("-qq",): logging.ERROR, ("--log-level", "INFO"): logging.INFO}


def test_bench_serve_takes_its_options_from_a_config_file(tmp_path, capsys):
    config = tmp_path / "serve.toml"
    config.write_text('port = 0\nnatnet-port = 0\nno-natnet = true\nspeed = "instant"\nduration = 0.2\nfault-rate = 0.01\n')
    assert main(["bench", "serve", "--config", str(config), "--json"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert lines[0]["ready"]["url"].startswith("socket://127.0.0.1:") and lines[0]["ready"]["natnet"] is None
    assert lines[0]["ready"]["speed_mm_s"] is None  # 'instant', from the file
    assert "stats" in lines[-1]


def test_a_run_never_takes_over_another_commands_run_folder(tmp_path, capsys):
    """collect few.parquet and train supervised few.safetensors share few.run by default: the
    training refuses it (even with --overwrite) and leaves the collection's record as it was."""
    data = tmp_path / "few.parquet"
    assert main(["collect", "--robot", "cc", "--step", "2", "--out", str(data), "--no-progress"]) == 0
    record = (tmp_path / "few.run" / "config.toml").read_text()
    for extra in ([], ["--overwrite"]):
        args = ["train", "supervised", "--data", str(data), "--residual", "--out", str(tmp_path / "few.safetensors"), "--no-progress"]
        assert main(args + extra) == 2
        err = capsys.readouterr().err
        assert "few.run" in err and "`tendonlab collect` run" in err and "--run-dir" in err
    assert (tmp_path / "few.run" / "config.toml").read_text() == record
    assert not (tmp_path / "few.safetensors").exists()
    args = ["train", "supervised", "--data", str(data), "--residual", "--out", str(tmp_path / "few.safetensors"),
            "--run-dir", str(tmp_path / "train.run"), "--no-progress"]
    assert main(args) == 0 and (tmp_path / "train.run" / "config.toml").exists()


def test_a_run_folder_of_an_earlier_run_is_never_reused_without_overwrite_or_a_resume(tmp_path, capsys):
    """The probe: ``collect --run-dir lab`` cut an existing ``lab/log.txt`` to 0 bytes and replaced
    its config.toml; ``d.csv`` and ``d.parquet`` shared ``d.run``."""
    lab = tmp_path / "lab"
    lab.mkdir()
    (lab / "log.txt").write_text("the notes of last week's session\n")
    argv = ["collect", "--robot", "cc", "--step", "5", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "a.csv"), "--run-dir", str(lab)]) == 2
    assert "run folder" in capsys.readouterr().err and (lab / "log.txt").read_text() == "the notes of last week's session\n"
    assert main([*argv, "--out", str(tmp_path / "d.csv")]) == 0
    config = (tmp_path / "d.run" / "config.toml").read_text()
    assert main([*argv, "--out", str(tmp_path / "d.parquet")]) == 2  # d.run is d.csv's
    assert "holds config.toml and log.txt of an earlier run" in capsys.readouterr().err
    assert (tmp_path / "d.run" / "config.toml").read_text() == config and not (tmp_path / "d.parquet").exists()
    assert main([*argv, "--out", str(tmp_path / "d.parquet"), "--run-dir", str(tmp_path / "p.run")]) == 0


def test_a_config_folder_and_an_unknown_storage_are_clear_errors(tmp_path, capsys):
    assert main(["collect", "--config", str(tmp_path), "--out", str(tmp_path / "x.csv")]) == 2
    assert "a folder, not a file; give its config.toml" in capsys.readouterr().err
    from tendonlab.control.learned.tuning import make_storage

    with pytest.raises(ValueError, match="--storage 'bogus://x': not a database URL SQLAlchemy knows"):
        make_storage("bogus://x")
