"""The ``agent:PATH`` controller: a trained RL agent as a closed-loop :class:`Controller`.

:meth:`AgentController.reach` homes the robot, then repeats *measure the tip, observe, act* for
at most ``budget`` steps, sending every command through :meth:`Robot.move`; it stops early when
the measured tip is within ``stop_mm`` of the target. It returns every command sent, the final
measured tip and the steps taken (refused steps included). :meth:`AgentController.predict` is
the open-loop use (Algorithm 8): the same rollout on the agent's model, returning the final
commands; :meth:`AgentController.reach_many` is that rollout on a given noise-free model.

On a robot measured in a tracker frame the errors are rotated into the model frame and the
cables relabelled (:mod:`.frames`): with ``frame_fit`` if given, else fitted once per robot from 13
probe moves (:func:`~.frames.probe_frame`). Base-frame robots (models, simulated structures) are
used as they are: their frame and labelling are the model's. So :meth:`AgentController.reach`
takes targets in the robot's frame, whichever it is, while :meth:`AgentController.predict` and
:meth:`AgentController.reach_many` roll out on a base-frame model and take base-frame targets
(``frame == "base"``); a tracker-frame target or model there is refused, naming both frames.

Targets farther than ``max_distance`` mm from the reachable workspace are refused before the
rollout moves the robot by the safety gate (:class:`~tendonlab.control.gate.SafetyGate`), as
for the other controllers: judged by the robot's workspace on a robot with a model (a
simulation, a data twin), by the agent's model for :meth:`AgentController.predict` and on a bench
(through its frame fit, which the rollout needs anyway): :meth:`AgentController.workspace`.
"""

from __future__ import annotations

import numpy as np

from tendonlab.control.base import BatchReach, Controller, ControllerError, Reach
from tendonlab.control.rl.agents import Agent
from tendonlab.control.rl.frames import FrameFit, probe_frame
from tendonlab.control.rl.rollout import rollout_on_model
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.base import ForwardMap
from tendonlab.kinematics.reachability import DEFAULT_MAX_DISTANCE_MM, ReachableSurface, check_targets
from tendonlab.robots.base import Robot

#: Default stop tolerance of the goal agent (mm): well below the 0.1 mm target on the model; on
#: noisy robots it is rarely met, and the agent uses its whole budget refining.
GOAL_STOP_MM = 0.02
GOAL_BUDGET = 200


