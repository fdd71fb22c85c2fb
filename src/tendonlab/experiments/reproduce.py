"""``tendonlab reproduce``: the thesis pipeline on the embedded default, as a report folder.

The steps are listed in :data:`STEPS` (key -> ``"module:attribute"`` of a :class:`Step`,
imported when the run starts) and run in that order. A step declares the steps whose results it
reads (``needs``); ``only=[...]`` runs those prerequisites first. A step gets a :class:`Context`
and returns a :class:`StepResult`: metrics, a table of our figures next to the thesis's, and PNG
figures with captions that name the thesis figure they mirror. The report folder holds
``report.md``, ``metrics.json``, ``config.json`` and the figures, each written atomically, and the
``complete`` marker (:mod:`tendonlab.atomic`), written last: a report folder without it was not
written to the end.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from tendonlab._version import __version__
from tendonlab.atomic import begin_run, mark_complete, write_text
from tendonlab.data import now_iso
from tendonlab.jsonutil import to_jsonable
from tendonlab.progress import NOTE
from tendonlab.spec import load_target

log = logging.getLogger(__name__)
#: The report's sections (markdown and figures per step), kept for a resumed run to merge into.
SECTIONS = "sections.json"

#: The steps of ``tendonlab reproduce`` in run order: key -> the module attribute holding its Step.
#: A step comes after every step it ``needs``.
STEPS: tuple[tuple[str, str], ...] = (
    ("repeatability", "tendonlab.experiments.repeatability:REPRODUCE"),
    ("model_workspace", "tendonlab.experiments.workspace:REPRODUCE"),
    ("dataset_collection", "tendonlab.experiments.collection:REPRODUCE"),
    ("workspace_compare", "tendonlab.experiments.workspace_compare:REPRODUCE"),
    ("rl_following", "tendonlab.experiments.rl:REPRODUCE"),
    ("sl_following", "tendonlab.experiments.following:REPRODUCE"),
)


@dataclass
class Context:
    """What a step may use: the report folder, the run size, the seed, optional real data.

    Examples
    --------
    >>> ctx = Context(out=Path("report"), quick=True, seed=3)
    >>> ctx.path("metrics.json").as_posix()
    'report/metrics.json'
    >>> ctx.artifact("dataset_collection", "dataset")
    Traceback (most recent call last):
    ...
    RuntimeError: reproduce step 'dataset_collection' has not run; run it first (declare it in needs)
    """

    out: Path
    quick: bool = False
    seed: int = 0
    data: Path | None = None
    data_format: str | None = None
    progress: bool = True
    #: Results of the steps run so far, by key; a step reads them with :meth:`artifact`.
    results: dict = field(default_factory=dict)
    #: The step now running (set by :func:`reproduce`).
    step: Step | None = None

    def path(self, name: str) -> Path:
        """The path of file ``name`` in the report folder."""
        return self.out / name

    def artifact(self, key: str, name: str):
        """The in-memory output ``name`` of step ``key``, which the running step must ``need``."""
        if self.step is not None and key not in self.step.needs:
            raise RuntimeError(f"reproduce step {self.step.key!r} reads {key!r}, which is not in its needs {list(self.step.needs)}")
        if key not in self.results:
            raise RuntimeError(f"reproduce step {key!r} has not run; run it first (declare it in needs)")
        artifacts = self.results[key].artifacts
        if name not in artifacts:
            raise RuntimeError(f"reproduce step {key!r} has no artifact {name!r}; it has {sorted(artifacts)}")
        return artifacts[name]


@dataclass
class Figure:
    """A PNG of the report: its file, its caption and the thesis figure it mirrors.

    Examples
    --------
    >>> Figure("fig4_3_model_workspace.png", "Workspace of the constant-curvature model", "Fig. 4.3")
    Figure(file='fig4_3_model_workspace.png', caption='Workspace of the constant-curvature model', thesis='Fig. 4.3')
    """

    file: str  # relative to the report folder
    caption: str
    thesis: str = ""  # the thesis figure it mirrors, e.g. "Fig. 4.3"


#: The comparisons a row's ``target`` may use, and how the report prints them.
TARGET_OPS: dict[str, tuple[Callable[[float, float], bool], str]] = {
    "<": (lambda v, t: v < t, "<"),
    "<=": (lambda v, t: v <= t, "\u2264"),
    ">": (lambda v, t: v > t, ">"),
    ">=": (lambda v, t: v >= t, "\u2265"),
}


def format_value(value, unit: str = "", *, given: bool = False) -> str:
    """One number formatter for the report's rows: ``value`` printed by its ``unit``.

    ``"%"``: at most one decimal (``100 %``, ``99.5 %``); ``"s"``: one decimal; ``"mm"`` and
    other units: three decimals (``0.505 mm``); integers with thousands separators; values of
    1000 or more without decimals. ``given``: a number quoted from elsewhere (the thesis's
    column), printed with the digits it has (``2.93 mm``). Text is printed as it is, with the
    unit when it starts with a number (``1.0 x 1.0 x 0.5 mm``). The unit follows the number.

    Examples
    --------
    >>> format_value(100.0, "%"), format_value(0.50512, "mm"), format_value(9261)
    ('100 %', '0.505 mm', '9,261')
    >>> format_value(2.93, "mm", given=True), format_value("1.0 x 1.0 x 0.5", "mm")
    ('2.93 mm', '1.0 x 1.0 x 0.5 mm')
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        text = str(value)
        numeric = text[:1].isdigit() or text[:2].lstrip("-+")[:1].isdigit()
        return f"{text} {unit}" if unit and numeric else text
    if given:
        text = f"{value:,g}"
    elif isinstance(value, (int, np.integer)):
        text = f"{int(value):,}"
    elif not np.isfinite(value):
        text = str(float(value))
    elif unit == "%":
        text = f"{value:.1f}".removesuffix(".0")
    elif abs(value) >= 1000:
        text = f"{value:,.0f}"
    elif unit == "s":
        text = f"{value:.1f}"
    else:
        text = f"{value:.3f}"
    return f"{text} {unit}" if unit and text else text


