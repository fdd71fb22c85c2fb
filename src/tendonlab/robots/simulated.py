"""A robot simulated on any kinematic model, with seeded non-idealities and the thesis presets.

Non-idealities (all in mm, all seeded through one ``numpy.random.Generator``):

* ``noise_std``: motion-capture noise, Gaussian, per axis, added to every measurement.
* ``backlash``: direction-dependent hysteresis: the effective pull of each cable follows the
  command through a dead band of this width (play in the runner and the cable), so a pull ends
  ``backlash/2`` short and a return home leaves ``backlash/2`` behind.
* ``homing_residual``: fraction of the last move's bend (cable-equivalent) that the structure keeps
  after homing: friction between rigid sub-segments holds part of the shape.
* ``homing_std``: random cable-equivalent error of each homing (repeatability of home).
* ``sag`` / ``sag_direction``: once the robot has moved, a slack structure no longer comes home
  straight but settles bent by this much (cable-equivalent mm of pull) towards this direction
  (rad about z, 0 along x): gravity on a horizontal robot whose homed cables hold it loosely.
* ``carryover``: fraction of the homing error that survives the next move (re-tensioned cables
  reset most of a rigid structure's memory).
* ``move_std``: random cable-equivalent error of each move (repeatability of a pose).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np

from tendonlab.errors import RobotError
from tendonlab.frames import frame_of
from tendonlab.kinematics.base import BackboneModel, KinematicModel
from tendonlab.kinematics.calibrated import CalibratedModel
from tendonlab.kinematics.constant_curvature import ConstantCurvature, cable_layout
from tendonlab.kinematics.pcc import PiecewiseConstantCurvature
from tendonlab.robots.base import Robot
from tendonlab.tracking.base import check_frames


@dataclass(frozen=True)
class NonIdealities:
    """How a simulated structure departs from its kinematic model (see the module docstring).

    Examples
    --------
    >>> NonIdealities.ideal().noise_std, NonIdealities(backlash=0.2).backlash
    (0.0, 0.2)
    >>> NonIdealities(noise_std=-1.0)
    Traceback (most recent call last):
    ...
    ValueError: non-ideality noise_std must be a finite number >= 0, got -1.0
    """

    noise_std: float = 0.1
    backlash: float = 0.0
    homing_residual: float = 0.0
    homing_std: float = 0.0
    sag: float = 0.0
    sag_direction: float = -np.pi / 2
    carryover: float = 0.0
    move_std: float = 0.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not np.isfinite(value) or (value < 0 and name != "sag_direction"):
                raise ValueError(f"non-ideality {name} must be a finite number >= 0, got {value}")

    @classmethod
    def ideal(cls) -> "NonIdealities":
        """No non-ideality at all: the robot is its model, noise-free."""
        return cls(noise_std=0.0)


class SimulatedRobot(Robot):
    """A Robot whose tip comes from ``model.forward`` of the effective cable pulls.

    ``model``: a :class:`~tendonlab.kinematics.KinematicModel` in the robot's frame (its rails
    are the robot's, its ``frame`` the robot's: ``"base"`` when it has none). The effective pull is the command passed through the backlash dead band
    plus the structure's current offset (homing error). ``measure()`` adds motion-capture noise;
    ``measure_markers()`` gives ``markers`` points along the backbone when the model is a
    :class:`~tendonlab.kinematics.BackboneModel`.

    Examples
    --------
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> robot = SimulatedRobot(ConstantCurvature(), NonIdealities.ideal(), seed=0)
    >>> robot.move([0.0, 0.0, 0.0]).round(3).tolist()
    [0.0, 0.0, 0.0]
    >>> robot.measure().round(3).tolist(), robot.frame
    ([0.0, 0.0, 110.0], 'base')
    """

    frame = "base"

    def __init__(
        self,
        model: KinematicModel,
        nonideal: NonIdealities | None = None,
        *,
        seed: int | np.random.Generator | None = None,
        name: str = "simulated",
        markers: int = 6,
    ) -> None:
        if not isinstance(model, KinematicModel):
            raise TypeError(
                f"simulated robot {name!r}: model must be a kinematic model (rails, forward, jacobian, to_dict), "
                f"got {type(model).__name__}"
            )
        self.model = model
        self.rails = model.rails
        self.frame = frame_of(model, "base")  # a calibrated model answers in the tracker frame
        self.name = name
        self.nonideal = nonideal if nonideal is not None else NonIdealities()
        self.markers = markers
        self._rng = np.random.default_rng(seed)
        super().__init__()
        n = self.rails.n_cables
        self._effective = np.zeros(n)  # command seen through the backlash dead band
        self._offset = np.zeros(n)  # the structure's memory: homing error, cable-equivalent mm
        self._has_moved = False  # the first home is the straight, hand-tensioned start

    # ------------------------------------------------------------------------ mechanics
    def _through_backlash(self, command: np.ndarray) -> None:
        half = self.nonideal.backlash / 2.0
        self._effective = np.clip(self._effective, command - half, command + half)

    def _home(self) -> None:
        ni = self.nonideal
        bend = self._effective + self._offset
        self._through_backlash(np.zeros(self.rails.n_cables))
        kept = ni.homing_residual * (bend - bend.mean()) + self._sag_pull()
        self._offset = kept + self._rng.normal(0.0, ni.homing_std, self.rails.n_cables) if ni.homing_std else kept

    def _sag_pull(self) -> np.ndarray:
        """Cable-equivalent pull of the sag bend: ``(2/n) * sag * cos(psi_i - direction)``."""
        ni = self.nonideal
        if not ni.sag or not self._has_moved:
            return np.zeros(self.rails.n_cables)
        n = self.rails.n_cables
        return (2.0 / n) * ni.sag * np.cos(self.cable_angles - ni.sag_direction)

    def _move(self, command: np.ndarray) -> None:
        ni = self.nonideal
        self._has_moved = True
        self._through_backlash(command)
        self._offset = ni.carryover * self._offset
        if ni.move_std:
            self._offset = self._offset + self._rng.normal(0.0, ni.move_std, self.rails.n_cables)

    @property
    def cable_angles(self) -> np.ndarray:
        """``(n,)`` rad: each cable's angle about the model's z axis, cable 1 first.

        The model's own layout (constant curvature, piecewise constant curvature: each cable's
        angle in its segment); for other models (a calibrated model, whose columns are the
        data's, in a turned frame) the thesis layout (90 degrees, 120 degree steps).
        """
        if isinstance(self.model, (ConstantCurvature, PiecewiseConstantCurvature)):
            return self.model.cable_angles
        return cable_layout(self.rails.n_cables)

    def effective_pull(self) -> np.ndarray:
        """The pull the structure feels (mm): command through the backlash plus its homing error."""
        return self._effective + self._offset

    # ------------------------------------------------------------------------- sensing
    def true_tip(self) -> np.ndarray:
        """The tip ``(3,)`` mm without measurement noise: for tests, evaluation and judging a tracker."""
        return self.tip_of(self.effective_pull())

    def tip_of(self, pull) -> np.ndarray:
        """The noise-free tip ``(3,)`` mm of the structure feeling the pull ``pull`` ``(n,)`` mm
        (:meth:`effective_pull`, or that plus the runners' travel during a motion), e.g.
        ``robot.tip_of(robot.effective_pull())``."""
        if isinstance(self.model, (ConstantCurvature, CalibratedModel, PiecewiseConstantCurvature)):
            # Homing error and backlash may take the pull the structure feels just off the rails
            # (below zero a cable is let out: slack, or taut on the outside of a bend).
            return np.asarray(self.model.forward(pull, extrapolate=True), dtype=float)
        return np.asarray(self.model.forward(pull), dtype=float)

    @property
    def noise_std(self) -> float:
        """The motion-capture noise per axis of one frame (mm): ``nonideal.noise_std``."""
        return self.nonideal.noise_std

    def measure(self, frames: int | None = None) -> np.ndarray:
        """The true tip ``(3,)`` mm plus the motion-capture noise: the mean of ``frames``
        (default 1) independent draws of ``noise_std`` per axis, as ``frames`` camera frames of
        a still robot give."""
        n = 1 if frames is None else check_frames(frames, f"measure on {self.name}")
        tip = self.true_tip()
        if self.nonideal.noise_std:
            tip = tip + self._rng.normal(0.0, self.nonideal.noise_std, (n, 3)).mean(axis=0)
        return tip

    def measure_many(self, actions) -> np.ndarray | None:
        """The tips ``(N, 3)`` mm of ``actions`` in one batch of the model when the robot is ideal
        (no non-ideality, no noise: its tip is the model's of the command); None otherwise."""
        if self.nonideal != NonIdealities.ideal():
            return None
        return self._batched(actions, self.model.forward)

    def measure_markers(self) -> np.ndarray:
        """``markers`` points ``(markers, 3)`` mm along the backbone, base excluded, with the
        motion-capture noise; a model without a backbone raises :class:`~tendonlab.errors.RobotError`."""
        if not isinstance(self.model, BackboneModel):
            return super().measure_markers()
        pull = self.effective_pull()
        if isinstance(self.model, PiecewiseConstantCurvature):  # as in tip_of: the pull felt, off the rails too
            pts = self.model.backbone(pull, points=self.markers + 1, extrapolate=True)[1:]
        else:
            pts = self.model.backbone(pull, points=self.markers + 1)[1:]
        pts = np.asarray(pts, dtype=float)
        if self.nonideal.noise_std:
            pts = pts + self._rng.normal(0.0, self.nonideal.noise_std, pts.shape)
        return pts

    def reseed(self, seed: int | None) -> None:
        """A new generator from ``seed`` and the mechanics of a new robot (straight, no homing
        memory, at home): the same robot as ``SimulatedRobot(model, nonideal, seed=seed)``."""
        n = self.rails.n_cables
        self._rng = np.random.default_rng(seed)
        self._effective = np.zeros(n)
        self._offset = np.zeros(n)
        self._has_moved = False
        self._position = np.zeros(n)

    def snapshot(self) -> str:
        """The generator's state, the backlash and homing memory and the position, as JSON
        (``:``/``;`` instead of ``,`` so that it fits a journal row)."""
        state = {
            "rng": self._rng.bit_generator.state,
            "effective": self._effective.tolist(),
            "offset": self._offset.tolist(),
            "moved": self._has_moved,
            "position": self._position.tolist(),
        }
        return json.dumps(state, separators=(";", ":"))

    def restore(self, snapshot: str) -> None:
        """Back to the state of :meth:`snapshot` ``snapshot``; RobotError if it is not one."""
        n = self.rails.n_cables
        try:
            state = json.loads(snapshot.replace(";", ","))
            self._rng.bit_generator.state = state["rng"]
            effective, offset, position = (np.array(state[k], dtype=float) for k in ("effective", "offset", "position"))
            if not all(a.shape == (n,) and np.isfinite(a).all() for a in (effective, offset, position)):
                raise ValueError(f"the mechanics are not {n} finite numbers each")
        except (ValueError, TypeError, KeyError) as exc:
            raise RobotError(f"{self.name}: not a state of this robot ({exc})") from None
        self._effective, self._offset, self._position = effective, offset, position
        self._has_moved = bool(state["moved"])

    def describe(self) -> dict:
        """The robot's metadata with its model's :meth:`to_dict` and its non-idealities (mm)."""
        return {**super().describe(), "model": self.model.to_dict(), "nonidealities": asdict(self.nonideal)}


@dataclass(frozen=True)
class StructurePreset:
    """A simulated thesis structure: its kinematics and non-idealities, with what they stand for.

    The numbers are settings tuned so that the simulated experiments land near the thesis's
    figures (``targets``); they are not measurements of the real structures. ``model_type``:
    the kinematic model class, built from ``model_kwargs``.

    Examples
    --------
    >>> preset = PRESETS["structure1"]
    >>> robot = preset.robot(seed=0)
    >>> robot.name, type(preset.model()).__name__, robot.move([0.0, 5.0, 0.0]).shape
    ('sim:structure1', 'ConstantCurvature', (3,))
    """

    name: str
    description: str
    model_kwargs: dict
    nonideal: NonIdealities
    targets: dict = field(default_factory=dict)
    model_type: type = ConstantCurvature

    def model(self) -> KinematicModel:
        """The structure's kinematic model (base frame)."""
        return self.model_type(**self.model_kwargs)

    def robot(self, seed=None) -> SimulatedRobot:
        """A fresh simulated robot of this structure, named ``sim:<name>``, seeded by ``seed``."""
        return SimulatedRobot(self.model(), self.nonideal, seed=seed, name=f"sim:{self.name}")


STRUCTURES: dict[str, StructurePreset] = {
    "structure1": StructurePreset(
        name="structure1",
        description=(
            "Flexible TPU sub-segments on a silicone backbone: the structure acts as a spring and "
            "returns home well. Nominal constant-curvature kinematics, small backlash and homing "
            "scatter."
        ),
        model_kwargs={},
        nonideal=NonIdealities(noise_std=0.1, backlash=0.05, homing_std=0.03),
        targets={"homing_mean_mm": 0.62, "homing_max_mm": 1.1, "homing_min_mm": 0.05},
    ),
    "structure2": StructurePreset(
        name="structure2",
        description=(
            "Rigid PLA sub-segments fitted into each other: stiffer in bending (a larger effective "
            "cable radius), slack at home lets it sag, and friction between sub-segments keeps "
            "part of the last bend after homing."
        ),
        model_kwargs={"cable_radius": 8.0},
        nonideal=NonIdealities(
            noise_std=0.15, backlash=0.3, homing_residual=0.22, homing_std=0.3, sag=4.7, carryover=0.1
        ),
        targets={"homing_mean_mm": 21.6, "homing_max_mm": 33.2, "homing_min_mm": 11.9, "sl_circle_mean_mm": 20.15},
    ),
    "structure3": StructurePreset(
        name="structure3",
        description=(
            "Rigid sub-segments with interlocking V grooves, rotated 90 degrees per segment: the "
            "grooves turn the bending plane (a cable-angle offset), it bends a little less, sags "
            "at home and holds more of the last bend than structure 2."
        ),
        model_kwargs={"cable_radius": 6.3, "cable_angle_offset": float(np.deg2rad(12.0))},
        nonideal=NonIdealities(
            noise_std=0.2, backlash=0.4, homing_residual=0.4, homing_std=0.5, sag=5.0, carryover=0.1
        ),
        targets={"homing_mean_mm": 30.57, "homing_max_mm": 50.94, "homing_min_mm": 10.19, "sl_circle_mean_mm": 13.74},
    ),
}


#: Simulated robots beyond the thesis's: more segments and cables than the thesis robot.
MULTI_SEGMENT: dict[str, StructurePreset] = {
    "two-segment": StructurePreset(
        name="two-segment",
        description=(
            "Two 55 mm segments of three cables each (110 mm, as the thesis robot), piecewise constant "
            "curvature: the cables of segment 2 (cables 4-6, 60 degrees between those of segment 1) run "
            "through segment 1, 5 mm from the axis, each on its own 10 mm rail. Six cables for a 3-D tip: "
            "redundant. The non-idealities of structure 1: tracker noise, small backlash and homing scatter."
        ),
        model_kwargs={"lengths": (55.0, 55.0), "cables_per_segment": 3, "cable_radius": 5.0},
        nonideal=NonIdealities(noise_std=0.1, backlash=0.05, homing_std=0.03),
        model_type=PiecewiseConstantCurvature,
    ),
}

#: Every simulated preset, the arguments of the robot SPEC ``sim:NAME``.
PRESETS: dict[str, StructurePreset] = {**STRUCTURES, **MULTI_SEGMENT}
