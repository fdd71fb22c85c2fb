"""The PLC's side of the bench protocol as pure logic: the virtual bench's firmware.

:class:`VirtualPLC` holds what a PLC holds (step counters, the state IDLE/BUSY/FAULT, the last
sequence number and its final reply), executes MOVE/HOME on a
:class:`~tendonlab.robots.SimulatedRobot` with realistic timing, trips limit switches, and
answers ID/STATUS. It serves one controlling session at a time (``OPEN``/``CLOSE``; MOVE and HOME
only from the session's holder) and accepts only sequence numbers ahead of the last one. It does
no I/O: a transport (:mod:`tendonlab.virtual.bench`) feeds it decoded messages with the
*channel* they came on (a connection, the serial line), sends what it returns, and releases a
channel's session when the channel closes.

Time is passed in (``now``, seconds on any monotonic clock), so tests drive it step by step.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from tendonlab.bench import protocol as P
from tendonlab.robots.simulated import SimulatedRobot


def _field(value) -> str:
    """A free-text field on the wire: printable ASCII without the framing bytes ``, $ *``."""
    text = str(value).replace(",", ";").replace("$", "").replace("*", "")
    return "".join(c for c in text if " " <= c <= "~")[:48]


#: The channel of a motion whose connection closed: its final reply goes to nobody.
_GONE = object()


@dataclass
class _Motion:
    seq: int
    verb: str
    channel: object  # where the final reply goes (see VirtualPLC.poll)
    start: np.ndarray  # steps
    target: np.ndarray  # steps, where the motion ends (at a switch if one trips)
    finish: float  # time the motion ends
    tripped: int | None  # 0-based motor whose limit switch stops the motion, or None
    began: float = 0.0  # time the motion started
    session: str = ""  # the session that commanded it (its replies carry the token)


@dataclass
class ExecutedCommand:
    """What the PLC did for one MOVE/HOME (kept in :attr:`VirtualPLC.log` for the soak's audit)."""

    seq: int
    verb: str
    position: tuple  # mm from home after it, per motor
    tip: tuple  # true tip of the simulated robot after it (mm)
    ok: bool


@dataclass
class PLCStats:
    """Counts of what the PLC received, executed and refused (``errors``: ERR code -> count)."""

    received: int = 0
    executed_moves: int = 0
    executed_homes: int = 0
    duplicates: int = 0  # retried commands answered from the stored reply, not executed again
    sessions_opened: int = 0
    refused_sessions: int = 0  # commands or OPENs from a program that does not hold the session
    errors: dict = field(default_factory=dict)  # ERR code -> count sent


class VirtualPLC:
    """The PLC: ``n`` motors on threaded rods, ``mm_per_rev`` mm per revolution, driving ``robot``.

    ``robot``: the :class:`SimulatedRobot` behind the motors (its rail bounds the range; its
    true tip is logged after each command).

    ``speed``: runner speed in mm/s (``None``: instant, for tests). ``range_mm``: the travel the
    PLC accepts either side of home (default the robot's rail). ``switch_mm``: where the limit
    switches sit either side of home (default just beyond the range: a correct command never
    reaches them; set it inside the range to emulate a misplaced switch). A released cable
    (runner behind home) goes slack: the robot behind feels ``max(position, 0)``.
    """

    name = "tendonlab-virtual-plc"

    def __init__(
        self,
        robot: SimulatedRobot,
        *,
        speed: float | None = 5.0,
        mm_per_rev: float = 8.0,
        steps_per_rev: int = 3200,
        range_mm: float | None = None,
        switch_mm: float | None = None,
        lock: threading.RLock | None = None,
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
        self.lock = lock or threading.RLock()
        self.keep_log = keep_log
        self.steps = np.zeros(self.n, dtype=np.int64)
        self.state = "IDLE"
        self.last_seq = 0
        self._last_body: str | None = None
        self._last_final: bytes | None = None
        self._motion: _Motion | None = None
        self.session: str | None = None  # token of the session in control, None: none open
        self._session_channel: object = None
        self._outbox: dict = {}  # channel -> final replies of motions that ended, not yet sent
        self.log: list[ExecutedCommand] = []
        self.stats = PLCStats()

    # ---------------------------------------------------------------------------- helpers
    @property
    def position_mm(self) -> np.ndarray:
        """``(n,)`` mm: each runner's position from home (steps times mm per step)."""
        return self.steps * self.mm_per_step

    def _positions(self) -> list[str]:
        return [P.format_mm(v) for v in self.position_mm]

    def _err(self, seq: int, code: str, *fields, session: str = "") -> bytes:
        self.stats.errors[code] = self.stats.errors.get(code, 0) + 1
        return P.encode(seq, P.ERR, code, *(_field(f) for f in fields), session=session)

    def _duration(self, start: np.ndarray, target: np.ndarray) -> float:
        if self.speed is None:
            return 0.0
        return float(np.abs(target - start).max(initial=0) * self.mm_per_step / self.speed)

    def travel_so_far(self, now: float) -> np.ndarray | None:
        """``(n,)`` mm each runner has moved since the running motion began (``None`` if idle).

        All runners start together at ``speed``; each stops at its own target. The virtual
        bench's NatNet stream shows the robot moving with it.
        """
        with self.lock:
            motion = self._motion
            if motion is None:
                return None
            delta = (motion.target - motion.start) * self.mm_per_step
            if self.speed is None or now >= motion.finish:
                return delta
            run = max(0.0, now - motion.began) * self.speed
            return np.sign(delta) * np.minimum(np.abs(delta), run)

    def next_event(self) -> float | None:
        """When the running motion ends (``None`` if idle): the transport polls then."""
        motion = self._motion
        return None if motion is None else motion.finish

    # ---------------------------------------------------------------------------- messages
    def handle(self, msg: P.Message, now: float, channel: object = None) -> list[bytes]:
        """Replies to one decoded command that came on ``channel`` (any hashable naming the
        connection; one serial line is one channel), and the final replies of motions that
        ended by ``now`` and belong to that channel."""
        with self.lock:
            out = self.poll(now, channel)
            self.stats.received += 1
            verb, session = msg.verb, msg.session
            if verb == P.ID:
                speed = "instant" if self.speed is None else f"{self.speed:g}"
                out.append(
                    P.encode(
                        msg.seq, P.ID, self.name, P.PROTOCOL_VERSION, self.n, f"{self.mm_per_rev:g}",
                        self.steps_per_rev, f"{self.range_mm:g}", speed, session=session,
                    )
                )
            elif verb == P.STATUS:
                switches = "".join("1" if abs(v) >= self.switch_mm - 1e-9 else "0" for v in self.position_mm)
                out.append(P.encode(msg.seq, P.STAT, self.state, self.last_seq, *self._positions(), switches, session=session))
            elif verb in (P.OPEN, P.CLOSE):
                out.append(self._session_command(msg, channel))
            elif verb in (P.MOVE, P.HOME):
                if not session or session != self.session:
                    self.stats.refused_sessions += 1
                    out.append(self._err(msg.seq, P.E_SESSION, self.session or "-", session=session))
                else:
                    out.extend(self._command(msg, now, channel))
            else:
                out.append(self._err(msg.seq, P.E_UNKNOWN, verb[:16], session=session))
            return out

    def _session_command(self, msg: P.Message, channel: object) -> bytes:
        """OPEN: take control if no session is open, if it is this token's own (a reconnect of
        the same program) or if it was opened on this same channel (one serial line has one
        peer: its new program); otherwise refuse naming the holder. CLOSE: release it."""
        session = msg.session
        if not session or msg.fields:
            return self._err(msg.seq, P.E_MALFORMED, f"{msg.verb} takes a session token in its address and no fields", session=session)
        if msg.verb == P.OPEN:
            if self.session in (None, session) or self._session_channel == channel:
                if self.session != session:
                    self.stats.sessions_opened += 1
                self.session, self._session_channel = session, channel
                return P.encode(msg.seq, P.OPEN, session=session)
        elif self.session == session:
            self.session, self._session_channel = None, None
            return P.encode(msg.seq, P.CLOSE, session=session)
        self.stats.refused_sessions += 1
        return self._err(msg.seq, P.E_SESSION, self.session or "-", session=session)

    def release(self, channel: object) -> None:
        """The connection ``channel`` closed: its session (if it holds one) is released, so the
        same program can resume it after reconnecting or another can open one, and the final
        reply of a motion it started goes to nobody (a retry gets the stored reply)."""
        with self.lock:
            if self.session is not None and self._session_channel == channel:
                self.session, self._session_channel = None, None
            if self._motion is not None and self._motion.channel == channel:
                self._motion.channel = _GONE
            self._outbox.pop(channel, None)

    def bad_line(self, reason: str) -> bytes:
        """Reply to a line that failed its checksum or framing (sequence number unknown: 0)."""
        code = P.E_CHECKSUM if "checksum" in reason else P.E_MALFORMED
        return self._err(0, code)

    def _command(self, msg: P.Message, now: float, channel: object) -> list[bytes]:
        seq, session = msg.seq, msg.session
        if seq == 0:
            return [self._err(0, P.E_MALFORMED, "sequence number 0 is reserved", session=session)]
        if seq == self.last_seq:
            # A retry: never execute twice. Same command -> the same answer; another -> refuse.
            if msg.raw != self._last_body:
                return [self._err(seq, P.E_SEQ, self.last_seq, session=session)]
            self.stats.duplicates += 1
            if self._motion is not None and self._motion.seq == seq:
                self._motion.channel = channel  # a reconnect resent it: the DONE goes there
                return [P.encode(seq, P.ACK, session=session)]
            return [self._last_final] if self._last_final else []
        if self.last_seq and P.seq_ahead(self.last_seq, seq) > P.SEQ_WINDOW:
            # Behind the last accepted number: a replayed or delayed old command. Never executed.
            return [self._err(seq, P.E_OLD, self.last_seq, session=session)]
        if self._motion is not None:
            return [self._err(seq, P.E_BUSY, self._motion.seq, session=session)]
        if msg.verb == P.MOVE:
            if len(msg.fields) != self.n:
                return [self._err(seq, P.E_MALFORMED, f"MOVE needs {self.n} travels, got {len(msg.fields)}", session=session)]
            if self.state == "FAULT":
                return [self._err(seq, P.E_FAULT, session=session)]
            try:
                travel = np.array([P.parse_mm(f, f"motor {i + 1}") for i, f in enumerate(msg.fields)])
            except P.ProtocolError as exc:
                return [self._err(seq, P.E_MALFORMED, str(exc), session=session)]
            target_mm = self.position_mm + travel
            for m in range(self.n):
                if abs(target_mm[m]) > self.range_mm + 1e-9:
                    return [self._err(seq, P.E_RANGE, m + 1, P.format_mm(target_mm[m]), f"{self.range_mm:g}", session=session)]
            target = np.rint(target_mm / self.mm_per_step).astype(np.int64)
        else:
            if msg.fields:
                return [self._err(seq, P.E_MALFORMED, "HOME takes no fields", session=session)]
            target = np.zeros(self.n, dtype=np.int64)
        start = self.steps.copy()
        end, tripped = target, None
        if msg.verb == P.MOVE:
            end, tripped = self._limit_switches(start, target)
        finish = now + self._duration(start, end)
        self.last_seq, self._last_body, self._last_final = seq, msg.raw, None
        self._motion = _Motion(seq, msg.verb, channel, start, end, finish, tripped, began=now, session=session)
        self.state = "BUSY"
        return [P.encode(seq, P.ACK, session=session)] + self.poll(now, channel)

    def _limit_switches(self, start: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, int | None]:
        """Where the motion stops: at ``target``, or where the first runner reaches its switch.

        All runners move at the same speed and start together, so the first switch reached is
        the one with the shortest distance from start; the others stop there too (the PLC cuts
        every motor when a switch closes).
        """
        switch = int(np.floor(self.switch_mm / self.mm_per_step + 1e-9))
        hits = [m for m in range(self.n) if abs(target[m]) >= switch and abs(target[m]) > abs(start[m])]
        if not hits:
            return target, None
        dist = {m: switch - abs(start[m]) for m in hits}
        first = min(hits, key=lambda m: dist[m])
        travelled = max(dist[first], 0)
        delta = target - start
        end = start + np.sign(delta) * np.minimum(np.abs(delta), travelled)
        return end.astype(np.int64), first

    def poll(self, now: float, channel: object = None) -> list[bytes]:
        """Finish the running motion if it has ended by ``now``; returns the DONE/ERR lines of
        finished motions that ``channel`` commanded (another channel's wait for it)."""
        with self.lock:
            self._finish(now)
            return self._outbox.pop(channel, [])

    def _finish(self, now: float) -> None:
        motion = self._motion
        if motion is None or now < motion.finish:
            return
        self._motion = None
        self.steps = motion.target.copy()
        if motion.verb == P.HOME:
            self.robot.home()
            self.stats.executed_homes += 1
            self.state = "IDLE"
            reply = P.encode(motion.seq, P.DONE, *self._positions(), session=motion.session)
            ok = True
        else:
            # The robot feels the pull of each runner; a runner behind home leaves its cable slack.
            self.robot.move(np.maximum(self.position_mm, 0.0))
            self.stats.executed_moves += 1
            if motion.tripped is None:
                self.state = "IDLE"
                reply = P.encode(motion.seq, P.DONE, *self._positions(), session=motion.session)
                ok = True
            else:
                self.state = "FAULT"
                m = motion.tripped
                reply = self._err(motion.seq, P.E_LIMIT, m + 1, P.format_mm(self.position_mm[m]), session=motion.session)
                ok = False
        self._last_final = reply
        if self.keep_log:
            tip = tuple(float(v) for v in self.robot.true_tip())
            self.log.append(ExecutedCommand(motion.seq, motion.verb, tuple(self.position_mm.tolist()), tip, ok))
        if motion.channel is not _GONE:
            self._outbox.setdefault(motion.channel, []).append(reply)
