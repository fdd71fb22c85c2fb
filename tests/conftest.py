"""Shared fixtures. Tests that need the ARM-Lab data skip when ``../shared`` is not beside the clone."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ARMLAB_CSV = REPO.parent / "shared" / "data" / "armlab" / "measured.csv"


@pytest.fixture
def armlab_csv() -> Path:
    if not ARMLAB_CSV.exists():
        pytest.skip(f"ARM-Lab data not found at {ARMLAB_CSV}")
    return ARMLAB_CSV


@pytest.fixture
def armlab_csv_or_none() -> Path | None:
    return ARMLAB_CSV if ARMLAB_CSV.exists() else None


# A throwaway PostgreSQL server on loopback for the shared-storage tests: Debian's `postgresql`
# package (installed by .ci/run) gives the binaries; the server lives in a temporary folder and is
# stopped after the session. CI sets TENDONLAB_REQUIRE_POSTGRES=1 so that a missing server fails
# instead of skipping; TENDONLAB_POSTGRES_URL points the tests at a server of one's own instead.
POSTGRES_BINARIES = ("initdb", "pg_ctl", "createdb")


def _postgres_bindir():
    import glob
    import shutil

    for candidate in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True):
        if all(Path(candidate, b).exists() for b in POSTGRES_BINARIES):
            return Path(candidate)
    found = shutil.which("initdb")
    return Path(found).parent if found else None


def _no_postgres(reason: str):
    import os

    if os.environ.get("TENDONLAB_REQUIRE_POSTGRES"):
        pytest.fail(f"PostgreSQL required (TENDONLAB_REQUIRE_POSTGRES is set) but: {reason}")
    pytest.skip(f"no PostgreSQL server for the shared-storage test: {reason} (install Debian's postgresql)")


@pytest.fixture(scope="session")
def postgres_url():
    import os
    import shutil
    import socket
    import subprocess
    import tempfile

    if os.environ.get("TENDONLAB_POSTGRES_URL"):
        yield os.environ["TENDONLAB_POSTGRES_URL"]
        return
    try:
        import psycopg  # noqa: F401  (SQLAlchemy's default PostgreSQL driver, used by Optuna)
    except ImportError:
        _no_postgres("the psycopg driver is not installed (pip install '.[test]')")
    bindir = _postgres_bindir()
    if bindir is None:
        _no_postgres("initdb/pg_ctl not found")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    root = Path(tempfile.mkdtemp(prefix="tendonlab-pg-"))
    # initdb refuses to run as root: run the server as Debian's postgres user then.
    as_user = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []
    if as_user:
        shutil.chown(root, "postgres")
    data = root / "data"

    def pg(*cmd):
        return subprocess.run([*as_user, *cmd], capture_output=True, text=True, timeout=120)

    done = pg(str(bindir / "initdb"), "-D", str(data), "-U", "postgres", "--auth=trust", "-E", "UTF8")
    if done.returncode != 0:
        shutil.rmtree(root, ignore_errors=True)
        _no_postgres(f"initdb failed: {done.stderr.strip()[-500:]}")
    options = f"-c listen_addresses=127.0.0.1 -p {port} -k {root}"
    done = pg(str(bindir / "pg_ctl"), "-D", str(data), "-o", options, "-l", str(root / "server.log"), "-w", "start")
    if done.returncode != 0:
        log = (root / "server.log").read_text() if (root / "server.log").exists() else ""
        shutil.rmtree(root, ignore_errors=True)
        _no_postgres(f"the server did not start: {done.stderr.strip()[-300:]} {log[-300:]}")
    try:
        done = pg(str(bindir / "createdb"), "-h", "127.0.0.1", "-p", str(port), "-U", "postgres", "tendonlab")
        assert done.returncode == 0, done.stderr
        yield f"postgresql://postgres@127.0.0.1:{port}/tendonlab"
    finally:
        pg(str(bindir / "pg_ctl"), "-D", str(data), "-m", "fast", "-w", "stop")
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture
def accept_edit():
    """``accept_edit(path)``: what the refusal of an edited CSV says to do when the edit is one's
    own, drop the sidecar's record of the bytes tendonlab wrote (the reader's other checks then
    judge the file)."""
    return _accept_edit


def _accept_edit(path) -> None:
    import json as _json

    from tendonlab.data.sidecar import sidecar_path

    side = sidecar_path(path)
    content = _json.loads(side.read_text())
    content.pop("data", None)
    side.write_text(_json.dumps(content))
