"""``tendonlab collect`` end to end through the bench: the CLI's virtual bench and driver, the
real serial and NatNet paths, faults injected, and a collection killed and resumed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from tendonlab.control.journal import journal_path
from tendonlab.data import read_dataset
from tendonlab.kinematics.grid import action_grid
from tendonlab.virtual.bench import VirtualBench

LINK = "ack_timeout=0.1&done_margin=0.15&retries=8"


def _cli(*args, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tendonlab", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _wait_for(path: Path, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists() or not path.read_text().strip():
        if time.monotonic() > deadline:
            raise AssertionError(f"{path} did not appear within {timeout} s")
        time.sleep(0.05)


def test_cli_serve_and_collect_end_to_end(tmp_path):
    ready = tmp_path / "ready.json"
    server = _cli(
        "bench", "serve", "--port", "0", "--natnet-port", "0", "--speed", "instant", "--fault-rate", "0.03",
        "--stall", "0.25", "--disconnect", "0.2", "--frame-rate", "400", "--seed", "4", "--ready-file", str(ready), "--json",
    )
    try:
        _wait_for(ready)
        info = json.loads(ready.read_text())
        out = tmp_path / "bench.parquet"
        collect = _cli(
            "collect", "--robot", f"bench:{info['url']}?{LINK}", "--tracker", info["natnet"], "--out", str(out),
            "--step", "2.5", "--no-progress",
        )
        stdout, stderr = collect.communicate(timeout=120)
        assert collect.returncode == 0, stderr
        assert "wrote 61 rows" in stdout
    finally:
        server.send_signal(signal.SIGTERM)
        server_out, _ = server.communicate(timeout=20)
    stats = json.loads(server_out.strip().splitlines()[-1])["stats"]
    ds = read_dataset(out)
    np.testing.assert_allclose(ds.actions, action_grid(3, 2.5, 10.0))
    assert ds.metadata["frame"] == "tracker"
    assert stats["moves_executed"] == 61 and stats["homes_executed"] == 62  # one home more, at the end
    # The tips are the simulated structure's (straight home ~110 mm along z, in metres -> mm).
    assert 95 < ds.tips[0, 2] < 111


def test_verbose_collect_shows_the_resends_on_stderr_and_in_its_log(tmp_path):
    """``tendonlab -v collect`` against ``bench serve --fault-rate 0.05``: every resend of the link
    is logged at INFO, shown on stderr with -v and kept in the run folder's log.txt."""
    ready = tmp_path / "ready.json"
    server = _cli("bench", "serve", "--port", "0", "--natnet-port", "0", "--speed", "instant", "--fault-rate", "0.05",
                  "--stall", "0.25", "--disconnect", "0.2", "--frame-rate", "400", "--seed", "4", "--ready-file", str(ready))
    try:
        _wait_for(ready)
        info = json.loads(ready.read_text())
        out = tmp_path / "bench.parquet"
        quiet = ["collect", "--robot", f"bench:{info['url']}?{LINK}", "--tracker", info["natnet"], "--step", "2.5", "--no-progress"]
        collect = _cli("-v", *quiet, "--out", str(out))
        _, stderr = collect.communicate(timeout=120)
        assert collect.returncode == 0, stderr
        plain = _cli(*quiet, "--out", str(tmp_path / "plain.parquet"))
        _, plain_err = plain.communicate(timeout=120)
        assert plain.returncode == 0, plain_err
    finally:
        server.send_signal(signal.SIGTERM)
        server.communicate(timeout=20)
    shown = [line for line in stderr.splitlines() if "resending" in line]
    assert shown and all(line.startswith("info: tendonlab.bench.link: socket://") for line in shown), stderr
    logged = (tmp_path / "bench.run" / "log.txt").read_text()
    assert logged.count("resending") == len(shown) and " INFO tendonlab.bench.link: " in logged
    assert "resending" not in plain_err  # without -v the link's INFO records stay in the log file
    assert "resending" in (tmp_path / "plain.run" / "log.txt").read_text()


