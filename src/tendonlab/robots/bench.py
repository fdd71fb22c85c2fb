"""The real test bench: a PLC driven over a serial line (any pyserial URL) and a tracker.

``BenchRobot`` is a :class:`~tendonlab.robots.Robot`: :meth:`Robot.move` checks the rails, then
:meth:`BenchRobot._move` turns the absolute command into per-motor relative travel from the
positions the PLC last reported, sends ``MOVE`` and waits for ``ACK`` and ``DONE`` (protocol:
``docs/bench-protocol.md``). The link (:class:`PLCLink`) retries safely: a retry resends the
*same* line with the *same* sequence number, which the PLC never executes twice; a lost
connection is reopened, the PLC session resumed and the line resent. The robot holds the PLC's
one controlling session from ``connect`` to ``close``: a second program is refused. Whatever cannot be recovered ends in a
:class:`BenchError` naming the command, the motor and what the PLC said. Every ``DONE`` carries
the PLC's runner positions, which must equal the command (to half a motor step), so a row is
never recorded for a pose the robot is not in.

SPEC: ``bench:URL[?ack_timeout=S&done_margin=S&retries=N&...]`` (see
:data:`tendonlab.robots.spec.BENCH_OPTIONS`; other ``?key=value`` items stay in the URL for pyserial)
with options ``tracker`` (``natnet:HOST[:PORT]`` or a Tracker) and ``seed`` (unused)::

    tendonlab collect --robot bench:socket://127.0.0.1:5020 --tracker natnet:127.0.0.1 --out d.parquet

pyserial's ``spy://`` URLs record the traffic: ``bench:spy:///dev/ttyUSB0?file=trace.txt``.
Retries and reconnects are logged to the ``tendonlab.bench`` logger.
"""

from __future__ import annotations

import numpy as np

from tendonlab.bench import modbus_map as M
from tendonlab.bench import protocol as P
from tendonlab.bench.link import BenchError, PLCIdentity, PLCLink, Resynced
from tendonlab.bench.modbus_link import ModbusLink, is_modbus_url
from tendonlab.errors import SpecError
from tendonlab.rails import ROUNDOFF_MM, Rails
from tendonlab.robots.base import Robot
from tendonlab.tracking import make_tracker


