"""Every command of the command table follows one convention (tendonlab.cli._common says it).

The checker walks every parser, nested ones included (``train rl``, ``bench serve``,
``dataset info``, ``workspace compare``), and reports each broken rule; a deliberately broken
parser shows it reports every kind of violation. Behaviour is checked too: every command that
writes refuses an existing output without ``--overwrite`` (naming it) and leaves it as it was,
and the cheap commands print a summary by default and one JSON object with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from tendonlab.cli import build_parser, main
from tendonlab.cli._common import HelpFormatter, add_json_option, add_output_option, add_progress_option, command_parser
from tendonlab.data import Dataset
from tendonlab.data.tables import write_table
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid

#: Commands that need no --no-progress, and why: none of them has steps worth counting.
NO_PROGRESS = {
    "bench serve": "a server: it runs until stopped and prints where it serves",
    "bench identify": "one question to the PLC",
    "bench home": "one move",
    "calibrate": "one least-squares fit, no steps to count",
    "dataset info": "reads one file",
    "dataset convert": "reads and writes one file",
    "dataset check": "reads one file and compares home tips in one pass",
    "predict": "one batched prediction, no steps to count",
    "trajectory circle": "one grid through the model",
    "trajectory line": "arithmetic",
    "twin": "builds the twin's grid in one pass",
    "view": "a server: it runs until stopped and prints each command it sends",
    "workspace": "one grid through the model",
    "workspace compare": "one fit and one nearest-neighbour search",
}
#: Outputs that are not refused, and why.
OUTPUT_EXCEPTIONS = {"bench serve": "--ready-file holds the address of the bench now serving: every serve replaces it"}
#: Input flags that are not --data, for tables that are not datasets (their help says so).
BANNED_FLAGS = ("--dataset", "--input", "--in", "--file", "--from", "--source", "--filled", "--output", "--dest")
DOUBLE_DEFAULT = re.compile(r"\(default[^)]*\)[^()]*\(default", re.IGNORECASE)


def walk(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """``(path, parser)`` for ``parser`` and every parser below it."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from walk(sub, (*path, name))


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {s: a for a in parser._actions for s in a.option_strings}


def _examples(parser: argparse.ArgumentParser) -> list[list[str]]:
    lines = [line.strip() for line in (parser.epilog or "").splitlines()]
    return [shlex.split(line.split(" | ")[0])[1:] for line in lines if line.startswith("tendonlab ")]


def check(root: argparse.ArgumentParser, *, no_progress: dict = NO_PROGRESS, output_exceptions: dict = OUTPUT_EXCEPTIONS) -> list[str]:
    """Every broken rule of every parser under ``root``, as ``"COMMAND: what"`` lines."""
    found = []
    for path, parser in walk(root):
        if not path:
            continue
        name = " ".join(path)
        bad = found.append
        if parser.formatter_class is not HelpFormatter:
            bad(f"{name}: not the shared HelpFormatter")
        if not (parser.description or "").strip():
            bad(f"{name}: no description")
        examples = _examples(parser)
        if not examples:
            bad(f"{name}: no example (`tendonlab {name} ...`) in the epilog")
        for argv in examples:
            words = [w for w in argv if not w.startswith("-")]
            if words[: len(path)] != list(path) and not any(p != path and words[: len(p)] == list(p) for p, _ in walk(root) if p):
                bad(f"{name}: example `tendonlab {shlex.join(argv)}` is not a tendonlab command")
            # With --config the required options come from the file: only the flags are checked.
            relaxed = [a for a in parser._actions if a.required and "--config" in argv]
            for a in relaxed:
                a.required = False
            try:
                root.parse_args(argv)
            except SystemExit:
                bad(f"{name}: example `tendonlab {shlex.join(argv)}` does not parse")
            finally:
                for a in relaxed:
                    a.required = True
        formatter = parser._get_formatter()
        options = _options(parser)
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction, argparse._VersionAction)):
                continue
            label = action.option_strings[0] if action.option_strings else action.dest
            if not (action.help or "").strip():
                bad(f"{name}: {label} has no help")
                continue
            text = formatter._expand_help(action)
            if DOUBLE_DEFAULT.search(text):
                bad(f"{name}: {label} says its default twice: {text!r}")
            if action.metavar == "SPEC" and "quote" not in text:
                bad(f"{name}: {label} SPEC help does not state the shell quoting rule")
            if label == "--seed" and "train" in text and path[0] not in ("train", "reproduce"):
                bad(f"{name}: --seed help talks about training on a command that does not train")
            if not action.option_strings and action.choices is None:
                bad(f"{name}: positional {action.dest!r}: inputs are flags (--data FILE for a dataset)")
        for flag in BANNED_FLAGS:
            if flag in options:
                bad(f"{name}: flag {flag}: use --data FILE for input data and --out for outputs")
        if parser.get_default("func") is None:
            continue  # a group: its commands are checked one by one
        if "--json" not in options:
            bad(f"{name}: no --json (summary by default, the full result with --json)")
        if "--out" in options and "--overwrite" not in options and name not in output_exceptions:
            bad(f"{name}: writes --out but has no --overwrite")
        if "--no-progress" not in options and name not in no_progress:
            bad(f"{name}: no --no-progress and no reason it needs none")
    return found


