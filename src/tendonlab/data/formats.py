"""Dataset files: Parquet (with metadata), CSV (tendonlab's own) and the ARM-Lab text format.

* ``parquet``: columns ``d1..dn, x, y, z`` (mm) and the optional columns; the metadata as JSON
  under the schema key ``tendonlab``.
* ``csv``: a header ``d1,...,dn,x,y,z`` and the optional columns, one row per measurement, mm;
  the metadata in the sidecar ``FILE.meta.json`` (:mod:`tendonlab.data.sidecar`), so that
  ``pandas.read_csv(FILE)`` gives exactly these columns. Read also: no header (``d1,d2,d3,x,y,z``),
  and the files of earlier versions, whose first line is ``# tendonlab: {json metadata}``.
* ``armlab``: the ARM-Lab lab's file (``../shared/data/armlab/``): no header, six columns
  ``d1,d2,d3,x,y,z``, displacements in units of 0.1 mm (integers 0..100), tips in mm in the
  motion-capture frame.

Optional columns (:data:`~tendonlab.data.validation.OPTIONAL_COLUMNS`: ``t``, ``frame``,
``home_x/y/z``, then backbone markers ``m1_x..mK_z``) follow ``x, y, z`` in Parquet and CSV; the
ARM-Lab format cannot hold them (writing a dataset that has them is refused).

The format follows ``format=`` or else the extension: ``.parquet``; ``.csv`` is tendonlab CSV,
unless it has no header and six columns, which is the ARM-Lab layout; ``.txt`` is ARM-Lab.
Writing never overwrites an existing file unless asked, and goes through a temporary file so a
crash leaves the old file or the new one, never half of one. What tendonlab writes is checked
when read back: a Parquet file by its page checksums and the SHA-256 of its values and metadata
(schema key ``tendonlab.sha256``), a CSV by the SHA-256 and row count in its sidecar.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from tendonlab.atomic import atomic_path
from tendonlab.data.lines import split_fields, text_lines
from tendonlab.data.sidecar import read_sidecar, write_sidecar
from tendonlab.data.validation import (
    MAX_CABLES,
    MAX_MARKERS,
    OPTIONAL_COLUMNS,
    DatasetError,
    describe_column,
    extra_columns,
    validate,
    validate_extra,
    validate_metadata,
)

FORMATS = ("parquet", "csv", "armlab")
#: ARM-Lab files store displacements in units of 0.1 mm: ten units per mm (divide, so 3 -> 0.3 exactly).
ARMLAB_UNITS_PER_MM = 10.0
_META_PREFIX = "# tendonlab:"


def column_names(n_cables: int) -> list[str]:
    """Dataset columns: ``d1..dn`` (mm of pull) then ``x, y, z`` (mm).

    Examples
    --------
    >>> column_names(3)
    ['d1', 'd2', 'd3', 'x', 'y', 'z']
    """
    return [f"d{i + 1}" for i in range(n_cables)] + ["x", "y", "z"]


def split_header(names, *, where: str = "dataset") -> tuple[int, list[str]]:
    """``(n_cables, optional columns)`` of a header ``d1..dn, x, y, z, [optional...]``;
    DatasetError naming ``where`` for any other (n >= 3; the optional ones as
    :func:`~tendonlab.data.validation.extra_columns` checks them, in any order).

    Examples
    --------
    >>> split_header(["d1", "d2", "d3", "x", "y", "z", "t"])
    (3, ['t'])
    >>> split_header(["d1", "d2", "x", "y", "z"], where="runs/a.csv")
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: runs/a.csv: header ['d1', 'd2', 'x', 'y', 'z'] is not d1..dn,x,y,z (n >= 3) and the optional columns
    """
    names = [str(x).strip() for x in names]
    n = 0
    while n < len(names) and names[n] == f"d{n + 1}":
        n += 1
    if n < 3 or names[n : n + 3] != ["x", "y", "z"]:
        raise DatasetError(f"{where}: header {names} is not d1..dn,x,y,z (n >= 3) and the optional columns")
    return n, extra_columns(names[n + 3 :], where=where)


def is_number(text: str) -> bool:
    """Whether a CSV field parses as a float.

    Examples
    --------
    >>> is_number("1.5e-3"), is_number("nan"), is_number("x")
    (True, True, False)
    """
    try:
        float(text)
    except ValueError:
        return False
    return True


def detect_format(path) -> str:
    """``parquet``, ``csv`` or ``armlab`` for a path (see the module docstring).

    Examples
    --------
    >>> detect_format("runs/a.parquet"), detect_format("runs/a.csv")
    ('parquet', 'csv')
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".parquet", ".pq"):
        return "parquet"
    if suffix == ".txt":
        return "armlab"
    if suffix == ".csv":
        if path.is_file():
            with open(path, "rb") as f:
                head = f.read(64 * 1024)
            # Only a guess from the first data line; the reader checks the whole file.
            for line in head.removeprefix(b"\xef\xbb\xbf").decode("utf-8", errors="replace").splitlines():
                if line.strip() and not line.startswith("#"):
                    fields = line.split(",")
                    headerless = all(is_number(x) for x in fields)
                    return "armlab" if headerless and len(fields) == 6 else "csv"
        return "csv"
    raise DatasetError(f"{path}: cannot tell the format from the extension {suffix!r}; use .parquet, .csv or --format")


