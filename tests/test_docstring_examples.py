"""Every public function and class of the library shows an example, and every example runs.

An example is a doctest (``>>>`` lines with the expected output) in the docstring, or, for the
few that need something this machine does not have (a motion-capture PC, a PLC on a serial
port), an ``Example::`` block (the top-level ones among them are run by ``test_docs_site``).
The doctests of every module run here, each module in a fresh temporary working folder so that
examples that write files write them there.
"""

from __future__ import annotations

import ast
import doctest
import importlib
import re
from pathlib import Path

import numpy as np
import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "tendonlab"


def _public_modules() -> list[Path]:
    out = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC)
        if "cli" in rel.parts or any(p.startswith("_") and p != "__init__.py" for p in rel.parts):
            continue
        out.append(path)
    return out


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _without_example(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    rel = path.relative_to(SRC)
    out = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
            if not re.search(r">>>|Example::", ast.get_docstring(node) or ""):
                out.append(f"{rel}:{node.lineno} {node.name}")
    return out


def missing_examples(package: str = "") -> list[str]:
    """``module:line name`` of each public function or class under ``package`` without an example."""
    return [m for path in _public_modules() if str(path.relative_to(SRC)).startswith(package) for m in _without_example(path)]


def test_every_public_function_and_class_shows_an_example():
    missing = missing_examples()
    assert not missing, f"{len(missing)} public names without an example in their docstring:\n" + "\n".join(missing)


def test_examples_sit_in_an_examples_section():
    """The site renders docstrings numpy-style: ``>>>`` lines outside an ``Examples`` section
    would show as quoted text instead of code."""
    bare = []
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                doc = ast.get_docstring(node) or ""
                head = doc.split(">>>", 1)[0]
                if ">>>" in doc and head.strip() and not re.search(r"^Examples\n-+\s*$", head, re.M):
                    bare.append(f"{path.relative_to(SRC)}:{getattr(node, 'lineno', 1)} {getattr(node, 'name', 'module')}")
    assert not bare, "doctests before any 'Examples' section:\n" + "\n".join(bare)


MODULES = [_module_name(p) for p in _public_modules() if ">>>" in p.read_text()]


@pytest.mark.parametrize("name", MODULES)
def test_the_examples_run(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = [t for t in finder.find(module, name, extraglobs={"np": np}) if t.examples]
    # Only the module's own objects: a name imported from elsewhere is tested where it lives.
    tests = [t for t in tests if t.filename and Path(t.filename).resolve() == Path(module.__file__).resolve()]
    assert tests, f"{name}: no doctest found although the source has '>>>'"
    failed = []
    for test in tests:
        result = runner.run(test, out=lambda s: failed.append(s))
        del result
    assert not failed, "".join(failed)


if __name__ == "__main__":  # python tests/test_docstring_examples.py [PACKAGE]: what is left to write
    import sys

    left = missing_examples(sys.argv[1] if len(sys.argv) > 1 else "")
    print("\n".join(left) + f"\n{len(left)} without an example")
