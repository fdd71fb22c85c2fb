"""``tendonlab reproduce``: the main job, the thesis pipeline on the embedded default."""

from __future__ import annotations

from tendonlab.data.formats import FORMATS
from tendonlab.experiments.reproduce import reproduce, step_keys


def register(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="run the thesis experiments (simulated by default) and write a report folder",
        description=(
            "Runs the thesis pipeline on simulated robots (no data or hardware needed) and writes a "
            "report folder: report.md with PNG figures next to the thesis's, metrics.json and "
            "config.json. --quick is a short run (about 2 minutes); the full run is under 20 minutes "
            "on a 2-core machine."
        ),
    )
    p.add_argument("--out", default="reproduce", help="report folder (default ./reproduce)")
    p.add_argument("--quick", action="store_true", help="short run: coarser grids, shorter training")
    p.add_argument("--seed", type=int, default=0, help="seed of every simulated and learned part (default 0)")
    p.add_argument("--data", default=None, help="real measured dataset to use where a step can (e.g. ARM-Lab measured.csv)")
    p.add_argument("--format", choices=FORMATS, default=None, help="format of --data (default: from the file)")
    p.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="STEP",
        help=f"run only these steps, after the steps they need (which the report marks): {', '.join(step_keys())}",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args) -> int:
    reproduce(
        args.out,
        quick=args.quick,
        seed=args.seed,
        data=args.data,
        data_format=args.format,
        only=args.only,
        progress=not args.no_progress,
    )
    print(f"report: {args.out}/report.md")
    return 0
