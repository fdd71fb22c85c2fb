"""The Modbus register map of the bench (``docs/bench-modbus.md``): a TOML file, checked on load.

A map names the holding-register address of every field of three blocks: ``command`` (written
by the PC in one request), ``status`` and ``identity`` (read by the PC). Each block must fill a
contiguous range, so that one request reads or writes it whole; a PLC programmer moves the
blocks (or a field within one) to where the PLC's memory has room and hands tendonlab the file.
The reference map ships with tendonlab (:func:`reference_map_path`). Values in micrometres are
int32 in two registers, in the map's ``word_order``.

This module is pure: it encodes and decodes register lists, shared by the driver
(:class:`tendonlab.bench.modbus_link.ModbusLink`) and the virtual PLC.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from tendonlab.extras import require
from tendonlab.reading import read_capped

__all__ = [
    "COMMANDS", "ERRORS", "STATES", "MapError", "ModbusIdentity", "ModbusStatus", "RegisterMap", "reference_map_path",
]

#: The map version this driver implements (the PLC reports its own in ``identity.version``).
MAP_VERSION = 2
#: Command words.
MOVE, HOME, STOP, RESET, RELEASE = 1, 2, 3, 4, 5
COMMANDS = {MOVE: "MOVE", HOME: "HOME", STOP: "STOP", RESET: "RESET", RELEASE: "RELEASE"}
#: The exception code of a command write refused because another program owns the bench.
E_OWNED = 3  # ILLEGAL DATA VALUE: the owner register's value
#: States.
IDLE, BUSY, DONE, FAULT = 0, 1, 2, 3
STATES = {IDLE: "IDLE", BUSY: "BUSY", DONE: "DONE", FAULT: "FAULT"}
#: Error codes.
E_NONE, E_RANGE, E_LIMIT, E_FAULT, E_COMMAND = 0, 1, 2, 3, 4
ERRORS = {E_NONE: "NONE", E_RANGE: "RANGE", E_LIMIT: "LIMIT", E_FAULT: "FAULT", E_COMMAND: "COMMAND"}

#: Command numbers live in one 16-bit register: they run 1..SEQ_MAX and wrap to 1. A number is
#: ahead of another when it lies 1..SEQ_WINDOW after it around the circle.
SEQ_MAX = 65535
SEQ_WINDOW = SEQ_MAX // 2


def next_seq(seq: int) -> int:
    """The command number after ``seq`` in the 16-bit register (1 after :data:`SEQ_MAX`; 0: none yet).

    Examples
    --------
    >>> next_seq(5), next_seq(SEQ_MAX)
    (6, 1)
    """
    return 1 if seq >= SEQ_MAX else seq + 1


def seq_ahead(last: int, seq: int) -> int:
    """How many numbers ``seq`` lies ahead of ``last`` around the 1..SEQ_MAX circle (0: equal).

    Examples
    --------
    >>> seq_ahead(65535, 1), seq_ahead(5, 3) > SEQ_WINDOW   # wrapped ahead; behind: an old command
    (1, True)
    """
    return (seq - last) % SEQ_MAX


#: Fields of each block; a width of -2 means one int32 (two registers) per motor.
_BLOCKS = {
    "command": {"target_um": -2, "command": 1, "seq": 1, "owner": 1},
    "status": {"state": 1, "state_seq": 1, "error": 1, "error_motor": 1, "heartbeat": 1, "limits": 1, "position_um": -2, "owner": 1},
    "identity": {"version": 1, "motors": 1, "um_per_rev": 2, "steps_per_rev": 1, "range_um": 2, "speed_um_s": 2, "heartbeat_ms": 1,
                 "lease_ms": 1},
}
_WORD_ORDERS = ("high-first", "low-first")
#: The most registers one Write Multiple Registers (FC16) request may carry.
MAX_WRITE = 123


class MapError(ValueError):
    """A register map that cannot be used: names the file, the field and the reason.

    Examples
    --------
    >>> _ = Path("old.toml").write_text("version = 1\\n")
    >>> RegisterMap.load("old.toml")
    Traceback (most recent call last):
    ...
    tendonlab.bench.modbus_map.MapError: register map old.toml: version = 1: this tendonlab reads map version 2
    """


def require_pymodbus() -> None:
    """Raise a :class:`~tendonlab.extras.MissingExtraError` that says how to install pymodbus (the
    optional extra ``modbus``) if it is missing.

    Examples
    --------
    With pymodbus installed it returns quietly (without: ``MissingExtraError: the bench over
    Modbus needs the optional extra [modbus] (pymodbus is not installed): pip install "tendonlab[modbus]"``):

    >>> require_pymodbus()
    """
    require("pymodbus", "the bench over Modbus")


def reference_map_path() -> Path:
    """The reference map shipped with tendonlab (``tendonlab/bench/modbus_map.toml``).

    Examples
    --------
    >>> path = reference_map_path()
    >>> path.name, path.is_file()
    ('modbus_map.toml', True)
    """
    return Path(str(resources.files("tendonlab.bench") / "modbus_map.toml"))


@dataclass(frozen=True)
class ModbusStatus:
    """The status block: ``state`` (0..3, :data:`STATES`), ``state_seq`` (the command it refers
    to), ``error`` (:data:`ERRORS`), ``error_motor`` (1-based, 0: none), ``heartbeat``, ``limits``
    (bit m-1: motor m's switch closed), ``position_um`` (one int per motor, µm from home) and
    ``owner`` (the id of the program that owns the bench, 0: none).

    Examples
    --------
    A finished command 7 with the runners at 2 mm, 0 mm and 0.5 mm, owned by program 513, as
    registers and back:

    >>> status = ModbusStatus(DONE, 7, E_NONE, 0, 42, 0b000, (2000, 0, 500), 513)
    >>> regs = RegisterMap.load().encode_status(status)
    >>> regs
    [2, 7, 0, 0, 42, 0, 0, 2000, 0, 0, 0, 500, 513]
    >>> RegisterMap.load().decode_status(regs) == status
    True
    """

    state: int
    state_seq: int
    error: int
    error_motor: int
    heartbeat: int
    limits: int
    position_um: tuple
    owner: int = 0


@dataclass(frozen=True)
class ModbusIdentity:
    """The identity block: map ``version``, ``motors``, ``um_per_rev``, ``steps_per_rev``,
    ``range_um`` (travel either side of home), ``speed_um_s`` (0: instant), ``heartbeat_ms`` and
    ``lease_ms`` (how long an owner that writes nothing is kept; 0: for ever).

    Examples
    --------
    The thesis's bench: 3 motors, 8 mm per revolution, 10 mm of travel, instant runners, a 5 s lease:

    >>> identity = ModbusIdentity(2, 3, 8000, 3200, 10000, 0, 10, 5000)
    >>> RegisterMap.load().encode_identity(identity)
    [2, 3, 0, 8000, 3200, 0, 10000, 0, 0, 10, 5000]
    """

    version: int
    motors: int
    um_per_rev: int
    steps_per_rev: int
    range_um: int
    speed_um_s: int
    heartbeat_ms: int
    lease_ms: int = 0


@dataclass(frozen=True)
class Block:
    """One block of the map: ``name``, its first ``start`` address, ``count`` registers, and
    ``fields``: name -> (address, registers).

    Examples
    --------
    >>> RegisterMap.load().command
    Block(name='command', start=0, count=9, fields={'target_um': (0, 6), 'command': (6, 1), 'seq': (7, 1), 'owner': (8, 1)})
    """

    name: str
    start: int
    count: int
    fields: dict


class RegisterMap:
    """A checked register map (``path``: a TOML file; None: the reference map).

    Examples
    --------
    The reference map; a MOVE to 2 mm on motor 1 (targets in µm), command number 7, from the
    program whose owner id is 513:

    >>> m = RegisterMap.load()
    >>> regs = m.encode_command([2000, 0, 0], MOVE, seq=7, owner=513)   # 9 registers from m.command.start
    >>> regs
    [0, 2000, 0, 0, 0, 0, 1, 7, 513]
    >>> m.decode_command(regs)
    ((2000, 0, 0), 1, 7, 513)
    """

    def __init__(self, data: dict, source: str) -> None:
        self.source = source
        known = {"version", "motors", "unit", "word_order", *_BLOCKS}
        unknown = sorted(set(data) - known)
        if unknown:
            raise self._error(f"unknown key(s) {unknown}; a map has {sorted(known)}")
        self.version = self._int(data, "version", 1, 65535)
        if self.version != MAP_VERSION:
            raise self._error(f"version = {self.version}: this tendonlab reads map version {MAP_VERSION}")
        self.motors = self._int(data, "motors", 3, 12)
        self.unit = self._int(data, "unit", 0, 247)
        order = data.get("word_order", "high-first")
        if order not in _WORD_ORDERS:
            raise self._error(f"word_order = {order!r}: must be one of {', '.join(_WORD_ORDERS)}")
        self.word_order = order
        self.command, self.status, self.identity = (self._block(data, name) for name in _BLOCKS)
        if self.command.count > MAX_WRITE:
            raise self._error(f"[command] has {self.command.count} registers; one write carries at most {MAX_WRITE}")
        spans = sorted((b.start, b.start + b.count, b.name) for b in (self.command, self.status, self.identity))
        for (_, end, first), (start, _, second) in zip(spans, spans[1:]):
            if start < end:
                raise self._error(f"blocks [{first}] and [{second}] overlap at address {start}")

    @classmethod
    def load(cls, path: str | Path | None = None) -> "RegisterMap":
        """Read and check the map at ``path`` (None: :func:`reference_map_path`); :class:`MapError`
        names the file and the bad field."""
        file = reference_map_path() if path is None else Path(path)
        try:
            data = tomllib.loads(read_capped(file, what="register map", error=MapError).decode("utf-8"))
        except OSError as exc:
            raise MapError(f"register map {file}: cannot be read: {exc.strerror or exc}") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise MapError(f"register map {file}: not valid TOML ({exc})") from None
        return cls(data, str(file))

    # ------------------------------------------------------------------------ checks
    def _error(self, message: str) -> MapError:
        return MapError(f"register map {self.source}: {message}")

    def _int(self, table: dict, key: str, low: int, high: int, where: str = "") -> int:
        value = table.get(key)
        name = f"{where}.{key}" if where else key
        if value is None:
            raise self._error(f"field {name!r} is missing")
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise self._error(f"field {name!r} = {value!r}: must be an integer {low}..{high}")
        return value

    def _block(self, data: dict, name: str) -> Block:
        table = data.get(name)
        if not isinstance(table, dict):
            raise self._error(f"table [{name}] is missing")
        spec = _BLOCKS[name]
        unknown = sorted(set(table) - set(spec))
        if unknown:
            raise self._error(f"[{name}] has unknown field(s) {unknown}; it has {list(spec)}")
        fields = {}
        for key, width in spec.items():
            fields[key] = (self._int(table, key, 0, 65535, name), 2 * self.motors if width < 0 else width)
        cells = sorted((addr, addr + width, key) for key, (addr, width) in fields.items())
        for (_, end, first), (start, _, second) in zip(cells, cells[1:]):
            if start < end:
                raise self._error(f"[{name}] fields {first!r} and {second!r} overlap at address {start}")
            if start > end:
                raise self._error(
                    f"[{name}] has a gap at addresses {end}..{start - 1} between {first!r} and {second!r}: "
                    "a block is read or written in one request, so its fields must be contiguous"
                )
        start, stop = cells[0][0], cells[-1][1]
        if stop > 65536:
            raise self._error(f"[{name}] ends beyond address 65535")
        return Block(name, start, stop - start, fields)

    # ------------------------------------------------------------------------ int32
    def _pack(self, value: int) -> list[int]:
        if not -(2**31) <= value < 2**31:
            raise ValueError(f"{value} does not fit an int32")
        raw = value & 0xFFFFFFFF
        hi, lo = raw >> 16, raw & 0xFFFF
        return [hi, lo] if self.word_order == "high-first" else [lo, hi]

    def _unpack(self, pair) -> int:
        hi, lo = (pair[0], pair[1]) if self.word_order == "high-first" else (pair[1], pair[0])
        raw = (hi << 16) | lo
        return raw - 2**32 if raw >= 2**31 else raw

    def _put(self, block: Block, regs: list[int], key: str, values) -> None:
        addr, width = block.fields[key]
        at = addr - block.start
        if width == 1:
            regs[at] = int(values) & 0xFFFF
            return
        flat = []
        for v in values if isinstance(values, (list, tuple)) else [values]:
            flat.extend(self._pack(int(v)))
        regs[at : at + width] = flat

    def _get(self, block: Block, regs, key: str):
        addr, width = block.fields[key]
        at = addr - block.start
        if width == 1:
            return int(regs[at])
        values = tuple(self._unpack(regs[i : i + 2]) for i in range(at, at + width, 2))
        return values if _BLOCKS[block.name][key] < 0 else values[0]  # one per motor, or one int32

    # ------------------------------------------------------------------------ blocks
    def encode_command(self, target_um, command: int, seq: int, owner: int = 0) -> list[int]:
        """The command block's registers: ``target_um`` ``(motors,)`` int µm, the command word,
        ``seq`` and the writing program's ``owner`` id."""
        regs = [0] * self.command.count
        self._put(self.command, regs, "target_um", tuple(int(v) for v in target_um))
        self._put(self.command, regs, "command", command)
        self._put(self.command, regs, "seq", seq)
        self._put(self.command, regs, "owner", owner)
        return regs

    def decode_command(self, regs) -> tuple[tuple, int, int, int]:
        """``(target_um, command, seq, owner)`` of the command block's registers."""
        return tuple(self._get(self.command, regs, key) for key in ("target_um", "command", "seq", "owner"))

    def encode_status(self, status: ModbusStatus) -> list[int]:
        """The status block's registers of ``status``."""
        regs = [0] * self.status.count
        for key in _BLOCKS["status"]:
            self._put(self.status, regs, key, getattr(status, key))
        return regs

    def decode_status(self, regs) -> ModbusStatus:
        """The :class:`ModbusStatus` of the status block's registers."""
        return ModbusStatus(**{key: self._get(self.status, regs, key) for key in _BLOCKS["status"]})

    def encode_identity(self, identity: ModbusIdentity) -> list[int]:
        """The identity block's registers of ``identity``."""
        regs = [0] * self.identity.count
        for key in _BLOCKS["identity"]:
            self._put(self.identity, regs, key, getattr(identity, key))
        return regs

    def decode_identity(self, regs) -> ModbusIdentity:
        """The :class:`ModbusIdentity` of the identity block's registers."""
        return ModbusIdentity(**{key: self._get(self.identity, regs, key) for key in _BLOCKS["identity"]})

    def address_of(self, block: str, key: str) -> int:
        """The register address of field ``key`` of ``block`` (for messages: 'heartbeat register 104')."""
        return getattr(self, block).fields[key][0]
