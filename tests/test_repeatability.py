"""Experiment 1 (repeatability, homing, shape at home): closed forms, presets, bench path, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tendonlab.cli import main
from tendonlab.data import Dataset
from tendonlab.experiments.repeatability import (
    MOTIONS,
    REPRODUCE,
    THESIS,
    fit_line,
    homing_test,
    line_distances,
    motion_command,
    moves_generator,
    run_experiment,
    shape_commands,
    shape_test,
    structure_run,
)
from tendonlab.experiments.reproduce import Context, load_steps, plan
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid
from tendonlab.robots import make_robot
from tendonlab.robots.bench import BenchRobot
from tendonlab.virtual.bench import VirtualBench


def test_shape_motions_of_the_thesis_robot():
    cmds = shape_commands(make_robot("cc"))
    np.testing.assert_allclose(cmds["up"], [10, 0, 0], atol=1e-6)
    np.testing.assert_allclose(cmds["down"], [0, 10, 10], atol=1e-6)
    np.testing.assert_allclose(cmds["right"], [5, 0, 10], atol=1e-6)
    np.testing.assert_allclose(cmds["left"], [5, 10, 0], atol=1e-6)


def test_each_motion_bends_the_model_its_way():
    robot = make_robot("cc")
    expected = {"up": (0, 1), "down": (0, -1), "left": (-1, 0), "right": (1, 0)}
    for name, command in shape_commands(robot).items():
        tip = robot.model.forward(command)
        direction = tip[:2] / np.linalg.norm(tip[:2])
        np.testing.assert_allclose(direction, expected[name], atol=1e-9)


def test_motion_command_is_canonical_for_any_direction():
    angles = np.pi / 2 + 2 * np.pi * np.arange(4) / 4
    for direction in np.linspace(0, 2 * np.pi, 7):
        c = motion_command(angles, direction, 8.0)
        assert c.min() == pytest.approx(0.0, abs=1e-9) and c.max() == pytest.approx(8.0)


def test_line_fit_and_distances_closed_form():
    z = np.linspace(10, 110, 6)
    pts = np.stack([np.zeros(6), np.zeros(6), z], axis=1)
    line = fit_line(pts)
    np.testing.assert_allclose(np.abs(line[1]), [0, 0, 1], atol=1e-12)
    probe = np.array([[3.0, 4.0, 50.0], [np.nan, np.nan, np.nan]])
    d = line_distances(probe, line)
    assert d[0] == pytest.approx(5.0) and np.isnan(d[1])
    with pytest.raises(ValueError, match="at least 2 visible markers"):
        fit_line(np.full((6, 3), np.nan))


def test_an_ideal_robot_homes_exactly_and_stays_straight():
    with make_robot("cc") as robot:
        homing = homing_test(robot, 20, seed=1)
        shape = shape_test(robot)
    np.testing.assert_allclose(homing.errors, 0.0, atol=1e-12)
    np.testing.assert_allclose(homing.first, [0, 0, 110.0])
    for motion in ("up", "down", "left", "right"):
        np.testing.assert_allclose(shape.distances(motion), 0.0, atol=1e-9)


def test_presets_rank_as_in_the_thesis():
    means = {}
    for name in ("structure1", "structure2", "structure3"):
        homing, shape = run_experiment(lambda: make_robot(f"sim:{name}", seed=0), moves=100, seed=0)
        means[name] = (homing.errors.mean(), shape.summary()["average_mm"])
    assert 0.3 < means["structure1"][0] < 1.0  # tuned to the thesis's 0.62 mm
    assert means["structure1"][0] < means["structure2"][0] < means["structure3"][0]
    assert means["structure1"][1] < min(means["structure2"][1], means["structure3"][1])


def test_seeded_runs_repeat():
    a, _ = run_experiment(lambda: make_robot("sim:structure2", seed=4), moves=10, seed=4, shape=False)
    b, _ = run_experiment(lambda: make_robot("sim:structure2", seed=4), moves=10, seed=4, shape=False)
    np.testing.assert_array_equal(a.homes, b.homes)


def test_experiment_through_the_virtual_bench():
    with VirtualBench("sim:structure1", speed=None, seed=1, frame_rate=500.0) as bench:
        homing, shape = run_experiment(lambda: BenchRobot(bench.url, tracker=bench.natnet_spec), moves=15, seed=1)
        assert bench.plc.stats.executed_moves == 15 + 4
    assert homing.errors.mean() < 2.0 and np.isfinite(homing.homes).all()
    assert shape.reference.shape == (6, 3) and shape.summary()["average_mm"] < 3.0


def test_bad_arguments_are_refused():
    with make_robot("cc") as robot:
        with pytest.raises(ValueError, match="moves must be a positive integer"):
            homing_test(robot, 0)
        with pytest.raises(ValueError, match="amplitude 12.0 mm must be in"):
            shape_commands(robot, 12.0)


def test_cli_writes_a_run_folder_and_never_overwrites(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["repeatability", "--robot", "sim:structure1", "--moves", "12", "--out", str(out), "--no-progress", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    results = json.loads((out / "results.json").read_text())
    assert results["homing"]["moves"] == 12 and len(results["homing"]["errors_mm"]) == 12
    assert summary["homing"]["mean_mm"] == results["homing"]["mean_mm"]
    assert set(results["shape"]["mean_distance_mm"]) == {"up", "down", "left", "right"}
    assert (out / "homing.png").stat().st_size > 1000 and (out / "shapes.png").exists()
    assert json.loads((out / "config.json").read_text())["robot"] == "sim:structure1"
    assert main(["repeatability", "--robot", "sim:structure1", "--moves", "12", "--out", str(out), "--no-progress"]) == 2
    assert "pass --overwrite" in capsys.readouterr().err


def test_cli_seed_is_the_report_run(tmp_path):
    """One seeding rule: `repeatability --robot sim:structure1 --seed 0` is the report's seed-0 run."""
    out = tmp_path / "run"
    assert main(["repeatability", "--robot", "sim:structure1", "--seed", "0", "--moves", "6", "--out", str(out), "--no-progress"]) == 0
    results = json.loads((out / "results.json").read_text())
    homing, shape = structure_run("structure1", 0, moves=6)
    np.testing.assert_array_equal(results["homing"]["homes_mm"], homing.homes)
    np.testing.assert_array_equal(results["homing"]["actions_mm"], homing.actions)
    assert results["shape"]["average_mm"] == shape.summary()["average_mm"]


