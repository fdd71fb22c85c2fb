"""``tendonlab calibrate``: fit the constant-curvature model to a measured dataset."""

from __future__ import annotations

from pathlib import Path

from tendonlab.cli._common import print_json
from tendonlab.data import read_dataset
from tendonlab.data.formats import FORMATS
from tendonlab.kinematics.calibration import DEFAULT_FIT, FITTABLE, calibrate, plot_residuals


def register(sub) -> None:
    p = sub.add_parser(
        "calibrate",
        help="fit the constant-curvature model (cable mapping, rigid transform, length, gain) to a dataset",
        description=(
            "Least squares on corresponding rows: which data column drives which model cable, the "
            "rigid transform base -> tracker frame, and the backbone length and cable radius (the "
            "bending gain); the phi offset is the twist of the fitted rotation about the robot axis. "
            "Prints the residuals before (nominal model, rigid registration only) and after, and "
            "writes the calibration JSON, usable as robot SPEC cc:FILE."
        ),
    )
    p.add_argument("--data", required=True, metavar="FILE", help="measured dataset (.parquet, .csv, ARM-Lab .csv/.txt)")
    p.add_argument("--format", choices=FORMATS, default=None, help="format of FILE (default: from the file)")
    p.add_argument("--out", required=True, metavar="FILE", help="calibration JSON to write (never overwritten)")
    p.add_argument(
        "--fit",
        default=",".join(DEFAULT_FIT),
        help=f"comma-separated physical parameters to fit, of {','.join(FITTABLE)} (default {','.join(DEFAULT_FIT)}; "
        "slack adds a dead band per cable); the cable mapping and rigid transform are always fitted",
    )
    p.add_argument("--holdout", type=float, default=0.0, help="fraction of rows kept out of the fit and reported apart (default 0)")
    p.add_argument("--seed", type=int, default=0, help="seed of the held-out split (default 0)")
    p.add_argument("--loss", default="linear", choices=["linear", "soft_l1", "huber", "cauchy"], help="least-squares loss (robust ones with a 1 mm scale)")
    p.add_argument("--plot", default=None, metavar="PNG", help="also plot the residuals before/after to this PNG")
    p.set_defaults(func=run)


def run(args) -> int:
    out = Path(args.out)
    if out.exists():
        raise ValueError(f"--out {out}: exists already; not overwriting a calibration")
    dataset = read_dataset(args.data, format=args.format)
    fit = tuple(x.strip() for x in args.fit.split(",") if x.strip())
    cal = calibrate(dataset, fit=fit, holdout=args.holdout, seed=args.seed, loss=args.loss)
    cal.save(out)
    if args.plot:
        plot_residuals(cal, dataset, args.plot)
    report = cal.report
    print_json(
        {
            "out": str(out),
            "parameters": report["parameters"],
            "before": report["before"],
            "after": report["after"],
            "use_as": f"--robot cc:{out}",
        }
    )
    return 0
