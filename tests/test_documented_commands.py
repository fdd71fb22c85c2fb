"""Every documented command runs: each ``tendonlab`` line of a shell block in README.md and
docs/**/*.md, every ``--help`` example and every command a message suggests.

The commands run through the real CLI (``tendonlab.cli.main``) in a fresh folder per page or per
command, on the embedded defaults: simulated robots, a small tracker-frame grid dataset standing
in for ``../shared/data/armlab/measured.csv`` (a data twin of it where the command names one), and
the virtual bench (line protocol over TCP, Modbus TCP, each with its NatNet stream) started by the
test for the addresses the docs name. What a command reads and no earlier command of its page
wrote is provided (a calibration, a trained model, an agent, a circle in the robot's frame); long
jobs get short settings (:data:`SHORT`); the ``--out`` a command names must exist afterwards.
:data:`NOT_RUN` lists, in one place, what cannot run here and why.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import io
import json
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tendonlab.bench.modbus_map import reference_map_path
from tendonlab.cli import build_parser, main
from tendonlab.data import Dataset
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]

#: Commands that cannot run here, by a fragment of their line: why. The one list.
NOT_RUN = {
    "dataset download": "downloads the public ARM-Lab file from the internet (no internet here; the download code "
                        "is tested against a local HTTP server in test_download.py)",
    "modbus-rtu:///dev/ttyUSB0": "Modbus RTU on a serial device (no USB serial adapter here; RTU over a "
                                 "pseudo-terminal is tested in test_bench_modbus.py)",
    "pip install": "installs the package (CI's own first step)",
}

#: Extra flags that make a long job short here (the command itself is the documented one).
SHORT = {
    "train supervised": ["--epochs", "3"],
    "train rl": ["--timesteps", "256", "--eval-targets", "4"],
    "calibrate --model cosserat": ["--rows", "30", "--evaluations", "4"],
}


# ------------------------------------------------------------------------------ collection
def _shell_lines(text: str) -> list[tuple[int, str]]:
    """``(line number, command)`` of each ``tendonlab`` command in the page's shell blocks
    (continuation lines joined, ``$ `` prompts and trailing comments and ``&`` removed)."""
    found, inside, lang, pending, start = [], False, "", "", 0
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if line.startswith("```"):
            inside, lang = (not inside), line[3:].strip()
            continue
        if not inside or lang not in ("bash", "sh", "shell", "console", ""):
            continue
        if pending:
            line, pending = pending + " " + line, ""
        elif line.startswith("$ "):
            line = line[2:]
        if line.endswith("\\"):
            pending, start = line[:-1].strip(), start or number
            continue
        code = line.split("  #")[0].strip()
        for part in code.split("&&"):
            part = part.strip().rstrip("&").strip()
            if part.startswith(("tendonlab ", "pip install")):
                found.append((start or number, part))
        start = 0
    return found


def documented() -> list[tuple[str, list[str]]]:
    """``(page, its commands in order)`` for every page with a shell command."""
    out = []
    for page in PAGES:
        lines = [cmd for _, cmd in _shell_lines(page.read_text())]
        if lines:
            out.append((str(page.relative_to(ROOT)), lines))
    return out


def help_examples() -> dict[str, list[str]]:
    """Command name -> the example lines of its ``--help`` epilog."""
    out: dict[str, list[str]] = {}

    def walk(parser, prefix: str) -> None:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    lines = [line.strip() for line in (sub.epilog or "").splitlines() if line.strip().startswith("tendonlab ")]
                    if lines:
                        out.setdefault((prefix + name).strip(), [])
                        out[(prefix + name).strip()] += [line for line in lines if line not in out[(prefix + name).strip()]]
                    walk(sub, prefix + name + " ")

    walk(build_parser(), "")
    return out


#: A suggested command inside a message: ``tendonlab WORD ...`` up to the end of the string or a
#: closing mark.
SUGGESTED = re.compile(r"tendonlab (?:[a-z]+ )?(?:[a-z]+)(?: [^;,)`\"\n]*)?")
COMMANDS = ("bench", "calibrate", "collect", "dataset", "follow", "forward", "predict", "repeatability", "reproduce",
            "train", "trajectory", "twin", "view", "workspace")


def suggested_commands() -> list[tuple[str, str]]:
    """``(where, command)`` of each ``tendonlab ...`` command in a string of the package's source
    (messages and help texts; docstrings and doctests left out: they are examples, run elsewhere)."""
    found = []
    for path in sorted((ROOT / "src" / "tendonlab").rglob("*.py")):
        tree = ast.parse(path.read_text())
        docstrings = {id(node.body[0].value) for node in ast.walk(tree)
                      if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef))
                      and node.body and isinstance(node.body[0], ast.Expr) and isinstance(node.body[0].value, ast.Constant)}
        strings = []
        for node in ast.walk(tree):
            if isinstance(node, ast.JoinedStr):
                strings.append("".join(v.value if isinstance(v, ast.Constant) else "X" for v in node.values))
            elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
                strings.append(node.value)
        for text in (line for string in strings for line in string.splitlines()):
            for match in SUGGESTED.finditer(text):
                command = match.group(0).strip()
                words = command.split()
                if len(words) > 2 and words[1] in COMMANDS and words[2].startswith(("-", "circle", "supervised", "rl", "serve",
                                                                                    "info", "convert", "check", "compare")):
                    found.append((f"{path.relative_to(ROOT)}", command))
    return sorted(set(found))


# ------------------------------------------------------------------------------ the kit
@pytest.fixture(scope="module")
def kit(tmp_path_factory) -> Path:
    """Inputs a command may read that its page did not write: the stand-in measured dataset (a
    tracker-frame grid), its calibration, models trained on it and on a simulated structure, an
    agent, circles in both frames, actions and targets."""
    kit = tmp_path_factory.mktemp("kit")
    actions = action_grid(3, 0.5, 10.0)
    c, s = np.cos(np.radians(30.0)), np.sin(np.radians(30.0))
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    tips = ConstantCurvature(length=108.0).forward(actions) @ turn.T + [5.0, -3.0, 20.0]
    tips = tips + np.random.default_rng(1).normal(0, 0.03, (len(actions), 3))
    Dataset(actions, tips, {"frame": "tracker", "source": "a stand-in for the ARM-Lab data"}).save(kit / "measured.csv")
    quiet = ["--no-progress"]
    from tendonlab.data.tables import write_table
    from tendonlab.kinematics import PiecewiseConstantCurvature

    two = np.random.default_rng(2).uniform(0.0, 10.0, (24, 6))
    two[np.arange(24), np.random.default_rng(3).integers(0, 6, 24)] = 0.0
    write_table(kit / "two-targets.csv", PiecewiseConstantCurvature().forward(two), ["x", "y", "z"])
    with contextlib.chdir(kit):
        for argv in (
            ["calibrate", "--data", "measured.csv", "--out", "cal.json"],
            ["train", "supervised", "--data", "measured.csv", "--out", "model-tracker.safetensors", "--preset", "fast", *quiet],
            ["collect", "--robot", "sim:structure1", "--step", "2.5", "--out", "base.parquet", *quiet],
            ["train", "supervised", "--data", "base.parquet", "--out", "model-base.safetensors", "--preset", "fast", *quiet],
            ["train", "rl", "--out", "agent", "--timesteps", "256", "--eval-targets", "4", *quiet],
            ["trajectory", "circle", "--data", "measured.csv", "--on-surface", "--points", "12", "--out", "circle-tracker.csv"],
            ["trajectory", "circle", "--points", "12", "--out", "circle-base.csv"],
            ["predict", "--controller", "pcc", "--robot", "sim:two-segment", "--targets", "two-targets.csv", "--out", "least.csv"],
            ["dataset", "convert", "--data", "measured.csv", "--out", "measured.parquet"],
        ):
            assert main(argv) == 0, argv
    np.savetxt(kit / "actions-3.csv", [[0, 0, 0], [2, 0, 0], [0, 3, 1]], delimiter=",", header="d1,d2,d3", comments="")
    return kit


class Benches:
    """Virtual benches (line protocol over TCP, Modbus TCP), each with its NatNet stream, started
    on first use by the page that needs one, stopped at its end."""

    def __init__(self, folder: Path) -> None:
        self.folder, self.served, self.procs = folder, {}, []

    def get(self, kind: str) -> dict:
        if kind not in self.served:
            ready = self.folder / f"bench-{kind}.json"
            args = ["bench", "serve", "--port", "0", "--natnet-port", "0", "--speed", "instant", "--frame-rate", "120",
                    "--ready-file", str(ready)]
            if kind == "modbus":
                args.insert(2, "--modbus-tcp")
            proc = subprocess.Popen([sys.executable, "-m", "tendonlab", *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            self.procs.append(proc)
            deadline = time.monotonic() + 60
            while not ready.exists() or not ready.read_text().strip():
                assert proc.poll() is None and time.monotonic() < deadline, f"the {kind} bench did not start"
                time.sleep(0.05)
            self.served[kind] = json.loads(ready.read_text())
        return self.served[kind]

    def close(self) -> None:
        for proc in self.procs:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()


# --------------------------------------------------------------------------- one command
def _not_run(command: str) -> str | None:
    return next((why for fragment, why in NOT_RUN.items() if fragment in command), None)


def _substitute(command: str, kit: Path, benches: Benches) -> str:
    """The documented line with the addresses and the dataset of this machine."""
    data = str(kit / "measured.csv")
    command = command.replace("$D", data).replace("../shared/data/armlab/measured.csv", data)
    command = re.sub(r"(?<![\w/.-])measured\.csv", data, command)
    kind = "modbus" if "modbus-tcp" in command else "line"
    if "bench serve" in command:
        command = re.sub(r"--port \d+", "--port 0", command)
        command = re.sub(r"--modbus-tcp [\d.]+:\d+", "--modbus-tcp 127.0.0.1:0", command)
        return command + " --natnet-port 0 --duration 1"
    if re.search(r"bench:|natnet:", command):
        bench = benches.get(kind)
        host_port = bench["url"].split("//", 1)[1]
        command = re.sub(r"socket://[\d.]+:\d+", bench["url"], command)
        command = re.sub(r"bench:/dev/tty\w+", f"bench:{bench['url']}", command)
        command = re.sub(r"modbus-tcp://[\d.]+:\d+", f"modbus-tcp://{host_port}", command)
        command = re.sub(r"natnet:(?:HOST|[\d.]+)(?::\d+)?", bench["natnet"], command)
    return command


def _tracker_frame(argv: list[str]) -> bool:
    """Whether the command's robot (or, without one, its controller or data) measures in the tracker frame."""
    spec = _value(argv, "--robot") or _value(argv, "--model") or ""
    controller = _value(argv, "--controller") or ""
    if spec:
        return spec.startswith(("twin:", "bench:", "cc:", "cosserat:"))
    return controller.startswith(("cc:", "model:")) and "base" not in controller


