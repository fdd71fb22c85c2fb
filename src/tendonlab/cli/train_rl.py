"""``tendonlab train rl``: train an RL agent (the thesis's DQN or the improved goal agent)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tendonlab.cli._common import add_robot_options, print_json


def register_train(inner) -> None:
    from tendonlab.control.rl.agents import DEFAULT_PRESET, PRESETS

    presets = "; ".join(f"{name}: {p.description} ({p.timesteps:,} steps)" for name, p in PRESETS.items())
    p = inner.add_parser(
        "rl",
        help="train a reinforcement-learning agent on the reaching MDP",
        description=(
            "Train an RL agent on the reaching MDP (thesis section 4.2) and write a run folder: the "
            "agent (agent.json + policy.safetensors, load with --controller agent:OUT), config.json, "
            "episodes.csv, learning_curve.png, evaluation.json and an error histogram. Without "
            f"--preset it trains the improved agent ({DEFAULT_PRESET}). --seed seeds the training (SB3, "
            f"targets) as well as the robot's non-idealities. Presets: {presets}."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--preset", default=DEFAULT_PRESET, choices=sorted(PRESETS), help="training recipe")
    add_robot_options(p, default="cc")
    p.add_argument("--timesteps", type=int, default=None, help="environment steps (default: the preset's)")
    p.add_argument("--out", required=True, metavar="AGENT", help="new folder for the agent and the run's files")
    p.add_argument("--eval-targets", type=int, default=200, help="random reachable evaluation targets (goal agents)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)


def _run(args) -> int:
    import numpy as np

    from tendonlab.cli._common import robot_from_args
    from tendonlab.control.rl.agents import get_preset, train
    from tendonlab.control.rl.controller import AgentController
    from tendonlab.control.rl.env import thesis_target
    from tendonlab.control.rl.evaluation import evaluate, plot_error_histogram, plot_learning_curve
    from tendonlab.control.rl.targets import ReachableTargets
    from tendonlab.data import now_iso

    out = Path(args.out)
    if (out / "agent.json").exists():
        raise FileExistsError(f"--out {out} already holds an agent; choose a new folder")
    if args.eval_targets < 1:
        raise ValueError(f"--eval-targets must be >= 1, got {args.eval_targets}")
    preset = get_preset(args.preset)
    robot = robot_from_args(args)
    out.mkdir(parents=True, exist_ok=True)
    config = {
        "command": "train rl",
        "started": now_iso(),
        "preset": preset.to_dict(),
        "robot": args.robot,
        "robot_describe": robot.describe(),
        "timesteps": args.timesteps or preset.timesteps,
        "seed": args.seed,
        "eval_targets": args.eval_targets,
    }
    (out / "config.json").write_text(json.dumps(config, indent=2, default=str) + "\n")
    agent, episodes = train(preset, robot=robot, timesteps=args.timesteps, seed=args.seed, progress=not args.no_progress)
    agent.save(out)
    with open(out / "episodes.csv", "w") as f:
        f.write("episode,timestep,return,final_distance_mm,length\n")
        for i, e in enumerate(episodes):
            f.write(f"{i},{e.timestep},{e.ret:.6g},{e.final_mm:.6g},{e.length}\n")
    plot_learning_curve(episodes, out / "learning_curve.png", title=f"{preset.name} on {args.robot}")

    # Evaluation on the model robot, from home, on targets never used in training.
    from tendonlab.robots import make_robot

    controller = AgentController(agent)
    eval_robot = make_robot("cc")
    if agent.task.kind == "thesis":
        targets = thesis_target()[None, :]
        label = "the training target"
    else:
        model = eval_robot.model
        targets = ReachableTargets(model, agent.task.n_cables, agent.task.max_displacement).sample(
            np.random.default_rng(10_000 + args.seed), args.eval_targets
        )
        label = f"{args.eval_targets} random reachable targets (seed {10_000 + args.seed})"
    results = evaluate(controller, eval_robot, targets, progress=not args.no_progress, desc="evaluate")
    evaluation = {
        "robot": "cc",
        "targets": label,
        "budget_steps": controller.budget,
        "stop_mm": controller.stop_mm,
        **results.summary(),
        "training": agent.summary,
    }
    (out / "evaluation.json").write_text(json.dumps(evaluation, indent=2) + "\n")
    plot_error_histogram({"cc model": results.errors}, out / "evaluation_errors.png", title=f"{preset.name}: final error on {label}")
    print_json({"out": str(out), "training": agent.summary, "evaluation": {k: v for k, v in evaluation.items() if k != "training"}})
    return 0
