"""The one reader and writer of learned-model files: safetensors tensors plus a JSON header.

A model checkpoint (supervised or residual) is one ``.safetensors`` file: named tensors, and a
JSON header in the file's metadata under the key ``tendonlab`` that starts with the format name
and version (``{"format": "tendonlab-supervised", "version": 2, ...}``). An RL agent is a folder:
``agent.json`` (the header, ``{"format": "tendonlab-rl-agent", "format_version": 2, ...}``),
``policy.safetensors`` (the policy's weights, no metadata) and the ``complete`` marker written
last (:mod:`tendonlab.atomic`). Reading never unpickles; a file with a newer version than this
tendonlab knows is refused.

Integrity: since version 2 the header carries ``sha256``, the SHA-256 of the header (without
that key) and of every tensor (name, dtype, shape and bytes; :func:`content_sha256`). Loading
recomputes it and refuses a file whose header or tensors were changed after writing (an edited
rail, a tensor of another dtype). Files of version 1 (written before the hash existed) still
load, with a :class:`UnverifiedCheckpointWarning` saying how to re-save them with one.
Every schema error (a missing or unknown key, a value of the wrong type) is a
:class:`~tendonlab.control.base.ControllerError` naming the file and the field.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from safetensors import safe_open
from safetensors.numpy import save_file

from tendonlab.atomic import atomic_path, begin_run, check_complete, mark_complete, write_text
from tendonlab.control.base import ControllerError
from tendonlab.jsonutil import to_jsonable
from tendonlab.reading import read_capped

#: Metadata key of the JSON header in a model's safetensors file.
HEADER_KEY = "tendonlab"
#: Header key of the SHA-256 of the header and tensors.
HASH_KEY = "sha256"
#: Files of an agent folder.
AGENT_FILE = "agent.json"
POLICY_FILE = "policy.safetensors"


class UnverifiedCheckpointWarning(UserWarning):
    """A checkpoint written before checkpoints carried a SHA-256: loaded, but not checked.

    Examples
    --------
    >>> issubclass(UnverifiedCheckpointWarning, UserWarning)   # warnings.simplefilter can silence it
    True
    """


@dataclass(frozen=True)
class CheckpointFormat:
    """A file format: its ``name`` and current ``version`` (stored under ``version_key``), and
    ``what`` it holds, in words for messages. From ``hashed_since`` on, a header must carry
    :data:`HASH_KEY`.

    Examples
    --------
    >>> CheckpointFormat("tendonlab-supervised", 2, "supervised model").stamp({"epochs": 3})
    {'format': 'tendonlab-supervised', 'version': 2, 'epochs': 3}
    """

    name: str
    version: int
    what: str
    version_key: str = "version"
    hashed_since: int = 2

    def stamp(self, header: dict) -> dict:
        """``header`` with the format name and version first."""
        return {"format": self.name, self.version_key: self.version, **header}

    def check(self, header, where) -> dict:
        """Refuse a header of another format or of a newer version; returns the header."""
        name = header.get("format") if isinstance(header, dict) else None
        if name != self.name:
            raise ControllerError(f"{where}: not a tendonlab {self.what} (format {name!r})")
        version = header.get(self.version_key, 0)
        if not isinstance(version, int) or isinstance(version, bool) or version < 0:
            raise ControllerError(f"{where}: field {self.version_key!r}: {version!r} is not a format version (an integer >= 0)")
        if version > self.version:
            raise ControllerError(f"{where}: {self.what} format version {version} is newer than this tendonlab reads ({self.version})")
        return header


SUPERVISED = CheckpointFormat("tendonlab-supervised", 2, "supervised model")
RESIDUAL = CheckpointFormat("tendonlab-residual", 2, "residual model")
AGENT = CheckpointFormat("tendonlab-rl-agent", 2, "RL agent", version_key="format_version")
#: The formats of a ``model:PATH`` checkpoint.
MODEL_FORMATS = (SUPERVISED, RESIDUAL)


# ------------------------------------------------------------------------------ integrity
def content_sha256(header: dict, tensors: dict[str, np.ndarray]) -> str:
    """SHA-256 (hex) of ``header`` without :data:`HASH_KEY` (canonical JSON: sorted keys) and of
    ``tensors`` in name order (each name, dtype, shape and little-endian bytes).

    Examples
    --------
    >>> content_sha256({"epochs": 3}, {"w": np.zeros((2, 3), dtype=np.float32)})
    '297f94ed3b8d845a...'
    """
    digest = hashlib.sha256()
    body = {k: v for k, v in header.items() if k != HASH_KEY}
    digest.update(json.dumps(body, sort_keys=True, separators=(",", ":"), default=to_jsonable).encode())
    for name in sorted(tensors):
        arr = np.ascontiguousarray(tensors[name])
        arr = arr.astype(arr.dtype.newbyteorder("<"), copy=False)
        digest.update(json.dumps([name, arr.dtype.str, list(arr.shape)]).encode())
        digest.update(arr.tobytes())
    return digest.hexdigest()


def seal(header: dict, tensors: dict[str, np.ndarray]) -> dict:
    """``header`` as JSON will read it back, with its :data:`HASH_KEY` over it and ``tensors``.

    Examples
    --------
    >>> seal({"layers": (2, 3)}, {"w": np.zeros((2, 3), dtype=np.float32)})
    {'layers': [2, 3], 'sha256': '...'}
    """
    plain = json.loads(json.dumps({k: v for k, v in header.items() if k != HASH_KEY}, default=to_jsonable))
    return {**plain, HASH_KEY: content_sha256(plain, tensors)}


def verify(fmt: CheckpointFormat, header: dict, tensors: dict[str, np.ndarray], where, *, resave: str) -> None:
    """Refuse ``header`` and ``tensors`` whose SHA-256 differs from the stored one, or a
    version-2 header without one; a version-1 header without one gives a warning that says
    ``resave`` (how to re-save the file with a hash).

    Examples
    --------
    >>> fmt = CheckpointFormat("tendonlab-supervised", 2, "supervised model")
    >>> verify(fmt, seal(fmt.stamp({}), {"w": np.zeros(3)}), {"w": np.ones(3)}, "m.safetensors", resave="")
    Traceback (most recent call last):
    ...
    tendonlab.control.base.ControllerError: m.safetensors: SHA-256 of the tensors and header is ...: the file was changed after it was written; restore or retrain it
    """
    stored = header.get(HASH_KEY)
    if stored is None:
        if header.get(fmt.version_key, 0) >= fmt.hashed_since:
            raise ControllerError(f"{where}: field {HASH_KEY!r} is missing: a {fmt.what} of format version "
                                  f"{header.get(fmt.version_key)} carries the SHA-256 of its tensors and header")
        warnings.warn(f"{where}: {fmt.what} written by an earlier tendonlab, without a SHA-256: it cannot be checked "
                      f"for changes; re-save it to add one ({resave})", UnverifiedCheckpointWarning, stacklevel=3)
        return
    actual = content_sha256(header, tensors)
    if stored != actual:
        raise ControllerError(f"{where}: SHA-256 of the tensors and header is {actual[:16]}..., the file records "
                              f"{str(stored)[:16]}...: the file was changed after it was written; restore or retrain it")


# ------------------------------------------------------------------------------- schema
def header_field(header: dict, key: str, kind: type | tuple, where, *, default=dataclasses.MISSING):
    """``header[key]``, refused with a message naming ``where`` and the field unless it is a
    ``kind`` (``default`` where it is absent, if given).

    Examples
    --------
    >>> header_field({"epochs": 3}, "epochs", int, "m.safetensors"), header_field({}, "seed", int, "m", default=None)
    (3, None)
    >>> header_field({"epochs": "3"}, "epochs", int, "m.safetensors")
    Traceback (most recent call last):
    ...
    tendonlab.control.base.ControllerError: m.safetensors: field 'epochs': str '3', expected int
    """
    if key not in header:
        if default is not dataclasses.MISSING:
            return default
        raise ControllerError(f"{where}: field {key!r} is missing")
    value = header[key]
    if not isinstance(value, kind) or (isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,))):
        names = " or ".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))
        raise ControllerError(f"{where}: field {key!r}: {type(value).__name__} {_short(value)}, expected {names}")
    return value


def build(cls, data, where, what: str, **extra):
    """``cls(**data, **extra)`` for a dataclass ``cls``, refusing a ``data`` that is not a dict,
    has unknown or missing keys, or values ``cls`` rejects, with a message naming the field.

    Examples
    --------
    >>> from tendonlab.control.learned.config import NetConfig
    >>> build(NetConfig, {"widht": 16}, "m.safetensors", "net")
    Traceback (most recent call last):
    ...
    tendonlab.control.base.ControllerError: m.safetensors: field 'net': unknown key 'widht' (known: depth, width, activation, init_scale)
    """
    if not isinstance(data, dict):
        raise ControllerError(f"{where}: field {what!r}: {type(data).__name__} {_short(data)}, expected an object")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ControllerError(f"{where}: field {what!r}: unknown key {unknown[0]!r} (known: {', '.join(fields)})")
    missing = [name for name, f in fields.items() if name not in data and name not in extra
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ControllerError(f"{where}: field {what!r}: key {missing[0]!r} is missing")
    try:
        return cls(**data, **extra)
    except (TypeError, ValueError, KeyError) as exc:
        raise ControllerError(f"{where}: field {what!r}: {_short(data)} is refused ({exc})") from None


def check_layers(layers, n_in: int, n_out: int, where, what: str) -> None:
    """Refuse stored layers ``[(W (out, in), b (out,)), ...]`` that do not chain from ``n_in``
    inputs to ``n_out`` outputs, or hold values that are not finite.

    Examples
    --------
    >>> layers = [(np.zeros((4, 3)), np.zeros(4)), (np.zeros((2, 4)), np.zeros(2))]   # 3 -> 4 -> 2
    >>> check_layers(layers, 3, 3, "m.safetensors", "inverse")
    Traceback (most recent call last):
    ...
    tendonlab.control.base.ControllerError: m.safetensors: inverse: 2 outputs, expected 3
    """
    width = n_in
    for i, (W, b) in enumerate(layers):
        if W.ndim != 2 or W.shape[1] != width or b.shape != (W.shape[0],):
            raise ControllerError(f"{where}: {what} layer {i}: weight {W.shape} and bias {b.shape} do not take {width} inputs")
        if not (np.isfinite(W).all() and np.isfinite(b).all()):
            raise ControllerError(f"{where}: {what} layer {i}: holds a value that is not finite")
        width = W.shape[0]
    if width != n_out:
        raise ControllerError(f"{where}: {what}: {width} outputs, expected {n_out}")


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


# ----------------------------------------------------------------------------- tensor files
def write_tensors(path, tensors: dict[str, np.ndarray], header: dict | None = None, *, overwrite: bool = False) -> Path:
    """Write ``tensors`` (name -> array) and the JSON ``header`` (if any) to one safetensors file.

    The file appears whole or not at all (:func:`tendonlab.atomic.atomic_path`); an existing
    file is refused unless ``overwrite``.

    Examples
    --------
    >>> write_tensors("t.safetensors", {"w": np.zeros((2, 3), dtype=np.float32)}, {"epochs": 3})
    PosixPath('t.safetensors')
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise ControllerError(f"{path}: exists already; not overwriting a model (choose another path)")
    metadata = None if header is None else {HEADER_KEY: json.dumps(header, default=to_jsonable)}
    with atomic_path(path) as tmp:
        save_file({k: np.ascontiguousarray(v) for k, v in tensors.items()}, str(tmp), metadata=metadata)
    return path


