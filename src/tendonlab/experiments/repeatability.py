"""Experiment 1: repeatability and homing (thesis sections 5.2 and 6.1, Figs 6.1-6.4, Table 6.1).

Part 1, homing (:func:`homing_test`): from the straight home, measure the tip (the first home,
ground truth), then ``moves`` random moves each followed by home, the tip measured at each home;
the errors are the Euclidean distances of the homes to the first one (mean, max, min; Figs
6.1-6.3 plot the homes and the errors).

Part 2, shape (:func:`shape_test`): with six markers along the backbone, measure them at the
first home and fit the straight line through them (the ground truth of Fig. 6.4), then move up,
down, left and right, each followed by home, and measure the markers there; the shape error of
a motion is the mean distance of its markers from the straight line (Table 6.1).

Directions: the robot lies horizontal and "up" is the bending direction of cable 1 alone (its
angle psi_1, 90 degrees in the base frame); down is opposite, left and right are at +-90
degrees. Each motion pulls the cables ``amplitude * (c_i - min c) / (max c - min c)`` with
``c_i = cos(psi_i - direction)``: the canonical bend (one cable at zero) of that direction with
the largest pull on the rail (up = (10, 0, 0), down = (0, 10, 10), right = (5, 0, 10), left =
(5, 10, 0) mm for the thesis robot).

Any :class:`~tendonlab.robots.Robot` with ``measure`` (and ``measure_markers`` for part 2) runs
it: simulated structures, a data twin, or the bench (``bench:URL --tracker natnet:HOST``).
Seeding: a seed ``S`` seeds the robot (``make_robot(SPEC, seed=S)``, as ``--seed S`` does) and
the moves (:func:`moves_generator`, an independent stream of ``S``); :func:`structure_run` is the
run of ``tendonlab repeatability --robot sim:NAME --seed S``, and the report's seed-S rows are it.

The reproduce step (key ``repeatability``) runs it on ``sim:structure1..3``, next to the
thesis's numbers, and on structure 1 through the virtual bench's serial and NatNet paths.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from tendonlab._version import __version__
from tendonlab.data import now_iso
from tendonlab.errors import RobotError, TrackerError
from tendonlab.experiments.repeatability_figures import plot_homing, plot_shapes
from tendonlab.experiments.reproduce import Context, Figure, Row, Step, StepResult
from tendonlab.kinematics.constant_curvature import cable_layout
from tendonlab.metrics import error_stats
from tendonlab.plotting import short_label
from tendonlab.progress import progress_iter
from tendonlab.rails import Rails
from tendonlab.robots import make_robot
from tendonlab.robots.base import Robot
from tendonlab.robots.bench import BenchRobot
from tendonlab.robots.simulated import SimulatedRobot
from tendonlab.virtual.bench import VirtualBench

#: The thesis's numbers (section 6.1): homing errors (mm), the box the homes fit in (mm), Table 6.1.
THESIS = {
    "structure1": {
        "homing": {"mean": 0.62, "max": 1.1, "min": 0.05},
        "box_mm": "1 x 1 x 1",
        "shape": {"up": 5.8915, "down": 4.8787, "left": 5.5428, "right": 5.0262, "average": 5.3348},
        "fig": "Fig. 6.1",
    },
    "structure2": {
        "homing": {"mean": 21.6, "max": 33.2, "min": 11.9},
        "box_mm": "8 x 25 x 30",
        "shape": {"up": 10.1958, "down": 13.4241, "left": 12.8526, "right": 12.7513, "average": 12.3060},
        "fig": "Fig. 6.2",
    },
    "structure3": {
        "homing": {"mean": 30.57, "max": 50.94, "min": 10.19},
        "box_mm": "15 x 50 x 40",
        "shape": {"up": 6.7348, "down": 16.0505, "left": 8.2937, "right": 9.0044, "average": 10.0209},
        "fig": "Fig. 6.3",
    },
}
#: Bending direction of each motion relative to cable 1's angle (rad).
MOTIONS = {"up": 0.0, "down": np.pi, "left": np.pi / 2, "right": -np.pi / 2}


# ------------------------------------------------------------------------------ geometry
def cable_angles(robot: Robot) -> np.ndarray:
    """``(n,)`` rad: a simulated robot's cable angles (its model's layout), else the thesis layout
    (90 deg + 120 deg steps).

    Examples
    --------
    >>> np.degrees(cable_angles(make_robot("sim:structure1", seed=0))).round(1).tolist()
    [90.0, 210.0, 330.0]
    """
    if isinstance(robot, SimulatedRobot):
        return np.asarray(robot.cable_angles, dtype=float)
    return cable_layout(robot.n_cables)


def motion_command(angles: np.ndarray, direction: float, amplitude: float) -> np.ndarray:
    """``(n,)`` mm: the canonical pull bending towards ``direction`` (rad about z), max ``amplitude``.

    Examples
    --------
    Towards cable 1 (90 degrees) and away from it, on the thesis robot's layout:

    >>> angles = np.radians([90.0, 210.0, 330.0])
    >>> motion_command(angles, np.radians(90.0), 10.0).tolist(), motion_command(angles, np.radians(270.0), 10.0).tolist()
    ([10.0, 0.0, 0.0], [0.0, 10.0, 10.0])
    """
    c = np.cos(np.asarray(angles) - direction)
    span = c.max() - c.min()
    return np.round(amplitude * (c - c.min()) / span, 6)


def shape_commands(robot: Robot, amplitude: float | None = None) -> dict[str, np.ndarray]:
    """The four motions of part 2: ``{"up": (n,), "down": ..., "left": ..., "right": ...}`` mm.

    Examples
    --------
    >>> {name: d.tolist() for name, d in shape_commands(make_robot("sim:structure1", seed=0)).items()}
    {'up': [10.0, 0.0, 0.0], 'down': [0.0, 10.0, 10.0], 'left': [5.0, 10.0, 0.0], 'right': [5.0, 0.0, 10.0]}
    """
    amplitude = robot.rails.max_displacement if amplitude is None else float(amplitude)
    if not 0 < amplitude <= robot.rails.max_displacement:
        raise ValueError(f"amplitude {amplitude} mm must be in (0, {robot.rails.max_displacement}] mm (the rail)")
    angles = cable_angles(robot)
    up = angles[0]
    return {name: motion_command(angles, up + offset, amplitude) for name, offset in MOTIONS.items()}


def fit_line(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares line through ``(k, 3)`` points (NaN rows ignored): ``(centroid, unit direction)``.

    Examples
    --------
    Three markers along z, one occluded; the direction points from the first marker to the last:

    >>> centroid, direction = fit_line(np.array([[0.0, 0.0, 10.0], [np.nan, np.nan, np.nan], [0.0, 0.0, 110.0]]))
    >>> centroid.tolist(), np.abs(direction).round(6).tolist(), bool(direction[2] > 0)
    ([0.0, 0.0, 60.0], [0.0, 0.0, 1.0], True)
    >>> fit_line(np.array([[0.0, 0.0, 10.0], [np.nan, np.nan, np.nan]]))
    Traceback (most recent call last):
    ...
    ValueError: a straight line needs at least 2 visible markers, got 1
    """
    p = points[np.isfinite(points).all(axis=1)]
    if len(p) < 2:
        raise ValueError(f"a straight line needs at least 2 visible markers, got {len(p)}")
    centroid = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - centroid)
    direction = vt[0] if vt[0] @ (p[-1] - p[0]) >= 0 else -vt[0]
    return centroid, direction


