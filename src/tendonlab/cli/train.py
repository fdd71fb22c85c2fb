"""``tendonlab train supervised|rl``: the ``train`` group; each kind lives in ``cli/train_KIND.py``.

A ``train_KIND`` module defines ``register_train(inner)`` that adds its parser to the group.
"""

from __future__ import annotations

import importlib
import pkgutil


def register(sub) -> None:
    p = sub.add_parser("train", help="train a controller (supervised network, RL agent)")
    inner = p.add_subparsers(dest="train_kind", metavar="KIND")
    inner.required = True
    import tendonlab.cli as pkg

    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("train_"):
            importlib.import_module(f"{pkg.__name__}.{info.name}").register_train(inner)