def read_tensors(path) -> tuple[dict | None, dict[str, np.ndarray]]:
    """The JSON header (None without one) and the tensors of a safetensors file.

    Examples
    --------
    >>> read_tensors(write_tensors("r.safetensors", {"w": np.zeros(2)}, {"epochs": 3}))
    ({'epochs': 3}, {'w': array([0., 0.])})
    """
    path = Path(path)
    if not path.is_file():
        raise ControllerError(f"{path}: no such model file")
    try:
        with safe_open(str(path), framework="numpy") as f:
            raw = (f.metadata() or {}).get(HEADER_KEY)
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as exc:  # safetensors raises several types on a damaged file
        raise ControllerError(f"{path}: not a readable safetensors model ({exc})") from None
    if raw is None:
        return None, tensors
    try:
        header = json.loads(raw)
    except ValueError as exc:
        raise ControllerError(f"{path}: the {HEADER_KEY!r} header is not valid JSON ({exc})") from None
    return header, tensors


# ---------------------------------------------------------------------------- model files
def write_checkpoint(path, fmt: CheckpointFormat, header: dict, tensors: dict[str, np.ndarray], *, overwrite: bool = False) -> Path:
    """One model file of format ``fmt``: ``header`` (stamped with the format, sealed with the
    SHA-256 of header and tensors) and ``tensors``.

    Examples
    --------
    >>> write_checkpoint("c.safetensors", SUPERVISED, {"epochs": 3}, {"w": np.zeros(3)})
    PosixPath('c.safetensors')
    """
    return write_tensors(path, tensors, seal(fmt.stamp(header), tensors), overwrite=overwrite)


