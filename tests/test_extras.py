"""A command or class that needs an optional extra names the extra to install when its module is
missing (the module hidden here by a ``None`` entry in ``sys.modules``, as an uninstalled one)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tendonlab.extras import EXTRAS, MissingExtraError, missing_extra_message, require

#: A module of an extra hidden, then a command run: what it must say.
HIDDEN = {
    "rich": (["view", "--robot", "sim:structure1", "--port", "0", "--duration", "1"], "view"),
    "viser": (["view", "--robot", "sim:structure1", "--port", "0", "--duration", "1"], "view"),
    "pymodbus": (["bench", "serve", "--modbus-tcp", "--port", "0", "--duration", "1"], "modbus"),
}


def _run_hidden(module: str, code: str) -> subprocess.CompletedProcess:
    prelude = f"import sys; sys.modules[{module!r}] = None\n"
    return subprocess.run([sys.executable, "-c", prelude + code], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("module", sorted(HIDDEN))
def test_a_command_without_its_extra_names_the_extra_in_one_line(module):
    argv, extra = HIDDEN[module]
    done = _run_hidden(module, f"from tendonlab.cli import main; raise SystemExit(main({argv!r}))")
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr and done.stderr.count("\n") == 1, done.stderr
    assert f'pip install "tendonlab[{extra}]"' in done.stderr and f"{module} is not installed" in done.stderr


@pytest.mark.parametrize(("module", "code", "extra"), [
    ("viser", "from tendonlab.view import Console", "view"),
    ("viser", "from tendonlab.view import Replay", "view"),
    ("pandas", "from tendonlab.data import Dataset; import numpy as np; Dataset(np.zeros((1, 3)), np.zeros((1, 3))).to_pandas()",
     "pandas"),
    ("numba", "from tendonlab.control.learned.memory import use_compiled; use_compiled(True, 1)", "fast"),
    ("pymodbus", "from tendonlab.bench.modbus_map import require_pymodbus; require_pymodbus()", "modbus"),
])
def test_a_class_without_its_extra_raises_an_error_that_names_it(module, code, extra):
    done = _run_hidden(module, code)
    assert done.returncode == 1
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("tendonlab.extras.MissingExtraError:") and f'pip install "tendonlab[{extra}]"' in last, last


def test_every_extra_module_names_an_extra_of_the_package():
    import tomllib
    from pathlib import Path

    extras = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert set(EXTRAS.values()) <= set(extras)
    assert require("json", "reading").__name__ == "json"
    assert missing_extra_message(ModuleNotFoundError("x", name="nope")) is None
    assert issubclass(MissingExtraError, ImportError)
