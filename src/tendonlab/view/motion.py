"""One motion at a time: the console's motion slot, jog coalescing and the emergency stop.

A jog (a slider dragged) sends many commands; only the newest one still waiting is sent when the
robot is free again, so a slow robot never works through a backlog. Any other motion (home,
reach, follow, a frame fit) takes the slot or is refused while another runs. The emergency stop
stops the gate (the running motion halts before its next command), drops the waiting jog, waits
for the slot and homes::

    slot = MotionSlot(MotionGate())
    slot.run("home", robot.home)
    slot.jog([2.0, 0.0, 0.0], lambda d: robot.move(d))
"""

from __future__ import annotations

import threading
from typing import Callable

import numpy as np

from tendonlab.view.guard import MotionGate
from tendonlab.view.safety import Refused


class MotionSlot:
    """The one running motion (:attr:`what`, ``""`` when idle) over ``gate``.

    Examples
    --------
    >>> from tendonlab.robots import make_robot
    >>> robot = make_robot("sim:structure1", seed=0)
    >>> slot = MotionSlot(MotionGate())
    >>> slot.run("home", robot.home)
    >>> slot.jog(np.array([2.0, 0.0, 0.0]), robot.move)     # the slot is free: sent at once
    >>> robot.position.tolist(), slot.what
    ([2.0, 0.0, 0.0], '')
    >>> slot.begin("follow")
    True
    >>> slot.jog(np.array([3.0, 0.0, 0.0]), robot.move)
    Traceback (most recent call last):
    ...
    tendonlab.view.safety.Refused: follow is running: wait for it, or pause or stop it first
    >>> slot.end()
    """

    def __init__(self, gate: MotionGate) -> None:
        self.gate = gate
        self.what = ""
        self.emergency = False  # the emergency stop is halting and homing
        self._lock = threading.Lock()
        self._pending: tuple | None = None
        self._pending_lock = threading.Lock()

    def begin(self, what: str, *, coalesce: bool = False) -> bool:
        """Take the slot for ``what``; False (nothing to do) when ``coalesce`` and a jog holds it;
        :class:`Refused` naming the running motion otherwise."""
        if self.emergency:
            raise Refused("the emergency stop is homing the robot")
        if not self._lock.acquire(blocking=False):
            if coalesce and self.what == "jog":
                return False
            raise Refused(f"{self.what or 'a motion'} is running: wait for it, or pause or stop it first")
        self.what = what
        return True

    def end(self) -> None:
        """Give the slot back; a gate stopped for this motion runs again."""
        if self.gate.stopped and not self.emergency:
            self.gate.clear()
        self.what = ""
        self._lock.release()

    def run(self, what: str, fn: Callable[[], object]):
        """``fn()`` holding the slot for ``what``; returns what it returns."""
        self.begin(what)
        try:
            return fn()
        finally:
            self.end()

    def jog(self, item, send: Callable[[object], None]) -> None:
        """Send ``item`` with ``send(item)``, or leave it for the jog already running (which sends
        the newest item waiting when its command is done)."""
        with self._pending_lock:
            self._pending = item
        while True:
            if not self.begin("jog", coalesce=True):
                return
            try:
                while True:
                    with self._pending_lock:
                        item, self._pending = self._pending, None
                    if item is None:
                        break
                    send(item)
            finally:
                self.end()
            with self._pending_lock:
                if self._pending is None:
                    return

    def emergency_stop(self, home: Callable[[], None]) -> None:
        """Halt the running motion before its next command, drop a waiting jog, wait for the slot,
        then ``home()``; other commands are refused meanwhile."""
        self.emergency = True
        self.gate.stop()
        with self._pending_lock:
            self._pending = None
        try:
            with self._lock:
                self.what = "emergency stop"
                self.gate.clear()
                try:
                    home()
                finally:
                    self.what = ""
        finally:
            self.emergency = False


def fmt_mm(values) -> str:
    """``[a.aaa, b.bbb, ...]``: displacements or a point (mm) for messages.

    Examples
    --------
    >>> fmt_mm([2, 0.5, 0])
    '[2.000, 0.500, 0.000]'
    """
    return "[" + ", ".join(f"{v:.3f}" for v in np.asarray(values, dtype=float).reshape(-1)) + "]"
