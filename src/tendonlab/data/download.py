"""Fetch the public ARM-Lab dataset, check it and convert it (needs internet).

Source: the GitHub repository DaRu0204/RL_TD3_continuum_robot_control (MIT License), file
``dataset/Dataset-Actions-Positions.txt``: no header, six columns ``d1,d2,d3,x,y,z``,
displacements in 0.1 mm units, tips in mm in the motion-capture frame (see
``../shared/data/armlab/README.md``).

What is checked
---------------
* **The transfer is whole.** A body shorter than its ``Content-Length`` is refused. It is tried
  again up to ``retries`` times (default :data:`RETRIES`), resuming with a ``Range`` request where
  the server accepts ranges (``Accept-Ranges: bytes``), from the start otherwise.
* **The size is capped** at ``max_bytes`` (default :data:`MAX_BYTES`, 200 MB): a larger announced
  length is refused before reading, a larger body while it streams.
* **The file is the published one.** Its row count is pinned (:data:`ARMLAB_ROWS`, 30,250 rows),
  and a different count is refused naming both. Its size (:data:`ARMLAB_BYTES`) and SHA-256
  (:data:`ARMLAB_SHA256`) are pinned as soon as they are known, and then a mismatch is refused
  too; pass ``rows=``/``size=``/``sha256=`` (CLI ``--rows``/``--bytes``/``--sha256``) to check
  another copy, ``None`` (CLI ``any``) to skip a check.
* **Nothing half-written stays.** The body is written to ``.NAME.tmp-PID`` beside the raw file
  (:mod:`tendonlab.atomic`) and renamed only when every check has passed; a refused or failed
  transfer leaves nothing behind, so the same command can simply be run again.

The expected digest
-------------------
:data:`ARMLAB_SHA256` is **unverified**: tendonlab was developed on a machine without access to
GitHub, so no one has yet computed the digest of the real file, and it is ``None`` (a digest of
a local, partial copy of the data would be wrong, and would make the check meaningless). The
same holds for the file's size, :data:`ARMLAB_BYTES`. While the digest is ``None`` a download is
*not verified*: the digest of what was received is printed and written to the manifest
(``download.json``, ``"verified": false``) so that it can be checked against the repository and
pinned here. A digest mismatch deletes the download and raises.

Nothing is overwritten: the command refuses an output folder that already holds a download. The
one exception is what a failed conversion left (the raw file and a manifest recording the
error): a new download into that folder replaces it.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import time
from pathlib import Path

from tendonlab.atomic import atomic_path, clean_stale, write_text
from tendonlab.data.dataset import read_dataset
from tendonlab.data.validation import DatasetError, now_iso
from tendonlab.progress import Progress

#: ``HEAD`` is the repository's default branch (raw.githubusercontent.com resolves it).
ARMLAB_URL = (
    "https://raw.githubusercontent.com/DaRu0204/RL_TD3_continuum_robot_control/HEAD/dataset/Dataset-Actions-Positions.txt"
)
#: SHA-256 of the real file: UNVERIFIED, unknown until someone downloads it (see the module docstring).
ARMLAB_SHA256: str | None = None
#: Rows of the published file (``../shared/data/armlab/README.md``: "the original file has 30,250 rows").
ARMLAB_ROWS: int | None = 30_250
#: Size of the published file in bytes: unknown until someone downloads it (like the digest).
ARMLAB_BYTES: int | None = None
#: The default cap on a transfer, bytes (200 MB; the published file is about 1 MB).
MAX_BYTES = 200_000_000
#: How many times a transfer cut short is tried again (so at most ``RETRIES + 1`` requests).
RETRIES = 3
RAW_NAME = "Dataset-Actions-Positions.txt"
CONVERTED_NAME = "armlab.parquet"
MANIFEST_NAME = "download.json"
_CONTENT_RANGE = re.compile(r"^\s*bytes\s+(\d+)-(\d+)/(\d+)\s*$")


class DownloadError(RuntimeError):
    """The download failed, or what came back is not what was expected.

    Examples
    --------
    >>> from pathlib import Path
    >>> np.savetxt("Dataset-Actions-Positions.txt", [[0, 0, 1, -43.1, -144.2, 276.6]], fmt="%g", delimiter=",")
    >>> download_armlab("data", url=Path("Dataset-Actions-Positions.txt").resolve().as_uri(), sha256="ab" * 32, rows=None, size=None, progress=False)
    Traceback (most recent call last):
    ...
    tendonlab.data.download.DownloadError: file://.../Dataset-Actions-Positions.txt: SHA-256 4fc1611a9c57a8d511c11ebb6b647fbe7c7b598fa7d0196cead7674c9df2a7f1 does not match the expected abababababababababababababababababababababababababababababababab; the file was deleted
    """


def sha256_of(path, chunk: int = 1 << 20) -> str:
    """The SHA-256 of a file as lower-case hex, read ``chunk`` bytes at a time.

    Examples
    --------
    >>> from pathlib import Path
    >>> _ = Path("abc.txt").write_bytes(b"abc")
    >>> sha256_of("abc.txt")[:16]
    'ba7816bf8f01cfea'
    """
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


def _check_count(name: str, value, *, minimum: int, optional: bool) -> None:
    if value is None and optional:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name}: {value!r} is not a whole number >= {minimum}")


def _leftover(out: Path) -> bool:
    """True if ``out`` holds only what a failed conversion left: the manifest recording the error
    and, if present, the raw file it describes (same SHA-256), and no converted file."""
    manifest_path, raw = out / MANIFEST_NAME, out / RAW_NAME
    if (out / CONVERTED_NAME).exists() or not manifest_path.is_file():
        return False
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    if not isinstance(manifest, dict) or manifest.get("converted") is not None or not manifest.get("error"):
        return False
    return not raw.exists() or (raw.is_file() and sha256_of(raw) == manifest.get("sha256"))


def download_armlab(
    out,
    *,
    url: str = ARMLAB_URL,
    sha256: str | None = ARMLAB_SHA256,
    rows: int | None = ARMLAB_ROWS,
    size: int | None = ARMLAB_BYTES,
    max_bytes: int = MAX_BYTES,
    retries: int = RETRIES,
    retry_wait: float = 1.0,
    timeout: float = 60.0,
    progress: bool = True,
    overwrite: bool = False,
    deadline: float = 1800.0,
) -> dict:
    """Download the ARM-Lab file into ``out``, check it and write ``armlab.parquet`` beside it.

    ``sha256``, ``rows`` and ``size`` (bytes) are what the file must have (``None``: not checked);
    ``max_bytes`` caps the transfer; a transfer cut short is tried again ``retries`` times,
    waiting ``retry_wait`` s times the attempt number in between; ``timeout`` is the network
    timeout of one read, s, and ``deadline`` the most the whole download may take, s (a server
    that sends a byte now and then never times out a read). Returns the manifest (also written to ``out/download.json``): url, bytes,
    sha256, expected digest, whether it was verified, rows, attempts and the files written.
    Files of an earlier download in ``out`` are refused unless ``overwrite`` (what a failed
    conversion left is replaced without it).

    Examples
    --------
    >>> from pathlib import Path
    >>> rows = [[0, 0, 1, -43.1, -144.2, 276.6], [0, 0, 2, -42.3, -144.2, 275.9], [10, 0, 0, -44.1, -144.0, 276.9]]
    >>> np.savetxt("Dataset-Actions-Positions.txt", rows, fmt="%g", delimiter=",")  # ARM-Lab: 0.1 mm units
    >>> url = Path("Dataset-Actions-Positions.txt").resolve().as_uri()
    >>> manifest = download_armlab("data", url=url, sha256=None, rows=3, size=None, progress=False)
    >>> manifest["rows"], manifest["verified"]
    (3, False)
    >>> read_dataset("data/armlab.parquet").actions.tolist()
    [[0.0, 0.0, 0.1], [0.0, 0.0, 0.2], [1.0, 0.0, 0.0]]
    """
    expected = _check_digest(sha256)
    _check_count("rows", rows, minimum=1, optional=True)
    _check_count("size", size, minimum=1, optional=True)
    _check_count("max_bytes", max_bytes, minimum=1, optional=False)
    _check_count("retries", retries, minimum=0, optional=False)
    if not (isinstance(retry_wait, (int, float)) and math.isfinite(retry_wait) and retry_wait >= 0):
        raise ValueError(f"retry_wait: {retry_wait!r} is not a finite number of seconds >= 0")
    if not (isinstance(deadline, (int, float)) and math.isfinite(deadline) and deadline > 0):
        raise ValueError(f"deadline: {deadline!r} is not a finite number of seconds > 0")
    out = Path(out)
    raw, converted, manifest_path = out / RAW_NAME, out / CONVERTED_NAME, out / MANIFEST_NAME
    if not overwrite and not _leftover(out):
        for path in (raw, converted, manifest_path):
            if path.exists():
                raise DatasetError(f"{path}: exists already; not overwriting a dataset (pass --overwrite, or choose another --out)")
    out.mkdir(parents=True, exist_ok=True)
    clean_stale(out)
    failure = None
    with atomic_path(raw) as tmp:
        attempts = _fetch(url, tmp, timeout=timeout, progress=progress, max_bytes=max_bytes,
                          retries=retries, retry_wait=retry_wait, deadline=time.monotonic() + deadline)
        got = tmp.stat().st_size
        if size is not None and got != size:
            raise DownloadError(
                f"{url}: received {got:,} bytes, the published file has {size:,}; the file was deleted"
            )
        digest = sha256_of(tmp)
        if expected is not None and digest != expected:
            raise DownloadError(
                f"{url}: SHA-256 {digest} does not match the expected {expected}; the file was deleted"
            )
        try:
            dataset = read_dataset(tmp, format="armlab")
        except DatasetError as exc:
            failure = str(exc).replace(str(tmp), str(raw))
        else:
            if rows is not None and len(dataset) != rows:
                raise DownloadError(
                    f"{url}: {len(dataset):,} rows, the published file has {rows:,}; the file was deleted"
                )
    if failure is not None:
        # Keep what was fetched (it passed the checks that apply) and say so in the manifest.
        write_text(
            manifest_path,
            json.dumps(
                {"url": url, "sha256": digest, "expected_sha256": expected, "verified": expected is not None,
                 "files": {"raw": str(raw)}, "converted": None, "error": failure},
                indent=2,
            )
            + "\n",
        )
        raise DownloadError(f"{url}: downloaded to {raw}, but not a readable ARM-Lab file: {failure}")
    dataset.metadata.update({"source": url, "sha256": digest, "downloaded": now_iso()})
    dataset.save(converted, overwrite=overwrite)
    manifest = {
        "url": url,
        "bytes": raw.stat().st_size,
        "sha256": digest,
        "expected_sha256": expected,
        "verified": expected is not None,
        "rows": len(dataset),
        "expected_rows": rows,
        "expected_bytes": size,
        "attempts": attempts,
        "files": {"raw": str(raw), "converted": str(converted)},
        "downloaded": dataset.metadata["downloaded"],
        "note": None
        if expected is not None
        else "no expected SHA-256 is pinned (tendonlab.data.download.ARMLAB_SHA256 is unverified): "
        "compare this digest with the repository's file before trusting it",
    }
    write_text(manifest_path, json.dumps(manifest, indent=2) + "\n")
    return manifest


def _announced(url: str, headers) -> int | None:
    """The ``Content-Length`` of a response, bytes (None if absent); a malformed one is refused."""
    text = headers.get("Content-Length")
    if text is None:
        return None
    if not text.strip().isdigit():
        raise DownloadError(f"{url}: Content-Length {text!r} is not a whole number of bytes")
    return int(text)


def _fetch(url: str, dest: Path, *, timeout: float, progress: bool, max_bytes: int, retries: int,
           retry_wait: float, deadline: float = float("inf")) -> int:
    """Stream ``url`` to ``dest`` (with a progress bar), whole: a body cut short of its
    ``Content-Length`` is tried again, resumed with a ``Range`` request where the server accepts
    ranges. Refuses more than ``max_bytes``, and a transfer still running at ``deadline``
    (``time.monotonic()``). Returns the number of requests; errors name the URL."""
    import http.client  # the network modules load when a download starts, not with every command
    import urllib.error
    import urllib.request

    have, total, resumable = 0, None, False
    for attempt in range(retries + 1):
        if attempt:
            time.sleep(retry_wait * attempt)
        headers = {"User-Agent": "tendonlab"}
        if have and resumable:
            headers["Range"] = f"bytes={have}-"
        try:
            response = urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=timeout)
        except urllib.error.HTTPError as exc:
            raise DownloadError(f"{url}: HTTP {exc.code} {exc.reason}") from None
        except (urllib.error.URLError, TimeoutError, ConnectionError, http.client.HTTPException) as exc:
            reason = getattr(exc, "reason", exc)
            raise DownloadError(f"{url}: cannot download ({reason}); this needs internet access") from None
        with response:
            length = _announced(url, response.headers)
            match = _CONTENT_RANGE.match(response.headers.get("Content-Range") or "")
            if "Range" in headers and response.status == 206 and match and int(match[1]) == have \
                    and int(match[3]) == total:
                mode = "ab"  # resumed where the last attempt stopped
            else:
                have, total, mode = 0, length, "wb"  # from the start
            resumable = (response.headers.get("Accept-Ranges") or "").strip().lower() == "bytes"
            if total is not None and total > max_bytes:
                raise DownloadError(
                    f"{url}: Content-Length {total:,} bytes is over the size cap of {max_bytes:,} bytes "
                    "(max_bytes, CLI --max-bytes); nothing was kept"
                )
            bar = Progress(total or 0, initial=have, unit="B", scale=True, desc="download", enabled=progress)
            try:
                with open(dest, mode) as f:
                    while True:
                        block = response.read1(1 << 16)  # what one read brings: the deadline is checked between them
                        if not block:
                            break
                        if time.monotonic() > deadline:
                            raise DownloadError(
                                f"{url}: not finished by its deadline ({have + len(block):,} bytes so far; --deadline S); "
                                "nothing was kept"
                            )
                        if have + len(block) > max_bytes:
                            raise DownloadError(
                                f"{url}: more than the size cap of {max_bytes:,} bytes (max_bytes, CLI "
                                "--max-bytes); nothing was kept"
                            )
                        f.write(block)
                        have += len(block)
                        bar.update(len(block))
            except (http.client.IncompleteRead, TimeoutError, ConnectionError):
                pass  # cut short: found below and tried again
            finally:
                bar.close()
        if total is None or have == total:
            return attempt + 1
    raise DownloadError(
        f"{url}: the transfer was cut short: {have:,} of the {total:,} bytes announced by Content-Length "
        f"after {retries + 1} attempts; nothing was kept (run the same command again to retry)"
    )


__all__ = [
    "ARMLAB_BYTES",
    "ARMLAB_ROWS",
    "ARMLAB_SHA256",
    "ARMLAB_URL",
    "MAX_BYTES",
    "RETRIES",
    "DownloadError",
    "download_armlab",
    "sha256_of",
]