def _value(argv: list[str], flag: str) -> str | None:
    return argv[argv.index(flag) + 1] if flag in argv and argv.index(flag) + 1 < len(argv) else None


def _provide(argv: list[str], work: Path, kit: Path) -> None:
    """Put into ``work`` what the command reads and no earlier command wrote."""
    tracker = _tracker_frame(argv)
    two = "sim:two-segment" in argv
    inputs = {
        "--trajectory": kit / ("circle-tracker.csv" if tracker else "circle-base.csv"),
        "--targets": kit / ("two-targets.csv" if two else "circle-tracker.csv" if tracker else "circle-base.csv"),
        "--actions": kit / ("least.csv" if two else "actions-3.csv"),
        "--calibration": kit / "cal.json",
        "--data": kit / "base.parquet",
        "--forward-data": kit / "base.parquet",
        "--init": kit / "model-base.safetensors",
        "--replay": kit / "measured.csv",
        "--map": reference_map_path(),
    }
    for flag, source in inputs.items():
        value = _value(argv, flag)
        if flag == "--data" and value and "measured" in value:
            source = kit / ("measured.parquet" if value.endswith(".parquet") else "measured.csv")
        if value and not (work / value).exists() and not Path(value).is_absolute():
            (work / value).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(source, work / value)
    for flag in ("--controller", "--robot", "--model"):
        value = _value(argv, flag)
        if not value or ":" not in value:
            continue
        kind, path = value.split(":", 1)
        path = path.split("?", 1)[0]
        if not path or (work / path).exists() or Path(path).is_absolute():
            continue
        target = work / path
        target.parent.mkdir(parents=True, exist_ok=True)
        if kind == "model":  # trained on data of the robot's frame
            robot = _value(argv, "--robot") or ""
            measured = robot.startswith(("twin:", "bench:", "cc:", "cosserat:"))
            shutil.copy(kit / ("model-tracker.safetensors" if measured else "model-base.safetensors"), target)
        elif kind in ("cc", "cosserat"):
            shutil.copy(kit / "cal.json", target)
        elif kind == "agent":
            shutil.copytree(kit / "agent", target)


