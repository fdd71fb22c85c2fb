"""The PC side of the bench over Modbus (``docs/bench-modbus.md``): :class:`ModbusLink`.

It writes a command block (absolute targets in µm, the command word, a sequence number) in one
request and reads the status block until the PLC reports the outcome of *that* number. Every
write is idempotent: the PLC executes a number once, so a write whose response was lost is
simply written again, never executed twice. Requests that time out, exception responses
(busy, device failure) and responses that do not answer the request are retried, a lost
connection is reopened; the status must show the command's own number (a stale status block is
waited out), the heartbeat must advance (a frozen one is a stopped PLC program) and the readback
must equal the target to half a motor step. Whatever cannot be recovered is a
:class:`~tendonlab.bench.link.BenchError` naming the command, the register and what the PLC
said. Resends and reconnects are logged to this module's logger.

URLs: ``modbus-tcp://HOST[:PORT]`` (port 502 by default) and ``modbus-rtu://DEVICE``
(``modbus-rtu:///dev/ttyUSB0``, ``baudrate`` 19200 by default, 8N1).
"""

from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass

import numpy as np

from tendonlab.bench import modbus_map as M
from tendonlab.bench.link import BenchError, BenchTimeout, PLCError, PLCIdentity
from tendonlab.bench.modbus_map import SEQ_WINDOW, next_seq, seq_ahead

__all__ = ["ModbusLink", "ModbusStats", "is_modbus_url"]

log = logging.getLogger(__name__)

#: Exception codes a retry can clear: 04 device failure, 05 acknowledge, 06 busy, 0A/0B gateway.
_RETRYABLE = {4: "device failure", 5: "acknowledge", 6: "device busy", 10: "gateway path unavailable", 11: "gateway: no response"}
_FATAL = {1: "illegal function", 2: "illegal data address", 3: "illegal data value", 8: "memory parity error"}


def is_modbus_url(url: str) -> bool:
    """Whether ``url`` names a Modbus PLC (``modbus-tcp://`` or ``modbus-rtu://``).

    Examples
    --------
    >>> is_modbus_url("modbus-tcp://192.168.1.20:502"), is_modbus_url("/dev/ttyUSB0")
    (True, False)
    """
    return url.startswith(("modbus-tcp://", "modbus-rtu://"))


@dataclass
class ModbusStats:
    """Counts of the link: ``commands``, ``requests``, ``resends`` (a request or command block sent again),
    ``timeouts``, ``exceptions`` (retryable), ``bad_responses``, ``reconnects``, ``stale_status`` (reads
    naming an older command) and the longest the heartbeat stood still (``heartbeat_max_stale_s``).

    Examples
    --------
    >>> stats = ModbusStats(commands=1, requests=5)
    >>> stats.as_dict()["requests"], stats.as_dict()["resends"]
    (5, 0)
    """

    commands: int = 0
    requests: int = 0
    resends: int = 0
    timeouts: int = 0
    exceptions: int = 0
    bad_responses: int = 0
    reconnects: int = 0
    stale_status: int = 0
    heartbeat_max_stale_s: float = 0.0

    def as_dict(self) -> dict:
        """The counters as a plain dict, JSON-ready."""
        return dict(self.__dict__)


