"""``tendonlab train supervised``: train (optionally tune, or fine-tune) the learned models."""

from __future__ import annotations

import contextlib
from pathlib import Path

from tendonlab.cli._common import (
    add_config_option,
    add_data_option,
    add_json_option,
    add_output_option,
    add_progress_option,
    command_parser,
    mm,
    refuse_existing,
    report,
    run_folder,
)
from tendonlab.cli.numbers import COUNT, FRACTION, NONNEGATIVE_COUNT, SEED
from tendonlab.control.learned.runs import run_supervised


def register_train(inner) -> None:
    """Add ``train supervised`` to the ``train`` group."""
    p = command_parser(
        inner, "supervised",
        help="train the supervised inverse/forward models on a dataset",
        description=(
            "Train the inverse model (target x,y,z mm -> cable displacements mm, always on the rails with "
            "the smallest cable at zero) and the forward model (displacements -> tip) on a dataset, seeded. "
            "Writes the checkpoint MODEL (.safetensors: weights + JSON header with config, normalisation, "
            "rails, frame, units, dataset fingerprint and its SHA-256; no pickle) and a run folder (default "
            "MODEL.run/) with config.json, metrics.json (validation), history.json, loss.png, log.txt and "
            "config.toml: `--config MODEL.run/config.toml` trains the same model again (the same SHA-256). "
            "--tune N searches hyper-parameters with Optuna first; --storage shares the study between "
            "processes/machines."
        ),
        examples=[
            "tendonlab train supervised --data measured.csv --out model.safetensors",
            "tendonlab train supervised --data d.parquet --preset fast --epochs 50 --out m.safetensors --json",
            "tendonlab train supervised --config model.run/config.toml --out model-again.safetensors",
        ],
    )
    add_data_option(p)
    add_output_option(p, metavar="MODEL", help="checkpoint to write, e.g. runs/sl/model.safetensors")
    p.add_argument("--run-dir", metavar="DIR", default=None, help="run folder (default: MODEL with .run instead of its suffix)")
    p.add_argument("--preset", choices=["default", "fast", "thesis", "redundant"], default="default",
                   help="recipe: default (meets the accuracy targets in < 60 s), fast (tests), thesis (Algorithm 5: "
                        "Adam, MSE, 2000 epochs, 29,600 training rows, no refinement; with --tune: random search), "
                        "redundant (more than three cables: --data of least-pull rows, --forward-data a grid; the "
                        "refinement keeps the least total pull)")
    p.add_argument("--forward-data", metavar="FILE", default=None,
                   help="more rows for the forward network only, e.g. a grid collection beside least-pull --data")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the split, initialisation and batches")
    p.add_argument("--epochs", type=COUNT, default=None, help="override the inverse network's epochs")
    p.add_argument("--rows", type=COUNT, default=None, help="train on this many rows (seeded subset; validation rows stay apart)")
    p.add_argument("--val-fraction", type=FRACTION, default=None, help="validation split (default 0.1)")
    p.add_argument("--refine", type=NONNEGATIVE_COUNT, default=None, help="Gauss-Newton refinement steps at predict time (default 3; thesis 0)")
    p.add_argument("--init", metavar="MODEL", default=None, help="fine-tune this checkpoint on --data (keeps its normalisation and architecture; readout ridge >= 1e-3)")
    p.add_argument("--tune", type=NONNEGATIVE_COUNT, default=0, metavar="N", help="run N Optuna trials first, then train the best config")
    p.add_argument("--storage", metavar="URL", default=None,
                   help="Optuna storage shared by workers: journal:PATH (file) or an RDB URL (sqlite:///s.db, postgresql://...); "
                        "default: in memory")
    p.add_argument("--study", default="tendonlab-supervised", help="Optuna study name")
    p.add_argument("--worker", type=NONNEGATIVE_COUNT, default=0, metavar="N",
                   help="this worker's number in a shared study (seeds its sampler; workers share --data and --seed)")
    p.add_argument("--trial-epochs", type=COUNT, default=None, help="cap on a tuning trial's epochs")
    p.add_argument("--tune-only", action="store_true", help="only run the trials (a worker); do not train or write MODEL")
    p.add_argument("--residual", action="store_true",
                   help="train the residual model instead: the constant-curvature model calibrated on the rows plus a learned "
                        "correction (learns from a few hundred rows)")
    p.add_argument("--prior", choices=["cc", "cosserat"], default="cc",
                   help="with --residual: the model calibrated on the rows under the correction, the constant-curvature model "
                        "(default) or the Cosserat rod")
    add_config_option(p)
    add_json_option(p)
    add_progress_option(p)
    p.set_defaults(func=run)


def _summary(r: dict) -> str:
    if "validation" not in r:  # --tune-only: the tuning's report
        return f"{r['trials']} trials in study {r['study']}: best {r['best_value_mm']:.4g} mm with {r['best_params']}"
    v = r["validation"]
    lines = [f"trained in {r['train_seconds']:.1f} s; wrote {r['model']} (SHA-256 {str(r.get('sha256', ''))[:16]}...)"]
    if v:
        names = {"refined_model_tip_error_mean_mm": "tip error of the refined command (forward model)",
                 "refined_command_error_mean_mm": "command error", "forward_tip_error_mean_mm": "forward tip error"}
        lines.append(f"validation ({v.get('rows', '?')} rows), means: "
                     + ", ".join(f"{name} {mm(v[k])}" for k, name in names.items() if k in v))
    lines += [f"note: {n}" for n in r.get("notes") or []]
    lines.append(f"run folder {r['run_dir']}")
    return "\n".join(lines)


def run(args) -> int:
    out = Path(args.out)
    run_dir = Path(args.run_dir) if args.run_dir else out.with_suffix(".run")
    if not args.tune_only:
        refuse_existing(out, args.overwrite)
        refuse_existing(run_dir, args.overwrite, option="--run-dir")
    # A --tune-only worker shares its study with others and writes no model: no run folder either.
    folder = contextlib.nullcontext({}) if args.tune_only else run_folder(args, run_dir)
    with folder as settings:
        result = run_supervised(
            args.data, out, data_format=args.format, run_dir=run_dir, preset=args.preset, seed=args.seed,
            epochs=args.epochs, rows=args.rows, val_fraction=args.val_fraction, refine=args.refine, init=args.init,
            tune_trials=args.tune, storage=args.storage, study=args.study, worker=args.worker, trial_epochs=args.trial_epochs,
            tune_only=args.tune_only, residual=args.residual, prior=args.prior, overwrite=args.overwrite,
            progress=not args.no_progress, forward_data=args.forward_data,
        )
        settings.update({k: result[k] for k in ("config", "sha256") if k in result})
    return report(result, args, _summary)
