"""``tendonlab reproduce``: the thesis pipeline on the embedded default, as a report folder.

Each experiment module in :mod:`tendonlab.experiments` that defines ``REPRODUCE`` (a
:class:`Step`, or a list of them) takes part; steps run in ``order``. A step gets a
:class:`Context` and returns a :class:`StepResult`: metrics, a table of our figures next to the
thesis's, and PNG figures with captions that name the thesis figure they mirror. The report
folder holds ``report.md``, ``metrics.json``, ``config.json`` and the figures.
"""

from __future__ import annotations

import importlib
import json
import pkgutil
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from tendonlab._version import __version__
from tendonlab.data import now_iso
from tendonlab.jsonutil import to_jsonable


@dataclass
class Context:
    """What a step may use: the report folder, the run size, the seed, optional real data."""

    out: Path
    quick: bool = False
    seed: int = 0
    data: Path | None = None
    data_format: str | None = None
    progress: bool = True
    #: Results of the steps run so far, by key: later steps may reuse earlier outputs.
    results: dict = field(default_factory=dict)

    def path(self, name: str) -> Path:
        return self.out / name


@dataclass
class Figure:
    file: str  # relative to the report folder
    caption: str
    thesis: str = ""  # the thesis figure it mirrors, e.g. "Fig. 4.3"


@dataclass
class Row:
    """One line of a step's table: what, our value, the thesis's value (text), a note."""

    name: str
    ours: float | str
    thesis: float | str = ""
    unit: str = ""
    note: str = ""


@dataclass
class StepResult:
    metrics: dict
    rows: list[Row] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    text: str = ""
    artifacts: dict = field(default_factory=dict)  # in-memory outputs for later steps


@dataclass
class Step:
    key: str
    title: str
    order: int
    run: Callable[[Context], StepResult]


def discover_steps() -> list[Step]:
    import tendonlab.experiments as pkg

    steps: list[Step] = []
    for info in pkgutil.iter_modules(pkg.__path__):
        if info.name.startswith("_") or info.name == "reproduce":
            continue
        module = importlib.import_module(f"{pkg.__name__}.{info.name}")
        found = getattr(module, "REPRODUCE", None)
        if found is None:
            continue
        steps.extend(found if isinstance(found, (list, tuple)) else [found])
    return sorted(steps, key=lambda s: (s.order, s.key))


def reproduce(
    out,
    *,
    quick: bool = False,
    seed: int = 0,
    data=None,
    data_format: str | None = None,
    only: list[str] | None = None,
    progress: bool = True,
) -> dict:
    """Run every step (or those in ``only``) and write the report; returns all metrics."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ctx = Context(out=out, quick=quick, seed=seed, data=Path(data) if data else None, data_format=data_format, progress=progress)
    steps = [s for s in discover_steps() if not only or s.key in only]
    if only:
        unknown = set(only) - {s.key for s in steps}
        if unknown:
            raise ValueError(f"unknown step(s) {sorted(unknown)}; known: {[s.key for s in discover_steps()]}")
    config = {
        "tendonlab": __version__,
        "started": now_iso(),
        "quick": quick,
        "seed": seed,
        "data": str(data) if data else None,
        "steps": [s.key for s in steps],
        "machine": {"python": platform.python_version(), "platform": platform.platform(), "cpus": _cpus()},
    }
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    metrics: dict = {}
    sections: list[str] = []
    for step in steps:
        print(f"[reproduce] {step.title} ...", flush=True)
        started = time.perf_counter()
        result = step.run(ctx)
        seconds = time.perf_counter() - started
        result.metrics["wall_time_s"] = round(seconds, 2)
        ctx.results[step.key] = result
        metrics[step.key] = result.metrics
        sections.append(_section(step, result, seconds))
        print(f"[reproduce] {step.title}: done in {seconds:.1f} s", flush=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=to_jsonable) + "\n")
    (out / "report.md").write_text(_report(config, sections))
    return metrics


def _cpus() -> int:
    import os

    return os.cpu_count() or 0


def _fmt(value) -> str:
    if isinstance(value, (float, np.floating)):
        return f"{value:.3f}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value)


def _section(step: Step, result: StepResult, seconds: float) -> str:
    lines = [f"## {step.title}", ""]
    if result.text:
        lines += [result.text.strip(), ""]
    if result.rows:
        lines += ["| quantity | tendonlab | thesis | unit | note |", "|---|---|---|---|---|"]
        for r in result.rows:
            lines.append(f"| {r.name} | {_fmt(r.ours)} | {_fmt(r.thesis)} | {r.unit} | {r.note} |")
        lines.append("")
    for fig in result.figures:
        thesis = f" (cf. thesis {fig.thesis})" if fig.thesis else ""
        lines += [f"![{fig.caption}]({fig.file})", "", f"*{fig.caption}{thesis}*", ""]
    lines += [f"Wall time: {seconds:.1f} s.", ""]
    return "\n".join(lines)


def _report(config: dict, sections: list[str]) -> str:
    head = [
        "# tendonlab reproduction of the thesis experiments",
        "",
        "Sincak (2024), *Redundant robots control by machine learning*, reproduced with tendonlab "
        f"{config['tendonlab']} on {config['started']} ({'quick' if config['quick'] else 'full'} run, seed "
        f"{config['seed']}; data: {config['data'] or 'simulated (embedded default)'}).",
        "",
        "Simulated structures are settings tuned to the thesis's figures, not measurements: where a "
        "row compares a simulated number with the thesis, agreement shows the simulation is set up as "
        "intended, not that the thesis is confirmed.",
        "",
    ]
    return "\n".join(head + sections)


def step_asdict(step: Step) -> dict:
    return {k: v for k, v in asdict(step).items() if k != "run"}
