"""The documentation site builds with ``mkdocs build --strict`` and its API reference lists every
public name of the library with its docstring.

The public names are those ``test_docstrings`` requires a docstring of: module-level functions and
classes without a leading underscore, and their public methods. The exported top-level API
(``tendonlab.__init__``) also shows an example in each docstring.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src" / "tendonlab"


def documented_modules():
    sys.path.insert(0, str(REPO / "docs" / "hooks"))
    try:
        import api_reference
    finally:
        sys.path.pop(0)
    return [m for modules in api_reference.public_modules().values() for m in modules]


def public_names(module: str) -> list[str]:
    rel = Path(*module.split(".")[1:])
    path = SRC / rel / "__init__.py" if (SRC / rel).is_dir() else SRC / rel.with_suffix(".py")
    if (SRC / rel).is_dir():
        return []  # a package page shows its docstring; the names are under their modules
    tree = ast.parse(path.read_text())
    names = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
            names.append(f"{module}.{node.name}")
            if isinstance(node, ast.ClassDef):
                names += [f"{module}.{node.name}.{m.name}" for m in node.body
                          if isinstance(m, (ast.FunctionDef, ast.AsyncFunctionDef)) and not m.name.startswith("_")]
    return names


def test_every_public_module_has_a_reference_entry():
    listed = set(documented_modules())
    modules = set()
    for path in SRC.rglob("*.py"):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if any(p.startswith("_") or p == "cli" for p in parts[1:]):
            continue
        modules.add(".".join(parts))
    assert modules == listed, (sorted(modules - listed), sorted(listed - modules))


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    if importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("mkdocstrings") is None:
        if os.environ.get("CI"):
            pytest.fail("mkdocs and mkdocstrings are needed in CI (pip install '.[docs]')")
        pytest.skip("mkdocs/mkdocstrings not installed (pip install '.[docs]')")
    out = tmp_path_factory.mktemp("site")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)], cwd=REPO,
                          capture_output=True, text=True, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"}, timeout=600)
    assert done.returncode == 0, done.stderr[-4000:]
    return out


def test_the_site_builds_strict_and_lists_every_public_name(site):
    html = "\n".join(p.read_text() for p in (site / "reference").rglob("*.html"))
    anchors = set(re.findall(r'id="(tendonlab[\w.]*)"', html))
    missing = [name for module in documented_modules() for name in [module, *public_names(module)] if name not in anchors]
    assert not missing, "names missing from the API reference:\n" + "\n".join(missing)


def test_every_guide_page_is_built(site):
    for page in ["getting-started", "guide/models", "guide/robots", "guide/data", "guide/supervised", "guide/rl",
                 "guide/follow", "guide/experiments", "tuning", "results", "bench-protocol", "kinematics"]:
        assert (site / page / "index.html").exists(), page


def test_the_top_level_api_shows_an_example_each():
    import tendonlab

    missing = []
    for name, module in tendonlab._EXPORTS.items():
        obj = getattr(importlib.import_module(module), name)
        doc = obj.__doc__ or ""
        if not re.search(r"Example|>>>|::\n", doc):
            missing.append(name)
    assert not missing, f"exported names without an example in their docstring: {missing}"


#: Exported names whose example needs hardware (a Motive PC on the network).
EXAMPLE_NEEDS_HARDWARE = {"make_tracker"}


def example_code(doc: str) -> str:
    """The indented block after ``Example::`` in a docstring, dedented."""
    import textwrap

    block = doc.split("Example::", 1)[1].split("\n")
    body = [line for line in block[1:]]
    # The block ends at the first line indented less than its first code line.
    code = [line for line in body if line.strip()]
    indent = len(code[0]) - len(code[0].lstrip())
    out = []
    for line in body:
        if line.strip() and len(line) - len(line.lstrip()) < indent:
            break
        out.append(line)
    return textwrap.dedent("\n".join(out))


@pytest.mark.parametrize("name", sorted(__import__("tendonlab")._EXPORTS))
def test_the_top_level_examples_run(name, tmp_path, monkeypatch, armlab_csv_or_none):
    import tendonlab

    if name in EXAMPLE_NEEDS_HARDWARE:
        pytest.skip(f"{name}'s example talks to a motion-capture PC")
    obj = getattr(importlib.import_module(tendonlab._EXPORTS[name]), name)
    if "Example::" not in obj.__doc__:
        import doctest

        found = doctest.DocTestFinder(recurse=False).find(obj, name, globs={"np": __import__("numpy"), name: obj})
        assert found and found[0].examples, f"{name}: no example"
        failures = doctest.DocTestRunner().run(found[0]).failed
        assert failures == 0
        return
    code = example_code(obj.__doc__)
    if "../shared/data/armlab/measured.csv" in code:
        if armlab_csv_or_none is None:
            pytest.skip("the example reads the ARM-Lab data")
        code = code.replace("../shared/data/armlab/measured.csv", str(armlab_csv_or_none))
    monkeypatch.chdir(tmp_path)
    namespace = {n: getattr(tendonlab, n) for n in tendonlab._EXPORTS}
    if "circle.csv" in code and "load_trajectory" in code:
        tendonlab.circle_from_model(tendonlab.ConstantCurvature()).save(tmp_path / "circle.csv")
    try:
        exec(compile(code, f"<{name} example>", "exec"), namespace)
    except tendonlab.rails.RailError as exc:
        # The Rails example shows a refusal on purpose, on its last line.
        assert name == "Rails" and "12" in str(exc), exc
