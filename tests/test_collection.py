"""Collection (Algorithm 6): the grid, homing before each move, and crash-safe resumption."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import zlib

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.control.collect import collect
from tendonlab.control.journal import journal_path, seal
from tendonlab.data import DatasetError, read_dataset
from tendonlab.kinematics.grid import action_grid
from tendonlab.robots import make_robot
from tendonlab.robots.simulated import SimulatedRobot


def test_grid_has_30301_actions_each_with_a_cable_at_zero():
    grid = action_grid(3, 0.1, 10.0)
    assert grid.shape == (30301, 3)
    assert (grid.min(axis=1) == 0).all()
    assert len(np.unique(grid, axis=0)) == 30301
    assert grid.max() == 10.0
    assert_allclose(grid[:3], [[0, 0, 0], [0, 0, 0.1], [0, 0, 0.2]])
    assert action_grid(3, 0.5, 10.0).shape == (21**3 - 20**3, 3)


def test_grid_refuses_a_max_that_is_not_whole_steps():
    with pytest.raises(ValueError, match="whole number"):
        action_grid(3, 0.3, 10.0)


class CountingRobot(SimulatedRobot):
    """A simulated robot that counts homes and moves, and can die at move ``crash_at``."""

    def __init__(self, crash_at=None, **kw):
        super().__init__(make_robot("sim:structure1").model, seed=0, name="counting", **kw)
        self.crash_at = crash_at
        self.moves = 0
        self.homes = 0
        self.log = []

    def _home(self):
        self.homes += 1
        self.log.append("home")
        super()._home()

    def _move(self, command):
        if self.crash_at is not None and self.moves == self.crash_at:
            raise KeyboardInterrupt("power cut")
        self.moves += 1
        self.log.append("move")
        super()._move(command)


def test_collect_homes_before_each_move_and_writes_every_action(tmp_path):
    robot = CountingRobot()
    out = tmp_path / "d.parquet"
    ds = collect(robot, out, step=1.0, progress=False)
    grid = action_grid(3, 1.0, 10.0)
    assert robot.moves == len(grid) == len(ds)
    assert robot.log[:4] == ["home", "move", "home", "move"]
    assert_allclose(ds.actions, grid)
    assert not journal_path(out).exists()
    back = read_dataset(out)
    assert back.metadata["robot"] == "counting"
    assert back.metadata["collection"]["n_actions"] == len(grid)


def test_killed_run_resumes_with_every_action_measured_exactly_once(tmp_path):
    out = tmp_path / "d.csv"
    with pytest.raises(KeyboardInterrupt):
        collect(CountingRobot(crash_at=57), out, step=1.0, progress=False)
    assert not out.exists()
    journal = journal_path(out)
    assert len(journal.read_text().splitlines()) == 1 + 57
    again = CountingRobot()
    ds = collect(again, out, step=1.0, progress=False)
    grid = action_grid(3, 1.0, 10.0)
    assert again.moves == len(grid) - 57  # only what was missing
    assert_allclose(ds.actions, grid)
    # Resumed rows continue the same measurements as an uninterrupted run would record.
    assert len(read_dataset(out)) == len(grid)


def test_a_row_cut_mid_write_is_measured_again(tmp_path):
    out = tmp_path / "d.parquet"
    with pytest.raises(KeyboardInterrupt):
        collect(CountingRobot(crash_at=10), out, step=1.0, progress=False)
    journal = journal_path(out)
    text = journal.read_text()
    journal.write_text(text[: len(text) - 9])  # the last row lost its tail (no newline)
    again = CountingRobot()
    ds = collect(again, out, step=1.0, progress=False)
    assert again.moves == len(action_grid(3, 1.0, 10.0)) - 9
    assert len(ds) == len(action_grid(3, 1.0, 10.0))


def test_journal_of_another_run_is_refused_not_overwritten(tmp_path):
    out = tmp_path / "d.parquet"
    with pytest.raises(KeyboardInterrupt):
        collect(CountingRobot(crash_at=5), out, step=1.0, progress=False)
    before = journal_path(out).read_text()
    with pytest.raises(DatasetError, match="journal of another collection"):
        collect(CountingRobot(), out, step=0.5, progress=False)
    assert journal_path(out).read_text() == before


def test_existing_dataset_is_never_overwritten(tmp_path):
    out = tmp_path / "d.parquet"
    collect(CountingRobot(), out, step=2.0, progress=False)
    with pytest.raises(DatasetError, match="exists already"):
        collect(CountingRobot(), out, step=2.0, progress=False)


# ------------------------------------------------------------------ the journal: checked before any move


def _crashed(tmp_path, at=20, name="d.parquet", **kw):
    """An output path whose collection died after ``at`` rows, and its journal's lines."""
    out = tmp_path / name
    with pytest.raises(KeyboardInterrupt):
        collect(CountingRobot(crash_at=at), out, step=1.0, progress=False, **kw)
    return out, journal_path(out).read_text().splitlines(keepends=True)


