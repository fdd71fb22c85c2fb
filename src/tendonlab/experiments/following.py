"""Experiment 4: following a trajectory (thesis Algorithm 9, sections 5.5 and 6.4, Figs 6.10-6.15).

:func:`follow` drives any :class:`~tendonlab.control.Controller` on any
:class:`~tendonlab.robots.Robot` through a trajectory: for each target it homes the robot,
measures home, lets the controller reach the target (``controller.reach``: one command for an
open-loop controller, several for feedback or an agent) and records every command and the final
measured tip. :class:`FollowResult` gives the errors (to the target, to its reachable projection,
per axis), a JSON form and the thesis's plots.

The reproduce step (key ``sl_following``, order 50) trains the inverse model on the simulated
structure-1 dataset and follows a model circle on structures 1, 2 and 3 (the latter two with the
structure-1 model, as the thesis did; plus fine-tuning on a small dataset of each), and with
``--data`` the data circle on the real-data twin.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tendonlab.experiments.reproduce import Context, Figure, Row, Step, StepResult

#: The thesis's results of Experiment 4 (section 6.4), mm.
THESIS = {
    "structure1": {"mean": 5.37, "max": 7.3, "min": 2.91, "figs": ("Fig. 6.10", "Fig. 6.11")},
    "structure2": {"mean": 20.15, "max": 27.02, "min": 14.35, "figs": ("Fig. 6.12", "Fig. 6.13")},
    "structure3": {"mean": 13.74, "max": 18.96, "min": 7.72, "figs": ("Fig. 6.14", "Fig. 6.15")},
}


@dataclass
class FollowResult:
    """What one following run gives: ``targets`` ``(N, 3)``, ``tips`` ``(N, 3)``, ``home_tips``
    ``(N, 3)``, ``commands`` (a list of ``(k_i, n)`` arrays: every command sent for target i),
    ``projections`` ``(N, 3)`` (the nearest reachable point of each target) or None, all mm."""

    targets: np.ndarray
    tips: np.ndarray
    home_tips: np.ndarray
    commands: list[np.ndarray]
    projections: np.ndarray | None = None
    controller: str = ""
    robot: str = ""
    seconds: float = 0.0
    metadata: dict = field(default_factory=dict)

    @property
    def errors(self) -> np.ndarray:
        """``(N,)`` mm: Euclidean distance of the final tip to its target (the thesis's error)."""
        return np.linalg.norm(self.tips - self.targets, axis=1)

    @property
    def floor(self) -> np.ndarray | None:
        """``(N,)`` mm: distance of each target to the reachable workspace (no controller beats it)."""
        if self.projections is None:
            return None
        return np.linalg.norm(self.projections - self.targets, axis=1)

    @property
    def errors_to_reachable(self) -> np.ndarray | None:
        """``(N,)`` mm: distance of the final tip to the target's reachable projection."""
        if self.projections is None:
            return None
        return np.linalg.norm(self.tips - self.projections, axis=1)

    def summary(self) -> dict:
        e = self.errors
        out = {
            "controller": self.controller,
            "robot": self.robot,
            "points": int(len(e)),
            "mean_mm": float(e.mean()),
            "max_mm": float(e.max()),
            "min_mm": float(e.min()),
            "median_mm": float(np.median(e)),
            "per_axis_mean_abs_mm": dict(zip("xyz", np.abs(self.tips - self.targets).mean(axis=0).tolist())),
            "per_axis_max_abs_mm": dict(zip("xyz", np.abs(self.tips - self.targets).max(axis=0).tolist())),
            "moves_per_point_mean": float(np.mean([len(c) for c in self.commands])),
            "seconds": round(self.seconds, 3),
        }
        if self.projections is not None:
            r, f = self.errors_to_reachable, self.floor
            out.update(
                {
                    "reachable_mean_mm": float(r.mean()),
                    "reachable_max_mm": float(r.max()),
                    "reachable_min_mm": float(r.min()),
                    "floor_mean_mm": float(f.mean()),
                    "floor_max_mm": float(f.max()),
                    "mean_above_floor_mm": float(e.mean() - f.mean()),
                }
            )
        return {**out, **self.metadata}

    def to_json(self) -> dict:
        """The summary and, per point, the target, every command sent and the final measured tip."""
        points = []
        for i in range(len(self.targets)):
            p = {
                "target": self.targets[i].tolist(),
                "commands": self.commands[i].tolist(),
                "tip": self.tips[i].tolist(),
                "home_tip": self.home_tips[i].tolist(),
                "error_mm": float(self.errors[i]),
            }
            if self.projections is not None:
                p["reachable_target"] = self.projections[i].tolist()
                p["floor_mm"] = float(self.floor[i])
            points.append(p)
        return {"summary": self.summary(), "points": points}

    def save(self, out) -> dict:
        """Write ``follow.csv`` (per point), ``summary.json`` and the two plots to ``out``."""
        import json

        from tendonlab.data.tables import write_table

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        n = self.commands[0].shape[1] if self.commands else 3
        final = np.array([c[-1] for c in self.commands])
        cols = ["tx", "ty", "tz", "x", "y", "z"] + [f"d{i + 1}" for i in range(n)] + ["moves", "error_mm"]
        values = [self.targets, self.tips, final, np.array([[len(c)] for c in self.commands]), self.errors[:, None]]
        if self.projections is not None:
            cols += ["px", "py", "pz", "floor_mm"]
            values += [self.projections, self.floor[:, None]]
        write_table(out / "follow.csv", np.column_stack(values), cols)
        (out / "summary.json").write_text(json.dumps(self.summary(), indent=2) + "\n")
        (out / "points.json").write_text(json.dumps(self.to_json()["points"]) + "\n")
        plot_path(self, out / "path.png")
        plot_errors(self, out / "errors.png")
        return self.summary()


def follow(controller, robot, trajectory, *, surface=None, progress: bool = False, home: bool = True) -> FollowResult:
    """Follow ``trajectory`` (a :class:`~tendonlab.trajectories.Trajectory` or ``(N, 3)`` mm).

    For each target (Algorithm 9): ``robot.home()``, measure home, ``controller.reach(robot,
    target)`` (every command goes through ``Robot.move``), keep the commands and final tip.
    ``surface``: a :class:`~tendonlab.trajectories.ReachableSurface` to judge the targets against
    (``"auto"`` for the robot's ``reachable_surface()``; None for none).
    """
    from tendonlab.kinematics.reachability import check_targets

    points = getattr(trajectory, "points", trajectory)
    targets = check_targets(points)
    if hasattr(controller, "check_robot"):
        controller.check_robot(robot)
    if isinstance(surface, str):
        if surface != "auto":
            raise ValueError(f"surface must be a ReachableSurface, 'auto' or None, got {surface!r}")
        surface = robot.reachable_surface()
    tips = np.empty_like(targets)
    homes = np.empty_like(targets)
    commands: list[np.ndarray] = []
    iterator = range(len(targets))
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=f"follow on {robot.name}", unit="pt")
    started = time.perf_counter()
    for i in iterator:
        if home:
            robot.home()
        homes[i] = robot.measure()
        reach = controller.reach(robot, targets[i])
        commands.append(np.atleast_2d(np.asarray(reach.commands, dtype=float)))
        tips[i] = reach.tip
    seconds = time.perf_counter() - started
    if home:
        robot.home()
    projections = surface.project(targets) if surface is not None else None
    meta = {}
    if hasattr(trajectory, "metadata"):
        meta["trajectory"] = {k: v for k, v in trajectory.metadata.items() if k in ("kind", "source", "centre_mm", "radius_mm", "points", "height_mm", "plane_below_top_mm")}
    return FollowResult(
        targets, tips, homes, commands, projections,
        controller=getattr(controller, "name", type(controller).__name__),
        robot=getattr(robot, "name", type(robot).__name__),
        seconds=seconds, metadata=meta,
    )


