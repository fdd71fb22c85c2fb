"""``tendonlab train supervised``: train (optionally tune, or fine-tune) the learned models."""

from __future__ import annotations

from tendonlab.cli._common import print_json
from tendonlab.control.learned.runs import run_supervised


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
    p.add_argument("--worker", type=int, default=0, metavar="N",
                   help="this worker's number in a shared study (seeds its sampler; workers share --data and --seed, default 0)")
    p.add_argument("--trial-epochs", type=int, default=None, help="cap on a tuning trial's epochs")
    p.add_argument("--tune-only", action="store_true", help="only run the trials (a worker); do not train or write MODEL")
    p.add_argument("--residual", action="store_true",
                   help="train the residual model instead: the constant-curvature model calibrated on the rows plus a learned "
                        "correction (learns from a few hundred rows)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing MODEL")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    print_json(run_supervised(
        args.data, args.out, data_format=args.format, run_dir=args.run_dir, preset=args.preset, seed=args.seed,
        epochs=args.epochs, rows=args.rows, val_fraction=args.val_fraction, refine=args.refine, init=args.init,
        tune_trials=args.tune, storage=args.storage, study=args.study, worker=args.worker, trial_epochs=args.trial_epochs,
        tune_only=args.tune_only, residual=args.residual, overwrite=args.overwrite, progress=not args.no_progress,
    ))
    return 0
