"""Gymnasium and SB3 as their users expect: plugin registration, robot SPECs, episode limits,
rendering, the goal-conditioned dict observation with HER, the public batched env, training hooks."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from numpy.testing import assert_allclose
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from tendonlab.control.rl import ENV_IDS, ReachEnv, ReachTask, make_vec_env, train_agent
from tendonlab.gym_plugin import ENVS, register_envs
from tendonlab.kinematics import ConstantCurvature
from tendonlab.robots import make_robot

ROOT = Path(__file__).resolve().parents[1]
PTH = ROOT / "src" / "tendonlab-gymnasium.pth"


def test_an_installed_tendonlab_registers_its_ids_when_gymnasium_is_imported(tmp_path):
    """The .pth file that an install puts into site-packages, read by :mod:`site` as at start-up:
    ``gymnasium.make`` finds the ids without tendonlab's environments imported first."""
    site_dir = tmp_path / "site-packages"
    site_dir.mkdir()
    shutil.copy(PTH, site_dir / PTH.name)
    code = (
        "import site, sys\n"
        f"site.addsitedir({str(site_dir)!r})\n"
        "assert 'gymnasium' not in sys.modules\n"
        "import gymnasium as gym\n"
        "assert 'tendonlab.control' not in sys.modules, 'registration imported the environments'\n"
        "env = gym.make('tendonlab/GoalReach-v0', robot='sim:structure1')\n"
        "heavy = [m for m in ('torch', 'stable_baselines3') if m in sys.modules]\n"
        "print(env.spec.max_episode_steps, env.unwrapped.robot.name, ','.join(heavy) or '-')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["100", "sim:structure1", "-"]


@pytest.mark.parametrize("hook", ["build_wheel", "build_editable"])
def test_both_a_wheel_and_an_editable_wheel_carry_the_pth_file(tmp_path, hook):
    """`pip install .` installs the wheel, `pip install -e .` the editable wheel (PEP 660): both
    must put the .pth file at the root of site-packages, or `gymnasium.make` finds no ids."""
    import zipfile

    project = tmp_path / "project"
    project.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md", "MANIFEST.in"):
        shutil.copy(ROOT / name, project / name)
    shutil.copytree(ROOT / "src", project / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    code = f"import setuptools.build_meta as b; print(b.{hook}({str(tmp_path / 'dist')!r}))"
    out = subprocess.run([sys.executable, "-c", code], cwd=project, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    wheel = tmp_path / "dist" / out.stdout.strip().splitlines()[-1]
    assert PTH.name in zipfile.ZipFile(wheel).namelist()


def test_the_package_declares_the_gymnasium_plugin_entry_point():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    entry = meta["project"]["entry-points"]["gymnasium.envs"]["tendonlab"]
    module, attr = entry.split(":")
    assert (module, attr) == ("tendonlab.gym_plugin", "register_envs")
    assert PTH.read_text().strip().startswith("import tendonlab.gym_plugin")
    register_envs()  # idempotent: a second registration changes nothing and warns about nothing
    assert set(ENV_IDS.values()) == set(ENVS)


@pytest.mark.parametrize("kind", ["thesis", "goal"])
def test_max_episode_steps_is_the_task_truncation(kind):
    env = gym.make(ENV_IDS[kind])
    assert env.spec.max_episode_steps == env.unwrapped.task.max_steps == (400 if kind == "thesis" else 100)
    if kind == "goal":  # the goal task never terminates: every episode is truncated at its limit
        env.reset(seed=0)
        env.action_space.seed(0)
        ends = [env.step(env.action_space.sample())[2:4] for _ in range(100)]
        assert ends[-1] == (False, True) and not any(t or u for t, u in ends[:-1])


def test_robot_is_a_spec_string_or_a_robot():
    by_spec = gym.make(ENV_IDS["goal"], robot="sim:structure2", robot_options={"seed": 1}).unwrapped
    assert by_spec.robot.name == "sim:structure2"
    robot = make_robot("sim:structure1", seed=0)
    assert ReachEnv(robot, task="goal").robot is robot
    with pytest.raises(TypeError, match="robot must be a Robot or a robot SPEC string"):
        ReachEnv(ConstantCurvature(), task="goal")


def test_rgb_array_shows_the_backbone_the_target_and_the_tip():
    env = gym.make(ENV_IDS["goal"], render_mode="rgb_array")
    env.reset(seed=0, options={"target": ConstantCurvature().forward(np.array([0.0, 8.0, 0.0]))})
    first = env.render()
    assert first.shape == (256, 512, 3) and first.dtype == np.uint8
    for _ in range(5):
        env.step(np.array([1.0, 0.0, 0.0], dtype=np.float32))
    later = env.render()
    assert np.abs(later.astype(int) - first.astype(int)).sum() > 0  # the robot moved

    def has(rgb, color):
        return bool((np.abs(later.astype(int) - color).sum(axis=2) < 40).any())

    assert has(later, (31, 119, 180)) and has(later, (214, 39, 40)) and has(later, (89, 89, 89))  # tip, target, backbone
    assert ReachEnv(task="goal").render() is None
    with pytest.raises(ValueError, match="render_mode 'human'"):
        ReachEnv(task="goal", render_mode="human")


@pytest.mark.parametrize("dict_observation", [False, True])
def test_the_checkers_of_gymnasium_and_sb3_pass(dict_observation):
    kinds = ["goal"] if dict_observation else ["thesis", "goal"]
    for kind in kinds:
        env = ReachEnv("sim:structure1", task=kind, dict_observation=dict_observation, render_mode="rgb_array")
        gym_check_env(env, skip_render_check=False)
        sb3_check_env(env, warn=True)  # with a dict observation: SB3's goal-env checks of compute_reward


def test_dict_observation_is_goal_conditioned():
    env = ReachEnv("cc", task="goal", dict_observation=True)
    assert env.task.shrink_min == 1.0  # steps independent of the target, as relabelling needs
    obs, info = env.reset(seed=4)
    assert set(obs) == {"observation", "achieved_goal", "desired_goal"}
    assert_allclose(obs["achieved_goal"], [0, 0, 110], atol=1e-5)
    assert_allclose(obs["desired_goal"], info["target"], atol=1e-4)
    rng = np.random.default_rng(0)
    achieved = []
    for _ in range(10):
        obs, reward, _, _, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        assert reward == pytest.approx(env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info), abs=1e-6)
        achieved.append(obs["achieved_goal"])
    batch = env.compute_reward(np.array(achieved), np.tile(obs["desired_goal"], (10, 1)), [{}] * 10)
    assert batch.shape == (10,)
    assert env.compute_reward(obs["desired_goal"], obs["desired_goal"], {}) == 0.0  # reached: the best reward
    with pytest.raises(ValueError, match="needs the goal task"):
        ReachEnv(task="thesis", dict_observation=True)
    with pytest.raises(ValueError, match="shrink_min = 0.02, must be 1"):
        ReachEnv(task=ReachTask.goal(), dict_observation=True)


def test_make_vec_env_is_the_batched_twin_of_the_dict_env():
    vec = make_vec_env("cc", "goal", n_envs=3, seed=2, dict_observation=True)
    obs = vec.reset()
    envs = [ReachEnv("cc", task="goal", dict_observation=True) for _ in range(3)]
    for i, e in enumerate(envs):
        single, _ = e.reset(seed=0, options={"target": vec.target[i]})
        for key in single:
            assert_allclose(obs[key][i], single[key], atol=1e-5)
    rng = np.random.default_rng(3)
    for _ in range(100):
        actions = rng.uniform(-1, 1, (3, 3)).astype(np.float32)
        obs, rewards, dones, infos = vec.step(actions)
        for i, e in enumerate(envs):
            o, r, _, trunc, _ = e.step(actions[i])
            final = infos[i]["terminal_observation"] if dones[i] else {k: v[i] for k, v in obs.items()}
            for key in o:
                assert_allclose(final[key], o[key], atol=1e-4)
            assert rewards[i] == pytest.approx(r, abs=1e-5)
    assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)
    assert make_vec_env("sim:structure2", "thesis", n_envs=2).model.to_dict() == make_robot("sim:structure2").model.to_dict()


def test_her_with_sac_on_the_batched_dict_env_relabels_and_learns():
    """SB3's HerReplayBuffer on the model: relabelled rewards are compute_reward of the new goals,
    and a short seeded run gets far closer to unseen targets than its untrained policy."""
    import torch
    from stable_baselines3 import SAC, HerReplayBuffer

    torch.set_num_threads(1)
    env = make_vec_env("cc", "goal", n_envs=8, seed=0, dict_observation=True)
    sac = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        buffer_size=20_000,
        learning_starts=800,
        learning_rate=3e-3,
        batch_size=64,
        gradient_steps=2,
        gamma=0.9,
        policy_kwargs={"net_arch": [64, 64]},
        seed=0,
        device="cpu",
    )
    task = env.task
    model = env.model
    targets = np.asarray(model.forward(np.random.default_rng(7).uniform(0, 8, (30, 3)) * [1, 1, 0]))

    def final_mm():
        d = np.zeros((30, 3))
        tips = model.forward(d)
        for _ in range(task.max_steps):
            a, _ = sac.predict(task.observe_goals(tips, targets, d), deterministic=True)
            d, _ = task.apply(d, task.deltas(a, targets - tips))
            tips = model.forward(d)
        return float(np.linalg.norm(targets - tips, axis=1).mean())

    untrained = final_mm()
    sac.learn(4000)
    batch = sac.replay_buffer.sample(256)
    achieved = batch.next_observations["achieved_goal"].numpy()
    desired = batch.observations["desired_goal"].numpy()
    assert_allclose(batch.rewards.numpy()[:, 0], env.compute_reward(achieved, desired), atol=1e-5)
    relabelled = np.linalg.norm(desired - batch.next_observations["desired_goal"].numpy(), axis=1) < 1e-6
    assert relabelled.all()  # the next observation carries the same (relabelled) goal
    trained = final_mm()
    assert trained < 0.7 * untrained, (trained, untrained)  # 62 -> 36 mm; the benchmark reaches 0.5 mm (docs/results-rl.md)


