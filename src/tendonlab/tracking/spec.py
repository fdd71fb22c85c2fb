"""Tracker SPEC strings: ``natnet:HOST[:PORT][?key=value&...]``.

Keys of ``natnet``: ``body`` (tip rigid body id, default 1), ``backbone`` (model id of the
backbone markers, 2), ``markers`` (6), ``settle`` (frames to wait, 2), ``average`` (1),
``timeout`` (s, 1.0), ``local`` (local interface, 127.0.0.1), ``multicast`` (0/1, default 0),
``scale`` (units to mm, 1000: Motive streams metres).
"""

from __future__ import annotations

from urllib.parse import parse_qsl

from tendonlab.tracking.base import Tracker

_NATNET_KEYS = {
    "body": ("body", int),
    "backbone": ("backbone_model", int),
    "markers": ("markers", int),
    "settle": ("settle_frames", int),
    "average": ("average", int),
    "timeout": ("timeout", float),
    "local": ("local", str),
    "multicast": ("multicast", lambda v: v not in ("0", "false", "no")),
    "scale": ("scale", float),
    "data_port": ("data_port", int),
}


class TrackerSpecError(ValueError):
    """A tracker SPEC that names no known tracker or has a bad option."""


def make_tracker(spec) -> Tracker:
    """A tracker from a SPEC string (or the Tracker itself, passed through)."""
    if isinstance(spec, Tracker):
        return spec
    if not isinstance(spec, str):
        raise TrackerSpecError(f"tracker SPEC must be a string such as 'natnet:127.0.0.1', got {spec!r}")
    kind, _, rest = spec.partition(":")
    if kind != "natnet":
        raise TrackerSpecError(f"tracker SPEC {spec!r}: unknown kind {kind!r}; known: natnet:HOST[:PORT][?body=1&markers=6...]")
    address, _, query = rest.partition("?")
    host, _, port = address.partition(":")
    if not host:
        raise TrackerSpecError(f"tracker SPEC {spec!r}: give the Motive host, e.g. natnet:127.0.0.1")
    kwargs: dict = {}
    if port:
        try:
            kwargs["port"] = int(port)
        except ValueError:
            raise TrackerSpecError(f"tracker SPEC {spec!r}: port {port!r} is not an integer") from None
    for key, value in parse_qsl(query, keep_blank_values=True):
        if key not in _NATNET_KEYS:
            raise TrackerSpecError(f"tracker SPEC {spec!r}: unknown option {key!r}; known: {', '.join(_NATNET_KEYS)}")
        name, convert = _NATNET_KEYS[key]
        try:
            kwargs[name] = convert(value)
        except ValueError:
            raise TrackerSpecError(f"tracker SPEC {spec!r}: option {key}={value!r} is not a valid {convert.__name__}") from None
    from tendonlab.tracking.natnet import NatNetTracker

    return NatNetTracker(host, **kwargs)
