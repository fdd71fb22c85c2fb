"""Evaluation of an agent on a robot, and the figures of a training run (learning curves).

:func:`evaluate` is :func:`tendonlab.control.follow.follow` without homing (the agent starts
from home by itself); :class:`ReachResults` summarises it as the training report prints it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tendonlab.control.follow import FollowResult, follow
from tendonlab.metrics import error_stats
from tendonlab.plotting import COLOURS, new_figure, running_mean, save, short_label, styled


@dataclass
class ReachResults:
    """The training report's view of a :func:`~tendonlab.control.follow.follow` run of an agent:
    per target the final measured tip, the true tip when the robot has one (simulated), the
    commands sent and the steps used (refused steps included), all from ``result`` (mm).

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, follow, make_controller, make_robot
    >>> targets = ConstantCurvature().forward(np.array([[2.0, 0, 0], [0, 2.0, 0]]))   # (2, 3) mm
    >>> results = ReachResults.from_follow(follow(make_controller("cc"), make_robot("cc"), targets))
    >>> results.tips.shape, results.steps, np.round(results.errors, 6)
    ((2, 3), array([1, 1]), array([0., 0.]))
    >>> summary = results.summary()
    >>> summary["targets"], summary["within_0.5mm"], summary["distinct_final_commands"]
    (2, 1.0, 2)
    """

    result: FollowResult

    @classmethod
    def from_follow(cls, result: FollowResult) -> "ReachResults":
        """The report of a :func:`~tendonlab.control.follow.follow` run."""
        return cls(result)

    @property
    def targets(self) -> np.ndarray:
        """Targets ``(N, 3)`` mm."""
        return self.result.targets

    @property
    def tips(self) -> np.ndarray:
        """Final measured tips ``(N, 3)`` mm."""
        return self.result.tips

    @property
    def true_tips(self) -> np.ndarray | None:
        """Final noise-free tips ``(N, 3)`` mm, or None for robots without a ground truth."""
        return self.result.true_tips

    @property
    def commands(self) -> list[np.ndarray]:
        """Every command sent per target, ``(k_i, n)`` mm each."""
        return self.result.commands

    @property
    def steps(self) -> np.ndarray:
        """Steps used per target ``(N,)``."""
        return self.result.steps

    @property
    def errors(self) -> np.ndarray:
        """Distance ``(N,)`` mm of the final *measured* tip to each target."""
        return self.result.measured_errors

    @property
    def true_errors(self) -> np.ndarray | None:
        """Distance ``(N,)`` mm of the final noise-free tip to each target (None without one)."""
        return self.result.true_errors

    def summary(self, tolerance_mm: float = 0.5) -> dict:
        """Error statistics (mm, with p99 and the fraction within ``tolerance_mm``), steps, the
        number of distinct final commands, and the same statistics of the true tips if known."""
        out = {"targets": int(len(self.targets)), **error_stats(self.errors, quantiles=(0.99,), within=(tolerance_mm,))}
        out["steps_mean"] = float(self.steps.mean())
        out["steps_max"] = int(self.steps.max())
        out["distinct_final_commands"] = int(len(np.unique(np.round(np.array([c[-1] if len(c) else np.zeros(3) for c in self.commands]), 6), axis=0)))
        if self.true_tips is not None:
            out["true"] = error_stats(self.true_errors, quantiles=(0.99,), within=(tolerance_mm,))
        return out


def evaluate(controller, robot, targets, *, progress: bool = False, desc: str = "reach") -> ReachResults:
    """``controller.reach`` on ``robot`` for each target ``(N, 3)`` mm, in order, without homing
    in between (:func:`~tendonlab.control.follow.follow` with ``continuous=True``); ``desc`` labels
    the progress bar.

    Examples
    --------
    >>> from dataclasses import replace
    >>> from tendonlab.control.rl.agents import get_preset
    >>> from tendonlab.control.rl.training import train_agent
    >>> preset = get_preset("goal-sac")
    >>> tiny = replace(preset, net_arch=(16, 16), n_envs=2, hyper={**preset.hyper, "learning_starts": 1000, "buffer_size": 1000})
    >>> agent, episodes = train_agent(tiny, timesteps=16, progress=False)   # 16 steps: an untrained policy, fast
    >>> from tendonlab import ConstantCurvature, make_robot
    >>> from tendonlab.control.rl.controller import AgentController
    >>> targets = ConstantCurvature().forward(np.array([[2.0, 0, 0], [0, 2.0, 0]]))   # (2, 3) mm
    >>> results = evaluate(AgentController(agent, budget=5), make_robot("cc"), targets)
    >>> results.errors.shape, results.steps                            # final error (N,) mm; steps used
    ((2,), array([5, 5]))
    """
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    return ReachResults.from_follow(follow(controller, robot, targets, progress=desc if progress else False, continuous=True))


@styled
def plot_learning_curve(episodes, path, *, title: str = "Training", windows: int = 40) -> None:
    """Episode return and final distance (log scale) over training steps: every episode as a
    dot and the running mean over ``windows`` equal windows of steps
    (:func:`~tendonlab.plotting.running_mean`; geometric for the distance), so episodes that end
    at the same step (parallel environments) share one window. A PNG at ``path``.

    Examples
    --------
    >>> from pathlib import Path
    >>> from tendonlab.control.rl.training import EpisodeLog
    >>> episodes = [EpisodeLog(timestep=100 * (k + 1), ret=-50.0 + k, final_mm=10.0 / (k + 1), length=100) for k in range(20)]
    >>> plot_learning_curve(episodes, "learning_curve.png", title="goal-sac on cc")
    >>> Path("learning_curve.png").exists()
    True
    """
    fig = new_figure((7.0, 5.2))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    if episodes:
        t = np.array([e.timestep for e in episodes], dtype=float)
        ret = np.array([e.ret for e in episodes])
        fin = np.maximum(np.array([e.final_mm for e in episodes]), 1e-4)
        ax1.plot(t, ret, ".", ms=2, alpha=0.4, color=COLOURS["sky"], label="episode")
        ax2.plot(t, fin, ".", ms=2, alpha=0.4, color=COLOURS["sky"], label="episode")
        bins = min(windows, max(1, len(episodes) // 5))
        if bins > 1 and t.max() > t.min():
            width = f"{(t.max() - t.min()) / bins:,.0f}"
            ax1.plot(*running_mean(t, ret, bins=bins), "-", lw=1.6, color=COLOURS["blue"], label=f"mean per {width} steps")
            ax2.plot(*running_mean(t, fin, bins=bins, geometric=True), "-", lw=1.6, color=COLOURS["blue"],
                     label=f"geometric mean per {width} steps")
    ax2.axhline(0.5, color="k", ls=":", lw=1, label="0.5 mm")
    ax2.axhline(0.1, color=COLOURS["green"], ls=":", lw=1, label="0.1 mm")
    ax2.set_yscale("log")
    ax1.set_ylabel("episode return")
    ax2.set_ylabel("final distance [mm]")
    ax2.set_xlabel("environment steps")
    ax1.set_title(short_label(title))
    if episodes:
        ax1.legend(loc="lower right")
    ax2.legend(loc="upper right")
    save(fig, path)


@styled
def plot_error_histogram(errors: dict, path, *, title: str) -> None:
    """Histogram of final errors (mm, log bins) for one or more labelled error arrays.

    Examples
    --------
    >>> from pathlib import Path
    >>> errors = {"cc model": np.array([0.05, 0.2, 0.8]), "structure1": np.array([0.3, 1.1, 2.0])}   # mm
    >>> plot_error_histogram(errors, "errors.png", title="final error")
    >>> Path("errors.png").exists()
    True
    """
    fig = new_figure((6.4, 4.2))
    ax = fig.add_subplot()
    all_e = np.concatenate([np.maximum(np.asarray(e), 1e-4) for e in errors.values()])
    bins = np.logspace(np.log10(all_e.min()), np.log10(max(all_e.max(), all_e.min() * 10)), 40)
    for label, e in errors.items():
        ax.hist(np.maximum(np.asarray(e), 1e-4), bins=bins, alpha=0.5, label=label)
    ax.set_xscale("log")
    ax.axvline(0.5, color="k", ls=":", lw=1)
    ax.axvline(0.1, color="g", ls=":", lw=1)
    ax.set_xlabel("final error [mm]")
    ax.set_ylabel("targets")
    ax.set_title(short_label(title))
    ax.legend()
    save(fig, path)
