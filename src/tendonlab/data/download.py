"""Fetch the public ARM-Lab dataset, check its SHA-256 and convert it (needs internet).

Source: the GitHub repository DaRu0204/RL_TD3_continuum_robot_control (MIT License), file
``dataset/Dataset-Actions-Positions.txt``: no header, six columns ``d1,d2,d3,x,y,z``,
displacements in 0.1 mm units, tips in mm in the motion-capture frame (see
``../shared/data/armlab/README.md``).

The expected digest
-------------------
:data:`ARMLAB_SHA256` is the SHA-256 the download is checked against. **It is unverified**:
tendonlab was developed on a machine without access to GitHub, so no one has yet computed the
digest of the real file, and it is ``None``. (A digest computed from a local, partial copy of
the data would be wrong, and would make the check meaningless.) While it is ``None`` a download
is *not verified*: the digest of what was received is printed and written to the manifest
(``download.json``, ``"verified": false``) so that it can be checked against the repository and
pinned here. Pass ``sha256=`` (CLI ``--sha256``) to check against a digest you trust; a mismatch
deletes the download and raises.

Nothing is overwritten: the command refuses an output folder that already holds the files.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from tendonlab.data.dataset import read_dataset
from tendonlab.data.validation import DatasetError, now_iso

#: ``HEAD`` is the repository's default branch (raw.githubusercontent.com resolves it).
ARMLAB_URL = (
    "https://raw.githubusercontent.com/DaRu0204/RL_TD3_continuum_robot_control/HEAD/dataset/Dataset-Actions-Positions.txt"
)
#: SHA-256 of the real file: UNVERIFIED, unknown until someone downloads it (see the module docstring).
ARMLAB_SHA256: str | None = None
RAW_NAME = "Dataset-Actions-Positions.txt"
CONVERTED_NAME = "armlab.parquet"
MANIFEST_NAME = "download.json"


class DownloadError(RuntimeError):
    """The download failed, or what came back is not what was expected."""


def sha256_of(path, chunk: int = 1 << 20) -> str:
    """The SHA-256 of a file as lower-case hex, read ``chunk`` bytes at a time."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


def _check_digest(text: str | None) -> str | None:
    if text is None:
        return None
    digest = text.strip().lower()
    if len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
        raise ValueError(f"sha256: {text!r} is not 64 hexadecimal digits")
    return digest


def download_armlab(
    out,
    *,
    url: str = ARMLAB_URL,
    sha256: str | None = ARMLAB_SHA256,
    timeout: float = 60.0,
    progress: bool = True,
) -> dict:
    """Download the ARM-Lab file into ``out``, verify it and write ``armlab.parquet`` beside it.

    Returns the manifest (also written to ``out/download.json``): url, bytes, sha256, expected
    digest, whether it was verified, rows, and the files written.
    """
    expected = _check_digest(sha256)
    out = Path(out)
    raw, converted, manifest_path = out / RAW_NAME, out / CONVERTED_NAME, out / MANIFEST_NAME
    for path in (raw, converted, manifest_path):
        if path.exists():
            raise DatasetError(f"{path}: exists already; not overwriting a dataset (choose another --out)")
    out.mkdir(parents=True, exist_ok=True)
    partial = out / f".{RAW_NAME}.part"
    try:
        _fetch(url, partial, timeout=timeout, progress=progress)
        digest = sha256_of(partial)
        if expected is not None and digest != expected:
            raise DownloadError(
                f"{url}: SHA-256 {digest} does not match the expected {expected}; the file was deleted"
            )
        os.replace(partial, raw)
    finally:
        if partial.exists():
            partial.unlink()
    try:
        dataset = read_dataset(raw, format="armlab")
    except DatasetError as exc:
        # Keep what was fetched (it passed the digest check, if any) and say so in the manifest.
        manifest_path.write_text(
            json.dumps(
                {"url": url, "sha256": digest, "expected_sha256": expected, "verified": expected is not None,
                 "files": {"raw": str(raw)}, "converted": None, "error": str(exc)},
                indent=2,
            )
            + "\n"
        )
        raise DownloadError(f"{url}: downloaded to {raw}, but not a readable ARM-Lab file: {exc}") from exc
    dataset.metadata.update({"source": url, "sha256": digest, "downloaded": now_iso()})
    dataset.save(converted)
    manifest = {
        "url": url,
        "bytes": raw.stat().st_size,
        "sha256": digest,
        "expected_sha256": expected,
        "verified": expected is not None,
        "rows": len(dataset),
        "files": {"raw": str(raw), "converted": str(converted)},
        "downloaded": dataset.metadata["downloaded"],
        "note": None
        if expected is not None
        else "no expected SHA-256 is pinned (tendonlab.data.download.ARMLAB_SHA256 is unverified): "
        "compare this digest with the repository's file before trusting it",
    }
    manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def _fetch(url: str, dest: Path, *, timeout: float, progress: bool) -> None:
    """Stream ``url`` to ``dest`` with a progress bar; errors name the URL."""
    import http.client  # the network modules load when a download starts, not with every command
    import urllib.error
    import urllib.request

    request = urllib.request.Request(url, headers={"User-Agent": "tendonlab"})
    try:
        with urllib.request.urlopen(request, timeout=timeout) as response, open(dest, "wb") as f:
            total = response.headers.get("Content-Length")
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=int(total) if total else None, unit="B", unit_scale=True, desc="download")
            while True:
                block = response.read(1 << 16)
                if not block:
                    break
                f.write(block)
                if bar is not None:
                    bar.update(len(block))
            if bar is not None:
                bar.close()
    except urllib.error.HTTPError as exc:
        raise DownloadError(f"{url}: HTTP {exc.code} {exc.reason}") from None
    except (urllib.error.URLError, TimeoutError, ConnectionError, http.client.HTTPException) as exc:
        reason = getattr(exc, "reason", exc)
        raise DownloadError(f"{url}: cannot download ({reason}); this needs internet access") from None


__all__ = ["ARMLAB_SHA256", "ARMLAB_URL", "DownloadError", "download_armlab", "sha256_of"]
