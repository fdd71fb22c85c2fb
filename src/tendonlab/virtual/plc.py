"""The PLC's side of the bench protocol as pure logic: the virtual bench's firmware.

:class:`VirtualPLC` holds what a PLC holds (step counters, the state IDLE/BUSY/FAULT, the last
sequence number and its final reply), executes MOVE/HOME on a
:class:`~tendonlab.robots.SimulatedRobot` with realistic timing, trips limit switches, and
answers ID/STATUS. It serves one controlling session at a time, bound to the channel that opened
it (``OPEN``/``CLOSE``; MOVE and HOME only from the holder's token on the holder's channel, whatever
token another channel sends), held on a lease that any line of the holder renews, and accepts only
sequence numbers above the last one. It does no I/O: a transport (:mod:`tendonlab.virtual.bench`)
feeds it decoded messages with the *channel* they came on (a connection, the serial line), sends
what it returns, and releases a channel's session when the channel closes.

Time is passed in (``now``, seconds on any monotonic clock), so tests drive it step by step.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from tendonlab.bench import protocol as P
from tendonlab.robots.simulated import SimulatedRobot
from tendonlab.virtual.drive import Drive, ExecutedCommand


def _field(value) -> str:
    """A free-text field on the wire: printable ASCII without the framing bytes ``, $ *``."""
    text = str(value).replace(",", ";").replace("$", "").replace("*", "")
    return "".join(c for c in text if " " <= c <= "~")[:48]


#: The channel of a motion whose connection closed: its final reply goes to nobody.
_GONE = object()


@dataclass
class PLCStats:
    """Counts of what the PLC received, executed and refused (``errors``: ERR code -> count).

    Examples
    --------
    A MOVE from a program that has not opened a session is refused and counted:

    >>> from tendonlab.robots import make_robot
    >>> plc = VirtualPLC(make_robot("cc"), speed=None)
    >>> plc.handle(P.decode(P.encode(1, "MOVE", "+2.0000", "+0.0000", "+0.0000", session="A1")), now=0.0)
    [b'$A1:1,ERR,SESSION,NONE*46\\n']
    >>> plc.stats
    PLCStats(received=1, executed_moves=0, executed_homes=0, duplicates=0, sessions_opened=0, refused_sessions=1, leases_expired=0, errors={'SESSION': 1})
    """

    received: int = 0
    executed_moves: int = 0
    executed_homes: int = 0
    duplicates: int = 0  # retried commands answered from the stored reply, not executed again
    sessions_opened: int = 0
    refused_sessions: int = 0  # commands or OPENs from a program that does not hold the session
    leases_expired: int = 0  # sessions released because their connection fell silent for the lease
    errors: dict = field(default_factory=dict)  # ERR code -> count sent


class VirtualPLC:
    """The PLC: ``n`` motors on threaded rods, ``mm_per_rev`` mm per revolution, driving ``robot``.

    ``robot``: the :class:`SimulatedRobot` behind the motors (its rail bounds the range; its
    true tip is logged after each command).

    ``motors``: the :class:`~tendonlab.virtual.drive.Drive`'s options: ``speed`` (runner speed in
    mm/s, default 5; ``None``: instant, for tests), ``mm_per_rev``, ``steps_per_rev``, ``range_mm``
    (the travel the PLC accepts either side of home, default the robot's rail), ``switch_mm``
    (where the limit switches sit either side of home, default just beyond the range: a correct
    command never reaches them; set it inside the range to emulate a misplaced switch) and
    ``keep_log``. A released cable (runner behind home) goes slack: the robot behind feels
    ``max(position, 0)``. ``lease``: seconds a session is kept without a line from its channel
    (default :data:`~tendonlab.bench.protocol.LEASE_S`; None: for ever).

    Examples
    --------
    Driven step by step, time passed in (s): a session opens, a MOVE of 2 mm at 5 mm/s is
    acknowledged at once and reports DONE when it ends, 0.4 s later:

    >>> from tendonlab.robots import make_robot
    >>> plc = VirtualPLC(make_robot("cc"), speed=5.0)
    >>> plc.handle(P.decode(P.encode(1, "OPEN", session="A1")), now=0.0, channel="pc")
    [b'$A1:1,OPEN*43\\n']
    >>> plc.handle(P.decode(P.encode(2, "MOVE", "+2.0000", "+0.0000", "+0.0000", session="A1")), now=0.0, channel="pc")
    [b'$A1:2,ACK*1D\\n']
    >>> plc.state, plc.next_event()
    ('BUSY', 0.4)
    >>> plc.poll(0.5, "pc")
    [b'$A1:2,DONE,+2.0000,+0.0000,+0.0000*4F\\n']
    >>> plc.state, plc.position_mm.tolist()
    ('IDLE', [2.0, 0.0, 0.0])
    """

    name = "tendonlab-virtual-plc"

    def __init__(
        self,
        robot: SimulatedRobot,
        *,
        lock: threading.RLock | None = None,
        lease: float | None = P.LEASE_S,
        **motors,
    ) -> None:
        if lease is not None and not lease > 0:
            raise ValueError(f"lease must be > 0 s (or None: for ever), got {lease}")
        self.lease = None if lease is None else float(lease)
        self.drive = Drive(robot, **motors)
        d = self.drive
        self.robot, self.n, self.speed = robot, d.n, d.speed
        self.mm_per_rev, self.steps_per_rev, self.mm_per_step = d.mm_per_rev, d.steps_per_rev, d.mm_per_step
        self.range_mm, self.switch_mm = d.range_mm, d.switch_mm
        self.lock = lock or threading.RLock()
        self.state = "IDLE"
        self.last_seq = 0
        self._last_body: str | None = None
        self._last_final: bytes | None = None
        self._last_session: str | None = None  # the token of the last accepted MOVE/HOME
        self.session: str | None = None  # token of the session in control, None: none open
        self._session_channel: object = None
        self._session_seen = 0.0  # when the holder's channel last sent a line (or its motion ended)
        self._outbox: dict = {}  # channel -> final replies of motions that ended, not yet sent
        self.stats = PLCStats()

    # ---------------------------------------------------------------------------- helpers
    @property
    def steps(self) -> np.ndarray:
        """``(n,)`` each runner's step count from home (the drive's)."""
        return self.drive.steps

    @property
    def position_mm(self) -> np.ndarray:
        """``(n,)`` mm: each runner's position from home (steps times mm per step)."""
        return self.drive.position_mm

    @property
    def log(self) -> list[ExecutedCommand]:
        """Every executed MOVE/HOME, in order (the drive's audit log)."""
        return self.drive.log

    @property
    def _motion(self):
        return self.drive.motion

    def _positions(self) -> list[str]:
        return [P.format_mm(v) for v in self.position_mm]

    def _err(self, seq: int, code: str, *fields, session: str = "") -> bytes:
        self.stats.errors[code] = self.stats.errors.get(code, 0) + 1
        return P.encode(seq, P.ERR, code, *(_field(f) for f in fields), session=session)

    def travel_so_far(self, now: float) -> np.ndarray | None:
        """``(n,)`` mm each runner has moved since the running motion began (``None`` if idle).

        All runners start together at ``speed``; each stops at its own target. The virtual
        bench's NatNet stream shows the robot moving with it.
        """
        with self.lock:
            return self.drive.travel_so_far(now)

    def next_event(self) -> float | None:
        """When the running motion ends (``None`` if idle): the transport polls then."""
        return self.drive.next_event()

    # ---------------------------------------------------------------------------- messages
    def handle(self, msg: P.Message, now: float, channel: object = None) -> list[bytes]:
        """Replies to one decoded command that came on ``channel`` (any hashable naming the
        connection; one serial line is one channel), and the final replies of motions that
        ended by ``now`` and belong to that channel."""
        with self.lock:
            out = self.poll(now, channel)
            self.stats.received += 1
            verb, session = msg.verb, msg.session
            self._expire(now)
            if self.session is not None and channel == self._session_channel:
                self._session_seen = now  # any line of the holder renews the lease (STATUS: the heartbeat)
            if verb == P.ID:
                speed = "instant" if self.speed is None else f"{self.speed:g}"
                lease = "none" if self.lease is None else f"{self.lease:g}"
                out.append(
                    P.encode(
                        msg.seq, P.ID, self.name, P.PROTOCOL_VERSION, self.n, f"{self.mm_per_rev:g}",
                        self.steps_per_rev, f"{self.range_mm:g}", speed, lease, session=session,
                    )
                )
            elif verb == P.STATUS:
                switches = "".join("1" if closed else "0" for closed in self.drive.switches())
                by = P.BY_NONE if not self.last_seq else (P.BY_SELF if session and session == self._last_session else P.BY_OTHER)
                out.append(P.encode(msg.seq, P.STAT, self.state, self.last_seq, *self._positions(), switches, by, session=session))
            elif verb in (P.OPEN, P.CLOSE):
                out.append(self._session_command(msg, channel, now))
            elif verb in (P.MOVE, P.HOME):
                if not self._holds(session, channel):
                    out.append(self._refuse_session(msg))
                else:
                    out.extend(self._command(msg, now, channel))
            else:
                out.append(self._err(msg.seq, P.E_UNKNOWN, verb[:16], session=session))
            return out

    def _holds(self, session: str, channel: object) -> bool:
        """Whether a line with token ``session`` on ``channel`` comes from the session in control:
        both must match (a token sent from another connection is not its holder)."""
        return bool(session) and session == self.session and channel == self._session_channel

    def _refuse_session(self, msg: P.Message) -> bytes:
        """``ERR,SESSION,HELD`` (another connection's session is in control) or ``ERR,SESSION,NONE``:
        never the holder's token."""
        self.stats.refused_sessions += 1
        state = P.SESSION_NONE if self.session is None else P.SESSION_HELD
        return self._err(msg.seq, P.E_SESSION, state, session=msg.session)

    def _expire(self, now: float) -> None:
        """Release a session whose channel sent nothing for the lease; never during a motion (the
        lease counts from its end)."""
        if self.session is None or self.lease is None or self._motion is not None:
            return
        if now - self._session_seen > self.lease:
            self.session, self._session_channel = None, None
            self.stats.leases_expired += 1

    def _session_command(self, msg: P.Message, channel: object, now: float) -> bytes:
        """OPEN: take control if no session is open or if it was opened on this same channel (the
        same connection resuming, or one serial line's new program: one wire has one peer);
        otherwise refuse, whatever the token. CLOSE: release it (the holder only)."""
        session = msg.session
        if not session or msg.fields:
            return self._err(msg.seq, P.E_MALFORMED, f"{msg.verb} takes a session token in its address and no fields", session=session)
        if msg.verb == P.OPEN:
            if self.session is None or self._session_channel == channel:
                if self.session != session:
                    self.stats.sessions_opened += 1
                self.session, self._session_channel, self._session_seen = session, channel, now
                return P.encode(msg.seq, P.OPEN, session=session)
        elif self._holds(session, channel):
            self.session, self._session_channel = None, None
            return P.encode(msg.seq, P.CLOSE, session=session)
        return self._refuse_session(msg)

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
        if seq < self.last_seq:
            # Below the last accepted number: a replayed or delayed old command. Never executed.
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
            m = self.drive.out_of_range(target_mm)
            if m is not None:
                return [self._err(seq, P.E_RANGE, m + 1, P.format_mm(target_mm[m]), f"{self.range_mm:g}", session=session)]
            target = self.drive.steps_of(target_mm)
        else:
            if msg.fields:
                return [self._err(seq, P.E_MALFORMED, "HOME takes no fields", session=session)]
            target = np.zeros(self.n, dtype=np.int64)
        self.last_seq, self._last_body, self._last_final, self._last_session = seq, msg.raw, None, session
        self.drive.start(seq, msg.verb, target, now, channel=channel, session=session)
        self.state = "BUSY"
        return [P.encode(seq, P.ACK, session=session)] + self.poll(now, channel)

    def poll(self, now: float, channel: object = None) -> list[bytes]:
        """Finish the running motion if it has ended by ``now``; returns the DONE/ERR lines of
        finished motions that ``channel`` commanded (another channel's wait for it)."""
        with self.lock:
            self._finish(now)
            return self._outbox.pop(channel, [])

    def _finish(self, now: float) -> None:
        motion = self.drive.finish(now)
        if motion is None:
            return
        if motion.verb == P.HOME:
            self.stats.executed_homes += 1
            self.state = "IDLE"
            reply = P.encode(motion.seq, P.DONE, *self._positions(), session=motion.session)
        else:
            self.stats.executed_moves += 1
            if motion.tripped is None:
                self.state = "IDLE"
                reply = P.encode(motion.seq, P.DONE, *self._positions(), session=motion.session)
            else:
                self.state = "FAULT"
                m = motion.tripped
                reply = self._err(motion.seq, P.E_LIMIT, m + 1, P.format_mm(self.position_mm[m]), session=motion.session)
        self._last_final = reply
        if self.session is not None and motion.session == self.session:
            self._session_seen = now  # the lease counts from the end of the holder's motion
        if motion.channel is not _GONE:
            self._outbox.setdefault(motion.channel, []).append(reply)
