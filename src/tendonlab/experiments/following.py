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
    (``"auto"`` for :func:`~tendonlab.trajectories.surface_for` the robot; None for none).
    """
    from tendonlab.trajectories import check_targets, surface_for

    points = getattr(trajectory, "points", trajectory)
    targets = check_targets(points)
    if hasattr(controller, "check_robot"):
        controller.check_robot(robot)
    if isinstance(surface, str):
        if surface != "auto":
            raise ValueError(f"surface must be a ReachableSurface, 'auto' or None, got {surface!r}")
        surface = surface_for(robot)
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
