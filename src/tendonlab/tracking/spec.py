"""Tracker SPEC strings: ``natnet:HOST[:PORT][?key=value&...]``, one table (:data:`TRACKERS`).

Options of ``natnet`` (see :class:`~tendonlab.tracking.natnet.NatNetTracker`): ``body`` (tip
rigid body id, default 1), ``tip_marker`` (``MODEL:MARKER``: track the tip as that labelled
marker instead of a rigid body), ``backbone`` (model id of the backbone markers, 2), ``markers``
(6), ``settle`` (frames to wait, 2), ``settle_s`` (seconds to wait, 0), ``average`` (1),
``timeout`` (s, 1.0), ``local`` (local interface, 127.0.0.1), ``multicast`` (flag, default 0),
``scale`` (units to mm, 1000: Motive streams metres), ``data_port`` (1511), ``reconnects``
(tries to connect again to a server that went silent, per measurement, 3), ``noise`` (mm, the
tip's per-axis noise in one frame, the system's quoted accuracy; default unknown).
"""

from __future__ import annotations

from tendonlab.spec import Kind, Option, Registry
from tendonlab.tracking.base import Tracker
from tendonlab.tracking.natnet import NatNetTracker


def _host_port(value: str) -> tuple[str, int | None]:
    """``HOST`` or ``HOST:PORT`` -> ``(host, port or None)``."""
    host, sep, port = value.partition(":")
    if not host:
        raise ValueError("give the Motive host, e.g. natnet:127.0.0.1")
    if not sep:
        return host, None
    try:
        return host, int(port)
    except ValueError:
        raise ValueError(f"port {port!r} is not an integer") from None


def _model_marker(value: str) -> tuple[int, int]:
    """``MODEL:MARKER`` -> ``(model id, marker id)``."""
    model, sep, marker = value.partition(":")
    if not sep:
        raise ValueError("no ':' between the model and the marker id")
    try:
        return int(model), int(marker)
    except ValueError:
        raise ValueError(f"{model!r} and {marker!r} are not both integers") from None


TRACKERS = Registry(
    "tracker",
    (
        Kind(
            "natnet",
            "tendonlab.tracking.spec:natnet_tracker",
            "OptiTrack Motive over NatNet: natnet:HOST[:PORT][?body=1&markers=6...]",
            argument=Option("HOST[:PORT]", _host_port, "Motive's address and command port (default 1510)",
                            metavar="HOST[:PORT]", what="HOST or HOST:PORT"),
            required=True,
            options=(
                Option("body", int, "tip rigid body id, default 1"),
                Option("tip_marker", _model_marker, "track the tip as this labelled marker", metavar="MODEL:MARKER",
                       what="MODEL:MARKER, two integers"),
                Option("backbone", int, "model id of the backbone markers, default 2", dest="backbone_model"),
                Option("markers", int, "number of backbone markers, default 6"),
                Option("settle", int, "frames to wait after a move, default 2", dest="settle_frames"),
                Option("settle_s", float, "s to wait after a move, default 0"),
                Option("average", int, "frames averaged per measurement, default 1"),
                Option("timeout", float, "s to wait for a frame, default 1.0"),
                Option("local", str, "local interface address, default 127.0.0.1"),
                Option("multicast", bool, "receive frames by multicast, default 0"),
                Option("scale", float, "stream units to mm, default 1000 (Motive streams metres)"),
                Option("data_port", int, "data port, default 1511"),
                Option("reconnects", int, "tries to connect again to a silent server, per measurement, default 3"),
                Option("noise", float, "mm, the tip's per-axis noise in one frame (for feedback), default unknown", dest="noise_std"),
            ),
        ),
    ),
)


def make_tracker(spec) -> Tracker:
    """A tracker from a SPEC string (or the Tracker itself, passed through).

    Raises :class:`~tendonlab.errors.SpecError` naming the SPEC and the valid kinds or options.

    Example::

        tracker = make_tracker("natnet:192.168.1.10?body=1&average=4")  # Motive's PC; 4 frames a measurement
        with tracker:
            tip = tracker.measure()                     # (3,) mm in the tracker frame
    """
    if isinstance(spec, Tracker):
        return spec
    return TRACKERS.make(spec)


def natnet_tracker(argument: tuple[str, int | None], options: dict) -> NatNetTracker:
    """Factory of the tracker SPEC ``natnet:HOST[:PORT]``: ``argument`` ``(host, port or None)``,
    ``options`` the SPEC's typed options (keywords of :class:`NatNetTracker`) and ``name``.

    Examples
    --------
    What ``make_tracker("natnet:192.168.1.10:1600?average=4")`` calls (nothing connects yet):

    >>> tracker = natnet_tracker(("192.168.1.10", 1600), {"average": 4, "name": "natnet"})
    >>> tracker.name, tracker.average
    ('natnet:192.168.1.10:1600', 4)
    """
    host, port = argument
    kwargs = {k: v for k, v in options.items() if k != "name"}
    if port is not None:
        kwargs["port"] = port
    return NatNetTracker(host, **kwargs)
