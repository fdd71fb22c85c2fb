"""``tendonlab train supervised``: train (optionally tune, or fine-tune) the learned models."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from tendonlab.cli._common import print_json


def register_train(inner) -> None:
    p = inner.add_parser(
        "supervised",
        help="train the supervised inverse/forward models on a dataset",
        description=(
            "Train the inverse model (target x,y,z mm -> cable displacements mm, always on the rails with "
            "the smallest cable at zero) and the forward model (displacements -> tip) on a dataset, seeded. "
            "Writes the checkpoint MODEL (.safetensors: weights + JSON header with config, normalisation, "
            "rails, frame, units, dataset fingerprint; no pickle) and a run folder (default MODEL.run/) "
            "with config.json, metrics.json (validation), history.json and loss.png. --tune N searches "
            "hyper-parameters with Optuna first; --storage shares the study between processes/machines."
        ),
    )
    p.add_argument("--data", required=True, metavar="FILE", help="dataset file (.parquet, .csv, ARM-Lab .csv/.txt)")
    p.add_argument("--format", choices=["parquet", "csv", "armlab"], default=None, help="dataset format (default: from the file)")
    p.add_argument("--out", required=True, metavar="MODEL", help="checkpoint to write, e.g. runs/sl/model.safetensors")
    p.add_argument("--run-dir", metavar="DIR", default=None, help="run folder (default: MODEL with .run instead of its suffix)")
    p.add_argument("--preset", choices=["default", "fast", "thesis"], default="default",
                   help="recipe: default (meets the accuracy targets in < 60 s), fast (tests), thesis (Algorithm 5: "
                        "Adam, MSE, 2000 epochs, 29,600 training rows, no refinement; with --tune: random search)")
    p.add_argument("--seed", type=int, default=0, help="seed of the split, initialisation and batches (default 0)")
    p.add_argument("--epochs", type=int, default=None, help="override the inverse network's epochs")
    p.add_argument("--rows", type=int, default=None, help="train on this many rows (seeded subset; validation rows stay apart)")
    p.add_argument("--val-fraction", type=float, default=None, help="validation split (default 0.1)")
    p.add_argument("--refine", type=int, default=None, help="Gauss-Newton refinement steps at predict time (default 3; thesis 0)")
    p.add_argument("--init", metavar="MODEL", default=None, help="fine-tune this checkpoint on --data (keeps its normalisation and architecture; readout ridge >= 1e-3)")
    p.add_argument("--tune", type=int, default=0, metavar="N", help="run N Optuna trials first, then train the best config")
    p.add_argument("--storage", metavar="URL", default=None,
                   help="Optuna storage shared by workers: journal:PATH (file) or an RDB URL (sqlite:///s.db, postgresql://...); "
                        "default: in memory")
    p.add_argument("--study", default="tendonlab-supervised", help="Optuna study name (default tendonlab-supervised)")
    p.add_argument("--trial-epochs", type=int, default=None, help="cap on a tuning trial's epochs")
    p.add_argument("--tune-only", action="store_true", help="only run the trials (a worker); do not train or write MODEL")
    p.add_argument("--residual", action="store_true",
                   help="train the residual model instead: the constant-curvature model calibrated on the rows plus a learned "
                        "correction (learns from a few hundred rows)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing MODEL")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from tendonlab.control.supervised import PRESETS, THESIS_TRAIN_ROWS, load_model, train
    from tendonlab.data import Dataset

    out = Path(args.out)
    if out.exists() and not args.overwrite and not args.tune_only:
        raise ValueError(f"--out {out}: exists already; pass --overwrite to replace it")
    dataset = Dataset.load(args.data, format=args.format)
    config = PRESETS[args.preset]
    changes = {"seed": args.seed}
    if args.epochs is not None:
        changes["inverse_epochs"] = args.epochs
        if config.readout == "adam":
            changes["forward_epochs"] = args.epochs
    if args.val_fraction is not None:
        changes["val_fraction"] = args.val_fraction
    if args.refine is not None:
        changes["refine"] = args.refine
    config = replace(config, **changes)
    notes = []

    # The validation rows are split off first, so that --rows never borrows from them.
    train_set, val_set = dataset.split(1.0 - config.val_fraction, seed=config.seed) if config.val_fraction > 0 else (dataset, None)
    rows = args.rows
    if rows is None and args.preset == "thesis":
        rows = THESIS_TRAIN_ROWS
        if rows > len(train_set):
            notes.append(f"thesis preset: {THESIS_TRAIN_ROWS} training rows asked, the dataset has {len(train_set)} after the validation split; using all")
            rows = None
    if rows is not None:
        if rows < 10 or rows > len(train_set):
            raise ValueError(f"--rows {rows}: must be between 10 and the {len(train_set)} training rows")
        pick = np.sort(np.random.default_rng(config.seed).permutation(len(train_set))[:rows])
        train_set = train_set.subset(pick)

    if args.residual:
        return _run_residual(args, dataset, train_set, val_set, out, notes)
    tuning = None
    if args.tune:
        from tendonlab.control.tuning import best_config, tune

        study = tune(
            train_set, args.tune, base=config, storage=args.storage, study_name=args.study,
            sampler="random" if args.preset == "thesis" else "tpe", seed=config.seed,
            progress=not args.no_progress, trial_epochs=args.trial_epochs,
        )
        tuning = {
            "study": args.study,
            "storage": args.storage or "memory",
            "trials": len(study.trials),
            "best_value_mm": study.best_value,
            "best_params": study.best_params,
        }
        if args.tune_only:
            print_json(tuning)
            return 0
        config = best_config(study, config)

    init = load_model(args.init) if args.init else None
    if init is not None and config.readout == "lstsq" and config.ridge < 1e-3:
        # A small dataset of a new structure cannot pin down a wide least-squares readout alone.
        config = replace(config, ridge=1e-3)
        notes.append("fine-tuning: forward readout ridge raised to 1e-3")
    result = train(train_set, config, progress=not args.no_progress, init=init, validation=val_set)
    result.model.metadata["dataset_fingerprint"] = dataset.fingerprint()
    result.model.metadata["dataset_path"] = str(args.data)
    result.model.save(out, overwrite=args.overwrite)

    run_dir = Path(args.run_dir) if args.run_dir else out.with_suffix(".run")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(json.dumps({
        "command": "train supervised", "data": str(args.data), "preset": args.preset, "rows": len(train_set),
        "validation_rows": 0 if val_set is None else len(val_set), "init": args.init, "config": config.to_dict(),
        "tuning": tuning, "notes": notes,
    }, indent=2) + "\n")
    (run_dir / "history.json").write_text(json.dumps(result.history) + "\n")
    metrics = {"train_seconds": round(result.seconds, 2), "validation": result.metrics, "model": str(out)}
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    plot_history(result.history, run_dir / "loss.png")
    print_json({**metrics, "run_dir": str(run_dir), "notes": notes, "tuning": tuning})
    return 0


def plot_history(history: dict, path) -> Path:
    """Loss curves of both networks (log scale), train and validation."""
    from tendonlab.plotting import new_figure, save

    fig = new_figure((7.2, 3.6))
    for k, (net, unit) in enumerate((("inverse", "mm^2 (command)"), ("forward", "normalised tip"))):
        ax = fig.add_subplot(1, 2, k + 1)
        for split, style in (("train", "-"), ("val", "--")):
            curve = history.get(f"{net}_{split}") or []
            if curve:
                ax.plot(range(1, len(curve) + 1), curve, style, label=split)
        readout = {split: history.get(f"{net}_readout_{split}") for split in ("train", "val")}
        readout = {k: v for k, v in readout.items() if v is not None}
        if readout and not history.get(f"{net}_train"):
            # No epochs: the output layer was solved in closed form; show its two losses as bars.
            ax.bar(list(readout), list(readout.values()), color=["tab:blue", "tab:orange"][: len(readout)])
            ax.set_xlabel("least-squares readout (no epochs)")
        else:
            for split, marker in (("train", "o"), ("val", "s")):
                if split in readout:
                    n = len(history.get(f"{net}_train") or [])
                    ax.plot([max(n, 1)], [readout[split]], marker, label=f"{split} after least-squares readout")
            ax.set_yscale("log")
            ax.set_xlabel("epoch")
        ax.set_ylabel(f"MSE [{unit}]")
        ax.set_title(f"{net} network")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    return save(fig, path)


def _run_residual(args, dataset, train_set, val_set, out, notes) -> int:
    from dataclasses import asdict

    from tendonlab.control.residual import ResidualConfig, train_residual
    from tendonlab.control.supervised import evaluate_offline

    if args.tune or args.init:
        raise ValueError("--residual: --tune and --init apply to the pure network only")
    config = ResidualConfig(seed=args.seed)
    model = train_residual(train_set, config)
    model.metadata["dataset_fingerprint"] = dataset.fingerprint()
    model.save(out, overwrite=args.overwrite)
    run_dir = Path(args.run_dir) if args.run_dir else out.with_suffix(".run")
    run_dir.mkdir(parents=True, exist_ok=True)
    metrics = {"train_seconds": model.metadata["train_seconds"], "validation": evaluate_offline(model, val_set) if val_set is not None else {}, "model": str(out)}
    (run_dir / "config.json").write_text(json.dumps({
        "command": "train supervised --residual", "data": str(args.data), "rows": len(train_set),
        "config": {**asdict(config), "ridges": list(config.ridges)}, "ridge_chosen": model.metadata["ridge"], "notes": notes,
    }, indent=2) + "\n")
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    print_json({**metrics, "run_dir": str(run_dir)})
    return 0
