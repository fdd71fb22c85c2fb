"""``tendonlab reproduce``: the main job, the thesis pipeline on the embedded default."""

from __future__ import annotations

from tendonlab.cli._common import (
    add_config_option,
    add_data_option,
    add_json_option,
    add_output_option,
    add_progress_option,
    command_parser,
    refuse_existing,
    report,
    run_folder,
)
from tendonlab.cli.numbers import SEED
from tendonlab.experiments.reproduce import reproduce, step_keys


def register(sub) -> None:
    p = command_parser(
        sub, "reproduce",
        help="run the thesis experiments (simulated by default) and write a report folder",
        description=(
            "Runs the thesis pipeline on simulated robots (no data or hardware needed) and writes a "
            "report folder: report.md with PNG figures next to the thesis's, metrics.json, "
            "config.json, log.txt and config.toml (valid input to --config). --quick is a short run "
            "(about 2 minutes); the full run is under 20 minutes on a 2-core machine. A folder that "
            "holds files is refused unless --overwrite (replace the report) or --resume (merge into it: "
            f"the steps run now replace their sections, the others stay). The steps, for --only: {', '.join(step_keys())}."
        ),
        examples=[
            "tendonlab reproduce --out reproduce",
            "tendonlab reproduce --quick --out R",
            "tendonlab reproduce --data measured.csv --out report-real",
            "tendonlab reproduce --quick --only model_workspace dataset_collection --out R --resume",
        ],
    )
    add_output_option(p, metavar="DIR", default="reproduce", help="report folder")
    p.add_argument("--resume", action="store_true",
                   help="run into the report folder of an earlier run (same --quick, --seed, --data): the steps run now "
                        "replace their sections, every other section stays")
    p.add_argument("--quick", action="store_true", help="short run: coarser grids, shorter training")
    p.add_argument("--seed", type=SEED, default=0, help="seed of every simulated and learned part")
    add_data_option(p, required=False, help="real measured dataset to use where a step can (e.g. ARM-Lab measured.csv)")
    p.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="STEP",
        choices=step_keys(),
        help=f"run only these steps, after the steps they need (which the report marks): {', '.join(step_keys())}",
    )
    add_config_option(p)
    add_json_option(p)
    add_progress_option(p)
    p.set_defaults(func=run)


def run(args) -> int:
    out = refuse_existing(args.out, args.overwrite or args.resume, other="--resume to merge into the report")
    with run_folder(args, out):
        metrics = reproduce(
            out,
            quick=args.quick,
            seed=args.seed,
            data=args.data,
            data_format=args.format,
            only=args.only,
            progress=not args.no_progress,
            resume=args.resume,
        )
    return report({"out": str(out), "report": str(out / "report.md"), "metrics": metrics}, args,
                  f"report: {out / 'report.md'} ({len(metrics)} step{'s' * (len(metrics) != 1)} run)")
