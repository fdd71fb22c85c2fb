"""Names of a package that load on first use (PEP 562): the one implementation for every package
that keeps a heavy dependency (torch, gymnasium) behind a public name."""

from __future__ import annotations

from collections.abc import Callable

from tendonlab.extras import require


def lazy_names(package: str, namespace: dict, exports: dict[str, str]) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``: ``exports`` maps a public name to the module that
    defines it; a name is imported on first access and then kept in ``namespace`` (the package's
    ``globals()``), so later look-ups are plain attribute reads."""

    def __getattr__(name: str):
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        # A module of an optional extra that is not installed: the error names the extra.
        value = getattr(require(module, f"{package}.{name}"), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
