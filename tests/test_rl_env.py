"""The reaching MDP: actions, rails, rewards (eq. 4.6-4.8), Gymnasium conformance, batched twin."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from numpy.testing import assert_allclose

from tendonlab.control.rl import ENV_IDS, FixedTarget, ReachableTargets, ReachEnv, ReachTask, keep_on_rails, thesis_actions
from tendonlab.control.rl.mdp import _mixed_signs_are_complete
from tendonlab.control.rl.vec_env import ModelVecEnv
from tendonlab.kinematics import ConstantCurvature
from tendonlab.rails import Rails
from tendonlab.robots import make_robot
from tendonlab.robots.base import Robot

TOL = 1e-9


def test_thesis_actions_are_the_twelve_mixed_sign_steps():
    a = thesis_actions()
    assert a.shape == (12, 3)
    assert _mixed_signs_are_complete()
    assert_allclose(np.abs(a[:6]), 0.1)
    assert_allclose(np.abs(a[6:]), 0.2)
    assert_allclose(a[6:], 2 * a[:6])
    assert len(np.unique(a, axis=0)) == 12  # the thesis's printed list has duplicates; ours none
    # a0-a4 as printed in the thesis
    assert_allclose(a[:5], [[0.1, 0.1, -0.1], [0.1, -0.1, 0.1], [-0.1, 0.1, 0.1], [-0.1, -0.1, 0.1], [-0.1, 0.1, -0.1]])


def test_keep_on_rails_keeps_the_bend_and_refuses_beyond_the_rail():
    model = ConstantCurvature()
    rails = Rails(3, 10.0)
    d = np.array([[0.0, 0.0, 0.0], [9.95, 0.0, 3.0], [1.0, 2.0, 3.0]])
    delta = np.array([[0.1, -0.1, -0.1], [0.1, -0.1, -0.1], [-0.1, 0.1, -0.1]])
    raised, blocked = keep_on_rails(d, delta, rails, canonical=False)
    assert_allclose(raised[0], [0.2, 0.0, 0.0], atol=TOL)  # raised by the least equal pull
    assert blocked.tolist() == [False, True, False]
    assert_allclose(raised[1], d[1])  # refused: unchanged, not clipped
    assert_allclose(raised[2], d[2] + delta[2])  # already on the rails: untouched
    canon, _ = keep_on_rails(d, delta, rails, canonical=True)
    assert_allclose(canon.min(axis=1)[[0, 2]], 0.0, atol=TOL)
    # The bending vector (hence phi and theta) is what the raw increment asked for.
    for new in (raised, canon):
        arc_new = model.arc_parameters(new[[0, 2]])
        want = d[[0, 2]] + delta[[0, 2]]
        want = want - want.min(axis=1, keepdims=True)
        arc_want = model.arc_parameters(want)
        assert_allclose(arc_new.theta, arc_want.theta, atol=1e-12)
        assert_allclose(arc_new.phi, arc_want.phi, atol=1e-12)


@pytest.mark.parametrize("kind", ["thesis", "goal"])
def test_registered_envs_pass_the_gymnasium_checker(kind):
    env = gym.make(ENV_IDS[kind])
    check_env(env.unwrapped)
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    assert info["distance"] > 0


@pytest.mark.parametrize("kind", ["thesis", "goal"])
def test_seeded_episodes_are_reproducible(kind):
    def run(seed):
        env = ReachEnv(task=kind)
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out = [obs]
        for _ in range(60):
            obs, r, term, trunc, info = env.step(env.action_space.sample())
            out.append(np.append(obs, r))
        return np.concatenate(out), info["target"]

    a, ta = run(7)
    b, tb = run(7)
    assert_allclose(a, b)
    assert_allclose(ta, tb)
    if kind == "goal":  # targets are drawn from the seed
        _, tc = run(8)
        assert np.linalg.norm(tc - ta) > 1e-3


def test_thesis_reward_terms():
    task = ReachTask.thesis()
    dist = np.array([10.0, 10.0, 0.4, 0.55, 10.0, 20.0])
    prev = np.array([11.0, 9.0, 0.7, 0.7, 10.0, 19.0])
    at_start = np.array([False, False, False, False, True, False])
    last = np.array([False, False, False, False, False, True])
    r, term, trunc = task.rewards(dist, prev, at_start, last, delta_max=np.full(6, 100.0))
    # -delta/delta_max + mu + bonus
    assert_allclose(r, [-0.1 + 1, -0.1 - 1, -0.004 + 1 + 1, -0.0055 + 1 + 1, -0.1 + 0 - 1, -0.2 - 1 - 1])
    assert term.tolist() == [False, False, True, False, False, False]
    assert trunc.tolist() == [False, False, False, False, False, True]


def test_thesis_episode_ends_within_half_a_millimetre_and_after_400_steps():
    env = ReachEnv(task="thesis")
    model = env.robot.model
    target = model.forward(np.array([0.3, 0.1, 0.1]))  # a0 then a1 from home reach it exactly
    env.reset(seed=0, options={"target": target})
    _, r0, term, trunc, info = env.step(0)
    assert not term and info["command"].tolist() == pytest.approx([0.2, 0.2, 0.0])
    _, r1, term, trunc, info = env.step(1)
    assert term and not trunc and info["distance"] < 1e-9 and r1 > 1.9  # mu + reached
    far = ReachEnv(task=ReachTask.thesis(max_steps=5))
    far.reset(seed=0)
    done = [far.step(3)[2:4] for _ in range(5)]
    assert done[-1] == (False, True) and all(d == (False, False) for d in done[:-1])


def test_goal_steps_shrink_near_the_target():
    task = ReachTask.goal()
    a = np.ones((3, 3))
    errors = np.array([[10.0, 0, 0], [1.0, 0, 0], [0.001, 0, 0]])
    step = task.deltas(a, errors)[:, 0]
    assert_allclose(step, [0.5, 0.5 * 0.5, 0.5 * task.shrink_min])
    with pytest.raises(ValueError, match="in \\[-1, 1\\]"):
        task.deltas(np.full((1, 3), 1.5), errors[:1])


class RecordingRobot(Robot):
    """A model robot measured in a rotated and shifted tracker frame, recording every move."""

    name = "recording"
    frame = "tracker"

    def __init__(self, R, t):
        self.model = ConstantCurvature()
        self.rails = self.model.rails
        self.R, self.t = R, t
        self.moves = []
        super().__init__()

    def _home(self):
        pass

    def _move(self, command):
        self.moves.append(command.copy())

    def measure(self, frames=None):
        return self.R @ self.model.forward(self.position) + self.t


def _rotation(angle=0.7, axis=(1.0, 2.0, 0.5)):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(angle * np.asarray(axis) / np.linalg.norm(axis)).as_matrix()


def test_env_on_a_tracker_frame_robot_sees_the_base_frame_errors():
    R, t = _rotation(), np.array([10.0, -40.0, 200.0])
    base = ReachEnv(task="goal")
    robot = RecordingRobot(R, t)
    model_target = base.robot.model.forward(np.array([3.0, 0.0, 5.0]))
    tracked = ReachEnv(robot, task="goal", targets=FixedTarget(tuple(R @ model_target + t)), frame_rotation=R)
    o1, _ = base.reset(seed=0, options={"target": model_target})
    o2, _ = tracked.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-1, 1, 3).astype(np.float32)
        o1, r1, *_ = base.step(a)
        o2, r2, *_ = tracked.step(a)
        assert_allclose(o1, o2, atol=1e-5)
        assert r1 == pytest.approx(r2, abs=1e-9)
    assert len(robot.moves) == 30 and all(m.min() >= 0 and m.max() <= 10 for m in robot.moves)


@pytest.mark.parametrize("kind", ["thesis", "goal"])
def test_batched_model_env_matches_the_robot_env(kind):
    model = ConstantCurvature()
    task = ReachTask.thesis(max_steps=50) if kind == "thesis" else ReachTask.goal(max_steps=50)
    targets = ReachableTargets(model)
    vec = ModelVecEnv(model, task, targets, n_envs=4, seed=3)
    obs = vec.reset()
    envs = [ReachEnv(make_robot("cc"), task) for _ in range(4)]
    singles = np.array([e.reset(seed=0, options={"target": vec.target[i]})[0] for i, e in enumerate(envs)])
    assert_allclose(obs, singles, atol=1e-6)
    rng = np.random.default_rng(1)
    for step in range(50):
        if kind == "thesis":
            actions = rng.integers(0, 12, 4)
        else:
            actions = rng.uniform(-1, 1, (4, 3)).astype(np.float32)
        obs, rew, done, infos = vec.step(actions)
        for i, e in enumerate(envs):
            o, r, term, trunc, _ = e.step(actions[i])
            final = infos[i]["terminal_observation"] if done[i] else obs[i]
            assert_allclose(final, o, atol=1e-5)
            assert rew[i] == pytest.approx(r, abs=1e-5)
            assert done[i] == (term or trunc)
            if done[i]:
                assert infos[i]["TimeLimit.truncated"] == (trunc and not term)
                e.reset(seed=0, options={"target": vec.target[i]})
    assert done.all()  # the 50-step budget ends every episode together


def test_goal_task_may_compress_and_mixed_targets_cover_the_volume():
    from tendonlab.control.rl.targets import MixedTargets

    d = np.array([[1.0, 2.0, 3.0]])
    delta = np.array([[-0.5, 0.5, 0.0]])
    assert_allclose(ReachTask.goal().apply(d, delta)[0], [[0.0, 2.0, 2.5]])  # canonical
    assert_allclose(ReachTask.goal(compress=True).apply(d, delta)[0], [[0.5, 2.5, 3.0]])  # equal pull kept
    model = ConstantCurvature()
    rng = np.random.default_rng(0)
    plain = MixedTargets(model, jitter_mm=0.0).sample(rng, 2000)
    # Canonical tips lie on the surface (inverse round trip), compressed ones below it.
    d_inv = model.inverse(plain, on_miss="project")
    off = np.linalg.norm(model.forward(d_inv) - plain, axis=1)
    assert 0.4 < np.mean(off < 1e-6) < 0.6  # about half on the surface
    jittered = MixedTargets(model, jitter_mm=0.2).sample(np.random.default_rng(0), 2000)
    assert_allclose(np.std(jittered - plain, axis=0), 0.2, rtol=0.1)
