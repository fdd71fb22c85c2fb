"""RL agents on the reaching MDP: presets, training with Stable-Baselines3, save and load.

Presets
-------
``thesis-dqn``
    Algorithm 4 as the thesis describes it: DQN, three hidden layers of 340 with ReLU, Adam,
    replay memory 10,000, minibatches of 100, a gradient step every environment step, a target
    network copied every ``target_update_interval`` steps, epsilon-greedy from 1 decaying per
    episode, 1500 episodes of at most 400 steps, one fixed target (:func:`~.env.thesis_target`),
    the thesis's state, actions and reward (:mod:`.mdp`). What the thesis leaves open (learning
    rate, discount, decay rate, update interval) is set to common defaults and recorded in the
    agent's config.
``goal-sac`` (the default: the improved agent)
    SAC on the ``goal`` task: goal-conditioned observations (error at two scales and the
    current displacements), continuous incremental actions with steps that shrink near the
    target, targets drawn across the reachable workspace, a log-distance reward. Chosen by
    measurement against TD3 and the thesis DQN (``docs/results-rl.md``).

Checkpoints are folders: ``agent.json`` (preset, task, network, training summary, units,
version) and ``policy.safetensors`` (the policy's weights), read and written by
:mod:`tendonlab.control.learned.checkpoint`; loading rebuilds the network from the JSON and loads
the weights, with no pickle.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from tendonlab._version import __version__
from tendonlab.control.base import ControllerError
from tendonlab.control.learned.checkpoint import AGENT_FILE, POLICY_FILE, build, header_field, read_agent, write_agent
from tendonlab.control.rl.mdp import ReachTask
from tendonlab.control.rl.targets import ReachableTargets
from tendonlab.kinematics import ConstantCurvature
from tendonlab.rails import Rails

ALGOS = ("dqn", "sac", "td3")


@dataclass(frozen=True)
class AgentPreset:
    """A named training recipe: algorithm, task, targets, size of the run, hyper-parameters.

    Examples
    --------
    >>> preset = PRESETS["thesis-dqn"]
    >>> preset.algo, preset.targets, preset.net_arch, preset.max_episodes, preset.reach_task().kind
    ('dqn', 'fixed', (340, 340, 340), 1500, 'thesis')
    >>> preset.to_dict()["hyper"]["buffer_size"]
    10000
    """

    name: str
    algo: str
    task: dict
    #: "fixed" (the thesis's one target), "reachable" (the canonical surface) or "mixed"
    #: (surface and compressed volume, jittered off the reachable set: :class:`MixedTargets`)
    targets: str
    timesteps: int
    description: str
    n_envs: int = 1
    max_episodes: int | None = None
    hyper: dict = field(default_factory=dict)
    net_arch: tuple = (256, 256)
    #: DQN only: epsilon after episode k is max(eps_min, eps_decay**k).
    eps_decay: float = 0.995
    eps_min: float = 0.01

    def reach_task(self) -> ReachTask:
        """The preset's :class:`ReachTask` (actions, rails, observations, rewards)."""
        return ReachTask.from_dict(self.task)

    def to_dict(self) -> dict:
        """The preset as a JSON-ready dict (stored in an agent's ``agent.json``)."""
        out = asdict(self)
        out["net_arch"] = list(self.net_arch)
        return out


#: Off-policy settings shared by the goal-conditioned agents (chosen by benchmarks/rl_compare.py).
_GOAL_HYPER = {
    "learning_rate": 1e-3,
    "buffer_size": 200_000,
    "batch_size": 256,
    "learning_starts": 2000,
    "gamma": 0.9,
    "tau": 0.01,
    "train_freq": 1,
    "gradient_steps": 2,
}

PRESETS: dict[str, AgentPreset] = {
    "thesis-dqn": AgentPreset(
        name="thesis-dqn",
        algo="dqn",
        task=ReachTask.thesis().to_dict(),
        targets="fixed",
        timesteps=600_000,
        max_episodes=1500,
        description="Algorithm 4: DQN 3x340 ReLU, Adam, replay 10,000, minibatch 100, 1500 episodes x <= 400 steps, one target",
        net_arch=(340, 340, 340),
        hyper={
            "learning_rate": 1e-3,
            "buffer_size": 10_000,
            "batch_size": 100,
            "learning_starts": 100,
            "gamma": 0.99,
            "train_freq": 1,
            "gradient_steps": 1,
            "target_update_interval": 1000,
        },
    ),
    "goal-sac": AgentPreset(
        name="goal-sac",
        algo="sac",
        task=ReachTask.goal().to_dict(),
        targets="reachable",
        timesteps=30_000,
        n_envs=8,
        description="SAC, goal-conditioned error+displacement observation, incremental shrinking steps, random reachable targets",
        net_arch=(256, 256),
        hyper=dict(_GOAL_HYPER),
    ),
    "goal-sac-3d": AgentPreset(
        name="goal-sac-3d",
        algo="sac",
        task=ReachTask.goal(compress=True).to_dict(),
        targets="mixed",
        timesteps=30_000,
        n_envs=8,
        description="goal-sac that may also compress the backbone, trained on surface, volume and off-surface targets",
        net_arch=(256, 256),
        hyper=dict(_GOAL_HYPER),
    ),
    "goal-td3": AgentPreset(
        name="goal-td3",
        algo="td3",
        task=ReachTask.goal().to_dict(),
        targets="reachable",
        timesteps=60_000,
        n_envs=8,
        description="TD3 on the goal task (the alternative to goal-sac)",
        net_arch=(256, 256),
        hyper=dict(_GOAL_HYPER),
    ),
}
DEFAULT_PRESET = "goal-sac"