def line_distances(points: np.ndarray, line: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """``(k,)`` mm: distance of each point from the line (NaN for occluded markers).

    Examples
    --------
    >>> z_axis = (np.zeros(3), np.array([0.0, 0.0, 1.0]))
    >>> line_distances(np.array([[0.0, 0.0, 10.0], [3.0, 4.0, 50.0], [np.nan, np.nan, np.nan]]), z_axis).tolist()
    [0.0, 5.0, nan]
    """
    centroid, direction = line
    rel = points - centroid
    return np.linalg.norm(rel - np.outer(rel @ direction, direction), axis=1)


# ------------------------------------------------------------------------------ part 1
@dataclass
class HomingResult:
    """``first`` ``(3,)`` the first home; ``homes`` ``(N, 3)``; ``actions`` ``(N, n)``; mm.

    Examples
    --------
    >>> result = HomingResult(np.array([0.0, 0.0, 110.0]), np.array([[0.3, 0.4, 110.0], [0.0, 0.0, 111.0]]), np.zeros((2, 3)))
    >>> result.errors.tolist(), result.box.tolist()
    ([0.5, 1.0], [0.3, 0.4, 1.0])
    >>> result.summary()
    {'moves': 2, 'mean_mm': 0.75, 'max_mm': 1.0, 'min_mm': 0.5, 'std_mm': 0.25, 'box_mm': [0.3, 0.4, 1.0]}
    """

    first: np.ndarray
    homes: np.ndarray
    actions: np.ndarray
    robot: str = ""

    @property
    def errors(self) -> np.ndarray:
        """``(N,)`` mm: distance of each home to the first one."""
        return np.linalg.norm(self.homes - self.first, axis=1)

    @property
    def box(self) -> np.ndarray:
        """``(3,)`` mm: the extent of the home points per axis (the thesis's "cube")."""
        pts = np.vstack([self.first, self.homes])
        return pts.max(axis=0) - pts.min(axis=0)

    def summary(self) -> dict:
        """Moves, mean / max / min / std of the homing errors and the box (mm, rounded)."""
        e = self.errors
        stats = error_stats(e)
        return {
            "moves": int(len(e)),
            **{k: round(stats[k], 4) for k in ("mean_mm", "max_mm", "min_mm")},
            "std_mm": round(float(e.std()), 4),
            "box_mm": np.round(self.box, 3).tolist(),
        }


def random_moves(n: int, rails: Rails, rng: np.random.Generator) -> np.ndarray:
    """``(n, n_cables)`` mm: uniform pulls on the rail made canonical (smallest at zero).

    Examples
    --------
    >>> moves = random_moves(4, Rails(3, 10.0), np.random.default_rng(0))
    >>> moves.shape, moves.min(axis=1).tolist(), bool(moves.max() <= 10.0)
    ((4, 3), [0.0, 0.0, 0.0, 0.0], True)
    """
    d = rng.uniform(0.0, rails.max_displacement, (n, rails.n_cables))
    return np.round(d - d.min(axis=1, keepdims=True), 4)


def moves_generator(seed: int | np.random.Generator | None) -> np.random.Generator:
    """The generator of part 1's random moves for ``seed``: an integer ``S`` gives the first child
    of ``numpy.random.SeedSequence(S)``, a stream independent of ``numpy.random.default_rng(S)``,
    which a robot seeded with the same ``S`` (``make_robot(SPEC, seed=S)``, ``--seed S``) draws
    its noise from; a Generator is used as it is; None draws fresh entropy.

    Examples
    --------
    >>> moves_generator(0).uniform() == moves_generator(0).uniform()       # the same on every run
    True
    >>> moves_generator(0).uniform() == np.random.default_rng(0).uniform()  # not the robot's stream
    False
    """
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])


