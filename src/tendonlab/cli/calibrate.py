"""``tendonlab calibrate``: fit the constant-curvature model or the Cosserat rod to a measured dataset."""

from __future__ import annotations

from tendonlab.cli._common import (
    add_data_option,
    add_json_option,
    add_output_option,
    command_parser,
    mm,
    refuse_existing,
    report,
)
from tendonlab.cli.numbers import COUNT, FRACTION, SEED
from tendonlab.data import read_dataset
from tendonlab.kinematics.calibration import DEFAULT_FIT, DEFAULT_HOLDOUT, FITTABLE, calibrate, plot_residuals

#: What ``--fit`` may name for ``--model cosserat`` (kept here so the parser does not load torch).
COSSERAT_FIT = ("length", "marker", "bending", "profile", "torsion", "axial", "radii", "angles", "compliance", "slack", "gravity",
                "tip_load")


def register(sub) -> None:
    p = command_parser(
        sub, "calibrate",
        help="fit the constant-curvature model or the Cosserat rod (cable mapping, rigid transform, physics) to a dataset",
        description=(
            "Least squares on corresponding rows: which data column drives which model cable, the "
            "rigid transform base -> tracker frame, and the backbone length and cable radius (the "
            "bending gain); the phi offset is the twist of the fitted rotation about the robot axis. "
            "Prints the residuals before (nominal model, rigid registration only) and after, on the "
            f"fitted rows and on the held-out ones (--holdout, {DEFAULT_HOLDOUT:g} by default, as in "
            "`workspace compare`), and writes the calibration JSON, usable as robot SPEC cc:FILE. "
            "With --model cosserat: a Cosserat rod started from the constant-curvature fit, with its stiffness "
            "(GJ, EA, optionally a bending profile), tendon offsets, compliance and slack, the direction and size "
            "of its self-weight and a tip load, fitted on a seeded subsample of the training rows (--rows); the "
            "file is then a SPEC cosserat:FILE."
        ),
        examples=[
            "tendonlab calibrate --data measured.csv --out cal.json",
            "tendonlab calibrate --data measured.csv --out cal.json --fit length,cable_radius,slack --plot residuals.png --json",
            "tendonlab calibrate --model cosserat --data measured.csv --out cosserat.json",
        ],
    )
    add_data_option(p, help="measured dataset (.parquet, .csv, ARM-Lab .csv/.txt)")
    add_output_option(p, metavar="FILE", help="calibration JSON to write (use it as robot SPEC cc:FILE or cosserat:FILE)")
    p.add_argument("--model", choices=("cc", "cosserat"), default="cc", help="model to calibrate (default cc)")
    p.add_argument(
        "--fit",
        default=None,
        help=f"comma-separated physical parameters to fit: for cc of {','.join(FITTABLE)} ({','.join(DEFAULT_FIT)} unless given; "
        f"slack adds a dead band per cable), for cosserat of {','.join(COSSERAT_FIT)} (all but bending and profile unless "
        "given); the cable mapping and rigid transform are always fitted",
    )
    p.add_argument("--holdout", type=FRACTION, default=DEFAULT_HOLDOUT,
                   help="fraction of rows kept out of the fit and reported apart (0: fit every row)")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the held-out split")
    p.add_argument("--loss", default="linear", choices=["linear", "soft_l1", "huber", "cauchy"], help="least-squares loss (robust ones with a 1 mm scale)")
    p.add_argument("--rows", type=COUNT, default=1000, help="cosserat: training rows the rod is fitted on, a seeded subsample (default 1000)")
    p.add_argument("--evaluations", type=COUNT, default=60, help="cosserat: least-squares evaluations (default 60; each solves every row)")
    p.add_argument("--pieces", type=COUNT, default=1,
                   help="cosserat: the rod as this many equal pieces whose bending stiffness may differ (fit 'profile'; default 1)")
    p.add_argument("--plot", default=None, metavar="PNG", help="also plot the residuals before/after to this PNG")
    add_json_option(p)
    p.set_defaults(func=run)


def _summary(result: dict) -> str:
    before, after = result["before"], result["after"]
    if result["model"] == "cc":
        lines = [f"calibrated on {before['fitted_rows']['n']} rows: mean residual {mm(before['fitted_rows']['mean'])} nominal "
                 f"-> {mm(after['fitted_rows']['mean'])} calibrated"]
    else:  # the start is the constant-curvature calibration; the rod is fitted on a subsample
        lines = [f"calibrated the Cosserat rod on {result['rows_fitted']} rows: mean residual {mm(before['fitted_rows']['mean'])} "
                 f"constant curvature -> {mm(after['fitted_rows']['mean'])} Cosserat"]
    if after.get("held_out_rows"):
        lines.append(f"held-out rows ({after['held_out_rows']['n']}): {mm(before['held_out_rows']['mean'])} -> "
                     f"{mm(after['held_out_rows']['mean'])}")
    params = result["parameters"]
    if result["model"] == "cc":
        lines.append(f"length {params['length_mm']:.2f} mm, cable radius {params['cable_radius_mm']:.3f} mm, "
                     f"cable order {params['cable_order']}, {params['handedness']}")
    else:
        lines.append(f"length {params['length_mm']:.2f} mm, tendon radii {[round(r, 3) for r in params['tendon_radius_mm']]} mm, "
                     f"cable order {params['cable_order']}, gravity in the tracker frame {[round(g, 3) for g in params['gravity_in_tracker']]}")
    lines.append(f"wrote {result['out']} (use it as {result['use_as']})")
    return "\n".join(lines)


def run(args) -> int:
    out = refuse_existing(args.out, args.overwrite)
    refuse_existing(args.plot, args.overwrite, option="--plot")
    dataset = read_dataset(args.data, format=args.format)
    fit = tuple(x.strip() for x in args.fit.split(",") if x.strip()) if args.fit else None
    if args.model == "cosserat":
        from tendonlab.kinematics.cosserat_calibration import COSSERAT_DEFAULT_FIT, calibrate_cosserat  # lazy: torch

        cal = calibrate_cosserat(dataset, fit=fit or COSSERAT_DEFAULT_FIT, holdout=args.holdout, seed=args.seed, rows=args.rows,
                                 loss=args.loss, pieces=args.pieces, max_evaluations=args.evaluations)
    else:
        cal = calibrate(dataset, fit=fit or DEFAULT_FIT, holdout=args.holdout, seed=args.seed, loss=args.loss)
    cal.save(out, overwrite=args.overwrite)
    if args.plot:
        plot_residuals(cal, dataset, args.plot)
    result = {
        "out": str(out),
        "model": args.model,
        "rows_fitted": cal.report["rows_fitted"],
        "parameters": cal.report["parameters"],
        "before": cal.report["before"],
        "after": cal.report["after"],
        "use_as": f"--robot {args.model}:{out}",
    }
    return report(result, args, _summary)