def _damage(out, lines, line_number, new_line):
    lines = list(lines)
    lines[line_number - 1] = new_line
    journal_path(out).write_text("".join(lines))


def _tip_field(line, value):
    """``line`` with its z coordinate replaced by ``value`` (the checksum left as it was)."""
    payload, crc = line.rstrip("\n").split("\t")
    body, bar, state = payload.partition("|")
    fields = body.split(",")
    fields[6] = value  # index, d1..d3, x, y, z: then the optional columns
    return ",".join(fields) + bar + state + "\t" + crc + "\n"


def _with_z(payload, value):
    """A row payload with its tip z (field 6) replaced by ``value``."""
    fields = payload.split(",")
    fields[6] = value
    return ",".join(fields)


def _resealed(line, change):
    """``line`` with ``change`` applied to its fields (not the robot state), checksum recomputed."""
    body, bar, state = line.split("\t")[0].partition("|")
    return seal(change(body) + bar + state).decode()


def test_every_journal_line_carries_a_checksum(tmp_path):
    out, lines = _crashed(tmp_path, at=3)
    assert len(lines) == 4
    for line in lines:
        payload, crc = line.rstrip("\n").rsplit("\t", 1)
        assert int(crc, 16) == zlib.crc32(payload.encode())
    # index, 3 displacements, tip, then t and the tip at home | state
    assert lines[1].split("\t")[0].count(",") == 10 and "|" in lines[1]


@pytest.mark.parametrize(
    "case, damage, why",
    [
        ("changed digit in a tip", lambda line: line.replace("0", "1", 1) if "0" in line.split(",")[-1] else _tip_field(line, "1.0"),
         "fails its checksum"),
        ("tip of 1e300", lambda line: _tip_field(line, "1e300"), "fails its checksum"),
        ("NaN tip", lambda line: _tip_field(line, "nan"), "fails its checksum"),
        ("wrong field count", lambda line: line.replace(",", ",0,", 1), "fails its checksum"),
        ("no checksum", lambda line: line.split("\t")[0] + "\n", "has no checksum"),
        ("non-ASCII byte", lambda line: "\u00e9" + line, "not ASCII"),
    ],
)
def test_a_damaged_row_is_named_before_any_move(tmp_path, case, damage, why):
    out, lines = _crashed(tmp_path)
    _damage(out, lines, 8, damage(lines[7]))
    before = journal_path(out).read_bytes()
    robot = CountingRobot()
    with pytest.raises(DatasetError, match=rf"partial: line 8 .*{why}.*--repair.*line \(7\), dropping 14 rows"):
        collect(robot, out, step=1.0, progress=False)
    assert robot.moves == 0 and robot.homes == 0
    assert journal_path(out).read_bytes() == before  # refused, not touched


