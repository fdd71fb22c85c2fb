"""``tendonlab train rl``: train an RL agent (the thesis's DQN or the improved goal agent)."""

from __future__ import annotations

import argparse

from tendonlab.cli._common import add_robot_options, print_json
from tendonlab.control.rl.agents import DEFAULT_PRESET, PRESETS


def register_train(inner) -> None:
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
    from tendonlab.control.rl.protocol import train_run  # lazy: stable_baselines3

    print_json(train_run(
        args.preset, args.out, robot=args.robot, tracker=args.tracker, timesteps=args.timesteps, seed=args.seed,
        eval_targets=args.eval_targets, progress=not args.no_progress,
    ))
    return 0
