"""The metadata of a CSV file in a sidecar ``FILE.meta.json``, so that the CSV itself is plain.

Every CSV that tendonlab writes with metadata (datasets, trajectories) starts with its header
row, so ``pandas.read_csv(path)`` and any spreadsheet give the documented columns; the
metadata (units, frame, rails, source, ...) and a line per column go to ``FILE.meta.json`` beside
it (``data.csv`` -> ``data.csv.meta.json``). The sidecar also names the SHA-256 of the CSV's bytes
with its metadata, and its row count: the writer writes the whole CSV first, then the sidecar,
then renames the CSV into place, and the reader refuses a pair that does not match (a write cut
short between the two, an edit, a flipped bit), so a file never reads back under another file's
metadata. Files of earlier versions, with a ``# tendonlab...: {json}`` first line instead, are
still read. Example::

    write_sidecar("data.csv", {"frame": "base"}, {"x": "tip x, mm"}, data="data.csv.tmp", rows=2)
    read_sidecar("data.csv")        # {"frame": "base"}, once data.csv holds those bytes
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from tendonlab.atomic import atomic_open
from tendonlab.errors import DatasetError
from tendonlab.jsonutil import to_jsonable
from tendonlab.reading import read_capped

__all__ = ["SIDECAR_SUFFIX", "data_digest", "read_sidecar", "sidecar_path", "write_sidecar"]

SIDECAR_SUFFIX = ".meta.json"


def sidecar_path(path) -> Path:
    """The sidecar of ``path``: ``FILE.meta.json`` beside it (``runs/a.csv`` -> ``runs/a.csv.meta.json``).

    Examples
    --------
    >>> sidecar_path("runs/a.csv").as_posix()
    'runs/a.csv.meta.json'
    """
    path = Path(path)
    return path.with_name(path.name + SIDECAR_SUFFIX)


def data_digest(data, metadata: dict) -> str:
    """The SHA-256 (hex) of the file ``data``'s bytes followed by ``metadata`` as canonical JSON:
    what a sidecar records, so that a change to either is found.

    Examples
    --------
    >>> _ = Path("d.csv").write_text("x,y,z\\n1,2,3\\n")
    >>> data_digest("d.csv", {"frame": "base"}) == data_digest("d.csv", {"frame": "tracker"})
    False
    """
    h = hashlib.sha256()
    with open(data, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    h.update(b"\0" + json.dumps(metadata, sort_keys=True, default=to_jsonable).encode())
    return h.hexdigest()


def write_sidecar(path, metadata: dict, columns: dict[str, str], *, data=None, rows: int | None = None) -> Path:
    """Write ``{"metadata": ..., "columns": {name: description}}`` to the sidecar of ``path``
    (atomically; an old sidecar is replaced); returns the sidecar's path. ``data``: the file
    whose bytes ``path`` will hold (its temporary file, written in full): its
    :func:`data_digest` and ``rows`` are recorded, and :func:`read_sidecar` checks them.

    Examples
    --------
    >>> write_sidecar("a.csv", {"frame": "base"}, {"d1": "pull of cable 1, mm"}).name
    'a.csv.meta.json'
    >>> read_sidecar("a.csv")
    {'frame': 'base'}
    """
    side = sidecar_path(path)
    metadata = json.loads(json.dumps(metadata, default=to_jsonable))  # as a reader will see it
    content = {"metadata": metadata, "columns": columns}
    if data is not None:
        content["data"] = {"sha256": data_digest(data, metadata), "rows": rows}
    with atomic_open(side, "w") as f:
        json.dump(content, f, indent=1, default=to_jsonable)
        f.write("\n")
    return side


def read_sidecar(path) -> dict | None:
    """The metadata in the sidecar of ``path``, or None without one; DatasetError naming the
    sidecar for one that is not a JSON object with a ``metadata`` object.

    Examples
    --------
    >>> print(read_sidecar("nothing.csv"))
    None
    >>> _ = write_sidecar("a.csv", {"frame": "tracker"}, {})
    >>> read_sidecar("a.csv")
    {'frame': 'tracker'}
    """
    side = sidecar_path(path)
    if not side.exists():
        return None
    try:
        content = json.loads(read_capped(side, what="sidecar", error=DatasetError).decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{side}: not a readable JSON sidecar ({exc})") from None
    if not isinstance(content, dict) or not isinstance(content.get("metadata"), dict):
        raise DatasetError(f"{side}: a sidecar is a JSON object with a 'metadata' object")
    recorded = content.get("data")
    if recorded is not None:
        if not isinstance(recorded, dict) or not isinstance(recorded.get("sha256"), str):
            raise DatasetError(f"{side}: its 'data' field must be an object with the file's 'sha256'")
        if Path(path).exists() and data_digest(path, content["metadata"]) != recorded["sha256"]:
            rows = recorded.get("rows")
            raise DatasetError(
                f"{path}: does not match its sidecar {side.name} (SHA-256 of the file and its metadata differ"
                + (f"; it recorded {rows} row{'' if rows == 1 else 's'}" if isinstance(rows, int) else "") + "): one of them changed after "
                "tendonlab wrote them (an edit, another program, a write cut short, a damaged disk). Nothing is read; "
                "if the change is yours, remove the sidecar's \"data\" field to accept the pair as it is"
            )
    return content["metadata"]
