"""MkDocs hook: one API-reference page per tendonlab package, generated from the source tree.

Every public module (no leading underscore; the ``cli`` package is documented by its ``--help``)
gets a ``::: module`` block that mkdocstrings renders from the docstrings, so a module added to the
package appears in the reference without anyone editing a page.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.structure.files import File

SRC = Path(__file__).resolve().parents[2] / "src"
PACKAGE = SRC / "tendonlab"


def public_modules() -> dict[str, list[str]]:
    """Package dotted name -> its public modules (the package itself first)."""
    pages: dict[str, list[str]] = {}
    for init in sorted(PACKAGE.rglob("__init__.py")):
        pkg = init.parent
        parts = pkg.relative_to(SRC).parts
        if any(p.startswith("_") or p == "cli" for p in parts[1:]):
            continue
        name = ".".join(parts)
        modules = [name]
        modules += [f"{name}.{p.stem}" for p in sorted(pkg.glob("*.py")) if not p.stem.startswith("_")]
        pages[name] = modules
    # Top-level modules of the base layer go on the tendonlab page with the public API.
    return pages


def page_path(package: str) -> str:
    if package == "tendonlab":
        return "reference/index.md"
    return f"reference/{package.removeprefix('tendonlab.').replace('.', '/')}.md"


def page_text(package: str, modules: list[str]) -> str:
    title = "API reference" if package == "tendonlab" else f"`{package}`"
    lines = [f"# {title}", ""]
    if package == "tendonlab":
        lines += [
            "Generated from the docstrings. Units: mm, rad, s; arrays batch-first. Packages:", "",
            *[f"- [`{p}`]({Path(page_path(p)).relative_to('reference').as_posix()})" for p in public_modules() if p != "tendonlab"],
            "",
        ]
    for module in modules:
        lines += [f"::: {module}", "    options:", "      show_root_heading: true", "      show_root_full_path: true"]
        # A package's page shows its own docstring; its names are rendered under the module that
        # defines them (the package re-exports would show each one twice).
        lines += ["      members: false", ""] if module == package else [""]
    return "\n".join(lines)


def on_files(files, config):
    for package, modules in public_modules().items():
        files.append(File.generated(config, page_path(package), content=page_text(package, modules)))
    return files
