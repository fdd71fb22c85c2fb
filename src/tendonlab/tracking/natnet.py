"""OptiTrack Motive over NatNet, on the ``natnet`` package's client (unicast by default).

The tip is a rigid body (``body``, the marker cluster at the tip; Motive streams its pivot) or,
with ``tip_marker=(model, marker)``, one labelled marker (the thesis's single tip marker); the
backbone markers are labelled markers of one model (``backbone_model``, marker ids 1..k from
base to tip). Positions arrive in metres and leave this module in mm (``scale``).

Freshness: :meth:`NatNetTracker.measure` first drains every packet already received (frames
taken before the call, maybe before the robot moved), then waits for ``settle_frames`` new
frames and averages the ``frames`` (default ``average``) after them in which the tip is tracked:
separate camera frames, so their noise is independent and the mean's falls as
``1 / sqrt(frames)``. With ``settle_frames
>= 2`` at least one frame used was both sent and sampled after the call began. A frame whose
number does not increase is a replay and is ignored. ``settle_s`` additionally ignores frames
for that long after the call (a structure that still swings when the motors stop). No frame for ``timeout`` s raises
:class:`StaleFrameError`; a tip occluded in every fresh frame raises :class:`OccludedError`.

Reconnecting: when a measurement's ``timeout`` ends without its frames and no packet at all came
in its last half (a restarted Motive no longer knows this client), the client connects again, up to ``reconnects`` times per measurement, each try
waiting ``timeout`` s for the server's answer. A server that answers is a new stream: its frame
numbers start again, and the measurement goes on with its frames. When every try fails, the
:class:`StaleFrameError` says so. A stream that still sends, but only frames whose number does
not increase, is stale and is not reconnected.
"""

from __future__ import annotations

import logging
import select
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from tendonlab.tracking.base import OccludedError, StaleFrameError, Tracker, TrackerError, check_frames

#: Reconnections (INFO) and dropped, replayed or damaged frames (DEBUG) are logged here.
log = logging.getLogger(__name__)


def _bound_packet_reads() -> None:
    """Make natnet refuse, at once, an array longer than what is left of its packet.

    natnet builds a ``struct`` format of ``count`` letters from a count it reads off the packet:
    one damaged packet that says 2**31 floats made it build a multi-GB string and stall the
    tracker for up to a minute before a MemoryError. A bounded read raises ``struct.error``
    instead, which drops the packet like any other damaged one. Idempotent.
    """
    import struct

    from natnet.packet_buffer import PacketBuffer

    original = PacketBuffer.read_float32_array
    if getattr(original, "_tendonlab_bounded", False):
        return

    def read_float32_array(self, count: int):
        left = len(self.data) - self.pointer
        if not 0 <= count <= left // 4:
            raise struct.error(f"a packet asks for {count} floats with {left} bytes left")
        return original(self, count)

    read_float32_array._tendonlab_bounded = True
    PacketBuffer.read_float32_array = read_float32_array


@dataclass(frozen=True)
class Frame:
    """One motion-capture frame as this tracker keeps it (mm, tracker frame): the ``tip``
    ``(3,)`` (None when not tracked) and the backbone ``markers`` ``(k, 3)`` (NaN rows occluded).

    Examples
    --------
    >>> frame = Frame(7, 0.25, 12.5, np.array([0.0, 0.0, 110.0]), np.full((2, 3), np.nan))
    >>> frame.number, frame.tip.tolist(), frame.markers.shape
    (7, [0.0, 0.0, 110.0], (2, 3))
    """

    number: int
    timestamp: float  # s, the server's clock
    received: float  # s, time.monotonic() here
    tip: np.ndarray | None  # (3,), None when the tip rigid body is not tracked
    markers: np.ndarray  # (k, 3), NaN rows where occluded or missing


