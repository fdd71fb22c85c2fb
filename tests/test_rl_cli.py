"""``tendonlab train rl`` run folders and the Experiment 3 reproduce step (tiny budgets)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tendonlab.cli import main
from tendonlab.control import make_controller


def test_train_rl_writes_a_run_folder_and_a_loadable_agent(tmp_path, capsys):
    out = tmp_path / "dqn"
    code = main(["train", "rl", "--preset", "thesis-dqn", "--timesteps", "420", "--out", str(out), "--no-progress", "--json"])
    assert code == 0
    for name in ("agent.json", "policy.safetensors", "config.json", "episodes.csv", "learning_curve.png", "evaluation.json", "evaluation_errors.png"):
        assert (out / name).exists(), name
    ev = json.loads((out / "evaluation.json").read_text())
    assert ev["targets"] == 1 and ev["budget_steps"] == 400 and ev["mean_mm"] >= 0
    assert ev["target_set"] == "the training target"  # the label is kept beside the count
    assert json.loads(capsys.readouterr().out)["training"]["timesteps"] == 420
    ctrl = make_controller(f"agent:{out}")
    assert ctrl.agent.task.kind == "thesis"
    # a second run into the same folder is refused, nothing is overwritten
    assert main(["train", "rl", "--preset", "thesis-dqn", "--timesteps", "10", "--out", str(out), "--no-progress"]) == 2
    assert "pass --overwrite" in capsys.readouterr().err


def test_train_rl_on_a_noisy_robot_goes_through_the_robot(tmp_path, capsys):
    out = tmp_path / "sac"
    code = main(["train", "rl", "--robot", "sim:structure1", "--timesteps", "150", "--eval-targets", "3", "--out", str(out), "--no-progress", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["training"]["trained_on"] == "robot sim:structure1"
    assert summary["evaluation"]["targets"] == 3


def test_bad_options_are_refused_with_the_field(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["train", "rl", "--timesteps", "0", "--out", str(tmp_path / "x"), "--no-progress"])
    assert info.value.code == 2 and "--timesteps: 0 is out of range: must be an integer >= 1" in capsys.readouterr().err


def test_experiment3_step_reports_thesis_rows_and_figures(tmp_path, monkeypatch):
    from tendonlab.experiments import rl
    from tendonlab.experiments.reproduce import Context

    monkeypatch.setitem(rl.BUDGETS, "quick", {"dqn_steps": 300, "sac_steps": 600, "random_targets": 10, "transfer_points": 0})
    result = rl.REPRODUCE.run(Context(out=tmp_path, quick=True, progress=False))
    assert rl.REPRODUCE.key == "rl_following" and rl.REPRODUCE.needs == ("workspace_compare",)
    names = [r.name for r in result.rows]
    assert "thesis DQN, circle mean error" in names and any("random targets within 0.5 mm" in n for n in names)
    assert next(r for r in result.rows if r.name == "thesis DQN, circle mean error").thesis == 54.58
    for fig in result.figures:
        assert (tmp_path / fig.file).exists(), fig.file
    assert {f.thesis for f in result.figures} >= {"Fig. 6.8", "Fig. 6.9"}
    m = result.metrics
    assert 1 <= m["thesis_dqn"]["distinct_positions"] <= 100
    assert np.isfinite(m["goal_sac"]["circle"]["mean_mm"])


def test_follow_with_an_agent_controller_reports_every_command(tmp_path, capsys):
    from tendonlab.kinematics import ConstantCurvature

    agent = tmp_path / "agent"
    assert main(["train", "rl", "--timesteps", "150", "--eval-targets", "2", "--out", str(agent), "--no-progress"]) == 0
    m = ConstantCurvature()
    start, end = m.forward(np.array([3.0, 0.0, 0.0])), m.forward(np.array([0.0, 3.0, 0.0]))
    traj = tmp_path / "line.csv"
    assert main(["trajectory", "line", "--start", *map(str, start), "--end", *map(str, end), "--points", "4", "--out", str(traj)]) == 0
    capsys.readouterr()
    out = tmp_path / "follow"
    code = main(["follow", "--controller", f"agent:{agent}", "--robot", "cc", "--trajectory", str(traj), "--out", str(out), "--no-progress", "--nearest"])
    assert code == 0
    points = json.loads((out / "points.json").read_text())
    assert len(points) == 4
    for p in points:
        commands = np.array(p["commands"])
        assert commands.ndim == 2 and 1 <= len(commands) <= 200  # the agent's step budget
        assert (commands >= 0).all() and (commands <= 10).all()
        # the final tip is the model's tip at the last command sent
        np.testing.assert_allclose(m.forward(commands[-1]), p["measured_tip"], atol=1e-9)