class ModbusLink:
    """One Modbus link to a bench PLC that implements the register map ``register_map`` (a path,
    a :class:`~tendonlab.bench.modbus_map.RegisterMap`, or None: the reference map).

    Timeouts (s): ``ack_timeout`` for each response and for the PLC to take a command (its
    status to name the command's number); ``1.5 * expected_duration + done_margin`` for the
    motion; each retry stretches both by ``backoff``. ``retries``: resends of one request or
    command block; ``busy_timeout``: how long an earlier command may keep the PLC busy;
    ``heartbeat_timeout``: the longest the heartbeat may stand still; ``poll_s``: the pause
    between status reads while a motion runs.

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
    modbus map 1 ([0.0, 0.0, 0.0], [2.0, 0.0, 0.5])
    """

    def __init__(
        self,
        url: str,
        *,
        register_map=None,
        baudrate: int = 19200,
        ack_timeout: float = 0.5,
        done_margin: float = 2.0,
        retries: int = 5,
        busy_timeout: float = 30.0,
        reconnect_timeout: float = 5.0,
        backoff: float = 1.5,
        heartbeat_timeout: float = 1.0,
        poll_s: float = 0.01,
    ) -> None:
        for name, value in (("ack_timeout", ack_timeout), ("done_margin", done_margin), ("busy_timeout", busy_timeout),
                            ("heartbeat_timeout", heartbeat_timeout), ("reconnect_timeout", reconnect_timeout)):
            if not value > 0:
                raise ValueError(f"{name} must be > 0 s, got {value}")
        if int(retries) != retries or retries < 0:
            raise ValueError(f"retries must be an integer >= 0, got {retries}")
        if not backoff >= 1.0:
            raise ValueError(f"backoff must be >= 1 (the factor by which each retry waits longer), got {backoff}")
        if not is_modbus_url(url):
            raise ValueError(f"{url!r} is not a Modbus URL (modbus-tcp://HOST:PORT or modbus-rtu:///dev/ttyUSB0)")
        self.url = url
        self.scheme, _, self.address = url.partition("://")
        if not self.address or "?" in self.address:
            extra = self.address.partition("?")[2]
            raise ValueError(f"{url!r}: " + (f"unknown option(s) {extra!r} for a Modbus PLC" if extra else "no host or device"))
        self.map = register_map if isinstance(register_map, M.RegisterMap) else M.RegisterMap.load(register_map)
        self.baudrate, self.ack_timeout, self.done_margin, self.retries = int(baudrate), float(ack_timeout), float(done_margin), int(retries)
        self.busy_timeout, self.reconnect_timeout, self.backoff = float(busy_timeout), float(reconnect_timeout), float(backoff)
        self.heartbeat_timeout, self.poll_s = float(heartbeat_timeout), float(poll_s)
        self._client = None
        self._heartbeat: tuple[int, float] | None = None  # (value, when first seen)
        self.identity: M.ModbusIdentity | None = None
        self.tolerance_um = 1.0
        self.seq = 0
        self.stats = ModbusStats()

    # ------------------------------------------------------------------------ connection
    def _new_client(self):
        M.require_pymodbus()
        from pymodbus import FramerType  # lazy: pymodbus
        from pymodbus.client import ModbusSerialClient, ModbusTcpClient  # lazy: pymodbus

        if logging.getLogger("pymodbus").level == logging.NOTSET:
            logging.getLogger("pymodbus").setLevel(logging.CRITICAL)  # this link logs its own retries
        if self.scheme == "modbus-tcp":
            host, _, port = self.address.rpartition(":") if ":" in self.address else (self.address, "", "502")
            if not port.isdigit() or not 0 < int(port) < 65536:
                raise BenchError(f"bench PLC at {self.url}: port {port!r} is not a TCP port 1..65535")
            client = ModbusTcpClient(host, port=int(port), timeout=self.ack_timeout, retries=0)
        else:
            client = ModbusSerialClient(self.address, framer=FramerType.RTU, baudrate=self.baudrate, timeout=self.ack_timeout, retries=0)
        client.set_max_no_responses(1 << 30)  # this link decides when a connection is dead
        return client

    def open(self) -> None:
        """Connect (TCP) or open the serial port (RTU); :class:`BenchError` if it cannot."""
        client = self._new_client()
        if not client.connect():
            raise BenchError(f"bench PLC at {self.url}: cannot connect (is the PLC on, the address right, the port free?)")
        self._client = client

    def close(self) -> None:
        """Close the connection (never raises: closing a dead link must not mask the real error)."""
        client, self._client = self._client, None
        if client is not None:
            with contextlib.suppress(Exception):
                client.close()

    @property
    def is_open(self) -> bool:
        """Whether the link is open."""
        return self._client is not None

    def _reconnect(self, what: str, why) -> None:
        self.stats.reconnects += 1
        log.warning("%s: %s: link lost (%s); reconnecting", self.url, what, why)
        self.close()
        deadline = time.monotonic() + self.reconnect_timeout
        while True:
            client = self._new_client()
            if client.connect():
                self._client = client
                return
            if time.monotonic() > deadline:
                raise BenchError(f"bench PLC at {self.url}: {what}: link lost ({why}) and not back within {self.reconnect_timeout:g} s")
            time.sleep(0.1)

    # ------------------------------------------------------------------------ requests
    def _request(self, what: str, op, check) -> object:
        """Run ``op(client)`` until it returns a response that ``check`` accepts (retries, reconnects)."""
        from pymodbus.exceptions import ConnectionException, ModbusIOException  # lazy: pymodbus

        if self._client is None:
            raise BenchError(f"bench PLC at {self.url}: not connected (use the robot as a context manager)")
        problem = "no response"
        for tries in range(self.retries + 1):
            if tries:
                self.stats.resends += 1
                log.info("%s: %s: resending (%s)", self.url, what, problem)
            self.stats.requests += 1
            try:
                if self._client is None:
                    self._reconnect(what, problem)
                self._client.comm_params.timeout_connect = self.ack_timeout * self.backoff**tries
                pdu = op(self._client)
            except ConnectionException as exc:
                problem = f"connection lost: {exc}"
                self._reconnect(what, exc)
                continue
            except ModbusIOException as exc:
                self.stats.timeouts += 1
                problem = f"no response within {self.ack_timeout * self.backoff**tries:.2f} s ({exc})"
                continue
            except OSError as exc:
                problem = f"link error: {exc}"
                self._reconnect(what, exc)
                continue
            if pdu.isError():
                code = int(getattr(pdu, "exception_code", 0))
                if code in _RETRYABLE:
                    self.stats.exceptions += 1
                    problem = f"exception response {code:02X} ({_RETRYABLE[code]})"
                    time.sleep(min(0.01 * (tries + 1), 0.1))
                    continue
                raise BenchError(
                    f"bench PLC at {self.url}: {what}: exception response {code:02X} ({_FATAL.get(code, 'unknown')}): "
                    f"the PLC program does not implement the register map {self.map.source} as tendonlab reads it"
                )
            if not check(pdu):
                self.stats.bad_responses += 1
                problem = f"a response that does not answer this request ({type(pdu).__name__})"
                continue
            return pdu
        raise BenchTimeout(
            f"bench PLC at {self.url}: {what}: no valid response after {self.retries + 1} tries (last problem: {problem}); "
            "the PLC's state is unknown: check the bench, then home"
        )

    def _read(self, block: M.Block, what: str) -> list[int]:
        def op(client):
            return client.read_holding_registers(block.start, count=block.count, device_id=self.map.unit)

        def check(pdu):  # a late response to another request (RTU) does not pass
            return pdu.function_code == 3 and len(getattr(pdu, "registers", ())) == block.count
        return list(self._request(f"{what}: read [{block.name}] {block.start}..{block.start + block.count - 1}", op, check).registers)

    def _write(self, regs: list[int], what: str) -> None:
        block = self.map.command

        def op(client):
            return client.write_registers(block.start, regs, device_id=self.map.unit)

        def check(pdu):
            return pdu.function_code == 16 and getattr(pdu, "address", None) == block.start

        self._request(f"{what}: write [command] {block.start}..{block.start + block.count - 1}", op, check)

    def read_status(self, what: str = "STATUS") -> M.ModbusStatus:
        """Read the status block; :class:`BenchError` if the heartbeat stood still too long."""
        status = self.map.decode_status(self._read(self.map.status, what))
        now = time.monotonic()
        if self._heartbeat is None or self._heartbeat[0] != status.heartbeat:
            self._heartbeat = (status.heartbeat, now)
        else:
            still = now - self._heartbeat[1]
            self.stats.heartbeat_max_stale_s = max(self.stats.heartbeat_max_stale_s, still)
            if still > self.heartbeat_timeout:
                raise BenchError(
                    f"bench PLC at {self.url}: {what}: the heartbeat (register {self.map.address_of('status', 'heartbeat')}) "
                    f"has not changed for {still:.2f} s (limit {self.heartbeat_timeout:g} s, heartbeat_timeout): the PLC "
                    "program is not running (stopped, in STOP mode or crashed); check the PLC, then home"
                )
        return status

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

    def attach(self) -> np.ndarray:
        """Continue after the last command the PLC saw (a PC restart never reuses a number) and
        return the runner positions ``(motors,)`` mm."""
        status = self.read_status("ATTACH")
        written = self.map.decode_command(self._read(self.map.command, "ATTACH"))[2]
        last = status.state_seq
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
        seq = self.seq = next_seq(self.seq)
        regs = self.map.encode_command(target_um.tolist() if word == M.MOVE else [0] * n, word, seq)
        what = f"{name} seq {seq}" + (f" ({describe})" if describe else "")
        self.stats.commands += 1
        status = self._until_done(regs, seq, duration, what)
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