class AgentController(Controller):
    """Roll an :class:`Agent` out per target; see the module docstring.

    ``budget``: most steps per target (default the task's or :data:`GOAL_BUDGET`); ``stop_mm``:
    stop once the measured tip is this close (mm); ``frame_fit``: a known relation between a
    tracker-frame robot and the agent's model (default: probed once per robot); ``model``: the
    noise-free map of :meth:`predict` (default the nominal constant-curvature model); ``home_first``:
    home the robot before each rollout unless it is home already; ``max_distance``: refuse targets
    farther than this from the reachable workspace (mm; None: never). Targets of :meth:`predict`
    are in the base frame of the model (``frame == "base"``); :meth:`reach` takes them in the
    robot's frame (tracker-frame robots are handled by the fit).

    Examples
    --------
    >>> from dataclasses import replace
    >>> from tendonlab.control.rl.agents import get_preset
    >>> from tendonlab.control.rl.training import train_agent
    >>> preset = get_preset("goal-sac")
    >>> tiny = replace(preset, net_arch=(16, 16), n_envs=2, hyper={**preset.hyper, "learning_starts": 1000, "buffer_size": 1000})
    >>> agent, episodes = train_agent(tiny, timesteps=16, progress=False)   # 16 steps: an untrained policy, fast
    >>> from tendonlab import ConstantCurvature, make_robot
    >>> controller = AgentController(agent, budget=5)
    >>> controller.name, controller.budget, controller.stop_mm, controller.frame
    ('agent', 5, 0.02, 'base')
    >>> target = ConstantCurvature().forward(np.array([2.0, 0.0, 0.0]))     # (3,) mm
    >>> controller.predict(target[None, :]).shape                          # open loop on the model: (N, 3) mm
    (1, 3)
    >>> reach = controller.reach(make_robot("cc"), target)                  # closed loop on a robot
    >>> reach.commands.shape, reach.steps
    ((5, 3), 5)
    """

    def __init__(
        self,
        agent: Agent,
        *,
        budget: int | None = None,
        stop_mm: float | None = None,
        frame_fit: FrameFit | None = None,
        model: ForwardMap | None = None,
        home_first: bool = True,
        max_distance: float | None = DEFAULT_MAX_DISTANCE_MM,
        name: str = "agent",
    ) -> None:
        self.agent = agent
        task = agent.task
        self.rails = task.rails
        thesis = task.kind == "thesis"
        self.budget = int(budget if budget is not None else (task.max_steps if thesis else GOAL_BUDGET))
        self.stop_mm = float(stop_mm if stop_mm is not None else (task.reached_mm if thesis else GOAL_STOP_MM))
        if self.budget < 1 or not self.stop_mm >= 0:
            raise ValueError(f"agent controller: budget must be >= 1 and stop_mm >= 0, got {self.budget}, {self.stop_mm}")
        self.model = model if model is not None else ConstantCurvature(n_cables=task.n_cables, max_displacement=task.max_displacement)
        self.frame_fit = frame_fit
        self.frame_fits: dict[int, FrameFit] = {}
        self.home_first = home_first
        self.max_distance = max_distance
        self._surfaces: dict[int, tuple[object, ReachableSurface]] = {}  # id -> (robot or model, its surface)
        self.name = name

    @classmethod
    def load(cls, path, **kw) -> "AgentController":
        """The controller of the agent folder ``path`` (:meth:`Agent.load`), named ``agent:PATH``;
        ``kw`` as for the constructor."""
        return cls(Agent.load(path), name=f"agent:{path}", **kw)

    # ---------------------------------------------------------------------- open loop
    def predict(self, targets) -> np.ndarray:
        """Final commands of rollouts on the agent's model (base frame): ``(N, 3)`` -> ``(N, n)``."""
        pts = np.asarray(targets, dtype=float)
        single = pts.ndim == 1
        out = self.reach_many(self.model, pts).commands
        return out[0] if single else out

    def reach_many(self, model: ForwardMap, targets) -> BatchReach:
        """The greedy rollout from home for each target ``(N, 3)`` mm on a noise-free ``model``
        (base frame), batched: final commands ``(N, n)`` mm, final tips ``(N, 3)`` mm, steps ``(N,)``."""
        pts = check_targets(targets)
        self.check_model(model)
        return rollout_on_model(self.agent, model, pts, budget=self.budget, stop_mm=self.stop_mm)

    # ------------------------------------------------------------------- refusals
    def check_robot(self, robot: Robot) -> None:
        """Refuse a robot with other cables or rails; any frame is fine: :meth:`reach` fits a
        tracker frame (:meth:`frame_for`)."""
        self.check_rails(robot.rails, robot.name)

    def frame_fix(self, frame: str | None) -> str:
        """Base-frame targets for the open-loop rollout, or the closed loop on the robot, which fits its frame."""
        return ("give the targets in the agent's base frame, or reach them closed loop on the robot that measures in "
                f"that frame (tendonlab follow --controller {self.name} --robot SPEC): the agent fits the robot's frame "
                "from 13 probe moves")

    def workspace(self, robot: Robot | ForwardMap | None = None):
        """The workspace targets are judged by (:class:`~tendonlab.control.gate.SafetyGate`):
        the agent's model's (base frame) open loop (``robot`` None) or on a model; on a robot
        known only by measuring it (a bench), the agent's model's through the robot's frame fit
        (:meth:`frame_for`); None on a robot with a model of its own (the gate asks it). Each
        surface is built once."""
        if isinstance(robot, Robot) and robot.model is not None:
            return None
        where = robot if robot is not None and not isinstance(robot, Robot) else self.model
        kept = self._surfaces.get(id(where))
        if kept is None or kept[0] is not where:
            kept = self._surfaces[id(where)] = (where, ReachableSurface.of_map(where))  # keeps ``where`` alive
        fit = self.frame_for(robot) if isinstance(robot, Robot) else None
        return kept[1] if fit is None else _FittedSurface(kept[1], fit)

    # --------------------------------------------------------------------- closed loop
    def frame_for(self, robot: Robot) -> FrameFit | None:
        """How the robot's frame and cables relate to the model's (None for base-frame robots)."""
        if robot.frame == "base":
            return None
        if self.frame_fit is not None:
            return self.frame_fit
        if id(robot) not in self.frame_fits:
            self.frame_fits[id(robot)] = probe_frame(robot, self.model)
        return self.frame_fits[id(robot)]

    def reach(self, robot: Robot, target, *, frames: int | None = None) -> Reach:
        """The closed-loop rollout towards ``target`` ``(3,)`` mm on ``robot`` (module docstring),
        every measurement the mean of ``frames`` frames (None: the robot's default)."""
        self.check_robot(robot)
        target = check_targets(np.asarray(target, dtype=float).reshape(-1))
        if len(target) != 1:
            raise ControllerError(f"{self.name}: reach takes one target (3,) mm, got {len(target)}")
        target = target[0]
        task = self.agent.task
        fit = self.frame_for(robot)
        R = np.eye(3) if fit is None else fit.rotation
        to_model = (lambda d: d) if fit is None else fit.to_model_order
        to_robot = (lambda m: m) if fit is None else fit.to_robot_order
        if self.home_first and np.any(robot.position != 0):
            robot.home()  # from home, as Algorithm 8; skipped when the caller has just homed
        d = to_model(robot.position)  # the agent's own cable labels
        tip = np.asarray(robot.measure(frames=frames), dtype=float)
        sent: list[np.ndarray] = []
        steps = 0
        for _ in range(self.budget):
            if np.linalg.norm(target - tip) < self.stop_mm:
                break
            steps += 1
            err = ((target - tip) @ R)[None, :]  # R.T @ error: into the model frame
            action = self.agent.act(task.observe(err, d[None, :]))
            new, blocked = task.apply(d[None, :], task.deltas(action, err))
            if not blocked[0]:
                sent.append(robot.move(to_robot(new[0])))
                d = new[0]
            tip = np.asarray(robot.measure(frames=frames), dtype=float)
        commands = np.array(sent).reshape(-1, robot.n_cables)
        return Reach(commands=commands, tip=tip, steps=steps)


