"""``tendonlab dataset info|convert``."""

from __future__ import annotations

from tendonlab.cli._common import print_json
from tendonlab.data.formats import FORMATS


def register(sub) -> None:
    p = sub.add_parser("dataset", help="inspect and convert dataset files")
    inner = p.add_subparsers(dest="dataset_command", metavar="ACTION")
    inner.required = True

    info = inner.add_parser("info", help="rows, ranges and metadata of a dataset file (JSON)")
    info.add_argument("path", help="dataset file (.parquet, .csv, ARM-Lab .csv/.txt)")
    info.add_argument("--format", choices=FORMATS, default=None, help="file format (default: from the file)")
    info.set_defaults(func=run_info)

    conv = inner.add_parser("convert", help="convert between Parquet, CSV and the ARM-Lab format")
    conv.add_argument("source", help="dataset file to read")
    conv.add_argument("dest", help="file to write (.parquet, .csv, or .txt for ARM-Lab); never overwritten")
    conv.add_argument("--from", dest="from_format", choices=FORMATS, default=None, help="format of SOURCE")
    conv.add_argument("--to", dest="to_format", choices=FORMATS, default=None, help="format of DEST")
    conv.set_defaults(func=run_convert)


def run_info(args) -> int:
    from tendonlab.data import read_dataset

    print_json(read_dataset(args.path, format=args.format).summary())
    return 0


def run_convert(args) -> int:
    from tendonlab.data import read_dataset

    dataset = read_dataset(args.source, format=args.from_format)
    dataset.save(args.dest, format=args.to_format)
    print(f"wrote {len(dataset)} rows to {args.dest}")
    return 0
