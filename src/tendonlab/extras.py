"""The optional extras: which module comes from which ``pip install "tendonlab[EXTRA]"``.

A command or class that needs a module of an extra imports it through :func:`require`, and the
CLI turns any :class:`ModuleNotFoundError` for such a module into one line naming the extra
(:func:`missing_extra_message`), so a user without it is told what to install, not shown a
traceback.
"""

from __future__ import annotations

import importlib

__all__ = ["EXTRAS", "MissingExtraError", "missing_extra_message", "require"]

#: Top-level module -> the extra of pyproject.toml that installs it.
EXTRAS = {
    "viser": "view",
    "rich": "view",
    "pymodbus": "modbus",
    "pandas": "pandas",
    "numba": "fast",
    "tensorboard": "tensorboard",
    "psycopg": "postgres",
    "mkdocs": "docs",
}


class MissingExtraError(ImportError):
    """A module of an optional extra that is not installed: names the extra to install.

    Examples
    --------
    >>> issubclass(MissingExtraError, ImportError)
    True
    """


def missing_extra_message(exc: BaseException, what: str = "this") -> str | None:
    """The one-line install hint for ``exc`` (an :class:`ImportError`) when the module it could
    not import belongs to an extra, else None.

    Examples
    --------
    >>> missing_extra_message(ModuleNotFoundError("No module named 'viser'", name="viser"), "tendonlab view")
    'tendonlab view needs the optional extra [view] (viser is not installed): pip install "tendonlab[view]"'
    >>> print(missing_extra_message(ModuleNotFoundError("No module named 'nope'", name="nope")))
    None
    """
    if isinstance(exc, MissingExtraError):
        return str(exc)
    name = getattr(exc, "name", None)
    if not isinstance(exc, ImportError) or not name:
        return None
    top = name.split(".")[0]
    extra = EXTRAS.get(top)
    if extra is None:
        return None
    return f'{what} needs the optional extra [{extra}] ({top} is not installed): pip install "tendonlab[{extra}]"'


def require(module: str, what: str):
    """Import ``module`` (a module of an extra in :data:`EXTRAS`) for ``what`` (the command or
    class that needs it), or raise :class:`MissingExtraError` naming the extra to install.

    Examples
    --------
    >>> require("json", "reading JSON").__name__
    'json'
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        message = missing_extra_message(exc, what)
        if message is None:
            raise
        raise MissingExtraError(message, name=getattr(exc, "name", None)) from None