@dataclass
class Row:
    """One line of a step's table: what, our value, the thesis's value, its unit, a note, and
    optionally a ``target`` the value must meet: ``(op, threshold)`` with ``op`` one of
    ``<``, ``<=``, ``>``, ``>=`` and ``threshold`` in ``unit``.

    Examples
    --------
    >>> row = Row("random targets within 0.5 mm", 100.0, unit="%", target=(">=", 99))
    >>> format_value(row.ours, row.unit), row.target_text(), row.passed
    ('100 %', 'target \u2265 99 %: pass', True)
    >>> Row("mean error", "small", unit="mm", target=("<", 0.5))
    Traceback (most recent call last):
    ...
    ValueError: row 'mean error': a target needs a number to judge, got 'small'
    """

    name: str
    ours: float | str
    thesis: float | str = ""
    unit: str = ""
    note: str = ""
    target: tuple[str, float] | None = None

    def __post_init__(self) -> None:
        if self.target is None:
            return
        op, threshold = self.target
        if op not in TARGET_OPS:
            raise ValueError(f"row {self.name!r}: target comparison {op!r} is not one of {list(TARGET_OPS)}")
        if not isinstance(self.ours, (int, float, np.integer, np.floating)) or isinstance(self.ours, bool):
            raise ValueError(f"row {self.name!r}: a target needs a number to judge, got {self.ours!r}")
        self.target = (op, float(threshold))

    @property
    def passed(self) -> bool | None:
        """Whether ``ours`` meets the target (None: no target; a NaN value fails)."""
        if self.target is None:
            return None
        op, threshold = self.target
        return bool(np.isfinite(self.ours) and TARGET_OPS[op][0](float(self.ours), threshold))

    def target_text(self) -> str:
        """The target and its verdict, e.g. ``"target \u2264 0.1 mm: pass"`` (empty without one)."""
        if self.target is None:
            return ""
        op, threshold = self.target
        bound = f"{threshold:g} {self.unit}".strip()
        return f"target {TARGET_OPS[op][1]} {bound}: {'pass' if self.passed else 'FAIL'}"

    def target_record(self) -> dict:
        """The target as JSON (for ``metrics.json``): row name, value, comparison, threshold, unit, pass."""
        op, threshold = self.target
        return {"row": self.name, "value": float(self.ours), "op": op, "threshold": threshold, "unit": self.unit, "pass": self.passed}


