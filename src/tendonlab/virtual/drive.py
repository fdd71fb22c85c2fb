"""The motors of the virtual bench: runners on threaded rods, limit switches, timing, the audit log.

:class:`Drive` is the one motor model behind every PLC the virtual bench plays: the line-protocol
:class:`~tendonlab.virtual.plc.VirtualPLC` and the Modbus
:class:`~tendonlab.virtual.modbus_plc.ModbusPLC`. It holds each runner's step count, runs one
motion at a time at the runner speed, stops every motor where the first limit switch closes,
moves (or homes) the :class:`~tendonlab.robots.SimulatedRobot` behind the motors when a motion
ends, and logs every executed command (:class:`ExecutedCommand`), so a soak can count double
executions from the PLC's own record. It knows no protocol and does no I/O; time is passed in
(``now``, seconds on any monotonic clock).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tendonlab.robots.simulated import SimulatedRobot

__all__ = ["Drive", "ExecutedCommand", "Motion"]


@dataclass
class Motion:
    """One running MOVE or HOME: ``start``/``target`` in steps per motor, the times it ``began``
    and will ``finish`` (s), the 0-based motor whose limit switch stops it (``tripped``, or None),
    and what the PLC needs to answer it (``channel``, ``session``).

    Examples
    --------
    A MOVE of motor 1 to 2 mm at 5 mm/s (8 mm per revolution, 3200 steps: 0.0025 mm a step):

    >>> from tendonlab.robots import make_robot
    >>> drive = Drive(make_robot("cc"), speed=5.0)
    >>> motion = drive.start(1, "MOVE", drive.steps_of([2.0, 0.0, 0.0]), now=0.0)
    >>> motion.target.tolist(), motion.finish, motion.tripped
    ([800, 0, 0], 0.4, None)
    """

    seq: int
    verb: str
    start: np.ndarray  # steps
    target: np.ndarray  # steps, where the motion ends (at a switch if one trips)
    finish: float
    tripped: int | None
    began: float = 0.0
    channel: object = None  # the line PLC: where the final reply goes
    session: str = ""  # the line PLC: the session that commanded it


@dataclass
class ExecutedCommand:
    """What the PLC did for one MOVE/HOME (kept in :attr:`Drive.log` for the soak's audit):
    ``position`` ``(n,)`` mm from home and the simulated robot's true ``tip`` ``(3,)`` mm after it.

    Examples
    --------
    >>> from tendonlab.robots import make_robot
    >>> drive = Drive(make_robot("cc"), speed=None)
    >>> _ = drive.start(1, "MOVE", drive.steps_of([2.0, 0.0, 0.0]), now=0.0)
    >>> _ = drive.finish(now=0.0)
    >>> entry = drive.log[-1]
    >>> entry.seq, entry.verb, entry.position, np.round(entry.tip[1:], 2).tolist(), entry.ok   # tip: y, z
    (1, 'MOVE', (2.0, 0.0, 0.0), [14.49, 108.04], True)
    """

    seq: int
    verb: str
    position: tuple  # mm from home after it, per motor
    tip: tuple  # true tip of the simulated robot after it (mm)
    ok: bool


class Drive:
    """``robot.n_cables`` runners on threaded rods of ``mm_per_rev`` mm per revolution.

    ``speed``: runner speed in mm/s (``None``: instant). ``range_mm``: the travel accepted either
    side of home (default the robot's rail). ``switch_mm``: where the limit switches sit either
    side of home (default just beyond the range: a correct command never reaches them). A
    released cable (runner behind home) goes slack: the robot feels ``max(position, 0)``.

    Examples
    --------
    >>> from tendonlab.robots import make_robot
    >>> drive = Drive(make_robot("cc"), speed=None)
    >>> _ = drive.start(1, "MOVE", drive.steps_of([2.0, 0.0, 0.0]), now=0.0)
    >>> drive.finish(now=0.0).verb, drive.position_mm.tolist()
    ('MOVE', [2.0, 0.0, 0.0])
    """

    def __init__(
        self,
        robot: SimulatedRobot,
        *,
        speed: float | None = 5.0,
        mm_per_rev: float = 8.0,
        steps_per_rev: int = 3200,
        range_mm: float | None = None,
        switch_mm: float | None = None,
        keep_log: bool = True,
    ) -> None:
        if speed is not None and not speed > 0:
            raise ValueError(f"speed must be > 0 mm/s or None (instant), got {speed}")
        if not mm_per_rev > 0 or int(steps_per_rev) != steps_per_rev or steps_per_rev < 1:
            raise ValueError(f"mm_per_rev must be > 0 and steps_per_rev a positive integer, got {mm_per_rev}, {steps_per_rev}")
        if not isinstance(robot, SimulatedRobot):
            raise TypeError(f"the virtual PLC drives a simulated robot, got {type(robot).__name__} ({robot.name})")
        self.robot = robot
        self.n = robot.n_cables
        self.speed = speed
        self.mm_per_rev = float(mm_per_rev)
        self.steps_per_rev = int(steps_per_rev)
        self.mm_per_step = self.mm_per_rev / self.steps_per_rev
        rail = robot.rails.max_displacement
        self.range_mm = rail if range_mm is None else float(range_mm)
        if self.range_mm > rail + 1e-9:
            raise ValueError(f"range_mm {self.range_mm} mm exceeds the robot's rail {rail} mm")
        self.switch_mm = self.range_mm + 0.5 if switch_mm is None else float(switch_mm)
        if not self.switch_mm > 0:
            raise ValueError(f"switch_mm must be > 0 mm, got {self.switch_mm}")
        self.keep_log = keep_log
        self.steps = np.zeros(self.n, dtype=np.int64)
        self.motion: Motion | None = None
        self.log: list[ExecutedCommand] = []

    @property
    def position_mm(self) -> np.ndarray:
        """``(n,)`` mm: each runner's position from home (steps times mm per step)."""
        return self.steps * self.mm_per_step

    def out_of_range(self, target_mm) -> int | None:
        """The first 0-based motor whose target ``(n,)`` mm lies outside ``+-range_mm``, or None."""
        for m, value in enumerate(np.asarray(target_mm, dtype=float)):
            if not abs(value) <= self.range_mm + 1e-9:
                return m
        return None

    def steps_of(self, target_mm) -> np.ndarray:
        """``(n,)`` step counts of the absolute runner positions ``target_mm`` ``(n,)`` mm."""
        return np.rint(np.asarray(target_mm, dtype=float) / self.mm_per_step).astype(np.int64)

    def switches(self) -> np.ndarray:
        """``(n,)`` bool: where a limit switch is closed (the runner stands at or beyond it)."""
        return np.abs(self.position_mm) >= self.switch_mm - 1e-9

    def _duration(self, start: np.ndarray, target: np.ndarray) -> float:
        if self.speed is None:
            return 0.0
        return float(np.abs(target - start).max(initial=0) * self.mm_per_step / self.speed)

    def start(self, seq: int, verb: str, target: np.ndarray, now: float, **answer) -> Motion:
        """Start command ``seq`` (``"MOVE"`` to ``target`` steps ``(n,)``, or ``"HOME"``) at ``now`` s.

        A MOVE stops where the first limit switch closes (:meth:`limit_switches`). ``answer``:
        ``channel`` and ``session`` of the line PLC, kept on the :class:`Motion`.
        """
        if self.motion is not None:
            raise RuntimeError(f"motion {self.motion.seq} is still running")
        begin = self.steps.copy()
        end, tripped = (np.zeros(self.n, dtype=np.int64), None) if verb == "HOME" else self.limit_switches(begin, target)
        self.motion = Motion(seq, verb, begin, end, now + self._duration(begin, end), tripped, began=now, **answer)
        return self.motion

    def limit_switches(self, start: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, int | None]:
        """Where a motion from ``start`` to ``target`` (steps) stops, and the motor whose switch
        stops it (or None).

        All runners move at the same speed and start together, so the first switch reached is
        the one with the shortest distance from start; the others stop there too (the PLC cuts
        every motor when a switch closes).
        """
        switch = int(np.floor(self.switch_mm / self.mm_per_step + 1e-9))
        hits = [m for m in range(self.n) if abs(target[m]) >= switch and abs(target[m]) > abs(start[m])]
        if not hits:
            return np.asarray(target, dtype=np.int64), None
        dist = {m: switch - abs(start[m]) for m in hits}
        first = min(hits, key=lambda m: dist[m])
        travelled = max(dist[first], 0)
        delta = target - start
        end = start + np.sign(delta) * np.minimum(np.abs(delta), travelled)
        return end.astype(np.int64), first

    def travel_so_far(self, now: float) -> np.ndarray | None:
        """``(n,)`` mm each runner has moved since the running motion began (``None`` if idle).

        All runners start together at ``speed``; each stops at its own target.
        """
        motion = self.motion
        if motion is None:
            return None
        delta = (motion.target - motion.start) * self.mm_per_step
        if self.speed is None or now >= motion.finish:
            return delta
        run = max(0.0, now - motion.began) * self.speed
        return np.sign(delta) * np.minimum(np.abs(delta), run)

    def next_event(self) -> float | None:
        """When the running motion ends (``None`` if idle)."""
        motion = self.motion
        return None if motion is None else motion.finish

    def finish(self, now: float) -> Motion | None:
        """End the running motion if it is over by ``now``: the runners stand at its target, the
        robot moves there (a HOME homes it) and the command is logged. Returns the motion, or None."""
        motion = self.motion
        if motion is None or now < motion.finish:
            return None
        return self._end(motion.target.copy())

    def stop(self, now: float) -> Motion | None:
        """Stop the running motion at ``now`` where the runners are (a STOP); returns it, or None."""
        motion = self.motion
        if motion is None:
            return None
        if now >= motion.finish:
            return self.finish(now)
        travelled = np.rint(self.travel_so_far(now) / self.mm_per_step).astype(np.int64)
        motion.tripped = None
        return self._end(motion.start + travelled, ok=False)

    def _end(self, steps: np.ndarray, ok: bool | None = None) -> Motion:
        motion = self.motion
        self.motion = None
        self.steps = steps
        if motion.verb == "HOME" and ok is None:
            self.robot.home()
        else:
            # The robot feels the pull of each runner; a runner behind home leaves its cable slack.
            self.robot.move(np.maximum(self.position_mm, 0.0))
        if self.keep_log:
            tip = tuple(float(v) for v in self.robot.true_tip())
            done = motion.tripped is None if ok is None else ok
            self.log.append(ExecutedCommand(motion.seq, motion.verb, tuple(self.position_mm.tolist()), tip, done))
        return motion
