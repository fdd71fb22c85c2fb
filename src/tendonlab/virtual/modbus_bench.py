"""The virtual bench over Modbus: a :class:`~tendonlab.virtual.modbus_plc.ModbusPLC` served by a
pymodbus server on TCP or RTU (a pseudo-terminal), with the NatNet stream and fault injection
of :class:`~tendonlab.virtual.bench.VirtualBench`.

Start it in-process (tests, benchmarks)::

    with ModbusBench("sim:structure1", speed=None, fault_rate=0.02, seed=0) as bench:
        with make_robot(f"bench:{bench.url}", tracker=bench.natnet_spec) as robot:
            robot.home(); robot.move([2, 0, 0])

or ``tendonlab bench serve --modbus-tcp 127.0.0.1:5020``. On RTU the pymodbus serial server
opens the slave end of one pty; a thread copies bytes between its master and the master of a
second pty, whose slave end is the PC's port (:attr:`url`, ``modbus-rtu:///dev/pts/N``), as a
null-modem cable would.

Faults (each Modbus request is hit with probability ``fault_rate``, the kind drawn uniformly
from ``faults``; ``stale`` and ``heartbeat`` only hit reads):

* ``timeout``: no response; half of them the request was lost (not executed), half the
  response (executed);
* ``exception``: an exception response (06 busy or 04 device failure), nothing executed;
* ``disconnect``: TCP: the connection is closed (before or after executing); RTU: the line is
  dead for ``disconnect_s`` s (an unplugged cable);
* ``stale``: the read returns the status block as it was at the previous read;
* ``heartbeat``: the heartbeat counter freezes for ``freeze_s`` s.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import os
import select
import threading
import time

from tendonlab.bench import modbus_map as M
from tendonlab.bench.modbus_map import RegisterMap, require_pymodbus
from tendonlab.robots.simulated import SimulatedRobot
from tendonlab.virtual.bench import VirtualBench
from tendonlab.virtual.modbus_plc import ModbusPLC, WriteRefused
from tendonlab.virtual.natnet_server import NatNetServer

__all__ = ["MODBUS_FAULT_KINDS", "ModbusBench"]

#: Every fault kind of the Modbus bench, as named in ``ModbusBench(faults=...)`` and ``bench serve --faults``.
MODBUS_FAULT_KINDS = ("timeout", "exception", "disconnect", "stale", "heartbeat")
_READ_ONLY = ("stale", "heartbeat")


class ModbusBench(VirtualBench):
    """A virtual bench whose PLC speaks the Modbus register map (``docs/bench-modbus.md``).

    ``transport``: ``"modbus-tcp"`` (``host``, ``port``; 0 = a free one) or ``"modbus-rtu"``
    (a pty pair, ``baudrate``); ``register_map``: a path or :class:`RegisterMap` (default the
    reference map); ``heartbeat_ms``, ``freeze_s`` (a frozen heartbeat), ``disconnect_s`` (RTU);
    the other options are :class:`VirtualBench`'s.

    Examples
    --------
    A bench robot over Modbus TCP on a free loopback port (no NatNet stream, instant runners):

    >>> from tendonlab.robots import make_robot
    >>> with ModbusBench("cc", speed=None, natnet=False) as bench:
    ...     print(bench.url)
    ...     with make_robot(f"bench:{bench.url}") as robot:
    ...         print((robot.move([2.0, 0.0, 0.5]).tolist(), bench.plc.position_mm.tolist()))
    ...     print(bench.stats()["commands_executed"])               # the robot gave the bench back on close
    modbus-tcp://127.0.0.1:...
    ([2.0, 0.0, 0.5], [2.0, 0.0, 0.5])
    {'MOVE': 1, 'RELEASE': 1}
    """

    TRANSPORTS = ("modbus-tcp", "modbus-rtu")
    FAULTS = MODBUS_FAULT_KINDS

    def __init__(
        self,
        robot="sim:structure1",
        *,
        transport: str = "modbus-tcp",
        register_map=None,
        heartbeat_ms: int = 10,
        freeze_s: float = 0.3,
        baudrate: int = 115200,
        **options,
    ) -> None:
        self.register_map = register_map if isinstance(register_map, RegisterMap) else RegisterMap.load(register_map)
        self.heartbeat_ms = heartbeat_ms
        super().__init__(robot, transport=transport, **options)
        if not freeze_s > 0:
            raise ValueError(f"freeze_s must be > 0 s, got {freeze_s}")
        self.freeze_s, self.baudrate = float(freeze_s), int(baudrate)
        self.requests = 0  # Modbus requests served (faulted ones included)
        self._drop_reply = False
        self._last_status: dict | None = None  # the status block of the last read (a stale read shows it)
        self._deaf_until = 0.0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server = None
        self._ptys: list[int] = []

    def _make_plc(self, robot: SimulatedRobot, **options) -> ModbusPLC:
        return ModbusPLC(robot, register_map=self.register_map, heartbeat_ms=self.heartbeat_ms, **options)

    # ---------------------------------------------------------------------------- faults
    def _draw(self, read: bool) -> str | None:
        """The fault (or None) for one request."""
        if not self.fault_rate or self._fault_rng.random() >= self.fault_rate:
            return None
        kinds = self.faults if read else tuple(k for k in self.faults if k not in _READ_ONLY)
        if not kinds:
            return None
        kind = kinds[int(self._fault_rng.integers(len(kinds)))]
        self._count(kind)
        return kind

    async def _action(self, function_code, start, address, count, registers, values):
        """pymodbus's hook on every access (before the registers are read or written)."""
        from pymodbus.constants import ExcCodes  # lazy: pymodbus

        now = time.monotonic()
        self.requests += 1
        with self.lock:
            kind = self._draw(read=values is None)
            if kind == "exception":
                return ExcCodes.DEVICE_BUSY if self._fault_rng.random() < 0.5 else ExcCodes.DEVICE_FAILURE
            lost = False
            if kind in ("timeout", "disconnect"):
                self._drop_reply = True
                lost = self._fault_rng.random() < 0.5  # the request itself never arrived
                if kind == "disconnect":
                    self._disconnect(now)
                if lost:
                    return ExcCodes.DEVICE_FAILURE  # its reply is dropped too
            if kind == "heartbeat":
                self.plc.freeze_heartbeat(now, self.freeze_s)
            if values is not None:
                try:
                    self.plc.write(address, list(values), now)
                except WriteRefused as exc:
                    return ExcCodes.ILLEGAL_VALUE if exc.code == M.E_OWNED else ExcCodes.ILLEGAL_ADDRESS
            else:
                self.plc.stats.reads += 1
            regs = self.plc.fill({}, now)
            status = self.register_map.status
            if kind == "stale" and self._last_status is not None:
                regs.update(self._last_status)  # the status block as the previous read showed it
            elif values is None and address < status.start + status.count and address + count > status.start:
                self._last_status = {a: regs[a] for a in range(status.start, status.start + status.count)}
            for addr, value in regs.items():
                registers[addr - start] = value
        return None

    def _trace_packet(self, sending: bool, data: bytes) -> bytes:
        """pymodbus's hook on every frame: drops the reply of a ``timeout``/``disconnect`` fault."""
        if sending and self._drop_reply:
            self._drop_reply = False
            return b""
        return data

    def _disconnect(self, now: float) -> None:
        if self.transport == "modbus-rtu":
            self._deaf_until = now + self.disconnect_s
            return
        for conn in list(self._server.active_connections.values()):
            conn.close()

    # ------------------------------------------------------------------------- lifecycle
    def start(self) -> "ModbusBench":
        """Serve the PLC (pymodbus server on a thread) and start NatNet; sets :attr:`url`."""
        require_pymodbus()
        ready = threading.Event()
        failure: list[BaseException] = []
        if self.transport == "modbus-rtu":
            import tty

            self._ptys = [fd for _ in range(2) for fd in os.openpty()]
            for fd in self._ptys[1::2]:
                tty.setraw(fd)
            self._spawn(self._bridge, "modbus-rtu-line")
            self.url = f"modbus-rtu://{os.ttyname(self._ptys[3])}"
        self._spawn(self._serve_thread, "modbus-server", ready, failure)
        if not ready.wait(10.0) or failure:
            self.stop()
            raise RuntimeError(f"the Modbus server did not start: {failure[0] if failure else 'no answer in 10 s'}")
        if self.sim_tracker is not None:
            self.natnet_server = NatNetServer(self._frame, **self._natnet_args).start()
        return self

    def _device(self):
        from pymodbus.simulator import DataType, SimData, SimDevice  # lazy: pymodbus

        m = self.register_map
        blocks = [SimData(m.command.start, count=m.command.count, datatype=DataType.REGISTERS)]
        blocks += [SimData(b.start, count=b.count, datatype=DataType.REGISTERS, readonly=True) for b in (m.status, m.identity)]
        unit = m.unit if self.transport == "modbus-rtu" else 0  # TCP: any unit identifier
        return SimDevice(unit, simdata=sorted(blocks, key=lambda b: b.address), action=self._action)

    def _serve_thread(self, ready: threading.Event, failure: list) -> None:
        from pymodbus import FramerType  # lazy: pymodbus
        from pymodbus.server import ModbusSerialServer, ModbusTcpServer  # lazy: pymodbus

        if logging.getLogger("pymodbus").level == logging.NOTSET:
            logging.getLogger("pymodbus").setLevel(logging.CRITICAL)  # faults are expected: keep them off stderr
        loop = asyncio.new_event_loop()
        self._loop = loop

        async def main():
            if self.transport == "modbus-tcp":
                server = ModbusTcpServer(self._device(), address=(self.host, self._port), trace_packet=self._trace_packet)
            else:
                server = ModbusSerialServer(
                    self._device(), port=os.ttyname(self._ptys[1]), baudrate=self.baudrate, framer=FramerType.RTU,
                    trace_packet=self._trace_packet,
                )
            self._server = server
            await server.serve_forever(background=True)
            if self.transport == "modbus-tcp":
                self.port = server.transport.sockets[0].getsockname()[1]
                self.url = f"modbus-tcp://{self.host}:{self.port}"
            ready.set()
            await server.serving

        try:
            loop.run_until_complete(main())
        except BaseException as exc:  # noqa: BLE001 - reported to start()
            failure.append(exc)
            ready.set()
        finally:
            loop.close()

    def _bridge(self) -> None:
        """The null-modem cable between the server's pty and the PC's (RTU); dead while unplugged."""
        server_end, pc_end = self._ptys[0], self._ptys[2]
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([server_end, pc_end], [], [], 0.05)
            except (OSError, ValueError):
                return
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except OSError as exc:
                    if exc.errno == errno.EIO:  # the PC's program closed its port: like silence
                        time.sleep(0.02)
                        continue
                    return
                if time.monotonic() < self._deaf_until:
                    continue
                with contextlib.suppress(OSError):
                    os.write(pc_end if fd == server_end else server_end, data)

    def stop(self) -> None:
        """Stop the server, the pty line and NatNet."""
        if self._loop is not None and self._server is not None and self._loop.is_running():
            with contextlib.suppress(RuntimeError):
                asyncio.run_coroutine_threadsafe(self._server.shutdown(), self._loop).result(timeout=3.0)
        super().stop()
        for fd in self._ptys:
            with contextlib.suppress(OSError):
                os.close(fd)
        self._ptys = []

    def stats(self) -> dict:
        """What the PLC was asked and executed and the faults injected."""
        s = self.plc.stats
        return {
            "requests": self.requests,
            "reads": s.reads,
            "writes": s.writes,
            "commands_executed": dict(s.executed),
            "repeats_not_executed": s.repeats,
            "old_ignored": s.old,
            "writes_refused": s.refused,
            "leases_expired": s.leases_expired,
            "errors": dict(s.errors),
            "faults_injected": dict(self.fault_stats.injected),
            "faults_total": self.fault_stats.faults,
            "natnet_frames": self.natnet_server.frames_sent if self.natnet_server else 0,
        }
