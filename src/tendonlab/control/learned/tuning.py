"""Hyper-parameter search for the supervised models with Optuna (Algorithm 5's tuner).

The search space covers the inverse network's depth, width, activation, learning rate, batch size
and epochs, and the forward network's width and first-layer scale. Each trial trains on the
training split and is scored on the validation split by the refined inverse's command error (mm)
on held-out measured rows: a real held-out quantity that both networks decide.

Studies live in memory by default, or in ``storage``: a journal file (``journal:PATH`` or a path
ending ``.journal``/``.log``, Optuna's file-locked append-only log, safe for several processes on
one machine or a shared file system) or any RDB URL Optuna accepts (``sqlite:///study.db``,
``postgresql://user@host/db``) for several machines. Workers started with the same storage and
study name share one study: each adds its trials to it.
"""

from __future__ import annotations

from dataclasses import replace

from tendonlab.control.learned.config import NetConfig, TrainConfig
from tendonlab.control.learned.model import evaluate_offline
from tendonlab.control.learned.training import train_supervised

OBJECTIVE = "refined_command_error_mean_mm"


def make_storage(url: str | None):
    """An Optuna storage for ``url`` (None: in memory)."""
    if url is None:
        return None
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    if url.startswith("journal:"):
        return JournalStorage(JournalFileBackend(url[len("journal:"):]))
    if url.endswith((".journal", ".log")) and "://" not in url:
        return JournalStorage(JournalFileBackend(url))
    if "://" in url:
        return optuna.storages.RDBStorage(url)
    raise ValueError(f"--storage {url!r}: use journal:PATH (a journal file) or an RDB URL such as sqlite:///study.db")


def suggest(trial, base: TrainConfig) -> TrainConfig:
    """A trial's config: ``base`` with the searched hyper-parameters replaced."""
    inverse = NetConfig(
        depth=trial.suggest_int("inverse_depth", 1, 4),
        width=trial.suggest_int("inverse_width", 32, 256, log=True),
        activation=trial.suggest_categorical("activation", ["tanh", "silu", "gelu", "relu"]),
    )
    forward = replace(
        base.forward,
        width=trial.suggest_int("forward_width", 200, 2000, log=True),
        init_scale=trial.suggest_float("forward_init_scale", 1.0, 8.0),
    ) if base.readout == "lstsq" else NetConfig(depth=inverse.depth, width=inverse.width, activation=inverse.activation)
    return replace(
        base,
        inverse=inverse,
        forward=forward,
        lr=trial.suggest_float("lr", 1e-4, 1e-2, log=True),
        batch=trial.suggest_categorical("batch", [128, 256, 512, 1024, 2048]),
        inverse_epochs=trial.suggest_int("epochs", 5, max(6, base.inverse_epochs * 2)),
        forward_epochs=base.forward_epochs,
    )


def tune(dataset, trials: int, *, base: TrainConfig | None = None, storage: str | None = None, study_name: str = "tendonlab-supervised",
         sampler: str = "tpe", seed: int = 0, progress: bool = False, trial_epochs: int | None = None):
    """Run ``trials`` trials (this process's share) and return the Optuna study.

    ``sampler``: ``"tpe"`` (default) or ``"random"`` (the thesis's Keras RandomSearch).
    ``trial_epochs``: cap on the inverse epochs of a trial (the final model trains with the best
    parameters and the full epochs).
    """
    import optuna

    base = base or TrainConfig()
    train_set, val_set = dataset.split(1.0 - max(base.val_fraction, 0.05), seed=base.seed)
    samplers = {"tpe": optuna.samplers.TPESampler, "random": optuna.samplers.RandomSampler}
    if sampler not in samplers:
        raise ValueError(f"sampler must be one of {', '.join(samplers)}, got {sampler!r}")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        study_name=study_name, storage=make_storage(storage), direction="minimize",
        sampler=samplers[sampler](seed=seed), load_if_exists=True,
    )

    def objective(trial):
        cfg = suggest(trial, base)
        if trial_epochs is not None:
            cfg = replace(cfg, inverse_epochs=min(cfg.inverse_epochs, trial_epochs), forward_epochs=min(cfg.forward_epochs, trial_epochs))
        result = train_supervised(train_set, cfg, validation=val_set)
        metrics = evaluate_offline(result.model, val_set)
        for key, value in metrics.items():
            trial.set_user_attr(key, value)
        trial.set_user_attr("train_seconds", result.seconds)
        return metrics[OBJECTIVE]

    study.optimize(objective, n_trials=trials, show_progress_bar=progress)
    return study


def best_config(study, base: TrainConfig | None = None) -> TrainConfig:
    """The base config with the study's best parameters."""
    import optuna

    base = base or TrainConfig()
    fixed = optuna.trial.FixedTrial(study.best_params)
    return suggest(fixed, base)