def test_the_command_table_follows_the_convention():
    root = build_parser()
    names = {" ".join(p) for p, _ in walk(root) if p}
    assert {"train rl", "train supervised", "bench serve", "dataset info", "workspace compare", "trajectory line"} <= names
    assert set(NO_PROGRESS) <= names and set(OUTPUT_EXCEPTIONS) <= names
    assert check(root) == []


def _broken_root() -> argparse.ArgumentParser:
    root = argparse.ArgumentParser(prog="tendonlab")
    sub = root.add_subparsers(dest="command")
    good = command_parser(sub, "good", help="a command that follows the convention", description="It does.",
                          examples=["tendonlab good --out x.csv"])
    add_output_option(good, help="file to write")
    add_json_option(good)
    add_progress_option(good)
    good.set_defaults(func=print)
    bad = sub.add_parser("broken", formatter_class=argparse.ArgumentDefaultsHelpFormatter, epilog="examples:\n  tendonlab broken --nope")
    bad.add_argument("path", metavar="FILE", help="dataset to read")
    bad.add_argument("--out", help="file to write")
    bad.add_argument("--robot", metavar="SPEC", help="robot to drive")
    bad.add_argument("--seed", type=int, default=0, help="seed of the training (default 0)")
    bad.add_argument("--from", dest="source", default="model")
    bad.set_defaults(func=print)
    return root


def test_the_checker_reports_every_violation_of_a_broken_parser():
    found = check(_broken_root())
    expected = [
        "broken: not the shared HelpFormatter",
        "broken: no description",
        "broken: example `tendonlab broken --nope` does not parse",
        "broken: positional 'path': inputs are flags (--data FILE for a dataset)",
        "broken: --robot SPEC help does not state the shell quoting rule",
        "broken: --seed says its default twice: 'seed of the training (default 0) (default: 0)'",
        "broken: --seed help talks about training on a command that does not train",
        "broken: --from has no help",
        "broken: flag --from: use --data FILE for input data and --out for outputs",
        "broken: no --json (summary by default, the full result with --json)",
        "broken: writes --out but has no --overwrite",
        "broken: no --no-progress and no reason it needs none",
    ]
    assert sorted(found) == sorted(expected), "\n".join(found)
    assert not [f for f in found if f.startswith("good")]  # a command that follows it passes


