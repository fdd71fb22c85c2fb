"""A training run of ``tendonlab train supervised``: which rows train, the fine-tuning rule, and the
run folder (``config.json``, ``history.json``, ``metrics.json``, ``loss.png``) beside the model.

:func:`run_supervised` is the whole run (optionally tuning first, or training the residual model
instead); the pieces are public for scripts that want one of them.
"""

from __future__ import annotations

import json
import textwrap
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from tendonlab.atomic import begin_run, mark_complete, write_text
from tendonlab.control.learned.checkpoint import checkpoint_sha256
from tendonlab.control.learned.config import PRESETS, THESIS_TRAIN_ROWS, TrainConfig
from tendonlab.control.learned.model import SupervisedModel, evaluate_offline, load_model
from tendonlab.control.learned.residual import ResidualConfig, train_residual
from tendonlab.control.learned.training import TrainResult, check_rows, train_supervised
from tendonlab.control.learned.tuning import best_config, tune
from tendonlab.data import Dataset
from tendonlab.plotting import new_figure, save, styled

#: Smallest readout ridge when fine-tuning a least-squares readout on a new dataset.
FINE_TUNE_RIDGE = 1e-3


def preset_config(preset: str, *, seed: int = 0, epochs: int | None = None, val_fraction: float | None = None,
                  refine: int | None = None) -> TrainConfig:
    """The config of a named preset with the run's seed and overrides (``epochs`` sets the inverse
    network's epochs, and the forward network's too where that one trains by Adam).

    Examples
    --------
    >>> config = preset_config("fast", seed=3, epochs=2)
    >>> config.seed, config.inverse_epochs, config.forward_epochs, config.readout
    (3, 2, 0, 'lstsq')
    >>> preset_config("thesis", epochs=5).forward_epochs                  # the thesis's forward net trains by Adam
    5
    """
    config = PRESETS[preset]
    changes: dict = {"seed": seed}
    if epochs is not None:
        changes["inverse_epochs"] = epochs
        if config.readout == "adam":
            changes["forward_epochs"] = epochs
    if val_fraction is not None:
        changes["val_fraction"] = val_fraction
    if refine is not None:
        changes["refine"] = refine
    return replace(config, **changes)


def select_rows(dataset: Dataset, config: TrainConfig, *, rows: int | None = None, thesis: bool = False) -> tuple[Dataset, Dataset | None, list[str]]:
    """``(train_set, validation_set or None, notes)``.

    The validation rows (``config.val_fraction``, seeded) are split off first, so that ``rows``
    never borrows from them; ``rows`` then takes a seeded subset of the training part (10 or more,
    at most all of it). ``thesis``: without ``rows``, the thesis's 29,600 training rows where the
    dataset has them (all rows otherwise, with a note).

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                              # (61, 3) mm
    >>> data = Dataset(actions, ConstantCurvature().forward(actions))     # tips (61, 3) mm, base frame
    >>> train, validation, notes = select_rows(data, TrainConfig(val_fraction=0.1), rows=20)
    >>> len(train), len(validation), notes
    (20, 6, [])
    >>> select_rows(data, TrainConfig(val_fraction=0.1), thesis=True)[2]
    ['thesis preset: 29600 training rows asked, the dataset has 55 after the validation split; using all']
    """
    notes: list[str] = []
    train_set, val_set = dataset.split(1.0 - config.val_fraction, seed=config.seed) if config.val_fraction > 0 else (dataset, None)
    if rows is None and thesis:
        rows = THESIS_TRAIN_ROWS
        if rows > len(train_set):
            notes.append(f"thesis preset: {THESIS_TRAIN_ROWS} training rows asked, the dataset has {len(train_set)} after the validation split; using all")
            rows = None
    if rows is not None:
        if rows < 10 or rows > len(train_set):
            raise ValueError(f"--rows {rows}: must be between 10 and the {len(train_set)} training rows")
        pick = np.sort(np.random.default_rng(config.seed).permutation(len(train_set))[:rows])
        train_set = train_set.subset(pick)
    return train_set, val_set, notes


def fine_tuning_config(config: TrainConfig, init: SupervisedModel | None) -> tuple[TrainConfig, list[str]]:
    """The config for fine-tuning ``init`` (None: ``config`` as it is) and the notes on changes.

    A small dataset of a new structure cannot pin down a wide least-squares readout alone: its
    ridge is raised to at least :data:`FINE_TUNE_RIDGE`.

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.control.learned.config import NetConfig, TrainConfig
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                              # (61, 3) mm
    >>> data = Dataset(actions, ConstantCurvature().forward(actions))     # tips (61, 3) mm, base frame
    >>> tiny = TrainConfig(inverse=NetConfig(1, 16), forward=NetConfig(1, 64, init_scale=5.0), inverse_epochs=1, val_fraction=0)
    >>> from tendonlab.control.learned.training import train_supervised
    >>> start = train_supervised(data, tiny).model                       # the model to fine-tune
    >>> config, notes = fine_tuning_config(TrainConfig(), start)
    >>> config.ridge, notes
    (0.001, ['fine-tuning: forward readout ridge raised to 1e-3'])
    >>> fine_tuning_config(TrainConfig(), None)[1]
    []
    """
    if init is not None and config.readout == "lstsq" and config.ridge < FINE_TUNE_RIDGE:
        return replace(config, ridge=FINE_TUNE_RIDGE), ["fine-tuning: forward readout ridge raised to 1e-3"]
    return config, []


