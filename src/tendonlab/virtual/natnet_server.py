"""A NatNet server on loopback: the virtual bench's stand-in for OptiTrack Motive.

It speaks the part of NatNet (protocol 3.1) that a unicast client uses: it answers
``NAT_CONNECT`` with ``NAT_SERVERINFO`` and then streams ``NAT_FRAMEOFDATA`` packets to every
client that connected (and keeps sending keep-alives), at ``frame_rate`` Hz, from the client's
command socket address, which is where Motive sends unicast data too. Each frame holds:

* rigid body ``body_id`` (default 1): the tip marker cluster, position in metres, identity
  rotation, ``tracking_valid`` cleared when the tip is occluded;
* labelled markers of model ``backbone_model`` (default 2), marker ids 1..k base to tip: the
  backbone markers, the occluded flag (param bit 0) set on hidden ones;
* a frame number, a timestamp (s since the server started) and the hi-res stamps.

Positions are sent in metres as Motive does; clients convert at their edge. The layout follows
the ``natnet`` package's reader (``natnet.DataFrame.read_from_buffer``), which the tests use.
"""

from __future__ import annotations

import select
import socket
import struct
import threading
import time
from typing import Callable

import numpy as np

NAT_CONNECT, NAT_SERVERINFO, NAT_REQUEST, NAT_RESPONSE = 0, 1, 2, 3
NAT_REQUEST_MODELDEF, NAT_MODELDEF, NAT_REQUEST_FRAMEOFDATA, NAT_FRAMEOFDATA = 4, 5, 6, 7
NAT_KEEPALIVE, NAT_DISCONNECT = 10, 9
PROTOCOL = (3, 1, 0, 0)
SERVER_VERSION = (3, 1, 0, 0)

#: ``source() -> (tip_mm or None if occluded, markers_mm (k, 3) with NaN rows for occluded)``
FrameSource = Callable[[], tuple]


def _packet(message_id: int, payload: bytes) -> bytes:
    return struct.pack("<HH", message_id, len(payload)) + payload


def server_info_packet(name: str = "tendonlab virtual bench") -> bytes:
    """The ``NAT_SERVERINFO`` reply to a client's connect request, naming the server ``name``.

    Examples
    --------
    The message id and payload length, the name, then the server and protocol versions:

    >>> packet = server_info_packet()
    >>> struct.unpack_from("<HH", packet), packet[4:27], tuple(packet[260:])
    ((1, 264), b'tendonlab virtual bench', (3, 1, 0, 0, 3, 1, 0, 0))
    """
    raw = name.encode("utf-8")[:255]
    return _packet(NAT_SERVERINFO, raw + b"\0" * (256 - len(raw)) + bytes(SERVER_VERSION) + bytes(PROTOCOL))


def frame_packet(
    frame_number: int,
    timestamp: float,
    tip_m: np.ndarray | None,
    markers_m: np.ndarray,
    *,
    body_id: int = 1,
    backbone_model: int = 2,
    stamp: int = 0,
) -> bytes:
    """One ``NAT_FRAMEOFDATA`` packet (NatNet 3.1 layout). Positions in metres: ``tip_m``
    ``(3,)`` (None: occluded), ``markers_m`` ``(k, 3)`` with NaN rows for occluded markers;
    ``timestamp`` in s.

    Examples
    --------
    Frame 42 with the tip and two backbone markers, the second one occluded: the message id,
    the payload length and the frame number lead the packet:

    >>> markers = np.array([[0.0, 0.0, 0.05], [np.nan, np.nan, np.nan]])
    >>> packet = frame_packet(42, 1.25, np.array([0.001, 0.002, 0.11]), markers)
    >>> struct.unpack_from("<HHI", packet)
    (7, 164, 42)
    """
    out = [struct.pack("<I", frame_number)]
    out.append(struct.pack("<I", 0))  # marker sets
    out.append(struct.pack("<I", 0))  # unlabelled markers
    # rigid bodies: id, pos, rot (x, y, z, w), mean marker error, params (bit 0: tracking valid)
    valid = tip_m is not None
    pos = (0.0, 0.0, 0.0) if not valid else tuple(float(v) for v in tip_m)
    out.append(struct.pack("<I", 1))
    out.append(struct.pack("<I3f4ffH", body_id, *pos, 0.0, 0.0, 0.0, 1.0, 0.0002 if valid else 0.0, 1 if valid else 0))
    out.append(struct.pack("<I", 0))  # skeletons
    # labelled markers: id (model << 16 | marker), pos, size, params (bit 0: occluded), residual
    out.append(struct.pack("<I", len(markers_m)))
    for k, p in enumerate(markers_m, start=1):
        hidden = not np.isfinite(p).all()
        xyz = (0.0, 0.0, 0.0) if hidden else tuple(float(v) for v in p)
        out.append(struct.pack("<I3ffHf", (backbone_model << 16) | k, *xyz, 0.012, 1 if hidden else 0, 0.0001))
    out.append(struct.pack("<I", 0))  # force plates
    out.append(struct.pack("<I", 0))  # devices
    # suffix: timecode, timecode sub, timestamp (double), 3 hi-res stamps, params
    out.append(struct.pack("<IIdQQQH", 0, 0, timestamp, stamp, stamp, stamp, 0))
    return _packet(NAT_FRAMEOFDATA, b"".join(out))


