"""``tendonlab train rl``: train an RL agent (the thesis's DQN or the improved goal agent)."""

from __future__ import annotations

from tendonlab.cli._common import (
    add_config_option,
    add_json_option,
    add_output_option,
    add_progress_option,
    add_robot_options,
    command_parser,
    mm,
    refuse_existing,
    report,
    run_folder,
)
from tendonlab.cli.numbers import COUNT
from tendonlab.control.rl.agents import DEFAULT_PRESET, PRESETS


def register_train(inner) -> None:
    """Add ``train rl`` to the ``train`` group."""
    presets = "; ".join(f"{name}: {p.description} ({p.timesteps:,} steps)" for name, p in PRESETS.items())
    p = command_parser(
        inner, "rl",
        help="train a reinforcement-learning agent on the reaching MDP",
        description=(
            "Train an RL agent on the reaching MDP (thesis section 4.2) and write a run folder: the "
            "agent (agent.json + policy.safetensors, load with --controller agent:OUT), config.json, "
            "episodes.csv, learning_curve.png, evaluation.json, an error histogram, log.txt and config.toml "
            f"(valid input to --config). Without --preset it trains the improved agent ({DEFAULT_PRESET}). "
            f"--seed seeds the training (SB3, targets) as well as the robot's non-idealities. Presets: {presets}."
        ),
        examples=[
            "tendonlab train rl --out agent",
            "tendonlab train rl --preset thesis-dqn --robot sim:structure1 --timesteps 20000 --out dqn --json",
            "tendonlab train rl --config agent/config.toml --seed 1 --out agent-seed1",
        ],
    )
    p.add_argument("--preset", default=DEFAULT_PRESET, choices=sorted(PRESETS), help="training recipe")
    add_robot_options(p, default="cc", seed_help="seed of the training (SB3, targets) and of the robot's simulated non-idealities")
    p.add_argument("--timesteps", type=COUNT, default=None, help="environment steps (default: the preset's)")
    add_output_option(p, metavar="AGENT", help="folder for the agent and the run's files")
    p.add_argument("--eval-targets", type=COUNT, default=200, help="random reachable evaluation targets (goal agents)")
    add_config_option(p)
    add_json_option(p)
    add_progress_option(p)
    p.set_defaults(func=_run)


def _summary(r: dict) -> str:
    t, e = r["training"], r["evaluation"]
    text = f"trained {t['timesteps']} steps ({t['episodes']} episodes, {t['wall_time_s']:.1f} s) on {t['trained_on']}"
    if "mean_mm" in e:
        text += f"\nevaluation on {e.get('targets', '?')} targets: mean {mm(e['mean_mm'])}"
        if "max_mm" in e:
            text += f", max {mm(e['max_mm'])}"
    return text + f"\nwrote the agent to {r['out']} (use --controller agent:{r['out']})"


def _run(args) -> int:
    out = refuse_existing(args.out, args.overwrite)
    from tendonlab.control.rl.protocol import train_run  # lazy: stable_baselines3

    with run_folder(args, out):
        result = train_run(
            args.preset, out, robot=args.robot, tracker=args.tracker, timesteps=args.timesteps, seed=args.seed,
            eval_targets=args.eval_targets, progress=not args.no_progress, overwrite=args.overwrite,
        )
    return report(result, args, _summary)