#: The Parquet schema key of the SHA-256 of a dataset's values and metadata.
DIGEST_KEY = b"tendonlab.sha256"

# ----------------------------------------------------------------------------------- reading
def read_arrays(path, format: str | None = None, *, max_displacement: float | None = None) -> tuple[np.ndarray, np.ndarray, dict, dict]:
    """Read a dataset file as ``(actions (N, n) mm, tips (N, 3) mm, metadata, optional columns
    {name: (N,)})``, refusing malformed ones with the file, line and reason
    (:func:`tendonlab.data.read_dataset` wraps it in a Dataset).

    Examples
    --------
    >>> np.savetxt("tiny.csv", [[0, 0, 0, 0, 0, 110], [0, 5, 0, -8.1, -4.7, 107.1]], fmt="%g", delimiter=",", header="d1,d2,d3,x,y,z", comments="")
    >>> actions, tips, metadata, extra = read_arrays("tiny.csv")
    >>> actions.shape, tips.shape, extra
    ((2, 3), (2, 3), {})
    """
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file")
    fmt = format or detect_format(path)
    if fmt not in FORMATS:
        raise DatasetError(f"{path}: unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if fmt == "parquet":
        return _read_parquet(path, max_displacement)
    return _read_text(path, armlab=(fmt == "armlab"), max_displacement=max_displacement)


def _read_parquet(path: Path, max_displacement: float | None) -> tuple[np.ndarray, np.ndarray, dict]:
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path, page_checksum_verification=True)
    except Exception as exc:  # pyarrow raises several types for a damaged file
        raise DatasetError(f"{path}: not a readable Parquet file ({exc})") from exc
    raw = (table.schema.metadata or {}).get(b"tendonlab")
    digest = (table.schema.metadata or {}).get(DIGEST_KEY)
    try:
        metadata = json.loads(raw) if raw else {}
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: the tendonlab metadata is not valid JSON ({exc})") from None
    if not isinstance(metadata, dict):
        raise DatasetError(f"{path}: the tendonlab metadata must be a JSON object, got {type(metadata).__name__}")
    try:
        names = table.column_names
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{path}: a column name is not UTF-8 text ({exc})") from None
    shown = names if len(names) <= MAX_CABLES + 3 else [*names[:6], "...", f"({len(names)} columns)"]
    try:
        n, extras = split_header(names, where=str(path))
    except DatasetError:
        raise DatasetError(f"{path}: columns {shown} are not d1..dn,x,y,z with n >= 3 and the optional columns") from None
    if n > MAX_CABLES:
        raise DatasetError(f"{path}: {n} cables (columns d1..d{n}); at most {MAX_CABLES} are accepted")
    columns = {c: table.column(c).to_numpy(zero_copy_only=False).astype(float) for c in names}
    if digest is not None and digest != _values_digest(names, np.column_stack([columns[c] for c in names]), raw or b""):
        raise DatasetError(
            f"{path}: its values or metadata do not match the SHA-256 recorded when tendonlab wrote it (a damaged "
            "file: a flipped bit, a partial copy, an edit by another program); nothing is read"
        )
    values = np.column_stack([columns[c] for c in column_names(n)])
    extra = {c: columns[c] for c in extras}
    return _finish(path, values[:, :n], values[:, n:], metadata, max_displacement, lambda i: f"row {i}", extra)