def target_counts(metrics: dict) -> dict:
    """Passes and fails over every step's ``metrics[step]["targets"]``: ``{"pass": n, "fail": m,
    "failed": [row names]}`` (the report header's counts, from ``metrics.json``).

    Examples
    --------
    >>> metrics = {"rl_following": {"targets": [Row("within 0.5 mm", 99.5, unit="%", target=(">=", 99)).target_record(),
    ...                                         Row("mean error", 0.7, unit="mm", target=("<", 0.5)).target_record()]},
    ...            "model_workspace": {"points": 9261}}
    >>> target_counts(metrics)
    {'pass': 1, 'fail': 1, 'failed': ['mean error']}
    """
    records = [t for m in metrics.values() if isinstance(m, dict) for t in m.get("targets", [])]
    failed = [t["row"] for t in records if not t["pass"]]
    return {"pass": len(records) - len(failed), "fail": len(failed), "failed": failed}


@dataclass
class StepResult:
    """What a step returns: metrics (JSON-ready), table rows, figures, a paragraph of text, and
    in-memory ``artifacts`` for the steps that need this one.

    Examples
    --------
    >>> result = StepResult({"points": 9261}, [Row("grid points", 9261, 9261)], artifacts={"tips": np.zeros((9261, 3))})
    >>> result.metrics, result.rows[0].name, result.artifacts["tips"].shape
    ({'points': 9261}, 'grid points', (9261, 3))
    """

    metrics: dict
    rows: list[Row] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    text: str = ""
    artifacts: dict = field(default_factory=dict)  # in-memory outputs for later steps


@dataclass
class Step:
    """One step of the report: ``key``, ``title``, ``run(ctx) -> StepResult``, and the keys of
    the steps whose results it reads (``needs``: they run first).

    Examples
    --------
    A step of one's own, run on a context as :func:`reproduce` runs it:

    >>> def answer(ctx):
    ...     return StepResult({"seed": ctx.seed}, [Row("the answer", 42, 42)])
    >>> step = Step("answer", "The answer (section 4.2)", answer)
    >>> step.run(Context(out=Path("."), seed=7)).metrics
    {'seed': 7}
    """

    key: str
    title: str
    run: Callable[[Context], StepResult]
    needs: tuple[str, ...] = ()


def step_keys() -> list[str]:
    """The keys of :data:`STEPS` in run order (no step module is imported).

    Examples
    --------
    >>> step_keys()
    ['repeatability', 'model_workspace', 'dataset_collection', 'workspace_compare', 'rl_following', 'sl_following']
    """
    return [key for key, _ in STEPS]


def load_steps() -> list[Step]:
    """The :class:`Step` objects of :data:`STEPS`, in run order (imports the experiment modules).

    Examples
    --------
    >>> print([(step.key, step.needs) for step in load_steps()[2:4]])
    [('dataset_collection', ()), ('workspace_compare', ('dataset_collection',))]
    """
    steps = []
    for key, target in STEPS:
        step = load_target(target)
        if step.key != key:
            raise RuntimeError(f"reproduce: {target} holds step {step.key!r}, listed as {key!r}")
        steps.append(step)
    return steps


def plan(steps: list[Step], only: list[str] | None = None) -> list[tuple[Step, bool]]:
    """The steps to run, in order, each with whether it was asked for (False: a prerequisite).

    ``steps`` in run order; ``only``: keys to run (None: all); every step a chosen step needs,
    directly or not, runs too, before it. Raises ValueError for an unknown key and for a step
    that needs an unknown or later step.

    Examples
    --------
    >>> print([(step.key, asked) for step, asked in plan(load_steps(), ["workspace_compare"])])
    [('dataset_collection', False), ('workspace_compare', True)]
    >>> plan(load_steps(), ["homing"])
    Traceback (most recent call last):
    ...
    ValueError: unknown step(s) ['homing']; known: ['repeatability', 'model_workspace', 'dataset_collection', 'workspace_compare', 'rl_following', 'sl_following']
    """
    by_key = {s.key: s for s in steps}
    position = {s.key: i for i, s in enumerate(steps)}
    for s in steps:
        for need in s.needs:
            if need not in by_key or position[need] >= position[s.key]:
                raise ValueError(f"reproduce step {s.key!r} needs {need!r}, which is not a step listed before it")
    if only is None:
        return [(s, True) for s in steps]
    unknown = set(only) - set(by_key)
    if unknown:
        raise ValueError(f"unknown step(s) {sorted(unknown)}; known: {list(by_key)}")
    chosen = set()
    todo = list(only)
    while todo:
        key = todo.pop()
        if key not in chosen:
            chosen.add(key)
            todo.extend(by_key[key].needs)
    return [(s, s.key in only) for s in steps if s.key in chosen]