# ------------------------------------------------------------------------------------- plots
def plot_path(result: FollowResult, path, title: str | None = None) -> Path:
    """3-D path of the measured tips against the target trajectory (Figs 6.10, 6.12, 6.14)."""
    from tendonlab.plotting import new_figure, save

    fig = new_figure((6.4, 5.6))
    ax = fig.add_subplot(projection="3d")
    t, m = result.targets, result.tips
    ax.plot(*np.vstack([t, t[:1]]).T, "-", color="tab:blue", lw=1.2, label="target")
    ax.plot(*m.T, "o", color="tab:red", ms=2.5, label="measured tip")
    if result.projections is not None and result.floor.max() > 1e-6:
        ax.plot(*result.projections.T, ".", color="tab:green", ms=1.5, label="reachable target")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.set_title(title or f"{result.controller} on {result.robot}")
    ax.legend(loc="upper left")
    return save(fig, path)


def plot_errors(result: FollowResult, path, title: str | None = None) -> Path:
    """Error per trajectory point, with mean/max/min (Figs 6.11, 6.13, 6.15), and the floor."""
    from tendonlab.plotting import new_figure, save

    fig = new_figure((6.4, 3.8))
    ax = fig.add_subplot()
    e = result.errors
    k = np.arange(1, len(e) + 1)
    ax.plot(k, e, "-o", ms=2.5, lw=1, label=f"error to target (mean {e.mean():.2f}, max {e.max():.2f}, min {e.min():.2f} mm)")
    if result.projections is not None:
        ax.plot(k, result.errors_to_reachable, "-", lw=1, label=f"error to reachable target (mean {result.errors_to_reachable.mean():.2f} mm)")
        ax.plot(k, result.floor, ":", lw=1, color="gray", label=f"reachability floor (mean {result.floor.mean():.2f} mm)")
    ax.axhline(e.mean(), color="tab:blue", lw=0.6, ls="--")
    ax.set_xlabel("trajectory point")
    ax.set_ylabel("error [mm]")
    ax.set_title(title or f"Following error, {result.controller} on {result.robot}")
    ax.legend(fontsize=7)
    return save(fig, path)


