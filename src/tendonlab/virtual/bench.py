"""The virtual bench: a :class:`VirtualPLC` on a pseudo-terminal or a TCP port, a NatNet stream
of the simulated robot, and fault injection on the link.

Start it in-process (tests, benchmarks)::

    with VirtualBench("sim:structure1", speed=None, fault_rate=0.01, seed=0) as bench:
        with make_robot(f"bench:{bench.url}", tracker=bench.natnet_spec) as robot:
            robot.home(); robot.move([2, 0, 0]); tip = robot.measure()

or from the CLI: ``tendonlab bench serve --port 5020 --speed instant``.

Faults on the link (:mod:`tendonlab.virtual.faults`): each PLC reply line is hit with
probability ``fault_rate``, the kind drawn from ``faults``; ``noise_in`` hits what the PC sends.

Over TCP every connection is served at once, each a channel of the PLC: the PLC itself refuses
a second program's commands (sessions), and a closed connection releases its session.
"""

from __future__ import annotations

import contextlib
import errno
import itertools
import os
import select
import socket
import threading
import time

import numpy as np

from tendonlab.bench import protocol as P
from tendonlab.errors import SpecError
from tendonlab.robots import make_robot
from tendonlab.robots.simulated import SimulatedRobot
from tendonlab.virtual.faults import FAULT_KINDS, REPLY_FAULTS, Disconnect, FaultStats, FaultyLink
from tendonlab.virtual.natnet_server import NatNetServer
from tendonlab.virtual.plc import VirtualPLC
from tendonlab.virtual.tracker import SimulatedTracker