def _shorten(argv: list[str]) -> list[str]:
    """``argv`` with the short settings of :data:`SHORT` and no progress bars."""
    words = " ".join(a for a in argv if not a.startswith("-"))
    out = list(argv)
    for name, extra in SHORT.items():
        if set(name.split()) <= set(argv):
            for flag, value in zip(extra[::2], extra[1::2]):
                if flag in out:
                    out[out.index(flag) + 1] = value
                else:
                    out += [flag, value]
    if words.startswith("train supervised") and "--preset" not in out and "--config" not in out:
        out += ["--preset", "fast"]
    if argv[0] == "reproduce":
        if "--quick" not in out:
            out.append("--quick")
        if "--only" not in out:
            out += ["--only", "workspace_compare" if "--data" in out else "model_workspace"]
    if argv[0] == "view":
        out = [a for i, a in enumerate(out) if a != "--port" and (i == 0 or out[i - 1] != "--port")]
        out += ["--port", "0", "--duration", "1"]
    if argv[0] == "collect" and not {"--step", "--spread", "--actions", "--config"} & set(out):
        out += ["--step", "2.5"]  # the default 0.1 mm grid is 30,301 moves
    if argv[0] == "collect" and "sim:two-segment" in out and "--step" in out:
        out[out.index("--step") + 1] = "5"  # six cables: 665 moves, not 11,529
    if argv[:2] == ["trajectory", "circle"] and "--points" not in out:
        out += ["--points", "12"]  # what follows it runs 12 targets, not 100
    if argv[0] == "repeatability" and "--moves" not in out:
        out += ["--moves", "4"]
    if "--no-progress" not in out and "--no-progress" in _options(out):
        out.append("--no-progress")
    return out