# ------------------------------------------------------------------------------ reproduce
def _structure1_dataset(ctx: Context):
    """The simulated structure-1 dataset of the collection step (a prerequisite of this step)."""
    return ctx.artifact("dataset_collection", "dataset")


def _small_dataset(spec: str, seed: int, step: float):
    from tendonlab.control.collect import run_actions
    from tendonlab.data import Dataset
    from tendonlab.kinematics.grid import action_grid
    from tendonlab.robots import make_robot

    actions = action_grid(3, step, 10.0)
    with make_robot(spec, seed=seed + 101) as robot:
        tips = run_actions(robot, actions)
    return Dataset(actions, tips, {"robot": spec, "frame": "base"})


def _figures(ctx, result, stem: str, title: str, thesis_figs: tuple[str, str] | None):
    plot_path(result, ctx.path(f"{stem}_path.png"), title=f"{title}: path")
    plot_errors(result, ctx.path(f"{stem}_errors.png"), title=f"{title}: error per point")
    return [
        Figure(f"{stem}_path.png", f"{title}: measured tips against the target circle", thesis_figs[0] if thesis_figs else ""),
        Figure(f"{stem}_errors.png", f"{title}: error per trajectory point", thesis_figs[1] if thesis_figs else ""),
    ]


def run_step(ctx: Context) -> StepResult:
    from dataclasses import replace

    from tendonlab.control.feedback import FeedbackController
    from tendonlab.control.learned.config import PRESETS
    from tendonlab.control.learned.controller import SupervisedController
    from tendonlab.control.learned.training import train_supervised
    from tendonlab.robots import make_robot
    from tendonlab.trajectories import data_circle, onto_surface

    metrics: dict = {}
    rows: list[Row] = []
    figures: list[Figure] = []
    config = PRESETS["fast" if ctx.quick else "default"]
    config = replace(config, seed=ctx.seed)

    # ------------------------------------------------------------- simulated structures
    dataset = _structure1_dataset(ctx)
    trained = train_supervised(dataset, config, progress=False)
    model = trained.model
    metrics["sim_train_seconds"] = round(trained.seconds, 2)
    metrics["sim_train_rows"] = model.metadata["train_rows"]
    controller = SupervisedController(model, name="model (sim structure 1)", max_distance=None)
    circle = data_circle(dataset, points=100 if not ctx.quick else 50)
    metrics["circle"] = {k: circle.metadata[k] for k in ("axis", "height_mm", "centre_mm", "radius_mm", "points")}
    fine_step = 1.0 if ctx.quick else 0.5
    for structure in ("structure1", "structure2", "structure3"):
        spec = f"sim:{structure}"
        with make_robot(spec, seed=ctx.seed) as robot:
            res = follow(controller, robot, circle, surface="auto")
            fb = follow(FeedbackController(controller, model.jacobian, 3), robot, circle, surface="auto")
        entry = {"open_loop": res.summary(), "feedback3": fb.summary()}
        thesis = THESIS[structure]
        label = f"sim {structure}"
        rows += [
            Row(f"{label}: mean error, open loop", res.errors.mean(), thesis["mean"], "mm", "model trained on structure 1"),
            Row(f"{label}: max / min error, open loop", f"{res.errors.max():.2f} / {res.errors.min():.2f}", f"{thesis['max']} / {thesis['min']}", "mm"),
            Row(f"{label}: mean error, --feedback 3", fb.errors.mean(), "", "mm", "thesis future work"),
            Row(f"{label}: reachability floor of the circle (mean)", res.floor.mean(), "", "mm", "distance of the targets to the model surface"),
        ]
        figures += _figures(ctx, res, f"sl_{structure}", f"SL model on simulated {structure}", thesis["figs"])
        if structure != "structure1":
            small = _small_dataset(spec, ctx.seed, fine_step)
            tuned = train_supervised(small, replace(config, inverse_epochs=max(5, config.inverse_epochs // 2), ridge=1e-3, val_fraction=0.0), init=model).model
            tuned_ctrl = SupervisedController(tuned, name=f"fine-tuned on {structure}", max_distance=None)
            with make_robot(spec, seed=ctx.seed) as robot:
                ft = follow(tuned_ctrl, robot, circle, surface="auto")
            entry["fine_tuned"] = {**ft.summary(), "fine_tune_rows": len(small)}
            rows.append(Row(f"{label}: mean error after fine-tuning on {len(small)} rows", ft.errors.mean(), "", "mm", f"{fine_step:g} mm grid"))
        metrics[f"sim_{structure}"] = entry

    # ----------------------------------------------------------------- real data twin
    if ctx.data is not None:
        from tendonlab.data import Dataset
        from tendonlab.robots.twin import DataTwin

        data = Dataset.load(ctx.data, format=ctx.data_format)
        train_set, test_set = data.split(0.9, seed=ctx.seed)
        real = train_supervised(train_set, config, progress=False, validation=test_set)
        twin = DataTwin(data)
        real_ctrl = SupervisedController(real.model, name="model (measured data)", max_distance=None)
        test = test_set.subset(np.arange(min(len(test_set), 500 if ctx.quick else 2000)))
        held = np.linalg.norm(twin.predict(real.model.inverse(test.tips)) - test.tips, axis=1)
        surface = twin.reachable_surface()
        thesis_circle = data_circle(data)
        on_surface = onto_surface(thesis_circle, surface)
        res = follow(real_ctrl, twin, thesis_circle, surface=surface)
        res_on = follow(real_ctrl, twin, on_surface, surface=surface)
        fb_on = follow(FeedbackController(real_ctrl, real.model.jacobian, 3), twin, on_surface, surface=surface)
        metrics["twin"] = {
            "train_seconds": round(real.seconds, 2),
            "train_rows": len(train_set),
            "heldout_rows": len(test),
            "heldout_tip_error_mean_mm": float(held.mean()),
            "heldout_tip_error_median_mm": float(np.median(held)),
            "thesis_circle": res.summary(),
            "surface_circle_open_loop": res_on.summary(),
            "surface_circle_feedback3": fb_on.summary(),
        }
        rows += [
            Row("data twin: held-out measured targets, mean tip error", held.mean(), "", "mm", "target <= 0.25"),
            Row("data twin: thesis-style circle, mean error", res.errors.mean(), THESIS["structure1"]["mean"], "mm", f"floor {res.floor.mean():.2f} mm"),
            Row("data twin: thesis-style circle, mean above its floor", res.errors.mean() - res.floor.mean(), "", "mm", "target <= 0.3"),
            Row("data twin: circle on the reachable surface, open loop", res_on.errors.mean(), "", "mm", "target <= 0.20"),
            Row("data twin: circle on the reachable surface, --feedback 3", fb_on.errors.mean(), "", "mm", "target <= 0.10"),
        ]
        figures += _figures(ctx, res, "sl_twin", "SL model on the data twin (structure 1)", THESIS["structure1"]["figs"])
    text = (
        "The inverse model is trained on the simulated structure-1 dataset and follows the section-5.5 "
        "circle made from that dataset on all three simulated structures (structures 2 and 3 with the "
        "structure-1 model, as the thesis; then fine-tuned on a small grid of each). Simulated structures "
        "are settings, not measurements. With --data, the model trained on 90 % of the measured rows follows "
        "the thesis-style circle and the same circle moved onto the twin's reachable surface."
    )
    return StepResult(metrics, rows, figures, text=text)


REPRODUCE = Step(
    key="sl_following",
    title="Experiment 4: trajectory following with the supervised model (sections 5.5, 6.4)",
    run=run_step,
    needs=("dataset_collection",),
)
