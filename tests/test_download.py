"""``dataset download``: against a local HTTP server (no network), digest checks, never overwriting."""

from __future__ import annotations

import hashlib
import json
import threading
import time
from functools import partial
from http.server import BaseHTTPRequestHandler, SimpleHTTPRequestHandler, ThreadingHTTPServer
from typing import ClassVar

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.cli import main
from tendonlab.data import DatasetError, read_dataset
from tendonlab.data.download import ARMLAB_BYTES, ARMLAB_ROWS, ARMLAB_SHA256, MAX_BYTES, DownloadError, download_armlab

ROWS = "0,0,1,-43.06682,-144.2242,276.5916\n0,0,2,-42.27864,-144.2162,275.8995\n10,0,0,-44.1,-144.0,276.9\n"


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args):  # keep pytest output clean
        pass


@pytest.fixture
def server(tmp_path):
    root = tmp_path / "www"
    root.mkdir()
    (root / "Dataset-Actions-Positions.txt").write_text(ROWS)
    (root / "broken.txt").write_text("0,0,1,2\n")
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), partial(_Quiet, directory=str(root)))
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


DIGEST = hashlib.sha256(ROWS.encode()).hexdigest()


def test_verified_download_is_converted(server, tmp_path):
    out = tmp_path / "data"
    manifest = download_armlab(out, url=f"{server}/Dataset-Actions-Positions.txt", sha256=DIGEST, rows=3, progress=False)
    assert manifest["verified"] and manifest["sha256"] == DIGEST and manifest["rows"] == 3
    ds = read_dataset(out / "armlab.parquet")
    assert_allclose(ds.actions, [[0, 0, 0.1], [0, 0, 0.2], [1.0, 0, 0]])  # 0.1 mm units -> mm
    assert_allclose(ds.tips[0], [-43.06682, -144.2242, 276.5916])
    assert ds.metadata["sha256"] == DIGEST and ds.metadata["frame"] == "tracker"
    assert json.loads((out / "download.json").read_text()) == manifest
    assert (out / "Dataset-Actions-Positions.txt").read_text() == ROWS


def test_digest_mismatch_deletes_the_download(server, tmp_path):
    out = tmp_path / "data"
    with pytest.raises(DownloadError, match="does not match the expected"):
        download_armlab(out, url=f"{server}/Dataset-Actions-Positions.txt", sha256="ab" * 32, progress=False)
    assert list(out.iterdir()) == []


def test_unverified_download_says_so(server, tmp_path):
    assert ARMLAB_SHA256 is None  # documented as unverified: no digest of the real file is pinned
    manifest = download_armlab(tmp_path / "d", url=f"{server}/Dataset-Actions-Positions.txt", sha256=None, rows=3, progress=False)
    assert manifest["verified"] is False and manifest["expected_sha256"] is None
    assert "unverified" in manifest["note"]


def test_refuses_to_overwrite_and_bad_inputs(server, tmp_path):
    url = f"{server}/Dataset-Actions-Positions.txt"
    download_armlab(tmp_path / "d", url=url, sha256=DIGEST, rows=3, progress=False)
    with pytest.raises(DatasetError, match="exists already"):
        download_armlab(tmp_path / "d", url=url, sha256=DIGEST, rows=3, progress=False)
    with pytest.raises(ValueError, match="not 64 hexadecimal digits"):
        download_armlab(tmp_path / "e", url=url, sha256="1234", progress=False)
    with pytest.raises(DownloadError, match="HTTP 404"):
        download_armlab(tmp_path / "f", url=f"{server}/missing.txt", progress=False)
    with pytest.raises(DownloadError, match="not a readable ARM-Lab file"):
        download_armlab(tmp_path / "g", url=f"{server}/broken.txt", progress=False)
    kept = json.loads((tmp_path / "g" / "download.json").read_text())
    assert kept["converted"] is None and "columns" in kept["error"]
    assert (tmp_path / "g" / "Dataset-Actions-Positions.txt").read_text() == "0,0,1,2\n"
    with pytest.raises(DownloadError, match="needs internet"):
        download_armlab(tmp_path / "h", url="http://127.0.0.1:1/nothing.txt", timeout=2, progress=False)


