"""The one Robot interface that everything above it uses (collection, experiments, controllers).

A robot is driven by absolute displacement commands (mm of pull from home per cable) and
reports its tip position (mm) as its tracker sees it. Use it as a context manager::

    with make_robot("sim:structure1", seed=0) as robot:
        robot.home()
        sent = robot.move([2.0, 0.0, 0.5])
        tip = robot.measure()            # one tracker frame
        mean = robot.measure(frames=16)  # the mean of 16 frames: noise / 4
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from tendonlab.errors import RobotError
from tendonlab.kinematics.base import ForwardMap
from tendonlab.kinematics.reachability import ReachableSurface
from tendonlab.rails import Rails

__all__ = ["Robot", "RobotError"]


class Robot(ABC):
    """Base class of every robot.

    Subclasses set ``rails`` and ``name`` and implement :meth:`_home`, :meth:`_move` and
    :meth:`measure`; :meth:`move` checks the rails first, so no subclass sees a bad command.
    ``frame`` names the frame of :meth:`measure`: ``"base"`` for models, ``"tracker"`` for
    measured robots. ``model`` is the robot's noise-free forward map in that frame
    (``forward(d)``: ``(N, n)`` mm -> ``(N, 3)`` mm), or None for a robot known only by
    measuring it (the bench). :attr:`noise_std` is the per-axis noise (mm) of the tip in one
    tracker frame, None when not known; ``measure(frames=N)`` averages ``N`` frames with
    independent noise, so its noise is ``noise_std / sqrt(N)``.
    
    Example::

        from tendonlab import make_robot
        with make_robot("sim:structure1", seed=0) as robot:
            robot.home()
            robot.move([0.0, 2.0, 4.0])                 # mm on each cable, checked against robot.rails
            tip = robot.measure()                       # (3,) mm in robot.frame, one tracker frame
            mean = robot.measure(frames=16)             # the mean of 16 frames: a quarter of the noise
    """

    rails: Rails
    name: str = "robot"
    frame: str = "base"
    model: ForwardMap | None = None
    noise_std: float | None = None

    def __init__(self) -> None:
        self._position = np.zeros(self.rails.n_cables)

    # -------------------------------------------------------------------------- lifecycle
    def connect(self) -> None:
        """Open links to the hardware; a no-op for software robots."""

    def close(self) -> None:
        """Close links to the hardware; a no-op for software robots."""

    def __enter__(self) -> "Robot":
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --------------------------------------------------------------------------- commands
    @property
    def n_cables(self) -> int:
        """The number of cables (of :attr:`rails`)."""
        return self.rails.n_cables

    @property
    def position(self) -> np.ndarray:
        """The last displacement command sent (mm), zeros after :meth:`home`."""
        return self._position.copy()

    def home(self) -> None:
        """Send every runner home (all displacements zero, the robot straight)."""
        self._home()
        self._position = np.zeros(self.rails.n_cables)

    def move(self, d) -> np.ndarray:
        """Move to absolute displacements ``d`` ``(n_cables,)`` mm; returns the command sent.

        Raises :class:`~tendonlab.rails.RailError` naming the cable, value and limit for a
        command off the rails, NaN or of the wrong shape; nothing moves then.
        """
        command = self.rails.check(d, what=f"move on {self.name}")
        if command.ndim != 1:
            raise ValueError(f"move on {self.name}: one command of shape ({self.n_cables},), got {command.shape}")
        self._move(command)
        self._position = command.copy()
        return command.copy()

    def measure_many(self, actions) -> np.ndarray | None:
        """The measured tips ``(N, 3)`` mm of moving to each of ``actions`` ``(N, n)`` mm from home,
        as one batch, where the robot can compute them at once (its tip depends on the command
        alone: a noise-free model, a deterministic data twin); the robot is left at the last
        action. None (this default) where it cannot: the caller homes, moves and measures one
        action at a time. The actions are checked against the rails first.

        Examples
        --------
        >>> from tendonlab import make_robot
        >>> np.round(make_robot("cc").measure_many([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]), 2)
        array([[  0.  ,   0.  , 110.  ],
               [  0.  ,  14.49, 108.04]])
        >>> print(make_robot("sim:structure1", seed=0).measure_many([[2.0, 0.0, 0.0]]))   # noise, backlash
        None
        """
        return None

    def _batched(self, actions, forward) -> np.ndarray:
        """:meth:`measure_many` for a robot whose tip is ``forward(actions)``: checked, computed
        in one batch, the robot left at the last action (as :meth:`move` leaves it)."""
        commands = self.rails.check(np.atleast_2d(np.asarray(actions, dtype=float)), what=f"moves on {self.name}")
        tips = np.asarray(forward(commands), dtype=float).reshape(len(commands), 3)
        if len(commands):
            self.home()
            self.move(commands[-1])
        return tips

    @abstractmethod
    def _home(self) -> None: ...

    @abstractmethod
    def _move(self, command: np.ndarray) -> None: ...

    @abstractmethod
    def measure(self, frames: int | None = None) -> np.ndarray:
        """Tip position ``(3,)`` mm in :attr:`frame`: the mean of ``frames`` tracker frames, each
        with its own noise (None: :attr:`default_frames`)."""

    @property
    def default_frames(self) -> int:
        """Frames :meth:`measure` averages when not told (1; a bench: its tracker's default)."""
        return 1

    def frame_number(self) -> int | None:
        """The tracker frame number of the last :meth:`measure`, or None for a robot whose
        measurements are not numbered frames (models, simulations)."""
        return None

    def true_tip(self) -> np.ndarray | None:
        """The tip ``(3,)`` mm without measurement noise, or None for a robot with no ground truth
        (measured robots); simulated robots and data twins override it."""
        return None

    def measure_markers(self) -> np.ndarray:
        """Markers along the backbone ``(k, 3)`` mm, base to tip; NaN rows are occluded markers."""
        raise RobotError(f"{self.name} has no backbone markers to measure")

    def reseed(self, seed: int | None) -> None:
        """Start the robot afresh from ``seed``: its random generator and, for a simulation, its
        mechanical memory (as a new robot built with ``seed=seed``), so that what follows is
        reproducible. A no-op for a robot with neither (hardware, noise-free models).

        Example: ``robot.reseed(0); a = robot.measure(); robot.reseed(0); a == robot.measure()``.
        """

    def snapshot(self) -> str | None:
        """The robot's whole state (random generator, mechanics) as one line of ASCII without
        commas, tabs or ``|``, for a resumed collection to continue exactly where it stopped;
        None for a robot whose state cannot be restored (hardware)."""
        return None

    def restore(self, snapshot: str) -> None:
        """Put the robot back into the state of a :meth:`snapshot` of the same robot."""
        raise RobotError(f"{self.name}: has no state to restore")

    def describe(self) -> dict:
        """Metadata that identifies this robot in a dataset or a report."""
        return {"robot": self.name, "frame": self.frame, **self.rails.to_dict()}

    # ----------------------------------------------------------------------- reachability
    def reachable_surface(self, *, step: float = 0.1) -> ReachableSurface:
        """The reachable set of this robot, to judge targets against (their error floor).

        The default uses the robot's noise-free model (``self.model``): its exact canonical
        surface if it can be inverted, else its tips on the canonical grid at ``step`` mm. A
        data twin overrides it with the exact surface of its measured map. Raises
        :class:`RobotError` for a robot with no model (a bench without calibration).
        """
        if isinstance(self.model, ForwardMap):
            return ReachableSurface.of_map(self.model, step=step)
        raise RobotError(f"{self.name}: no model, data or surface to judge reachability with")
