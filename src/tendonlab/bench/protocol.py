"""The PC <-> PLC line protocol of the test bench (specified in ``docs/bench-protocol.md``).

Every message is one ASCII line ``$BODY*CK\\n``: ``BODY`` is comma-separated fields, the first
is the address ``[SESSION:]SEQ`` (the session token and the sequence number), the second the verb; ``CK`` is the XOR of the bytes of ``BODY`` as two
upper-case hex digits (as in NMEA 0183). The ``$`` start byte and the checksum let either side
resynchronise after garbage or a truncated line: bytes before a ``$`` are dropped, a ``$``
inside a line restarts it, a line with a wrong checksum, a byte that is not printable ASCII or
longer than :data:`MAX_LINE` bytes is dropped.

This module is pure (no I/O): encoding, decoding and the :class:`LineReader` that cuts a byte
stream into checked lines, used by both the driver and the virtual PLC.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

PROTOCOL_VERSION = "1.2"
#: Longest line either side accepts, ``$`` to ``\n`` inclusive; longer ones are garbage.
MAX_LINE = 120
#: Sequence numbers run 1..SEQ_MAX (18 decimal digits) and never wrap: a MOVE/HOME is accepted
#: only with a number above the last accepted one, so no line can ever be replayed (a thousand
#: commands a second would take 30 million years to reach it). 0 marks a reply to a line whose
#: number was unreadable.
SEQ_MAX = 10**18 - 1
#: Seconds the PLC keeps a session without a line from its connection (the lease): a program
#: that vanished or froze releases the bench after it; never during a motion (counted from its end).
LEASE_S = 5.0
#: A session token: 1 to 16 ASCII letters or digits (the driver draws 8 random hex digits).
SESSION_RE = re.compile(r"[0-9A-Za-z]{1,16}")
#: Decimal places of a travel or position field (0.1 micrometre: finer than any motor step).
DECIMALS = 4

# PC -> PLC verbs (OPEN and CLOSE are answered with the same verb)
ID, STATUS, MOVE, HOME, OPEN, CLOSE = "ID", "STATUS", "MOVE", "HOME", "OPEN", "CLOSE"
COMMANDS = (ID, STATUS, MOVE, HOME, OPEN, CLOSE)
# PLC -> PC verbs
ACK, DONE, ERR, STAT = "ACK", "DONE", "ERR", "STAT"
REPLIES = (ACK, DONE, ERR, STAT, ID, OPEN, CLOSE)
# ERR codes
E_CHECKSUM = "CHECKSUM"  # the line's checksum was wrong (sequence number 0: it cannot be trusted)
E_MALFORMED = "MALFORMED"  # fields missing, not numbers, wrong count, travel without sign
E_UNKNOWN = "UNKNOWN"  # a verb the PLC does not know
E_RANGE = "RANGE"  # MOVE,motor,target,limit: the target lies outside the PLC's travel range
E_LIMIT = "LIMIT"  # LIMIT,motor,position: a limit switch stopped motor m; the PLC is in FAULT
E_BUSY = "BUSY"  # another command is executing; nothing was done
E_FAULT = "FAULT"  # the PLC is in FAULT after a limit switch; only HOME is accepted
E_SEQ = "SEQ"  # same sequence number as the last command but a different command
E_OLD = "OLD"  # OLD,last: the sequence number lies behind the last accepted one; nothing was done
E_SESSION = "SESSION"  # SESSION,HELD: another connection's session controls the PLC; SESSION,NONE: none is open
#: The second field of ``ERR,SESSION``: never a token (a reply must not tell one program another's).
SESSION_HELD, SESSION_NONE = "HELD", "NONE"
#: The last field of ``STAT``: who sent the last accepted MOVE/HOME, as seen by the asking line's
#: token (``NONE``: none since power-up).
BY_SELF, BY_OTHER, BY_NONE = "SELF", "OTHER", "NONE"
ERROR_CODES = (E_CHECKSUM, E_MALFORMED, E_UNKNOWN, E_RANGE, E_LIMIT, E_BUSY, E_FAULT, E_SEQ, E_OLD, E_SESSION)


class ProtocolError(ValueError):
    """A line that is not a valid message (bad framing, checksum, fields).

    Examples
    --------
    >>> decode(b"$1,ID*00\\n")
    Traceback (most recent call last):
    ...
    tendonlab.bench.protocol.ProtocolError: line '$1,ID*00': checksum '00', expected 10
    """


def checksum(body: str) -> str:
    """The XOR of the body's bytes as two upper-case hex digits (NMEA style); :class:`ProtocolError`
    if the body is not ASCII.

    Examples
    --------
    >>> checksum("1,ID")
    '10'
    """
    try:
        data = body.encode("ascii")
    except UnicodeEncodeError as exc:
        raise ProtocolError(f"body {body[:40]!r}: character {exc.object[exc.start]!r} at column {exc.start + 1} is not ASCII") from None
    value = 0
    for byte in data:
        value ^= byte
    return f"{value:02X}"


def encode(seq: int, verb: str, *fields, session: str = "") -> bytes:
    """``$[session:]seq,verb,fields...*CK\\n`` as bytes (``session`` empty: no session).

    Examples
    --------
    >>> encode(1, "ID")
    b'$1,ID*10\\n'
    >>> encode(7, "MOVE", "+2.5000", "+0.0000", "-1.0000", session="A1B2C3D4")
    b'$A1B2C3D4:7,MOVE,+2.5000,+0.0000,-1.0000*29\\n'
    """
    if session and not SESSION_RE.fullmatch(session):
        raise ProtocolError(f"session token {session!r}: must be 1 to 16 ASCII letters or digits")
    address = f"{session}:{int(seq)}" if session else str(int(seq))
    body = ",".join([address, verb, *map(str, fields)])
    return f"${body}*{checksum(body)}\n".encode("ascii")


def format_mm(value: float) -> str:
    """A signed travel/position field (mm): explicit sign, :data:`DECIMALS` places (``+2.5000``).

    Examples
    --------
    >>> format_mm(2.5), format_mm(-1.0), format_mm(-0.00001)
    ('+2.5000', '-1.0000', '+0.0000')
    """
    text = f"{value:+.{DECIMALS}f}"
    return "+0.0000" if text == "-0.0000" else text


def parse_mm(field: str, what: str) -> float:
    """A signed travel/position field in mm; :class:`ProtocolError` naming ``what`` if it is not one.

    Examples
    --------
    >>> parse_mm("-1.25", "motor 2")
    -1.25
    >>> parse_mm("1.25", "motor 2")
    Traceback (most recent call last):
    ...
    tendonlab.bench.protocol.ProtocolError: motor 2: '1.25' has no direction sign (+ pull, - release)
    """
    if not field or field[0] not in "+-":
        raise ProtocolError(f"{what}: {field!r} has no direction sign (+ pull, - release)")
    try:
        value = float(field)
    except ValueError:
        raise ProtocolError(f"{what}: {field!r} is not a number of mm") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise ProtocolError(f"{what}: {field!r} is not finite")
    return value


@dataclass(frozen=True)
class Message:
    """A decoded line: ``seq`` (0 if unreadable), ``verb``, the remaining ``fields`` and the
    ``session`` token of its address (empty: none).

    Examples
    --------
    >>> message = decode(encode(7, "MOVE", "+2.5000", session="AB"))
    >>> message.seq, message.verb, message.fields, message.session
    (7, 'MOVE', ('+2.5000',), 'AB')
    >>> print(message)
    $AB:7,MOVE,+2.5000
    """

    seq: int
    verb: str
    fields: tuple[str, ...]
    raw: str  # the body, as received (for error messages)
    session: str = ""

    def __str__(self) -> str:
        return f"${self.raw}"


def decode(line: bytes | str) -> Message:
    """Check and split one line (with or without the trailing newline).

    Any byte that is not printable ASCII (0x20..0x7E) makes the line corrupt: :class:`ProtocolError`.

    Examples
    --------
    >>> decode(b"$1,ACK*54\\n")
    Message(seq=1, verb='ACK', fields=(), raw='1,ACK', session='')
    >>> decode("1,ACK*54")
    Traceback (most recent call last):
    ...
    tendonlab.bench.protocol.ProtocolError: line '1,ACK*54' does not start with '$'
    """
    text = line.decode("latin-1") if isinstance(line, bytes) else line
    text = text.rstrip("\r\n")
    for column, char in enumerate(text, 1):
        if not " " <= char <= "~":
            raise ProtocolError(
                f"line {text[:40]!r}: byte 0x{ord(char):02X} at column {column} is not printable ASCII (corrupt line)"
            )
    if not text.startswith("$"):
        raise ProtocolError(f"line {text[:40]!r} does not start with '$'")
    body, star, ck = text[1:].rpartition("*")
    if not star:
        raise ProtocolError(f"line {text[:40]!r} has no '*' checksum")
    if ck.upper() != checksum(body) or len(ck) != 2:
        raise ProtocolError(f"line {text[:40]!r}: checksum {ck!r}, expected {checksum(body)}")
    parts = body.split(",")
    if len(parts) < 2:
        raise ProtocolError(f"line {text[:40]!r}: needs a sequence number and a verb")
    session, colon, number = parts[0].rpartition(":")
    if colon and not SESSION_RE.fullmatch(session):
        raise ProtocolError(f"line {text[:40]!r}: session token {session!r} is not 1 to 16 letters or digits")
    if not number.isdigit():
        raise ProtocolError(f"line {text[:40]!r}: sequence number {number!r} is not an integer")
    seq = int(number)
    if not 0 <= seq <= SEQ_MAX:
        raise ProtocolError(f"line {text[:40]!r}: sequence number {seq} outside 0..{SEQ_MAX}")
    return Message(seq, parts[1], tuple(parts[2:]), body, session)


def next_seq(seq: int) -> int:
    """The sequence number after ``seq``; :class:`ProtocolError` past :data:`SEQ_MAX` (never
    reached: the numbers never wrap, so an old line can never pass for a new one).

    Examples
    --------
    >>> next_seq(5), next_seq(65535)
    (6, 65536)
    """
    if seq >= SEQ_MAX:
        raise ProtocolError(f"sequence number {seq}: no number after {SEQ_MAX} (the numbers never wrap)")
    return seq + 1


class LineReader:
    """Cuts a byte stream into checked :class:`Message` s and counts what it had to drop.

    ``feed(data)`` returns the valid messages completed by ``data``. Counters: ``garbage_bytes``
    (bytes outside any line), ``bad_lines`` (framing/checksum failures), ``last_error``.

    Examples
    --------
    Garbage, a line split over two reads, then a line with a wrong checksum:

    >>> reader = LineReader()
    >>> reader.feed(b"xx$1,ACK*")
    []
    >>> reader.feed(b"54\\n$2,DONE*00\\n")
    [Message(seq=1, verb='ACK', fields=(), raw='1,ACK', session='')]
    >>> reader.garbage_bytes, reader.bad_lines, reader.last_error
    (2, 1, "line '$2,DONE*00': checksum '00', expected 1E")
    """

    def __init__(self, max_line: int = MAX_LINE) -> None:
        self.max_line = max_line
        self._buf = bytearray()
        self._in_line = False
        self.garbage_bytes = 0
        self.bad_lines = 0
        self.last_error: str | None = None

    def reset(self) -> None:
        """Forget a partial line (after a reconnect: what came before is not part of what follows)."""
        self._buf.clear()
        self._in_line = False

    def feed(self, data: bytes) -> list[Message]:
        """The valid messages that ``data`` completes (a partial line waits for the next call)."""
        out: list[Message] = []
        buf = self._buf
        for byte in data:
            if byte == 0x24:  # '$': a new line starts, whatever came before
                if self._in_line and buf:
                    self._drop(f"truncated line {bytes(buf[:40])!r} (a '$' restarted it)")
                buf.clear()
                buf.append(byte)
                self._in_line = True
            elif not self._in_line:
                if byte not in (0x0A, 0x0D):
                    self.garbage_bytes += 1
            elif byte == 0x0A:
                try:
                    out.append(decode(bytes(buf)))
                except ProtocolError as exc:
                    self._drop(str(exc))
                buf.clear()
                self._in_line = False
            else:
                buf.append(byte)
                if len(buf) > self.max_line:
                    self._drop(f"line longer than {self.max_line} bytes")
                    buf.clear()
                    self._in_line = False
        return out

    def _drop(self, reason: str) -> None:
        self.bad_lines += 1
        self.last_error = reason
