"""Serving a console or a replay until it is told to stop (``tendonlab view``).

:func:`serve_until_stopped` writes the page's address to a ready file (atomically: a reader
polling for it never sees half of it), then waits for SIGTERM, Ctrl-C or a duration::

    serve_until_stopped(console.close, {"url": console.url}, duration=60.0, ready_file="ready.json")
"""

from __future__ import annotations

import json
import signal
import threading
import time
from typing import Callable

from tendonlab.atomic import write_text


def serve_until_stopped(close: Callable[[], None], info: dict, *, duration: float | None = None, ready_file=None) -> None:
    """Write ``info`` as JSON to ``ready_file`` (if given), wait until SIGTERM, Ctrl-C or
    ``duration`` s (None: no limit), then ``close()``. On the main thread it handles SIGTERM
    (restored on return); elsewhere it only waits.

    Examples
    --------
    >>> serve_until_stopped(lambda: print("closed"), {"url": "http://127.0.0.1:8080"}, duration=0.1,
    ...                     ready_file="ready.json")
    closed
    >>> json.load(open("ready.json"))
    {'url': 'http://127.0.0.1:8080'}
    """
    stopping = threading.Event()
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, lambda *_: stopping.set())
    try:
        if ready_file:
            write_text(ready_file, json.dumps(info) + "\n")
        deadline = None if duration is None else time.monotonic() + duration
        while not stopping.is_set() and (deadline is None or time.monotonic() < deadline):
            stopping.wait(0.1 if deadline is None else max(0.0, min(0.1, deadline - time.monotonic())))
    except KeyboardInterrupt:
        pass
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        close()
