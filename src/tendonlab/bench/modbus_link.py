"""The PC side of the bench over Modbus (``docs/bench-modbus.md``): :class:`ModbusLink`.

It writes a command block (absolute targets in µm, the command word, a sequence number) in one
request and reads the status block until the PLC reports the outcome of *that* number. Every
write is idempotent: the PLC executes a number once, so a write whose response was lost is
simply written again, never executed twice. Requests that time out, exception responses
(busy, device failure) and responses that do not answer the request are retried, a lost
connection is reopened; the status must show the command's own number (a stale status block is
waited out), the heartbeat must advance (a frozen one is a stopped PLC program) and the readback
must equal the target to half a motor step. The link owns the bench (its id in the owner
register) from its first command until it gives it back (RELEASE) or stays silent for the
PLC's lease; another program's commands are refused meanwhile. Whatever cannot be recovered is a
:class:`~tendonlab.bench.link.BenchError` naming the command, the register and what the PLC
said. Resends and reconnects are logged to this module's logger.

URLs: ``modbus-tcp://HOST[:PORT]`` (port 502 by default) and ``modbus-rtu://DEVICE``
(``modbus-rtu:///dev/ttyUSB0``, ``baudrate`` 19200 by default, 8N1).
"""

from __future__ import annotations

import logging
import secrets
import time

import numpy as np

from tendonlab.bench import modbus_map as M
from tendonlab.bench.link import BenchError, BenchTimeout, PLCError, PLCIdentity
from tendonlab.bench.modbus_client import ModbusClient, ModbusStats, OwnedWrite, is_modbus_url
from tendonlab.bench.modbus_map import SEQ_WINDOW, next_seq, seq_ahead

__all__ = ["ModbusLink", "ModbusStats", "is_modbus_url"]

log = logging.getLogger(__name__)


