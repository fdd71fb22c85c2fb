"""The README's real-data session, on a small grid dataset, run twice in one folder.

The commands are read from the README itself (``$D`` is the small dataset; a few flags make the
slow steps short). The first pass writes every output; the second refuses the first command that
would replace one, naming it and ``--overwrite``, and every file of the first pass is unchanged.
"""

from __future__ import annotations

import hashlib
import os
import shlex
from pathlib import Path

import numpy as np
import pytest

from tendonlab.cli import build_parser, main
from tendonlab.data import Dataset
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid

README = Path(__file__).resolve().parents[1] / "README.md"
#: Flags that make the README's slow steps short here (the commands are the README's).
SHORT = {"train supervised": ["--preset", "fast"], "reproduce": ["--quick", "--only", "model_workspace"]}


def readme_session() -> list[list[str]]:
    """The command lines of the README's real-data block, ``$D`` left in."""
    text = README.read_text()
    block = text.split("## A session with the real data", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    lines = [line.split("  #")[0].strip() for line in block.strip().splitlines()]
    assert lines[0].startswith("D=")
    return [shlex.split(line)[1:] for line in lines[1:] if line.startswith("tendonlab ")]


def _snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_the_readme_session_twice_refuses_to_replace_anything(tmp_path, capsys, monkeypatch):
    data = tmp_path / "measured.csv"
    actions = action_grid(3, 0.5, 10.0)
    tips = ConstantCurvature(length=108.0).forward(actions) + np.random.default_rng(1).normal(0, 0.03, (len(actions), 3))
    Dataset(actions, tips).save(data)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    session = [[a.replace("$D", str(data)) for a in argv] for argv in readme_session()]
    assert [" ".join(argv[:2]) for argv in session] == [
        "dataset info", "calibrate --data", "workspace compare", "train supervised", "trajectory circle", "follow --controller",
        "reproduce --data"]

    def run(argv):
        name = " ".join(argv[:2]) if argv[0] in ("dataset", "workspace", "train", "trajectory") else argv[0]
        return main([*argv, *SHORT.get(name, []), *(["--no-progress"] if name in ("train supervised", "follow", "reproduce") else [])])

    for argv in session:
        assert run(argv) == 0, (argv, capsys.readouterr().err)
    capsys.readouterr()
    first = _snapshot(work)
    for folder in ("model.run", "run", "report-real"):
        assert {"log.txt", "config.toml"} <= set(os.listdir(work / folder)), folder
    for argv in session:
        code = run(argv)
        err = capsys.readouterr().err
        if argv[:2] == ["dataset", "info"]:
            assert code == 0  # reads only
            continue
        assert code == 2 and "--overwrite" in err, (argv, err)
        assert err.count("\n") == 1 and "Traceback" not in err
    assert _snapshot(work) == first


@pytest.mark.parametrize("argv", readme_session(), ids=lambda argv: " ".join(argv[:2]))
def test_every_readme_command_parses(argv):
    build_parser().parse_args([a.replace("$D", "measured.csv") for a in argv])