def homing_test(robot: Robot, moves: int = 100, *, seed: int | np.random.Generator | None = 0, progress: bool = False) -> HomingResult:
    """Part 1 on a connected robot (see the module docstring); the moves come from
    :func:`moves_generator` of ``seed``.

    Examples
    --------
    Five random moves on simulated structure 1, each followed by home; the homes ``(5, 3)`` mm
    stay within a millimetre of the first one (the thesis: 0.62 mm mean):

    >>> result = homing_test(make_robot("sim:structure1", seed=0), moves=5, seed=0)
    >>> result.homes.shape, result.actions.shape, bool(result.errors.max() < 1.0)
    ((5, 3), (5, 3), True)
    """
    if int(moves) != moves or moves < 1:
        raise ValueError(f"moves must be a positive integer, got {moves}")
    rng = moves_generator(seed)
    actions = random_moves(int(moves), robot.rails, rng)
    robot.home()
    first = np.asarray(robot.measure(), dtype=float)
    homes = np.empty((len(actions), 3))
    for i in progress_iter(range(len(actions)), desc=f"homing test on {robot.name}", unit="move", enabled=progress):
        robot.move(actions[i])
        robot.home()
        homes[i] = robot.measure()
    return HomingResult(first, homes, actions, robot.name)


# ------------------------------------------------------------------------------ part 2
@dataclass
class ShapeResult:
    """``reference`` ``(k, 3)`` markers at the first home; ``shapes[motion]`` ``(k, 3)`` after it.

    Examples
    --------
    Three markers on the z axis at home; after "up" the middle one sits 2 mm off the line:

    >>> reference = np.array([[0.0, 0.0, 40.0], [0.0, 0.0, 75.0], [0.0, 0.0, 110.0]])
    >>> after_up = np.array([[0.0, 0.0, 40.0], [0.0, 2.0, 75.0], [0.0, 0.0, 110.0]])
    >>> result = ShapeResult(reference, {"up": after_up}, {"up": np.array([10.0, 0.0, 0.0])})
    >>> result.distances("up").round(6).tolist(), result.summary()["average_mm"]
    ([0.0, 2.0, 0.0], 0.6667)
    """

    reference: np.ndarray
    shapes: dict[str, np.ndarray]
    commands: dict[str, np.ndarray]
    robot: str = ""
    line: tuple = field(default=None)

    def __post_init__(self) -> None:
        if self.line is None:
            self.line = fit_line(self.reference)

    def distances(self, motion: str) -> np.ndarray:
        """``(k,)`` mm: distance of each marker after ``motion`` from the straight line (NaN if occluded)."""
        return line_distances(self.shapes[motion], self.line)

    def summary(self) -> dict:
        """Mean and max marker distance per motion, their average, the reference's straightness
        and the occluded markers (mm, rounded)."""
        per = {m: round(float(np.nanmean(self.distances(m))), 4) for m in self.shapes}
        worst = {m: round(float(np.nanmax(self.distances(m))), 4) for m in self.shapes}
        return {
            "mean_distance_mm": per,
            "max_distance_mm": worst,
            "average_mm": round(float(np.mean(list(per.values()))), 4),
            "reference_straightness_mm": round(float(np.nanmean(line_distances(self.reference, self.line))), 4),
            "occluded_markers": int(sum(int((~np.isfinite(s).all(axis=1)).sum()) for s in self.shapes.values())),
        }