def test_train_agent_passes_callback_and_tensorboard_log_to_sb3(tmp_path):
    from stable_baselines3.common.callbacks import BaseCallback

    class Count(BaseCallback):
        calls = 0

        def _on_step(self) -> bool:
            Count.calls += 1
            return self.num_timesteps < 160  # stops training early: SB3 honours it

    agent, _ = train_agent("goal-sac", timesteps=400, seed=0, progress=False, callback=Count())
    assert Count.calls == 20 and agent.model.num_timesteps == 160  # 8 envs per step
    pytest.importorskip("tensorboard", reason="the tensorboard extra is not installed (pip install 'tendonlab[tensorboard]')")
    train_agent("goal-sac", timesteps=16, progress=False, tensorboard_log=str(tmp_path / "tb"))
    events = list((tmp_path / "tb").rglob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0


@pytest.mark.parametrize("kind", ["sim", "twin"])
def test_reseed_starts_a_robot_afresh(kind, tmp_path):
    """``reset(seed=s)`` reseeds the robot: the same seed gives the same noisy episode, the one of
    a robot built with that seed."""
    spec = "sim:structure1"
    if kind == "twin":
        from tendonlab.data import Dataset
        from tendonlab.kinematics.grid import action_grid

        grid = action_grid(3, 1.0, 10.0)
        Dataset(grid, ConstantCurvature().forward(grid)).save(tmp_path / "grid.csv")
        spec = f"twin:{tmp_path / 'grid.csv'}?noise=0.2&repeat=0.1"

    def episode(robot, seed=None):
        if seed is not None:
            robot.reseed(seed)
        out = []
        for d in ([3.0, 0.0, 1.0], [0.0, 6.0, 2.0]):
            robot.home()
            robot.move(d)
            out.append(robot.measure())
        return np.array(out)

    robot = make_robot(spec, seed=5)
    episode(robot)  # some history: noise drawn, homing memory
    a, b, c = episode(robot, 1), episode(robot, 1), episode(robot, 2)
    assert_allclose(a, b, rtol=0, atol=0)
    assert np.abs(a - c).max() > 1e-6  # the noise is there, and follows the seed
    assert_allclose(a, episode(make_robot(spec, seed=1)), rtol=0, atol=0)
