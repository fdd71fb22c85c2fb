"""The one progress display and the command's output streams.

Off a terminal, progress is a log line per step of progress (no carriage returns), nothing for a
short task; a broken pipe (``tendonlab ... | head``) ends the command quietly.
"""

from __future__ import annotations

import io
import subprocess
import sys

from tendonlab.cli import main
from tendonlab.data.tables import write_table
from tendonlab.progress import NOTE, Progress, progress_iter


def test_off_a_terminal_progress_is_a_line_per_step(caplog):
    caplog.set_level(NOTE, logger="tendonlab.progress")
    with Progress(8, desc="collect on cc", unit="move", terminal=False, every_percent=25, quiet_s=0) as bar:
        for _ in range(8):
            bar.update()
    lines = [r.getMessage() for r in caplog.records]
    assert [line.split(",")[0] for line in lines] == [f"collect on cc: {n}/8 moves ({p} %)" for n, p in ((2, 25), (4, 50), (6, 75), (8, 100))]
    assert "done in" in lines[-1] and all("\r" not in line for line in lines)


def test_a_short_task_or_a_disabled_one_shows_nothing(caplog):
    caplog.set_level(NOTE, logger="tendonlab.progress")
    assert list(progress_iter(range(5), desc="quick")) == list(range(5))  # under the 5 s of quiet
    with Progress(4, desc="off", enabled=False, terminal=False, quiet_s=0) as bar:
        bar.update(4)
    assert caplog.records == []


def test_on_a_terminal_it_is_a_tqdm_bar():
    bar = Progress(3, desc="x", terminal=True)
    try:
        assert type(bar._bar).__name__ == "tqdm"
    finally:
        bar.close()


class _ClosedPipe(io.StringIO):
    def write(self, text):
        raise BrokenPipeError(32, "Broken pipe")


def test_a_broken_pipe_ends_the_command_quietly(tmp_path, capsys, monkeypatch):
    write_table(tmp_path / "a.csv", [[0.0, 1.0, 2.0]], ["d1", "d2", "d3"])
    monkeypatch.setattr(sys, "stdout", _ClosedPipe())
    assert main(["forward", "--robot", "cc", "--actions", str(tmp_path / "a.csv"), "--out", str(tmp_path / "p.csv"), "--json"]) == 141
    assert capsys.readouterr().err == ""


def test_a_real_pipe_into_head_gives_no_error(tmp_path):
    rows = [[0.0, i / 1000, 0.0] for i in range(3000)]
    write_table(tmp_path / "a.csv", rows, ["d1", "d2", "d3"])
    command = (f"{sys.executable} -m tendonlab forward --robot cc --no-home --actions {tmp_path / 'a.csv'} "
               f"--out {tmp_path / 'p.csv'} --json 2> {tmp_path / 'err.txt'} | head -3")
    out = subprocess.run(["bash", "-c", command], capture_output=True, text=True, timeout=120)
    assert out.stdout.startswith("{") and len(out.stdout.splitlines()) == 3
    assert (tmp_path / "err.txt").read_text() == ""
