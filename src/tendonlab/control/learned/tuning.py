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

import logging
from dataclasses import replace

from tendonlab.control.learned.config import NetConfig, TrainConfig
from tendonlab.control.learned.model import evaluate_offline
from tendonlab.control.learned.training import train_supervised
from tendonlab.progress import Progress

log = logging.getLogger(__name__)

OBJECTIVE = "refined_command_error_mean_mm"


def make_storage(url: str | None):
    """An Optuna storage for ``url`` (None: in memory).

    Examples
    --------
    >>> make_storage(None) is None, type(make_storage("study.journal")).__name__
    (True, 'JournalStorage')
    >>> make_storage("study.db")
    Traceback (most recent call last):
    ...
    ValueError: --storage 'study.db': use journal:PATH (a journal file) or an RDB URL such as sqlite:///study.db
    """
    if url is None:
        return None
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    if url.startswith("journal:"):
        return JournalStorage(JournalFileBackend(url[len("journal:"):]))
    if url.endswith((".journal", ".log")) and "://" not in url:
        return JournalStorage(JournalFileBackend(url))
    if "://" in url:
        return _rdb_storage(url)
    raise ValueError(f"--storage {url!r}: use journal:PATH (a journal file) or an RDB URL such as sqlite:///study.db")


def _rdb_storage(url: str, attempts: int = 5):
    """Optuna's RDB storage; workers that start together race to create its tables, and the
    losers of that race see a unique-key violation: they retry and find the tables made."""
    import time

    import optuna
    from sqlalchemy.exc import ArgumentError, IntegrityError, NoSuchModuleError, OperationalError, ProgrammingError

    for attempt in range(attempts):
        try:
            return optuna.storages.RDBStorage(url)
        except (IntegrityError, ProgrammingError):
            if attempt == attempts - 1:
                raise
            time.sleep(0.2 * (attempt + 1))
        except (NoSuchModuleError, ArgumentError) as exc:  # bogus://x, a URL SQLAlchemy cannot parse
            raise ValueError(f"--storage {url!r}: not a database URL SQLAlchemy knows ({exc}); use journal:PATH, "
                             "sqlite:///study.db or postgresql://USER@HOST/DB") from None
        except OperationalError as exc:  # no server there, refused, wrong password
            raise ValueError(f"--storage {url!r}: cannot open the study's database ({str(exc).splitlines()[0]})") from None
    raise AssertionError("unreachable")


def suggest(trial, base: TrainConfig) -> TrainConfig:
    """A trial's config: ``base`` with the searched hyper-parameters replaced.

    Examples
    --------
    >>> import optuna
    >>> trial = optuna.trial.FixedTrial({"inverse_depth": 1, "inverse_width": 32, "activation": "tanh", "forward_width": 200,
    ...                                  "forward_init_scale": 5.0, "lr": 1e-3, "batch": 128, "epochs": 5})
    >>> config = suggest(trial, TrainConfig())
    >>> config.inverse, config.forward.width, config.lr, config.batch, config.inverse_epochs
    (NetConfig(depth=1, width=32, activation='tanh', init_scale=1.0), 200, 0.001, 128, 5)
    """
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
         sampler: str = "tpe", seed: int = 0, worker: int = 0, progress: bool = False, trial_epochs: int | None = None):
    """Run ``trials`` trials (this process's share) and return the Optuna study.

    ``dataset``: the training rows; a validation part (``base.val_fraction``, at least 5 %) is
    split off with ``base.seed`` and scores each trial (mm). ``sampler``: ``"tpe"`` (default) or
    ``"random"`` (the thesis's Keras RandomSearch), seeded by ``(seed, worker)``: workers sharing
    one study run with the same data and ``base`` but distinct ``worker`` numbers, so that their
    samplers propose different trials. A worker whose rows differ from those the study was created
    on is refused (its trials would be scored on other validation rows). ``trial_epochs``: cap on
    the inverse epochs of a trial (the final model trains with the best parameters and the full
    epochs). Every trial stores what :func:`replay_trial` needs to train it again.

    Example::

        study = tune(data, 20, storage="postgresql://lab@db-host/tendonlab", study_name="s1", worker=3)
        study.best_value  # mm
    """
    import numpy as np
    import optuna

    base = base or TrainConfig()
    train_set, val_set = _tuning_split(dataset, base)
    samplers = {"tpe": optuna.samplers.TPESampler, "random": optuna.samplers.RandomSampler}
    if sampler not in samplers:
        raise ValueError(f"sampler must be one of {', '.join(samplers)}, got {sampler!r}")
    if worker < 0:
        raise ValueError(f"worker must be 0 or more, got {worker}")
    sampler_seed = int(np.random.SeedSequence([seed, worker]).generate_state(1)[0])
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        study_name=study_name, storage=make_storage(storage), direction="minimize",
        sampler=samplers[sampler](seed=sampler_seed), load_if_exists=True,
    )
    _check_same_rows(study, dataset.fingerprint(), study_name)

    def objective(trial):
        # What a replay needs beyond the searched parameters: the base config and the epoch cap.
        trial.set_user_attr("base_config", base.to_dict())
        trial.set_user_attr("trial_epochs", trial_epochs)
        trial.set_user_attr("worker", worker)
        result, metrics = _run_trial(trial, base, trial_epochs, train_set, val_set)
        for key, value in metrics.items():
            trial.set_user_attr(key, value)
        trial.set_user_attr("train_seconds", result.seconds)
        return metrics[OBJECTIVE]

    with Progress(trials, desc=f"tune {study_name}", unit="trial", enabled=progress) as bar:
        def done(study, trial) -> None:
            bar.update()
            log.info("tuning trial %d: %s mm (%s)", trial.number, trial.value, trial.params)

        study.optimize(objective, n_trials=trials, callbacks=[done])
    return study