def _options(argv: list[str]) -> set[str]:
    """The option strings of the (sub)command ``argv`` names."""
    parser = build_parser()
    for word in argv:
        sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
        if sub is None or word not in sub.choices:
            break
        parser = sub.choices[word]
    return {o for a in parser._actions for o in a.option_strings}


def _run(command: str, work: Path, kit: Path, benches: Benches, capsys, request) -> None:
    line = _substitute(command, kit, benches)
    if "postgresql://" in line:  # a study shared over PostgreSQL: the test's own throwaway server
        line = re.sub(r"postgresql://\S+", request.getfixturevalue("postgres_url"), line)
        line = re.sub(r"--tune \d+", "--tune 2", line)
    argv = shlex.split(line)[1:]
    while argv and argv[0] in ("-v", "-q"):
        argv = argv[1:]
    if "|" in argv:  # a pipe to head: the command's own output is what is checked
        argv = argv[: argv.index("|")]
    argv = _shorten(argv)
    _provide(argv, work, kit)
    out = _value(argv, "--out")
    if out and (work / out).exists() and "--overwrite" not in argv and "--resume" not in argv:
        argv.append("--overwrite")  # a page writes the same file twice (e.g. two ways to make circle.csv)
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 0, f"{command}\n  ran as: tendonlab {' '.join(argv)}\n  stderr: {captured.err[-1500:]}"
    if out and "--tune-only" not in argv:  # a tuning worker only adds trials to the shared study
        assert (work / out).exists(), f"{command}: wrote no {out}"


def _run_all(commands: list[str], tmp_path: Path, kit: Path, capsys, monkeypatch, request) -> int:
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    benches = Benches(tmp_path)
    ran = 0
    try:
        for command in commands:
            if _not_run(command):
                continue
            _run(command, work, kit, benches, capsys, request)
            ran += 1
    finally:
        benches.close()
    return ran