def write_run(run_dir, result: TrainResult, *, record: dict, model_path) -> dict:
    """Write the run folder of a training run: ``config.json`` (``record``), ``history.json`` (loss
    curves), ``metrics.json`` (validation, returned) and ``loss.png``, each atomically, then the
    ``complete`` marker (:mod:`tendonlab.atomic`).

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.control.learned.config import NetConfig, TrainConfig
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                              # (61, 3) mm
    >>> data = Dataset(actions, ConstantCurvature().forward(actions))     # tips (61, 3) mm, base frame
    >>> tiny = TrainConfig(inverse=NetConfig(1, 16), forward=NetConfig(1, 64, init_scale=5.0), inverse_epochs=1, val_fraction=0)
    >>> from tendonlab.control.learned.training import train_supervised
    >>> metrics = write_run("tiny.run", train_supervised(data, tiny), record={"preset": "tiny"}, model_path="tiny.safetensors")
    >>> import os; sorted(os.listdir("tiny.run")), metrics["model"]
    (['complete', 'config.json', 'history.json', 'loss.png', 'metrics.json'], 'tiny.safetensors')
    """
    run_dir = begin_run(run_dir)
    write_text(run_dir / "config.json", json.dumps(record, indent=2) + "\n")
    write_text(run_dir / "history.json", json.dumps(result.history) + "\n")
    metrics = {"train_seconds": round(result.seconds, 2), "validation": result.metrics, "model": str(model_path)}
    write_text(run_dir / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    plot_history(result.history, run_dir / "loss.png")
    mark_complete(run_dir, ["config.json", "history.json", "metrics.json", "loss.png"])
    return metrics


@styled
def plot_history(history: dict, path) -> Path:
    """Learning curves (MSE per epoch, log scale, train and validation) of each network trained
    by epochs; a network solved in closed form (a least-squares readout, no epochs) has no curve,
    and its two losses are stated under the figure instead. A PNG at ``path``.

    Examples
    --------
    >>> history = {"inverse_train": [1.0, 0.5], "inverse_val": [1.2, 0.6], "forward_readout_train": 1e-4}
    >>> plot_history(history, "loss.png")
    PosixPath('loss.png')
    """
    nets = (("inverse", "mm\u00b2 (command)"), ("forward", "normalised tip"))
    curves = [(net, unit) for net, unit in nets if history.get(f"{net}_train")]
    notes = []
    for net, unit in nets:
        readout = {split: history.get(f"{net}_readout_{split}") for split in ("train", "val")}
        readout = {k: v for k, v in readout.items() if v is not None}
        if readout and (net, unit) not in curves:
            losses = ", ".join(f"{k} {v:.3g}" for k, v in readout.items())
            notes.append(f"{net} network: least-squares readout, no epochs (MSE [{unit}]: {losses})")
    fig = new_figure((max(6.4, 4.6 * len(curves)), 4.0))
    for k, (net, unit) in enumerate(curves):
        ax = fig.add_subplot(1, len(curves), k + 1)
        for split, style in (("train", "-"), ("val", "--")):
            curve = history.get(f"{net}_{split}") or []
            if curve:
                ax.plot(range(1, len(curve) + 1), curve, style, label=split)
        for split, marker in (("train", "o"), ("val", "s")):
            value = history.get(f"{net}_readout_{split}")
            if value is not None:
                ax.plot([len(history[f"{net}_train"])], [value], marker, label=f"{split} after least-squares readout")
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_ylabel(f"MSE [{unit}]")
        ax.set_title(f"{net} network")
        ax.legend()
    if not curves:
        ax = fig.add_subplot()
        ax.set_axis_off()
        ax.text(0.5, 0.5, "no network was trained by epochs", ha="center", va="center", transform=ax.transAxes)
    if notes:
        fig.supxlabel("\n".join(textwrap.fill(n, 90) for n in notes), fontsize=8)
    fig.suptitle("Training of the supervised model")
    return save(fig, path)


def run_supervised(data, out, *, data_format: str | None = None, run_dir=None, preset: str = "default", seed: int = 0,
                   epochs: int | None = None, rows: int | None = None, val_fraction: float | None = None, refine: int | None = None,
                   init=None, tune_trials: int = 0, storage: str | None = None, study: str = "tendonlab-supervised",
                   trial_epochs: int | None = None, worker: int = 0, tune_only: bool = False, residual: bool = False, prior: str = "cc",
                   overwrite: bool = False, progress: bool = True, forward_data=None) -> dict:
    """Train on the dataset file ``data`` and write the model file ``out`` and its run folder
    (default: ``out`` with ``.run`` for its suffix); returns the run's report (validation metrics
    in mm, run folder, notes, tuning).

    ``tune_trials``: Optuna trials first (``storage``/``study`` share them between processes),
    then train the best config (``worker``: this process's number in a shared study); ``tune_only``: only the trials, the report is the tuning's.
    ``init``: a model file to fine-tune. ``residual``: train the residual model instead, on the
    calibrated ``prior`` (``"cc"`` or ``"cosserat"``).
    ``forward_data``: a dataset file of more rows for the forward network only (a grid beside
    least-pull rows, for a robot with more than three cables; see
    :func:`~tendonlab.control.learned.training.train_supervised`).

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                              # (61, 3) mm
    >>> data = Dataset(actions, ConstantCurvature().forward(actions))     # tips (61, 3) mm, base frame
    >>> path = data.save("grid.csv")
    >>> report = run_supervised("grid.csv", "model.safetensors", preset="fast", epochs=1, progress=False)
    >>> report["run_dir"], report["validation"]["rows"], len(report["sha256"])
    ('model.run', 6, 64)
    """
    out = Path(out)
    if out.exists() and not overwrite and not tune_only:
        raise ValueError(f"--out {out}: exists already; pass --overwrite to replace it")
    dataset = Dataset.load(data, format=data_format)
    extra = Dataset.load(forward_data) if forward_data is not None else None
    if extra is not None and (residual or tune_trials):
        raise ValueError("--forward-data: applies to training the pure network, not to --residual or --tune")
    config = preset_config(preset, seed=seed, epochs=epochs, val_fraction=val_fraction, refine=refine)
    train_set, val_set, notes = select_rows(dataset, config, rows=rows, thesis=preset == "thesis")
    check_rows(len(train_set), 0 if val_set is None else len(val_set), validate=config.val_fraction > 0,
               where=f"{data} ({len(dataset)} rows, validation fraction {config.val_fraction:g})")
    run_dir = Path(run_dir) if run_dir else out.with_suffix(".run")
    if residual:
        if tune_trials or init:
            raise ValueError("--residual: --tune and --init apply to the pure network only")
        return _run_residual(data, dataset, train_set, val_set, out, run_dir, notes, seed=seed, overwrite=overwrite, prior=prior)
    tuning = None
    if tune_trials:
        found = tune(
            train_set, tune_trials, base=config, storage=storage, study_name=study,
            sampler="random" if preset == "thesis" else "tpe", seed=config.seed, worker=worker,
            progress=progress, trial_epochs=trial_epochs,
        )
        tuning = {
            "study": study,
            "storage": storage or "memory",
            "trials": len(found.trials),
            "best_value_mm": found.best_value,
            "best_params": found.best_params,
        }
        if tune_only:
            return tuning
        config = best_config(found, config)

    start = load_model(init) if init else None
    config, more = fine_tuning_config(config, start)
    notes += more
    result = train_supervised(train_set, config, progress=progress, init=start, validation=val_set, forward_data=extra)
    result.model.metadata["dataset_fingerprint"] = dataset.fingerprint()
    result.model.metadata["dataset_path"] = str(data)
    result.model.save(out, overwrite=overwrite)
    record = {
        "command": "train supervised", "data": str(data), "preset": preset, "rows": len(train_set),
        "validation_rows": 0 if val_set is None else len(val_set), "init": init, "config": config.to_dict(),
        "forward_data": None if forward_data is None else str(forward_data),
        "tuning": tuning, "notes": notes,
    }
    metrics = write_run(run_dir, result, record=record, model_path=out)
    return {**metrics, "sha256": checkpoint_sha256(out), "run_dir": str(run_dir), "notes": notes, "tuning": tuning,
            "config": config.to_dict()}


def _run_residual(data, dataset, train_set, val_set, out: Path, run_dir: Path, notes: list[str], *, seed: int, overwrite: bool,
                  prior: str = "cc") -> dict:
    config = ResidualConfig(seed=seed)
    started = time.perf_counter()
    model = train_residual(train_set, config, prior=prior)
    seconds = round(time.perf_counter() - started, 3)
    model.metadata["dataset_fingerprint"] = dataset.fingerprint()
    model.save(out, overwrite=overwrite)
    begin_run(run_dir)
    metrics = {"train_seconds": seconds, "validation": evaluate_offline(model, val_set) if val_set is not None else {},
               "model": str(out)}
    write_text(run_dir / "config.json", json.dumps({
        "command": "train supervised --residual", "data": str(data), "rows": len(train_set), "prior": prior,
        "config": {**asdict(config), "ridges": list(config.ridges)}, "ridge_chosen": model.metadata["ridge"], "notes": notes,
    }, indent=2) + "\n")
    write_text(run_dir / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    mark_complete(run_dir, ["config.json", "metrics.json"])
    return {**metrics, "sha256": checkpoint_sha256(out), "run_dir": str(run_dir)}
