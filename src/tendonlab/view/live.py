"""Where the console's live view reads the tip and the markers, and the status of robot and tracker.

:class:`LiveSource` reads, without ever waiting for the robot:

* a NatNet tracker (anything with ``poll()``): the newest streamed frame (tip and markers), at
  the stream's rate, also while the robot moves (the tracker has a lock of its own,
  ``sensor_lock``); while a measurement holds the tracker, the frame it took in;
* another tracker: ``measure()`` and ``measure_markers()`` when the robot is idle;
* no tracker: the robot's own ``measure()`` and ``measure_markers()`` when it is idle (a
  simulated robot, a data twin).

A read that finds the robot busy returns None; the console then shows the measurements the
command itself makes. :func:`robot_status` is the status pane's content::

    source = LiveSource(robot, threading.RLock())
    sample = source.read()          # Sample(tip (3,) mm, markers (k, 3) mm or None, frame, time)
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from tendonlab.errors import RobotError, TrackerError
from tendonlab.robots.base import Robot
from tendonlab.tracking.base import OccludedError


@dataclass
class Sample:
    """One live reading: ``tip`` ``(3,)`` mm or None (occluded), ``markers`` ``(k, 3)`` mm with NaN
    rows for occluded markers or None (none tracked), ``frame`` the tracker's frame number (or a
    count of readings) and ``time`` (``time.monotonic()`` s when it was taken).

    Examples
    --------
    >>> sample = Sample(np.array([0.0, 0.0, 110.0]), None, 1, 12.5)
    >>> sample.tip.tolist(), sample.markers, sample.frame
    ([0.0, 0.0, 110.0], None, 1)
    """

    tip: np.ndarray | None
    markers: np.ndarray | None
    frame: int
    time: float


class LiveSource:
    """Live tip and markers of ``robot`` (the robot itself, not the console's wrapper), read under
    ``lock`` only when it is free; ``tracker``: a tracker to read instead of the robot (default:
    the robot's own ``tracker`` attribute, as a bench has); a streaming tracker is read under
    ``sensor_lock`` instead (default ``lock``), the lock every measurement takes.

    Examples
    --------
    A simulated robot (no tracker): its own tip ``(3,)`` mm and 6 backbone markers ``(6, 3)``
    mm, read while it is idle; nothing while a command holds the robot's lock:

    >>> import threading
    >>> from tendonlab.robots import make_robot
    >>> lock = threading.Lock()
    >>> source = LiveSource(make_robot("sim:structure1", seed=0), lock)
    >>> sample = source.read()
    >>> sample.tip.shape, sample.markers.shape, sample.frame, source.name
    ((3,), (6, 3), 1, 'sim:structure1')
    >>> with lock:                  # a move in progress
    ...     print(source.read())
    None
    """

    def __init__(self, robot: Robot, lock, tracker=None, sensor_lock=None) -> None:
        self.robot = robot
        self.lock = lock
        self.sensor_lock = sensor_lock if sensor_lock is not None else lock
        self.tracker = tracker if tracker is not None else getattr(robot, "tracker", None)
        self.problem = ""  # the last reading's failure, for the status pane
        self._markers = True  # the source gives markers until it says it has none
        self._count = 0
        self._last_frame = -1
        self._times: deque[tuple[float, int]] = deque(maxlen=512)
        self.tip_occluded = 0  # readings whose tip was occluded, since start

    @property
    def name(self) -> str:
        """What is read: the tracker's name or the robot's."""
        return getattr(self.tracker, "name", None) or self.robot.name

    def read(self) -> Sample | None:
        """A new reading, or None (the robot is busy, no new frame, or the reading failed: see
        :attr:`problem`)."""
        try:
            sample = self._read()
        except (TrackerError, RobotError) as exc:
            self.problem = str(exc)
            return None
        if sample is None:
            return None
        self.problem = ""
        if sample.tip is None:
            self.tip_occluded += 1
        self._times.append((sample.time, sample.frame))
        return sample

    def _read(self) -> Sample | None:
        tracker = self.tracker
        if tracker is not None and hasattr(tracker, "poll"):
            got = self.sensor_lock.acquire(blocking=False)
            try:
                frame = tracker.poll() if got else tracker.last_frame
            finally:
                if got:
                    self.sensor_lock.release()
            if frame is None or frame.number == self._last_frame:
                return None
            self._last_frame = frame.number
            return Sample(frame.tip, frame.markers, int(frame.number), float(frame.received))
        if not self.lock.acquire(blocking=False):
            return None
        try:
            source = tracker if tracker is not None else self.robot
            try:
                tip = np.asarray(source.measure(), dtype=float)
            except OccludedError:  # an occluded tip is a reading, not a failure
                tip = None
            markers = None
            if self._markers:
                try:
                    markers = np.asarray(source.measure_markers(), dtype=float)
                except (RobotError, TrackerError):
                    self._markers = False
        finally:
            self.lock.release()
        self._count += 1
        return Sample(tip, markers, self._count, time.monotonic())

    def rate_hz(self, window_s: float = 1.0) -> float:
        """Frames per second of the source over the last ``window_s`` s (0 without two readings)."""
        if len(self._times) < 2:
            return 0.0
        now = self._times[-1][0]
        old = next(((t, f) for t, f in self._times if now - t <= window_s), self._times[0])
        dt = now - old[0]
        return 0.0 if dt <= 0 else (self._times[-1][1] - old[1]) / dt

    def status(self) -> dict:
        """The tracker part of the status pane: source, rate (Hz), occlusions, the last problem."""
        out = {"source": self.name, "rate_hz": round(self.rate_hz(), 1), "tip_occluded_readings": self.tip_occluded}
        for key in ("occluded_frames", "replayed", "bad_packets", "reconnects"):
            if hasattr(self.tracker, key):
                out[key] = getattr(self.tracker, key)
        if self.problem:
            out["problem"] = self.problem
        return out


def robot_status(robot: Robot, lock, *, query: bool = True) -> dict:
    """The robot part of the status pane: its kind and, for a bench (anything with ``identity``
    and ``link``), the PLC identity, its state and limit switches (a STATUS query, only when
    ``query`` and the robot is idle) and the link statistics (resends, timeouts, ...).

    Examples
    --------
    >>> import threading
    >>> from tendonlab.robots import make_robot
    >>> robot_status(make_robot("cc"), threading.RLock())
    {'robot': 'cc', 'kind': 'SimulatedRobot', 'frame': 'base'}

    A bench robot adds the PLC, its state and the link's counts (here the virtual bench):

    >>> from tendonlab.virtual.bench import VirtualBench
    >>> with VirtualBench("cc", speed=None, natnet=False) as bench, make_robot(f"bench:{bench.url}") as robot:
    ...     status = robot_status(robot, threading.RLock())
    >>> plc = status["plc"]
    >>> status["kind"], status["state"], status["switches"], plc["motors"]
    ('BenchRobot', 'IDLE', '000', 3)
    """
    out = {"robot": robot.name, "kind": type(robot).__name__, "frame": robot.frame}
    link = getattr(robot, "link", None)
    identity = getattr(robot, "identity", None)
    if link is None:
        return out
    if identity is not None:
        out["plc"] = dict(identity.__dict__)
    out["link"] = link.stats.as_dict()
    if query and lock.acquire(blocking=False):
        try:
            status = link.status()
            out["state"] = status["state"]
            out["switches"] = status["switches"]
            out["plc_position_mm"] = status["position_mm"]
        except RobotError as exc:
            out["state"] = f"unknown ({exc})"
        finally:
            lock.release()
    return out


def status_markdown(robot: dict, tracker: dict) -> str:
    """The status pane as Markdown from :func:`robot_status` and :meth:`LiveSource.status`.

    Examples
    --------
    >>> import threading
    >>> from tendonlab.robots import make_robot
    >>> robot, lock = make_robot("sim:structure1", seed=0), threading.RLock()
    >>> print(status_markdown(robot_status(robot, lock), LiveSource(robot, lock).status()))
    **sim:structure1** (SimulatedRobot, base frame)
    tracker sim:structure1: 0 Hz, tip occluded in 0 readings
    """
    lines = [f"**{robot['robot']}** ({robot['kind']}, {robot['frame']} frame)"]
    if "plc" in robot:
        p = robot["plc"]
        speed = "instant" if p.get("speed") is None else f"{p['speed']:g} mm/s"
        lines.append(f"PLC {p['name']}, protocol {p['protocol']}, {p['motors']} motors, +-{p['range_mm']:g} mm, {speed}")
    if "state" in robot:
        switches = robot.get("switches", "")
        closed = [str(i + 1) for i, c in enumerate(switches) if c == "1"]
        lines.append(f"state **{robot['state']}**, limit switches: {'closed on motor ' + ','.join(closed) if closed else 'all open'}")
    if "link" in robot:
        s = robot["link"]
        lines.append(f"link: {s['commands']} commands, {s['resends']} resends, {s['timeouts']} timeouts, {s['reconnects']} reconnects")
    t = tracker
    extra = "".join(f", {t[k]} {k.replace('_', ' ')}" for k in ("occluded_frames", "replayed", "bad_packets") if k in t)
    lines.append(f"tracker {t['source']}: {t['rate_hz']:g} Hz, tip occluded in {t['tip_occluded_readings']} readings{extra}")
    if "problem" in t:
        lines.append(f"tracker problem: {t['problem']}")
    return "  \n".join(lines)