def test_killed_collection_resumes_without_duplicates_or_gaps(tmp_path):
    out = tmp_path / "soak.csv"
    journal = journal_path(out)
    grid = action_grid(3, 1.0, 10.0)  # 331 actions
    with VirtualBench(
        "sim:structure1", speed=None, fault_rate=0.02, stall_s=0.25, disconnect_s=0.2, seed=9, frame_rate=400.0
    ) as bench:
        args = ["collect", "--robot", f"bench:{bench.url}?{LINK}", "--tracker", bench.natnet_spec, "--out", str(out), "--step", "1", "--no-progress"]
        first = _cli(*args)
        deadline = time.monotonic() + 90
        while not journal.exists() or journal.read_text().count("\n") < 120:
            assert first.poll() is None, first.communicate()[1]
            assert time.monotonic() < deadline, "the collection made no progress"
            time.sleep(0.02)
        os.kill(first.pid, signal.SIGKILL)
        first.communicate()
        rows_at_kill = journal.read_text().count("\n") - 1
        assert 0 < rows_at_kill < len(grid) and not out.exists()
        second = _cli(*args)
        _, err = second.communicate(timeout=180)
        assert second.returncode == 0, err
        log = list(bench.plc.log)
        faults = bench.fault_stats.faults
    ds = read_dataset(out)
    assert not journal.exists()
    np.testing.assert_allclose(ds.actions, grid)  # every action, once, in order
    seqs = [(e.seq, e.verb) for e in log]
    moves = [e for e in log if e.verb == "MOVE"]
    # The move in flight when the process died may be executed again after the restart; no other.
    assert len(grid) <= len(moves) <= len(grid) + 1
    assert len(set(seqs)) == len(seqs)
    assert faults > 0
    # Each row is the pose the PLC last put the robot in for that action (noise 0.1 mm per axis).
    truth = {tuple(np.round(e.position, 3)): np.array(e.tip) for e in moves}
    err = np.array([np.linalg.norm(tip - truth[tuple(np.round(a, 3))]) for a, tip in zip(ds.actions, ds.tips)])
    assert err.max() < 1.0


def test_cli_errors_are_one_clear_line(tmp_path, capsys):
    from tendonlab.cli import main

    code = main(["collect", "--robot", "bench:socket://127.0.0.1:1", "--out", str(tmp_path / "x.csv"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "cannot open the serial link" in err and "Traceback" not in err
    with VirtualBench("cc", speed=None, natnet=False) as bench:
        code = main(["collect", "--robot", f"bench:{bench.url}", "--out", str(tmp_path / "y.csv"), "--step", "5", "--no-progress"])
        err = capsys.readouterr().err
        assert code == 2 and "no tracker to measure with; pass --tracker natnet:HOST" in err
        code = main(["bench", "identify", "--robot", f"bench:{bench.url}?retries=x"])
        assert code == 2 and "option retries='x' must be an integer" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()


def test_repair_on_the_bench_drops_only_the_bad_line_and_measures_it_again(tmp_path):
    """The probe: ``collect --repair`` dropped every row after the first bad line (one bad line 11:
    865 good rows dropped). A bench row is independent of the others: only the bad one is measured again."""
    import pytest

    from tendonlab.control.collect import collect
    from tendonlab.errors import DatasetError
    from tendonlab.robots import make_robot

    out = tmp_path / "d.csv"
    grid = action_grid(3, 2.5, 10.0)  # 61 actions
    with VirtualBench("cc", speed=None, seed=3) as bench:
        with make_robot(f"bench:{bench.url}", tracker=bench.natnet_spec) as robot:
            real, calls = robot.move, []

            def stop_after_40(d):
                calls.append(1)
                if len(calls) > 40:
                    raise KeyboardInterrupt  # Ctrl-C: the journal keeps 40 rows
                return real(d)

            robot.move = stop_after_40
            with pytest.raises(KeyboardInterrupt):
                collect(robot, out, step=2.5, progress=False)
            robot.move = real
            lines = journal_path(out).read_bytes().split(b"\n")
            assert len(lines) == 42  # the header, 40 rows, the final newline
            first_tip = np.array([float(v) for v in lines[10].split(b"\t")[0].split(b",")[4:7]])  # row 9 as measured
            damaged = bytearray(lines[10])
            damaged[2] ^= 0x04  # a flipped bit in row 9 (line 11): its checksum fails
            lines[10] = bytes(damaged)
            journal_path(out).write_bytes(b"\n".join(lines))
            with pytest.raises(DatasetError, match="line 11 fails its checksum .*drop the bad line only"):
                collect(robot, out, step=2.5, progress=False)
            said = []
            moves_before = sum(e.verb == "MOVE" for e in bench.plc.log)
            data = collect(robot, out, step=2.5, progress=False, repair=True, log=said.append)
            moves = [e for e in bench.plc.log if e.verb == "MOVE"][moves_before:]
    assert "1 bad line of 40 dropped (rows 9), measured again; the other 30 rows after it kept" in said[0]
    assert [e.position for e in moves] == [tuple(grid[9])] + [tuple(a) for a in grid[40:]]  # row 9, then the rest
    np.testing.assert_allclose(data.actions, grid)
    assert np.linalg.norm(data.tips[9] - first_tip) < 1.0  # the same pose again (tracker noise 0.1 mm per axis)
