"""The virtual bench: a :class:`VirtualPLC` on a pseudo-terminal or a TCP port, a NatNet stream
of the simulated robot, and fault injection on the link.

Start it in-process (tests, benchmarks)::

    with VirtualBench("sim:structure1", speed=None, fault_rate=0.01, seed=0) as bench:
        with make_robot(f"bench:{bench.url}", tracker=bench.natnet_spec) as robot:
            robot.home(); robot.move([2, 0, 0]); tip = robot.measure()

or from the CLI: ``tendonlab bench serve --port 5020 --speed instant``.

Faults (each PLC reply line is hit with probability ``fault_rate``, the kind drawn uniformly
from ``faults``):

* ``garbage``: random bytes before the line;      * ``corrupt``: one byte of the line flipped;
* ``truncate``: only the first part of the line;   * ``lost``: the line is not sent;
* ``wrongseq``: the line with another sequence number (valid checksum);
* ``unknown``: a valid line with an unknown verb instead of the reply;
* ``stall``: the PLC freezes ``stall_s`` s before sending (and everything after waits);
* ``disconnect``: TCP: the connection is closed instead of sending; pty: the PLC goes deaf
  (drops input and output) for ``disconnect_s`` s, an unplugged cable;
* ``noise_in``: line noise on the PC -> PLC wire: one byte of a received chunk flipped, so the
  PLC drops the command and answers ``$0,ERR,CHECKSUM`` (drawn per received chunk with
  probability ``fault_rate``, independently of the reply faults).
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from tendonlab.bench import protocol as P
from tendonlab.errors import SpecError
from tendonlab.robots import make_robot
from tendonlab.robots.simulated import SimulatedRobot
from tendonlab.virtual.natnet_server import NatNetServer
from tendonlab.virtual.plc import VirtualPLC
from tendonlab.virtual.tracker import SimulatedTracker

FAULT_KINDS = ("garbage", "corrupt", "truncate", "lost", "wrongseq", "unknown", "stall", "disconnect", "noise_in")
#: Kinds that hit the PLC's replies (drawn per reply line); ``noise_in`` hits what the PC sends.
REPLY_FAULTS = FAULT_KINDS[:-1]


@dataclass
class FaultStats:
    """Counts of the reply lines, the faults injected (kind -> count) and the PC's connections."""

    replies: int = 0  # reply lines the PLC produced
    injected: dict = field(default_factory=dict)  # kind -> count
    connections: int = 0

    @property
    def faults(self) -> int:
        """Faults injected, all kinds together."""
        return sum(self.injected.values())


class _Disconnect(Exception):
    """Raised inside a connection loop to drop the connection (fault ``disconnect`` on TCP)."""


class _Link:
    """Writes the PLC's replies to one connection, through the fault injector."""

    def __init__(self, bench: "VirtualBench", write, can_disconnect: bool) -> None:
        self.bench = bench
        self._write = write
        self.can_disconnect = can_disconnect
        self.frozen_until = 0.0  # a stall: the PLC neither reads nor writes until then
        self.held: list[bytes] = []  # the lines it sends when the stall ends
        self.deaf_until = 0.0  # an unplugged cable (pty): input and output are lost until then

    def send(self, line: bytes, now: float) -> None:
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
            data[i] = data[i] ^ (1 << int(rng.integers(0, 7))) or 0x3F
            return bytes(data)
        if kind == "truncate":
            return line[: int(rng.integers(1, len(line) - 1))]
        if kind == "lost":
            return b""
        if kind in ("wrongseq", "unknown"):
            msg = P.decode(line)
            if kind == "unknown":
                return P.encode(msg.seq, "WHAT", "?")
            other = msg.seq - 1 if msg.seq > 1 else msg.seq + 1
            return P.encode(other, msg.verb, *msg.fields)
        if kind == "disconnect":
            if self.can_disconnect:
                raise _Disconnect()
            self.deaf_until = now + self.bench.disconnect_s
            return b""
        raise AssertionError(kind)


