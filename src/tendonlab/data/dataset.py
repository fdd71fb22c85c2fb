"""A Dataset: rows of (cable displacements mm, tip position mm) with metadata.

Metadata keys (all strings or numbers, kept through every format that can hold them):
``robot``, ``structure``, ``units`` (always ``"mm"``), ``frame`` (``"base"`` or ``"tracker"``),
``source``, ``created`` (ISO 8601, UTC), ``n_cables``, ``max_displacement``; more are allowed.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from datetime import datetime, timezone

import numpy as np


class DatasetError(ValueError):
    """A dataset (or a file holding one) that breaks the rules: names the file, line and reason."""


def now_iso() -> str:
    return datetime.now(timezone.utc).replace(microsecond=0).isoformat()


@dataclass
class Dataset:
    """``actions`` ``(N, n_cables)`` mm, ``tips`` ``(N, 3)`` mm, ``metadata`` dict.

    Construction validates: shapes, finite values, displacements on ``0..max_displacement``
    (from the metadata, default 10 mm) and no action twice. ``where`` names the origin in
    errors (a file); ``line_of(i)`` maps row ``i`` to a line there.
    """

    actions: np.ndarray
    tips: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.actions = np.asarray(self.actions, dtype=float)
        self.tips = np.asarray(self.tips, dtype=float)
        meta = {"units": "mm", "frame": "base", "created": now_iso()}
        meta.update(self.metadata)
        if self.actions.ndim == 2:
            meta.setdefault("n_cables", int(self.actions.shape[1]))
        meta.setdefault("max_displacement", 10.0)
        self.metadata = meta
        validate(self.actions, self.tips, max_displacement=float(meta["max_displacement"]))

    # ------------------------------------------------------------------------ basics
    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def n_cables(self) -> int:
        return int(self.actions.shape[1])

    def fingerprint(self) -> str:
        """SHA-256 of the rows (not the metadata): identifies the data a model was trained on."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.actions, dtype="<f8").tobytes())
        h.update(np.ascontiguousarray(self.tips, dtype="<f8").tobytes())
        return h.hexdigest()

    def subset(self, index) -> "Dataset":
        """The rows at ``index`` (indices or a boolean mask), same metadata."""
        return Dataset(self.actions[index], self.tips[index], dict(self.metadata))

    def split(self, fraction: float, seed: int | np.random.Generator = 0) -> tuple["Dataset", "Dataset"]:
        """A seeded random split: ``(first, rest)`` with ``round(fraction * N)`` rows in ``first``."""
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"fraction must be in (0, 1), got {fraction}")
        order = np.random.default_rng(seed).permutation(len(self))
        k = int(round(fraction * len(self)))
        return self.subset(np.sort(order[:k])), self.subset(np.sort(order[k:]))

    def summary(self) -> dict:
        """Row count, ranges and metadata, as ``tendonlab dataset info`` prints it."""
        return {
            "rows": len(self),
            "n_cables": self.n_cables,
            "fingerprint": self.fingerprint(),
            "actions_min_mm": self.actions.min(axis=0).round(4).tolist() if len(self) else [],
            "actions_max_mm": self.actions.max(axis=0).round(4).tolist() if len(self) else [],
            "tips_min_mm": self.tips.min(axis=0).round(4).tolist() if len(self) else [],
            "tips_max_mm": self.tips.max(axis=0).round(4).tolist() if len(self) else [],
            "metadata": self.metadata,
        }

    # -------------------------------------------------------------------------- files
    @classmethod
    def load(cls, path, format: str | None = None, **kwargs) -> "Dataset":
        from tendonlab.data.formats import read_dataset

        return read_dataset(path, format=format, **kwargs)

    def save(self, path, format: str | None = None, *, overwrite: bool = False) -> None:
        from tendonlab.data.formats import write_dataset

        write_dataset(self, path, format=format, overwrite=overwrite)


def validate(
    actions: np.ndarray,
    tips: np.ndarray,
    *,
    max_displacement: float = 10.0,
    where: str = "dataset",
    line_of=lambda i: f"row {i}",
) -> None:
    """Raise :class:`DatasetError` for the first broken rule, naming ``where`` and the line."""
    if actions.ndim != 2 or actions.shape[1] < 3:
        raise DatasetError(f"{where}: actions must be (N, n_cables >= 3), got shape {actions.shape}")
    if tips.ndim != 2 or tips.shape[1] != 3 or tips.shape[0] != actions.shape[0]:
        raise DatasetError(f"{where}: tips must be (N, 3) with N = {actions.shape[0]}, got shape {tips.shape}")
    for name, values in (("displacement", actions), ("tip coordinate", tips)):
        bad = ~np.isfinite(values)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise DatasetError(f"{where}: {line_of(i)}: {name} in column {j + 1} is not a number ({values[i, j]})")
    low = actions < 0
    if low.any():
        i, j = np.argwhere(low)[0]
        raise DatasetError(f"{where}: {line_of(i)}: displacement d{j + 1} = {actions[i, j]:g} mm is negative")
    high = actions > max_displacement + 1e-9
    if high.any():
        i, j = np.argwhere(high)[0]
        raise DatasetError(
            f"{where}: {line_of(i)}: displacement d{j + 1} = {actions[i, j]:g} mm is above the "
            f"maximum {max_displacement:g} mm"
        )
    if actions.shape[0] > 1:
        # Round to a micrometre so that 0.1 + 0.2 and 0.3 count as the same action.
        key = np.round(actions, 6)
        order = np.lexsort(key.T[::-1])
        same = (key[order[1:]] == key[order[:-1]]).all(axis=1)
        if same.any():
            pairs = np.sort(np.stack([order[:-1][same], order[1:][same]], axis=1), axis=1)
            a, b = (int(v) for v in pairs[np.argmin(pairs[:, 1])])  # the repeat met first in the file
            raise DatasetError(
                f"{where}: {line_of(b)}: action {actions[b].tolist()} repeats the action of {line_of(a)}"
            )