def checkpoint_sha256(path) -> str | None:
    """The SHA-256 a model file records for its header and tensors (its fingerprint: a seeded
    training run writes the same one again), or None for a file without one. Not verified here:
    :func:`read_checkpoint` does that.

    Examples
    --------
    >>> len(checkpoint_sha256(write_checkpoint("s.safetensors", SUPERVISED, {}, {"w": np.zeros(3)})))
    64
    """
    header, _ = read_tensors(path)
    return header.get(HASH_KEY) if isinstance(header, dict) else None


def read_checkpoint(path, formats: tuple[CheckpointFormat, ...] = MODEL_FORMATS) -> tuple[CheckpointFormat, dict, dict[str, np.ndarray]]:
    """Read a model file of one of ``formats``: ``(format, header, tensors)``, its SHA-256 checked
    (:func:`verify`).

    A header of none of them is refused naming the first format (the usual one).

    Examples
    --------
    >>> fmt, header, tensors = read_checkpoint(write_checkpoint("k.safetensors", SUPERVISED, {"epochs": 3}, {"w": np.zeros(3)}))
    >>> fmt.name, header["epochs"], tensors["w"].shape
    ('tendonlab-supervised', 3, (3,))
    """
    header, tensors = read_tensors(path)
    name = header.get("format") if isinstance(header, dict) else None
    fmt = next((f for f in formats if f.name == name), formats[0])
    fmt.check(header, path)
    verify(fmt, header, tensors, path, resave="load it and save it again: tendonlab.control.learned.model.load_model(path).save(new_path)")
    return fmt, header, tensors


