"""RL agents: seeded training, save / load, the agent controller on robots, learning over random."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from tendonlab.control import make_controller
from tendonlab.control.follow import follow
from tendonlab.control.rl.agents import PRESETS, Agent, get_preset
from tendonlab.control.rl.controller import AgentController
from tendonlab.control.rl.evaluation import evaluate
from tendonlab.control.rl.frames import fit_frame, probe_frame
from tendonlab.control.rl.rollout import rollout_on_model
from tendonlab.control.rl.targets import ReachableTargets
from tendonlab.control.rl.training import train_agent
from tendonlab.kinematics import ConstantCurvature
from tendonlab.robots import make_robot
from tendonlab.robots.base import Robot


def _tiny(name: str, **hyper) -> object:
    p = get_preset(name)
    return replace(p, hyper={**p.hyper, **hyper})


@pytest.fixture(scope="module")
def tiny_sac():
    """A SAC agent after 400 steps (barely trained, but a deterministic policy to roll out)."""
    agent, episodes = train_agent(_tiny("goal-sac", learning_starts=200), timesteps=400, seed=3, progress=False)
    return agent


def test_thesis_dqn_preset_is_algorithm_4():
    p = PRESETS["thesis-dqn"]
    assert p.algo == "dqn" and p.net_arch == (340, 340, 340)
    assert p.hyper["buffer_size"] == 10_000 and p.hyper["batch_size"] == 100
    assert p.hyper["train_freq"] == 1 and p.hyper["gradient_steps"] == 1
    assert p.max_episodes == 1500 and p.reach_task().max_steps == 400 and p.targets == "fixed"
    agent, episodes = train_agent(p, timesteps=450, seed=0, progress=False)
    layers = [m for m in agent.model.q_net.q_net if hasattr(m, "weight")]
    assert [tuple(m.weight.shape) for m in layers] == [(340, 3), (340, 340), (340, 340), (12, 340)]
    assert agent.model.exploration_rate == pytest.approx(0.995**1)  # one finished episode of 400 steps
    assert len(episodes) == 1 and episodes[0].length == 400


def test_seeded_training_is_reproducible():
    preset = _tiny("thesis-dqn", learning_starts=50)
    a, _ = train_agent(preset, timesteps=300, seed=5, progress=False)
    b, _ = train_agent(preset, timesteps=300, seed=5, progress=False)
    c, _ = train_agent(preset, timesteps=300, seed=6, progress=False)
    sa, sb, sc = (x.model.policy.state_dict() for x in (a, b, c))
    for k in sa:
        assert_allclose(sa[k].numpy(), sb[k].numpy())
    assert any(not np.allclose(sa[k].numpy(), sc[k].numpy()) for k in sa)


def test_save_load_round_trip(tmp_path, tiny_sac):
    obs = np.random.default_rng(0).uniform(-1, 1, (20, 9)).astype(np.float32)
    tiny_sac.save(tmp_path / "agent")
    loaded = Agent.load(tmp_path / "agent")
    assert_allclose(loaded.act(obs), tiny_sac.act(obs), atol=1e-6)
    assert loaded.task == tiny_sac.task and loaded.preset == tiny_sac.preset
    with pytest.raises(FileExistsError):
        tiny_sac.save(tmp_path / "agent")
    with pytest.raises(FileNotFoundError, match="agent.json"):
        Agent.load(tmp_path / "nothing")
    ctrl = make_controller(f"agent:{tmp_path / 'agent'}")
    assert isinstance(ctrl, AgentController) and ctrl.budget == 200


def test_a_saved_agent_is_sealed_and_a_tampered_policy_is_a_clear_error(tmp_path, tiny_sac):
    from safetensors.numpy import save_file

    from tendonlab.control.base import ControllerError
    from tendonlab.control.learned.checkpoint import read_tensors

    folder = tiny_sac.save(tmp_path / "agent")
    assert (folder / "complete").exists()
    _, tensors = read_tensors(folder / "policy.safetensors")
    name = next(iter(tensors))
    save_file({**tensors, name: tensors[name] + 1.0}, str(folder / "policy.safetensors"))
    with pytest.raises(ControllerError, match="SHA-256"):
        Agent.load(folder)


@pytest.mark.parametrize("name", ["goal-sac", "goal-td3", "thesis-dqn"])
def test_numpy_policy_equals_the_torch_policy(name):
    agent, _ = train_agent(_tiny(name, learning_starts=100), timesteps=300, seed=1, progress=False)
    dim = agent.task.observation_space.shape[0]
    obs = np.random.default_rng(2).uniform(-3, 3, (64, dim)).astype(np.float32)
    if name == "thesis-dqn":
        obs = obs * 20  # raw mm errors
        assert (agent.act(obs) == agent.act_torch(obs)).mean() > 0.98  # argmax ties aside
    else:
        assert_allclose(agent.act(obs), agent.act_torch(obs), atol=1e-5)


def test_reach_on_the_model_robot_matches_the_batched_rollout(tiny_sac):
    model = ConstantCurvature()
    targets = ReachableTargets(model).sample(np.random.default_rng(1), 5)
    ctrl = AgentController(tiny_sac, budget=40, stop_mm=0.5)
    batched = rollout_on_model(tiny_sac, model, targets, budget=40, stop_mm=0.5)
    robot = make_robot("cc")
    for i, t in enumerate(targets):
        r = ctrl.reach(robot, t)
        assert len(r.commands) == r.steps == batched.steps[i]
        # float32 network on a batch vs one row: 1e-7 differences, compounded over 40 steps
        assert_allclose(r.commands[-1], batched.commands[i], atol=1e-5)
        assert_allclose(r.tip, batched.tips[i], atol=1e-4)
        assert_allclose(r.commands.min(axis=1), 0.0, atol=1e-12)  # canonical, on the rails
    assert_allclose(ctrl.predict(targets), batched.commands, atol=1e-9)  # the same batched path


def test_follow_on_the_model_is_batched_and_equals_follow_on_the_model_robot(tiny_sac):
    """follow(controller, model, ...) runs the episodes as one batch; one by one on cc it is the same."""
    model = ConstantCurvature()
    targets = ReachableTargets(model).sample(np.random.default_rng(4), 6)
    ctrl = AgentController(tiny_sac, budget=40, stop_mm=0.5)
    batched = follow(ctrl, model, targets)
    one_by_one = follow(ctrl, make_robot("cc"), targets)
    assert batched.metadata["rollout"] == "batched on the model"
    assert_array_equal(batched.steps, one_by_one.steps)
    assert_allclose(batched.tips, one_by_one.tips, atol=1e-4)
    assert_allclose(batched.true_tips, one_by_one.true_tips, atol=1e-4)
    assert_allclose(batched.home_tips, one_by_one.home_tips, atol=1e-12)
    assert_allclose([c[-1] for c in batched.commands], [c[-1] for c in one_by_one.commands], atol=1e-5)
    assert batched.summary(steps=True)["steps_max"] == one_by_one.summary(steps=True)["steps_max"]
    # The batch is the controller's own rollout on the model.
    direct = rollout_on_model(tiny_sac, model, targets, budget=40, stop_mm=0.5)
    assert_array_equal(batched.tips, direct.tips)
    assert_array_equal(batched.steps, direct.steps)


def test_evaluate_is_follow_without_homing(tiny_sac):
    """The RL evaluation is the one follow loop: same tips, true tips, commands and steps."""
    model = ConstantCurvature()
    targets = ReachableTargets(model).sample(np.random.default_rng(6), 4)
    # Targets of the nominal model, some beyond structure 2's workspace: not refused here.
    ctrl = AgentController(tiny_sac, budget=25, stop_mm=0.3, max_distance=None)
    ev = evaluate(ctrl, make_robot("sim:structure2", seed=3), targets)
    fo = follow(ctrl, make_robot("sim:structure2", seed=3), targets, continuous=True)
    assert fo.home_tips is None
    assert_array_equal(ev.tips, fo.tips)
    assert_array_equal(ev.true_tips, fo.true_tips)
    assert_array_equal(ev.steps, fo.steps)
    for a, b in zip(ev.commands, fo.commands):
        assert_array_equal(a, b)
    s = ev.summary()
    assert s["targets"] == 4 and s["steps_max"] == int(fo.steps.max())
    assert s["mean_mm"] == fo.summary()["measured_error"]["mean_mm"] and s["true"]["mean_mm"] == fo.summary()["true_error"]["mean_mm"]
    assert set(s) >= {"mean_mm", "median_mm", "max_mm", "min_mm", "p99_mm", "within_0.5mm", "distinct_final_commands"}
    # The noise-free tips differ from the measured ones on a noisy robot.
    assert not np.allclose(ev.true_tips, ev.tips)


class TrackedRobot(Robot):
    """The model seen by a tracker: rotated, shifted, and with cables 2 and 3 swapped."""

    name = "tracked"
    frame = "tracker"

    def __init__(self, R, t, order=(0, 2, 1)):
        self.cc = ConstantCurvature()  # in its base frame: not this robot's model (it has none, as a bench)
        self.rails = self.cc.rails
        self.R, self.t, self.order = R, t, list(order)
        super().__init__()

    def _home(self):
        pass

    def _move(self, command):
        pass

    def measure(self, frames=None):
        return self.R @ self.cc.forward(self.position[self.order]) + self.t


def _rotation():
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec([0.3, -1.2, 0.4]).as_matrix()


def test_frame_fit_and_probe_recover_rotation_and_cable_labels(tiny_sac):
    R, t = _rotation(), np.array([-40.0, -150.0, 270.0])
    pts = np.random.default_rng(0).normal(size=(10, 3))
    fit = fit_frame(pts, pts @ R.T + t)
    assert_allclose(fit.rotation, R, atol=1e-9) and fit.rms_mm < 1e-9
    robot = TrackedRobot(R, t)
    fit = probe_frame(robot, ConstantCurvature())
    assert fit.cable_order == (0, 2, 1) and fit.rms_mm < 1e-6
    assert_allclose(fit.rotation, R, atol=1e-6)
    # The agent on the tracked robot does what it does on the model, in the tracker frame.
    model = ConstantCurvature()
    target = model.forward(np.array([4.0, 0.0, 7.0]))
    ctrl = AgentController(tiny_sac, budget=30, stop_mm=0.0)
    on_model = ctrl.reach(make_robot("cc"), target)
    on_tracked = ctrl.reach(robot, R @ target + t)
    assert_allclose(on_tracked.tip, R @ on_model.tip + t, atol=1e-6)
    assert_allclose(on_tracked.commands[:, [0, 2, 1]], on_model.commands, atol=1e-9)
    # A known fit is used as given: no probe moves, the same rollout.
    known = AgentController(tiny_sac, budget=30, stop_mm=0.0, frame_fit=fit)
    assert known.frame == ctrl.frame == "base" and known.frame_for(robot) is fit and not known.frame_fits
    assert_allclose(known.reach(robot, R @ target + t).commands, on_tracked.commands, atol=1e-9)


def test_short_training_beats_a_random_policy():
    """A seeded 6,000-step SAC run must end far closer to unseen targets than random actions."""
    preset = _tiny("goal-sac", learning_starts=1000)
    agent, episodes = train_agent(preset, timesteps=6000, seed=0, progress=False)
    model = ConstantCurvature()
    targets = ReachableTargets(model).sample(np.random.default_rng(99), 50)
    trained = rollout_on_model(agent, model, targets, budget=100, stop_mm=0.0).errors(targets)

    class Random:
        task = agent.task
        rng = np.random.default_rng(0)

        def act(self, obs):
            return self.rng.uniform(-1, 1, (len(obs), 3))

    random = rollout_on_model(Random(), model, targets, budget=100, stop_mm=0.0).errors(targets)
    assert np.mean(trained) < 0.2 * np.mean(random)
    assert np.mean(trained) < 5.0  # mm; the full preset reaches ~0.01 mm (benchmarks/rl_agents.py)