# -------------------------------------------------------------------------------- the tests
@pytest.mark.parametrize(("page", "commands"), documented(), ids=[page for page, _ in documented()])
def test_every_shell_command_of_a_page_runs(page, commands, kit, tmp_path, capsys, monkeypatch, request):
    _run_all(commands, tmp_path, kit, capsys, monkeypatch, request)


@pytest.mark.parametrize(("name", "commands"), sorted(help_examples().items()), ids=sorted(help_examples()))
def test_every_help_example_runs(name, commands, kit, tmp_path, capsys, monkeypatch, request):
    _run_all(commands, tmp_path, kit, capsys, monkeypatch, request)


def test_every_suggested_command_names_flags_that_exist():
    """Each command a message suggests parses with its placeholders filled: no flag or
    subcommand that does not exist (a message once suggested ``--from data:FILE``)."""
    parser = build_parser()
    fill = {**FILL, "X": "x", "N": "2", "DIR": "d", "MM": "1"}
    bad = []
    for where, command in suggested_commands():
        try:
            words = [fill.get(w, w) for w in shlex.split(command.replace("...", ""))[1:]]
        except ValueError:  # a quote the message closes after the command
            words = [fill.get(w, w) for w in shlex.split(command.replace("...", "").replace("'", ""))[1:]]
        while words and words[0] in ("-v", "-q"):
            words = words[1:]
        if words and words[-1].startswith("--"):  # the message names the flag; the user adds its value
            words = words[:-1]
        error = io.StringIO()
        try:
            with contextlib.redirect_stderr(error):
                _, unknown = parser.parse_known_args(words)
        except SystemExit:
            # A suggestion may leave out what the user must add; anything else is a wrong command.
            if "the following arguments are required" not in error.getvalue():
                bad.append(f"{where}: {command}: {error.getvalue().strip().splitlines()[-1]}")
            continue
        if [u for u in unknown if u.startswith("--")]:
            bad.append(f"{where}: {command}: unknown {unknown}")
    assert not bad, "suggested commands that do not parse:\n" + "\n".join(bad)
    assert any("trajectory circle --data FILE" in c for _, c in suggested_commands())


#: Placeholders of suggested commands, filled for running them.
FILL = {"FILE": "measured.csv", "CAL.json": "cal.json", "CALIBRATION.json": "cal.json", "MODEL": "model.safetensors",
        "PATH": "agent", "S": "0", "SPEC": "cc"}


def complete_suggestions() -> list[str]:
    """The suggested commands (not also a help example or a documented line) that are complete
    once their placeholders are filled: they parse with every required argument."""
    parser = build_parser()
    known = {c for cs in help_examples().values() for c in cs} | {c for _, cs in documented() for c in cs}
    out = []
    for _, command in suggested_commands():
        if command in known:
            continue
        filled = command
        for placeholder, value in FILL.items():
            filled = re.sub(rf"(?<![\w.]){re.escape(placeholder)}(?![\w.])", value, filled)
        try:
            with contextlib.redirect_stderr(io.StringIO()):
                _, unknown = parser.parse_known_args(shlex.split(filled)[1:])
        except (SystemExit, ValueError):
            continue
        if not unknown and filled not in out:
            out.append(filled)
    return out


def test_every_complete_suggested_command_runs(kit, tmp_path, capsys, monkeypatch, request):
    """A command a message suggests, placeholders filled, runs (each in the order found, in one folder)."""
    commands = complete_suggestions()
    assert "tendonlab trajectory circle --data measured.csv --out circle.csv" in commands  # the frame error's fix
    assert _run_all(commands, tmp_path, kit, capsys, monkeypatch, request) == len(commands) >= 6


def test_the_collection_finds_what_the_docs_hold():
    pages = dict(documented())
    assert "tendonlab follow --controller model:model --robot twin:$D --trajectory circle.csv --feedback 3 --out run" in pages["README.md"]
    assert sum(len(c) for c in pages.values()) > 40
    assert len(help_examples()) > 20
    # Continuation lines are joined.
    joined = [c for c in pages["docs/results-supervised.md"] if c.startswith("tendonlab follow --controller model:runs/sl")]
    assert joined and "--trajectory" in joined[0]