def shape_test(robot: Robot, *, amplitude: float | None = None) -> ShapeResult:
    """Part 2 on a connected robot (see the module docstring).

    Examples
    --------
    Six backbone markers ``(6, 3)`` mm of simulated structure 1 at home after each motion:

    >>> result = shape_test(make_robot("sim:structure1", seed=0))
    >>> result.reference.shape, sorted(result.shapes), bool(result.summary()["average_mm"] < 1.0)
    ((6, 3), ['down', 'left', 'right', 'up'], True)
    """
    commands = shape_commands(robot, amplitude)
    robot.home()
    reference = np.asarray(robot.measure_markers(), dtype=float)
    shapes = {}
    for name, command in commands.items():
        robot.move(command)
        robot.home()
        shapes[name] = np.asarray(robot.measure_markers(), dtype=float)
    return ShapeResult(reference, shapes, commands, robot.name)


# ------------------------------------------------------------------------------ runs
#: What to do when a robot cannot measure the backbone for part 2.
NO_SHAPE_HINT = "pass --no-shape (shape=False) to run the homing test (part 1) alone"


def run_experiment(
    make: Callable[[], Robot], *, moves: int = 100, seed: int = 0, shape: bool = True, progress: bool = False,
    amplitude: float | None = None,
) -> tuple[HomingResult, ShapeResult | None]:
    """Both parts, each on a fresh connection from ``make()`` (a fresh simulated robot starts
    straight, as the thesis's structures did when the markers were mounted for part 2). A robot
    that has no backbone markers at all (a data twin, a model) is refused before part 1 when
    ``shape``, with the hint to run part 1 alone.

    Examples
    --------
    >>> homing, shape = run_experiment(lambda: make_robot("sim:structure1", seed=0), moves=5)
    >>> homing.summary()["moves"], shape.reference.shape
    (5, (6, 3))

    A data twin has no backbone markers: part 2 is refused before anything moves:

    >>> from tendonlab.data import Dataset
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> from tendonlab.kinematics.grid import action_grid
    >>> from tendonlab.robots.twin import DataTwin
    >>> actions = action_grid(3, 2.5, 10.0)
    >>> twin = DataTwin(Dataset(actions, ConstantCurvature().forward(actions), {"frame": "base", "max_displacement": 10.0}))
    >>> run_experiment(lambda: twin, moves=5)
    Traceback (most recent call last):
    ...
    tendonlab.errors.RobotError: twin:dataset has no backbone markers for the shape test (part 2): pass --no-shape (shape=False) to run the homing test (part 1) alone
    """
    with make() as robot:
        if shape and type(robot).measure_markers is Robot.measure_markers:
            raise RobotError(f"{robot.name} has no backbone markers for the shape test (part 2): {NO_SHAPE_HINT}")
        homing = homing_test(robot, moves, seed=seed, progress=progress)
    result_shape = None
    if shape:
        with make() as robot:
            try:
                result_shape = shape_test(robot, amplitude=amplitude)
            except (RobotError, TrackerError) as exc:
                if "backbone markers" not in str(exc):
                    raise
                raise type(exc)(f"{exc}: {NO_SHAPE_HINT}") from None
    return homing, result_shape


