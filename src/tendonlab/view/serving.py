"""Serving a console or a replay (``tendonlab view``): who may open the page, and until when.

:func:`guarded_server` starts the viser server behind a gate, as notebook servers do: the page
lives under a secret path drawn at each start (``http://127.0.0.1:PORT/SECRET/``, the URL the
console prints), and its websocket is accepted only with that path and from a page of the same
origin, so a page that another site or another local server serves cannot connect, read the
robot or command it. :func:`serve_until_stopped` writes the page's address to a ready file
(atomically: a reader polling for it never sees half of it), then waits for SIGTERM, Ctrl-C or
a duration::

    server, secret = guarded_server("127.0.0.1", 0, "tendonlab console")
    serve_until_stopped(server.stop, {"url": page_url(server, secret)}, duration=60.0, ready_file="ready.json")
"""

from __future__ import annotations

import contextlib
import http
import json
import secrets
import signal
import threading
import time
from typing import Callable
from urllib.parse import urlsplit

from tendonlab.atomic import write_text
from tendonlab.view.safety import is_loopback

#: Serialises the short window in which viser's server start goes through the gate.
_STARTING = threading.Lock()


def guarded_server(host: str, port: int, label: str):
    """A started ``viser.ViserServer`` on ``host:port`` behind the gate, and its secret: the page
    is served only under ``/SECRET/``; the websocket only on that path, from a page of the same
    origin (its ``Origin`` header names the host and port it was sent to; on a loopback address
    that host must be a loopback name). Anything else is answered ``403 Forbidden``.

    Examples
    --------
    The page answers under its secret, nowhere else (viser's own start and stop lines kept off the output):

    >>> import contextlib, io, urllib.error, urllib.request
    >>> with contextlib.redirect_stdout(io.StringIO()):
    ...     server, secret = guarded_server("127.0.0.1", 0, "docs")
    >>> urllib.request.urlopen(page_url(server, secret)).status
    200
    >>> try:
    ...     urllib.request.urlopen(f"http://127.0.0.1:{server.get_port()}/")
    ... except urllib.error.HTTPError as exc:
    ...     print(exc.code)
    403
    >>> with contextlib.redirect_stdout(io.StringIO()):
    ...     server.stop()
    """
    import viser  # lazy: viser (the view extra)
    import websockets.asyncio.server as ws_server  # lazy: websockets (viser's)
    from websockets.datastructures import Headers  # lazy: websockets (viser's)
    from websockets.http11 import Request, Response  # lazy: websockets (viser's)

    secret = secrets.token_urlsafe(16)
    prefix = f"/{secret}"
    loopback = is_loopback(host)

    def forbidden(why: str) -> Response:
        body = f"403 Forbidden: {why}\n".encode()
        return Response(http.HTTPStatus.FORBIDDEN, "Forbidden", Headers({"Content-Type": "text/plain", "Content-Length": str(len(body))}), body)

    def same_origin(connection, request) -> bool:
        origin, target = request.headers.get("Origin"), request.headers.get("Host", "")
        if origin is None:
            return True  # not a browser: a program on this computer that was given the URL
        parts, port = urlsplit(origin), connection.local_address[1]
        if parts.netloc != target or parts.port != port:
            return False
        return not loopback or is_loopback(parts.hostname or "")

    def gate(inner):
        def check(connection, request):
            path, sep, query = request.path.partition("?")
            if request.headers.get("Upgrade", "").lower() == "websocket":
                if path.rstrip("/") != prefix:
                    return forbidden("this console's page is at the URL it printed (with its secret)")
                if not same_origin(connection, request):
                    return forbidden("a page of another origin may not connect to this console")
                return None
            if path != prefix and not path.startswith(prefix + "/"):
                return forbidden("this console's page is at the URL it printed (with its secret)")
            rest = path[len(prefix):] or "/"
            return inner(connection, Request(rest + sep + query, request.headers)) if inner else None
        return check

    original = ws_server.serve

    def serve(handler, *args, process_request=None, **kwargs):
        return original(handler, *args, process_request=gate(process_request), **kwargs)

    with _STARTING, _patched(ws_server, "serve", serve):
        server = viser.ViserServer(host=host, port=int(port), label=label, verbose=False)
    return server, secret


@contextlib.contextmanager
def _patched(module, name: str, value):
    """``module.name`` is ``value`` inside the block (viser's server calls websockets' ``serve``
    while it starts; it offers no hook of its own for the handshake)."""
    previous = getattr(module, name)
    setattr(module, name, value)
    try:
        yield
    finally:
        setattr(module, name, previous)


def page_url(server, secret: str) -> str:
    """The page's address, ``http://HOST:PORT/SECRET/``.

    Examples
    --------
    >>> class Server:
    ...     def get_host(self): return "127.0.0.1"
    ...     def get_port(self): return 8080
    >>> page_url(Server(), "s3cr3t")
    'http://127.0.0.1:8080/s3cr3t/'
    """
    return f"http://{server.get_host()}:{server.get_port()}/{secret}/"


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