class ModbusLink(ModbusClient):
    """One Modbus link to a bench PLC that implements the register map ``register_map`` (a path,
    a :class:`~tendonlab.bench.modbus_map.RegisterMap`, or None: the reference map).

    Timeouts (s): ``ack_timeout`` for each response and for the PLC to take a command (its
    status to name the command's number); ``1.5 * expected_duration + done_margin`` for the
    motion; each retry stretches both by ``backoff``. ``retries``: resends of one request or
    command block; ``busy_timeout``: how long an earlier command may keep the PLC busy;
    ``heartbeat_timeout``: the longest the heartbeat may stand still; ``poll_s``: the pause
    between status reads while a motion runs; ``owner``: this program's id in the owner register
    (default drawn at random); ``owner_wait``: how long another program's ownership is waited
    out before a command is refused (default the PLC's lease + 1 s: a crashed program's id
    stays until its lease ends).

    Examples
    --------
    Against the virtual bench's Modbus PLC (a pymodbus server on a free TCP port); ``execute``
    takes absolute targets ``(motors,)`` mm and returns the positions read back, mm:

    >>> from tendonlab.bench import modbus_map as M
    >>> from tendonlab.virtual.modbus_bench import ModbusBench
    >>> with ModbusBench("cc", speed=None, natnet=False) as bench:
    ...     link = ModbusLink(bench.url); link.open()
    ...     print(link.identify().protocol, (link.attach().tolist(), link.execute(M.MOVE, [2.0, 0.0, 0.5]).tolist()))
    ...     link.close()
    modbus map 2 ([0.0, 0.0, 0.0], [2.0, 0.0, 0.5])
    """

    def __init__(self, url: str, *, owner: int | None = None, owner_wait: float | None = None, **options) -> None:
        super().__init__(url, **options)  # the connection and its timeouts (ModbusClient)
        self.identity: M.ModbusIdentity | None = None
        self.tolerance_um = 1.0
        self.seq = 0
        #: This program's id in the owner register (1..65535; default drawn at random).
        self.owner = secrets.randbelow(65535) + 1 if owner is None else int(owner)
        if not 1 <= self.owner <= 65535:
            raise ValueError(f"owner {owner}: must be an integer 1..65535 (0 means no owner)")
        if owner_wait is not None and not owner_wait >= 0:
            raise ValueError(f"owner_wait must be >= 0 s (or None: the PLC's lease + 1 s), got {owner_wait}")
        self.owner_wait = owner_wait
        self._readback_um: np.ndarray | None = None  # the positions this program's last command left
        self._known_seq = 0  # the PLC's last command as this program knows it (its own, or the one at attach)

    # ------------------------------------------------------------------------ queries
    def identify(self) -> PLCIdentity:
        """Read the identity block and check it against the map; returns a :class:`PLCIdentity`."""
        ident = self.map.decode_identity(self._read(self.map.identity, "IDENTITY"))
        if ident.version != M.MAP_VERSION:
            raise BenchError(
                f"bench PLC at {self.url}: implements register map version {ident.version} (register "
                f"{self.map.address_of('identity', 'version')}), this driver {M.MAP_VERSION} (docs/bench-modbus.md); refusing to drive it"
            )
        if ident.motors != self.map.motors:
            raise BenchError(f"bench PLC at {self.url}: reports {ident.motors} motors, the register map {self.map.source} has {self.map.motors}")
        if ident.steps_per_rev < 1 or ident.um_per_rev < 1:
            raise BenchError(f"bench PLC at {self.url}: identity {ident} has no valid steps or travel per revolution")
        if ident.heartbeat_ms / 1000.0 * 2 > self.heartbeat_timeout:
            raise BenchError(
                f"bench PLC at {self.url}: its heartbeat period {ident.heartbeat_ms} ms is too slow for heartbeat_timeout "
                f"{self.heartbeat_timeout:g} s (needs at least two beats within it)"
            )
        self.identity = ident
        self.tolerance_um = ident.um_per_rev / ident.steps_per_rev / 2 + 1.0  # half a step, plus the µm rounding
        return PLCIdentity(
            name=f"modbus PLC (unit {self.map.unit})", protocol=f"modbus map {ident.version}", motors=ident.motors,
            mm_per_rev=ident.um_per_rev / 1000.0, steps_per_rev=ident.steps_per_rev, range_mm=ident.range_um / 1000.0,
            speed=ident.speed_um_s / 1000.0 if ident.speed_um_s else None,
        )

    def claim(self, what: str) -> None:
        """Before a command: refuse when another program owns the bench (naming its owner id),
        and, when this program's ownership lapsed (it wrote nothing for the lease), go on only if
        nobody commanded the bench meanwhile: :class:`PLCError` (code ``OWNER``) otherwise."""
        status = self.read_status(what)
        if status.owner not in (0, self.owner):
            # A crashed program's id stays until the PLC's lease ends: wait that long for it.
            lease = self.identity.lease_ms / 1000.0 if self.identity and self.identity.lease_ms else 0.0
            deadline = time.monotonic() + (lease + 1.0 if self.owner_wait is None else self.owner_wait)
            while status.owner not in (0, self.owner) and time.monotonic() < deadline:
                time.sleep(0.05)
                status = self.read_status(what)
        if 0 < seq_ahead(self.seq, status.state_seq) <= SEQ_WINDOW:
            self.seq = status.state_seq  # a STOP from elsewhere took a number: never reuse it (it would pass for a resend)
        if status.owner == self.owner:
            return
        if status.owner:
            raise self._owned_error(what, status)
        if status.state_seq != self._known_seq:
            raise PLCError(
                f"bench PLC at {self.url}: {what}: this program's ownership lapsed (it wrote nothing for the PLC's "
                f"lease) and another program commanded the bench meanwhile (the PLC's last command: {status.state_seq}, "
                f"this program's: {self._known_seq}); the robot's pose is unknown here: home it and start again",
                "OWNER", None, str(status))

    def _owned_error(self, what: str, status: M.ModbusStatus) -> PLCError:
        lease = f"{self.identity.lease_ms / 1000:g} s" if self.identity and self.identity.lease_ms else "its lease"
        return PLCError(
            f"bench PLC at {self.url}: {what}: another program owns this bench (owner id {status.owner}, register "
            f"{self.map.address_of('status', 'owner')}); stop it first: it gives the bench back when it closes, or "
            f"{lease} after its last write", "OWNER", None, str(status))

    def check_unchanged(self, what: str) -> None:
        """After a measurement: :class:`PLCError` unless the PLC's status still shows this
        program's last command done at its readback (nobody moved the robot between its DONE
        and the measurement), so a row is kept only for the pose this program commanded."""
        status = self.read_status(what)
        pos = np.asarray(status.position_um, dtype=float)
        moved = self._readback_um is not None and np.abs(pos - self._readback_um).max() > self.tolerance_um
        if status.state_seq != self._known_seq or moved:
            raise PLCError(
                f"bench PLC at {self.url}: {what}: the bench was commanded from elsewhere after this program's command "
                f"{self.seq} (status {status}); the measurement is not kept: home it and start again", "OWNER", None, str(status))

    def close_session(self) -> None:
        """Give the bench back (RELEASE) if this program owns it; never raises: a dead link or a
        lapsed lease gave it back anyway."""
        if self._client is None or self.identity is None:
            return
        try:
            if self.read_status("RELEASE").owner == self.owner:
                self.execute(M.RELEASE, describe="give the bench back")
        except BenchError as exc:
            log.info("%s: giving the bench back: %s", self.url, exc)

    def attach(self) -> np.ndarray:
        """Continue after the last command the PLC saw (a PC restart never reuses a number) and
        return the runner positions ``(motors,)`` mm."""
        status = self.read_status("ATTACH")
        written = self.map.decode_command(self._read(self.map.command, "ATTACH"))[2]
        self._readback_um = np.asarray(status.position_um, dtype=float)
        last = self._known_seq = status.state_seq
        if written and seq_ahead(last, written) <= SEQ_WINDOW:
            last = written  # a command written but not yet taken: the next number must differ from it too
        self.seq = last
        return np.asarray(status.position_um, dtype=float) / 1000.0

    def status(self) -> dict:
        """The status block in words: ``state``, ``last_seq``, ``error``, ``position_mm``, ``switches``, ``heartbeat``."""
        s = self.read_status()
        return {
            "state": M.STATES.get(s.state, str(s.state)), "last_seq": s.state_seq, "error": M.ERRORS.get(s.error, str(s.error)),
            "error_motor": s.error_motor, "position_mm": [v / 1000.0 for v in s.position_um],
            "switches": "".join("1" if s.limits >> m & 1 else "0" for m in range(self.map.motors)), "heartbeat": s.heartbeat,
            "owner": s.owner,
        }

    # ------------------------------------------------------------------------ commands
    def execute(self, word: int, target_mm=None, *, duration: float = 0.0, describe: str = "") -> np.ndarray:
        """Run one command (:data:`~tendonlab.bench.modbus_map.MOVE` to ``target_mm`` ``(motors,)``
        mm, ``HOME``, ``STOP``, ``RESET``) to its end; returns the positions read back ``(motors,)`` mm."""
        name = M.COMMANDS[word]
        n = self.map.motors
        target = np.zeros(n) if target_mm is None else np.asarray(target_mm, dtype=float)
        if target.shape != (n,) or not np.isfinite(target).all():
            raise ValueError(f"{name}: expected {n} finite targets in mm, got {target_mm!r}")
        if self.identity is not None and word == M.MOVE:
            limit = self.identity.range_um / 1000.0
            bad = np.flatnonzero(np.abs(target) > limit + 1e-9)
            if bad.size:
                m = int(bad[0])
                raise BenchError(f"bench PLC at {self.url}: {name}: motor {m + 1}: target {target[m]:+.4f} mm is outside the PLC's range +-{limit:g} mm; nothing was sent")
        target_um = np.rint(target * 1000.0).astype(np.int64)
        if word != M.STOP:  # a STOP is obeyed from any program: it claims nothing
            self.claim(f"{name} ({describe})" if describe else name)
        seq = self.seq = next_seq(self.seq)
        what = f"{name} seq {seq}" + (f" ({describe})" if describe else "")
        regs = self.map.encode_command(target_um.tolist() if word == M.MOVE else [0] * n, word, seq, self.owner)
        self.stats.commands += 1
        try:
            status = self._until_done(regs, seq, duration, what)
        except OwnedWrite:
            raise self._owned_error(what, self.read_status(what)) from None
        self._readback_um, self._known_seq = np.asarray(status.position_um, dtype=float), seq
        pos_um = np.asarray(status.position_um, dtype=float)
        self._raise_error(status, what, pos_um)
        if word in (M.MOVE, M.HOME):
            expected = target_um if word == M.MOVE else np.zeros(n)
            off = np.abs(pos_um - expected)
            if status.state != M.DONE or off.max() > self.tolerance_um:
                m = int(off.argmax())
                raise BenchError(
                    f"bench PLC at {self.url}: {what}: state {M.STATES.get(status.state, status.state)}, motor {m + 1} reads back "
                    f"{pos_um[m] / 1000:+.4f} mm, commanded {expected[m] / 1000:+.4f} mm; stopping so that no row is recorded for the wrong pose"
                )
        return pos_um / 1000.0

    def _until_done(self, regs: list[int], seq: int, duration: float, what: str) -> M.ModbusStatus:
        """Write the command block, and again while the PLC's status names an older number."""
        busy_since = None
        stop = self.map.decode_command(regs)[1] == M.STOP  # obeyed from any program
        for writes in range(self.retries + 1):
            stretch = self.backoff**writes
            if writes:
                self.stats.resends += 1
                log.info("%s: %s: writing the command block again (the PLC's status still names an older command)", self.url, what)
            self._write(regs, what)
            deadline = time.monotonic() + self.ack_timeout * stretch
            taken = False
            while True:
                status = self.read_status(what)
                now = time.monotonic()
                if status.owner not in (0, self.owner) and not stop:  # the stack took the write, the program ignored it
                    raise OwnedWrite(what)
                if status.state_seq == seq:
                    if status.state != M.BUSY:
                        return status
                    if not taken:
                        taken, deadline = True, now + 1.5 * duration + self.done_margin * stretch
                    elif now > deadline:
                        raise BenchTimeout(
                            f"bench PLC at {self.url}: {what}: still BUSY {now - deadline + 1.5 * duration + self.done_margin * stretch:.2f} s "
                            f"after it started (expected {duration:.2f} s); the PLC's state is unknown: check the bench, then home"
                        )
                elif 0 < seq_ahead(seq, status.state_seq) <= SEQ_WINDOW:  # a later STOP or another PC's command: ours cannot run
                    raise PLCError(f"bench PLC at {self.url}: {what}: the PLC executed a later command (seq {status.state_seq}, state "
                                   f"{M.STATES.get(status.state, status.state)}) before this one finished: it was stopped or replaced "
                                   f"from elsewhere (status {status}); read the positions, then home", "SUPERSEDED", None, str(status))
                else:
                    self.stats.stale_status += 1
                    if status.state == M.BUSY:  # an earlier command still runs: ours waits in the registers
                        busy_since = busy_since or now
                        if now - busy_since > self.busy_timeout:
                            raise PLCError(f"bench PLC at {self.url}: {what}: PLC busy with seq {status.state_seq} for more than {self.busy_timeout:g} s",
                                           "BUSY", None, str(status))
                        deadline = max(deadline, now + self.ack_timeout)
                    elif now > deadline:
                        break
                time.sleep(self.poll_s if status.state == M.BUSY else min(self.poll_s, 0.002))
        raise BenchTimeout(
            f"bench PLC at {self.url}: {what}: the PLC's status never named this command after {self.retries + 1} writes "
            f"(it names seq {status.state_seq}); the PLC's state is unknown: check the bench, then home"
        )

    def _raise_error(self, status: M.ModbusStatus, what: str, pos_um: np.ndarray) -> None:
        if (code := status.error) == M.E_NONE:
            return
        m = status.error_motor
        limit = self.identity.range_um / 1000.0 if self.identity else float("nan")
        texts = {
            M.E_RANGE: f"motor {m}: the target is outside the PLC's range +-{limit:g} mm; nothing moved",
            M.E_LIMIT: f"limit switch hit on motor {m} at {pos_um[m - 1] / 1000 if 0 < m <= pos_um.size else float('nan'):+.4f} mm; "
                       "the PLC is in FAULT and accepts only HOME or RESET",
            M.E_FAULT: "the PLC is in FAULT (a limit switch tripped earlier) and refused the MOVE; send the robot home (HOME) or clear the fault (RESET)",
            M.E_COMMAND: "the PLC does not know this command word (register map version mismatch?)",
        }
        raise PLCError(f"bench PLC at {self.url}: {what}: {texts.get(code, f'error code {code}')} (status {status})",
                       M.ERRORS.get(code, str(code)), m or None, str(status))