def run_to_folder(
    make: Callable[[], Robot], out, *, label: str, moves: int = 100, seed: int = 0, shape: bool = True,
    amplitude: float | None = None, progress: bool = False, config: dict | None = None, overwrite: bool = False,
) -> dict:
    """:func:`run_experiment` written to the run folder ``out``: ``results.json`` (summary, every
    home and marker), ``config.json`` (``config``, then the run's settings, version and start
    time), ``homing.png`` and, with ``shape``, ``shapes.png`` (titles name ``label``, e.g. the robot
    SPEC). Refuses a folder that holds a run unless ``overwrite``. Returns the summary (mm) and ``out``.

    Examples
    --------
    Part 1 alone, five moves, in the folder ``run``:

    >>> summary = run_to_folder(lambda: make_robot("sim:structure1", seed=0), "run", label="sim:structure1",
    ...                         moves=5, shape=False)
    >>> homing = summary["homing"]
    >>> homing["moves"], sorted(p.name for p in Path("run").iterdir())
    (5, ['config.json', 'homing.png', 'results.json'])
    >>> run_to_folder(lambda: make_robot("sim:structure1", seed=0), "run", label="sim:structure1", moves=5)
    Traceback (most recent call last):
    ...
    ValueError: run/results.json exists; repeatability refuses to overwrite a run: pass --overwrite, or choose another folder
    """
    out = Path(out)
    if (out / "results.json").exists() and not overwrite:
        raise ValueError(f"{out}/results.json exists; repeatability refuses to overwrite a run: pass --overwrite, or choose another folder")
    homing, result_shape = run_experiment(make, moves=moves, seed=seed, shape=shape, progress=progress, amplitude=amplitude)
    config = {**(config or {}), "seed": seed, "moves": moves, "amplitude_mm": amplitude, "shape": shape,
              "tendonlab": __version__, "started": now_iso()}
    results = {
        "homing": {**homing.summary(), "first_mm": homing.first.tolist(), "homes_mm": homing.homes.tolist(),
                   "actions_mm": homing.actions.tolist(), "errors_mm": homing.errors.tolist()},
    }
    if result_shape is not None:
        results["shape"] = {
            **result_shape.summary(),
            "commands_mm": {k: v.tolist() for k, v in result_shape.commands.items()},
            "reference_mm": np.where(np.isfinite(result_shape.reference), result_shape.reference, None).tolist(),
            "markers_mm": {k: np.where(np.isfinite(v), v, None).tolist() for k, v in result_shape.shapes.items()},
        }
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    label = short_label(label)
    plot_homing([homing], out / "homing.png", title=f"Homing of {label} ({moves} moves, seed {seed})")
    summary = {"homing": homing.summary()}
    if result_shape is not None:
        plot_shapes({label: result_shape}, out / "shapes.png", title=f"Shapes of {label} at home")
        summary["shape"] = {k: v for k, v in results["shape"].items() if k in ("mean_distance_mm", "max_distance_mm", "average_mm")}
    summary["out"] = str(out)
    return summary


