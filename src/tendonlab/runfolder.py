"""What every run folder holds besides its results: ``log.txt`` and ``config.toml``.

A run (a training, a collection, a follow, a homing test, a report) writes into a folder of its
own. :func:`run_log` attaches a :class:`logging.FileHandler` for ``FOLDER/log.txt`` to the
``tendonlab`` logger for the length of the run (appending: a resumed run adds to the log of the
interrupted one). :func:`write_config` writes ``FOLDER/config.toml``: the command, its options as
the command line resolved them (defaults included), and a ``[run]`` table with the resolved
settings, the versions of tendonlab, numpy, torch and Python, the git revision of the tendonlab
checkout (absent when tendonlab is not run from one) and the start time. The options part is
valid input to ``--config``: ``tendonlab COMMAND --config FOLDER/config.toml`` runs the same run
again (flags given on the command line win over the file). :func:`read_config` reads one back.
"""

from __future__ import annotations

import contextlib
import logging
import platform
import subprocess
import tomllib
from collections.abc import Iterator
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import tomli_w

from tendonlab._version import __version__
from tendonlab.atomic import write_text
from tendonlab.reading import read_capped

#: File names of a run folder's log and configuration.
LOG_FILE = "log.txt"
CONFIG_FILE = "config.toml"
#: Table of ``config.toml`` that describes the run and is not read back as options.
RUN_TABLE = "run"
#: Format of the lines of ``log.txt``.
LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


@contextlib.contextmanager
def run_log(folder, *, level: int = logging.INFO, append: bool = True) -> Iterator[Path]:
    """``with run_log(folder):`` every record of the ``tendonlab`` loggers at ``level`` or above
    is written to ``folder/log.txt`` until the block ends, after what it held (``append``) or in
    place of it. Creates ``folder``; yields the log path.

    Example::

        with run_log("runs/follow-1"):
            follow(...)          # bench resends, milestones and progress lines land in log.txt
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOG_FILE
    handler = logging.FileHandler(path, mode="a" if append else "w", encoding="utf-8")
    handler.setLevel(level)
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    logger = logging.getLogger("tendonlab")
    previous = logger.level
    if logger.getEffectiveLevel() > level:
        logger.setLevel(level)
    logger.addHandler(handler)
    try:
        yield path
    finally:
        logger.removeHandler(handler)
        logger.setLevel(previous)
        handler.close()


def versions() -> dict[str, str]:
    """The versions a run depends on: tendonlab, numpy, torch (when installed; read without
    importing it) and Python, e.g. ``{"tendonlab": "0.1.0", "numpy": "2.4.6", ...}``.

    Examples
    --------
    >>> v = versions()
    >>> {"tendonlab", "numpy", "python"} <= set(v)
    True
    """
    found = {"tendonlab": __version__}
    for name in ("numpy", "torch"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            found[name] = metadata.version(name)
    found["python"] = platform.python_version()
    return found


def git_revision() -> dict[str, object] | None:
    """``{"revision": SHA, "dirty": bool}`` of the git checkout tendonlab's code is in, or None
    when it is not in one (an installed package) or git is not there.

    Examples
    --------
    >>> info = git_revision()
    >>> info is None or sorted(info) == ["dirty", "revision"]
    True
    """
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if sha.returncode != 0:
            return None
        top = subprocess.run(["git", "-C", str(here), "rev-parse", "--show-toplevel"], capture_output=True, text=True, timeout=10)
        if top.returncode != 0 or not here.is_relative_to(Path(top.stdout.strip()).resolve()):
            return None
        status = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no", "--", "."],
                                capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return {"revision": sha.stdout.strip(), "dirty": bool(status.stdout.strip()) if status.returncode == 0 else True}


def _tomlable(value):
    """``value`` as TOML can hold it: None dropped from tables, tuples as lists, other objects as text."""
    if isinstance(value, dict):
        return {str(k): _tomlable(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_tomlable(v) for v in value if v is not None]
    if isinstance(value, (bool, int, float, str)):
        return value
    if hasattr(value, "item"):  # a numpy scalar
        return _tomlable(value.item())
    return str(value)


def write_config(folder, command: str, options: dict, *, settings: dict | None = None) -> Path:
    """Write ``folder/config.toml`` (atomically): ``command`` (e.g. ``"train supervised"``), the
    ``options`` (flag name without dashes -> value; None values are left out, so the command's
    default applies) and a ``[run]`` table: ``settings`` (what the run resolved them to), the
    :func:`versions`, the :func:`git_revision` and the time. Returns the path.

    Examples
    --------
    >>> path = write_config("m.run", "train supervised", {"data": "d.csv", "seed": 0, "epochs": None})
    >>> path.name
    'config.toml'
    >>> read_config(path)
    ('train supervised', {'data': 'd.csv', 'seed': 0})
    """
    run: dict = {"started": datetime.now(timezone.utc).isoformat(timespec="seconds"), "versions": versions()}
    git = git_revision()
    if git is not None:
        run["git"] = git
    if settings:
        run["settings"] = settings
    body = {"command": command, **{k: v for k, v in options.items() if k not in ("command", RUN_TABLE)}, RUN_TABLE: run}
    head = (f"# The configuration of a `tendonlab {command}` run. `tendonlab {command} --config THIS_FILE` runs it\n"
            "# again; options given on the command line win over the file. The [run] table is a record only.\n")
    return write_text(Path(folder) / CONFIG_FILE, head + tomli_w.dumps(_tomlable(body)))


def read_config(path) -> tuple[str | None, dict]:
    """``(command or None, options)`` of a TOML config file (a run's ``config.toml`` or one
    written by hand: top-level keys are options; the ``[run]`` table is ignored). Refuses a file
    that is not valid TOML, naming it and the reason.

    Examples
    --------
    >>> _ = write_config("m.run", "train supervised", {"data": "d.csv", "seed": 0})
    >>> read_config("m.run/config.toml")
    ('train supervised', {'data': 'd.csv', 'seed': 0})
    >>> read_config("missing.toml")
    Traceback (most recent call last):
    ...
    ValueError: --config missing.toml: no such file
    """
    path = Path(path)
    try:
        data = tomllib.loads(read_capped(path, what="config file").decode("utf-8"))
    except FileNotFoundError:
        raise ValueError(f"--config {path}: no such file") from None
    except IsADirectoryError:
        raise ValueError(f"--config {path}: a folder, not a file; give its config.toml ({path / 'config.toml'})") from None
    except OSError as exc:
        raise ValueError(f"--config {path}: cannot be read ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"--config {path}: not a valid TOML file ({exc})") from None
    command = data.pop("command", None)
    data.pop(RUN_TABLE, None)
    if command is not None and not isinstance(command, str):
        raise ValueError(f"--config {path}: 'command' must be text, got {command!r}")
    return command, data