def _read_text(path: Path, *, armlab: bool, max_displacement: float | None) -> tuple[np.ndarray, np.ndarray, dict, dict]:
    side = None if armlab else read_sidecar(path)
    metadata: dict = {}
    if side is not None:
        validate_metadata(side, where=str(path) + ".meta.json")
        metadata = dict(side)
    extras: list[str] = []
    rows: list[list[float]] = []
    lines: list[int] = []
    width = None
    max_fields = 6 if armlab else MAX_CABLES + 3 + len(OPTIONAL_COLUMNS) + 3 * MAX_MARKERS
    limit_text = "ARM-Lab files have 6" if armlab else f"at most {MAX_CABLES} cables, x,y,z and the optional columns"
    # ARM-Lab files come from the lab, not from tendonlab: a missing final newline is theirs to omit.
    for lineno, line in text_lines(path, require_newline=not armlab):
        if not line.strip():
            continue
        if line.lstrip().startswith("#"):
            text = line.lstrip()
            if text.startswith(_META_PREFIX) and not rows and side is None:  # a file of an earlier version
                metadata = _parse_metadata(path, lineno, text[len(_META_PREFIX):])
            continue
        fields = split_fields(path, lineno, line, max_fields=max_fields, limit_text=limit_text)
        if all(not x.strip() for x in fields):
            continue
        if not rows and width is None and not all(is_number(x) for x in fields):
            if armlab:
                raise DatasetError(f"{path}: line {lineno}: ARM-Lab files have no header, found {fields}")
            n, extras = split_header(fields, where=f"{path}: line {lineno}")
            _check_cable_count(path, lineno, n, metadata, "the header")
            width = len(fields)
            continue
        if width is None:
            width = len(fields)
            if armlab and width != 6:
                raise DatasetError(f"{path}: line {lineno}: {width} columns, ARM-Lab files have 6")
            if width < 6:
                raise DatasetError(f"{path}: line {lineno}: {width} columns, expected at least 6 (d1,d2,d3,x,y,z)")
            if not armlab:
                _check_headerless(path, lineno, width - 3, metadata)
        if len(fields) != width:
            raise DatasetError(f"{path}: line {lineno}: {len(fields)} columns, expected {width}")
        try:
            rows.append([float(x) for x in fields])
        except ValueError:
            bad = next(x for x in fields if not is_number(x))
            raise DatasetError(f"{path}: line {lineno}: {bad!r} is not a number") from None
        lines.append(lineno)
    if not rows:
        values = np.empty((0, width or 6))
    else:
        values = np.asarray(rows)
    n = values.shape[1] - 3 - len(extras)
    actions, tips = values[:, :n], values[:, n : n + 3]
    extra = {name: values[:, n + 3 + k] for k, name in enumerate(extras)}
    if armlab:
        actions = actions / ARMLAB_UNITS_PER_MM
        metadata = {
            "source": str(path),
            "format": "armlab",
            "frame": "tracker",
            "robot": "ARM-Lab bench",
            "structure": "structure1",
            **metadata,
        }
    metadata.setdefault("source", str(path))
    return _finish(path, actions, tips, metadata, max_displacement, lambda i: f"line {lines[i]}", extra)