def structure_run(name: str, seed: int, moves: int = 100) -> tuple[HomingResult, ShapeResult]:
    """Both parts on the simulated structure ``name`` (``"structure1"``..) exactly as
    ``tendonlab repeatability --robot sim:NAME --seed SEED --moves MOVES`` runs them: each part on
    a fresh ``make_robot("sim:NAME", seed=SEED)``, the moves from :func:`moves_generator` of SEED.
    The report's seed-S rows are this run.

    Examples
    --------
    >>> homing, shape = structure_run("structure1", seed=0, moves=10)
    >>> homing.homes.shape, shape.reference.shape, sorted(shape.shapes)
    ((10, 3), (6, 3), ['down', 'left', 'right', 'up'])
    """
    return run_experiment(lambda: make_robot(f"sim:{name}", seed=seed), moves=moves, seed=seed)


def _bench_run(seed: int, moves: int) -> tuple[HomingResult, ShapeResult, dict]:
    """Structure 1 behind the virtual bench: PLC on TCP (instant motors), tip over NatNet."""
    with VirtualBench("sim:structure1", seed=seed, speed=None, frame_rate=500.0, keep_log=False) as bench:
        homing, shape = run_experiment(lambda: BenchRobot(bench.url, tracker=bench.natnet_spec), moves=moves, seed=seed)
        stats = bench.stats()
    return homing, shape, stats


