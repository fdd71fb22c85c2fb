"""Experiment 3: reinforcement-learning control on the model (thesis sections 5.4, 6.3, Figs 6.8-6.9).

The thesis trained a DQN (Algorithm 4) on the constant-curvature model with one fixed target
and ran it greedily from home to each of the 100 points of Algorithm 7's circle (Algorithm 8):
six distinct positions, 54.58 mm mean error. This step does the same with the ``thesis-dqn``
preset, then the improved agent (``goal-sac``: goal-conditioned, continuous incremental actions,
targets across the workspace) on the same circle and on random reachable targets, and, in the
full run, the sim-to-real transfer of the model-trained agent to the simulated structures 2 and
3 (and to the data twin of ``--data``, targets = held-out measured tips).

Reproduce budgets: the full-length presets (600k DQN steps, 30k SAC steps) are measured by
``benchmarks/rl_agents.py`` and ``benchmarks/rl_thesis_dqn.py``; here both are shortened (see
:data:`BUDGETS`) and the report says so.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from tendonlab.control.follow import follow, plot_errors, plot_path
from tendonlab.data import Dataset
from tendonlab.experiments.reproduce import Context, Figure, Row, Step, StepResult
from tendonlab.experiments.workspace_compare import TwinLeaveOut, twin_leaveout
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.reachability import ReachableSurface
from tendonlab.robots import make_robot
from tendonlab.trajectories import circle_from_model, onto_surface

#: Thesis section 6.3: the DQN on the model circle (mm), and its distinct positions.
THESIS = {"mean": 54.58, "max": 88.50, "min": 30.87, "distinct_positions": 6}

#: Training steps and evaluation sizes of the reproduce step.
BUDGETS = {
    "quick": {"dqn_steps": 400, "sac_steps": 1600, "random_targets": 200, "transfer_points": 0},
    "full": {"dqn_steps": 6000, "sac_steps": 20000, "random_targets": 200, "transfer_points": 100},
}
#: ``--quick`` trains a smaller, faster-learning SAC (128x128, lr 3e-3, four gradient steps per
#: batched step, learning from step 200): far from the full preset, but it learns in seconds.
QUICK_SAC = {"net_arch": (128, 128), "hyper": {"learning_rate": 3e-3, "learning_starts": 200, "gradient_steps": 4}}


def circle_targets():
    """Algorithm 7's circle on the nominal model: 100 points (the trajectory of Experiment 3).

    Examples
    --------
    >>> circle = circle_targets()
    >>> circle.points.shape, circle.frame
    ((100, 3), 'base')
    """
    return circle_from_model()


def reachable_circle():
    """Algorithm 7's circle moved onto the model's reachable (canonical) surface point by point.

    Part of the circle lies off the reachable set (see
    :func:`tendonlab.kinematics.reachability.reach_floor`); this is the same
    trajectory with each point replaced by its nearest reachable point
    (:func:`tendonlab.trajectories.onto_surface`), so it measures the controller, not the circle.

    Examples
    --------
    >>> from tendonlab.kinematics.reachability import reach_floor
    >>> moved = reachable_circle()
    >>> moved.points.shape, bool(reach_floor(ConstantCurvature(), moved.points).max() < 1e-3)
    ((100, 3), True)
    """
    return onto_surface(circle_targets(), ReachableSurface.from_model(ConstantCurvature()))


def random_targets(n: int, seed: int = 20_261_213) -> np.ndarray:
    """``n`` random reachable targets of the nominal model, from a generator no training uses.

    Examples
    --------
    >>> targets = random_targets(5)                  # (5, 3) mm, base frame
    >>> targets.shape, bool(np.array_equal(targets, random_targets(5)))
    ((5, 3), True)
    """
    from tendonlab.control.rl.targets import ReachableTargets  # lazy: gymnasium

    return ReachableTargets(ConstantCurvature()).sample(np.random.default_rng(seed), n)


def heldout_twin(data, *, fraction: float = 0.9, seed: int = 0, targets: int = 200, data_format=None):
    """A data twin built on ``fraction`` of a measured dataset, and targets from the rest.

    The split is the report's one leave-out split
    (:func:`~tendonlab.experiments.workspace_compare.twin_leaveout` with ``1 - fraction`` held
    out); ``targets`` of the held-out rows, drawn with ``seed + 1``. They are measured tips the
    twin never saw: reachable by the real robot, and the honest test of control on the twin
    (they sit off the twin's surface by its interpolation error and the measurement noise, which
    bounds what any controller can reach). Returns ``(twin, held, floor)``: the twin, the target
    rows (a Dataset) and the twin's own leave-out error ``(targets,)`` mm at them.

    Examples
    --------
    A grid dataset of the nominal model (61 canonical actions) saved here; 3 held-out targets:

    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)
    >>> Dataset(actions, ConstantCurvature().forward(actions), {"frame": "base", "max_displacement": 10.0}).save("grid.csv")
    >>> twin, held, floor = heldout_twin("grid.csv", targets=3)
    >>> type(twin).__name__, held.tips.shape, floor.shape
    ('DataTwin', (3, 3), (3,))
    """
    leaveout = twin_leaveout(Dataset.load(data, format=data_format), fraction=round(1.0 - fraction, 12), seed=seed)
    if leaveout is None:
        raise ValueError(f"{data}: not a grid dataset; a data twin needs one")
    return _targets_of(leaveout, targets, seed)


def _targets_of(leaveout: TwinLeaveOut, targets: int, seed: int):
    rest = leaveout.held
    pick = np.sort(np.random.default_rng(seed + 1).choice(len(rest), size=min(targets, len(rest)), replace=False))
    return leaveout.twin, rest.subset(pick), leaveout.errors[pick]


def distinct_positions(tips: np.ndarray, decimals: int = 3) -> int:
    """How many distinct final positions among tips ``(N, 3)`` mm, rounded to ``decimals`` places of mm (3: 1 um).

    Examples
    --------
    >>> distinct_positions(np.array([[0.0, 0.0, 110.0], [0.0, 0.0, 110.0001], [1.0, 0.0, 109.0]]))
    2
    """
    return int(len(np.unique(np.round(tips, decimals), axis=0)))


def _flat(summary: dict) -> dict:
    """A follow summary with its *measured* error statistics at the top (the step's rows report
    what the tracker saw; on the noise-free model it is also the true error)."""
    return {**summary, **summary["measured_error"]}


def _run(ctx: Context) -> StepResult:
    from tendonlab.control.rl.agents import get_preset  # lazy: gymnasium
    from tendonlab.control.rl.controller import AgentController  # lazy: gymnasium
    from tendonlab.control.rl.evaluation import plot_learning_curve  # lazy: gymnasium
    from tendonlab.control.rl.training import train_agent  # lazy: stable_baselines3

    budget = BUDGETS["quick" if ctx.quick else "full"]
    out = ctx.path("rl")
    out.mkdir(parents=True, exist_ok=True)
    circle = circle_targets()
    metrics: dict = {"budgets": budget}
    rows: list[Row] = []
    figs: list[Figure] = []

    # ---- the thesis's DQN, shortened -----------------------------------------------------
    started = time.perf_counter()
    dqn, dqn_episodes = train_agent("thesis-dqn", timesteps=budget["dqn_steps"], seed=ctx.seed, progress=ctx.progress)
    dqn_train_s = time.perf_counter() - started
    plot_learning_curve(dqn_episodes, out / "thesis_dqn_learning.png", title="thesis-dqn (shortened)")
    dqn_ctrl = AgentController(dqn, name="thesis-dqn")
    res = follow(dqn_ctrl, dqn_ctrl.model, circle)  # batched on the noise-free model (Algorithm 8)
    plot_path(res, ctx.path("fig6_8_dqn_circle.png"), title="Thesis DQN on the model circle", frame="base frame")
    plot_errors(res, ctx.path("fig6_9_dqn_errors.png"), title="Thesis DQN: error per circle point")
    s = _flat(res.summary(steps=True))
    metrics["thesis_dqn"] = {
        "train_steps": dqn.summary["timesteps"],
        "train_episodes": dqn.summary["episodes"],
        "train_wall_s": round(dqn_train_s, 2),
        "circle": {k: s[k] for k in ("mean_mm", "max_mm", "min_mm", "median_mm", "steps_mean")},
        "distinct_positions": distinct_positions(res.tips),
    }
    note = f"shortened: {dqn.summary['timesteps']:,} of 600,000 steps"
    rows += [
        Row("thesis DQN, circle mean error", s["mean_mm"], THESIS["mean"], "mm", note),
        Row("thesis DQN, circle max error", s["max_mm"], THESIS["max"], "mm", note),
        Row("thesis DQN, circle min error", s["min_mm"], THESIS["min"], "mm", note),
        Row("thesis DQN, distinct final positions", distinct_positions(res.tips), THESIS["distinct_positions"], "", note),
    ]
    figs += [
        Figure("fig6_8_dqn_circle.png", "Thesis DQN (Algorithm 4, shortened) from home to each circle point (Algorithm 8)", "Fig. 6.8"),
        Figure("fig6_9_dqn_errors.png", "Thesis DQN: error per circle point", "Fig. 6.9"),
        Figure("rl/thesis_dqn_learning.png", "Thesis DQN learning curve (one fixed target)"),
    ]

    # ---- the improved agent ---------------------------------------------------------------
    started = time.perf_counter()
    sac_preset = get_preset("goal-sac")
    if ctx.quick:
        sac_preset = replace(sac_preset, net_arch=QUICK_SAC["net_arch"], hyper={**sac_preset.hyper, **QUICK_SAC["hyper"]})
    sac, sac_episodes = train_agent(sac_preset, timesteps=budget["sac_steps"], seed=ctx.seed, progress=ctx.progress)
    sac_train_s = time.perf_counter() - started
    plot_learning_curve(sac_episodes, out / "goal_sac_learning.png", title="goal-sac (shortened)")
    sac_ctrl = AgentController(sac, name="goal-sac")
    res = follow(sac_ctrl, sac_ctrl.model, circle)
    plot_path(res, ctx.path("fig6_8_sac_circle.png"), title="Improved agent (goal-sac) on the model circle", frame="base frame")
    plot_errors(res, ctx.path("fig6_9_sac_errors.png"), title="Improved agent: error per circle point")
    s = _flat(res.summary(steps=True))
    rnd = follow(sac_ctrl, sac_ctrl.model, random_targets(budget["random_targets"]))
    r = _flat(rnd.summary(steps=True))
    within = float(np.mean(rnd.measured_errors < 0.5))
    on_surface = reachable_circle()
    onto = _flat(follow(sac_ctrl, sac_ctrl.model, on_surface).summary(steps=True))
    floor = float(on_surface.metadata["projection_mean_mm"])
    metrics["goal_sac"] = {
        "train_steps": sac.summary["timesteps"],
        "train_wall_s": round(sac_train_s, 2),
        "circle": {k: s[k] for k in ("mean_mm", "max_mm", "min_mm", "median_mm", "steps_mean", "steps_max")},
        "random": {k: r[k] for k in ("points", "mean_mm", "max_mm", "median_mm", "steps_mean", "steps_max")},
        "random_within_0.5mm": within,
        "circle_on_surface": {k: onto[k] for k in ("mean_mm", "max_mm", "steps_mean")},
        "circle_off_surface_mean_mm": floor,
    }
    note = f"shortened: {sac.summary['timesteps']:,} of 30,000 steps, {sac_train_s:.0f} s" + (", 128x128 quick variant" if ctx.quick else "")
    rows += [
        Row("improved agent, circle mean error", s["mean_mm"], "", "mm", note),
        Row("improved agent, circle max error", s["max_mm"], "", "mm", note),
        Row("  circle points' distance to the reachable surface (floor)", floor, "", "mm", "part of Algorithm 7's circle is unreachable"),
        # No controller beats the floor, so the target is on the error above it.
        Row("improved agent, circle mean error above the floor", s["mean_mm"] - floor, "", "mm", note, target=("<=", 0.10)),
        Row("improved agent, circle moved onto the reachable surface, mean error", onto["mean_mm"], "", "mm", note, target=("<=", 0.10)),
        Row(f"improved agent, {r['points']} random targets mean error", r["mean_mm"], "", "mm", note, target=("<=", 0.10)),
        Row(f"improved agent, {r['points']} random targets within 0.5 mm", 100 * within, "", "%", note, target=(">=", 99)),
        Row("improved agent, steps per target (mean / max)", f"{r['steps_mean']:.1f} / {r['steps_max']}", "", "", "budget 200 steps"),
    ]
    figs += [
        Figure("fig6_8_sac_circle.png", "Improved agent (goal-sac) from home to each circle point", "Fig. 6.8"),
        Figure("fig6_9_sac_errors.png", "Improved agent: error per circle point", "Fig. 6.9"),
        Figure("rl/goal_sac_learning.png", "Improved agent learning curve (random reachable targets)"),
    ]

    # ---- sim-to-real transfer (full run) ----------------------------------------------------
    if budget["transfer_points"]:
        metrics["transfer"] = {}
        for name in ("structure2", "structure3"):
            robot = make_robot(f"sim:{name}", seed=ctx.seed)
            res = follow(sac_ctrl, robot, circle)
            s = _flat(res.summary(steps=True))
            metrics["transfer"][name] = {k: s[k] for k in ("mean_mm", "max_mm", "min_mm", "steps_mean")}
            rows.append(Row(f"improved agent on sim:{name}, circle mean error (measured)", s["mean_mm"], "", "mm", "trained on the model only; noisy tracker"))
        # The twin of --data and its one leave-out split, from Experiment 2.
        leaveout = ctx.artifact("workspace_compare", "twin_leaveout") if ctx.data is not None else None
        if ctx.data is not None and leaveout is None:
            rows.append(Row("improved agent on the data twin", "not run", "", "", "the data is not a grid dataset: no data twin"))
        elif leaveout is not None:
            twin, held, floor = _targets_of(leaveout, budget["transfer_points"], ctx.seed)
            ctrl = AgentController(sac, name="goal-sac")
            res = follow(ctrl, twin, held.tips)
            fit = ctrl.frame_for(twin)
            s = _flat(res.summary(steps=True))
            metrics["transfer"]["twin"] = {
                **{k: s[k] for k in ("mean_mm", "max_mm", "median_mm", "steps_mean")},
                "leave_out_floor_at_targets_mean_mm": float(floor.mean()),
                "twin_leaveout_mean_mm": float(leaveout.errors.mean()),
                "frame": fit.to_dict() if fit is not None else None,
            }
            rows.append(Row(f"improved agent on the data twin, {len(held)} held-out measured tips, mean error", s["mean_mm"], "", "mm",
                            f"the twin's leave-out error (Experiment 2) is {leaveout.errors.mean():.3f} mm", target=("<=", 0.3)))
    text = (
        "The thesis's DQN is Algorithm 4 on the thesis MDP (state = target - tip, 12 actions of "
        "+/-0.1 and +/-0.2 mm, reward eq. 4.6-4.8, one training target), trained here for a "
        "shortened run; the full 1500-episode run is in `benchmarks/rl_thesis_dqn.py` and "
        "docs/results-rl.md. It knows one target: its state says how far away the target is, not "
        "which target it is, so Algorithm 8 on other points replays the one trajectory it knows. "
        "The improved agent observes the error at two scales and its own displacements, acts with "
        "continuous increments that shrink near the target, and trains on targets across the "
        "workspace."
    )
    return StepResult(metrics, rows, figs, text=text)


REPRODUCE = Step(
    key="rl_following",
    title="Experiment 3: RL control on the model (sections 5.4, 6.3, Figs 6.8-6.9)",
    run=_run,
    needs=("workspace_compare",),  # the data twin of --data and its one leave-out split
)
