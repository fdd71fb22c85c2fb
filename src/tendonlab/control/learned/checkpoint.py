"""The one reader and writer of learned-model files: safetensors tensors plus a JSON header.

A model checkpoint (supervised or residual) is one ``.safetensors`` file: named float64 tensors,
and a JSON header in the file's metadata under the key ``tendonlab`` that starts with the format
name and version (``{"format": "tendonlab-supervised", "version": 1, ...}``). An RL agent is a
folder: ``agent.json`` (the header, ``{"format": "tendonlab-rl-agent", "format_version": 1, ...}``)
and ``policy.safetensors`` (the policy's weights, no metadata). Reading never unpickles; a file
with a newer version than this tendonlab knows is refused, older ones are read.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from safetensors import safe_open
from safetensors.numpy import save_file

from tendonlab.control.base import ControllerError
from tendonlab.jsonutil import to_jsonable

#: Metadata key of the JSON header in a model's safetensors file.
HEADER_KEY = "tendonlab"
#: Files of an agent folder.
AGENT_FILE = "agent.json"
POLICY_FILE = "policy.safetensors"


@dataclass(frozen=True)
class CheckpointFormat:
    """A file format: its ``name`` and current ``version`` (stored under ``version_key``), and
    ``what`` it holds, in words for messages."""

    name: str
    version: int
    what: str
    version_key: str = "version"

    def stamp(self, header: dict) -> dict:
        """``header`` with the format name and version first."""
        return {"format": self.name, self.version_key: self.version, **header}

    def check(self, header, where) -> dict:
        """Refuse a header of another format or of a newer version; returns the header."""
        if not isinstance(header, dict) or header.get("format") != self.name:
            raise ControllerError(f"{where}: not a tendonlab {self.what} (format {header and header.get('format')!r})")
        version = header.get(self.version_key, 0)
        if version > self.version:
            raise ControllerError(f"{where}: {self.what} format version {version} is newer than this tendonlab reads ({self.version})")
        return header


SUPERVISED = CheckpointFormat("tendonlab-supervised", 1, "supervised model")
RESIDUAL = CheckpointFormat("tendonlab-residual", 1, "residual model")
AGENT = CheckpointFormat("tendonlab-rl-agent", 1, "RL agent", version_key="format_version")
#: The formats of a ``model:PATH`` checkpoint.
MODEL_FORMATS = (SUPERVISED, RESIDUAL)


# ----------------------------------------------------------------------------- tensor files
def write_tensors(path, tensors: dict[str, np.ndarray], header: dict | None = None, *, overwrite: bool = False) -> Path:
    """Write ``tensors`` (name -> array) and the JSON ``header`` (if any) to one safetensors file.

    The file appears whole or not at all (written beside it, then renamed); an existing file is
    refused unless ``overwrite``.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise ControllerError(f"{path}: exists already; not overwriting a model (choose another path)")
    path.parent.mkdir(parents=True, exist_ok=True)
    metadata = None if header is None else {HEADER_KEY: json.dumps(header, default=to_jsonable)}
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    save_file({k: np.ascontiguousarray(v) for k, v in tensors.items()}, str(tmp), metadata=metadata)
    os.replace(tmp, path)
    return path


def read_tensors(path) -> tuple[dict | None, dict[str, np.ndarray]]:
    """The JSON header (None without one) and the tensors of a safetensors file."""
    path = Path(path)
    if not path.exists():
        raise ControllerError(f"{path}: no such model file")
    try:
        with safe_open(str(path), framework="numpy") as f:
            header = json.loads((f.metadata() or {}).get(HEADER_KEY, "null"))
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as exc:  # safetensors raises several types on a damaged file
        raise ControllerError(f"{path}: not a readable safetensors model ({exc})") from None
    return header, tensors


# ---------------------------------------------------------------------------- model files
def write_checkpoint(path, fmt: CheckpointFormat, header: dict, tensors: dict[str, np.ndarray], *, overwrite: bool = False) -> Path:
    """One model file of format ``fmt``: ``header`` (stamped with the format) and ``tensors``."""
    return write_tensors(path, tensors, fmt.stamp(header), overwrite=overwrite)


def read_checkpoint(path, formats: tuple[CheckpointFormat, ...] = MODEL_FORMATS) -> tuple[CheckpointFormat, dict, dict[str, np.ndarray]]:
    """Read a model file of one of ``formats``: ``(format, header, tensors)``.

    A header of none of them is refused naming the first format (the usual one).
    """
    header, tensors = read_tensors(path)
    name = header.get("format") if isinstance(header, dict) else None
    fmt = next((f for f in formats if f.name == name), formats[0])
    return fmt, fmt.check(header, path), tensors


def pack_layers(prefix: str, layers) -> dict[str, np.ndarray]:
    """``{"PREFIX.i.weight": W, "PREFIX.i.bias": b}`` for the layers ``[(W, b), ...]``."""
    tensors = {}
    for i, (W, b) in enumerate(layers):
        tensors[f"{prefix}.{i}.weight"] = np.ascontiguousarray(W)
        tensors[f"{prefix}.{i}.bias"] = np.ascontiguousarray(b)
    return tensors


def unpack_layers(tensors: dict[str, np.ndarray], prefix: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """The layers ``[(W, b), ...]`` stored by :func:`pack_layers` (empty if there are none)."""
    out, i = [], 0
    while f"{prefix}.{i}.weight" in tensors:
        out.append((tensors[f"{prefix}.{i}.weight"], tensors[f"{prefix}.{i}.bias"]))
        i += 1
    return out


# ---------------------------------------------------------------------------- agent folders
def write_agent(folder, header: dict, tensors: dict[str, np.ndarray]) -> Path:
    """An agent folder: ``agent.json`` (``header`` stamped with the format) and the weights
    ``policy.safetensors``; refuses a folder that holds an agent already."""
    folder = Path(folder)
    if (folder / AGENT_FILE).exists():
        raise FileExistsError(f"agent folder {folder} already holds an agent; choose a new folder")
    folder.mkdir(parents=True, exist_ok=True)
    write_tensors(folder / POLICY_FILE, tensors, overwrite=True)
    (folder / AGENT_FILE).write_text(json.dumps(AGENT.stamp(header), indent=2, default=to_jsonable) + "\n")
    return folder


def read_agent(folder) -> tuple[dict, dict[str, np.ndarray]]:
    """The header and the policy's tensors of an agent folder written by :func:`write_agent`."""
    folder = Path(folder)
    meta_file = folder / AGENT_FILE
    if not meta_file.exists():
        raise FileNotFoundError(f"agent folder {folder}: no {AGENT_FILE} (train one with `tendonlab train rl --out {folder}`)")
    header = AGENT.check(json.loads(meta_file.read_text()), f"agent {folder}")
    _, tensors = read_tensors(folder / POLICY_FILE)
    return header, tensors