class NatNetServer:
    """Streams frames from ``source`` to unicast clients on ``host:port`` (UDP; 0 = a free port).

    ``source()`` gives ``(tip (3,) mm or None if occluded, markers (k, 3) mm with NaN rows)``,
    called once a frame at ``frame_rate`` Hz; the server sends them in metres.

    Examples
    --------
    A tip at (1, 2, 110) mm, no backbone markers, read by tendonlab's NatNet client:

    >>> from tendonlab.tracking.natnet import NatNetTracker
    >>> server = NatNetServer(lambda: (np.array([1.0, 2.0, 110.0]), np.empty((0, 3))), frame_rate=240.0).start()
    >>> with NatNetTracker(port=server.port, markers=0) as tracker:
    ...     print(tracker.measure().round(3).tolist(), len(server.clients))
    [1.0, 2.0, 110.0] 1
    >>> server.stop()
    >>> server.frames_sent > 0
    True
    """

    def __init__(
        self,
        source: FrameSource,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        frame_rate: float = 240.0,
        body_id: int = 1,
        backbone_model: int = 2,
        client_timeout: float = 30.0,
        name: str = "tendonlab virtual bench",
    ) -> None:
        if not frame_rate > 0:
            raise ValueError(f"frame_rate must be > 0 Hz, got {frame_rate}")
        self.source = source
        self.host = host
        self.frame_rate = float(frame_rate)
        self.body_id = body_id
        self.backbone_model = backbone_model
        self.client_timeout = client_timeout
        self.name = name
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.settimeout(0.0)
        self.port = self._sock.getsockname()[1]
        self._clients: dict[tuple, float] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames_sent = 0
        self.restarts = 0
        self.frame_number = 0
        self._t0 = time.monotonic()

    @property
    def clients(self) -> list[tuple]:
        """``(host, port)`` of every client that connected and has not timed out."""
        return list(self._clients)

    def start(self) -> "NatNetServer":
        """Start streaming frames (and answering requests) on a background thread."""
        self._thread = threading.Thread(target=self._run, name="natnet-server", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._sock.close()

    def restart(self, down_s: float = 0.0) -> "NatNetServer":
        """Restart as Motive does: stop, stay silent ``down_s`` s, then serve again on the same
        port with no clients (each must connect again) and frame numbers from 1."""
        if not down_s >= 0:
            raise ValueError(f"down_s must be >= 0 s, got {down_s}")
        self.stop()
        time.sleep(down_s)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((self.host, self.port))
        self._sock.settimeout(0.0)
        self._clients = {}
        self._stop = threading.Event()
        self.frame_number = 0
        self._t0 = time.monotonic()
        self.restarts += 1
        return self.start()

    def _handle_requests(self, now: float) -> None:
        while True:
            try:
                data, addr = self._sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if len(data) < 4:
                continue
            (message_id,) = struct.unpack_from("<H", data)
            if message_id == NAT_CONNECT:
                self._clients[addr] = now
                self._sock.sendto(server_info_packet(self.name), addr)
            elif message_id == NAT_KEEPALIVE:
                if addr in self._clients:
                    self._clients[addr] = now
            elif message_id == NAT_DISCONNECT:
                self._clients.pop(addr, None)
            elif message_id == NAT_REQUEST_MODELDEF:
                self._sock.sendto(_packet(NAT_MODELDEF, struct.pack("<I", 0)), addr)
            elif message_id == NAT_REQUEST:
                self._sock.sendto(_packet(NAT_RESPONSE, struct.pack("<i", 0)), addr)

    def _run(self) -> None:
        period = 1.0 / self.frame_rate
        next_frame = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            self._handle_requests(now)
            if now >= next_frame:
                next_frame += period
                if next_frame < now:  # fell behind (a loaded machine): skip, do not burst
                    next_frame = now + period
                if self._clients:
                    self._send_frame(now)
            wait = max(0.0, next_frame - time.monotonic())
            # Wake for the next frame or for a request, whichever comes first.
            try:
                select.select([self._sock], [], [], wait)
            except (OSError, ValueError):
                return

    def _send_frame(self, now: float) -> None:
        tip, markers = self.source()
        self.frame_number += 1
        packet = frame_packet(
            self.frame_number,
            now - self._t0,
            None if tip is None else np.asarray(tip, float) / 1000.0,
            np.asarray(markers, float).reshape(-1, 3) / 1000.0,
            body_id=self.body_id,
            backbone_model=self.backbone_model,
            stamp=int((now - self._t0) * 1e7),
        )
        for addr, seen in list(self._clients.items()):
            if now - seen > self.client_timeout:
                del self._clients[addr]
                continue
            try:
                self._sock.sendto(packet, addr)
            except OSError:
                self._clients.pop(addr, None)
        self.frames_sent += 1
