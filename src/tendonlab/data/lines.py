"""The lines of a text file that tendonlab reads (datasets, tables, trajectories), checked once.

* UTF-8 (ASCII included); a UTF-8 byte-order mark at the start is skipped. Other bytes are
  refused naming the file, the line and the byte.
* A file tendonlab writes ends with a newline, so a last line without one is refused as a
  truncated file (``require_newline``).
* Read in chunks with a byte cap: a line over :data:`MAX_LINE_BYTES` (``/dev/zero``, a sparse
  file) or a file over :data:`MAX_TEXT_BYTES` is refused as soon as it is seen, before it fills
  the memory.
* :func:`split_fields` splits one line into CSV fields, refusing more than ``max_fields`` fields
  (before splitting) and fields over :data:`FIELD_LIMIT` characters, naming the file and line.
"""

from __future__ import annotations

import csv
from pathlib import Path

from tendonlab.errors import DatasetError

__all__ = ["FIELD_LIMIT", "MAX_LINE_BYTES", "MAX_TEXT_BYTES", "split_fields", "text_lines"]

#: The longest CSV field accepted, characters (the ``csv`` module's limit: 128 KiB).
FIELD_LIMIT = 128 * 1024
#: The longest line a text file may have (1 MiB: a row of every optional column is under 1 KiB).
MAX_LINE_BYTES = 1 << 20
#: The largest text file read (256 MiB, about 2.5 million dataset rows); larger data belongs in Parquet.
MAX_TEXT_BYTES = 256 << 20
_BOM = b"\xef\xbb\xbf"


def text_lines(path, *, require_newline: bool = True) -> list[tuple[int, str]]:
    """``[(line number (1-based), text without its line end), ...]`` of the file at ``path``.

    Raises :class:`~tendonlab.errors.DatasetError` for a byte that is not UTF-8 (naming the line
    and the byte) and, with ``require_newline``, for a last line that does not end with one.

    Examples
    --------
    >>> with open("two.txt", "w") as f:
    ...     print("a,b", file=f)
    ...     print("1,2", file=f)
    >>> text_lines("two.txt")
    [(1, 'a,b'), (2, '1,2')]
    >>> with open("cut.txt", "w") as f:
    ...     print("a,b", file=f)
    ...     _ = f.write("1,")
    >>> text_lines("cut.txt")
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: cut.txt: line 2: the last line '1,' ends without a newline; the file looks truncated (every line tendonlab writes ends with one)
    """
    path = Path(path)
    try:
        data = _read_capped(path)
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    if data.startswith(_BOM):
        data = data[len(_BOM):]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        column = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise DatasetError(
            f"{path}: line {line}: byte 0x{data[exc.start]:02x} at column {column} is not UTF-8 text "
            "(tendonlab reads UTF-8 or ASCII files)"
        ) from None
    lines = text.split("\n")
    tail = lines.pop()  # after the last newline: "" for a complete file
    if tail.strip() and require_newline:
        shown = tail if len(tail) <= 40 else tail[:40] + "..."
        raise DatasetError(
            f"{path}: line {len(lines) + 1}: the last line {shown!r} ends without a newline; the file looks "
            "truncated (every line tendonlab writes ends with one)"
        )
    if tail.strip():
        lines.append(tail)
    return [(i, line[:-1] if line.endswith("\r") else line) for i, line in enumerate(lines, start=1)]


def _read_capped(path: Path) -> bytes:
    """The file's bytes, read 1 MiB at a time; DatasetError at the first line over
    :data:`MAX_LINE_BYTES` or once the file passes :data:`MAX_TEXT_BYTES`."""
    chunks, total, since_newline = [], 0, 0
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            total += len(chunk)
            last = chunk.rfind(b"\n")
            since_newline = since_newline + len(chunk) if last < 0 else len(chunk) - last - 1
            if since_newline > MAX_LINE_BYTES or (last >= 0 and chunk.find(b"\n") > MAX_LINE_BYTES):
                line = sum(c.count(b"\n") for c in chunks) + chunk.count(b"\n") + 1
                raise DatasetError(f"{path}: line {line} is longer than {MAX_LINE_BYTES >> 20} MiB without a line end: not a "
                                   "text dataset or table (no row of one is that long)")
            if total > MAX_TEXT_BYTES:
                raise DatasetError(f"{path}: larger than {MAX_TEXT_BYTES >> 20} MiB: too large for a text file here; "
                                   "write such a dataset as .parquet")
            chunks.append(chunk)
    return b"".join(chunks)


def split_fields(path, lineno: int, line: str, *, max_fields: int, limit_text: str = "") -> list[str]:
    """The CSV fields of one ``line`` (number ``lineno`` of ``path``).

    Refuses more than ``max_fields`` fields (counted before splitting, so a line of millions of
    fields costs nothing; ``limit_text`` says where the limit comes from) and a field longer than
    :data:`FIELD_LIMIT` characters.

    Examples
    --------
    >>> split_fields("a.csv", 2, "0,5,0", max_fields=6)
    ['0', '5', '0']
    >>> split_fields("a.csv", 2, "0,5,0,1,2,3,4", max_fields=6, limit_text="three cables and x, y, z")
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: a.csv: line 2: 7 columns, at most 6 are accepted (three cables and x, y, z)
    """
    count = line.count(",") + 1
    if count > max_fields:
        why = f" ({limit_text})" if limit_text else ""
        raise DatasetError(f"{path}: line {lineno}: {count} columns, at most {max_fields} are accepted{why}")
    if len(line) > FIELD_LIMIT and any(len(field) > FIELD_LIMIT for field in line.split(",")):
        raise DatasetError(
            f"{path}: line {lineno}: a field of more than {FIELD_LIMIT} characters (128 KiB); "
            "no number or column name is that long"
        )
    try:
        return next(csv.reader([line]), [])
    except csv.Error as exc:
        raise DatasetError(f"{path}: line {lineno}: not a CSV line ({exc})") from None
