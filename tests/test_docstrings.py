"""Every public module, class, function and method of the library says what it does.

The command modules (``tendonlab.cli``) are covered by their ``--help`` texts instead.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "tendonlab"


def _missing(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    rel = path.relative_to(SRC)
    out = [] if ast.get_docstring(tree) else [f"{rel}: module"]
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
            if not ast.get_docstring(node):
                out.append(f"{rel}:{node.lineno} {node.name}")
            if isinstance(node, ast.ClassDef):
                for member in node.body:
                    if isinstance(member, (ast.FunctionDef, ast.AsyncFunctionDef)) and not member.name.startswith("_"):
                        if not ast.get_docstring(member):
                            out.append(f"{rel}:{member.lineno} {node.name}.{member.name}")
    return out


def test_every_public_name_has_a_docstring():
    missing = [m for path in sorted(SRC.rglob("*.py")) if "cli" not in path.relative_to(SRC).parts for m in _missing(path)]
    assert not missing, "public names without a docstring:\n" + "\n".join(missing)


def test_every_command_module_says_what_it_is_for():
    missing = [str(p.relative_to(SRC)) for p in sorted((SRC / "cli").glob("*.py")) if not ast.get_docstring(ast.parse(p.read_text()))]
    assert not missing, f"command modules without a docstring: {missing}"