class NatNetTracker(Tracker):
    """Motive's NatNet stream from ``host`` (command ``port``), tip and backbone markers in mm.

    ``body``: the tip's rigid body id, or ``tip_marker=(model, marker)`` for one labelled
    marker; ``backbone_model``: the model whose ``markers`` labelled markers (ids 1..k, base to
    tip) are the backbone. ``settle_frames``, ``settle_s``, ``average`` and ``timeout`` (s) set
    what a fresh measurement is (see the module docstring); ``scale``: mm per streamed unit
    (1000 for metres). ``data_port``: the server's data port; ``multicast``: receive the frames
    on ``multicast_address`` instead of unicast. ``reconnects``: tries to connect again to a
    server that went silent, per measurement (0: never). ``noise_std``: the per-axis noise of
    the tip in one frame (mm; the system's quoted accuracy), None when not known.
    ``server``: the server's application and NatNet version once connected, else None.

    Examples
    --------
    Against the virtual bench's NatNet server on loopback (Motive's stand-in; a free port), with
    the tip at (1, 2, 110) mm and three backbone markers:

    >>> from tendonlab.virtual.natnet_server import NatNetServer
    >>> markers = np.array([[0.0, 0.0, 40.0], [0.0, 0.0, 75.0], [0.0, 0.0, 110.0]])
    >>> server = NatNetServer(lambda: (np.array([1.0, 2.0, 110.0]), markers)).start()
    >>> with NatNetTracker(port=server.port, markers=3, average=2) as tracker:
    ...     print(tracker.server)
    ...     print("tip", tracker.measure().round(3).tolist())   # (3,) mm: the mean of 2 fresh frames
    ...     print("markers", tracker.measure_markers().round(3).tolist())   # (3, 3) mm, base to tip
    {'application': 'tendonlab virtual bench', 'natnet': '3.1.0.0'}
    tip [1.0, 2.0, 110.0]
    markers [[0.0, 0.0, 40.0], [0.0, 0.0, 75.0], [0.0, 0.0, 110.0]]
    >>> server.stop()
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        *,
        port: int = 1510,
        local: str = "127.0.0.1",
        body: int = 1,
        tip_marker: tuple[int, int] | None = None,
        backbone_model: int = 2,
        markers: int = 6,
        settle_frames: int = 2,
        settle_s: float = 0.0,
        average: int = 1,
        timeout: float = 1.0,
        scale: float = 1000.0,
        multicast: bool = False,
        multicast_address: str = "239.255.42.99",
        data_port: int = 1511,
        connect_timeout: float = 5.0,
        reconnects: int = 3,
        noise_std: float | None = None,
    ) -> None:
        if settle_frames < 1 or average < 1:
            raise ValueError(f"settle_frames and average must be >= 1, got {settle_frames}, {average}")
        if not timeout > 0:
            raise ValueError(f"timeout must be > 0 s, got {timeout}")
        self.host, self.port, self.local = host, int(port), local
        self.body, self.backbone_model, self.markers = int(body), int(backbone_model), int(markers)
        if tip_marker is not None:
            tip_marker = (int(tip_marker[0]), int(tip_marker[1]))
        self.tip_marker = tip_marker
        self.settle_frames, self.average, self.timeout = int(settle_frames), int(average), float(timeout)
        if not settle_s >= 0:
            raise ValueError(f"settle_s must be >= 0 s, got {settle_s}")
        self.settle_s = float(settle_s)
        self.scale = float(scale)
        self.multicast, self.multicast_address, self.data_port = multicast, multicast_address, int(data_port)
        self.connect_timeout = float(connect_timeout)
        if int(reconnects) != reconnects or reconnects < 0:
            raise ValueError(f"reconnects must be a whole number >= 0, got {reconnects}")
        self.reconnects_allowed = int(reconnects)
        if noise_std is not None and not (np.isfinite(noise_std) and noise_std >= 0):
            raise ValueError(f"noise_std must be a finite number of mm >= 0 or None, got {noise_std}")
        self.noise_std = None if noise_std is None else float(noise_std)
        self.reconnects = 0  # successful reconnections since construction
        self._packets = 0  # frame packets received, replays included
        self._heard = 0.0  # time.monotonic() of the last frame packet, replays included
        self._lost = ""  # why the last reconnection failed (the client is closed then)
        self.name = f"natnet:{host}:{port}"
        self._client = None
        self.server: dict | None = None
        self._frames: deque[tuple[int, Frame]] = deque(maxlen=256)
        self._count = 0  # frames accepted since connect
        self._last_number = -1
        self.replayed = 0  # frames ignored because their number did not increase
        self.dropped = 0  # frame numbers skipped by the stream (frames lost on the way)
        self.occluded_frames = 0
        self.bad_packets = 0  # packets dropped because they could not be unpacked
        self.last_bad_packet: str | None = None
        _bound_packet_reads()

    # ------------------------------------------------------------------------- lifecycle
    def connect(self) -> None:
        """Connect to the NatNet server (unicast unless ``multicast``); a no-op when connected.

        Raises :class:`TrackerError` when no server answers within ``connect_timeout`` s.
        """
        if self._client is not None:
            return
        self._open(self.connect_timeout)

    def _open(self, timeout: float) -> None:
        import natnet

        client = natnet.NatNetClient(
            server_ip_address=self.host,
            local_ip_address=self.local,
            multicast_address=self.multicast_address,
            command_port=self.port,
            data_port=self.data_port,
            use_multicast=self.multicast,
        )
        client.on_data_frame_received_event.handlers.append(self._on_frame)
        try:
            client.connect(timeout=timeout)
        except TimeoutError:
            raise TrackerError(
                f"{self.name}: no NatNet server answered within {timeout:g} s "
                "(is Motive streaming, unicast, on this address and command port?)"
            ) from None
        except OSError as exc:
            raise TrackerError(f"{self.name}: cannot open the NatNet sockets: {exc}") from exc
        self._client = client
        info = client.server_info
        self.server = {"application": info.application_name, "natnet": str(info.nat_net_protocol_version)}

    def close(self) -> None:
        """Shut the NatNet client down (its sockets and threads)."""
        self._lost = ""
        if self._client is not None:
            self._client.shutdown()
            self._client = None

    def _reconnect(self, tries: int) -> tuple[int, str]:
        """Connect again after a silence, at most ``tries`` times, ``timeout`` s each; returns
        ``(tries used, "")`` once a server answers, else ``(tries, the last failure)``."""
        failure = ""
        for used in range(1, tries + 1):
            began = time.monotonic()
            self.close()
            try:
                self._open(self.timeout)
            except TrackerError as exc:
                failure = str(exc)
                time.sleep(max(0.0, self.timeout - (time.monotonic() - began)))  # refused at once: wait
                continue
            self._last_number = -1  # a new stream numbers its frames from the start
            self.reconnects += 1
            log.info("%s: reconnected after a silence (try %d)", self.name, used)
            self._lost = ""
            return used, ""
        self._lost = failure
        return tries, failure

    # ----------------------------------------------------------------------- frame intake
    def _on_frame(self, frame) -> None:
        self._packets += 1
        self._heard = time.monotonic()
        number = int(frame.prefix.frame_number)
        if number <= self._last_number:
            self.replayed += 1
            log.debug("%s: frame %d ignored: its number does not increase (last %d)", self.name, number, self._last_number)
            return
        if self._last_number >= 0 and number > self._last_number + 1:
            self.dropped += number - self._last_number - 1
            log.debug("%s: %d frame(s) dropped before frame %d", self.name, number - self._last_number - 1, number)
        self._last_number = number
        tip = None
        if self.tip_marker is None:
            for body in frame.rigid_bodies or ():
                if body.id_num == self.body:
                    if body.tracking_valid is not False:
                        tip = np.asarray(body.pos, dtype=float) * self.scale
                    break
        markers = np.full((self.markers, 3), np.nan)
        for m in frame.labeled_markers or ():
            visible = not (m.param is not None and m.param & 0x01)
            if self.tip_marker is not None and (m.model_id, m.marker_id) == self.tip_marker and visible:
                tip = np.asarray(m.pos, dtype=float) * self.scale
            if m.model_id == self.backbone_model and 1 <= m.marker_id <= self.markers and visible:
                markers[m.marker_id - 1] = np.asarray(m.pos, dtype=float) * self.scale
        timestamp = float(frame.suffix.timestamp) if frame.suffix is not None else float("nan")
        self._count += 1
        self._frames.append((self._count, Frame(number, timestamp, time.monotonic(), tip, markers)))

    def _pump(self, wait: float) -> None:
        client = self._client
        if client is None:
            raise TrackerError(f"{self.name}: not connected (use the robot or tracker as a context manager)")
        if wait > 0:
            # natnet keeps its sockets private; wait on them when we can, else sleep briefly.
            socks = [
                s
                for s in (getattr(client, "_NatNetClient__command_socket", None), getattr(client, "_NatNetClient__data_socket", None))
                if s is not None
            ]
            if socks:
                select.select(socks, [], [], wait)
            else:
                time.sleep(min(wait, 0.001))
        try:
            client.update_sync()
        except OSError as exc:
            raise TrackerError(f"{self.name}: the NatNet sockets failed: {exc}") from exc
        except Exception as exc:  # natnet's unpacking raises struct, index and decode errors on a damaged packet
            # The packet is dropped (the rest stay queued for the next call); with none valid,
            # fresh_frames ends in StaleFrameError.
            self.bad_packets += 1
            self.last_bad_packet = f"{type(exc).__name__}: {exc}"
            log.debug("%s: a damaged packet was dropped (%s)", self.name, self.last_bad_packet)

    def fresh_frames(self, n: int, *, accept=lambda f: True) -> list[Frame]:
        """Wait for frames received after this call: skip ``settle_frames - 1`` of them, then
        return the first ``n`` that ``accept`` (fewer if the timeout ends the wait first).

        Raises :class:`StaleFrameError` if no new frame at all arrives within ``timeout``.
        """
        if self._client is None and self._lost:  # the server went away during an earlier call
            _, failure = self._reconnect(max(1, self.reconnects_allowed))
            if failure:
                raise StaleFrameError(f"{self.name}: the NatNet server stopped streaming and does not answer: {failure}")
        self._pump(0.0)  # everything already here predates the call
        start = done = self._count
        skip = self.settle_frames - 1
        called = time.monotonic()
        settled = called + self.settle_s  # a structure that still swings after the motors stop
        deadline = settled + self.timeout
        chosen: list[Frame] = []
        tries_left, failure = self.reconnects_allowed, ""
        while True:
            for index, frame in list(self._frames):
                if index <= done:
                    continue
                done = index
                if index - start <= skip or frame.received < settled:
                    continue
                if accept(frame):
                    chosen.append(frame)
                    if len(chosen) == n:
                        return chosen
                else:
                    self.occluded_frames += 1
            left = deadline - time.monotonic()
            silent = time.monotonic() - self._heard >= 0.5 * self.timeout  # not even a replay lately
            if left <= 0 and len(chosen) < n and silent and tries_left > 0:
                log.warning("%s: no frame for %.2f s; reconnecting", self.name, time.monotonic() - self._heard)
                used, failure = self._reconnect(tries_left)  # silence: the server may have restarted
                tries_left -= used
                if not failure:
                    deadline = time.monotonic() + self.timeout
                    continue
            if left <= 0:
                if self._count == start:
                    last = self._frames[-1][1] if self._frames else None
                    age = f"last frame {last.number}, {time.monotonic() - last.received:.2f} s ago" if last else "no frame since connect"
                    tried = f"; {self.reconnects_allowed} reconnection tries failed: {failure}" if failure else ""
                    raise StaleFrameError(f"{self.name}: no new NatNet frame within {self.timeout:g} s ({age}){tried}")
                return chosen
            self._pump(min(left, 0.05))

    # --------------------------------------------------------------------------- measures
    @property
    def default_frames(self) -> int:
        """Frames a measurement averages when not told: ``average``."""
        return self.average

    def measure(self, frames: int | None = None) -> np.ndarray:
        """The tip ``(3,)`` mm: the mean of ``frames`` (None: ``average``) fresh frames in which it
        is tracked, each a separate camera frame (their noise is independent).

        Raises :class:`OccludedError` when fewer are tracked before the timeout.
        """
        n = self.average if frames is None else check_frames(frames, f"measure on {self.name}")
        chosen = self.fresh_frames(n, accept=lambda f: f.tip is not None)
        if len(chosen) < n:
            raise OccludedError(
                f"{self.name}: tip {self._tip_name()} occluded: {len(chosen)} of {n} tracked frames "
                f"within {self.timeout:g} s"
            )
        self.frame_number = int(chosen[-1].number)
        return np.mean([f.tip for f in chosen], axis=0)

    def measure_markers(self) -> np.ndarray:
        """Backbone markers ``(markers, 3)`` mm of one fresh frame, NaN rows where occluded."""
        frames = self.fresh_frames(1)
        if not frames:
            raise StaleFrameError(f"{self.name}: no new NatNet frame within {self.timeout:g} s")
        return frames[0].markers.copy()

    def _tip_name(self) -> str:
        if self.tip_marker is None:
            return f"rigid body {self.body}"
        return f"labelled marker {self.tip_marker[0]}:{self.tip_marker[1]}"

    @property
    def last_frame(self) -> Frame | None:
        """The newest frame received (None before the first)."""
        return self._frames[-1][1] if self._frames else None

    def poll(self) -> Frame | None:
        """Take in every packet already received, without waiting, and return the newest frame
        (None before the first): what a live view shows between measurements. It says nothing
        about freshness; :meth:`measure` is what a controller uses. Example: ``frame = tracker.poll()``,
        then ``frame.tip`` ``(3,)`` mm (None: occluded) and ``frame.markers`` ``(k, 3)`` mm."""
        self._pump(0.0)
        return self.last_frame

    def describe(self) -> dict:
        """The tracker's metadata: tip, backbone markers, freshness settings and, once connected, the server."""
        return {
            **super().describe(),
            "tip": self._tip_name(),
            "backbone_model": self.backbone_model,
            "markers": self.markers,
            "settle_frames": self.settle_frames,
            "settle_s": self.settle_s,
            "average": self.average,
            "noise_std_mm": self.noise_std,
            "units_scale": self.scale,
            **({"server": self.server} if self.server is not None else {}),
        }
