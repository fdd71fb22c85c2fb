"""The run folders of ``train rl`` and ``reproduce`` and the ready file of ``bench serve``: every
file goes through the atomic writer, and run folders carry the ``complete`` marker, written last."""

from __future__ import annotations

import json
import os

from tendonlab import atomic
from tendonlab.control.rl import protocol
from tendonlab.experiments import reproduce as rep
from tendonlab.virtual.bench import VirtualBench
from tendonlab.virtual.serve import serve


def _spy(monkeypatch) -> list[str]:
    seen: list[str] = []
    real = atomic.temp_path

    def spy(path):
        seen.append(os.path.basename(path))
        return real(path)

    monkeypatch.setattr(atomic, "temp_path", spy)
    return seen


def test_train_rl_writes_every_file_atomically_and_marks_the_folder_complete_last(tmp_path, monkeypatch):
    seen = _spy(monkeypatch)
    out = tmp_path / "run"
    protocol.train_run("thesis-dqn", out, timesteps=420, eval_targets=1, progress=False)
    for name in ("config.json", "episodes.csv", "evaluation.json", "learning_curve.png", "evaluation_errors.png"):
        assert name in seen, name
    assert seen[-1] == atomic.COMPLETE
    assert atomic.check_complete(out) is None
    listed = json.loads((out / atomic.COMPLETE).read_text())["files"]
    assert sorted(listed) == sorted(protocol.RUN_FILES)
    (out / "episodes.csv").write_text("episode\n0\n")  # cut short by hand
    assert "episodes.csv differs" in atomic.check_complete(out)


def test_a_train_rl_folder_is_incomplete_until_the_evaluation_is_written(tmp_path, monkeypatch):
    out = tmp_path / "run"

    def killed(*args, **kwargs):
        raise KeyboardInterrupt  # the run stops after the agent is saved, before the evaluation

    monkeypatch.setattr(protocol, "evaluate_trained", killed)
    try:
        protocol.train_run("thesis-dqn", out, timesteps=420, eval_targets=1, progress=False)
    except KeyboardInterrupt:
        pass
    assert (out / "agent.json").exists() and not (out / "evaluation.json").exists()
    assert "no 'complete' marker" in atomic.check_complete(out)


def _fake_step(ctx: rep.Context) -> rep.StepResult:
    atomic.write_bytes(ctx.path("fig.png"), b"\x89PNG fake")
    return rep.StepResult(metrics={"value": 1.0}, figures=[rep.Figure("fig.png", "a figure")])


def test_reproduce_writes_report_metrics_and_config_atomically_then_the_marker(tmp_path, monkeypatch):
    monkeypatch.setattr(rep, "load_steps", lambda: [rep.Step("fake", "A fake step", _fake_step)])
    out = tmp_path / "report"
    out.mkdir()
    (out / atomic.COMPLETE).write_text("{}")  # an earlier report's marker goes first
    seen = _spy(monkeypatch)
    metrics = rep.reproduce(out, quick=True, progress=False)
    assert metrics["fake"]["value"] == 1.0
    assert [n for n in seen if n != "fig.png"] == ["config.json", "metrics.json", rep.SECTIONS, "report.md", atomic.COMPLETE]
    assert atomic.check_complete(out) is None
    listed = json.loads((out / atomic.COMPLETE).read_text())["files"]
    assert sorted(listed) == ["config.json", "fig.png", "metrics.json", "report.md", rep.SECTIONS]


def test_a_reproduce_that_fails_midway_leaves_no_complete_marker(tmp_path, monkeypatch):
    def broken(ctx):
        raise RuntimeError("step failed")

    monkeypatch.setattr(rep, "load_steps", lambda: [rep.Step("fake", "A fake step", broken)])
    out = tmp_path / "report"
    out.mkdir()
    (out / atomic.COMPLETE).write_text("{}")
    try:
        rep.reproduce(out, quick=True, progress=False)
    except RuntimeError:
        pass
    assert "no 'complete' marker" in atomic.check_complete(out)


def test_serve_writes_its_ready_file_atomically(tmp_path, monkeypatch):
    seen = _spy(monkeypatch)
    bench = VirtualBench("sim:structure1", speed=None, natnet=False, keep_log=False)
    serve(bench, duration=0.1, ready_file=tmp_path / "ready.json")
    assert seen == ["ready.json"]
    info = json.loads((tmp_path / "ready.json").read_text())
    assert info["url"].startswith("socket://127.0.0.1:")
    assert [p.name for p in tmp_path.iterdir()] == ["ready.json"]
