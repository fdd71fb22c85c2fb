"""The protocol of ``tendonlab train rl``: train a preset, write the run folder, and evaluate the
trained agent on the model robot from home, on targets never used in training.

Run folder: ``config.json``, the agent (``agent.json`` + ``policy.safetensors``),
``episodes.csv``, ``learning_curve.png``, ``evaluation.json`` and ``evaluation_errors.png``, each
written atomically, then the folder's ``complete`` marker listing all of them (:mod:`tendonlab.atomic`).
Until that marker is written the folder is incomplete, the agent in it included.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tendonlab.atomic import atomic_open, begin_run, mark_complete, write_text
from tendonlab.control.rl.agents import Agent, get_preset
from tendonlab.control.rl.controller import AgentController
from tendonlab.control.rl.env import thesis_target
from tendonlab.control.rl.evaluation import evaluate, plot_error_histogram, plot_learning_curve
from tendonlab.control.rl.targets import ReachableTargets
from tendonlab.control.rl.training import train_agent
from tendonlab.data import now_iso
from tendonlab.robots import make_robot

#: The files of a ``train rl`` run folder, listed in its ``complete`` marker.
RUN_FILES = ("config.json", "agent.json", "policy.safetensors", "episodes.csv", "learning_curve.png",
             "evaluation.json", "evaluation_errors.png")
#: Evaluation targets of a run with seed S are drawn with seed EVAL_SEED + S (apart from training's).
EVAL_SEED = 10_000


def evaluate_trained(agent: Agent, *, eval_targets: int = 200, seed: int = 0, progress: bool = False, histogram=None) -> dict:
    """Evaluate ``agent`` on the noise-free model robot ``cc``, from home: the thesis agent on its
    training target, a goal agent on ``eval_targets`` random reachable targets (seed
    ``EVAL_SEED + seed``). Returns the evaluation record (errors in mm, steps, the training
    summary); ``histogram``: a path for the figure of the final errors.

    Examples
    --------
    >>> from dataclasses import replace
    >>> from tendonlab.control.rl.agents import get_preset
    >>> from tendonlab.control.rl.training import train_agent
    >>> preset = get_preset("goal-sac")
    >>> tiny = replace(preset, net_arch=(16, 16), n_envs=2, hyper={**preset.hyper, "learning_starts": 1000, "buffer_size": 1000})
    >>> agent, episodes = train_agent(tiny, timesteps=16, progress=False)   # 16 steps: an untrained policy, fast
    >>> evaluation = evaluate_trained(agent, eval_targets=2)
    >>> evaluation["robot"], evaluation["targets"], evaluation["target_set"], evaluation["budget_steps"]
    ('cc', 2, '2 random reachable targets (seed 10000)', 200)
    >>> sorted(evaluation["true"])                                      # errors of the noise-free tips, mm
    ['max_mm', 'mean_mm', 'median_mm', 'min_mm', 'p99_mm', 'within_0.5mm']
    """
    controller = AgentController(agent)
    eval_robot = make_robot("cc")
    if agent.task.kind == "thesis":
        targets = thesis_target()[None, :]
        label = "the training target"
    else:
        model = eval_robot.model
        targets = ReachableTargets(model, agent.task.n_cables, agent.task.max_displacement).sample(
            np.random.default_rng(EVAL_SEED + seed), eval_targets
        )
        label = f"{eval_targets} random reachable targets (seed {EVAL_SEED + seed})"
    results = evaluate(controller, eval_robot, targets, progress=progress, desc="evaluate")
    evaluation = {
        "robot": "cc",
        "target_set": label,
        "budget_steps": controller.budget,
        "stop_mm": controller.stop_mm,
        **results.summary(),
        "training": agent.summary,
    }
    if histogram is not None:
        plot_error_histogram({"cc model": results.errors}, histogram, title=f"{agent.preset.name}: final error on {label}")
    return evaluation


def train_run(preset: str, out, *, robot: str = "cc", tracker: str | None = None, timesteps: int | None = None, seed: int = 0,
              eval_targets: int = 200, progress: bool = True, overwrite: bool = False) -> dict:
    """Train ``preset`` on the robot SPEC ``robot`` (``seed`` seeds training and the robot's
    non-idealities), write the run folder ``out`` (refused if it holds an agent, unless ``overwrite``) and evaluate the
    agent (:func:`evaluate_trained`). Returns the report: folder, training summary, evaluation.

    Examples
    --------
    >>> import os
    >>> report = train_run("goal-sac", "rl-run", timesteps=16, eval_targets=2, progress=False)   # far too short to learn
    >>> report["out"], report["training"]["timesteps"], report["evaluation"]["targets"]
    ('rl-run', 16, 2)
    >>> sorted(os.listdir("rl-run"))
    ['agent.json', 'complete', 'config.json', 'episodes.csv', 'evaluation.json', 'evaluation_errors.png', 'learning_curve.png', 'policy.safetensors']
    """
    out = Path(out)
    if (out / "agent.json").exists() and not overwrite:
        raise FileExistsError(f"--out {out} already holds an agent; pass --overwrite, or choose a new folder")
    if eval_targets < 1:
        raise ValueError(f"--eval-targets must be >= 1, got {eval_targets}")
    chosen = get_preset(preset)
    options: dict = {"seed": seed}
    if tracker:
        options["tracker"] = tracker
    driven = make_robot(robot, **options)
    begin_run(out)
    config = {
        "command": "train rl",
        "started": now_iso(),
        "preset": chosen.to_dict(),
        "robot": robot,
        "robot_describe": driven.describe(),
        "timesteps": timesteps or chosen.timesteps,
        "seed": seed,
        "eval_targets": eval_targets,
    }
    write_text(out / "config.json", json.dumps(config, indent=2, default=str) + "\n")
    agent, episodes = train_agent(chosen, robot=driven, timesteps=timesteps, seed=seed, progress=progress)
    agent.save(out, overwrite=overwrite)
    begin_run(out)  # the agent's own marker: the run folder is complete only at the end
    with atomic_open(out / "episodes.csv", "w") as f:
        f.write("episode,timestep,return,final_distance_mm,length\n")
        for i, e in enumerate(episodes):
            f.write(f"{i},{e.timestep},{e.ret:.6g},{e.final_mm:.6g},{e.length}\n")
    plot_learning_curve(episodes, out / "learning_curve.png", title=f"{chosen.name} on {robot}")
    evaluation = evaluate_trained(agent, eval_targets=eval_targets, seed=seed, progress=progress, histogram=out / "evaluation_errors.png")
    write_text(out / "evaluation.json", json.dumps(evaluation, indent=2) + "\n")
    mark_complete(out, RUN_FILES)
    return {"out": str(out), "training": agent.summary, "evaluation": {k: v for k, v in evaluation.items() if k != "training"}}
