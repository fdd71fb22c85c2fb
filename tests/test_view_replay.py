"""Replays of what tendonlab records: a dataset, a follow run folder, a collect journal; and the
``tendonlab view`` command."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from tendonlab.cli import main
from tendonlab.control import collect, follow, make_controller
from tendonlab.data import Dataset, DatasetError
from tendonlab.kinematics.grid import action_grid
from tendonlab.robots import RobotError, make_robot
from tendonlab.trajectories import circle_from_model
from tendonlab.view.recording import Recording, load_recording

viser = pytest.importorskip("viser", reason="the replay needs the optional extra tendonlab[view]")

from tendonlab.view import Replay  # noqa: E402


def _wait(condition, timeout: float = 10.0) -> None:
    pause = threading.Event()
    for _ in range(int(timeout / 0.02)):
        if condition():
            return
        pause.wait(0.02)
    raise AssertionError("timed out waiting for the replay")


def test_a_simulated_dataset_replays_with_its_errors_to_the_noise_free_model(tmp_path):
    robot = make_robot("sim:structure1", seed=0)
    actions = action_grid(3, 2.5, 10.0)
    tips, markers = [], []
    for a in actions:
        robot.move(a)
        tips.append(robot.measure())
        markers.append(robot.measure_markers())
    tips, markers = np.array(tips), np.array(markers)
    extra = {"t": 0.5 * np.arange(len(actions)), **{f"m{k + 1}_{a}": markers[:, k, i] for k in range(6) for i, a in enumerate("xyz")}}
    path = tmp_path / "d.csv"
    Dataset(actions, tips, {"robot": "sim:structure1"}, extra).save(path)
    rec = load_recording(path)
    assert rec.kind == "dataset" and len(rec) == len(actions) and rec.errors is None
    np.testing.assert_allclose(rec.t, extra["t"])
    np.testing.assert_allclose(rec.markers, markers)
    model, why = rec.reference()
    assert why == "the noise-free model of sim:structure1" and rec.model is not None
    np.testing.assert_allclose(rec.errors, np.linalg.norm(model.forward(actions) - tips, axis=1))
    with Replay(rec, port=0) as replay:
        replay.show_row(3)
        text = replay.readout.content
        assert "row 4 of 61" in text and "t = 1.500 s" in text and "command [mm]: 0.00, 0.00, 7.50" in text
        np.testing.assert_allclose(replay.scene._nodes["markers"].points, markers[3] * 0.01, atol=1e-3)  # float16 on the wire
        assert f"error {rec.errors[3]:.2f} mm to the noise-free model of sim:structure1" in text
        with pytest.raises(ValueError, match="rows 0..60"):
            replay.show_row(61)


def test_the_reference_model_fitted_in_another_process_is_the_same(tmp_path):
    from tendonlab.view.recording import calibrated_model
    from tendonlab.view.replay import fit_elsewhere

    robot = make_robot("sim:structure2", seed=0)
    actions = action_grid(3, 2.5, 10.0)
    tips = np.array([(robot.move(a), robot.measure())[1] for a in actions])
    here, there = calibrated_model(actions, tips, "base", 10.0), fit_elsewhere(actions, tips, "base", 10.0)
    np.testing.assert_allclose(there.forward(actions), here.forward(actions), atol=1e-9)


def test_a_follow_run_replays_with_its_errors_to_the_targets(tmp_path):
    robot = make_robot("sim:structure1", seed=1)
    result = follow(make_controller("cc", robot=robot), robot, circle_from_model(robot.model, points=12))
    result.save(tmp_path / "run")
    rec = load_recording(tmp_path / "run")
    assert rec.kind == "follow run" and len(rec) == 12
    np.testing.assert_allclose(rec.errors, result.measured_errors, atol=1e-9)
    np.testing.assert_allclose(rec.targets, result.targets, atol=1e-9)
    assert rec.error_of == "to the target (measured)" and rec.model is not None  # sim:structure1: its model draws the backbone
    with Replay(rec, port=0, speed=1000) as replay:
        assert replay.wait_until_coloured(10.0)
        replay.toggle()
        _wait(lambda: not replay.playing)  # played to the last row and stopped there
        assert replay.row == 11 and "row 12 of 12" in replay.readout.content
        assert "errors to the target (measured): mean" in replay.summary.content


def test_an_interrupted_collect_journal_replays_its_rows(tmp_path):
    class Failing(type(make_robot("sim:structure1"))):
        moves = 0

        def _move(self, command):
            Failing.moves += 1
            if Failing.moves > 7:
                raise RobotError("the bench stopped")
            super()._move(command)

    robot = Failing(make_robot("sim:structure1").model, seed=0, name="sim:structure1")
    out = tmp_path / "grid.parquet"
    with pytest.raises(RobotError):
        collect(robot, out, step=5.0, progress=False)
    rec = load_recording(tmp_path / "grid.parquet.partial")
    assert rec.kind == "collect journal" and len(rec) == 7
    assert rec.t.shape == (7,) and (np.diff(rec.t) >= 0).all()  # the collection records when each row was measured
    np.testing.assert_allclose(rec.commands, action_grid(3, 5.0, 10.0)[:7])
    rec.reference()
    assert rec.errors.shape == (7,) and np.isfinite(rec.errors).all()


def test_a_t_column_paces_the_replay():
    tips = np.column_stack([np.zeros(5), np.zeros(5), np.linspace(100, 110, 5)])
    rec = Recording("dataset", "made here", np.zeros((5, 3)), tips, make_robot("cc").rails, t=np.array([0.0, 0.5, 1.0, 30.0, 31.0]),
                    errors=np.zeros(5), error_of="to nothing")
    with Replay(rec, port=0, speed=1000) as replay:
        replay.show_row(1)
        assert "t = 0.500 s" in replay.readout.content
        replay.toggle()
        _wait(lambda: replay.row == 4)


def test_what_cannot_be_replayed_is_refused(tmp_path):
    with pytest.raises(DatasetError, match="no such file or folder"):
        load_recording(tmp_path / "missing.csv")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="must be a follow run"):
        load_recording(tmp_path / "empty")


def test_the_armlab_dataset_replays_against_a_calibration(armlab_csv):
    rec = load_recording(armlab_csv)
    assert len(rec) == 27225 and rec.frame == "tracker"
    model, why = rec.reference()
    assert "calibrated on 2000 of its rows" in why and model.frame == "tracker"
    assert rec.errors.mean() < 4.0  # the calibrated model's residual on this data is about 2.5 mm


def test_the_view_command_serves_a_replay_and_a_console(tmp_path, capsys):
    robot = make_robot("sim:structure1", seed=0)
    path = tmp_path / "d.csv"
    Dataset(action_grid(3, 5.0, 10.0), np.array([robot.model.forward(a) for a in action_grid(3, 5.0, 10.0)]),
            {"robot": "sim:structure1"}).save(path)
    ready = tmp_path / "ready.json"
    assert main(["view", "--replay", str(path), "--port", "0", "--duration", "0.3", "--json", "--ready-file", str(ready)]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["rows"] == 19 and info["url"].startswith("http://127.0.0.1:")
    assert json.loads(ready.read_text()) == info
    assert main(["view", "--robot", "sim:structure1", "--controller", "cc", "--port", "0", "--duration", "0.3", "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    session = json.loads(lines[-1])
    assert session["commands"] == 0 and session["refused"] == 0 and session["read_only"] is False
    assert main(["view", "--robot", "sim:structure1", "--replay", str(path)]) == 2
    assert "one of them" in capsys.readouterr().err
