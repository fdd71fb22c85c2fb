"""Fault injection on the virtual bench's link: what a noisy, unreliable line does to the lines.

Faults (each PLC reply line is hit with probability ``fault_rate``, the kind drawn uniformly
from ``faults``):

* ``garbage``: random bytes before the line;      * ``corrupt``: one bit (of 8) of a byte flipped;
* ``truncate``: only the first part of the line;   * ``lost``: the line is not sent;
* ``wrongseq``: the line with another sequence number (valid checksum);
* ``unknown``: a valid line with an unknown verb instead of the reply;
* ``stall``: the PLC freezes ``stall_s`` s before sending (and everything after waits);
* ``disconnect``: TCP: the connection is closed instead of sending; pty: the PLC goes deaf
  (drops input and output) for ``disconnect_s`` s, an unplugged cable;
* ``noise_in``: line noise on the PC -> PLC wire: one bit (of 8) of a received chunk flipped, so the
  PLC drops the command and answers ``$0,ERR,CHECKSUM`` (drawn per received chunk with
  probability ``fault_rate``, independently of the reply faults).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tendonlab.bench import protocol as P

#: Every fault kind, as named in ``VirtualBench(faults=...)`` and ``bench serve --faults``.
FAULT_KINDS = ("garbage", "corrupt", "truncate", "lost", "wrongseq", "unknown", "stall", "disconnect", "noise_in")
#: Kinds that hit the PLC's replies (drawn per reply line); ``noise_in`` hits what the PC sends.
REPLY_FAULTS = FAULT_KINDS[:-1]


@dataclass
class FaultStats:
    """Counts of the reply lines, the faults injected (kind -> count) and the PC's connections.

    Examples
    --------
    >>> stats = FaultStats(replies=8, injected={"garbage": 2, "lost": 1})
    >>> stats.faults
    3
    """

    replies: int = 0  # reply lines the PLC produced
    injected: dict = field(default_factory=dict)  # kind -> count
    connections: int = 0

    @property
    def faults(self) -> int:
        """Faults injected, all kinds together."""
        return sum(self.injected.values())


class Disconnect(Exception):
    """Raised inside a connection loop to drop the connection (fault ``disconnect`` on TCP).

    Examples
    --------
    A link whose every other reply is a ``disconnect`` fault (seeded):

    >>> from tendonlab.virtual.bench import VirtualBench
    >>> bench = VirtualBench("cc", fault_rate=0.5, faults=["disconnect"], natnet=False, seed=0)
    >>> link = FaultyLink(bench, lambda line: None, can_disconnect=True)
    >>> for seq in range(1, 9):
    ...     link.send(P.encode(seq, "ACK"), now=0.0)
    Traceback (most recent call last):
    ...
    tendonlab.virtual.faults.Disconnect
    >>> bench.fault_stats.injected
    {'disconnect': 1}
    """


class FaultyLink:
    """Writes the PLC's replies to one connection of ``bench`` (a :class:`VirtualBench`: its
    fault draw, random generator, stall and disconnect times) through the fault injector;
    ``write(bytes)`` sends, ``can_disconnect``: a ``disconnect`` fault closes the connection
    (TCP) rather than going deaf (pty).

    Examples
    --------
    Eight ACK lines through a link that adds garbage or loses a line, each with probability
    0.25 (seeded); the PC's :class:`~tendonlab.bench.protocol.LineReader` drops the garbage:

    >>> from tendonlab.virtual.bench import VirtualBench
    >>> bench = VirtualBench("cc", fault_rate=0.5, faults=["garbage", "lost"], natnet=False, seed=0)
    >>> sent = []
    >>> link = FaultyLink(bench, sent.append, can_disconnect=True)
    >>> for seq in range(1, 9):
    ...     link.send(P.encode(seq, "ACK"), now=0.0)
    >>> bench.fault_stats
    FaultStats(replies=8, injected={'garbage': 2, 'lost': 1}, connections=0)
    >>> print([message.seq for message in P.LineReader().feed(b"".join(sent))])
    [1, 2, 3, 4, 5, 6, 7]
    """

    def __init__(self, bench, write, can_disconnect: bool) -> None:
        self.bench = bench
        self._write = write
        self.can_disconnect = can_disconnect
        self.frozen_until = 0.0  # a stall: the PLC neither reads nor writes until then
        self.held: list[bytes] = []  # the lines it sends when the stall ends
        self.deaf_until = 0.0  # an unplugged cable (pty): input and output are lost until then

    def send(self, line: bytes, now: float) -> None:
        """Send one reply ``line`` at time ``now`` (s, monotonic), faulted, held or dropped."""
        bench = self.bench
        bench.fault_stats.replies += 1
        if now < self.deaf_until:
            return
        if now < self.frozen_until:
            self.held.append(line)
            return
        kind = bench._draw_fault()
        if kind == "stall":
            self.frozen_until = now + bench.stall_s
            self.held.append(line)
            return
        out = line if kind is None else self._faulted(kind, line, now)
        if out:
            self._write(out)

    def thaw(self, now: float) -> None:
        """End a stall that is over: send what was held, in order."""
        if self.held and now >= self.frozen_until:
            held, self.held = self.held, []
            for line in held:
                if now >= self.deaf_until:
                    self._write(line)

    def _faulted(self, kind: str, line: bytes, now: float) -> bytes:
        rng = self.bench._fault_rng
        if kind == "garbage":
            noise = rng.integers(0, 256, int(rng.integers(1, 24)), dtype=np.uint8).tobytes()
            return noise + line
        if kind == "corrupt":
            data = bytearray(line)
            i = int(rng.integers(1, len(data) - 1))
            data[i] = data[i] ^ (1 << int(rng.integers(0, 8))) or 0x3F
            return bytes(data)
        if kind == "truncate":
            return line[: int(rng.integers(1, len(line) - 1))]
        if kind == "lost":
            return b""
        if kind in ("wrongseq", "unknown"):
            msg = P.decode(line)
            if kind == "unknown":
                return P.encode(msg.seq, "WHAT", "?", session=msg.session)
            other = msg.seq - 1 if msg.seq > 1 else msg.seq + 1
            return P.encode(other, msg.verb, *msg.fields, session=msg.session)
        if kind == "disconnect":
            if self.can_disconnect:
                raise Disconnect()
            self.deaf_until = now + self.bench.disconnect_s
            return b""
        raise AssertionError(kind)
