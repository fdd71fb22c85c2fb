"""Optuna studies shared by several worker processes: a journal file and a real PostgreSQL server.

The workers are separate ``tendonlab train supervised --tune-only`` processes, as a lab runs them
on several machines; the study they fill must hold every trial once, and its best trial must train
again to the value stored for it.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from tendonlab.control.learned.runs import preset_config, select_rows
from tendonlab.control.learned.tuning import make_storage, replay_trial
from tendonlab.data import Dataset
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid


def small_dataset() -> Dataset:
    actions = action_grid(3, 1.0, 10.0)
    tips = ConstantCurvature().forward(actions) + np.random.default_rng(0).normal(0, 0.05, (len(actions), 3))
    return Dataset(actions, tips, {"frame": "base", "robot": "cc"})


def run_two_workers(tmp_path, storage: str, study: str) -> Dataset:
    data = small_dataset()
    path = tmp_path / "data.parquet"
    data.save(path)
    cmd = [sys.executable, "-m", "tendonlab", "train", "supervised", "--data", str(path), "--out", str(tmp_path / "m.safetensors"),
           "--preset", "fast", "--tune", "2", "--tune-only", "--trial-epochs", "2", "--storage", storage,
           "--study", study, "--no-progress"]
    workers = [subprocess.Popen(cmd + ["--worker", str(w)], stdout=subprocess.PIPE, stderr=subprocess.PIPE) for w in (1, 2)]
    for w in workers:
        _, err = w.communicate(timeout=300)
        assert w.returncode == 0, err.decode()[-2000:]
    return data


def check_shared_study(storage: str, study_name: str, data: Dataset) -> None:
    import optuna

    study = optuna.load_study(study_name=study_name, storage=make_storage(storage))
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(done) == 4
    assert sorted(t.user_attrs["worker"] for t in done) == [1, 1, 2, 2]
    assert all(t.value > 0 for t in done)
    # Distinct worker numbers seed distinct samplers: the workers did not repeat each other's trials.
    assert len({tuple(sorted(t.params.items())) for t in done}) == 4
    # The tuning rows are what run_supervised hands to tune (the validation part split off first).
    train_rows, _, _ = select_rows(data, preset_config("fast", seed=0))
    assert study.user_attrs["rows_fingerprint"] == train_rows.fingerprint()
    best = study.best_trial
    assert replay_trial(train_rows, best) == pytest.approx(best.value, rel=1e-6, abs=1e-9)


def test_two_workers_share_a_journal_file(tmp_path):
    storage = f"journal:{tmp_path / 'study.journal'}"
    data = run_two_workers(tmp_path, storage, "shared")
    check_shared_study(storage, "shared", data)


def test_two_workers_share_a_postgresql_study(tmp_path, postgres_url):
    data = run_two_workers(tmp_path, postgres_url, "shared-pg")
    check_shared_study(postgres_url, "shared-pg", data)


def test_a_worker_on_other_rows_is_refused(tmp_path):
    from tendonlab.control.learned.tuning import tune

    storage = f"journal:{tmp_path / 'study.journal'}"
    data = small_dataset()
    base = preset_config("fast", seed=0, epochs=1)
    tune(data, 1, base=base, storage=storage, study_name="s", trial_epochs=1)
    with pytest.raises(ValueError, match=r"same --data, --seed.*--worker"):
        tune(data.subset(np.arange(len(data) - 10)), 1, base=base, storage=storage, study_name="s", trial_epochs=1)