def _run(ctx: Context) -> StepResult:
    moves = 100
    seeds = [ctx.seed] if ctx.quick else [ctx.seed + k for k in range(5)]
    rows: list[Row] = []
    figs: list[Figure] = []
    metrics: dict = {"moves": moves, "seeds": seeds}
    shapes_first: dict[str, ShapeResult] = {}
    for name, thesis in THESIS.items():
        runs = [structure_run(name, s, moves) for s in seeds]
        homing0, shape0 = runs[0]
        shapes_first[name] = shape0
        h = np.array([[r[0].errors.mean(), r[0].errors.max(), r[0].errors.min()] for r in runs])
        sh = {m: np.array([np.nanmean(r[1].distances(m)) for r in runs]) for m in MOTIONS}
        avg = np.mean([sh[m] for m in MOTIONS], axis=0)
        box = np.mean([r[0].box for r in runs], axis=0)
        metrics[name] = {
            "homing_mean_mm": round(float(h[:, 0].mean()), 3),
            "homing_max_mm": round(float(h[:, 1].mean()), 3),
            "homing_min_mm": round(float(h[:, 2].mean()), 3),
            "homing_mean_std_over_seeds_mm": round(float(h[:, 0].std()), 3),
            "box_mm": np.round(box, 2).tolist(),
            "shape_mm": {m: round(float(v.mean()), 3) for m, v in sh.items()},
            "shape_average_mm": round(float(avg.mean()), 3),
        }
        note = f"mean over seeds {seeds[0]}..{seeds[-1]}" if len(seeds) > 1 else f"seed {seeds[0]}"
        th = thesis["homing"]
        rows += [
            Row(f"{name}: homing error mean", float(h[:, 0].mean()), th["mean"], "mm", note),
            Row(f"{name}: homing error max", float(h[:, 1].mean()), th["max"], "mm", note),
            Row(f"{name}: homing error min", float(h[:, 2].mean()), th["min"], "mm", note),
            Row(f"{name}: box of the homes (x, y, z)", " x ".join(f"{v:.1f}" for v in box), thesis["box_mm"], "mm", "thesis axes unknown"),
        ]
        for m in MOTIONS:
            rows.append(Row(f"{name}: shape after {m} (Table 6.1)", float(sh[m].mean()), thesis["shape"][m], "mm", note))
        rows.append(Row(f"{name}: shape average (Table 6.1)", float(avg.mean()), thesis["shape"]["average"], "mm", note))
        file = f"fig6_{name[-1]}_homing_{name}.png"
        plot_homing([r[0] for r in runs], ctx.path(file), labels=[f"seed {s}" for s in seeds], frame="base frame",
                    title=f"Homing of simulated {name} ({moves} moves, {note})")
        figs.append(Figure(file, f"Homing of simulated {name} ({note}): home points and their distance to the first home; "
                                 f"the mean is the row's {float(h[:, 0].mean()):.3f} mm", thesis["fig"]))
    plot_shapes(shapes_first, ctx.path("fig6_4_shapes_home.png"), title=f"Shapes of the simulated structures at home (seed {seeds[0]})")
    shape_note = f"seed {seeds[0]}" + (f"; the table's shape rows are the mean over seeds {seeds[0]}..{seeds[-1]}" if len(seeds) > 1 else "")
    figs.append(Figure("fig6_4_shapes_home.png", f"Shapes of the simulated structures at home after up, down, left, right ({shape_note})", "Fig. 6.4"))

    # The same experiment through the bench's code path: serial protocol + NatNet, virtual bench.
    started = time.perf_counter()
    homing_b, shape_b, stats = _bench_run(ctx.seed, moves)
    seconds = time.perf_counter() - started
    hb = homing_b.summary()
    metrics["structure1_virtual_bench"] = {**hb, "shape_average_mm": shape_b.summary()["average_mm"], "seconds": round(seconds, 2),
                                           "plc_commands": stats["commands_received"], "natnet_frames": stats["natnet_frames"]}
    rows += [
        Row("structure1 via the virtual bench (serial + NatNet): homing mean", hb["mean_mm"], 0.62, "mm",
            f"seed {ctx.seed}; {seconds:.1f} s, instant motors; varies from run to run with the NatNet stream's timing"),
        Row("structure1 via the virtual bench: shape average", shape_b.summary()["average_mm"], 5.3348, "mm", ""),
    ]
    text = (
        "Each simulated structure homes 100 times after a random canonical move; the error is the distance "
        "of each home to the first one. Then up, down, left and right (each the largest canonical pull of that "
        "direction), each followed by home, with six backbone markers; the shape error is their mean distance "
        "from the straight line fitted to the markers at the first home. The presets' non-idealities were tuned to "
        "the thesis's homing errors, so the homing rows check the tuning; the shape rows are a consequence of it. "
        "The thesis's structure-1 shape error (5.3 mm) is much larger than its own structure-1 homing error at the "
        "tip (0.62 mm): its shape measurement (reflective tape, line fit) had errors of several mm that no "
        "simulated structure reproduces. The last rows run the same experiment on structure 1 behind the virtual "
        "bench, through the PLC protocol over TCP and the NatNet stream."
    )
    return StepResult(metrics, rows, figs, text=text, artifacts={"shapes": shapes_first})


REPRODUCE = Step(key="repeatability", title="Experiment 1: repeatability and homing (section 6.1, Table 6.1)", run=_run)
