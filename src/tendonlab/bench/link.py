"""The PC side of the PLC line protocol: :class:`PLCLink` opens the serial line (any pyserial URL),
sends checksummed commands with sequence numbers and waits for ``ACK`` and ``DONE``.

It retries safely: a retry resends the *same* line with the *same* sequence number, which the PLC
never executes twice; a lost connection is reopened, the session resumed and the line resent.
Every line carries the link's session token; a reply counts only if it carries the token and the
number of the command it answers. Whatever cannot be
recovered ends in a :class:`BenchError` naming the command, the motor and what the PLC said.
Protocol: ``docs/bench-protocol.md``. The robot that uses the link is
:class:`tendonlab.robots.bench.BenchRobot`.
"""

from __future__ import annotations

import logging
import secrets
import time
from dataclasses import dataclass, field

from tendonlab.bench import protocol as P
from tendonlab.errors import RobotError

__all__ = ["BenchError", "BenchTimeout", "LinkStats", "PLCError", "PLCIdentity", "PLCLink"]


#: Retries, reconnects and dropped lines are logged here (INFO / WARNING); errors are raised.
log = logging.getLogger(__name__)


class BenchError(RobotError):
    """The bench could not do a command: names the command, motor and the PLC's reply.

    Examples
    --------
    Every refusal of the bench is one (a :class:`~tendonlab.errors.RobotError`), so one
    ``except`` catches them all:

    >>> from tendonlab.errors import RobotError
    >>> issubclass(PLCError, BenchError), issubclass(BenchTimeout, BenchError), issubclass(BenchError, RobotError)
    (True, True, True)
    """


class BenchTimeout(BenchError):
    """No valid final reply to a command after every retry.

    Examples
    --------
    A TCP port that accepts the connection but never answers:

    >>> import socket
    >>> silent = socket.create_server(("127.0.0.1", 0))
    >>> link = PLCLink(f"socket://127.0.0.1:{silent.getsockname()[1]}", ack_timeout=0.05, retries=1)
    >>> link.open()
    >>> link.identify()
    Traceback (most recent call last):
    ...
    tendonlab.bench.link.BenchTimeout: bench PLC at socket://127.0.0.1:...: ID seq 1: no valid final reply after 2 tries (last problem: timed out waiting for ACK); the PLC's state is unknown: check the bench, then home
    >>> link.close(); silent.close()
    """


class Resynced(Exception):
    """Internal: the positions were re-read, the relative travel must be computed again.

    :class:`~tendonlab.robots.bench.BenchRobot` raises and catches it inside one move; it is
    not a :class:`BenchError` and never reaches a user.

    Examples
    --------
    >>> issubclass(Resynced, BenchError)
    False
    """


class PLCError(BenchError):
    """The PLC refused or aborted a command (``ERR``): ``code``, ``motor`` (1-based or None).

    Examples
    --------
    The virtual bench refuses a travel beyond its range:

    >>> from tendonlab.virtual.bench import VirtualBench
    >>> with VirtualBench("cc", speed=None, natnet=False) as bench:
    ...     link = PLCLink(bench.url)
    ...     link.open(); link.open_session()
    ...     try:
    ...         link.command("MOVE", "+20.0000", "+0.0000", "+0.0000")
    ...     except PLCError as exc:
    ...         print(exc.code, exc.motor)
    ...         print(exc)
    ...     link.close()
    RANGE 1
    bench PLC at socket://127.0.0.1:...: MOVE seq 2: motor 1: target +20.0000 mm is outside the PLC's range +-10 mm (PLC said $...:2,ERR,RANGE,1,+20.0000,10)
    """

    def __init__(self, message: str, code: str, motor: int | None, reply: str) -> None:
        super().__init__(message)
        self.code, self.motor, self.reply = code, motor, reply


