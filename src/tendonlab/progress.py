"""The one progress display: a tqdm bar on a terminal, one log line per step of progress elsewhere.

Everything in tendonlab that shows progress (collection, following, training, the homing test, a
download, the steps of ``reproduce``) goes through :class:`Progress`. On a terminal it draws a
tqdm bar on stderr. When stderr is not a terminal (a log file, a pipe, CI) a bar would write
carriage-return lines; instead it logs one line at level :data:`NOTE` to the logger
``tendonlab.progress`` each time another ``every_percent`` % is done or ``every_s`` seconds have
passed, and one when it closes. The ``tendonlab`` command shows :data:`NOTE` records on stderr by
default (``-q`` hides them) and writes them to a run folder's ``log.txt``.

:data:`NOTE` is the level of messages a user should see while a command runs without asking
for them (a resumed collection, a step of ``reproduce`` starting): between INFO and WARNING.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterable, Iterator

#: Log level of messages shown by default (between INFO 20 and WARNING 30).
NOTE = 25
logging.addLevelName(NOTE, "NOTE")

log = logging.getLogger(__name__)


def is_terminal(stream=None) -> bool:
    """Whether ``stream`` (default: the current ``sys.stderr``) is a terminal.

    Examples
    --------
    >>> import io
    >>> is_terminal(io.StringIO())
    False
    """
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def _si(n: float) -> str:
    for prefix in ("", "k", "M", "G"):
        if abs(n) < 1000 or prefix == "G":
            return f"{n:.3g}{prefix}" if prefix else f"{n:g}"
        n /= 1000.0
    return f"{n:g}"


def _duration(seconds: float) -> str:
    seconds = int(round(max(seconds, 0.0)))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


class Progress:
    """Progress of ``total`` units (``unit``, e.g. ``"move"``) of a task named ``desc``.

    ``enabled=False`` shows nothing. On a terminal (``terminal=None``: stderr's) a tqdm bar; else
    a :data:`NOTE` log line every ``every_percent`` % or ``every_s`` s, and a last one on
    :meth:`close`, once the task has run ``quiet_s`` s (a short task logs no lines). ``initial``
    units are done already (a resumed collection); ``scale`` prints counts with SI prefixes (bytes).
    Use it as a context manager or call :meth:`close`.

    Example::

        with Progress(len(actions), desc="collect on sim:structure1", unit="move") as bar:
            for a in actions:
                ...
                bar.update()
    """

    def __init__(self, total: int, *, desc: str, unit: str = "it", initial: int = 0, enabled: bool = True,
                 terminal: bool | None = None, every_percent: float = 10.0, every_s: float = 60.0,
                 quiet_s: float = 5.0, scale: bool = False) -> None:
        self.total = max(int(total), 0)
        self.desc, self.unit = desc, unit
        self.n = int(initial)
        self.enabled = bool(enabled)
        self.every_percent, self.every_s, self.quiet_s = float(every_percent), float(every_s), float(quiet_s)
        self._postfix = ""
        self._bar = None
        self._started = self._last_line = time.monotonic()
        self._initial = self.n
        self._last_step = self._step(self.n)
        self._closed = False
        self.scale = bool(scale)
        if self.enabled and (is_terminal() if terminal is None else terminal):
            from tqdm import tqdm

            self._bar = tqdm(total=self.total or None, initial=self.n, desc=desc, unit=unit, smoothing=0.05, unit_scale=self.scale)

    def _step(self, n: int) -> int:
        return int(100.0 * n / self.total // self.every_percent) if self.total and self.every_percent > 0 else 0

    def update(self, n: int = 1) -> None:
        """``n`` more units are done."""
        self.n += n
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.update(n)
            return
        step, now = self._step(self.n), time.monotonic()
        if step > self._last_step or now - self._last_line >= self.every_s:
            self._last_step, self._last_line = step, now
            if self.n < self.total and now - self._started >= self.quiet_s:
                self._line()

    def set_postfix(self, **values) -> None:
        """Show ``values`` after the count (a recent loss, a distance)."""
        self._postfix = ", ".join(f"{k}={v}" for k, v in values.items())
        if self._bar is not None:
            self._bar.set_postfix(values, refresh=False)

    def _line(self, done: bool = False) -> None:
        elapsed = time.monotonic() - self._started
        rate = (self.n - self._initial) / elapsed if elapsed > 0 else 0.0
        count = _si(self.n) if self.scale else str(self.n)
        head = f"{self.desc}: {count}" + (f"/{_si(self.total) if self.scale else self.total}" if self.total else "") + f" {self.unit}{'' if self.scale else 's'}"
        if self.total:
            head += f" ({100.0 * self.n / self.total:.0f} %)"
        if done:
            tail = f"done in {_duration(elapsed)}"
        else:
            left = (self.total - self.n) / rate if rate > 0 else float("nan")
            tail = f"{rate:.3g} {self.unit}/s" + (f", {_duration(left)} left" if left == left else "")
        log.log(NOTE, "%s, %s%s", head, tail, f" ({self._postfix})" if self._postfix else "")

    def close(self) -> None:
        """End the display (the bar, or the last line)."""
        if self._closed:
            return
        self._closed = True
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.close()
        elif time.monotonic() - self._started >= self.quiet_s:
            self._line(done=True)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def progress_iter(iterable: Iterable, *, total: int | None = None, desc: str, unit: str = "it", enabled: bool = True) -> Iterator:
    """Iterate ``iterable`` with a :class:`Progress` (``total`` default ``len(iterable)``).

    Example::

        for i in progress_iter(range(len(targets)), desc="follow on cc", unit="pt"):
            ...
    """
    items = iterable
    count = len(items) if total is None else total  # type: ignore[arg-type]
    with Progress(count, desc=desc, unit=unit, enabled=enabled) as bar:
        for item in items:
            yield item
            bar.update()


def note(logger: logging.Logger, message: str, *args) -> None:
    """Log ``message`` (%-style ``args``) at :data:`NOTE` on ``logger``: shown by the command
    by default, and kept in a run's ``log.txt``.

    Examples
    --------
    >>> import logging, sys
    >>> logger = logging.getLogger("example.note")
    >>> logger.setLevel(NOTE); logger.propagate = False
    >>> logger.addHandler(logging.StreamHandler(sys.stdout))
    >>> note(logger, "resuming %s: %d of %d rows done", "run1", 3, 10)
    resuming run1: 3 of 10 rows done
    """
    logger.log(NOTE, message, *args)