def reproduce(
    out,
    *,
    quick: bool = False,
    seed: int = 0,
    data=None,
    data_format: str | None = None,
    only: list[str] | None = None,
    progress: bool = True,
    resume: bool = False,
) -> dict:
    """Run every step (or those in ``only`` and their prerequisites) and write the report;
    returns the metrics of the steps run. Every file is written atomically; the folder's
    ``complete`` marker is removed first and written last (it lists the report, the metrics, the
    config, ``sections.json`` and the figures). ``resume``: merge into the report already in
    ``out`` (made with the same ``quick``, ``seed`` and ``data``, else refused): the steps run now
    replace their sections, every other section and its metrics stay.

    Examples
    --------
    The quick report of one step (the model's workspace, Fig. 4.3) in the folder ``report``:

    >>> metrics = reproduce("report", quick=True, only=["model_workspace"], progress=False)
    >>> workspace = metrics["model_workspace"]
    >>> workspace["points"], workspace["span_mm"]
    (9261, [108.536, 120.45, 34.675])
    >>> sorted(p.name for p in Path("report").iterdir())
    ['complete', 'config.json', 'fig4_3_model_workspace.png', 'metrics.json', 'report.md', 'sections.json']
    """
    out = Path(out)
    scheduled = plan(load_steps(), only or None)
    kept_metrics, kept_sections = _earlier(out, quick=quick, seed=seed, data=data) if resume else ({}, {})
    begin_run(out)
    ctx = Context(out=out, quick=quick, seed=seed, data=Path(data) if data else None, data_format=data_format, progress=progress)
    steps = [s for s, _ in scheduled]
    prerequisites = {s.key: [t.key for t, _ in scheduled if s.key in t.needs] for s, asked in scheduled if not asked}
    config = {
        "tendonlab": __version__,
        "started": now_iso(),
        "quick": quick,
        "seed": seed,
        "data": str(data) if data else None,
        "steps": [s.key for s in steps],
        **({"prerequisites": list(prerequisites)} if prerequisites else {}),
        "machine": {"python": platform.python_version(), "platform": platform.platform(), "cpus": _cpus()},
    }
    write_text(out / "config.json", json.dumps(config, indent=2) + "\n")
    metrics: dict = {}
    sections: dict[str, dict] = {}
    for step in steps:
        why = f" (needed by {', '.join(prerequisites[step.key])})" if step.key in prerequisites else ""
        log.log(NOTE if progress else logging.INFO, "reproduce: %s%s ...", step.title, why)
        ctx.step = step
        started = time.perf_counter()
        result = step.run(ctx)
        seconds = time.perf_counter() - started
        ctx.step = None
        result.metrics["wall_time_s"] = round(seconds, 2)
        targets = [r.target_record() for r in result.rows if r.target is not None]
        if targets:
            result.metrics["targets"] = targets
        ctx.results[step.key] = result
        metrics[step.key] = result.metrics
        sections[step.key] = {"markdown": _section(step, result, seconds, needed_by=prerequisites.get(step.key)),
                              "figures": [f.file for f in result.figures]}
        log.log(NOTE if progress else logging.INFO, "reproduce: %s: done in %.1f s", step.title, seconds)
    merged = {**kept_sections, **sections}
    order = [key for key in step_keys() if key in merged] + [key for key in merged if key not in step_keys()]
    if kept_sections:
        config["steps"] = order
        config["kept_from_earlier_run"] = [key for key in order if key not in sections]
        write_text(out / "config.json", json.dumps(config, indent=2) + "\n")
    all_metrics = {**kept_metrics, **metrics}
    ordered_metrics = {k: all_metrics[k] for k in order if k in all_metrics}
    write_text(out / "metrics.json", json.dumps(ordered_metrics, indent=2, default=to_jsonable) + "\n")
    write_text(out / SECTIONS, json.dumps({k: merged[k] for k in order}, indent=1) + "\n")
    write_text(out / "report.md", _report(config, [merged[k]["markdown"] for k in order], target_counts(ordered_metrics)))
    figures = [f for k in order for f in merged[k]["figures"] if (out / f).is_file()]
    mark_complete(out, ["config.json", "metrics.json", SECTIONS, "report.md", *dict.fromkeys(figures)])
    return metrics


