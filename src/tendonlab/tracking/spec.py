"""Tracker SPEC strings: ``natnet:HOST[:PORT][?key=value&...]``.

Keys of ``natnet``: ``body`` (tip rigid body id, default 1), ``tip_marker`` (``MODEL:MARKER``:
track the tip as that labelled marker instead of a rigid body), ``backbone`` (model id of the
backbone markers, 2), ``markers`` (6), ``settle`` (frames to wait, 2), ``settle_s`` (seconds to wait, 0), ``average`` (1),
``timeout`` (s, 1.0), ``local`` (local interface, 127.0.0.1), ``multicast`` (0/1, default 0),
``scale`` (units to mm, 1000: Motive streams metres).
"""

from __future__ import annotations

from urllib.parse import parse_qsl

from tendonlab.tracking.base import Tracker


def _flag(value: str) -> bool:
    if value.lower() in ("1", "true", "yes"):
        return True
    if value.lower() in ("0", "false", "no"):
        return False
    raise ValueError(value)


def _model_marker(value: str) -> tuple[int, int]:
    model, sep, marker = value.partition(":")
    if not sep:
        raise ValueError(value)
    return int(model), int(marker)


#: SPEC key -> (NatNetTracker argument, converter, what the value must be)
_NATNET_KEYS = {
    "body": ("body", int, "an integer rigid body id"),
    "tip_marker": ("tip_marker", _model_marker, "MODEL:MARKER, two integers"),
    "backbone": ("backbone_model", int, "an integer model id"),
    "markers": ("markers", int, "an integer number of markers"),
    "settle": ("settle_frames", int, "an integer number of frames"),
    "settle_s": ("settle_s", float, "a number of seconds"),
    "average": ("average", int, "an integer number of frames"),
    "timeout": ("timeout", float, "a number of seconds"),
    "local": ("local", str, "an address"),
    "multicast": ("multicast", _flag, "0 or 1"),
    "scale": ("scale", float, "a number (units to mm)"),
    "data_port": ("data_port", int, "an integer port"),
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
        name, convert, what = _NATNET_KEYS[key]
        try:
            kwargs[name] = convert(value)
        except ValueError:
            raise TrackerSpecError(f"tracker SPEC {spec!r}: option {key}={value!r} must be {what}") from None
    from tendonlab.tracking.natnet import NatNetTracker

    return NatNetTracker(host, **kwargs)
