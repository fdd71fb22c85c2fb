"""Files that appear whole or not at all, and run folders that say when they are complete.

Every file tendonlab writes goes through :func:`atomic_path`: the content is written to
``.NAME.tmp-PID`` in the same folder, flushed to disk (fsync), then renamed over ``NAME`` (a
rename within one folder is atomic), and the folder entry is synced too. A crash leaves the old
file or the new one, never half of one; the temporary file a killed process leaves behind is
removed by the next write into that folder (:func:`clean_stale`), once its process is gone.

A run folder (``follow --out DIR``, a training run, an agent) carries a file :data:`COMPLETE`,
written last, that lists the folder's files with their sizes and SHA-256. :func:`begin_run`
removes it before a folder is (re)written, :func:`mark_complete` writes it, and
:func:`check_complete` tells a reader whether the folder is whole.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
from collections.abc import Iterator
from pathlib import Path

#: The marker file of a complete run folder, written last.
COMPLETE = "complete"
_TMP = re.compile(r"^\.(?P<name>.+)\.tmp-(?P<pid>\d+)$")


def temp_path(path) -> Path:
    """The temporary file ``.NAME.tmp-PID`` beside ``path`` that this process writes first.

    Examples
    --------
    >>> temp_path("out/run.csv").name.startswith(".run.csv.tmp-")
    True
    """
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # a process of another user: alive
        return True
    except OverflowError:
        return False
    return True


def clean_stale(folder) -> list[Path]:
    """Remove the ``.NAME.tmp-PID`` files in ``folder`` whose process ``PID`` has ended; returns
    the removed paths. Files of running processes (this one included) are left alone.

    Examples
    --------
    >>> import os
    >>> _ = write_text(".a.txt.tmp-999999999", "left by a killed writer")
    >>> [p.name for p in clean_stale(".")]
    ['.a.txt.tmp-999999999']
    >>> os.path.exists(".a.txt.tmp-999999999")
    False
    """
    folder = Path(folder)
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    for entry in folder.iterdir():
        m = _TMP.match(entry.name)
        if m and entry.is_file() and not _alive(int(m["pid"])):
            with contextlib.suppress(FileNotFoundError):
                entry.unlink()
                removed.append(entry)
    return removed


def process_umask() -> int:
    """The process's file-mode creation mask (e.g. ``0o022``), read without changing it where
    the system tells it (Linux ``/proc``); elsewhere set and restored at once.

    Examples
    --------
    >>> 0 <= process_umask() <= 0o777
    True
    """
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _fsync_folder(folder: Path) -> None:
    with contextlib.suppress(OSError):  # not every file system lets a folder be opened
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_path(path) -> Iterator[Path]:
    """``with atomic_path(p) as tmp:`` write the whole file to ``tmp``; on leaving the block it is
    synced and renamed to ``p``. On an exception the temporary file is removed and ``p`` is left
    as it was. Creates the folder and cleans stale temporary files in it first. The file gets the
    mode a plain ``open()`` would give it (``0o666`` less the process umask), whatever the
    writer used for the temporary file (some create it ``0o600``).

    Examples
    --------
    >>> with atomic_path("table.csv") as tmp:
    ...     _ = tmp.write_text("a,b")
    >>> open("table.csv").read()
    'a,b'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(path.parent)
    tmp = temp_path(path)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~process_umask())
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    _fsync_folder(path.parent)


@contextlib.contextmanager
def atomic_open(path, mode: str = "w", **kwargs) -> Iterator:
    """``open()`` for writing a whole file atomically (see :func:`atomic_path`); ``mode`` is
    ``"w"`` or ``"wb"``, ``kwargs`` go to :func:`open` (``newline=""``, ``encoding``).

    Examples
    --------
    >>> with atomic_open("notes.txt") as f:
    ...     _ = f.write("whole or nothing")
    >>> open("notes.txt").read()
    'whole or nothing'
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode {mode!r} is not 'w' or 'wb'")
    if mode == "w":
        kwargs.setdefault("encoding", "utf-8")
    with atomic_path(path) as tmp, open(tmp, mode, **kwargs) as f:
        yield f


def write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path.

    Examples
    --------
    >>> write_text("hello.txt", "hello").name
    'hello.txt'
    >>> open("hello.txt").read()
    'hello'
    """
    with atomic_open(path, "w") as f:
        f.write(text)
    return Path(path)


def write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path.

    Examples
    --------
    >>> write_bytes("data.bin", bytes([1, 2, 3])).stat().st_size
    3
    """
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def file_sha256(path) -> str:
    """The SHA-256 (hex) of a file's bytes.

    Examples
    --------
    >>> _ = write_bytes("abc.bin", b"abc")
    >>> file_sha256("abc.bin")[:16]
    'ba7816bf8f01cfea'
    """
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


# ----------------------------------------------------------------------------- run folders
def begin_run(folder) -> Path:
    """Create ``folder`` (if needed) and remove its :data:`COMPLETE` marker: from here until
    :func:`mark_complete`, readers see the folder as incomplete.

    Examples
    --------
    >>> folder = begin_run("run1")
    >>> _ = write_text(folder / "result.json", "{}")
    >>> check_complete(folder)
    "run1: no 'complete' marker: the folder was not written to the end"
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with contextlib.suppress(FileNotFoundError):
        (folder / COMPLETE).unlink()
    _fsync_folder(folder)
    clean_stale(folder)
    return folder


def mark_complete(folder, files) -> Path:
    """Write the :data:`COMPLETE` marker of ``folder`` last: JSON ``{"files": {name: {"bytes",
    "sha256"}}}`` for the file names ``files`` (relative to ``folder``).

    Examples
    --------
    >>> folder = begin_run("run2")
    >>> _ = write_text(folder / "result.json", "{}")
    >>> _ = mark_complete(folder, ["result.json"])
    >>> check_complete(folder) is None
    True
    """
    folder = Path(folder)
    listing = {}
    for name in files:
        p = folder / name
        listing[str(name)] = {"bytes": p.stat().st_size, "sha256": file_sha256(p)}
    return write_text(folder / COMPLETE, json.dumps({"files": listing}, indent=2) + "\n")


def check_complete(folder) -> str | None:
    """None if ``folder`` carries a :data:`COMPLETE` marker whose files are there with their
    sizes and SHA-256; otherwise the reason, in words (no marker, a file missing or changed).

    Examples
    --------
    >>> folder = begin_run("run3")
    >>> _ = write_text(folder / "result.json", "{}")
    >>> _ = mark_complete(folder, ["result.json"])
    >>> print(check_complete(folder))
    None
    >>> _ = write_text(folder / "result.json", '{"changed": 1}')
    >>> check_complete(folder)
    'run3: result.json differs from the size or SHA-256 recorded when the folder was written'
    """
    folder = Path(folder)
    marker = folder / COMPLETE
    if not marker.is_file():
        return f"{folder}: no '{COMPLETE}' marker: the folder was not written to the end"
    try:
        listing = json.loads(marker.read_text(encoding="utf-8"))["files"]
        items = list(listing.items())
    except (ValueError, KeyError, TypeError, AttributeError):
        return f"{marker}: not a readable completion marker"
    for name, want in items:
        p = folder / name
        if not p.is_file():
            return f"{folder}: {name} is listed in '{COMPLETE}' but missing"
        if not isinstance(want, dict) or p.stat().st_size != want.get("bytes") or file_sha256(p) != want.get("sha256"):
            return f"{folder}: {name} differs from the size or SHA-256 recorded when the folder was written"
    return None