@pytest.mark.parametrize(
    "case, payload, why",
    [
        ("tip of 1e300", lambda p: _with_z(p, "1e300"), r"beyond the limit of 100000 mm"),
        ("NaN tip", lambda p: _with_z(p, "nan"), "not finite"),
        ("wrong field count", lambda p: p + ",1.0", "has 12 fields, expected 11"),
        ("damaged action", lambda p: p.replace(",", ",9", 1), "not grid action 6"),
        ("index out of order", lambda p: "7" + p[1:], "action index '7', expected 6"),
    ],
)
def test_a_row_with_a_valid_checksum_is_still_checked(tmp_path, case, payload, why):
    out, lines = _crashed(tmp_path)
    _damage(out, lines, 8, _resealed(lines[7], payload))
    robot = CountingRobot()
    with pytest.raises(DatasetError, match=rf"line 8 .*{why}"):
        collect(robot, out, step=1.0, progress=False)
    assert robot.moves == 0


@pytest.mark.parametrize("garbage", ["garbage\n", "garbage", "12,3\n", "999999,1"])
def test_garbage_appended_to_the_journal_is_named(tmp_path, garbage):
    out, lines = _crashed(tmp_path)
    journal_path(out).write_text("".join(lines) + garbage)
    robot = CountingRobot()
    with pytest.raises(DatasetError, match=r"line 22 .*--repair.*dropping 1 row;"):
        collect(robot, out, step=1.0, progress=False)
    assert robot.moves == 0


def test_a_damaged_header_is_named_with_the_file(tmp_path):
    out, lines = _crashed(tmp_path)
    _damage(out, lines, 1, lines[0].replace('"config"', '"config" "x"'))
    robot = CountingRobot()
    with pytest.raises(DatasetError, match=r"d\.parquet\.partial: line 1: the header fails its checksum"):
        collect(robot, out, step=1.0, progress=False)
    _damage(out, lines, 1, seal(lines[0].split("\t")[0].replace('"config"', '"config" "x"')).decode())
    with pytest.raises(DatasetError, match=r"d\.parquet\.partial: line 1: the header is not valid JSON .*Expecting"):
        collect(robot, out, step=1.0, progress=False, repair=True)  # not repairable: nothing to trust
    assert robot.moves == 0


def test_an_old_journal_without_checksums_is_refused_saying_so(tmp_path):
    out, lines = _crashed(tmp_path)
    journal_path(out).write_text("".join(line.split("\t")[0] + "\n" for line in lines))
    with pytest.raises(DatasetError, match="earlier tendonlab, without line checksums"):
        collect(CountingRobot(), out, step=1.0, progress=False)


def test_repair_truncates_to_the_last_good_line_and_measures_the_rest(tmp_path):
    out, lines = _crashed(tmp_path)
    _damage(out, lines, 8, _tip_field(lines[7], "1e300"))
    messages = []
    again = CountingRobot()
    ds = collect(again, out, step=1.0, progress=False, repair=True, log=messages.append)
    grid = action_grid(3, 1.0, 10.0)
    assert again.moves == len(grid) - 6  # rows 0..5 were kept (lines 2..7)
    assert len(messages) == 1 and "line 8" in messages[0] and "truncated to line 7, dropped 14 rows" in messages[0]
    assert_allclose(ds.actions, grid)
    assert np.abs(read_dataset(out).tips).max() < 1000


def test_the_cli_repairs_and_says_how_many_rows_it_dropped(tmp_path, capsys):
    from tendonlab.cli import main

    out = tmp_path / "d.csv"
    args = ["collect", "--robot", "sim:structure1", "--out", str(out), "--step", "2", "--no-progress"]
    with pytest.raises(KeyboardInterrupt):
        collect(CountingRobot(crash_at=9), out, step=2.0, seed=0, progress=False)
    journal = journal_path(out)
    head, *rows = journal.read_text().splitlines(keepends=True)
    # The journal of a run on the CLI's robot (same model, seed 0) that died after 9 rows:
    head = seal(head.split("\t")[0].replace('"robot": "counting"', '"robot": "sim:structure1"')).decode()
    journal.write_text(head + "".join(rows) + "garbage\n")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "line 11 has no checksum" in err and "rerun with --repair" in err and "Traceback" not in err
    assert main([*args, "--repair"]) == 0
    captured = capsys.readouterr()
    assert "truncated to line 10, dropped 1 row" in captured.err and "wrote 91 rows" in captured.out