def get_preset(name: str) -> AgentPreset:
    """The preset named ``name`` (a key of :data:`PRESETS`); ValueError listing them otherwise.

    Examples
    --------
    >>> get_preset("goal-sac").algo, get_preset("goal-sac").n_envs
    ('sac', 8)
    >>> get_preset("ppo")
    Traceback (most recent call last):
    ...
    ValueError: RL preset 'ppo': unknown; choose one of thesis-dqn, goal-sac, goal-sac-3d, goal-td3
    """
    if name not in PRESETS:
        raise ValueError(f"RL preset {name!r}: unknown; choose one of {', '.join(PRESETS)}")
    return PRESETS[name]


# --------------------------------------------------------------------------- SB3 plumbing
def _algo_class(algo: str):
    from stable_baselines3 import SAC, TD3

    if algo == "dqn":
        return _EpisodicDQN
    return {"sac": SAC, "td3": TD3}[algo]


def _episodic_dqn_class():
    from stable_baselines3 import DQN

    class EpisodicDQN(DQN):
        """DQN whose epsilon decays per finished episode (Algorithm 4), not per step."""

        eps_decay: float = 0.995
        eps_min: float = 0.01

        def _on_step(self) -> None:
            super()._on_step()
            self.exploration_rate = max(self.eps_min, self.eps_decay**self._episode_num)
            self.logger.record("rollout/exploration_rate", self.exploration_rate)

    return EpisodicDQN


class _Lazy:
    """Builds the DQN subclass on first use, so importing this module does not import torch."""

    _cls = None

    def __call__(self, *a, **kw):
        if _Lazy._cls is None:
            _Lazy._cls = _episodic_dqn_class()
        return _Lazy._cls(*a, **kw)


_EpisodicDQN = _Lazy()


def _policy_kwargs(preset: AgentPreset) -> dict:
    import torch

    return {"net_arch": list(preset.net_arch), "activation_fn": torch.nn.ReLU}


def build_model(preset: AgentPreset, env, seed: int | None, *, verbose: int = 0, tensorboard_log: str | None = None):
    """A fresh Stable-Baselines3 model of ``preset`` (algorithm, network, hyper-parameters) on
    ``env``, seeded, on the CPU; ``tensorboard_log`` is SB3's (a folder, or None).

    Examples
    --------
    >>> from dataclasses import replace
    >>> from tendonlab.control.rl.training import training_env
    >>> tiny = replace(get_preset("goal-sac"), net_arch=(16, 16), n_envs=2)
    >>> env, where = training_env(tiny)
    >>> model = build_model(tiny, env, seed=0)
    >>> type(model).__name__, model.policy.net_arch, where
    ('SAC', [16, 16], 'batched model')
    """
    cls = _algo_class(preset.algo)
    kwargs = dict(preset.hyper)
    if preset.algo == "dqn":
        # The schedule is replaced by the per-episode decay; start at 1 as Algorithm 4 does.
        kwargs.update(exploration_initial_eps=1.0, exploration_final_eps=preset.eps_min)
    model = cls(
        "MlpPolicy", env, policy_kwargs=_policy_kwargs(preset), seed=seed, verbose=verbose, device="cpu", tensorboard_log=tensorboard_log, **kwargs
    )
    if preset.algo == "dqn":
        model.eps_decay = preset.eps_decay
        model.eps_min = preset.eps_min
    return model