@dataclass
class LinkStats:
    """Counts of what the link sent, resent, timed out on and dropped (``errors``: ERR code -> count).

    Examples
    --------
    >>> stats = LinkStats(commands=3, resends=1)
    >>> stats.errors["BUSY"] = 1
    >>> stats.as_dict()["resends"], stats.as_dict()["errors"]
    (1, {'BUSY': 1})
    """

    commands: int = 0
    resends: int = 0  # same line sent again (timeout, PLC saw a bad checksum, busy)
    timeouts: int = 0
    reconnects: int = 0
    lapsed_sessions: int = 0  # sessions the PLC released after its lease, resumed untouched
    stale_replies: int = 0  # valid lines for another sequence number or session (late or wrong)
    unknown_replies: int = 0  # valid lines with our number but a verb we did not expect
    busy: int = 0
    bad_lines: int = 0  # dropped by the line reader (checksum, framing)
    garbage_bytes: int = 0
    errors: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """The counters as a plain dict, JSON-ready."""
        return {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class PLCIdentity:
    """What the PLC's ID reply says: its name, protocol version, motors, ``mm_per_rev`` mm per
    revolution, ``steps_per_rev``, the travel ``range_mm`` it accepts and its runner ``speed``.

    Examples
    --------
    What :meth:`PLCLink.identify` reads from the virtual bench's PLC (its reply
    ``ID,tendonlab-virtual-plc,1.2,3,8,3200,10,instant,5``: instant runners, a 5 s session lease):

    >>> identity = PLCIdentity("tendonlab-virtual-plc", "1.2", 3, 8.0, 3200, 10.0, None, 5.0)
    >>> identity.motors, identity.range_mm, identity.mm_per_rev / identity.steps_per_rev   # mm per motor step
    (3, 10.0, 0.0025)
    """

    name: str
    protocol: str
    motors: int
    mm_per_rev: float
    steps_per_rev: int
    range_mm: float
    speed: float | None  # mm/s, None: instant
    lease: float | None = None  # s a silent session is kept (None: for ever, or not reported)


class PLCLink:
    """One serial link to a bench PLC: numbered commands, replies, safe retries, reconnects.

    Timeouts (s): ``ack_timeout`` for the first reply to any line; after ``ACK`` the final
    reply is awaited for ``1.5 * expected_duration + done_margin``; each retry stretches both
    waits by ``backoff`` (default 1.5) so that a stalled PLC gets time to recover. ``retries``: how many times
    one command's line is resent before :class:`BenchTimeout`; ``busy_timeout``: how long a
    ``BUSY`` PLC (finishing an earlier motion) is waited for; ``session_wait``: how long an
    ``OPEN`` refused because another session holds the PLC is retried (a crashed program's
    connection may still be closing) before :class:`PLCError` says another program holds it.

    ``session``: the token this link puts in every line (default 8 random hex digits).

    Examples
    --------
    Against the virtual bench's PLC on a free TCP port (a real bench: ``/dev/ttyUSB0`` or any
    pyserial URL). ``MOVE`` carries the relative travel per motor in mm:

    >>> from tendonlab.virtual.bench import VirtualBench
    >>> with VirtualBench("cc", speed=None, natnet=False) as bench:
    ...     link = PLCLink(bench.url, session="DOCS01")
    ...     link.open()
    ...     link.open_session()
    ...     print(link.command("MOVE", "+2.0000", "+0.0000", "+1.0000"))
    ...     print(link.status())
    ...     link.close_session(); link.close()
    $DOCS01:2,DONE,+2.0000,+0.0000,+1.0000
    {'state': 'IDLE', 'last_seq': 2, 'position_mm': [2.0, 0.0, 1.0], 'switches': '000', 'last_by': 'SELF'}
    """

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = 115200,
        ack_timeout: float = 0.5,
        done_margin: float = 2.0,
        retries: int = 5,
        busy_timeout: float = 30.0,
        reconnect_timeout: float = 5.0,
        backoff: float = 1.5,
        session_wait: float = 1.0,
        session: str | None = None,
    ) -> None:
        for name, value in (("ack_timeout", ack_timeout), ("done_margin", done_margin), ("busy_timeout", busy_timeout)):
            if not value > 0:
                raise ValueError(f"{name} must be > 0 s, got {value}")
        if int(retries) != retries or retries < 0:
            raise ValueError(f"retries must be an integer >= 0, got {retries}")
        self.url = url
        self.baudrate = baudrate
        self.ack_timeout, self.done_margin = float(ack_timeout), float(done_margin)
        self.retries, self.busy_timeout = int(retries), float(busy_timeout)
        self.reconnect_timeout = float(reconnect_timeout)
        if not backoff >= 1.0:
            raise ValueError(f"backoff must be >= 1 (the factor by which each retry waits longer), got {backoff}")
        self.backoff = float(backoff)
        if not session_wait >= 0:
            raise ValueError(f"session_wait must be >= 0 s, got {session_wait}")
        self.session_wait = float(session_wait)
        self.session = session or secrets.token_hex(4).upper()
        if not P.SESSION_RE.fullmatch(self.session):
            raise ValueError(f"session {self.session!r}: must be 1 to 16 ASCII letters or digits")
        self.session_open = False  # OPEN answered: resumed after every reconnect
        self._reopening = False
        self._port = None
        self._timeout: float | None = None
        self._reader = P.LineReader()
        self._pending: list[P.Message] = []
        self.seq = 0
        #: The PLC's last accepted MOVE/HOME as this link knows it (STATUS at attach, then its own):
        #: after a lapsed lease the session is resumed only if nobody commanded the PLC meanwhile.
        self.known_last = 0
        self.lease: float | None = None  # the PLC's session lease (s), from its ID
        self.stats = LinkStats()

    # ---------------------------------------------------------------------------- port
    def _open_port(self):
        import serial

        # exclusive: two programs must never drive one bench (ignored where the OS cannot lock).
        port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0.05, write_timeout=2.0, exclusive=True)
        self._port = port
        self._timeout = 0.05
        self._reader.reset()
        self._pending.clear()

    def open(self) -> None:
        """Open the serial link (pyserial URL, exclusive); raises :class:`BenchError` if it cannot."""
        import serial

        try:
            self._open_port()
        except (serial.SerialException, OSError, ValueError) as exc:
            hint = " (is another program driving this bench?)" if "lock" in str(exc) else ""
            raise BenchError(f"bench PLC at {self.url}: cannot open the serial link: {exc}{hint}") from exc

    def close(self) -> None:
        """Close the serial link (never raises: closing a dead link must not mask the real error)."""
        if self._port is not None:
            try:
                self._port.close()
            except Exception:  # noqa: BLE001 - closing a dead link must not mask the real error
                pass
            self._port = None

    @property
    def is_open(self) -> bool:
        """Whether the serial link is open."""
        return self._port is not None

    def _reconnect(self, what: str, why, seq: int | None = None) -> None:
        import serial

        self.stats.reconnects += 1
        log.warning("%s: %s: link lost (%s); reconnecting", self.url, what, why)
        self.close()
        deadline = time.monotonic() + self.reconnect_timeout
        while True:
            try:
                self._open_port()
                break
            except (serial.SerialException, OSError) as exc:
                if time.monotonic() > deadline:
                    raise BenchError(
                        f"bench PLC at {self.url}: {what}: link lost ({why}) and not back within "
                        f"{self.reconnect_timeout:g} s: {exc}"
                    ) from exc
                time.sleep(0.1)
        if self.session_open and not self._reopening:
            # The PLC released the session when the connection closed (or holds it for the old,
            # dead connection until its lease ends): resume it first.
            self._resume(what, seq, "the link was lost", wait=max(self.session_wait, (self.lease or 0.0) + 1.0))

    def _resume(self, what: str, seq: int | None, why: str, *, wait: float) -> None:
        """Take this link's session again (``why`` it was lost), then go on only if nobody moved the
        robot meanwhile: the PLC's last command is the one this program last knew of (numbers only
        grow, so any command since has a larger one) or its own (``SELF``: the one being sent was
        taken before the session was lost); otherwise :class:`BenchError`: its pose is unknown here."""
        self._reopening = True
        try:
            self.open_session(wait=wait)
            status = self.status()
        finally:
            self._reopening = False
        by = status["last_by"]
        if status["last_seq"] == self.known_last or by == P.BY_SELF:
            return
        whom = "the PLC restarted" if by == P.BY_NONE else "another program commanded the bench meanwhile"
        raise BenchError(
            f"bench PLC at {self.url}: {what}: {why} and {whom} (the PLC's last command: {status['last_seq']}, "
            f"this program's: {self.known_last}); the robot's pose is unknown here: home it and start again"
        )

    def open_session(self, *, wait: float | None = None) -> None:
        """Take control of the PLC (``OPEN`` with this link's token). Another program's session
        is waited out for ``wait`` s (default ``session_wait``), then refused: :class:`PLCError`."""
        deadline = time.monotonic() + (self.session_wait if wait is None else wait)
        while True:
            try:
                self.command(P.OPEN, describe=f"session {self.session}")
                self.session_open = True
                return
            except PLCError as exc:
                if exc.code != P.E_SESSION or time.monotonic() >= deadline:
                    raise
                time.sleep(0.05)

    def close_session(self) -> None:
        """Give control back (``CLOSE``); never raises: a link that died released it anyway."""
        if not self.session_open or self._port is None:
            return
        self.session_open = False
        try:
            self.command(P.CLOSE, describe=f"session {self.session}")
        except BenchError as exc:
            log.info("%s: closing session %s: %s", self.url, self.session, exc)

    def _set_timeout(self, value: float) -> None:
        if value != self._timeout:
            self._port.timeout = value
            self._timeout = value

    def _read_messages(self, wait: float) -> list[P.Message]:
        """Valid messages received within ``wait`` s (returns as soon as one line is complete)."""
        if self._pending:
            out, self._pending = self._pending, []
            return out
        port = self._port
        self._set_timeout(0)
        data = port.read(4096)
        if not data and wait > 0:
            self._set_timeout(min(wait, 0.05))
            data = port.read(1)
            if data:
                self._set_timeout(0)
                data += port.read(4096)
        if not data:
            return []
        before_bad, before_garbage = self._reader.bad_lines, self._reader.garbage_bytes
        out = self._reader.feed(data)
        self.stats.bad_lines += self._reader.bad_lines - before_bad
        self.stats.garbage_bytes += self._reader.garbage_bytes - before_garbage
        return out

    # ------------------------------------------------------------------------ commands
    def command(self, verb: str, *fields, duration: float = 0.0, describe: str = "") -> P.Message:
        """Send one command and return its final reply (``DONE``, ``ID`` or ``STAT``).

        Raises :class:`PLCError` for an ``ERR`` reply that a retry cannot fix and
        :class:`BenchTimeout` when every retry went unanswered.
        """
        import serial

        if self._port is None:
            raise BenchError(f"bench PLC at {self.url}: not connected (use the robot as a context manager)")
        self.seq = P.next_seq(self.seq)
        seq = self.seq
        line = P.encode(seq, verb, *fields, session=self.session)
        what = f"{verb} seq {seq}" + (f" ({describe})" if describe else "")
        self.stats.commands += 1
        final_verb = verb if verb in (P.ID, P.OPEN, P.CLOSE) else (P.STAT if verb == P.STATUS else P.DONE)
        tries = 0
        busy_deadline = None
        last_problem = "no reply"
        while True:
            if tries > self.retries:
                raise BenchTimeout(
                    f"bench PLC at {self.url}: {what}: no valid final reply after {tries} tries "
                    f"(last problem: {last_problem}); the PLC's state is unknown: check the bench, then home"
                )
            if tries:
                self.stats.resends += 1
                log.info("%s: %s: resending (%s)", self.url, what, last_problem)
            tries += 1
            try:
                self._port.write(line)
                # Each retry waits longer (x1.5): a PLC that stalled gets time to come back.
                outcome, reply = self._await(seq, final_verb, duration, self.backoff ** (tries - 1))
            except (serial.SerialException, OSError) as exc:
                last_problem = f"link error: {exc}"
                self._reconnect(what, exc, seq)
                continue
            if outcome == "final":
                if verb in (P.MOVE, P.HOME):
                    self.known_last = seq
                return reply
            if outcome == "timeout":
                self.stats.timeouts += 1
                last_problem = reply
                continue
            if outcome == "resend":
                last_problem = reply
                continue
            # an ERR with our number
            code = reply.fields[0] if reply.fields else "?"
            if code == P.E_LIMIT:
                self.known_last = seq  # accepted, then stopped by a switch: the PLC's last command is this one
            self.stats.errors[code] = self.stats.errors.get(code, 0) + 1
            if code == P.E_BUSY:
                self.stats.busy += 1
                now = time.monotonic()
                busy_deadline = busy_deadline or now + self.busy_timeout
                if now > busy_deadline:
                    raise PLCError(
                        f"bench PLC at {self.url}: {what}: PLC busy with seq {','.join(reply.fields[1:]) or '?'} "
                        f"for more than {self.busy_timeout:g} s", code, None, str(reply)
                    )
                tries -= 1  # waiting for a busy PLC is not a failed try
                time.sleep(0.05)
                continue
            if (code == P.E_SESSION and reply.fields[1:2] == (P.SESSION_NONE,) and self.session_open
                    and not self._reopening and verb in (P.MOVE, P.HOME)):
                # The PLC released the session after its lease (this program was silent for it).
                self._resume(what, seq, "this program's session lapsed (silent for longer than the PLC's lease)",
                             wait=self.session_wait)
                self.stats.lapsed_sessions += 1
                log.warning("%s: %s: the session had lapsed (lease); resumed, nobody moved the robot meanwhile", self.url, what)
                tries -= 1  # not a failed try: the same line is sent again
                continue
            raise plc_error(self.url, what, reply)

    def _await(self, seq: int, final_verb: str, duration: float, stretch: float = 1.0) -> tuple[str, object]:
        acked = False
        deadline = time.monotonic() + self.ack_timeout * stretch
        while True:
            left = deadline - time.monotonic()
            messages = self._read_messages(max(left, 0.0))
            for k, msg in enumerate(messages):
                if msg.seq != seq or msg.session != self.session:
                    if msg.seq == 0 and msg.verb == P.ERR and msg.fields[:1] in ((P.E_CHECKSUM,), (P.E_MALFORMED,)):
                        # The PLC dropped a garbled line: maybe ours. Resend (it is idempotent).
                        self._pending = messages[k + 1 :]
                        return "resend", f"PLC reported a garbled line ({msg})"
                    self.stats.stale_replies += 1
                    continue
                if msg.verb == P.ACK and final_verb == P.DONE:
                    if not acked:
                        acked = True
                        deadline = time.monotonic() + 1.5 * duration + self.done_margin * stretch
                    continue
                if msg.verb in (final_verb, P.ERR):
                    self._pending = messages[k + 1 :]  # later lines are judged by the next wait
                    return ("final" if msg.verb == final_verb else "error"), msg
                self.stats.unknown_replies += 1
            if time.monotonic() >= deadline:
                stage = "DONE after ACK" if acked else "ACK"
                return "timeout", f"timed out waiting for {stage}"

    # ------------------------------------------------------------------------ queries
    def identify(self) -> PLCIdentity:
        """Ask the PLC who it is (ID); raises :class:`BenchError` for a malformed reply."""
        msg = self.command(P.ID)
        f = msg.fields
        try:
            ident = PLCIdentity(
                name=f[0], protocol=f[1], motors=int(f[2]), mm_per_rev=float(f[3]), steps_per_rev=int(f[4]),
                range_mm=float(f[5]), speed=None if f[6] == "instant" else float(f[6]),
                lease=None if len(f) < 8 or f[7] == "none" else float(f[7]),  # from protocol 1.2
            )
            self.lease = ident.lease
            return ident
        except (IndexError, ValueError):
            raise BenchError(f"bench PLC at {self.url}: ID reply {msg} does not have the fields of protocol {P.PROTOCOL_VERSION}") from None

    def status(self) -> dict:
        """The PLC's STATUS: ``state``, ``last_seq``, ``position_mm`` per motor, the ``switches``
        flags and ``last_by``: who sent the last MOVE/HOME (``SELF``: this link, ``OTHER``, ``NONE``)."""
        msg = self.command(P.STATUS)
        f = msg.fields
        try:
            return {
                "state": f[0],
                "last_seq": int(f[1]),
                "position_mm": [float(v) for v in f[2:-2]],
                "switches": f[-2],
                "last_by": f[-1],
            }
        except (IndexError, ValueError):
            raise BenchError(f"bench PLC at {self.url}: STAT reply {msg} is malformed") from None


