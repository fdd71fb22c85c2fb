"""The Modbus client under :class:`~tendonlab.bench.modbus_link.ModbusLink`: the connection
(TCP or RTU, pymodbus), requests that are retried (timeouts, retryable exception responses,
responses that do not answer the request) and reconnected, and the status block's read with its
heartbeat check. It knows the register map's blocks, not what the commands mean.
"""

from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass

from tendonlab.bench import modbus_map as M
from tendonlab.bench.link import BenchError, BenchTimeout

__all__ = ["ModbusClient", "ModbusStats", "OwnedWrite", "is_modbus_url"]

log = logging.getLogger("tendonlab.bench.modbus_link")  # one logger for the Modbus link's retries

#: Exception codes a retry can clear: 04 device failure, 05 acknowledge, 06 busy, 0A/0B gateway.
_RETRYABLE = {4: "device failure", 5: "acknowledge", 6: "device busy", 10: "gateway path unavailable", 11: "gateway: no response"}
_FATAL = {1: "illegal function", 2: "illegal data address", 3: "illegal data value", 8: "memory parity error"}


class OwnedWrite(Exception):
    """The PLC refused a command write because another program owns the bench (exception 03);
    :class:`~tendonlab.bench.modbus_link.ModbusLink` turns it into a
    :class:`~tendonlab.bench.link.PLCError` naming the owner.

    Examples
    --------
    >>> issubclass(OwnedWrite, Exception) and not issubclass(OwnedWrite, BenchError)
    True
    """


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



class ModbusClient:
    """A retrying Modbus connection to the PLC at ``url`` serving the register map
    ``register_map`` (a path, a :class:`~tendonlab.bench.modbus_map.RegisterMap`, or None: the
    reference map); the options are :class:`~tendonlab.bench.modbus_link.ModbusLink`'s.

    Example::

        client = ModbusClient("modbus-tcp://127.0.0.1:5020"); client.open()
        status = client.read_status()                 # a ModbusStatus; the heartbeat checked
        client.close()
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
                if code == M.E_OWNED and "write [command]" in what:
                    raise OwnedWrite(what)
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