# ------------------------------------------------------------------ one collection per output, of one kind


def test_a_second_collection_on_one_output_is_refused_at_once(tmp_path):
    out = tmp_path / "d.parquet"
    inner = CountingRobot()
    errors = []

    class Nested(CountingRobot):
        def _move(self, command):
            if self.moves == 3 and not errors:
                with pytest.raises(DatasetError) as info:
                    collect(inner, out, step=1.0, progress=False)
                errors.append(str(info.value))
            super()._move(command)

    collect(Nested(), out, step=1.0, progress=False)
    assert "another collection into" in errors[0] and "is running" in errors[0]
    assert inner.moves == 0 and inner.homes == 0
    assert len(read_dataset(out)) == len(action_grid(3, 1.0, 10.0))


def test_the_journal_lock_is_released_when_its_process_is_killed(tmp_path):
    out = tmp_path / "d.csv"
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys, time\nfrom tendonlab.control.journal import Journal\n"
         f"j = Journal.open({str(journal_path(out))!r})\nprint('locked', flush=True)\ntime.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(DatasetError, match="another collection into .* is running"):
            collect(CountingRobot(), out, step=2.0, progress=False)
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.communicate()
    assert len(collect(CountingRobot(), out, step=2.0, progress=False)) == len(action_grid(3, 2.0, 10.0))


def test_an_output_extension_that_cannot_be_written_is_refused_before_any_move(tmp_path):
    robot = CountingRobot()
    with pytest.raises(DatasetError, match=r"x\.json: cannot tell the format from the extension '\.json'"):
        collect(robot, tmp_path / "x.json", step=1.0, progress=False)
    assert robot.moves == 0 and robot.homes == 0
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "change, named",
    [
        ({"seed": 1}, "seed: 0 in the journal, 1 in this run"),
        ({"step": 0.5}, "step: 1.0 in the journal, 0.5 in this run"),
        ({"max_displacement": 5.0}, "max_displacement: 10.0 in the journal, 5.0 in this run"),
    ],
)
def test_a_resume_with_other_settings_is_refused_naming_the_setting(tmp_path, change, named):
    out, lines = _crashed(tmp_path, seed=0)
    robot = CountingRobot()
    settings = {"step": 1.0, "seed": 0, **change}
    with pytest.raises(DatasetError, match=f"journal of another collection .*{named}"):
        collect(robot, out, progress=False, **settings)
    assert robot.moves == 0


def test_a_resume_on_another_robot_is_refused_naming_it(tmp_path):
    out, lines = _crashed(tmp_path, seed=0)
    with pytest.raises(DatasetError, match="robot: 'counting' in the journal, 'sim:structure1' in this run"):
        collect(make_robot("sim:structure1", seed=0), out, step=1.0, seed=0, progress=False)


def test_the_metadata_records_the_settings_used(tmp_path):
    out, _ = _crashed(tmp_path, seed=7)
    collect(CountingRobot(), out, step=1.0, seed=7, progress=False)
    collection = read_dataset(out).metadata["collection"]
    assert collection["seed"] == 7 and collection["step"] == 1.0 and collection["max_displacement"] == 10.0


def test_a_measurement_out_of_bounds_is_never_recorded(tmp_path):
    class Wild(CountingRobot):
        def measure(self, frames=None):
            return np.array([0.0, 0.0, 1e300]) if self.moves == 4 else super().measure()

    out = tmp_path / "d.csv"
    with pytest.raises(DatasetError, match=r"measurement of action 3 .* beyond the limit of 100000 mm"):
        collect(Wild(), out, step=1.0, progress=False)
    assert len(journal_path(out).read_text().splitlines()) == 1 + 3


