"""The metadata of a CSV file in a sidecar ``FILE.meta.json``, so that the CSV itself is plain.

Every CSV that tendonlab writes with metadata (datasets, trajectories) starts with its header
row, so ``pandas.read_csv(path)`` and any spreadsheet give the documented columns; the
metadata (units, frame, rails, source, ...) and a line per column go to ``FILE.meta.json`` beside
it (``data.csv`` -> ``data.csv.meta.json``), written atomically before the CSV. Files of earlier
versions, with a ``# tendonlab...: {json}`` first line instead, are still read. Example::

    write_sidecar("data.csv", {"frame": "base"}, {"x": "tip x, mm"})
    read_sidecar("data.csv")        # {"frame": "base"}
"""

from __future__ import annotations

import json
from pathlib import Path

from tendonlab.atomic import atomic_open
from tendonlab.errors import DatasetError
from tendonlab.jsonutil import to_jsonable

__all__ = ["SIDECAR_SUFFIX", "read_sidecar", "sidecar_path", "write_sidecar"]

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


def write_sidecar(path, metadata: dict, columns: dict[str, str]) -> Path:
    """Write ``{"metadata": ..., "columns": {name: description}}`` to the sidecar of ``path``
    (atomically; an old sidecar is replaced); returns the sidecar's path.

    Examples
    --------
    >>> write_sidecar("a.csv", {"frame": "base"}, {"d1": "pull of cable 1, mm"}).name
    'a.csv.meta.json'
    >>> read_sidecar("a.csv")
    {'frame': 'base'}
    """
    side = sidecar_path(path)
    with atomic_open(side, "w") as f:
        json.dump({"metadata": metadata, "columns": columns}, f, indent=1, default=to_jsonable)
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
        content = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{side}: not a readable JSON sidecar ({exc})") from None
    if not isinstance(content, dict) or not isinstance(content.get("metadata"), dict):
        raise DatasetError(f"{side}: a sidecar is a JSON object with a 'metadata' object")
    return content["metadata"]