class VirtualBench:
    """A virtual test bench. ``robot``: a simulated robot or its SPEC (``make_robot``); ``transport``:
    ``"tcp"`` (``port``, 0 = a free one) or ``"pty"``; ``speed`` mm/s or ``None`` (instant);
    ``natnet``: also stream NatNet frames (``natnet_port``, ``frame_rate`` Hz, ``dropout``);
    ``faults``: the kinds to draw from (default all of :attr:`FAULTS`); ``lease``: seconds the
    PLC keeps a session whose connection sends nothing (None: for ever).

    A subclass serving another protocol sets :attr:`TRANSPORTS` and :attr:`FAULTS` and builds its
    PLC in :meth:`_make_plc` (:class:`~tendonlab.virtual.modbus_bench.ModbusBench`).

    Examples
    --------
    The bench robot drives the virtual PLC over TCP and measures the tip ``(3,)`` mm through the
    bench's NatNet stream (0.1 mm noise per axis):

    >>> from tendonlab.robots import make_robot
    >>> with VirtualBench("sim:structure1", speed=None, seed=0) as bench:
    ...     with make_robot(f"bench:{bench.url}", tracker=bench.natnet_spec, seed=0) as robot:
    ...         robot.home()
    ...         print((robot.move([2.0, 0.0, 0.5]).tolist(), bench.plc.position_mm.tolist()))
    ...         tip = robot.measure()
    ...         print(tip.shape, bool(np.linalg.norm(tip - bench.robot.true_tip()) < 1.0))
    ...     print(bench.stats()["moves_executed"], bench.stats()["homes_executed"])
    ([2.0, 0.0, 0.5], [2.0, 0.0, 0.5])
    (3,) True
    1 1
    """

    #: The transports this bench serves, and the fault kinds it can inject.
    TRANSPORTS = ("tcp", "pty")
    FAULTS = FAULT_KINDS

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
        faults=None,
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
        lease: float | None = P.LEASE_S,
    ) -> None:
        if transport not in self.TRANSPORTS:
            raise ValueError(f"transport must be one of {', '.join(map(repr, self.TRANSPORTS))}, got {transport!r}")
        for name, value in (("port", port), ("natnet_port", natnet_port)):
            if int(value) != value or not 0 <= value <= 65535:
                raise ValueError(f"{name} {value}: outside the TCP port range 0..65535 (0: a free one)")
        if not 0.0 <= fault_rate <= 0.5:
            raise ValueError(f"fault_rate must be a probability in [0, 0.5], got {fault_rate}")
        faults = self.FAULTS if faults is None else tuple(faults)
        unknown = set(faults) - set(self.FAULTS)
        if unknown or not faults:
            raise ValueError(f"faults {sorted(unknown) or faults}: choose from {', '.join(self.FAULTS)}")
        seeds = np.random.SeedSequence(seed).spawn(3)
        if isinstance(robot, str):
            spec, robot = robot, make_robot(robot, seed=np.random.default_rng(seeds[0]))
            if not isinstance(robot, SimulatedRobot):
                raise SpecError(f"robot SPEC {spec!r}: the virtual bench plays a simulated robot (cc, sim:NAME), not a {type(robot).__name__}")
        self.robot = robot
        self.lock = threading.RLock()
        self.plc = self._make_plc(
            robot, speed=speed, range_mm=range_mm, switch_mm=switch_mm, steps_per_rev=steps_per_rev,
            lock=self.lock, keep_log=keep_log, lease=lease,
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
        self._connections: set[socket.socket] = set()  # the TCP peers being served
        self.accept_errors = 0  # accepts that failed for lack of descriptors (EMFILE) and were retried
        self._channels = itertools.count(1)
        self._listener: socket.socket | None = None
        self._pty: tuple[int, int] | None = None
        self.url: str | None = None
        self.natnet_server = None
        self.sim_tracker = None
        if natnet:
            self.sim_tracker = SimulatedTracker(robot, dropout=dropout, seed=np.random.default_rng(seeds[2]), lock=self.lock)
            self._natnet_args = dict(port=natnet_port, frame_rate=frame_rate, host=host)

    def _make_plc(self, robot: SimulatedRobot, **options):
        """The PLC this bench serves (here the line protocol's :class:`VirtualPLC`)."""
        return VirtualPLC(robot, **options)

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
        corrupted[i] ^= 0x01 << int(self._fault_rng.integers(0, 8))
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
        for conn in list(self._connections):
            _close(conn)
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
                if not self._connections:
                    self.plc.poll(time.monotonic())  # motions end with nobody listening; the reply is lost
                continue
            except OSError as exc:
                if exc.errno in (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM, errno.ECONNABORTED):
                    self.accept_errors += 1  # out of descriptors for now (a flood of clients): wait, then go on
                    time.sleep(0.05)
                    continue
                return  # the listener was closed: the bench stops
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            # Every connection is served: the PLC's sessions decide who may move the robot.
            self.fault_stats.connections += 1
            self._connections.add(conn)
            threading.Thread(target=self._serve_tcp, args=(conn,), name="bench-conn", daemon=True).start()

    def _serve_tcp(self, conn: socket.socket) -> None:
        def read(timeout: float) -> bytes | None:
            ready, _, _ = select.select([conn], [], [], timeout)
            if not ready:
                return b""
            data = conn.recv(4096)
            return data if data else None

        channel = next(self._channels)
        try:
            self._serve(read, conn.sendall, channel, can_disconnect=True)
        except (Disconnect, OSError, ValueError):
            pass
        finally:
            self.plc.release(channel)  # before the close: a reconnect finds the session free
            self._connections.discard(conn)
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
            self._serve(read, write, "pty", can_disconnect=False)
        except OSError:
            if not self._stop.is_set():
                raise

    def _serve(self, read, write, channel, *, can_disconnect: bool) -> None:
        """One connection (``channel`` of the PLC): read commands, answer them, report motions as
        they end. A corrupt line (bad checksum, a non-ASCII byte) is answered and dropped."""
        plc = self.plc
        reader = P.LineReader()
        link = FaultyLink(self, write, can_disconnect)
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
            for line in plc.poll(now, channel):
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
                for line in plc.handle(msg, now, channel):
                    link.send(line, now)


def _close(sock: socket.socket) -> None:
    """Shut a socket down and close it; a peer already gone is no error."""
    with contextlib.suppress(OSError):
        sock.shutdown(socket.SHUT_RDWR)
    with contextlib.suppress(OSError):
        sock.close()
