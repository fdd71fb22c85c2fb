"""``dataset download``: against a local HTTP server (no network), digest checks, never overwriting."""

from __future__ import annotations

import hashlib
import json
import threading
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest
from numpy.testing import assert_allclose

from tendonlab.cli import main
from tendonlab.data import DatasetError, read_dataset
from tendonlab.data.download import ARMLAB_SHA256, DownloadError, download_armlab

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
    manifest = download_armlab(out, url=f"{server}/Dataset-Actions-Positions.txt", sha256=DIGEST, progress=False)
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
    manifest = download_armlab(tmp_path / "d", url=f"{server}/Dataset-Actions-Positions.txt", sha256=None, progress=False)
    assert manifest["verified"] is False and manifest["expected_sha256"] is None
    assert "unverified" in manifest["note"]


def test_refuses_to_overwrite_and_bad_inputs(server, tmp_path):
    url = f"{server}/Dataset-Actions-Positions.txt"
    download_armlab(tmp_path / "d", url=url, sha256=DIGEST, progress=False)
    with pytest.raises(DatasetError, match="exists already"):
        download_armlab(tmp_path / "d", url=url, sha256=DIGEST, progress=False)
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
    assert main(["dataset", "download", "armlab", "--out", str(out), "--url", url, "--sha256", DIGEST]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["verified"] is True
    assert np.isclose(read_dataset(out / "armlab.parquet").tips[2, 2], 276.9)
    assert main(["dataset", "download", "armlab", "--out", str(tmp_path / "x"), "--url", url, "--sha256", "0" * 64]) == 2
    assert "does not match" in capsys.readouterr().err