def _earlier(out: Path, *, quick: bool, seed: int, data) -> tuple[dict, dict]:
    """``(metrics, sections)`` of the report in ``out`` that a resumed run merges into (empty
    where there is none); refused when it was made with other settings."""
    try:
        config = json.loads((out / "config.json").read_text(encoding="utf-8"))
        metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
        sections = json.loads((out / SECTIONS).read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}, {}
    except ValueError as exc:
        raise ValueError(f"{out}: the report there cannot be read to resume it ({exc}); pass --overwrite to replace it") from None
    for key, value in (("quick", quick), ("seed", seed), ("data", str(data) if data else None)):
        if config.get(key) != value:
            raise ValueError(f"{out}: the report there was made with {key} = {config.get(key)!r}, this run has {value!r}: "
                             "resume with the same settings, or pass --overwrite to replace the report")
    return metrics, sections


def _cpus() -> int:
    return os.cpu_count() or 0


def _section(step: Step, result: StepResult, seconds: float, needed_by: list[str] | None = None) -> str:
    lines = [f"## {step.title}", ""]
    if needed_by:
        lines += [f"Run as a prerequisite of {', '.join(needed_by)} (not asked for with `--only`).", ""]
    if result.text:
        lines += [result.text.strip(), ""]
    if result.rows:
        lines += ["| quantity | tendonlab | thesis | target | note |", "|---|---|---|---|---|"]
        for r in result.rows:
            target = r.target_text().replace(": FAIL", ": **FAIL**")
            lines.append(f"| {r.name} | {format_value(r.ours, r.unit)} | {format_value(r.thesis, r.unit, given=True)} | {target} | {r.note} |")
        lines.append("")
    for fig in result.figures:
        thesis = f" (cf. thesis {fig.thesis})" if fig.thesis else ""
        lines += [f"![{fig.caption}]({fig.file})", "", f"*{fig.caption}{thesis}*", ""]
    lines += [f"Wall time: {seconds:.1f} s.", ""]
    return "\n".join(lines)


def _report(config: dict, sections: list[str], counts: dict) -> str:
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
        _targets_line(counts),
        "",
        SEEDING,
        "",
    ]
    return "\n".join(head + sections)


#: How the report seeds its runs (printed in the report's header).
SEEDING = (
    "Seeding: one seed S (`--seed`, default 0) drives every step. A simulated robot is "
    "`make_robot(SPEC, seed=S)`, the same robot `tendonlab <command> --robot SPEC --seed S` makes, "
    "and a row marked \"seed S\" is that run: Experiment 1's seed-S row for structure 1 is "
    "`tendonlab repeatability --robot sim:structure1 --seed S`. A row that is a mean over seeds "
    "(the full run's Experiment 1: seeds S..S+4) says so, and its figure pools the same seeds. "
    "Training draws from S too (the RL evaluation targets come from a fixed generator that no training "
    "uses). A figure shows the run of its row and states the value the row shows."
)


def _targets_line(counts: dict) -> str:
    total = counts["pass"] + counts["fail"]
    if not total:
        return "No row of this report has a target."
    line = f"Targets: {counts['pass']} of {total} met"
    if counts["fail"]:
        line += f"; missed ({counts['fail']}): " + "; ".join(counts["failed"])
    return line + ". Each row with a target shows its verdict in the target column."
