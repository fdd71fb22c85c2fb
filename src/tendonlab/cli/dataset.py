"""``tendonlab dataset info|convert|download``."""

from __future__ import annotations

import argparse
import sys

from tendonlab.cli._common import print_json
from tendonlab.data import read_dataset
from tendonlab.data.download import (
    ARMLAB_BYTES,
    ARMLAB_ROWS,
    ARMLAB_SHA256,
    ARMLAB_URL,
    MAX_BYTES,
    RETRIES,
    download_armlab,
)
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

    down = inner.add_parser(
        "download",
        help="download a public dataset (needs internet), verify its SHA-256 and convert it",
        description=(
            "Fetch the ARM-Lab measured dataset from its public GitHub repository "
            "(DaRu0204/RL_TD3_continuum_robot_control, dataset/Dataset-Actions-Positions.txt, MIT "
            "License), check its SHA-256, and write the raw file, armlab.parquet (mm) and "
            "download.json to OUT. Needs internet. A transfer cut short of its Content-Length is "
            "tried again (resumed where the server allows); the row count of the published file "
            f"({ARMLAB_ROWS:,}) is checked. No digest of the real file is pinned yet "
            "(unverified): without --sha256 the download is reported as not verified."
        ),
    )
    down.add_argument("name", choices=["armlab"], help="which dataset")
    down.add_argument("--out", required=True, metavar="DIR", help="folder to write to (files are never overwritten)")
    down.add_argument("--url", default=None, help="download from this URL instead (a mirror, or a local server in tests)")
    down.add_argument("--sha256", default=None, help="expected SHA-256 (64 hex digits) to verify against")
    down.add_argument(
        "--rows", type=_count_or_any, default=ARMLAB_ROWS, metavar="N|any",
        help=f"rows the file must have (default {ARMLAB_ROWS}, the published file's; any: not checked)",
    )
    down.add_argument(
        "--bytes", dest="size", type=_count_or_any, default=ARMLAB_BYTES, metavar="N|any",
        help="size in bytes the file must have (default: not checked, the published size is not pinned yet)",
    )
    down.add_argument(
        "--max-bytes", type=_count, default=MAX_BYTES, metavar="N",
        help=f"refuse a transfer larger than N bytes (default {MAX_BYTES:,}, 200 MB)",
    )
    down.add_argument(
        "--retries", type=int, default=RETRIES, metavar="N",
        help=f"how often a transfer cut short is tried again (default {RETRIES})",
    )
    down.add_argument("--timeout", type=float, default=60.0, help="network timeout, s (default 60)")
    down.set_defaults(func=run_download)


def _count(text: str) -> int:
    """A whole number >= 1 from the command line (argparse type)."""
    if not text.strip().isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 1")
    return int(text)


def _count_or_any(text: str) -> int | None:
    """A whole number >= 1, or ``any`` (None: not checked), from the command line."""
    return None if text.strip().lower() == "any" else _count(text)


def run_info(args) -> int:
    print_json(read_dataset(args.path, format=args.format).summary())
    return 0


def run_convert(args) -> int:
    dataset = read_dataset(args.source, format=args.from_format)
    dataset.save(args.dest, format=args.to_format)
    print(f"wrote {len(dataset)} rows to {args.dest}")
    return 0


def run_download(args) -> int:
    manifest = download_armlab(
        args.out,
        url=args.url or ARMLAB_URL,
        sha256=args.sha256 if args.sha256 is not None else ARMLAB_SHA256,
        rows=args.rows,
        size=args.size,
        max_bytes=args.max_bytes,
        retries=args.retries,
        timeout=args.timeout,
    )
    if not manifest["verified"]:
        print(
            f"tendonlab dataset download: warning: not verified, no expected SHA-256 known; got {manifest['sha256']}",
            file=sys.stderr,
        )
    print_json(manifest)
    return 0
