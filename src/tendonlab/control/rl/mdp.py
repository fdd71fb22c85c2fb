"""The reaching MDP, batch-first: actions, rail keeping, observations and rewards.

One :class:`ReachTask` holds everything that defines the MDP except the robot; the Gymnasium
environment on a :class:`~tendonlab.robots.base.Robot` (:mod:`.env`) and the batched model
environment (:mod:`.vec_env`) both call it, so they cannot drift apart.

Two tasks are built in:

``thesis`` (section 4.2, eq. 4.6-4.8)
    * State ``(dx, dy, dz) = target - tip`` in mm.
    * 12 discrete actions (:func:`thesis_actions`): the six mixed-sign combinations of +/-0.1 mm on
      the three cables (one cable pulled and two released, or two pulled and one released), then
      the same six with +/-0.2 mm. The thesis's printed list has duplicates (a9-a11 repeat a6)
      and an all-negative a5; the prose defines the set used here (see
      ``../shared/reference/README.md``). a0-a4 are the thesis's; a5 is ``(+, -, -)``.
    * Reward eq. 4.6: ``-delta/delta_max + mu + bonus`` with ``mu = +1`` closer, ``-1`` farther,
      ``0`` unchanged (eq. 4.8), and the bonus terms added up: ``+1`` within 0.5 mm (the
      episode ends, terminated), ``+1`` within 0.6 mm but not 0.5 mm, ``-1`` when the command is
      still the start command ("stuck at the start"), ``-1`` when the step budget ends without
      reaching 0.5 mm (truncated).
* ``goal`` (the improved agent)
    * Observation: the tip-to-target error at two scales (``error / 20 mm`` clipped to +/-10, and
      ``tanh(error / 0.5 mm)`` for resolution near the target) and the current displacements
      scaled to [-1, 1]. It needs no absolute position, so it is the same in any frame that
      shares the model's orientation (see :mod:`.frames` for robots measured in a tracker frame).
    * Continuous incremental actions in [-1, 1]^n: ``delta_d = a * step_max * shrink`` where
      ``shrink = clip(|error| / shrink_radius, shrink_min, 1)``: steps shrink near the target, so
      the bias of the network near zero error moves the tip by far less than the tolerance.
    * Reward ``-log(1 + delta / 0.1 mm) / log(1 + 1000)``: about -1 at 100 mm, -0.35 at 1 mm,
      -0.1 at 0.1 mm, still sloped at 0.01 mm, so precision keeps paying.

Rails. A displacement is a pull ``>= 0``; every action of the thesis releases at least one
cable, so from home (all zero) each would leave the rail. Pulling all cables equally does not
bend the robot (the bending vector ``sum_i d_i e_i`` is unchanged because ``sum_i e_i = 0``), so the
task keeps commands on the rails without changing the bend the agent chose:

* ``thesis``: ``d + delta`` is raised by the least equal pull that brings every cable to ``>= 0``
  (the compression it adds is kept, as on the thesis's model with cable lengths).
* ``goal``: ``d + delta`` is made canonical (smallest pull at zero), the form of the measured
  datasets and of the model's reachable surface; with ``compress=True`` it is raised like the
  thesis task instead, so the agent may also compress the backbone (reach below the surface).

A step that would take a cable above the rail maximum is refused: the robot does not move and the
step's ``info["blocked"]`` is True. No command is ever clipped.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field

import numpy as np
from gymnasium import spaces

from tendonlab.kinematics.base import ForwardMap
from tendonlab.kinematics.grid import action_grid
from tendonlab.rails import ROUNDOFF_MM, Rails

TASKS = ("thesis", "goal")

#: The thesis's step sizes (mm) of the discrete actions, small first.
THESIS_STEPS_MM = (0.1, 0.2)
#: Tolerances of eq. 4.6 (mm): reached, and "near" (the +1 without ending the episode).
THESIS_REACHED_MM = 0.5
THESIS_NEAR_MM = 0.6
#: Error scale of the goal reward (mm) and the distance at which it is about -1.
GOAL_REWARD_SCALE_MM = 0.1
GOAL_REWARD_FAR_MM = 100.0


def thesis_actions(steps=THESIS_STEPS_MM) -> np.ndarray:
    """The 12 thesis actions ``(12, 3)`` mm: mixed-sign combinations of each step size.

    Order within a step size: ``(+,+,-), (+,-,+), (-,+,+), (-,-,+), (-,+,-), (+,-,-)``
    (a0-a4 as printed in the thesis; a5 corrected, see the module docstring).

    Examples
    --------
    >>> actions = thesis_actions()
    >>> actions.shape, actions[0], actions[6]                           # a0 and a6, mm
    ((12, 3), array([ 0.1,  0.1, -0.1]), array([ 0.2,  0.2, -0.2]))
    """
    signs = np.array([(1, 1, -1), (1, -1, 1), (-1, 1, 1), (-1, -1, 1), (-1, 1, -1), (1, -1, -1)], dtype=float)
    return np.concatenate([signs * s for s in steps])


def _mixed_signs_are_complete() -> bool:
    """Sanity of the list above: every mixed-sign triple exactly once (used by the tests)."""
    mixed = {p for p in itertools.product((1, -1), repeat=3) if len(set(p)) == 2}
    listed = {tuple(int(v) for v in np.sign(a)) for a in thesis_actions()[:6]}
    return mixed == listed and len(listed) == 6


def keep_on_rails(d: np.ndarray, delta: np.ndarray, rails: Rails, *, canonical: bool) -> tuple[np.ndarray, np.ndarray]:
    """New commands for ``d + delta`` ``(N, n)`` mm kept on the rails, and which were refused.

    ``canonical=False`` raises each row by the least equal pull that makes it ``>= 0``;
    ``canonical=True`` shifts each row so its smallest pull is zero. Rows that would then exceed
    the rail maximum are refused: their old command is returned and ``blocked`` is True.

    Examples
    --------
    >>> from tendonlab.rails import Rails
    >>> d, blocked = keep_on_rails(np.zeros((2, 3)), np.array([[0.1, 0.1, -0.1], [10.5, 0, 0]]), Rails(3, 10.0), canonical=False)
    >>> d, blocked                                                      # row 1 would leave the 10 mm rail
    (array([[0.2, 0.2, 0. ], [0. , 0. , 0. ]]), array([False,  True]))
    """
    new = d + delta
    low = new.min(axis=1, keepdims=True)
    new = new - low if canonical else new - np.minimum(low, 0.0)
    # Float round-off of the shift must not make a cable -1e-17 mm.
    new = np.where(np.abs(new) < ROUNDOFF_MM, 0.0, new)
    blocked = new.max(axis=1) > rails.max_displacement + ROUNDOFF_MM
    out = np.where(blocked[:, None], d, np.minimum(new, rails.max_displacement))
    return out, blocked


@dataclass(frozen=True)
class ReachTask:
    """The MDP of reaching one target (see the module docstring). All lengths in mm.

    Examples
    --------
    >>> task = ReachTask.thesis()
    >>> task.action_space, task.observation_space.shape
    (Discrete(12), (3,))
    >>> task.apply(np.zeros((1, 3)), task.deltas([0], np.zeros((1, 3))))   # a0 from home: commands (N, 3) mm, refused
    (array([[0.2, 0.2, 0. ]]), array([False]))
    >>> reward, terminated, truncated = task.rewards(np.array([0.4, 5.0]), np.array([1.0, 4.0]),
    ...                                              np.array([False, False]), np.array([False, True]))
    >>> np.round(reward, 3), terminated, truncated                      # reached; farther at the last step
    (array([ 1.997, -2.033]), array([ True, False]), array([False,  True]))
    >>> goal = ReachTask.goal()
    >>> goal.max_steps, goal.observation_space.shape, np.round(goal.goal_reward([100.0, 1.0, 0.1]), 3)
    (100, (9,), array([-1.   , -0.347, -0.1  ]))
    """

    kind: str = "thesis"
    n_cables: int = 3
    max_displacement: float = 10.0
    max_steps: int = 400
    reached_mm: float = THESIS_REACHED_MM
    near_mm: float = THESIS_NEAR_MM
    #: Normaliser of eq. 4.7; the largest tip-to-target distance on the workspace.
    delta_max: float = 150.0
    #: End the episode (terminated) within ``reached_mm``. The goal task trains without it, so
    #: that it keeps improving below 0.5 mm.
    terminate_on_reach: bool = True
    step_max: float = 0.5
    shrink_radius: float = 2.0
    shrink_min: float = 0.02
    #: Goal task: keep the equal pull (compression) the increments ask for, as the thesis task
    #: does, instead of making every command canonical. Compression lowers the tip along the
    #: backbone, so targets below the canonical surface become reachable.
    compress: bool = False
    rails: Rails = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.kind not in TASKS:
            raise ValueError(f"task kind {self.kind!r}: choose one of {', '.join(TASKS)}")
        if self.kind == "thesis" and self.n_cables != 3:
            raise ValueError(f"the thesis task has 3 cables, got n_cables={self.n_cables}")
        for name in ("max_steps", "reached_mm", "near_mm", "delta_max", "step_max", "shrink_radius"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"task {name} must be a positive number, got {value}")
        if not 0 < self.shrink_min <= 1:
            raise ValueError(f"task shrink_min must be in (0, 1], got {self.shrink_min}")
        object.__setattr__(self, "rails", Rails(self.n_cables, self.max_displacement))

    @classmethod
    def thesis(cls, **kw) -> "ReachTask":
        """The thesis's task (section 4.2); ``kw`` overrides fields."""
        return cls(kind="thesis", **kw)

    @classmethod
    def goal(cls, **kw) -> "ReachTask":
        """The goal-conditioned task (100 steps, no early end on reaching); ``kw`` overrides fields."""
        kw.setdefault("max_steps", 100)
        kw.setdefault("terminate_on_reach", False)
        return cls(kind="goal", **kw)

    @classmethod
    def named(cls, name: str, *, goal_conditioned: bool = False) -> "ReachTask":
        """The default task of ``name`` (``"thesis"`` or ``"goal"``); with ``goal_conditioned``
        the goal task whose steps do not shrink near the target (``shrink_min=1``), as the dict
        observation needs. Example: ``ReachTask.named("goal").max_steps == 100``."""
        if name == "thesis":
            return cls.thesis()
        if name == "goal":
            return cls.goal(shrink_min=1.0) if goal_conditioned else cls.goal()
        return cls(kind=name)

    def to_dict(self) -> dict:
        """The task's fields, JSON-ready (``rails`` follows from them)."""
        return {k: v for k, v in asdict(self).items() if k != "rails"}

    @classmethod
    def from_dict(cls, data: dict) -> "ReachTask":
        """The task of :meth:`to_dict`'s output; ValueError naming unknown fields."""
        known = {f for f in cls.__dataclass_fields__ if f != "rails"}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"task: unknown field(s) {sorted(unknown)}; known: {sorted(known)}")
        return cls(**data)

    # ------------------------------------------------------------------------- spaces
    @property
    def action_space(self) -> spaces.Space:
        """The 12 thesis actions (``Discrete``), or ``Box(-1, 1, (n,))`` increments for the goal task."""
        if self.kind == "thesis":
            return spaces.Discrete(len(thesis_actions()))
        return spaces.Box(-1.0, 1.0, (self.n_cables,), dtype=np.float32)

    @property
    def observation_space(self) -> spaces.Box:
        """The bounds of :meth:`observe`: the raw error ``(3,)`` mm (thesis), or the scaled
        error at two scales and the scaled displacements ``(6 + n,)`` (goal)."""
        if self.kind == "thesis":
            # A tip-to-target difference cannot exceed the rail-limited workspace; the bound is
            # loose on purpose (the thesis feeds raw mm).
            return spaces.Box(-1000.0, 1000.0, (3,), dtype=np.float32)
        low = np.concatenate([np.full(3, -10.0), np.full(3, -1.0), np.full(self.n_cables, -1.0)])
        return spaces.Box(low.astype(np.float32), -low.astype(np.float32), dtype=np.float32)

    # ----------------------------------------------------------------------- dynamics
    def deltas(self, actions, errors: np.ndarray) -> np.ndarray:
        """Displacement increments ``(N, n)`` mm for a batch of actions and errors ``(N, 3)``."""
        if self.kind == "thesis":
            index = np.asarray(actions, dtype=np.int64).reshape(-1)
            table = thesis_actions()
            if index.min() < 0 or index.max() >= len(table):
                raise ValueError(f"thesis action index must be 0..{len(table) - 1}, got {index.tolist()}")
            return table[index]
        a = np.asarray(actions, dtype=float).reshape(-1, self.n_cables)
        if not np.isfinite(a).all():
            raise ValueError(f"goal action is not finite: {a.tolist()}")
        # Actions outside [-1, 1] are refused, not clipped: SB3 clips to the space before stepping.
        if np.abs(a).max() > 1.0 + 1e-6:
            raise ValueError(f"goal action must lie in [-1, 1], got max |a| = {np.abs(a).max():g}")
        dist = np.linalg.norm(errors, axis=1, keepdims=True)
        shrink = np.clip(dist / self.shrink_radius, self.shrink_min, 1.0)
        return a * self.step_max * shrink

    def apply(self, d: np.ndarray, deltas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Commands after the increments, kept on the rails; and which steps were refused."""
        return keep_on_rails(d, deltas, self.rails, canonical=self.kind == "goal" and not self.compress)

    def observe(self, errors: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Observations ``(N, k)`` float32 from errors ``(N, 3)`` mm (target - tip) and commands."""
        if self.kind == "thesis":
            return np.clip(errors, -1000.0, 1000.0).astype(np.float32)
        scaled = d / self.max_displacement * 2.0 - 1.0
        return np.concatenate(
            [np.clip(errors / 20.0, -10.0, 10.0), np.tanh(errors / 0.5), scaled], axis=1
        ).astype(np.float32)

    # ----------------------------------------------------------- goal-conditioned (HER)
    def check_goal_conditioned(self) -> None:
        """Refuse a task whose dict observation would mislead hindsight relabelling: only the
        ``goal`` task's reward is a function of (achieved, desired) alone, and its steps must not
        depend on the target (``shrink_min = 1``: no shrinking near it), or a relabelled
        transition would not be one the robot could have made."""
        if self.kind != "goal":
            raise ValueError(f"a goal-conditioned dict observation needs the goal task, got task kind {self.kind!r}")
        if self.shrink_min != 1.0:
            raise ValueError(
                f"a goal-conditioned dict observation needs steps that do not depend on the target: "
                f"task shrink_min = {self.shrink_min:g}, must be 1 (ReachTask.goal(shrink_min=1.0))"
            )

    def goal_observation_space(self) -> spaces.Dict:
        """The dict observation of :meth:`observe_goals`: ``observation`` the displacements scaled
        to [-1, 1] ``(n,)``, ``achieved_goal`` the tip and ``desired_goal`` the target ``(3,)`` mm."""
        goal = spaces.Box(-1000.0, 1000.0, (3,), dtype=np.float64)
        return spaces.Dict(
            {
                "observation": spaces.Box(-1.0, 1.0, (self.n_cables,), dtype=np.float32),
                "achieved_goal": goal,
                "desired_goal": goal,
            }
        )

    def observe_goals(self, tips: np.ndarray, targets: np.ndarray, d: np.ndarray) -> dict[str, np.ndarray]:
        """Dict observations of a batch: tips and targets ``(N, 3)`` mm, commands ``(N, n)`` mm ->
        ``{"observation": (N, n) float32, "achieved_goal": (N, 3), "desired_goal": (N, 3)}`` (goals
        float64, so that a reward recomputed from them is the step's reward exactly)."""
        return {
            "observation": (np.asarray(d) / self.max_displacement * 2.0 - 1.0).astype(np.float32),
            "achieved_goal": np.array(tips, dtype=np.float64),
            "desired_goal": np.array(targets, dtype=np.float64),
        }

    def goal_reward(self, dist) -> np.ndarray:
        """The goal task's reward of tip-to-target distances ``dist`` (mm, any shape):
        ``-log(1 + dist / 0.1 mm) / log(1 + 1000)``."""
        dist = np.asarray(dist, dtype=float)
        return -np.log1p(dist / GOAL_REWARD_SCALE_MM) / math.log1p(GOAL_REWARD_FAR_MM / GOAL_REWARD_SCALE_MM)

    def rewards(
        self,
        dist: np.ndarray,
        prev_dist: np.ndarray,
        at_start: np.ndarray,
        last_step: np.ndarray,
        *,
        delta_max: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(reward, terminated, truncated)`` of a batch of steps: all ``(N,)``.

        ``dist`` / ``prev_dist``: tip-to-target distance after / before the step (mm);
        ``at_start``: the command is the start command; ``last_step``: the step budget is spent;
        ``delta_max``: per-row normaliser of eq. 4.7 (default the task's ``delta_max``).
        """
        reached = dist < self.reached_mm
        terminated = reached if self.terminate_on_reach else np.zeros_like(reached)
        truncated = last_step & ~terminated
        if self.kind == "goal":
            return self.goal_reward(dist), terminated, truncated
        mu = np.sign(prev_dist - dist)  # eq. 4.8: +1 closer, -1 farther, 0 unchanged
        bonus = np.where(reached, 1.0, np.where(dist < self.near_mm, 1.0, 0.0))
        bonus = bonus - at_start.astype(float) - (truncated & ~reached).astype(float)
        norm = self.delta_max if delta_max is None else np.asarray(delta_max, dtype=float)
        r = -np.minimum(dist / norm, 1.0) + mu + bonus
        return r, terminated, truncated


def workspace_delta_max(model: ForwardMap, target, rails: Rails, step: float = 1.0) -> float:
    """Eq. 4.7's ``delta_max`` (mm) for one target ``(3,)`` mm: its largest distance to the
    model's tips on the full grid at ``step`` mm.

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> from tendonlab.rails import Rails
    >>> round(workspace_delta_max(ConstantCurvature(), [0.0, 0.0, 110.0], Rails(3, 10.0), step=2.5), 2)
    69.16
    """

    grid = action_grid(rails.n_cables, step, rails.max_displacement, canonical=False)
    tips = np.asarray(model.forward(grid))
    return float(np.linalg.norm(tips - np.asarray(target, dtype=float)[None, :], axis=1).max())