def _tuning_split(dataset, base: TrainConfig):
    return dataset.split(1.0 - max(base.val_fraction, 0.05), seed=base.seed)


def _check_same_rows(study, fingerprint: str, study_name: str) -> None:
    known = study.user_attrs.get("rows_fingerprint")
    if known is None:
        study.set_user_attr("rows_fingerprint", fingerprint)
    elif known != fingerprint:
        raise ValueError(
            f"study {study_name!r} was created on training rows with fingerprint {known[:12]}..., this worker's rows give "
            f"{fingerprint[:12]}...: workers of one study need the same --data, --seed, --rows and --val-fraction "
            "(give each worker its own --worker number instead)"
        )


def _run_trial(trial, base: TrainConfig, trial_epochs: int | None, train_set, val_set):
    cfg = suggest(trial, base)
    if trial_epochs is not None:
        cfg = replace(cfg, inverse_epochs=min(cfg.inverse_epochs, trial_epochs), forward_epochs=min(cfg.forward_epochs, trial_epochs))
    result = train_supervised(train_set, cfg, validation=val_set)
    return result, evaluate_offline(result.model, val_set)


def replay_trial(dataset, trial) -> float:
    """Train a stored trial again from its stored parameters; returns its objective (mm).

    ``trial``: an Optuna ``FrozenTrial`` from any storage (``study.best_trial`` of a study that
    several workers shared, say); ``dataset``: the training rows the study ran on (the same rows
    :func:`tune` got). The base config and the epoch cap come from the trial's user attributes, so
    the value equals the stored ``trial.value``: how a lab checks that a study's best result is real
    before it trains the final model on it.

    Example::

        study = optuna.load_study(study_name="s1", storage=make_storage(url))
        replay_trial(data, study.best_trial)  # == study.best_value
    """
    import optuna

    if "base_config" not in trial.user_attrs:
        raise ValueError(f"trial {trial.number} has no stored base_config: it was not run by tendonlab's tune")
    base = TrainConfig.from_dict(trial.user_attrs["base_config"])
    train_set, val_set = _tuning_split(dataset, base)
    _, metrics = _run_trial(optuna.trial.FixedTrial(trial.params), base, trial.user_attrs.get("trial_epochs"), train_set, val_set)
    return float(metrics[OBJECTIVE])


def best_config(study, base: TrainConfig | None = None) -> TrainConfig:
    """The base config with the study's best parameters.

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.control.learned.config import NetConfig, TrainConfig
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                              # (61, 3) mm
    >>> data = Dataset(actions, ConstantCurvature().forward(actions))     # tips (61, 3) mm, base frame
    >>> tiny = TrainConfig(inverse=NetConfig(1, 16), forward=NetConfig(1, 64, init_scale=5.0), inverse_epochs=1, val_fraction=0)
    >>> study = tune(data, 2, base=tiny, trial_epochs=1)          # two short trials, in memory
    >>> config = best_config(study, tiny)
    >>> config.inverse.depth == study.best_params["inverse_depth"], config.lr == study.best_params["lr"]
    (True, True)
    """
    import optuna

    base = base or TrainConfig()
    fixed = optuna.trial.FixedTrial(study.best_params)
    return suggest(fixed, base)