def pack_layers(prefix: str, layers) -> dict[str, np.ndarray]:
    """``{"PREFIX.i.weight": W, "PREFIX.i.bias": b}`` for the layers ``[(W, b), ...]``.

    Examples
    --------
    >>> sorted(pack_layers("inverse", [(np.zeros((4, 3)), np.zeros(4))]))
    ['inverse.0.bias', 'inverse.0.weight']
    """
    tensors = {}
    for i, (W, b) in enumerate(layers):
        tensors[f"{prefix}.{i}.weight"] = np.ascontiguousarray(W)
        tensors[f"{prefix}.{i}.bias"] = np.ascontiguousarray(b)
    return tensors


def unpack_layers(tensors: dict[str, np.ndarray], prefix: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """The layers ``[(W, b), ...]`` stored by :func:`pack_layers` (empty if there are none).

    Examples
    --------
    >>> tensors = pack_layers("inverse", [(np.zeros((4, 3)), np.zeros(4)), (np.zeros((2, 4)), np.zeros(2))])
    >>> [W.shape for W, b in unpack_layers(tensors, "inverse")], unpack_layers(tensors, "forward")
    ([(4, 3), (2, 4)], [])
    """
    out, i = [], 0
    while f"{prefix}.{i}.weight" in tensors:
        out.append((tensors[f"{prefix}.{i}.weight"], tensors[f"{prefix}.{i}.bias"]))
        i += 1
    return out


# ---------------------------------------------------------------------------- agent folders
def write_agent(folder, header: dict, tensors: dict[str, np.ndarray], *, overwrite: bool = False) -> Path:
    """An agent folder: ``policy.safetensors`` (the weights), ``agent.json`` (``header`` stamped
    with the format and sealed with the SHA-256 of header and weights), then the ``complete``
    marker; refuses a folder that holds an agent already unless ``overwrite``.

    Examples
    --------
    >>> import os
    >>> sorted(os.listdir(write_agent("agent", {"algorithm": "dqn"}, {"w": np.zeros(3)})))
    ['agent.json', 'complete', 'policy.safetensors']
    """
    folder = Path(folder)
    if (folder / AGENT_FILE).exists() and not overwrite:
        raise FileExistsError(f"agent folder {folder} already holds an agent; pass --overwrite, or choose a new folder")
    begin_run(folder)
    write_tensors(folder / POLICY_FILE, tensors, overwrite=True)
    write_text(folder / AGENT_FILE, json.dumps(seal(AGENT.stamp(header), tensors), indent=2) + "\n")
    mark_complete(folder, [POLICY_FILE, AGENT_FILE])
    return folder


def read_agent(folder) -> tuple[dict, dict[str, np.ndarray]]:
    """The header and the policy's tensors of an agent folder written by :func:`write_agent`,
    its ``complete`` marker and SHA-256 checked (version-1 folders, which have neither, load with
    an :class:`UnverifiedCheckpointWarning`).

    Examples
    --------
    >>> header, tensors = read_agent(write_agent("dqn", {"algorithm": "dqn"}, {"w": np.zeros(3)}))
    >>> header["format"], header["algorithm"], tensors["w"].shape
    ('tendonlab-rl-agent', 'dqn', (3,))
    """
    folder = Path(folder)
    meta_file = folder / AGENT_FILE
    if not meta_file.exists():
        raise FileNotFoundError(f"agent folder {folder}: no {AGENT_FILE} (train one with `tendonlab train rl --out {folder}`)")
    try:
        header = json.loads(read_capped(meta_file, what="agent header", error=ControllerError).decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise ControllerError(f"{meta_file}: not valid JSON ({exc})") from None
    AGENT.check(header, f"agent {folder}")
    if header.get(AGENT.version_key, 0) >= AGENT.hashed_since:
        reason = check_complete(folder)
        if reason is not None:
            raise ControllerError(f"agent {reason}; train it again or copy the whole folder")
    _, tensors = read_tensors(folder / POLICY_FILE)
    verify(AGENT, header, tensors, f"agent {folder}",
           resave="load it and save it to a new folder: tendonlab.control.rl.agents.Agent.load(folder).save(new_folder)")
    return header, tensors