def test_a_resumed_simulated_run_equals_the_uninterrupted_one(tmp_path, caplog):
    whole = collect(CountingRobot(), tmp_path / "whole.csv", step=1.0, progress=False)
    out = tmp_path / "resumed.csv"
    caplog.set_level("INFO", logger="tendonlab")
    for crash_at in (40, 41, 200):  # killed three times, each time with a fresh robot
        with pytest.raises(KeyboardInterrupt):
            collect(CountingRobot(crash_at=crash_at), out, step=1.0, progress=False)
        interrupted = caplog.records[-1].getMessage()
        assert "collection interrupted after" in interrupted and "run the same command again to resume" in interrupted
    done = len(journal_path(out).read_text().splitlines()) - 1  # the header line and one line per row
    caplog.clear()
    resumed = collect(CountingRobot(), out, step=1.0, progress=False)
    assert any(f"{done} of 331 rows measured already" in r.getMessage() for r in caplog.records)
    np.testing.assert_array_equal(resumed.tips, whole.tips)
    np.testing.assert_array_equal(read_dataset(out).tips, read_dataset(tmp_path / "whole.csv").tips)


def test_a_damaged_robot_state_is_refused_before_any_move(tmp_path):
    out, lines = _crashed(tmp_path)
    body = lines[-1].split("|")[0]
    journal_path(out).write_text("".join(lines[:-1]) + seal(body + '|{"rng":1}').decode())
    robot = CountingRobot()
    with pytest.raises(DatasetError, match=r"partial: line 21: counting: not a state of this robot"):
        collect(robot, out, step=1.0, progress=False)
    assert robot.moves == 0


def test_spread_choice_keeps_its_points_farther_apart_than_a_random_one():
    from tendonlab.kinematics.grid import spread_indices

    grid = action_grid(3, 0.5, 10.0)
    idx = spread_indices(grid, 50, seed=3)
    assert len(np.unique(idx)) == 50 and (np.diff(idx) > 0).all()
    assert_allclose(idx, spread_indices(grid, 50, seed=3))  # seeded

    def closest_pair(rows):
        d = np.linalg.norm(rows[:, None] - rows[None], axis=-1)
        return d[np.triu_indices(len(rows), 1)].min()

    random_rows = grid[np.random.default_rng(3).choice(len(grid), 50, replace=False)]
    assert closest_pair(grid[idx]) > 2 * closest_pair(random_rows)
    # Greedy farthest-point: every unchosen grid point is nearer to a chosen one than the
    # closest chosen pair is apart (the covering radius never exceeds the packing distance).
    gaps = np.linalg.norm(grid[:, None] - grid[idx][None], axis=-1).min(axis=1)
    assert gaps.max() <= closest_pair(grid[idx]) + 1e-9
    with pytest.raises(ValueError, match="count must be 1..1261"):
        spread_indices(grid, 0)


def test_collect_spread_measures_the_spread_commands_only(tmp_path):
    from tendonlab.cli import main
    from tendonlab.kinematics.grid import spread_indices

    out = tmp_path / "few.csv"
    assert main(["collect", "--robot", "cc", "--step", "1", "--spread", "12", "--seed", "4", "--out", str(out), "--no-progress"]) == 0
    data = read_dataset(out)
    grid = action_grid(3, 1.0, 10.0)
    assert_allclose(data.actions, grid[spread_indices(grid, 12, seed=4)])
    assert data.metadata["spread"] == 12
    with pytest.raises(SystemExit) as info:  # a usage error: --spread takes a count >= 1
        main(["collect", "--robot", "cc", "--step", "1", "--spread", "0", "--out", str(tmp_path / "none.csv")])
    assert info.value.code == 2
    assert not (tmp_path / "none.csv").exists()