class BenchRobot(Robot):
    """The thesis's bench: a PLC at ``url`` (pyserial URL) and a ``tracker`` (SPEC or Tracker).

    ``rails``: the PC-side limits (default 3 cables, 0..10 mm), checked before anything is sent.
    Link options (``ack_timeout``, ``done_margin``, ``retries``, ...) go to :class:`PLCLink`.

    Examples
    --------
    >>> from tendonlab.virtual.bench import VirtualBench
    >>> with VirtualBench("cc", speed=None, natnet=False) as bench, BenchRobot(bench.url, ack_timeout=0.2, done_margin=0.3) as robot:
    ...     _ = robot.move([0.0, 5.0, 0.0])
    ...     print(robot.position.tolist(), robot.frame)
    [0.0, 5.0, 0.0] tracker
    """

    frame = "tracker"

    def __init__(self, url: str, *, tracker=None, rails: Rails | None = None, name: str | None = None, **link_options) -> None:
        self.rails = rails or Rails()
        self.name = name or f"bench:{url}"
        super().__init__()
        self.url = url
        self.link = self._make_link(url, **link_options)
        self._tracker_spec = tracker
        self.tracker = None
        self.identity: PLCIdentity | None = None
        self._plc_pos = np.zeros(self.rails.n_cables)
        self._sync_needed = False  # after a failed command: re-read the positions before moving
        self._tolerance = 1e-3

    # ------------------------------------------------------------------------- lifecycle
    def _make_link(self, url: str, **options) -> PLCLink:
        """The link to the PLC (here the line protocol's; :class:`ModbusBenchRobot` makes a Modbus one)."""
        return PLCLink(url, **options)

    def connect(self) -> None:
        """Open the link, check the PLC (protocol, motors, travel range), read its positions and
        connect the tracker; on any failure the link is closed again. A no-op when open."""
        if self.link.is_open:
            return
        self.link.open()
        try:
            ident = self._attach()
            if ident.motors != self.rails.n_cables:
                raise BenchError(f"bench PLC at {self.url}: has {ident.motors} motors, this robot has {self.rails.n_cables} cables")
            if ident.range_mm + ROUNDOFF_MM < self.rails.max_displacement:
                raise BenchError(
                    f"bench PLC at {self.url}: travel range +-{ident.range_mm:g} mm is shorter than the rail "
                    f"{self.rails.max_displacement:g} mm"
                )
            self._position = np.maximum(self._plc_pos, 0.0)
            if self._tracker_spec is not None:
                self.tracker = make_tracker(self._tracker_spec)
                self.tracker.connect()
        except BaseException:
            self.link.close()
            raise

    def _attach(self) -> PLCIdentity:
        """Identify the PLC, check its protocol, take its session and read its positions into
        ``_plc_pos``; returns the identity (the motor and range checks follow in :meth:`connect`)."""
        ident = self.link.identify()
        major, _, minor = ident.protocol.partition(".")
        mine, _, my_minor = P.PROTOCOL_VERSION.partition(".")
        if major != mine:
            raise BenchError(
                f"bench PLC at {self.url}: speaks protocol {ident.protocol}, this driver {P.PROTOCOL_VERSION} "
                "(docs/bench-protocol.md); refusing to drive it"
            )
        if not minor.isdigit() or int(minor) < int(my_minor):
            raise BenchError(
                f"bench PLC at {self.url}: speaks protocol {ident.protocol}, this driver needs {P.PROTOCOL_VERSION} "
                "(sessions bound to their connection, with a lease; sequence numbers that never wrap): on an older "
                "PLC another program could move the robot; refusing to drive it"
            )
        self.identity = ident
        # Half a motor step, plus the 4-decimal rounding of the reply.
        self._tolerance = ident.mm_per_rev / ident.steps_per_rev / 2 + 1.5 * 10 ** -P.DECIMALS
        self.link.open_session()  # one program at a time: refused if another holds the PLC
        status = self.link.status()
        # Continue numbering after the PLC's last command: after a PC crash and restart, a
        # fresh number can never be mistaken for a retry of the command before the crash.
        self.link.seq = self.link.known_last = status["last_seq"]
        self._plc_pos = np.asarray(status["position_mm"], dtype=float)
        return ident

    def close(self) -> None:
        """Close the tracker, give the PLC's session back and close the link."""
        if self.tracker is not None:
            self.tracker.close()
            self.tracker = None
        self.link.close_session()
        self.link.close()

    # -------------------------------------------------------------------------- motion
    def _duration(self, travel: np.ndarray) -> float:
        speed = self.identity.speed if self.identity else None
        return 0.0 if not speed else float(np.abs(travel).max(initial=0.0) / speed)

    def _check_done(self, reply: P.Message, target: np.ndarray, what: str) -> np.ndarray:
        try:
            pos = np.array([float(v) for v in reply.fields], dtype=float)
        except ValueError:
            raise BenchError(f"bench PLC at {self.url}: {what}: DONE {reply} has non-numeric positions") from None
        if pos.shape != target.shape:
            raise BenchError(f"bench PLC at {self.url}: {what}: DONE {reply} reports {pos.size} motors, expected {target.size}")
        off = np.abs(pos - target)
        if off.max() > self._tolerance:
            m = int(off.argmax())
            self._plc_pos = pos
            raise BenchError(
                f"bench PLC at {self.url}: {what}: motor {m + 1} is at {pos[m]:+.4f} mm, commanded {target[m]:+.4f} mm "
                f"(PLC said {reply}); stopping so that no row is recorded for the wrong pose"
            )
        return pos

    def _command(self, verb: str, *fields, duration: float, describe: str) -> P.Message:
        """Send a motion command; after any failure the PLC's positions are read back (STATUS)
        before the next relative travel is computed, so a command whose outcome was unknown
        (a timeout, a limit switch) cannot shift every later pose."""
        if self._sync_needed:
            self._plc_pos = np.asarray(self.link.status()["position_mm"], dtype=float)
            self._sync_needed = False
            if verb == P.MOVE:
                raise Resynced()
        try:
            return self.link.command(verb, *fields, duration=duration, describe=describe)
        except BenchError:
            self._sync_needed = True
            raise

    def _home(self) -> None:
        travel = -self._plc_pos
        reply = self._command(P.HOME, duration=self._duration(travel), describe="all runners to home")  # absolute
        self._plc_pos = self._check_done(reply, np.zeros(self.rails.n_cables), "HOME")

    def _move(self, command: np.ndarray) -> None:
        for _ in range(2):
            travel = command - self._plc_pos
            fields = [P.format_mm(v) for v in travel]
            describe = "travel " + ",".join(fields) + " mm to " + ",".join(f"{v:g}" for v in command)
            try:
                reply = self._command(P.MOVE, *fields, duration=self._duration(travel), describe=describe)
                break
            except Resynced:
                continue  # positions re-read: compute the travel again
        try:
            self._plc_pos = self._check_done(reply, command, f"MOVE ({describe})")
        except BenchError:
            self._sync_needed = True
            raise

    # ------------------------------------------------------------------------- sensing
    def _need_tracker(self):
        if self.tracker is None:
            raise BenchError(f"{self.name}: no tracker to measure with; pass --tracker natnet:HOST (or tracker=...)")
        return self.tracker

    def measure(self, frames: int | None = None) -> np.ndarray:
        """The tracker's tip position ``(3,)`` mm (tracker frame): the mean of ``frames`` fresh
        camera frames (None: the tracker's default)."""
        return np.asarray(self._need_tracker().measure(frames), dtype=float)

    @property
    def noise_std(self) -> float | None:
        """The tracker's per-axis noise of one frame (mm), None when not known or not connected."""
        return None if self.tracker is None else self.tracker.noise_std

    @property
    def default_frames(self) -> int:
        """Frames a measurement averages when not told: the tracker's default (1 without one)."""
        return 1 if self.tracker is None else self.tracker.default_frames

    def frame_number(self) -> int | None:
        """The tracker's number of the newest frame of the last :meth:`measure` (None without one)."""
        return None if self.tracker is None else getattr(self.tracker, "frame_number", None)

    def measure_markers(self) -> np.ndarray:
        """The tracker's backbone markers ``(k, 3)`` mm, base to tip (NaN rows: occluded)."""
        return np.asarray(self._need_tracker().measure_markers(), dtype=float)

    def describe(self) -> dict:
        """The robot's metadata with the URL, the PLC's identity and the tracker's description."""
        out = {**super().describe(), "url": self.url}
        if self.identity is not None:
            out["plc"] = self.identity.__dict__.copy()
        if self.tracker is not None:
            out["tracker"] = self.tracker.describe()
        return out


