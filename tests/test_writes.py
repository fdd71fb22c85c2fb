"""Checkpoints that are checked on load, training that refuses too few rows, and files and run
folders that are written whole or not at all (the probe's cases, one test each)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from safetensors import safe_open
from safetensors.numpy import save_file

from tendonlab import atomic
from tendonlab.control.base import ControllerError
from tendonlab.control.learned.checkpoint import (
    HEADER_KEY,
    SUPERVISED,
    UnverifiedCheckpointWarning,
    read_agent,
    write_agent,
    write_checkpoint,
    write_tensors,
)
from tendonlab.control.learned.model import SupervisedModel, load_model
from tendonlab.control.learned.training import check_rows
from tendonlab.data import Dataset
from tendonlab.data.tables import read_table, write_table
from tendonlab.errors import DatasetError
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid


# ------------------------------------------------------------------------------ fixtures
def _header_and_tensors(path):
    with safe_open(str(path), framework="numpy") as f:
        return json.loads(f.metadata()[HEADER_KEY]), {k: f.get_tensor(k) for k in f.keys()}


def _rewrite(path, header, tensors):
    """Write a file as someone editing it by hand would: the new header, no new hash."""
    save_file(tensors, str(path), metadata={HEADER_KEY: json.dumps(header)})


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    """A small untrained-but-valid supervised model file (numpy only, no torch)."""
    from tendonlab.control.learned.config import PRESETS
    from tendonlab.control.learned.mlp import Normaliser
    from tendonlab.rails import Rails

    rng = np.random.default_rng(0)
    config = PRESETS["fast"]

    def net(n_in, width, depth, n_out):
        sizes = [n_in] + [width] * depth + [n_out]
        return [(rng.normal(0, 0.3, (b, a)), rng.normal(0, 0.1, b)) for a, b in zip(sizes, sizes[1:])]

    model = SupervisedModel(
        inverse_layers=net(3, config.inverse.width, config.inverse.depth, 3),
        forward_layers=net(3, 20, 1, 3),
        config=config, tip_norm=Normaliser(np.array([0.0, 0.0, 90.0]), np.array([10.0, 10.0, 5.0])),
        rails=Rails(3, 10.0), frame="base", metadata={"train_rows": 10},
    )
    path = tmp_path_factory.mktemp("model") / "m.safetensors"
    model.save(path)
    return path


TARGETS = np.array([[5.0, 2.0, 95.0], [-3.0, 4.0, 96.0]])


# ----------------------------------------------------------------------------- checkpoints
def test_a_checkpoint_carries_the_sha256_of_its_tensors_and_header(model_file):
    header, _ = _header_and_tensors(model_file)
    assert header["version"] == 2 and len(header["sha256"]) == 64
    load_model(model_file).inverse(TARGETS)  # loads and runs


@pytest.mark.parametrize("edit", ["rails", "dtype", "tensor"])
def test_edited_rails_or_a_tensor_of_another_dtype_are_refused(model_file, tmp_path, edit):
    header, tensors = _header_and_tensors(model_file)
    if edit == "rails":
        header["rails"]["max_displacement"] = 20.0
    elif edit == "dtype":
        tensors["inverse.0.weight"] = tensors["inverse.0.weight"].astype(np.float32)
    else:
        tensors["forward.0.bias"] = tensors["forward.0.bias"] + 1e-9
    bad = tmp_path / "bad.safetensors"
    _rewrite(bad, header, tensors)
    with pytest.raises(ControllerError, match=r"bad.safetensors: SHA-256 of the tensors and header .* changed after it was written"):
        load_model(bad)


@pytest.mark.parametrize(("change", "message"), [
    (lambda h: h["config"].update(colour="blue"), r"field 'config': unknown key 'colour'"),
    (lambda h: h.pop("rails"), r"field 'rails' is missing"),
    (lambda h: h.update(metadata=[1, 2]), r"field 'metadata': list \[1, 2\], expected dict"),
    (lambda h: h["rails"].update(max_displacement="ten"), r"field 'rails': .*max_displacement"),
    (lambda h: h["config"]["inverse"].update(activation="swish"), r"field 'config.inverse': .*activation 'swish' is not one of tanh"),
    (lambda h: h.update(frame="world"), r"field 'frame': 'world' is not one of base, tracker"),
    (lambda h: h["tip_normalisation"].pop("std"), r"field 'tip_normalisation'"),
    (lambda h: h.update(version="2"), r"field 'version': '2' is not a format version"),
])
def test_every_schema_error_names_the_file_and_the_field(model_file, tmp_path, change, message):
    """Even a header whose hash is right (written by a faulty program) is checked field by field."""
    header, tensors = _header_and_tensors(model_file)
    change(header)
    body = {k: v for k, v in header.items() if k not in ("format", "version", "sha256")}
    bad = tmp_path / "schema.safetensors"
    if header.get("version") == "2":
        _rewrite(bad, header, tensors)
    else:
        write_checkpoint(bad, SUPERVISED, body, tensors)
    with pytest.raises(ControllerError, match=message) as info:
        load_model(bad)
    assert "schema.safetensors" in str(info.value)


def test_a_header_that_is_not_json_or_not_an_object_is_a_clear_error(tmp_path):
    bad = tmp_path / "h.safetensors"
    save_file({"w": np.eye(2)}, str(bad), metadata={HEADER_KEY: "{not json"})
    with pytest.raises(ControllerError, match="header is not valid JSON"):
        load_model(bad)
    save_file({"w": np.eye(2)}, str(bad), metadata={HEADER_KEY: "[1, 2]"})
    with pytest.raises(ControllerError, match="not a tendonlab supervised model"):
        load_model(bad)


def test_a_checkpoint_without_the_hash_loads_with_a_warning_or_is_refused_by_version(model_file, tmp_path):
    """Version-1 files (before the hash) load, warning how to re-save; a version-2 file without
    its hash is refused."""
    header, tensors = _header_and_tensors(model_file)
    del header["sha256"]
    old = tmp_path / "v1.safetensors"
    _rewrite(old, {**header, "version": 1}, tensors)
    with pytest.warns(UnverifiedCheckpointWarning, match=r"without a SHA-256.*save\(new_path\)"):
        model = load_model(old)
    np.testing.assert_allclose(model.inverse(TARGETS), load_model(model_file).inverse(TARGETS))
    resaved = model.save(tmp_path / "v2.safetensors")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_model(resaved)
    stripped = tmp_path / "nohash.safetensors"
    _rewrite(stripped, header, tensors)
    with pytest.raises(ControllerError, match="field 'sha256' is missing"):
        load_model(stripped)


def test_layers_that_do_not_chain_are_refused(tmp_path, model_file):
    header, tensors = _header_and_tensors(model_file)
    tensors["forward.0.weight"] = tensors["forward.0.weight"][:, :2].copy()
    body = {k: v for k, v in header.items() if k not in ("format", "version", "sha256")}
    bad = write_checkpoint(tmp_path / "shape.safetensors", SUPERVISED, body, tensors)
    with pytest.raises(ControllerError, match="forward network layer 0: .* do not take 3 inputs"):
        load_model(bad)


# ----------------------------------------------------------------------------- agent folders
def _agent(tmp_path):
    return write_agent(tmp_path / "agent", {"preset": {"name": "x"}}, {"w": np.arange(6, dtype=np.float32).reshape(2, 3)})


def test_an_agent_folder_is_sealed_and_marked_complete(tmp_path):
    folder = _agent(tmp_path)
    assert sorted(p.name for p in folder.iterdir()) == ["agent.json", "complete", "policy.safetensors"]
    header, tensors = read_agent(folder)
    assert header["format_version"] == 2 and len(header["sha256"]) == 64 and tensors["w"].dtype == np.float32


@pytest.mark.parametrize("damage", ["flip", "truncate", "retensor"])
def test_a_tampered_policy_gives_a_tendonlab_error_not_a_safetensors_error(tmp_path, damage):
    folder = _agent(tmp_path)
    policy = folder / "policy.safetensors"
    data = bytearray(policy.read_bytes())
    if damage == "flip":
        data[-1] ^= 0xFF
        policy.write_bytes(bytes(data))
    elif damage == "truncate":
        policy.write_bytes(bytes(data[: len(data) // 2]))
    else:
        save_file({"w": np.zeros((2, 3), dtype=np.float32)}, str(policy))
    with pytest.raises(ControllerError, match="agent .*(policy.safetensors|SHA-256)"):
        read_agent(folder)


def test_an_agent_folder_without_its_complete_marker_is_refused(tmp_path):
    folder = _agent(tmp_path)
    (folder / "complete").unlink()
    with pytest.raises(ControllerError, match="no 'complete' marker: the folder was not written to the end"):
        read_agent(folder)


def test_agent_json_schema_errors_are_clear(tmp_path):
    folder = _agent(tmp_path)
    (folder / "agent.json").write_text("{broken")
    with pytest.raises(ControllerError, match="agent.json: not valid JSON"):
        read_agent(folder)
    from tendonlab.control.rl.agents import Agent

    other = write_agent(tmp_path / "other", {"preset": ["not", "a", "preset"]}, {"w": np.zeros(2, dtype=np.float32)})
    with pytest.raises(ControllerError, match=r"agent.json: field 'preset': list"):
        Agent.load(other)
    unknown = write_agent(tmp_path / "unknown", {"preset": {"name": "x", "net_arch": [4], "colour": 1}}, {"w": np.zeros(2, dtype=np.float32)})
    with pytest.raises(ControllerError, match=r"field 'preset': unknown key 'colour'"):
        Agent.load(unknown)


# --------------------------------------------------------------------------- training input
def _rows(n):
    actions = action_grid(3, 2.5, 10.0)[:n]
    return Dataset(actions, ConstantCurvature().forward(actions), {"frame": "base"})


@pytest.mark.parametrize("n", [0, 1, 3])
def test_train_supervised_refuses_an_empty_file_or_a_few_rows(tmp_path, capsys, n):
    from tendonlab.cli import main

    data = tmp_path / "few.csv"
    _rows(n).save(data)
    rc = main(["train", "supervised", "--data", str(data), "--out", str(tmp_path / "m.safetensors"), "--preset", "fast"])
    err = capsys.readouterr().err
    assert rc != 0 and "training rows, at least 10 are needed" in err and "few.csv" in err
    assert not (tmp_path / "m.safetensors").exists()


def test_training_never_runs_without_validation_unless_asked():
    from tendonlab.control.learned.config import PRESETS
    from tendonlab.control.learned.training import train_supervised

    with pytest.raises(DatasetError, match="0 validation rows, at least 1 needed"):
        check_rows(12, 0, validate=True)
    check_rows(12, 0, validate=False)
    with pytest.raises(DatasetError, match="too few to split off a validation part"):
        train_supervised(_rows(15), PRESETS["fast"])


# ------------------------------------------------------------------------------- writes
def test_a_write_goes_through_a_synced_temporary_file_and_leaves_nothing_on_failure(tmp_path):
    path = tmp_path / "t.csv"
    write_table(path, np.ones((2, 3)), ["x", "y", "z"])
    with pytest.raises(RuntimeError), atomic.atomic_open(path) as f:
        f.write("half of a file")
        raise RuntimeError("killed")
    assert path.read_text() == "x,y,z\n1.0,1.0,1.0\n1.0,1.0,1.0\n"  # the old file, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]


def test_stale_temporary_files_of_dead_processes_are_cleaned_at_the_next_write(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True).stdout.strip()
    stale = tmp_path / f".t.csv.tmp-{dead}"
    stale.write_text("x,y,z\n1.0,")
    live = tmp_path / f".other.csv.tmp-{os.getppid()}"
    live.write_text("in progress")
    write_table(tmp_path / "t.csv", np.zeros((1, 3)), ["x", "y", "z"])
    assert not stale.exists() and live.exists()


def test_sigkill_during_a_write_leaves_the_old_file_or_none(tmp_path):
    """A writer killed mid-file leaves no truncated NAME (only a stale temporary file)."""
    path = tmp_path / "big.csv"
    code = (
        "import sys, numpy as np\n"
        "from tendonlab import atomic\n"
        "with atomic.atomic_open(sys.argv[1]) as f:\n"
        "    f.write('x,y,z\\n' + '1.0,2.0,3.0\\n' * 1000); f.flush()\n"
        "    import os, signal; os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True)
    assert proc.returncode == -9 and not path.exists()
    assert len(list(tmp_path.glob(".big.csv.tmp-*"))) == 1
    write_table(path, np.zeros((1, 3)), ["x", "y", "z"])
    assert read_table(path).shape == (1, 3) and not list(tmp_path.glob(".big.csv.tmp-*"))


def test_every_writer_uses_the_atomic_helper(tmp_path, monkeypatch):
    """Datasets, tables, trajectories, calibrations and checkpoints all write through
    :func:`tendonlab.atomic.atomic_path` (which names its temporary file by ``temp_path``)."""
    from tendonlab.kinematics.calibration import calibrate
    from tendonlab.trajectories import Trajectory

    seen = []
    real = atomic.temp_path

    def spy(path):
        seen.append(os.path.basename(path))
        return real(path)

    monkeypatch.setattr(atomic, "temp_path", spy)
    data = _rows(200)
    for suffix in ("csv", "parquet", "txt"):
        data.save(tmp_path / f"d.{suffix}")
    Trajectory(np.array([[0.0, 0.0, 90.0]])).save(tmp_path / "t.csv")
    calibrate(data).save(tmp_path / "c.json")
    write_checkpoint(tmp_path / "m.safetensors", SUPERVISED, {}, {"w": np.eye(2)})
    # CSV files with metadata: their sidecar FILE.meta.json too, written (naming the CSV's digest)
    # after the CSV's temporary file and before the CSV is renamed into place
    assert seen == ["d.csv", "d.csv.meta.json", "d.parquet", "d.txt", "t.csv", "t.csv.meta.json", "c.json", "m.safetensors"]


def test_a_follow_folder_is_marked_complete_last_and_the_marker_is_removed_on_rewrite(tmp_path):
    from tendonlab.control.analytic import AnalyticController
    from tendonlab.control.follow import follow
    from tendonlab.trajectories import circle_from_model

    model = ConstantCurvature()
    result = follow(AnalyticController(model, max_distance=None), model, circle_from_model(model, points=5))
    out = tmp_path / "run"
    result.save(out)
    assert atomic.check_complete(out) is None
    listed = json.loads((out / "complete").read_text())["files"]
    assert sorted(listed) == sorted(["follow.csv", "summary.json", "points.json", "path.png", "errors.png"])
    (out / "follow.csv").write_text("tx\n1\n")  # cut short by hand
    assert "follow.csv differs" in atomic.check_complete(out)
    atomic.begin_run(out)  # a new run into the same folder
    assert "no 'complete' marker" in atomic.check_complete(out)


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_checkpoints_and_datasets_get_the_mode_of_the_process_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        assert atomic.process_umask() == umask
        write_tensors(tmp_path / "m.safetensors", {"w": np.zeros(3)})  # safetensors makes its file 0600
        _rows(20).save(tmp_path / "d.parquet")
        _rows(20).save(tmp_path / "d.csv")
        atomic.write_text(tmp_path / "t.json", "{}\n")
    finally:
        os.umask(old)
    for name in ("m.safetensors", "d.parquet", "d.csv", "t.json"):
        assert (tmp_path / name).stat().st_mode & 0o777 == mode, name