def plc_error(url: str, what: str, reply: P.Message) -> PLCError:
    """The :class:`PLCError` of an ERR reply to ``what``, in words (the code, the motor, what to do).

    Examples
    --------
    >>> reply = P.decode(P.encode(3, "ERR", "LIMIT", 2, "+6.0000"))
    >>> error = plc_error("socket://127.0.0.1:5020", "MOVE seq 3", reply)
    >>> error.code, error.motor
    ('LIMIT', 2)
    >>> print(error)
    bench PLC at socket://127.0.0.1:5020: MOVE seq 3: limit switch hit on motor 2 at +6.0000 mm; the PLC is in FAULT and accepts only HOME (PLC said $3,ERR,LIMIT,2,+6.0000)
    """
    f = reply.fields
    code = f[0] if f else "?"
    motor = None
    if code == P.E_LIMIT:
        motor = int(f[1]) if len(f) > 1 and f[1].isdigit() else None
        text = (
            f"limit switch hit on motor {f[1] if len(f) > 1 else '?'} at {f[2] if len(f) > 2 else '?'} mm; "
            "the PLC is in FAULT and accepts only HOME"
        )
    elif code == P.E_RANGE:
        motor = int(f[1]) if len(f) > 1 and f[1].isdigit() else None
        text = f"motor {f[1] if len(f) > 1 else '?'}: target {f[2] if len(f) > 2 else '?'} mm is outside the PLC's range +-{f[3] if len(f) > 3 else '?'} mm"
    elif code == P.E_FAULT:
        text = "the PLC is in FAULT (a limit switch tripped earlier); send the robot home"
    elif code == P.E_SESSION:
        text = (
            "this program's session is not open on the PLC (was the PLC restarted, or the session's lease lapsed?)"
            if f[1:2] == (P.SESSION_NONE,) else
            "another program controls this bench; stop it first (a program that stopped answering loses the bench "
            "after the PLC's lease)"
        )
    elif code == P.E_OLD:
        text = (
            f"the sequence number lies below the PLC's last accepted one ({f[1] if len(f) > 1 else '?'}): "
            "an old command, not executed"
        )
    elif code == P.E_SEQ:
        text = f"the PLC already executed a different command with this sequence number (its last: {f[1] if len(f) > 1 else '?'})"
    elif code == P.E_UNKNOWN:
        text = "the PLC does not know this command (protocol version mismatch?)"
    elif code == P.E_MALFORMED:
        text = f"the PLC could not parse the command: {','.join(f[1:]) or '?'}"
    else:
        text = f"error {code}"
    return PLCError(f"bench PLC at {url}: {what}: {text} (PLC said {reply})", code, motor, str(reply))