def test_cli_download(server, tmp_path, capsys):
    out = tmp_path / "cli"
    url = f"{server}/Dataset-Actions-Positions.txt"
    assert main(["dataset", "download", "armlab", "--out", str(out), "--url", url, "--sha256", DIGEST, "--rows", "3", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["verified"] is True
    assert np.isclose(read_dataset(out / "armlab.parquet").tips[2, 2], 276.9)
    assert main(["dataset", "download", "armlab", "--out", str(tmp_path / "x"), "--url", url, "--sha256", "0" * 64]) == 2
    assert "does not match" in capsys.readouterr().err


# ----------------------------------------------------------------- transfers cut short, size cap, pins
def _rows_of(total: int) -> bytes:
    """A valid ARM-Lab body of exactly ``total`` bytes (the probe's file had 53,576)."""
    lines, size, i = [], 0, 0
    while total - size > 80:
        line = f"{i % 101},0,{(i // 101) % 101},-43.06682,-144.2242,276.5916\n"
        lines.append(line)
        size += len(line)
        i += 1
    stem = f"0,{i % 101},0,-43.0,-144.2,"
    lines.append(stem + "276." + "1" * (total - size - len(stem) - 5) + "\n")
    return "".join(lines).encode()


class _Flaky(BaseHTTPRequestHandler):
    """Announces the whole Content-Length but sends only ``cut_at`` bytes to the first ``cuts``
    requests; honours ``Range: bytes=N-`` when ``ranges``; records every request's Range header."""

    body = b""
    cuts = 0
    cut_at = 0
    ranges = False
    announce = True
    seen: ClassVar[list] = []

    def log_message(self, *args):
        pass

    def do_GET(self):
        cls = type(self)
        asked = self.headers.get("Range")
        cls.seen.append(asked)
        start = int(asked.split("=")[1].rstrip("-")) if (asked and cls.ranges) else 0
        part = cls.body[start:]
        self.send_response(206 if start else 200)
        if cls.announce:
            self.send_header("Content-Length", str(len(part)))
        if start:
            self.send_header("Content-Range", f"bytes {start}-{len(cls.body) - 1}/{len(cls.body)}")
        if cls.ranges:
            self.send_header("Accept-Ranges", "bytes")
        self.end_headers()
        if cls.cuts > 0:
            cls.cuts -= 1
            self.wfile.write(part[: cls.cut_at - start])
            self.wfile.flush()
            self.close_connection = True
            return
        self.wfile.write(part)


@pytest.fixture
def flaky():
    handler = type("Handler", (_Flaky,), {"seen": []})
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    handler.url = f"http://127.0.0.1:{httpd.server_address[1]}/Dataset-Actions-Positions.txt"
    yield handler
    httpd.shutdown()
    httpd.server_close()


PROBE = _rows_of(53_576)
PROBE_ROWS = PROBE.count(b"\n")


def test_probe_body_is_what_it_says(tmp_path):
    assert len(PROBE) == 53_576
    (tmp_path / "x.txt").write_bytes(PROBE)
    assert len(read_dataset(tmp_path / "x.txt", format="armlab")) == PROBE_ROWS


def test_transfer_cut_short_is_refused_and_leaves_nothing(flaky, tmp_path):
    """The probe: 26,796 of 53,576 announced bytes was accepted as a 758-row dataset."""
    flaky.body, flaky.cuts, flaky.cut_at = PROBE, 99, 26_796
    out = tmp_path / "d"
    with pytest.raises(DownloadError, match=r"cut short: 26,796 of the 53,576 bytes announced by Content-Length after 3 attempts"):
        download_armlab(out, url=flaky.url, sha256=None, rows=None, retries=2, retry_wait=0, progress=False)
    assert len(flaky.seen) == 3  # bounded retries
    assert list(out.iterdir()) == []  # no partial file
    # so the same command, run again once the link is good, is not refused
    flaky.cuts = 0
    manifest = download_armlab(out, url=flaky.url, sha256=None, rows=PROBE_ROWS, retry_wait=0, progress=False)
    assert manifest["bytes"] == 53_576 and manifest["rows"] == PROBE_ROWS
    assert (out / "Dataset-Actions-Positions.txt").read_bytes() == PROBE


def test_cut_short_transfer_resumes_with_a_range_request(flaky, tmp_path):
    flaky.body, flaky.cuts, flaky.cut_at, flaky.ranges = PROBE, 1, 26_796, True
    manifest = download_armlab(tmp_path / "d", url=flaky.url, sha256=hashlib.sha256(PROBE).hexdigest(),
                               rows=PROBE_ROWS, retry_wait=0, progress=False)
    assert flaky.seen == [None, "bytes=26796-"]
    assert manifest["verified"] and manifest["attempts"] == 2 and manifest["bytes"] == 53_576
    assert (tmp_path / "d" / "Dataset-Actions-Positions.txt").read_bytes() == PROBE


def test_cut_short_transfer_restarts_without_ranges(flaky, tmp_path):
    flaky.body, flaky.cuts, flaky.cut_at = PROBE, 2, 26_796
    manifest = download_armlab(tmp_path / "d", url=flaky.url, sha256=hashlib.sha256(PROBE).hexdigest(),
                               rows=PROBE_ROWS, retry_wait=0, progress=False)
    assert flaky.seen == [None, None, None] and manifest["attempts"] == 3
    assert (tmp_path / "d" / "Dataset-Actions-Positions.txt").read_bytes() == PROBE


def test_size_cap(flaky, tmp_path):
    flaky.body = PROBE
    with pytest.raises(DownloadError, match=r"Content-Length 53,576 bytes is over the size cap of 10,000 bytes"):
        download_armlab(tmp_path / "a", url=flaky.url, rows=None, max_bytes=10_000, progress=False)
    assert list((tmp_path / "a").iterdir()) == []
    flaky.announce = False  # no Content-Length: the cap applies while the body streams
    with pytest.raises(DownloadError, match=r"more than the size cap of 10,000 bytes"):
        download_armlab(tmp_path / "b", url=flaky.url, rows=None, max_bytes=10_000, progress=False)
    assert list((tmp_path / "b").iterdir()) == []
    assert MAX_BYTES == 200_000_000  # the stated default cap, 200 MB
    with pytest.raises(ValueError, match=r"max_bytes: 0 is not a whole number >= 1"):
        download_armlab(tmp_path / "c", url=flaky.url, max_bytes=0, progress=False)


def test_published_rows_are_pinned_and_a_mismatch_is_refused(server, tmp_path):
    assert ARMLAB_ROWS == 30_250  # ../shared/data/armlab/README.md: the original file has 30,250 rows
    assert ARMLAB_SHA256 is None and ARMLAB_BYTES is None  # not computable without network access
    url = f"{server}/Dataset-Actions-Positions.txt"
    with pytest.raises(DownloadError, match=r": 3 rows, the published file has 30,250; the file was deleted"):
        download_armlab(tmp_path / "d", url=url, sha256=None, progress=False)
    assert list((tmp_path / "d").iterdir()) == []
    with pytest.raises(DownloadError, match=rf"received {len(ROWS)} bytes, the published file has 1,234; the file was deleted"):
        download_armlab(tmp_path / "e", url=url, sha256=None, rows=3, size=1234, progress=False)
    assert list((tmp_path / "e").iterdir()) == []
    manifest = download_armlab(tmp_path / "f", url=url, sha256=None, rows=3, size=len(ROWS), progress=False)
    assert manifest["expected_rows"] == 3 and manifest["expected_bytes"] == len(ROWS)


def test_failed_conversion_does_not_block_a_retry(server, tmp_path):
    out = tmp_path / "g"
    with pytest.raises(DownloadError, match="not a readable ARM-Lab file"):
        download_armlab(out, url=f"{server}/broken.txt", rows=None, progress=False)
    manifest = download_armlab(out, url=f"{server}/Dataset-Actions-Positions.txt", sha256=DIGEST, rows=3, progress=False)
    assert manifest["verified"] and (out / "Dataset-Actions-Positions.txt").read_text() == ROWS
    with pytest.raises(DatasetError, match="exists already"):  # a finished download is never replaced
        download_armlab(out, url=f"{server}/Dataset-Actions-Positions.txt", sha256=DIGEST, rows=3, progress=False)


def test_cli_rows_bytes_and_cap(server, tmp_path, capsys):
    url = f"{server}/Dataset-Actions-Positions.txt"
    assert main(["dataset", "download", "armlab", "--out", str(tmp_path / "a"), "--url", url]) == 2
    assert "3 rows, the published file has 30,250" in capsys.readouterr().err
    assert main(["dataset", "download", "armlab", "--out", str(tmp_path / "b"), "--url", url, "--rows", "any",
                 "--bytes", str(len(ROWS)), "--max-bytes", "1000", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["rows"] == 3 and printed["expected_rows"] is None
    assert main(["dataset", "download", "armlab", "--out", str(tmp_path / "c"), "--url", url, "--rows", "any",
                 "--max-bytes", "10"]) == 2
    assert "over the size cap of 10 bytes" in capsys.readouterr().err


class _Trickle(BaseHTTPRequestHandler):
    """Announces 1,000 bytes and sends one every 0.05 s: no read ever times out."""

    def log_message(self, *args):
        pass

    def do_GET(self):
        self.send_response(200)
        self.send_header("Content-Length", "1000")
        self.end_headers()
        try:
            for _ in range(1000):
                self.wfile.write(b"0")
                self.wfile.flush()
                time.sleep(0.05)
        except OSError:
            pass  # the client gave up


def test_a_trickling_server_meets_the_download_deadline(tmp_path):
    """The probe: a server that trickled a byte every 2 s never timed out (the timeout resets at every byte)."""
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), _Trickle)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        started = time.monotonic()
        with pytest.raises(DownloadError, match="not finished by its deadline"):
            download_armlab(tmp_path / "d", url=f"http://127.0.0.1:{httpd.server_address[1]}/x.txt", sha256=None,
                            rows=None, size=None, progress=False, timeout=5.0, deadline=0.5, retries=0)
        assert time.monotonic() - started < 5.0  # well before the 50 s the trickle takes
        assert not (tmp_path / "d" / "Dataset-Actions-Positions.txt").exists()
    finally:
        httpd.shutdown()
        httpd.server_close()
