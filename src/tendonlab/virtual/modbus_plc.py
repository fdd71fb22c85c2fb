"""The PLC program of the Modbus register map (``docs/bench-modbus.md``) as pure logic.

:class:`ModbusPLC` is what a PLC programmer writes from the structured-text state machine of the
docs page, played on the virtual bench's one motor model (:class:`~tendonlab.virtual.drive.Drive`):
the PC writes the command block (targets in µm, the command word, a sequence number); on each
scan the PLC executes a command once, when its number differs from the last one it executed
and lies ahead of it, and reports state, the number the state refers to, error code, positions,
limit switches, a heartbeat and the owner in the status block. One program owns the bench at a
time: a command write claims it (its owner register), each of its writes renews the lease,
another program's writes are refused with exception 03 until the owner gives the bench back
(RELEASE) or stays silent for the lease (never during a motion). It does no I/O: the Modbus server
(:mod:`tendonlab.virtual.modbus_bench`) calls :meth:`ModbusPLC.write` and :meth:`ModbusPLC.fill`
with the time (``now``, seconds on any monotonic clock), so tests drive it step by step.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from tendonlab.bench import modbus_map as M
from tendonlab.bench.modbus_map import SEQ_WINDOW, seq_ahead
from tendonlab.bench.protocol import LEASE_S
from tendonlab.robots.simulated import SimulatedRobot
from tendonlab.virtual.drive import Drive, ExecutedCommand

__all__ = ["ModbusPLC", "ModbusPLCStats", "WriteRefused"]


class WriteRefused(ValueError):
    """A command write the PLC refuses, answered with Modbus exception ``code`` (03: another
    program owns the bench, or no owner id; 02: not the whole command block).

    Examples
    --------
    >>> WriteRefused(3, "owned by program 7").code
    3
    """

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


@dataclass
class ModbusPLCStats:
    """What the PLC was asked and did: register ``reads`` and ``writes``, commands ``executed``
    (word -> count), ``repeats`` (a write whose number is the last executed one: not executed
    again), ``old`` (a number behind the last one: ignored) and ``errors`` (code name -> count).

    Examples
    --------
    The same command block written twice (a PC retrying a write whose response was lost) is
    executed once:

    >>> from tendonlab.robots import make_robot
    >>> plc = ModbusPLC(make_robot("cc"), speed=None)
    >>> block = plc.map.encode_command([2000, 0, 0], M.MOVE, seq=1, owner=7)
    >>> plc.write(plc.map.command.start, block, now=0.0)
    >>> plc.write(plc.map.command.start, block, now=0.1)
    >>> plc.stats
    ModbusPLCStats(reads=0, writes=2, executed={'MOVE': 1}, repeats=1, old=0, refused=0, leases_expired=0, errors={})
    """

    reads: int = 0
    writes: int = 0
    executed: dict = field(default_factory=dict)
    repeats: int = 0
    old: int = 0
    refused: int = 0  # command writes refused: another program owned the bench, no owner id, part of the block
    leases_expired: int = 0  # owners released because they wrote nothing for the lease
    errors: dict = field(default_factory=dict)


class ModbusPLC:
    """The register-map PLC driving ``robot`` (a :class:`SimulatedRobot`) through a :class:`Drive`.

    ``register_map``: a :class:`~tendonlab.bench.modbus_map.RegisterMap` (default the reference
    map); ``heartbeat_ms``: the heartbeat counter's period; ``lease``: seconds an owner that
    writes nothing is kept (None: until it gives the bench back); ``motors``: the
    :class:`~tendonlab.virtual.drive.Drive`'s options (``speed`` mm/s or None for instant,
    ``mm_per_rev``, ``steps_per_rev``, ``range_mm``, ``switch_mm``, ``keep_log``).

    Examples
    --------
    Driven step by step, time passed in (s): program 7 writes a MOVE of motor 1 to 2000 µm and
    reads the status block back; program 9's HOME is refused while 7 owns the bench:

    >>> from tendonlab.robots import make_robot
    >>> plc = ModbusPLC(make_robot("cc"), speed=None)
    >>> m = plc.map
    >>> plc.write(m.command.start, m.encode_command([2000, 0, 0], M.MOVE, seq=1, owner=7), now=0.0)
    >>> status = m.decode_status(plc.registers(m.status.start, m.status.count, now=0.0))
    >>> M.STATES[status.state], status.state_seq, status.position_um, status.owner
    ('DONE', 1, (2000, 0, 0), 7)
    >>> plc.write(m.command.start, m.encode_command([0, 0, 0], M.HOME, seq=2, owner=9), now=0.1)
    Traceback (most recent call last):
    ...
    tendonlab.virtual.modbus_plc.WriteRefused: program 9 wrote the command block while program 7 owns the bench
    """

    name = "tendonlab-virtual-modbus-plc"

    def __init__(
        self,
        robot: SimulatedRobot,
        *,
        register_map: M.RegisterMap | None = None,
        heartbeat_ms: int = 10,
        lock: threading.RLock | None = None,
        lease: float | None = LEASE_S,
        **motors,
    ) -> None:
        if lease is not None and not 0 < lease <= 65.535:
            raise ValueError(f"lease must be > 0 s and at most 65.535 s (one register of ms), or None: for ever; got {lease}")
        self.lease = None if lease is None else float(lease)
        self.drive = Drive(robot, **motors)
        self.map = register_map or M.RegisterMap.load()
        if self.map.motors != self.drive.n:
            raise ValueError(f"register map {self.map.source}: {self.map.motors} motors, the robot has {self.drive.n} cables")
        if int(heartbeat_ms) != heartbeat_ms or not 1 <= heartbeat_ms <= 65535:
            raise ValueError(f"heartbeat_ms must be an integer 1..65535, got {heartbeat_ms}")
        self.heartbeat_ms = int(heartbeat_ms)
        self.lock = lock or threading.RLock()
        self.command_regs = [0] * self.map.command.count  # as the PC last wrote them
        self.state, self.state_seq, self.error, self.error_motor = M.IDLE, 0, M.E_NONE, 0
        self.last_seq = 0  # the last command number executed (RETAIN on a real PLC)
        self._ignored = 0  # an old number already counted
        self._frozen: tuple[float, int] | None = None  # (until, value) of a frozen heartbeat
        self.owner = 0  # the id of the program that owns the bench, 0: none
        self._owner_seen = 0.0  # its last write (or the end of a motion)
        self.stats = ModbusPLCStats()

    # ---------------------------------------------------------------------- the drive's view
    @property
    def position_mm(self) -> np.ndarray:
        """``(n,)`` mm: each runner's position from home."""
        return self.drive.position_mm

    @property
    def log(self) -> list[ExecutedCommand]:
        """Every executed MOVE/HOME, in order (the drive's audit log)."""
        return self.drive.log

    def travel_so_far(self, now: float) -> np.ndarray | None:
        """``(n,)`` mm the runners moved since the running motion began (None if idle)."""
        with self.lock:
            return self.drive.travel_so_far(now)

    def next_event(self) -> float | None:
        """When the running motion ends (None if idle)."""
        return self.drive.next_event()

    # ---------------------------------------------------------------------------- heartbeat
    def heartbeat(self, now: float) -> int:
        """The heartbeat counter at ``now``: +1 every ``heartbeat_ms``, wrapping at 65536."""
        if self._frozen is not None:
            until, value = self._frozen
            if now < until:
                return value
            self._frozen = None
        return int(now * 1000.0 // self.heartbeat_ms) % 65536

    def freeze_heartbeat(self, now: float, seconds: float) -> None:
        """Hold the heartbeat for ``seconds`` s from ``now`` (a PLC program that stopped scanning)."""
        with self.lock:
            self._frozen = (now + float(seconds), self.heartbeat(now))

    # ---------------------------------------------------------------------------- registers
    def write(self, address: int, values, now: float) -> None:
        """The PC wrote ``values`` at ``address`` (the whole command block); then a scan runs.
        :class:`WriteRefused` (nothing stored) for part of the block, no owner id, or while
        another program owns the bench."""
        with self.lock:
            block = self.map.command
            self.stats.writes += 1
            if address != block.start or len(values) != block.count:
                self.stats.refused += 1
                raise WriteRefused(2, f"registers {address}..{address + len(values) - 1}: the command block "
                                      f"{block.start}..{block.start + block.count - 1} is written whole, in one request")
            regs = [int(v) & 0xFFFF for v in values]
            _, word, _, writer = self.map.decode_command(regs)
            self._expire(now)
            # A STOP is obeyed from any program (an emergency stop must not wait for a lease).
            if word != M.STOP and (writer == 0 or self.owner not in (0, writer)):
                self.stats.refused += 1
                raise WriteRefused(3, "a command block without an owner id" if writer == 0 else
                                      f"program {writer} wrote the command block while program {self.owner} owns the bench")
            if word != M.STOP:
                self.owner, self._owner_seen = writer, now  # claimed, or renewed
            self.command_regs = regs
            if self.last_seq and self.map.decode_command(self.command_regs)[2] == self.last_seq:
                self.stats.repeats += 1  # a resend of the last command: not executed again
            self.scan(now)

    def lease_left(self, now: float) -> float:
        """Seconds until the owner's lease ends at ``now`` (0: nobody owns the bench; inf: no lease or a motion runs)."""
        with self.lock:
            if not self.owner:
                return 0.0
            if self.lease is None or self.drive.motion is not None:
                return float("inf")
            return max(0.0, self.lease - (now - self._owner_seen))

    def _expire(self, now: float) -> None:
        """Release an owner that wrote nothing for the lease; never during a motion (the lease
        counts from its end)."""
        self._settle(now)
        if self.owner and self.lease is not None and self.drive.motion is None and now - self._owner_seen > self.lease:
            self.owner = 0
            self.stats.leases_expired += 1

    def status(self, now: float) -> M.ModbusStatus:
        """The status block at ``now`` (after a scan)."""
        with self.lock:
            self.scan(now)
            self._expire(now)
            limits = sum(1 << m for m, closed in enumerate(self.drive.switches()) if closed)
            pos = tuple(int(round(v * 1000.0)) for v in self.drive.position_mm)
            return M.ModbusStatus(self.state, self.state_seq, self.error, self.error_motor, self.heartbeat(now), limits, pos,
                                  self.owner)

    def identity(self) -> M.ModbusIdentity:
        """The identity block: map version, motors, travel per revolution, steps, range, speed."""
        d = self.drive
        speed = 0 if d.speed is None else int(round(d.speed * 1000.0))
        return M.ModbusIdentity(M.MAP_VERSION, d.n, int(round(d.mm_per_rev * 1000.0)), d.steps_per_rev,
                                int(round(d.range_mm * 1000.0)), speed, self.heartbeat_ms,
                                0 if self.lease is None else int(round(self.lease * 1000.0)))

    def registers(self, address: int, count: int, now: float) -> list[int]:
        """The registers ``address .. address + count - 1`` as the PC reads them (every address
        must lie in a block)."""
        with self.lock:
            self.stats.reads += 1
            out = self.fill({}, now)
            try:
                return [out[a] for a in range(address, address + count)]
            except KeyError as exc:
                raise ValueError(f"register {exc.args[0]} is not in the register map") from None

    def fill(self, regs: dict, now: float) -> dict:
        """Put every block's registers at ``now`` into ``regs`` (address -> value) and return it."""
        with self.lock:
            m = self.map
            blocks = [(m.command.start, self.command_regs), (m.identity.start, m.encode_identity(self.identity())),
                      (m.status.start, m.encode_status(self.status(now)))]
            for start, values in blocks:
                for i, v in enumerate(values):
                    regs[start + i] = v
            return regs

    # ---------------------------------------------------------------------------- the scan
    def scan(self, now: float) -> None:
        """One PLC scan at ``now``: end a motion that is over, then execute a new command."""
        with self.lock:
            self._settle(now)
            targets, word, seq, _ = self.map.decode_command(self.command_regs)
            if seq == 0 or seq == self.last_seq:
                return
            if self.last_seq and seq_ahead(self.last_seq, seq) > SEQ_WINDOW:
                if self._ignored != seq:  # behind the last one: a delayed or replayed old command
                    self._ignored = seq
                    self.stats.old += 1
                return
            if self.drive.motion is not None and word != M.STOP:
                return  # handled when the running motion ends
            self.last_seq = self.state_seq = seq
            self.error, self.error_motor = M.E_NONE, 0
            name = M.COMMANDS.get(word, "UNKNOWN")
            if word == M.MOVE:
                if self.state == M.FAULT:
                    return self._refuse(M.E_FAULT, 0, keep_fault=True)
                target_mm = np.asarray(targets, dtype=float) / 1000.0
                m = self.drive.out_of_range(target_mm)
                if m is not None:
                    return self._refuse(M.E_RANGE, m + 1)
                self.drive.start(seq, "MOVE", self.drive.steps_of(target_mm), now)
                self.state = M.BUSY
            elif word == M.HOME:
                self.drive.start(seq, "HOME", np.zeros(self.drive.n, dtype=np.int64), now)
                self.state = M.BUSY
            elif word in (M.STOP, M.RESET):
                self.drive.stop(now)
                self.state = M.IDLE
            elif word == M.RELEASE:
                self.owner = 0  # the owner gives the bench back; the runners stay where they are
            else:
                return self._refuse(M.E_COMMAND, 0, keep_fault=True)
            self.stats.executed[name] = self.stats.executed.get(name, 0) + 1
            self._settle(now)

    def _refuse(self, code: int, motor: int, *, keep_fault: bool = False) -> None:
        self.error, self.error_motor = code, motor
        if not (keep_fault and self.state == M.FAULT):
            self.state = M.IDLE
        name = M.ERRORS[code]
        self.stats.errors[name] = self.stats.errors.get(name, 0) + 1

    def _settle(self, now: float) -> None:
        ends = self.drive.next_event()
        motion = self.drive.finish(now)
        if motion is None:
            return
        self._owner_seen = max(self._owner_seen, ends if ends is not None else now)  # the lease counts from the motion's end
        if motion.tripped is None:
            self.state = M.DONE
        else:
            self.state, self.error, self.error_motor = M.FAULT, M.E_LIMIT, motion.tripped + 1
            self.stats.errors["LIMIT"] = self.stats.errors.get("LIMIT", 0) + 1
