"""The robot as the console drives it: one lock, a pause/stop gate, every command reported.

:class:`ConsoleRobot` is a :class:`~tendonlab.robots.Robot` around the robot the console shows.
Every command goes through the wrapped robot's own :meth:`~tendonlab.robots.Robot.move` and
:meth:`~tendonlab.robots.Robot.home` (its rails check included), one call at a time under the
console's lock, so that the live view can measure between two commands of a follow. Before each
command the :class:`MotionGate` is asked: a paused gate waits, a stopped one raises
:class:`Stopped` (nothing more is sent). ``follow``, a controller's ``reach`` or a user's own loop
can be handed the wrapper like any robot::

    gate, lock = MotionGate(), threading.RLock()
    robot = ConsoleRobot(make_robot("sim:structure1", seed=0), lock, gate)
    robot.move([2.0, 0.0, 0.0])     # rails-checked, then sent to the wrapped robot
    gate.stop()
    robot.move([3.0, 0.0, 0.0])     # raises Stopped: nothing is sent
"""

from __future__ import annotations

import threading
from typing import Callable

import numpy as np

from tendonlab.errors import RobotError
from tendonlab.kinematics.reachability import ReachableSurface
from tendonlab.robots.base import Robot


class Stopped(RobotError):
    """A console motion halted by Stop or the emergency stop before its next command.

    Examples
    --------
    >>> gate = MotionGate()
    >>> gate.stop()
    >>> gate.check()
    Traceback (most recent call last):
    ...
    tendonlab.view.guard.Stopped: stopped: the console halted the motion before its next command
    """


class MotionGate:
    """Pause and stop for every motion of the console, checked before each command.

    ``pause()`` makes :meth:`check` wait until ``resume()``; ``stop()`` makes it raise
    :class:`Stopped` (also while paused) until ``clear()``.

    Examples
    --------
    >>> gate = MotionGate()
    >>> gate.check()            # running: returns at once
    >>> gate.stop(); gate.stopped
    True
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._paused = False
        self._stopped = False

    @property
    def paused(self) -> bool:
        """Whether :meth:`check` waits."""
        return self._paused

    @property
    def stopped(self) -> bool:
        """Whether :meth:`check` raises :class:`Stopped`."""
        return self._stopped

    def pause(self) -> None:
        """Hold the next command until :meth:`resume` (or :meth:`stop`)."""
        with self._cond:
            self._paused = True

    def resume(self) -> None:
        """Let held and later commands go on."""
        with self._cond:
            self._paused = False
            self._cond.notify_all()

    def stop(self) -> None:
        """Refuse every command from now on (:class:`Stopped`) until :meth:`clear`."""
        with self._cond:
            self._stopped = True
            self._cond.notify_all()

    def clear(self) -> None:
        """Running again: neither paused nor stopped."""
        with self._cond:
            self._stopped = False
            self._paused = False
            self._cond.notify_all()

    def check(self) -> None:
        """Return when a command may be sent; wait while paused; raise :class:`Stopped` when stopped."""
        with self._cond:
            while self._paused and not self._stopped:
                self._cond.wait(0.1)
            if self._stopped:
                raise Stopped("stopped: the console halted the motion before its next command")


class ConsoleRobot(Robot):
    """``inner`` driven under ``lock`` through ``gate``; ``on_command(kind, command)`` after each
    command sent (``kind`` ``"move"`` with the ``(n,)`` mm command, or ``"home"`` with zeros) and
    ``on_measure(tip)`` after each measurement ``(3,)`` mm. ``sensor_lock``: also taken around
    every measurement, so that a live view may read a streaming tracker during a long move.

    Rails, name, frame and model are the inner robot's; :attr:`position` is the inner robot's
    last command.

    Examples
    --------
    Every command is reported; once the gate is stopped nothing more is sent:

    >>> from tendonlab.robots import make_robot
    >>> sent, gate = [], MotionGate()
    >>> robot = ConsoleRobot(make_robot("sim:structure1", seed=0), threading.RLock(), gate,
    ...                      on_command=lambda kind, command: sent.append((kind, command.tolist())))
    >>> robot.move([2.0, 0.0, 0.0]).tolist()
    [2.0, 0.0, 0.0]
    >>> robot.home()
    >>> sent
    [('move', [2.0, 0.0, 0.0]), ('home', [0.0, 0.0, 0.0])]
    >>> gate.stop()
    >>> robot.move([3.0, 0.0, 0.0])
    Traceback (most recent call last):
    ...
    tendonlab.view.guard.Stopped: stopped: the console halted the motion before its next command
    >>> robot.position.tolist()
    [0.0, 0.0, 0.0]
    """

    def __init__(self, inner: Robot, lock, gate: MotionGate, *,
                 on_command: Callable[[str, np.ndarray], None] | None = None,
                 on_measure: Callable[[np.ndarray], None] | None = None, sensor_lock=None) -> None:
        self.inner = inner
        self.sensor_lock = sensor_lock if sensor_lock is not None else threading.RLock()
        self.rails = inner.rails
        self.name = inner.name
        self.frame = inner.frame
        self.model = inner.model
        self.lock = lock
        self.gate = gate
        self.on_command = on_command
        self.on_measure = on_measure
        super().__init__()

    @property
    def position(self) -> np.ndarray:
        """The wrapped robot's last command (mm)."""
        return self.inner.position

    def connect(self) -> None:
        """Connect the wrapped robot."""
        with self.lock:
            self.inner.connect()

    def close(self) -> None:
        """Close the wrapped robot."""
        with self.lock:
            self.inner.close()

    def _move(self, command: np.ndarray) -> None:
        self.gate.check()
        with self.lock:
            sent = self.inner.move(command)
        if self.on_command is not None:
            self.on_command("move", sent)

    def _home(self) -> None:
        self.gate.check()
        with self.lock:
            self.inner.home()
        if self.on_command is not None:
            self.on_command("home", np.zeros(self.rails.n_cables))

    def measure(self, frames: int | None = None) -> np.ndarray:
        """The wrapped robot's measured tip ``(3,)`` mm (its frame), the mean of ``frames`` frames
        (None: the wrapped robot's default)."""
        with self.lock, self.sensor_lock:
            tip = np.asarray(self.inner.measure(frames=frames), dtype=float)
        if self.on_measure is not None:
            self.on_measure(tip)
        return tip

    @property
    def noise_std(self) -> float | None:
        """The wrapped robot's per-axis noise of one frame (mm), or None."""
        return self.inner.noise_std

    @property
    def default_frames(self) -> int:
        """The wrapped robot's frames per measurement when not told."""
        return self.inner.default_frames

    def measure_markers(self) -> np.ndarray:
        """The wrapped robot's backbone markers ``(k, 3)`` mm."""
        with self.lock, self.sensor_lock:
            return self.inner.measure_markers()

    def true_tip(self) -> np.ndarray | None:
        """The wrapped robot's noise-free tip ``(3,)`` mm, or None."""
        with self.lock, self.sensor_lock:
            return self.inner.true_tip()

    def reachable_surface(self, *, step: float = 0.1) -> ReachableSurface:
        """The wrapped robot's reachable surface."""
        return self.inner.reachable_surface(step=step)

    def describe(self) -> dict:
        """The wrapped robot's metadata."""
        return self.inner.describe()