def test_moves_come_from_a_stream_independent_of_the_robot_seed():
    a = moves_generator(0).uniform(size=5)
    np.testing.assert_array_equal(a, moves_generator(0).uniform(size=5))
    assert not np.allclose(a, np.random.default_rng(0).uniform(size=5))  # not the robot's stream of seed 0
    g = np.random.default_rng(7)
    assert moves_generator(g) is g


def test_reproduce_step_runs_alone():
    assert [(s.key, asked) for s, asked in plan(load_steps(), ["repeatability"])] == [("repeatability", True)]


def test_reproduce_step_quick(tmp_path):
    ctx = Context(out=tmp_path, quick=True, seed=3, progress=False)
    result = REPRODUCE.run(ctx)
    m = result.metrics
    assert m["seeds"] == [ctx.seed]  # a quick run: the context's seed only
    assert m["structure1"]["homing_mean_mm"] < m["structure2"]["homing_mean_mm"] < m["structure3"]["homing_mean_mm"]
    bench = m["structure1_virtual_bench"]
    assert bench["moves"] == m["moves"]
    # Every move and home of both parts went over the PLC protocol (part 2: four motions).
    assert bench["plc_commands"] >= 2 * m["moves"] + 2 * len(MOTIONS)
    for fig in result.figures:
        assert (tmp_path / fig.file).stat().st_size > 1000
    # The seed-3 rows are the run of `tendonlab repeatability --robot sim:structure1 --seed 3`, and
    # the homing figure states the row's value.
    row = next(r for r in result.rows if r.name == "structure1: homing error mean")
    assert row.ours == pytest.approx(structure_run("structure1", 3, m["moves"])[0].errors.mean(), abs=1e-12)
    assert row.note == "seed 3"
    caption = next(f.caption for f in result.figures if f.file == "fig6_1_homing_structure1.png")
    assert f"{row.ours:.3f} mm" in caption
    assert {f.thesis for f in result.figures} == {t["fig"] for t in THESIS.values()} | {"Fig. 6.4"}
    # Table 6.1: each structure's shape average sits beside the thesis's.
    for name, thesis in THESIS.items():
        row = next(r for r in result.rows if r.name == f"{name}: shape average (Table 6.1)")
        assert row.thesis == thesis["shape"]["average"]
        assert row.ours == pytest.approx(m[name]["shape_average_mm"], abs=1e-3)


def test_a_twin_without_markers_is_told_about_no_shape_before_part_1(tmp_path, capsys):
    data = tmp_path / "grid.csv"
    actions = action_grid(3, 2.5, 10.0)
    Dataset(actions, ConstantCurvature().forward(actions)).save(data)
    args = ["repeatability", "--robot", f"twin:{data}", "--moves", "3", "--out", str(tmp_path / "run"), "--no-progress"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "has no backbone markers" in err and "pass --no-shape" in err
    assert not (tmp_path / "run" / "results.json").exists()
    assert main([*args, "--no-shape"]) == 0  # the failed run left only its log.txt and config.toml
    assert capsys.readouterr().out.startswith("homing over 3 moves: mean ")
