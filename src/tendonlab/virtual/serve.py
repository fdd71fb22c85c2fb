"""Serving a virtual bench until it is told to stop (``tendonlab bench serve``)."""

from __future__ import annotations

import json
import signal
import time
from typing import Callable

from tendonlab.atomic import write_text
from tendonlab.virtual.bench import VirtualBench


def serve(
    bench: VirtualBench,
    *,
    duration: float | None = None,
    ready_file=None,
    about: dict | None = None,
    on_ready: Callable[[dict], None] | None = None,
) -> dict:
    """Start ``bench``, serve until SIGTERM, Ctrl-C or ``duration`` s (None: no limit), stop it.

    Once it serves, ``info = {"url": ..., "natnet": ..., **about}`` (the PLC URL, the NatNet
    tracker SPEC or None, and the caller's ``about``) goes to ``on_ready(info)`` and, with
    ``ready_file``, to that file as JSON, written atomically (a reader polling for it never sees
    half of it). Returns :meth:`VirtualBench.stats` after the stop.
    Must run on the main thread (it installs a SIGTERM handler, restored on return).

    Examples
    --------
    Serve for 0.2 s, announcing the URL in ``ready.json``:

    >>> stats = serve(VirtualBench("cc", speed=None, natnet=False), duration=0.2, ready_file="ready.json",
    ...               about={"robot": "cc"}, on_ready=lambda info: print(info["url"]))
    socket://127.0.0.1:...
    >>> sorted(json.load(open("ready.json"))), stats["commands_received"]
    (['natnet', 'robot', 'url'], 0)
    """
    stopping = []
    previous = signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    bench.start()
    try:
        info = {"url": bench.url, "natnet": bench.natnet_spec, **(about or {})}
        if on_ready is not None:
            on_ready(info)
        if ready_file:
            write_text(ready_file, json.dumps(info) + "\n")
        deadline = None if duration is None else time.monotonic() + duration
        while not stopping and (deadline is None or time.monotonic() < deadline):
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        bench.stop()
        signal.signal(signal.SIGTERM, previous)
    return bench.stats()