# ---------------------------------------------------------------------------- behaviour
@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Small inputs every writing command accepts: a grid dataset, actions, targets."""
    folder = tmp_path_factory.mktemp("inputs")
    actions = action_grid(3, 2.5, 10.0)
    Dataset(actions, ConstantCurvature().forward(actions)).save(folder / "d.csv")
    write_table(folder / "a.csv", [[0.0, 1.0, 2.0], [0.0, 0.0, 3.0]], ["d1", "d2", "d3"])
    write_table(folder / "t.csv", ConstantCurvature().forward(np.array([[0.0, 1.0, 2.0]])), ["x", "y", "z"])
    return folder


#: Every command that writes, with arguments that make it write to OUT (a file or a folder).
WRITERS = {
    "calibrate": (["--data", "{d}/d.csv", "--out", "{out}"], "file"),
    "collect": (["--robot", "cc", "--step", "5", "--out", "{out}.csv"], "file"),
    "dataset convert": (["--data", "{d}/d.csv", "--out", "{out}.parquet"], "file"),
    "dataset download": (["armlab", "--out", "{out}", "--url", "http://127.0.0.1:9/none"], "download"),
    "follow": (["--controller", "cc", "--robot", "cc", "--trajectory", "{d}/t.csv", "--out", "{out}"], "folder"),
    "forward": (["--robot", "cc", "--actions", "{d}/a.csv", "--out", "{out}"], "file"),
    "predict": (["--controller", "cc", "--targets", "{d}/t.csv", "--out", "{out}"], "file"),
    "repeatability": (["--robot", "sim:structure1", "--moves", "2", "--out", "{out}"], "folder"),
    "reproduce": (["--quick", "--only", "model_workspace", "--out", "{out}"], "folder"),
    "train rl": (["--timesteps", "10", "--out", "{out}"], "folder"),
    "train supervised": (["--data", "{d}/d.csv", "--preset", "fast", "--out", "{out}"], "file"),
    "trajectory circle": (["--points", "5", "--out", "{out}"], "file"),
    "trajectory line": (["--start", "0", "0", "100", "--end", "1", "0", "100", "--out", "{out}"], "file"),
    "twin": (["--data", "{d}/d.csv", "--out", "{out}"], "file"),
    "workspace": (["--step", "5", "--out", "{out}"], "folder"),
    "workspace compare": (["--data", "{d}/d.csv", "--out", "{out}"], "folder"),
}


def test_every_command_with_an_output_is_in_the_table_of_writers():
    writers = {" ".join(p) for p, parser in walk(build_parser()) if p and "--out" in _options(parser)
               and parser.get_default("func") is not None}
    assert writers - set(OUTPUT_EXCEPTIONS) == set(WRITERS)


@pytest.mark.parametrize("name", sorted(WRITERS))
def test_a_command_refuses_an_existing_output_without_overwrite(name, inputs, tmp_path, capsys):
    argv, kind = WRITERS[name]
    out = tmp_path / "out"
    argv = [a.format(d=inputs, out=out) for a in argv]
    target = Path(next(a for a in argv if a.startswith(str(out))))
    if kind == "file":
        target.write_text("an earlier result\n")
        keep = target
    else:
        target.mkdir()
        keep = target / ("armlab.parquet" if kind == "download" else "report.md")
        keep.write_text("an earlier result\n")
    assert main([*name.split(), *argv]) == 2
    err = capsys.readouterr().err
    assert str(target) in err and "--overwrite" in err, err
    assert keep.read_text() == "an earlier result\n"
    assert [p.name for p in tmp_path.iterdir()] == [target.name]  # nothing written beside it (no run folder)
    assert [p.name for p in target.iterdir()] == [keep.name] if target.is_dir() else True


#: Cheap commands: their default output is a summary, their --json output one JSON object.
CHEAP = {
    "forward": ["--robot", "cc", "--actions", "{d}/a.csv", "--out", "{out}"],
    "predict": ["--controller", "cc", "--targets", "{d}/t.csv", "--out", "{out}"],
    "trajectory line": ["--start", "0", "0", "100", "--end", "1", "0", "100", "--points", "3", "--out", "{out}"],
    "dataset info": ["--data", "{d}/d.csv"],
    "workspace": ["--step", "5", "--out", "{out}"],
    "twin": ["--data", "{d}/d.csv"],
}


@pytest.mark.parametrize("name", sorted(CHEAP))
def test_a_summary_by_default_and_json_with_json(name, inputs, tmp_path, capsys):
    results = {}
    for style in ("summary", "json"):
        argv = [a.format(d=inputs, out=tmp_path / style) for a in CHEAP[name]]
        assert main([*name.split(), *argv, *(["--json"] if style == "json" else [])]) == 0
        results[style] = capsys.readouterr().out
    with pytest.raises(json.JSONDecodeError):
        json.loads(results["summary"])
    assert 0 < len(results["summary"].splitlines()) <= 8
    assert isinstance(json.loads(results["json"]), dict)


def test_every_numeric_option_goes_through_the_one_check_and_refuses_nan_inf_and_its_range(capsys):
    """The probe: ``--max-distance nan`` switched the far-target check off, ``--duration nan`` and
    ``--radius-scale -5`` were accepted, ``calibrate --rows -5`` ran. Every option that takes a
    number now parses it with :class:`tendonlab.cli.numbers.Number`."""
    from tendonlab.cli.numbers import Number

    numeric = []
    for path, parser in walk(build_parser()):
        for action in parser._actions:
            if action.type in (int, float):
                pytest.fail(f"tendonlab {' '.join(path)} {action.option_strings[0]}: a bare {action.type.__name__}, not Number")
            if isinstance(action.type, Number):
                numeric.append((path, action))
                for text in ("nan", "inf", "-inf", "1e999", "ten"):
                    with pytest.raises(argparse.ArgumentTypeError):
                        action.type(text)
                if action.type.low is not None and action.type.low > -1e300:
                    with pytest.raises(argparse.ArgumentTypeError, match="out of range"):
                        action.type(str(action.type.low - 1))
    assert len(numeric) >= 50
    # Through the command line: a usage error naming the option and its range, nothing run.
    for argv, words in ((["trajectory", "circle", "--out", "c.csv", "--radius-scale", "-5"], "--radius-scale: -5 is out of range: must be a number > 0"),
                        (["calibrate", "--data", "d.csv", "--out", "c.json", "--rows", "-5"], "--rows: -5 is out of range: must be an integer >= 1"),
                        (["bench", "serve", "--duration", "nan"], "--duration: 'nan' is not a finite number (>= 0)"),
                        (["predict", "--controller", "cc", "--targets", "t.csv", "--max-distance", "nan"], "--max-distance: 'nan' is not a finite number")):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2 and words in capsys.readouterr().err, argv
