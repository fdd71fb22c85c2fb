"""The package's structure: layers that point one way, no cycles, lazy imports only where justified.

The layer order and its reasons are in docs/architecture.md; the contracts are in pyproject.toml.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "tendonlab"

#: Modules allowed above about 400 lines, each one cohesive concept (docs/architecture.md says why).
LARGE_MODULES: dict[str, str] = {
    "bench/link.py": "its code is under 400 lines; the examples in its docstrings (one per public name) take it past 420",
    "experiments/repeatability.py": "its code is under 400 lines; the examples in its docstrings (one per public name) take it past 420",
    "experiments/reproduce.py": "its code is under 400 lines; the examples in its docstrings (one per public name) take it past 420",
    "experiments/workspace_compare.py": "its code is under 400 lines; the examples in its docstrings (one per public name) take it past 420",
    "kinematics/pcc.py": "its code is under 300 lines; the examples in its docstrings (one per public name) take it past 420",
    "kinematics/redundancy.py": "its code is under 300 lines; the examples in its docstrings (one per public name) take it past 420",
}


def _own_modules():
    return sorted(p for p in SRC.rglob("*.py"))


def test_import_contracts_are_kept():
    """import-linter: the layer contract and the no-cycle contract of pyproject.toml."""
    pytest.importorskip("importlinter.cli", reason="import-linter is a test dependency")
    # In a child process: import-linter configures logging with dictConfig, which would disable
    # every logger this test process has already created (tendonlab's among them).
    code = subprocess.run([sys.executable, "-c", (
        "import sys; from importlinter.cli import lint_imports; "
        f"sys.exit(lint_imports(config_filename={str(ROOT / 'pyproject.toml')!r}, no_cache=True, no_logo=True))"
    )], capture_output=True, text=True, timeout=300)
    assert code.returncode == 0, "lint-imports found a broken contract:\n" + code.stdout[-3000:]


def _function_local_own_imports(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for sub in ast.walk(node):
            if isinstance(sub, ast.ImportFrom) and sub.module and sub.module.startswith("tendonlab") and sub.level == 0:
                yield sub
            elif isinstance(sub, ast.Import) and any(a.name.startswith("tendonlab") for a in sub.names):
                yield sub


def test_function_local_imports_of_own_modules_say_why():
    """An import of a tendonlab module inside a function hides a cycle unless a heavy optional
    dependency sits behind it (torch, gymnasium, SB3, optuna, pyserial, natnet): each such import
    carries a ``# lazy: <reason>`` comment on its line."""
    unexplained = []
    for path in _own_modules():
        lines = path.read_text().splitlines()
        for node in _function_local_own_imports(path):
            text = " ".join(lines[node.lineno - 1 : (node.end_lineno or node.lineno)])
            if "# lazy:" not in text:
                unexplained.append(f"{path.relative_to(ROOT)}:{node.lineno}: {lines[node.lineno - 1].strip()}")
    assert not unexplained, "function-local imports without a '# lazy: reason' comment:\n" + "\n".join(unexplained)


def test_modules_stay_small():
    too_long = []
    for path in _own_modules():
        name = str(path.relative_to(SRC))
        n = len(path.read_text().splitlines())
        if n > 420 and name not in LARGE_MODULES:
            too_long.append(f"{name}: {n} lines")
    assert not too_long, "modules over ~400 lines (split them, or name them in LARGE_MODULES with a reason):\n" + "\n".join(too_long)


def test_importing_the_package_and_cheap_factories_loads_no_heavy_dependency():
    """``import tendonlab`` and building the analytic controller and a simulated robot load neither
    torch nor gymnasium nor stable-baselines3 (the public API is lazy)."""
    code = (
        "import sys, tendonlab\n"
        "from tendonlab import make_controller, make_robot\n"
        "make_controller('cc'); make_robot('sim:structure1', seed=0)\n"
        "heavy = [m for m in ('torch', 'gymnasium', 'stable_baselines3', 'optuna') if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
