"""A Dataset: rows of (cable displacements mm, tip position mm) with metadata.

Metadata keys (all strings or numbers, kept through every format that can hold them):
``robot``, ``structure``, ``units`` (always ``"mm"``), ``frame`` (``"base"`` or ``"tracker"``),
``source``, ``created`` (ISO 8601, UTC: when the rows were collected, kept from the file that
says it, absent where none does), ``n_cables``, ``max_displacement``; more are allowed.

Optional columns per row (``extra``; :data:`~tendonlab.data.validation.OPTIONAL_COLUMNS`): ``t``
(s since the start of the collection), ``frame`` (tracker frame number), ``home_x/y/z`` (the tip
measured at home before the move, mm) and backbone markers ``m1_x..mK_z`` (mm, NaN where
occluded). :meth:`Dataset.to_pandas` / :meth:`Dataset.from_pandas` convert to and from a
``pandas.DataFrame`` (the ``pandas`` extra).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from tendonlab.data.formats import column_names, read_arrays, split_header, write_dataset
from tendonlab.data.validation import DatasetError, extra_columns, validate, validate_extra, validate_metadata
from tendonlab.extras import require
from tendonlab.rails import Rails


@dataclass
class Dataset:
    """``actions`` ``(N, n_cables)`` mm, ``tips`` ``(N, 3)`` mm, ``metadata`` dict, ``extra`` the
    optional columns ``{name: (N,)}`` (see the module docstring), kept in their documented order.

    Construction validates: the metadata (``max_displacement`` finite and > 0, ``n_cables`` the
    column count, ``frame`` ``"base"`` or ``"tracker"``), shapes, finite values, displacements on
    ``0..max_displacement`` (from the metadata, default 10 mm) and no action twice. ``where`` names the origin in
    errors (a file); ``line_of(i)`` maps row ``i`` to a line there.

    Example::

        import numpy as np
        actions = np.array([[0.0, 1.0, 2.0], [0.0, 2.0, 1.0]])
        data = Dataset(actions, ConstantCurvature().forward(actions), {"frame": "base"})
        data.save("two.parquet")                         # refuses to overwrite without overwrite=True
        Dataset.load("two.parquet").summary()
    """

    actions: np.ndarray
    tips: np.ndarray
    metadata: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.actions = np.asarray(self.actions, dtype=float)
        self.tips = np.asarray(self.tips, dtype=float)
        if not isinstance(self.metadata, dict):
            raise DatasetError(f"dataset: metadata must be a mapping of names to values, got {type(self.metadata).__name__}")
        meta = {"units": "mm", "frame": "base"}  # ``created`` only where the maker or the file says when
        meta.update(self.metadata)
        if self.actions.ndim == 2:
            meta.setdefault("n_cables", int(self.actions.shape[1]))
        meta.setdefault("max_displacement", 10.0)
        validate_metadata(meta, n_cables=int(self.actions.shape[1]) if self.actions.ndim == 2 else None)
        self.metadata = meta
        validate(self.actions, self.tips, max_displacement=float(meta["max_displacement"]))
        if not isinstance(self.extra, dict):
            raise DatasetError(f"dataset: extra must be a mapping of column names to (N,) arrays, got {type(self.extra).__name__}")
        extra = {name: np.asarray(self.extra[name], dtype=float) for name in extra_columns(self.extra)}
        validate_extra(extra, len(self))
        self.extra = extra

    # ------------------------------------------------------------------------ basics
    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def n_cables(self) -> int:
        """Number of cables (columns of :attr:`actions`)."""
        return int(self.actions.shape[1])

    @property
    def rails(self) -> Rails:
        """The rails the rows were collected on: ``n_cables`` cables, ``0..max_displacement`` mm."""
        return Rails(self.n_cables, float(self.metadata["max_displacement"]))

    @property
    def frame(self) -> str:
        """The frame of :attr:`tips`: ``"base"`` (a model or simulation) or ``"tracker"`` (measured)."""
        return str(self.metadata["frame"])

    @property
    def t(self) -> np.ndarray | None:
        """``(N,)`` s since the start of the collection, or None without the column."""
        return self.extra.get("t")

    @property
    def frames(self) -> np.ndarray | None:
        """``(N,)`` tracker frame numbers (int64), or None without the column."""
        return self.extra["frame"].astype(np.int64) if "frame" in self.extra else None

    @property
    def home_tips(self) -> np.ndarray | None:
        """``(N, 3)`` mm: the tip measured at home before each move, or None without the columns."""
        if "home_x" not in self.extra:
            return None
        return np.column_stack([self.extra[f"home_{a}"] for a in "xyz"])

    @property
    def markers(self) -> np.ndarray | None:
        """``(N, K, 3)`` mm: the backbone markers after each move (NaN: occluded), or None."""
        k = sum(1 for name in self.extra if name.endswith("_x") and name.startswith("m"))
        if not k:
            return None
        return np.stack([np.column_stack([self.extra[f"m{i}_{a}"] for a in "xyz"]) for i in range(1, k + 1)], axis=1)

    def fingerprint(self) -> str:
        """SHA-256 of the rows (not the metadata): identifies the data a model was trained on."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.actions, dtype="<f8").tobytes())
        h.update(np.ascontiguousarray(self.tips, dtype="<f8").tobytes())
        return h.hexdigest()

    def subset(self, index) -> "Dataset":
        """The rows at ``index`` (indices or a boolean mask), same metadata."""
        return Dataset(self.actions[index], self.tips[index], dict(self.metadata), {k: v[index] for k, v in self.extra.items()})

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
            "optional_columns": list(self.extra),
            "metadata": self.metadata,
        }

    # ------------------------------------------------------------------------- pandas
    def to_pandas(self):
        """A ``pandas.DataFrame`` with the file columns (``d1..dn, x, y, z`` mm, then the optional
        ones) and the metadata in ``df.attrs["tendonlab"]``. Needs pandas (``pip install
        tendonlab[pandas]``). Example: ``Dataset.from_pandas(ds.to_pandas())`` equals ``ds``."""
        pd = require("pandas", "Dataset.to_pandas")

        values = {name: self.actions[:, i] for i, name in enumerate(column_names(self.n_cables)[: self.n_cables])}
        values.update({axis: self.tips[:, i] for i, axis in enumerate("xyz")})
        values.update(self.extra)
        df = pd.DataFrame(values)
        df.attrs["tendonlab"] = dict(self.metadata)
        return df

    @classmethod
    def from_pandas(cls, df, metadata: dict | None = None) -> "Dataset":
        """The dataset of a DataFrame with columns ``d1..dn, x, y, z`` (mm) and optional ones (any
        order after them, see :data:`~tendonlab.data.validation.OPTIONAL_COLUMNS`); metadata from
        ``df.attrs["tendonlab"]``, updated by ``metadata``. Refused like a file: an unknown column,
        a value that is not a number, off the rails. Example:
        ``Dataset.from_pandas(pd.read_csv("data.csv"), {"frame": "tracker"})``."""
        n, extras = split_header(list(df.columns), where="DataFrame")
        try:
            values = {name: df[name].to_numpy(dtype=float) for name in [*column_names(n), *extras]}
        except (TypeError, ValueError) as exc:
            raise DatasetError(f"DataFrame: a column is not numeric ({exc})") from None
        meta = {**dict(df.attrs.get("tendonlab", {})), **(metadata or {})}
        actions = np.column_stack([values[f"d{i + 1}"] for i in range(n)])
        tips = np.column_stack([values[a] for a in "xyz"])
        return cls(actions, tips, meta, {name: values[name] for name in extras})

    # -------------------------------------------------------------------------- files
    @classmethod
    def load(cls, path, format: str | None = None, **kwargs) -> "Dataset":
        """Read a dataset file (Parquet, CSV or ARM-Lab; see :mod:`tendonlab.data.formats`)."""
        return read_dataset(path, format=format, **kwargs)

    def save(self, path, format: str | None = None, *, overwrite: bool = False) -> None:
        """Write the dataset (format from ``format`` or the extension); never overwrites unless asked."""
        write_dataset(self, path, format=format, overwrite=overwrite)


def read_dataset(path, format: str | None = None, *, max_displacement: float | None = None) -> Dataset:
    """Read a dataset file, refusing malformed ones with the file, line and reason.

    Examples
    --------
    >>> np.savetxt("tiny.csv", [[0, 0, 0, 0, 0, 110], [0, 5, 0, -8.1, -4.7, 107.1]], fmt="%g", delimiter=",", header="d1,d2,d3,x,y,z", comments="")
    >>> data = read_dataset("tiny.csv")
    >>> len(data), data.actions.tolist()[1], data.frame
    (2, [0.0, 5.0, 0.0], 'base')
    >>> np.savetxt("bad.csv", [[0, 0, 0, 0, 0]], fmt="%g", delimiter=",", header="d1,d2,d3,x,y,z", comments="")
    >>> read_dataset("bad.csv")
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: bad.csv: line 2: 5 columns, expected 6
    """
    actions, tips, metadata, extra = read_arrays(path, format, max_displacement=max_displacement)
    return Dataset(actions, tips, metadata, extra)
