"""The collection journal: the rows of an interrupted collection, checked line by line.

``OUT.partial`` holds one header line (JSON: the collection's settings, the dataset's metadata
and the optional ``columns`` of each row) and then one line per measured action:
``index,d1..dn,x,y,z`` (displacements and tip in mm), then the optional columns (``t``,
``frame``, ``home_x/y/z``, markers: :data:`tendonlab.data.validation.OPTIONAL_COLUMNS`), followed by ``|STATE`` for a robot with a :meth:`~tendonlab.robots.base.Robot.snapshot` (its
state after that row, so that a resumed simulated run equals an uninterrupted one). Every
line ends with a tab and the CRC32 of what precedes it (8 hex digits), so a changed digit, a line
cut short or garbage appended is found when the journal is read. The journal is read and checked
completely before the robot moves; its first bad line is named with its line number. Only a last
line cut by a crash (no final newline) is dropped without asking: that measurement was never
complete and is taken again.

While a collection runs it holds an exclusive ``fcntl`` lock on its journal; a second collection
into the same output is refused at once, and the lock goes with the process that held it (also
when it is killed).

Journals written before the checksums existed cannot be checked and are refused.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from tendonlab.data import DatasetError
from tendonlab.data.validation import check_tip

JOURNAL_SUFFIX = ".partial"
#: The journal format written here (the header's ``"journal"`` field).
JOURNAL_FORMAT = 2

_HEADER_START = '{"journal": '
_ROW_PREFIX = re.compile(r"^[0-9]*(,[-+0-9.eEnaif]*)*(\|[!-~]*)?(\t[0-9a-f]{0,8})?$")  # nan: an occluded marker


def journal_path(out) -> Path:
    """The journal of a collection into ``out``: ``OUT.partial`` next to it.

    Examples
    --------
    >>> journal_path("runs/grid.parquet")
    PosixPath('runs/grid.parquet.partial')
    """
    out = Path(out)
    return out.with_name(out.name + JOURNAL_SUFFIX)


def seal(payload: str) -> bytes:
    """One journal line: ``payload``, a tab, its CRC32 as 8 hex digits and a newline (ASCII).

    Examples
    --------
    >>> seal("0,0.0,0.0,110.0")
    b'0,0.0,0.0,110.0\\tb0340403\\n'
    """
    return f"{payload}\t{zlib.crc32(payload.encode('ascii')):08x}\n".encode("ascii")


class _Damaged(Exception):
    """A journal line that fails its checks: why (the line number is added by the reader)."""


def _unseal(line: bytes) -> str:
    try:
        text = line.decode("ascii")
    except UnicodeDecodeError:
        raise _Damaged("holds bytes that are not ASCII") from None
    payload, tab, crc = text.rpartition("\t")
    if not tab or not re.fullmatch(r"[0-9a-f]{8}", crc):
        raise _Damaged("has no checksum (a tab and 8 hex digits at its end)")
    if int(crc, 16) != zlib.crc32(payload.encode("ascii")):
        raise _Damaged(f"fails its checksum {crc} (the line was changed or damaged)")
    return payload


def _row(payload: str, k: int, actions: np.ndarray, extra: int = 0) -> tuple[np.ndarray, str | None]:
    """Row ``k`` as ``(1 + n + 3 + extra,)`` floats, checked against grid action ``k``, and its robot state."""
    n = actions.shape[1]
    payload, bar, state = payload.partition("|")
    if bar and not re.fullmatch(r"[!-~]+", state):
        raise _Damaged("has an empty or unprintable robot state")
    fields = payload.split(",")
    if len(fields) != 1 + n + 3 + extra:
        more = f" and {extra} optional columns" if extra else ""
        raise _Damaged(f"has {len(fields)} fields, expected {1 + n + 3 + extra} (index, {n} displacements, x, y, z{more})")
    if fields[0] != str(k):
        raise _Damaged(f"has action index {fields[0]!r}, expected {k}")
    if k >= actions.shape[0]:
        raise _Damaged(f"is row {k + 1} of a grid of {actions.shape[0]} actions")
    try:
        values = np.array([float(v) for v in fields[1:]])
    except ValueError as exc:
        raise _Damaged(f"holds a value that is not a number ({exc})") from None
    action, tip = values[:n], values[n : n + 3]
    if not np.isfinite(action).all() or not np.allclose(action, actions[k], rtol=0.0, atol=1e-9):
        raise _Damaged(f"has action {action.tolist()}, not grid action {k} {actions[k].tolist()}")
    try:
        check_tip(tip, f"action {k}")
    except DatasetError as exc:
        raise _Damaged(f"is wrong: {exc}") from None
    return np.concatenate([[k], values]), (state if bar else None)


@dataclass
class JournalContent:
    """What a checked journal holds: its ``header`` (None for an empty journal), ``rows``
    ``(k, 1 + n + 3 + e)`` (index, displacements mm, tip mm, the ``e`` optional columns) and ``good_bytes``, the length of the
    checked part; ``problem`` is ``(line number, why)`` for the first bad line, ``tail_lines``
    the number of lines from it to the end, ``cut`` whether the last line lacks its newline and
    ``state`` the robot state of the last good row (None without one). ``later``: the good rows
    after the first bad line (each in its own line's place) and ``bad``: the indices of the bad
    ones, for a repair that drops only those (rows without a robot state are independent).

    Examples
    --------
    A header and row 0 of a one-action grid (action 0 mm, tip 110 mm up), each line sealed:

    >>> content = seal(json.dumps({"journal": JOURNAL_FORMAT, "config": {"step": 1.0}})) + seal("0,0.0,0.0,0.0,0.0,0.0,110.0")
    >>> found = parse_journal(content, np.zeros((1, 3)))
    >>> found.header["config"], found.rows, found.problem, found.cut
    ({'step': 1.0}, array([[  0.,   0.,   0.,   0.,   0.,   0., 110.]]), None, False)
    """

    header: dict | None
    rows: np.ndarray
    good_bytes: int
    problem: tuple[int, str] | None = None
    tail_lines: int = 0
    cut: bool = False
    state: str | None = None
    later: np.ndarray | None = None
    bad: tuple[int, ...] = ()


def parse_journal(content: bytes, actions: np.ndarray) -> JournalContent:
    """Check journal bytes against the grid ``actions`` ``(N, n)`` mm, line by line, to the
    first bad line; raises DatasetError for a header that cannot be trusted (line 1).

    Examples
    --------
    >>> actions = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])       # the grid, (N, 3) mm
    >>> journal = Journal.open("grid.csv.partial")
    >>> journal.start({"config": {"step": 1.0}, "metadata": {}})
    >>> journal.append(0, actions[0], [0.0, 0.0, 110.0])               # row 0: action, tip (mm)
    >>> journal.close()
    >>> content = open("grid.csv.partial", "rb").read()
    >>> parse_journal(content, actions).rows.shape                   # (k, 1 + n + 3)
    (1, 7)
    >>> damaged = parse_journal(content + b"1,1.0,0.0,0.0,0,0,99\\tdeadbeef\\n", actions)
    >>> damaged.problem, damaged.rows.shape
    ((3, 'fails its checksum deadbeef (the line was changed or damaged)'), (1, 7))
    >>> parse_journal(b"not a journal\\n", actions)
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: line 1: the header has no checksum (a tab and 8 hex digits at its end); ...
    """
    n = actions.shape[1]
    empty = np.empty((0, 1 + n + 3))
    lines = content.split(b"\n")
    tail = lines.pop()  # what follows the last newline: empty unless a crash cut the last line
    cut = tail != b""
    if not lines:
        start = _HEADER_START.encode()
        if cut and not (tail.startswith(start) or start.startswith(tail)):
            raise DatasetError(f"line 1: {tail[:60]!r} is not the header of a collection journal")
        return JournalContent(None, empty, 0, cut=cut)
    header = _header(lines[0])
    extra = len(header.get("columns", []))
    width = 1 + n + 3 + extra
    good = len(lines[0]) + 1
    rows = []
    state = None
    for k, line in enumerate(lines[1:]):
        try:
            row, state_k = _row(_unseal(line), k, actions, extra)
        except _Damaged as exc:
            problem = (k + 2, str(exc))
            rows = np.array(rows).reshape(-1, width)
            later, bad = _after(lines[k + 2:], k + 1, actions, extra, width)
            return JournalContent(header, rows, good, problem, len(lines) - k - 1 + cut, cut, state, later, (k, *bad))
        rows.append(row)
        state = state_k
        good += len(line) + 1
    rows = np.array(rows).reshape(-1, width)
    if cut:
        try:
            text = tail.decode("ascii")
        except UnicodeDecodeError:
            text = "\x00"
        index = re.split("[,\t]", text, maxsplit=1)[0]
        k = len(rows)
        whole = index != text  # the index field is complete
        if not _ROW_PREFIX.match(text) or (index != str(k) if whole else not str(k).startswith(index)):
            why = f"is not a row cut by a crash ({tail[:40]!r}, no final newline)"
            return JournalContent(header, rows, good, (len(lines) + 1, why), 1, cut, state)
    return JournalContent(header, rows, good, cut=cut, state=state)


def _after(lines: list[bytes], first: int, actions: np.ndarray, extra: int, width: int) -> tuple[np.ndarray, list[int]]:
    """The good rows among ``lines`` (line ``j`` holds row ``first + j``; those with a robot state
    count as bad: such rows depend on what came before) and the indices of the bad ones."""
    good, bad = [], []
    for j, line in enumerate(lines):
        try:
            row, state = _row(_unseal(line), first + j, actions, extra)
        except _Damaged:
            row, state = None, "bad"
        (bad.append(first + j) if state is not None else good.append(row))
    return np.array(good).reshape(-1, width), bad


def journal_header(content: bytes) -> dict:
    """The checked header (first line) of journal bytes: the collection's settings (``config``)
    and the dataset's metadata; DatasetError when it cannot be trusted.

    Examples
    --------
    >>> journal_header(seal(json.dumps({"journal": JOURNAL_FORMAT, "config": {"step": 1.0}, "metadata": {}})))
    {'journal': 2, 'config': {'step': 1.0}, 'metadata': {}}
    """
    return _header(content.split(b"\n", 1)[0])


def _header(line: bytes) -> dict:
    try:
        payload = _unseal(line)
    except _Damaged as exc:
        try:
            old = json.loads(line)
        except ValueError:
            old = None
        if isinstance(old, dict) and "config" in old:
            raise DatasetError(
                "written by an earlier tendonlab, without line checksums, so it cannot be checked and is not "
                "resumed; finish it with the version that started it, or move it away to start afresh"
            ) from None
        raise DatasetError(f"line 1: the header {exc}; move the journal away to start afresh") from None
    try:
        header = json.loads(payload)
    except ValueError as exc:
        raise DatasetError(f"line 1: the header is not valid JSON ({exc}); move the journal away to start afresh") from None
    if not isinstance(header, dict) or header.get("journal") != JOURNAL_FORMAT or not isinstance(header.get("config"), dict):
        raise DatasetError(f"line 1: not a collection journal of format {JOURNAL_FORMAT}; move it away to start afresh")
    columns = header.get("columns", [])
    if not isinstance(columns, list) or not all(isinstance(c, str) for c in columns):
        raise DatasetError("line 1: the header's columns are not a list of names; move the journal away to start afresh")
    return header


def setting_differences(started: dict, now: dict) -> list[str]:
    """``'NAME: JOURNAL_VALUE in the journal, NOW_VALUE in this run'`` for each setting that differs.

    Examples
    --------
    >>> setting_differences({"step": 1.0, "seed": 0}, {"step": 0.5, "seed": 0})
    ['step: 1.0 in the journal, 0.5 in this run']
    """
    return [
        f"{key}: {started.get(key)!r} in the journal, {now.get(key)!r} in this run"
        for key in list(now) + [k for k in started if k not in now]
        if started.get(key) != now.get(key)
    ]


class Journal:
    """An open collection journal at ``path``, locked against a second collection.

    :meth:`open` creates (or opens) and locks it; :meth:`load` checks what it holds; :meth:`start`
    writes the header and :meth:`append` one row; :meth:`remove` deletes it when the dataset is
    written. The lock is released by :meth:`close` or when the process ends.

    Examples
    --------
    >>> actions = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])       # the grid, (N, 3) mm
    >>> journal = Journal.open("grid.csv.partial")
    >>> journal.start({"config": {"step": 1.0}, "metadata": {}})
    >>> journal.append(0, actions[0], [0.0, 0.0, 110.0])
    >>> journal.load({"step": 1.0}, actions).rows                   # index, action mm, tip mm
    array([[  0.,   0.,   0.,   0.,   0.,   0., 110.]])
    >>> Journal.open("grid.csv.partial")
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: grid.csv.partial: another collection into grid.csv.partial is running ...
    >>> journal.remove()
    """

    def __init__(self, path: Path, file, created: bool) -> None:
        self.path = path
        self.file = file
        self.created = created

    @classmethod
    def open(cls, path, *, out=None) -> "Journal":
        """Open and lock the journal at ``path``; DatasetError at once if another process holds it."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        created = not path.exists()
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise DatasetError(
                f"{path}: another collection into {out or path} is running (it holds this journal's lock); "
                "wait for it to end, or collect into another --out"
            ) from None
        return cls(path, os.fdopen(fd, "r+b"), created)

    def load(self, config: dict, actions: np.ndarray, *, repair: bool = False, log: Callable[[str], None] = print) -> JournalContent:
        """Check the whole journal against ``config`` and the grid ``actions`` ``(N, n)`` mm.

        A journal of other settings is refused naming each setting. A bad line is refused naming
        its line number, unless ``repair``: then, when the rows carry no robot state (a bench, a
        twin: each row independent of the others), only the bad lines are dropped (their actions
        are measured again and the journal rewritten, :meth:`rewrite`); otherwise the journal is
        truncated to its last good line. ``log`` says how many rows were dropped. A last row cut by
        a crash is dropped and measured again."""
        self.file.seek(0)
        try:
            found = parse_journal(self.file.read(), actions)
        except DatasetError as exc:
            raise DatasetError(f"{self.path}: {exc}") from None
        if found.header is not None and found.header["config"] != config:
            diffs = "; ".join(setting_differences(found.header["config"], config))
            raise DatasetError(
                f"{self.path}: journal of another collection ({diffs}); resume with the journal's settings, "
                "or move it away to start afresh"
            )
        if found.problem is not None:
            line, why = found.problem
            rows = found.tail_lines
            selective = found.state is None and found.later is not None and found.later.size
            if not repair:
                what = (f"drop the bad line only ({len(found.bad)} of them; measured again) and keep the other "
                        f"{len(found.later)} rows after it" if selective else
                        f"truncate the journal to its last good line ({line - 1}), dropping {rows} row{'s' * (rows != 1)}; "
                        "the rows dropped are measured again")
                raise DatasetError(f"{self.path}: line {line} {why}; rerun with --repair to {what}")
            if selective:
                bad = len(found.bad)
                log(f"{self.path}: line {line} {why}; repaired: {bad} bad line{'s' * (bad != 1)} of {len(found.rows) + len(found.later) + bad} "
                    f"dropped (rows {', '.join(str(k) for k in found.bad[:8])}{', ...' if bad > 8 else ''}), measured again; the "
                    f"other {len(found.later)} row{'s' * (len(found.later) != 1)} after it kept")
                self.file.seek(0, os.SEEK_END)
                return found
            log(f"{self.path}: line {line} {why}; repaired: truncated to line {line - 1}, dropped {rows} row{'s' * (rows != 1)}")
            found.later, found.bad = None, ()
        if found.problem is not None or found.cut:
            self.file.truncate(found.good_bytes)
            self.file.flush()
            os.fsync(self.file.fileno())
        self.file.seek(0, os.SEEK_END)
        return found

    def start(self, header: dict) -> None:
        """Write the header line (``header`` gets the format field) and sync it to disk."""
        self.file.seek(0)
        self.file.truncate(0)
        self.file.write(seal(json.dumps({"journal": JOURNAL_FORMAT, **header})))
        self.sync()

    def append(self, index: int, action: np.ndarray, tip: np.ndarray, state: str | None = None, extra=()) -> None:
        """Append row ``index``: ``action`` ``(n,)`` mm, ``tip`` ``(3,)`` mm, the values of the
        header's optional ``columns`` (``extra``) and the robot's ``state`` after it (a
        snapshot, or None), flushed to the OS."""
        values = [*np.asarray(action, float).tolist(), *np.asarray(tip, float).tolist(), *np.asarray(extra, float).tolist()]
        payload = ",".join([str(index), *map(repr, values)])
        if state is not None:
            payload += "|" + state
        self.file.write(seal(payload))
        self.file.flush()

    def rewrite(self, good_bytes: int, rows: np.ndarray, n: int) -> None:
        """Replace all after ``good_bytes`` with ``rows`` ``(k, 1 + n + 3 + e)`` (a repaired tail), synced."""
        self.file.truncate(good_bytes)
        self.file.seek(good_bytes)
        for row in rows:
            self.append(int(row[0]), row[1 : n + 1], row[n + 1 : n + 4], None, row[n + 4 :])
        self.sync()

    def sync(self) -> None:
        """Flush and fsync the journal (what is written survives a power cut)."""
        self.file.flush()
        os.fsync(self.file.fileno())

    def remove(self) -> None:
        """Delete the journal (its dataset is written) and release the lock."""
        self.path.unlink()
        self.close()

    def close(self) -> None:
        """Release the lock; a journal this run created and left empty is deleted."""
        if self.file.closed:
            return
        if self.created and self.path.exists() and self.path.stat().st_size == 0:
            self.path.unlink()
        self.file.close()