class ModbusBenchRobot(BenchRobot):
    """The bench with a PLC that implements the Modbus register map (``docs/bench-modbus.md``):
    ``url`` ``modbus-tcp://HOST[:PORT]`` or ``modbus-rtu://DEVICE``; link options (``register_map``,
    ``heartbeat_timeout``, ``ack_timeout``, ``retries``, ...) go to :class:`ModbusLink`.

    Targets are absolute (µm), so a command whose outcome was unknown cannot shift later poses;
    every MOVE's readback must equal its target to half a motor step. The robot owns the bench
    from its first command to :meth:`close` (the owner register); a measurement counts only if
    the PLC still shows this program's last command afterwards.

    Example::

        with ModbusBenchRobot("modbus-tcp://127.0.0.1:5020", tracker="natnet:127.0.0.1") as robot:
            robot.home(); robot.move([2.0, 0.0, 0.0]); tip = robot.measure()
    """

    def _make_link(self, url: str, **options) -> ModbusLink:
        return ModbusLink(url, **options)

    def _attach(self) -> PLCIdentity:
        self.identity = self.link.identify()
        self._plc_pos = self.link.attach()
        return self.identity

    def measure(self, frames: int | None = None) -> np.ndarray:
        """The tracker's tip ``(3,)`` mm, kept only if nobody commanded the bench between this
        program's last DONE and the measurement (:meth:`ModbusLink.check_unchanged`)."""
        tip = super().measure(frames)
        if self.link.is_open:
            self.link.check_unchanged("measure")
        return tip

    def _run(self, word: int, command: np.ndarray | None, describe: str) -> None:
        # After a failed command the positions are unknown: wait as if for the longest travel.
        start = self._plc_pos if self._plc_pos is not None else np.full(self.rails.n_cables, self.rails.max_displacement)
        end = np.zeros(self.rails.n_cables) if command is None else command
        try:
            self._plc_pos = self.link.execute(word, command, duration=self._duration(end - start), describe=describe)
        except BenchError:
            self._plc_pos = None
            raise

    def _home(self) -> None:
        self._run(M.HOME, None, "all runners to home")

    def _move(self, command: np.ndarray) -> None:
        self._run(M.MOVE, command, "to " + ",".join(f"{v:g}" for v in command) + " mm")


#: SPEC options that only a Modbus link takes.
MODBUS_ONLY = ("register_map", "heartbeat_timeout", "owner_wait")


def bench_robot(argument: str, options: dict) -> BenchRobot:
    """Factory of the ``bench`` robot kind (:data:`tendonlab.robots.spec.ROBOTS`): ``argument`` the
    pyserial URL (its own ``?...`` options kept) or a Modbus URL (``modbus-tcp://HOST:PORT``,
    ``modbus-rtu://DEVICE``: a :class:`~tendonlab.robots.bench_modbus.ModbusBenchRobot`),
    ``options`` the link options of the SPEC, ``name``, ``tracker`` and ``seed`` (unused: the
    bench is not random).

    Examples
    --------
    >>> from tendonlab.robots import make_robot
    >>> from tendonlab.virtual.bench import VirtualBench
    >>> with VirtualBench("cc", speed=None, natnet=False) as bench, make_robot(f"bench:{bench.url}") as robot:
    ...     print(type(robot).__name__, robot.n_cables)
    BenchRobot 3
    """
    options = dict(options)
    options.pop("seed", None)
    if is_modbus_url(argument):
        line_only = sorted(set(options) & {"session_wait"})
        if line_only:
            raise SpecError(f"robot SPEC {options['name']!r}: option(s) {line_only} apply to the line protocol only")
        return ModbusBenchRobot(argument, **options)
    modbus = sorted(k for k in MODBUS_ONLY if k in options)
    if modbus:
        keys = ["map" if k == "register_map" else k for k in modbus]
        raise SpecError(
            f"robot SPEC {options['name']!r}: option(s) {keys} apply to Modbus PLCs only "
            "(bench:modbus-tcp://HOST:PORT or bench:modbus-rtu:///dev/ttyUSB0)"
        )
    return BenchRobot(argument, **options)
