"""``tendonlab dataset info|convert|check|download``."""

from __future__ import annotations

import argparse
import sys

from tendonlab.cli._common import (
    add_data_option,
    add_json_option,
    add_output_option,
    add_progress_option,
    command_parser,
    refuse_existing,
    report,
    subcommands,
)
from tendonlab.cli.numbers import COUNT, NONNEGATIVE_COUNT, POSITIVE
from tendonlab.data import Dataset, read_dataset
from tendonlab.data.checks import DEFAULT_JUMP_MM, DEFAULT_WINDOW, check_shifts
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
    p = command_parser(
        sub, "dataset",
        help="inspect, convert and download dataset files",
        description="Datasets are rows of cable displacements (d1..dn, mm) and tip positions (x,y,z, mm) with "
                    "metadata, as Parquet, tendonlab CSV or the ARM-Lab text format.",
        examples=["tendonlab dataset info --data measured.csv", "tendonlab dataset convert --data measured.csv --out measured.parquet"],
    )
    inner = subcommands(p, "dataset_command", "ACTION")

    info = command_parser(
        inner, "info",
        help="rows, ranges and metadata of a dataset file",
        description="Rows, cables, the ranges of displacements and tips, the rows' fingerprint and the metadata "
                    "the file holds (a file without a 'created' time shows none).",
        examples=["tendonlab dataset info --data measured.csv", "tendonlab dataset info --data d.parquet --json | head"],
    )
    add_data_option(info)
    add_json_option(info)
    info.set_defaults(func=run_info)

    conv = command_parser(
        inner, "convert",
        help="convert between Parquet, CSV and the ARM-Lab format",
        description="Read --data and write it to --out in the format of --to (default: from the extension: "
                    ".parquet, .csv, or .txt for ARM-Lab).",
        examples=["tendonlab dataset convert --data measured.csv --out measured.parquet",
                  "tendonlab dataset convert --data d.parquet --out d.txt --to armlab --drop-optional --overwrite"],
    )
    add_data_option(conv, help="dataset file to read")
    add_output_option(conv, metavar="FILE", help="dataset file to write (.parquet, .csv, or .txt for ARM-Lab)")
    conv.add_argument("--to", dest="to_format", choices=FORMATS, default=None, help="format of --out (default: from its extension)")
    conv.add_argument(
        "--drop-optional", action="store_true",
        help="leave out the optional columns (t, frame, home_*, markers): needed to write the ARM-Lab format, which cannot hold them",
    )
    add_json_option(conv)
    conv.set_defaults(func=run_convert)

    check = command_parser(
        inner, "check",
        help="find shifts of the robot or the tip marker during a collection",
        description=(
            "Look for a step in the data in collection order (the order of the rows): a jump of the tip measured at "
            "home (the home_x/y/z columns of tendonlab collections) or, without them, a step that all rows collected "
            "after it share along the lines of the grid (the ARM-Lab data). Prints each shift's first row (counting "
            "from 0), its action, the offset and the rows collected from it on; the data are not changed. Exits 1 "
            "when a shift is found, 0 otherwise."
        ),
        examples=["tendonlab dataset check --data ../shared/data/armlab/measured.csv",
                  "tendonlab dataset check --data runs/s1.parquet --jump-mm 1 --json"],
    )
    add_data_option(check)
    check.add_argument("--jump-mm", type=POSITIVE, default=DEFAULT_JUMP_MM, help=f"smallest offset reported, mm (default {DEFAULT_JUMP_MM:g})")
    check.add_argument("--window", type=COUNT, default=DEFAULT_WINDOW,
                       help=f"home tips compared on each side of a row (default {DEFAULT_WINDOW})")
    add_json_option(check)
    check.set_defaults(func=run_check)

    down = command_parser(
        inner, "download",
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
        examples=["tendonlab dataset download armlab --out data/armlab",
                  "tendonlab dataset download armlab --out data/armlab --sha256 " + "0" * 64 + " --json"],
    )
    down.add_argument("name", choices=["armlab"], help="which dataset")
    add_output_option(down, metavar="DIR", help="folder to write the raw file, armlab.parquet and download.json to")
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
    down.add_argument("--retries", type=NONNEGATIVE_COUNT, default=RETRIES, metavar="N", help="how often a transfer cut short is tried again")
    down.add_argument("--timeout", type=POSITIVE, default=60.0, help="network timeout of one read, s")
    down.add_argument("--deadline", type=POSITIVE, default=1800.0, help="the most the whole download may take, s")
    add_json_option(down)
    add_progress_option(down)
    down.set_defaults(func=run_download)