class VirtualBench:
    """A virtual test bench. ``robot``: a simulated robot or its SPEC (``make_robot``); ``transport``:
    ``"tcp"`` (``port``, 0 = a free one) or ``"pty"``; ``speed`` mm/s or ``None`` (instant);
    ``natnet``: also stream NatNet frames (``natnet_port``, ``frame_rate`` Hz, ``dropout``).
    """

    def __init__(
        self,
        robot: str | SimulatedRobot = "sim:structure1",
        *,
        seed: int | None = 0,
        transport: str = "tcp",
        host: str = "127.0.0.1",
        port: int = 0,
        speed: float | None = 5.0,
        fault_rate: float = 0.0,
        faults=FAULT_KINDS,
        stall_s: float = 1.0,
        disconnect_s: float = 0.5,
        natnet: bool = True,
        natnet_port: int = 0,
        frame_rate: float = 240.0,
        dropout: float = 0.0,
        range_mm: float | None = None,
        switch_mm: float | None = None,
        steps_per_rev: int = 3200,
        keep_log: bool = True,
    ) -> None:
        if transport not in ("tcp", "pty"):
            raise ValueError(f"transport must be 'tcp' or 'pty', got {transport!r}")
        if not 0.0 <= fault_rate <= 0.5:
            raise ValueError(f"fault_rate must be a probability in [0, 0.5], got {fault_rate}")
        faults = tuple(faults)
        unknown = set(faults) - set(FAULT_KINDS)
        if unknown or not faults:
            raise ValueError(f"faults {sorted(unknown) or faults}: choose from {', '.join(FAULT_KINDS)}")
        seeds = np.random.SeedSequence(seed).spawn(3)
        if isinstance(robot, str):
            spec, robot = robot, make_robot(robot, seed=np.random.default_rng(seeds[0]))
            if not isinstance(robot, SimulatedRobot):
                raise SpecError(f"robot SPEC {spec!r}: the virtual bench plays a simulated robot (cc, sim:NAME), not a {type(robot).__name__}")
        self.robot = robot
        self.lock = threading.RLock()
        self.plc = VirtualPLC(
            robot, speed=speed, range_mm=range_mm, switch_mm=switch_mm, steps_per_rev=steps_per_rev,
            lock=self.lock, keep_log=keep_log,
        )
        self.transport, self.host, self._port = transport, host, port
        self.fault_rate, self.faults = float(fault_rate), faults
        self._reply_faults = tuple(k for k in faults if k in REPLY_FAULTS)
        self.stall_s, self.disconnect_s = float(stall_s), float(disconnect_s)
        self._fault_rng = np.random.default_rng(seeds[1])
        self.fault_stats = FaultStats()
        self.bad_lines = 0  # command lines from the PC dropped for framing/checksum
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._current: tuple | None = None  # (socket, thread) of the TCP peer being served
        self._listener: socket.socket | None = None
        self._pty: tuple[int, int] | None = None
        self.url: str | None = None
        self.natnet_server = None
        self.sim_tracker = None
        if natnet:
            self.sim_tracker = SimulatedTracker(robot, dropout=dropout, seed=np.random.default_rng(seeds[2]), lock=self.lock)
            self._natnet_args = dict(port=natnet_port, frame_rate=frame_rate, host=host)

    # ---------------------------------------------------------------------------- faults
    def _draw_fault(self) -> str | None:
        """The fault (or None) for one reply line."""
        kinds = self._reply_faults
        if kinds and self.fault_rate and self._fault_rng.random() < self.fault_rate:
            kind = kinds[int(self._fault_rng.integers(len(kinds)))]
            self._count(kind)
            return kind
        return None

    def _count(self, kind: str) -> None:
        self.fault_stats.injected[kind] = self.fault_stats.injected.get(kind, 0) + 1

    def _noise_in(self, data: bytes) -> bytes:
        """Line noise on a chunk the PC sent (fault ``noise_in``)."""
        if "noise_in" not in self.faults or not self.fault_rate or self._fault_rng.random() >= self.fault_rate:
            return data
        self._count("noise_in")
        corrupted = bytearray(data)
        i = int(self._fault_rng.integers(len(corrupted)))
        if corrupted[i] in (0x24, 0x0A):  # keep the framing bytes: noise inside the line
            i = max(0, min(len(corrupted) - 2, i - 1))
        corrupted[i] ^= 0x01 << int(self._fault_rng.integers(0, 7))
        return bytes(corrupted)

    # ------------------------------------------------------------------------- lifecycle
    def start(self) -> "VirtualBench":
        """Open the port (TCP) or pseudo-terminal (pty), serve it on a thread, start NatNet; sets :attr:`url`."""
        if self.transport == "tcp":
            self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._listener.bind((self.host, self._port))
            self._listener.listen(4)
            self._listener.settimeout(0.05)
            self.port = self._listener.getsockname()[1]
            self.url = f"socket://{self.host}:{self.port}"
            self._spawn(self._accept_loop, "bench-accept")
        else:
            import tty

            master, slave = os.openpty()
            tty.setraw(slave)  # no echo, no line editing: the PLC sees bytes as sent
            self._pty = (master, slave)
            self.url = os.ttyname(slave)
            self._spawn(self._pty_loop, "bench-pty")
        if self.sim_tracker is not None:
            self.natnet_server = NatNetServer(self._frame, **self._natnet_args).start()
        return self

    def _frame(self):
        """What the cameras see now: the robot, on its way if a motion is running.

        During a motion the runners' travel so far is added to the pull the structure had before
        it (a released runner pulls nothing); when the PLC reports DONE the simulated robot's
        own move (backlash, memory) takes over, so the pose may settle by its non-idealities.
        """
        plc = self.plc
        extra = None
        with self.lock:
            travelled = plc.travel_so_far(time.monotonic())
            if travelled is not None:
                before = np.maximum(plc.position_mm, 0.0)  # runners at the start (steps not yet updated)
                extra = np.maximum(plc.position_mm + travelled, 0.0) - before
            return self.sim_tracker.sample((lambda: extra) if extra is not None else None)

    @property
    def natnet_spec(self) -> str | None:
        """Tracker SPEC of this bench's NatNet stream, e.g. ``natnet:127.0.0.1:54123``."""
        if self.natnet_server is None:
            return None
        return f"natnet:{self.host}:{self.natnet_server.port}"

    def stop(self) -> None:
        """Stop serving: join the threads, close the port or pty and the NatNet server."""
        self._stop.set()
        for t in self._threads:
            t.join(timeout=3.0)
        if self._current is not None:
            _close(self._current[0])
        if self._listener is not None:
            self._listener.close()
        if self._pty is not None:
            for fd in self._pty:
                with contextlib.suppress(OSError):
                    os.close(fd)
        if self.natnet_server is not None:
            self.natnet_server.stop()

    def __enter__(self) -> "VirtualBench":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _spawn(self, target, name, *args) -> threading.Thread:
        t = threading.Thread(target=target, args=args, name=name, daemon=True)
        t.start()
        self._threads.append(t)
        return t

    def stats(self) -> dict:
        """What the PLC received and executed, the faults injected and the NatNet frames sent."""
        s = self.plc.stats
        return {
            "commands_received": s.received,
            "moves_executed": s.executed_moves,
            "homes_executed": s.executed_homes,
            "duplicates_answered": s.duplicates,
            "errors_sent": dict(s.errors),
            "reply_lines": self.fault_stats.replies,
            "faults_injected": dict(self.fault_stats.injected),
            "faults_total": self.fault_stats.faults,
            "bad_command_lines": self.bad_lines,
            "connections": self.fault_stats.connections,
            "natnet_frames": self.natnet_server.frames_sent if self.natnet_server else 0,
        }

    # ------------------------------------------------------------------------ transports
    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._listener.accept()
            except (socket.timeout, TimeoutError):
                if self._current is None or not self._current[1].is_alive():
                    self.plc.poll(time.monotonic())  # motions end with nobody listening; the reply is lost
                continue
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if self._current is not None:  # a serial port has one peer: the newest wins
                _close(self._current[0])
            self.fault_stats.connections += 1
            t = threading.Thread(target=self._serve_tcp, args=(conn,), name="bench-conn", daemon=True)
            self._current = (conn, t)
            t.start()

    def _serve_tcp(self, conn: socket.socket) -> None:
        def read(timeout: float) -> bytes | None:
            ready, _, _ = select.select([conn], [], [], timeout)
            if not ready:
                return b""
            data = conn.recv(4096)
            return data if data else None

        try:
            self._serve(read, conn.sendall, can_disconnect=True)
        except (_Disconnect, OSError, ValueError):
            pass
        finally:
            _close(conn)

    def _pty_loop(self) -> None:
        master, _ = self._pty
        self.fault_stats.connections += 1

        def read(timeout: float) -> bytes | None:
            ready, _, _ = select.select([master], [], [], timeout)
            if not ready:
                return b""
            try:
                return os.read(master, 4096)
            except OSError as exc:
                if exc.errno == errno.EIO:  # no process has the terminal open: like silence
                    time.sleep(timeout)
                    return b""
                raise

        def write(data: bytes) -> None:
            view = memoryview(data)
            while view:
                n = os.write(master, view)
                view = view[n:]

        try:
            self._serve(read, write, can_disconnect=False)
        except OSError:
            if not self._stop.is_set():
                raise

    def _serve(self, read, write, *, can_disconnect: bool) -> None:
        """One connection: read commands, answer them, report motions as they end."""
        plc = self.plc
        reader = P.LineReader()
        link = _Link(self, write, can_disconnect)
        while not self._stop.is_set():
            now = time.monotonic()
            if now < link.frozen_until:
                # Stalled: input waits in the OS buffer, motions do not report, nothing is sent.
                time.sleep(min(0.05, link.frozen_until - now))
                continue
            link.thaw(now)
            event = plc.next_event()
            timeout = 0.05 if event is None else min(0.05, max(0.0, event - now))
            data = read(timeout)
            if data is None:
                return  # the PC closed the connection
            now = time.monotonic()
            for line in plc.poll(now):
                link.send(line, now)
            if not data:
                continue
            if now < link.deaf_until:
                continue  # unplugged: what the PC sends is lost
            before = reader.bad_lines
            messages = reader.feed(self._noise_in(data))
            if reader.bad_lines > before:
                self.bad_lines += reader.bad_lines - before
                link.send(plc.bad_line(reader.last_error or ""), now)
            for msg in messages:
                for line in plc.handle(msg, now):
                    link.send(line, now)


def _close(sock: socket.socket) -> None:
    """Shut a socket down and close it; a peer already gone is no error."""
    with contextlib.suppress(OSError):
        sock.shutdown(socket.SHUT_RDWR)
    with contextlib.suppress(OSError):
        sock.close()