def _parse_metadata(path: Path, lineno: int, text: str) -> dict:
    """The JSON object of a ``# tendonlab: {...}`` line, or a DatasetError naming the line."""
    try:
        metadata = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: line {lineno}: metadata is not valid JSON ({exc})") from exc
    if not isinstance(metadata, dict):
        raise DatasetError(f"{path}: line {lineno}: metadata must be a JSON object, got {type(metadata).__name__}")
    validate_metadata(metadata, where=f"{path}: line {lineno}")
    return metadata


def _check_cable_count(path: Path, lineno: int, n: int, metadata: dict, what: str) -> None:
    """Refuse ``n`` cables (read from ``what``) above :data:`MAX_CABLES` or unlike the metadata's."""
    if n > MAX_CABLES:
        raise DatasetError(f"{path}: line {lineno}: {what} gives {n} cables; at most {MAX_CABLES} are accepted")
    declared = metadata.get("n_cables")
    if declared is not None and declared != n:
        raise DatasetError(f"{path}: line {lineno}: {what} gives {n} cables, the metadata says n_cables = {declared!r}")


def _check_headerless(path: Path, lineno: int, n: int, metadata: dict) -> None:
    """A headerless CSV holds 3 cables unless its metadata line declares ``n_cables``."""
    if "n_cables" in metadata:
        _check_cable_count(path, lineno, n, metadata, "the first row")
    elif n != 3:
        raise DatasetError(
            f"{path}: line {lineno}: {n + 3} columns without a header; a headerless dataset holds 3 cables "
            "(6 columns d1,d2,d3,x,y,z): add a header d1..dn,x,y,z (at most "
            f"{MAX_CABLES} cables) or n_cables in a '# tendonlab:' metadata line"
        )


def _finish(path, actions, tips, metadata, max_displacement, line_of, extra) -> tuple[np.ndarray, np.ndarray, dict, dict]:
    if max_displacement is not None:
        metadata["max_displacement"] = max_displacement
    metadata.setdefault("max_displacement", 10.0)
    validate_metadata(metadata, n_cables=actions.shape[1] if actions.ndim == 2 else None, where=str(path))
    limit = float(metadata["max_displacement"])
    # Validate here with the file's line numbers; the Dataset constructor checks again cheaply.
    validate(actions, tips, max_displacement=limit, where=str(path), line_of=line_of)
    validate_extra(extra, actions.shape[0], where=str(path), line_of=line_of)
    return actions, tips, metadata, extra


