"""Make the figures of the documentation: docs/figures/*.png and the page docs/figures.md.

    python scripts/docs_figures.py [--data ../shared/data/armlab/measured.csv] [--report DIR]

Runs ``tendonlab reproduce --quick`` (seed 0; with ``--data``, Experiment 2 and the data-twin
rows on that measured dataset) in a temporary folder, or reads the complete report folder
``--report DIR`` of an earlier run, and copies each experiment's main figures into
``docs/figures/`` with the captions the report gives them (which state the values of the rows
they show), each reduced to a 256-colour PNG (:func:`shrink`). The page ``docs/figures.md`` is
written from the same list, with the report's version, date, seed and data: the figures in the
documentation are this script's output, never edited by hand. Each PNG must stay under
``--max-kb`` (200 KB). ``--keep DIR`` keeps the report of the run (pass it as ``--report`` later).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import tempfile
from pathlib import Path

from tendonlab.experiments.reproduce import reproduce

ROOT = Path(__file__).resolve().parents[1]
#: The documentation's figures: (section, report file); captions come from the report.
FIGURES = (
    ("Model workspace", "fig4_3_model_workspace.png"),
    ("Experiment 1: repeatability and homing", "fig6_1_homing_structure1.png"),
    ("Experiment 1: repeatability and homing", "fig6_3_homing_structure3.png"),
    ("Experiment 1: repeatability and homing", "fig6_4_shapes_home.png"),
    ("Dataset collection", "fig6_5_collected_workspace.png"),
    ("Experiment 2: measured vs model workspace", "exp2_fig6_6_workspace_overlay.png"),
    ("Experiment 2: measured vs model workspace", "exp2_fig6_7_distance_histogram.png"),
    ("Experiment 2: measured vs model workspace", "exp2_error_on_workspace.png"),
    ("Experiment 3: reinforcement learning on the model", "fig6_8_dqn_circle.png"),
    ("Experiment 3: reinforcement learning on the model", "fig6_8_sac_circle.png"),
    ("Experiment 4: following with the supervised model", "sl_structure1_path.png"),
    ("Experiment 4: following with the supervised model", "sl_structure1_errors.png"),
    ("Experiment 4: following with the supervised model", "sl_structure2_path.png"),
    ("Experiment 4: following with the supervised model", "sl_twin_path.png"),
)


def captions(report: str) -> dict[str, str]:
    """Figure file -> its caption (with the thesis figure it mirrors) in a report.md."""
    found = {}
    for file, caption in re.findall(r"!\[[^\]]*\]\(([^)]+)\)\n\n\*(.+?)\*\n", report):
        found[file] = caption
    return found


def shrink(path: Path) -> Path:
    """Rewrite the PNG ``path`` with a 256-colour palette (fast octree, no dithering): a third of
    the size of matplotlib's RGBA for dense scatters, and no visible change at 110 dpi."""
    from PIL import Image

    with Image.open(path) as image:
        small = image.convert("RGB").quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    small.save(path, format="PNG", optimize=True)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, help="measured dataset for Experiment 2 and the data-twin figures")
    parser.add_argument("--report", type=Path, help="a complete report folder to take the figures from (no new run)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "figures", help="folder of the PNGs (default docs/figures)")
    parser.add_argument("--page", type=Path, default=ROOT / "docs" / "figures.md", help="the page (default docs/figures.md)")
    parser.add_argument("--keep", type=Path, help="run the report into this folder and keep it (default: a temporary one)")
    parser.add_argument("--max-kb", type=float, default=200.0, help="largest PNG allowed, KB (default 200)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        report_dir = args.report
        if report_dir is None:
            report_dir = args.keep or Path(tmp) / "report"
            reproduce(report_dir, quick=True, seed=0, data=args.data, progress=False)
        if not (report_dir / "complete").is_file():
            parser.error(f"{report_dir} is not a complete report folder (no 'complete' marker)")
        config = json.loads((report_dir / "config.json").read_text())
        found = captions((report_dir / "report.md").read_text())
        args.out.mkdir(parents=True, exist_ok=True)
        for old in args.out.glob("*.png"):
            old.unlink()  # the folder holds this script's output only
        sections: dict[str, list[str]] = {}
        too_big = []
        for section, file in FIGURES:
            if file not in found or not (report_dir / file).is_file():
                continue  # e.g. the data-twin figures of a run without --data
            target = args.out / Path(file).name
            shutil.copyfile(report_dir / file, target)
            shrink(target)
            if target.stat().st_size > args.max_kb * 1024:
                too_big.append(f"{target.name}: {target.stat().st_size / 1024:.0f} KB")
            rel = target.relative_to(args.page.parent).as_posix()
            sections.setdefault(section, []).append(f"![{found[file]}]({rel})\n\n*{found[file]}*\n")
    data = config.get("data")
    lines = [
        "# Figures",
        "",
        "Each experiment's main figures, as `tendonlab reproduce` draws them. This page and the PNGs in "
        "`docs/figures/` are generated by `python scripts/docs_figures.py"
        + (" --data PATH`, PATH the measured dataset" if data else "`")
        + ": rerun it to update them, rather than editing them by hand.",
        "",
        f"Run: tendonlab {config['tendonlab']}, {config['started'][:10]}, "
        f"`reproduce --quick` (shortened training), seed {config['seed']}; data: "
        f"{'the measured dataset `' + Path(data).name + '`' if data else 'simulated structure 1'} for Experiment 2"
        + (" and the data twin" if data else "")
        + ". The captions are the report's: a figure states the value of the table row it shows. The "
        "numbers of full-length runs are on the results pages ([overview](results.md)).",
        "",
    ]
    for section, items in sections.items():
        lines += [f"## {section}", "", *items]
    args.page.write_text("\n".join(lines))
    print(f"{sum(len(v) for v in sections.values())} figures in {args.out}, page {args.page}")
    if too_big:
        print("larger than --max-kb: " + "; ".join(too_big), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