# ----------------------------------------------------------------------------- the agent
class Agent:
    """A trained policy with the task it was trained on: numpy observations in, actions out.

    Examples
    --------
    >>> from dataclasses import replace
    >>> from tendonlab.control.rl.agents import get_preset
    >>> from tendonlab.control.rl.training import train_agent
    >>> preset = get_preset("goal-sac")
    >>> tiny = replace(preset, net_arch=(16, 16), n_envs=2, hyper={**preset.hyper, "learning_starts": 1000, "buffer_size": 1000})
    >>> agent, episodes = train_agent(tiny, timesteps=16, progress=False)   # 16 steps: an untrained policy, fast
    >>> agent.act(np.zeros((2, 9))).shape, agent.rails                  # goal task: (N, 9) in, (N, 3) increments out
    ((2, 3), Rails(n_cables=3, max_displacement=10.0))
    >>> loaded = Agent.load(agent.save("agent"))
    >>> bool(np.array_equal(loaded.act(np.zeros((1, 9))), agent.act(np.zeros((1, 9))))), loaded.preset == agent.preset
    (True, True)
    """

    def __init__(self, preset: AgentPreset, sb3_model, *, summary: dict | None = None, config: dict | None = None) -> None:
        self.preset = preset
        self.task = preset.reach_task()
        self.model = sb3_model
        self.summary = summary or {}
        self.config = config or {}

        self._layers: list | None = None

    @property
    def rails(self) -> Rails:
        """The rails of the agent's task (cables and travel, mm)."""
        return self.task.rails

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Greedy / deterministic actions for observations ``(N, k)``: ``(N,)`` indices or ``(N, n)``.

        Runs the policy's layers in numpy (float32): a rollout asks for one action at a time, and
        a torch call costs far more than these small matrix products. Equal to the torch policy
        (tested); the weights are read on first use, so train before acting.
        """
        x = np.asarray(obs, dtype=np.float32)
        if self._layers is None:
            self._layers = _numpy_layers(self.model, self.preset.algo)
        for kind, w, b in self._layers:
            if kind == "linear":
                x = x @ w + b
            elif kind == "relu":
                x = np.maximum(x, 0.0)
            else:
                x = np.tanh(x)
        if self.preset.algo == "dqn":
            return x.argmax(axis=1)
        return np.clip(x, -1.0, 1.0)

    def act_torch(self, obs: np.ndarray) -> np.ndarray:
        """The same as :meth:`act` through SB3's torch policy (the reference for the tests)."""
        import torch

        obs = np.asarray(obs, dtype=np.float32)
        with torch.no_grad():
            t = torch.as_tensor(obs)
            if self.preset.algo == "dqn":
                return self.model.q_net(t).argmax(dim=1).numpy()
            return np.clip(self.model.policy._predict(t, deterministic=True).numpy(), -1.0, 1.0)

    # ----------------------------------------------------------------------- save / load
    def save(self, path, *, overwrite: bool = False) -> Path:
        """Write ``path/agent.json`` and ``path/policy.safetensors``; refuses to overwrite an agent
        unless ``overwrite``."""
        state = {k: v.detach().cpu().contiguous().numpy() for k, v in self.model.policy.state_dict().items()}
        meta = {
            "tendonlab": __version__,
            "units": {"lengths": "mm", "observation": "see task", "action": "see task"},
            "preset": self.preset.to_dict(),
            "summary": self.summary,
            "config": self.config,
        }
        return write_agent(path, meta, state, overwrite=overwrite)

    @classmethod
    def load(cls, path) -> "Agent":
        """The agent of a folder written by :meth:`save` (no pickle)."""
        import torch

        meta, tensors = read_agent(path)
        where = Path(path) / AGENT_FILE
        p = dict(header_field(meta, "preset", dict, where))
        p["net_arch"] = tuple(header_field(p, "net_arch", list, f"{where}: preset"))
        preset = build(AgentPreset, p, where, "preset")
        try:
            preset.reach_task()
        except (KeyError, TypeError, ValueError) as exc:
            raise ControllerError(f"{where}: field 'preset.task': {exc}") from None
        summary = header_field(meta, "summary", dict, where, default={})
        config = header_field(meta, "config", dict, where, default={})
        env = _spaces_env(preset)
        model = build_model(preset, env, seed=0)
        try:
            model.policy.load_state_dict({k: torch.from_numpy(v) for k, v in tensors.items()}, strict=True)
        except (RuntimeError, TypeError) as exc:
            raise ControllerError(f"{Path(path) / POLICY_FILE}: the weights do not fit the preset's network ({exc})") from None
        model.policy.set_training_mode(False)
        return cls(preset, model, summary=summary, config=config)


def _numpy_layers(model, algo: str) -> list:
    """The deterministic policy as ``[(kind, W, b)]`` numpy layers (``x @ W + b``, ReLU, tanh)."""
    import torch

    if algo == "dqn":
        modules = list(model.q_net.q_net)
    elif algo == "sac":
        modules = [*model.actor.latent_pi, model.actor.mu, torch.nn.Tanh()]  # mean action, squashed
    else:
        modules = list(model.actor.mu)  # TD3: Linear/ReLU ... Tanh
    layers = []
    for m in modules:
        if isinstance(m, torch.nn.Linear):
            layers.append(("linear", m.weight.detach().cpu().numpy().T.copy(), m.bias.detach().cpu().numpy().copy()))
        elif isinstance(m, torch.nn.ReLU):
            layers.append(("relu", None, None))
        elif isinstance(m, torch.nn.Tanh):
            layers.append(("tanh", None, None))
        else:
            raise TypeError(f"policy layer {type(m).__name__} has no numpy form")
    return layers


def _spaces_env(preset: AgentPreset):
    """A one-episode model environment: only its spaces are used, to rebuild a network."""
    from tendonlab.control.rl.vec_env import ModelVecEnv  # lazy: stable_baselines3

    task = preset.reach_task()
    model = ConstantCurvature(n_cables=task.n_cables, max_displacement=task.max_displacement)
    return ModelVecEnv(model, task, ReachableTargets(model, task.n_cables, task.max_displacement), n_envs=1, seed=0)