# ----------------------------------------------------------------------------------- writing
def write_dataset(dataset, path, format: str | None = None, *, overwrite: bool = False) -> None:
    """Write ``dataset`` to ``path``; refuses to replace an existing file unless ``overwrite``.

    Examples
    --------
    >>> from tendonlab.data import Dataset
    >>> data = Dataset([[0.0, 0.0, 0.0], [0.0, 5.0, 0.0]], [[0.0, 0.0, 110.0], [-8.1, -4.7, 107.1]])
    >>> write_dataset(data, "two.csv")
    >>> open("two.csv").read().splitlines()[-1]
    '0.0,5.0,0.0,-8.1,-4.7,107.1'
    >>> write_dataset(data, "two.csv")
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: two.csv: exists already; not overwriting a dataset (choose another path or pass overwrite)
    """
    path = Path(path)
    fmt = format or format_for_writing(path)
    if path.exists() and not overwrite:
        raise DatasetError(f"{path}: exists already; not overwriting a dataset (choose another path or pass overwrite)")
    if fmt not in FORMATS:
        raise DatasetError(f"{path}: unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if fmt == "armlab" and dataset.extra:
        raise DatasetError(
            f"{path}: the ARM-Lab format holds d1,d2,d3,x,y,z only; this dataset also has {', '.join(dataset.extra)} "
            "(write .csv or .parquet to keep them)"
        )
    with atomic_path(path) as tmp:
        if fmt == "csv":
            # The whole CSV, then its sidecar naming its digest, then the CSV's rename: a failure
            # before leaves the old pair; a crash between the renames leaves a pair that is refused.
            _write_csv(dataset, tmp, path)
        else:
            {"parquet": _write_parquet, "armlab": _write_armlab}[fmt](dataset, tmp)


def format_for_writing(path) -> str:
    """The format a new dataset at ``path`` is written in, by extension only (a new ``.csv`` is
    tendonlab CSV, ARM-Lab files are written as ``.txt``); raises DatasetError for another one.

    Examples
    --------
    >>> format_for_writing("a.parquet"), format_for_writing("a.csv"), format_for_writing("a.txt")
    ('parquet', 'csv', 'armlab')
    >>> format_for_writing("a.xlsx")
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: a.xlsx: cannot tell the format from the extension '.xlsx'; use .parquet, .csv or .txt
    """
    path = Path(path)
    suffix = path.suffix.lower()
    formats = {".parquet": "parquet", ".pq": "parquet", ".csv": "csv", ".txt": "armlab"}
    if suffix not in formats:
        raise DatasetError(f"{path}: cannot tell the format from the extension {suffix!r}; use .parquet, .csv or .txt")
    return formats[suffix]


def _write_parquet(dataset, path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    names = column_names(dataset.n_cables)
    values = np.column_stack([dataset.actions, dataset.tips])
    table = pa.table({**{name: values[:, i] for i, name in enumerate(names)}, **dataset.extra})
    raw = json.dumps(dataset.metadata).encode()
    matrix = np.column_stack([values, *dataset.extra.values()]) if dataset.extra else values
    table = table.replace_schema_metadata({b"tendonlab": raw, DIGEST_KEY: _values_digest(table.column_names, matrix, raw)})
    pq.write_table(table, path, write_page_checksum=True)  # every data page checked on read too


def _values_digest(names, matrix: np.ndarray, raw_metadata: bytes) -> bytes:
    """SHA-256 (hex, bytes) of the column names, the values as float64 and the metadata's JSON
    bytes: a Parquet dataset's own check, besides its page checksums."""
    h = hashlib.sha256(json.dumps(list(names)).encode())
    h.update(np.ascontiguousarray(matrix, dtype=np.float64).tobytes())
    h.update(b"\0" + raw_metadata)
    return h.hexdigest().encode()


def _write_csv(dataset, path: Path, final: Path) -> None:
    names = column_names(dataset.n_cables) + list(dataset.extra)
    with open(path, "w", newline="") as f:
        f.write(",".join(names) + "\n")
        for row in np.column_stack([dataset.actions, dataset.tips, *dataset.extra.values()]):
            f.write(",".join(repr(float(v)) for v in row) + "\n")
        f.flush()
        os.fsync(f.fileno())
    write_sidecar(final, dataset.metadata, {name: describe_column(name) for name in names}, data=path, rows=len(dataset))


def _write_armlab(dataset, path: Path) -> None:
    if dataset.n_cables != 3:
        raise DatasetError(f"{path}: the ARM-Lab format holds 3 cables, this dataset has {dataset.n_cables}")
    units = dataset.actions * ARMLAB_UNITS_PER_MM
    steps = np.round(units)
    off = np.abs(units - steps) > 1e-6
    if off.any():
        i, j = np.argwhere(off)[0]
        raise DatasetError(
            f"{path}: row {i}: d{j + 1} = {dataset.actions[i, j]!r} mm is not a multiple of 0.1 mm, "
            "which the ARM-Lab format cannot hold"
        )
    with open(path, "w", newline="") as f:
        for a, t in zip(steps.astype(int), dataset.tips):
            f.write(f"{a[0]},{a[1]},{a[2]},{t[0]:.10g},{t[1]:.10g},{t[2]:.10g}\n")