def _count(text: str) -> int:
    """A whole number >= 1 from the command line (argparse type)."""
    if not text.strip().isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 1")
    return int(text)


def _count_or_any(text: str) -> int | None:
    """A whole number >= 1, or ``any`` (None: not checked), from the command line."""
    return None if text.strip().lower() == "any" else _count(text)


def _info_summary(s: dict) -> str:
    meta = s["metadata"]
    lines = [f"{s['rows']} rows, {s['n_cables']} cables, {meta.get('frame', '?')} frame"]
    if s["rows"]:
        lines.append("displacements " + ", ".join(f"{lo:g}..{hi:g}" for lo, hi in zip(s["actions_min_mm"], s["actions_max_mm"])) + " mm")
        lines.append("tips " + ", ".join(f"{a} {lo:.2f}..{hi:.2f}" for a, lo, hi in zip("xyz", s["tips_min_mm"], s["tips_max_mm"])) + " mm")
    shown = {k: v for k, v in meta.items() if isinstance(v, (str, int, float)) and k not in ("frame", "units")}
    lines += [f"{k}: {v}" for k, v in shown.items()]
    lines.append(f"fingerprint {s['fingerprint'][:16]}... (--json: everything)")
    return "\n".join(lines)


def run_info(args) -> int:
    return report(read_dataset(args.data, format=args.format).summary(), args, _info_summary)


def run_convert(args) -> int:
    out = refuse_existing(args.out, args.overwrite)
    dataset = read_dataset(args.data, format=args.format)
    if args.drop_optional:
        dataset = Dataset(dataset.actions, dataset.tips, dataset.metadata)
    dataset.save(out, format=args.to_format, overwrite=args.overwrite)
    result = {"rows": len(dataset), "out": str(out), "format": args.to_format or "from the extension"}
    return report(result, args, f"wrote {len(dataset)} rows to {out}")


def _check_summary(r: dict) -> str:
    lines = [f"{r['rows']} rows checked by {r['method']} (jumps above {r['jump_mm']:g} mm)"]
    for shift in r["shifts"]:
        action = ", ".join(f"{v:g}" for v in shift["action"])
        offset = ", ".join(f"{v:+.2f}" for v in shift["offset_mm"])
        lines.append(f"shift at row {shift['row']} (counting from 0; action {action} mm): {shift['size_mm']:.2f} mm "
                     f"({offset}), {shift['rows_after']} rows from it on")
    if r["ok"]:
        lines.append("no shift found")
    return "\n".join(lines)


def run_check(args) -> int:
    result = check_shifts(read_dataset(args.data, format=args.format), jump_mm=args.jump_mm, window=args.window).to_dict()
    report(result, args, _check_summary)
    return 0 if result["ok"] else 1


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
        deadline=args.deadline,
        progress=not args.no_progress,
        overwrite=args.overwrite,
    )
    if not manifest["verified"]:
        print(
            f"tendonlab dataset download: warning: not verified, no expected SHA-256 known; got {manifest['sha256']}",
            file=sys.stderr,
        )
    return report(manifest, args, lambda m: f"downloaded {m['bytes']:,} bytes ({m['rows']} rows, SHA-256 {m['sha256'][:16]}..., "
                                             f"{'verified' if m['verified'] else 'not verified'}) to {m['files']['converted']}")