class _FittedSurface:
    """A base-frame surface seen through a robot's frame fit: ``project`` in the robot's frame."""

    def __init__(self, surface: ReachableSurface, fit: FrameFit) -> None:
        self.surface, self.fit = surface, fit

    def project(self, points) -> np.ndarray:
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        return self.fit.transform.apply(self.surface.project(self.fit.transform.apply_inverse(pts)))


def agent_controller(argument: str | None, options: dict) -> AgentController:
    """Factory of the controller SPEC ``agent:PATH``: ``argument`` the folder of a trained agent;
    ``options`` may hold ``budget`` (steps), ``stop_mm`` (mm), ``frame_fit`` (a :class:`FrameFit`),
    ``nearest`` (never refuse far targets) and ``max_distance`` (mm).

    Examples
    --------
    >>> from dataclasses import replace
    >>> from tendonlab.control.rl.agents import get_preset
    >>> from tendonlab.control.rl.training import train_agent
    >>> preset = get_preset("goal-sac")
    >>> tiny = replace(preset, net_arch=(16, 16), n_envs=2, hyper={**preset.hyper, "learning_starts": 1000, "buffer_size": 1000})
    >>> agent, episodes = train_agent(tiny, timesteps=16, progress=False)   # 16 steps: an untrained policy, fast
    >>> folder = agent.save("agent")
    >>> controller = agent_controller("agent", {"budget": 3, "nearest": True})
    >>> controller.budget, controller.max_distance
    (3, None)
    """
    if not argument:
        raise ControllerError("controller SPEC agent:PATH needs the folder of a trained agent (tendonlab train rl --out PATH)")
    kw = {k: options[k] for k in ("budget", "stop_mm", "frame_fit") if options.get(k) is not None}
    max_distance = None if options.get("nearest") else options.get("max_distance", DEFAULT_MAX_DISTANCE_MM)
    return AgentController.load(argument, max_distance=max_distance, **kw)

