"""``tendonlab train supervised|rl``: the ``train`` group; each kind lives in ``cli/train_KIND.py``.

A module of :data:`TRAIN_KINDS` defines ``register_train(inner)`` that adds its parser to the group.
"""

from __future__ import annotations

from tendonlab.cli import train_rl, train_supervised

#: The kinds of ``tendonlab train``, in the order its help lists them.
TRAIN_KINDS = (train_rl, train_supervised)


def register(sub) -> None:
    p = sub.add_parser("train", help="train a controller (supervised network, RL agent)")
    inner = p.add_subparsers(dest="train_kind", metavar="KIND")
    inner.required = True
    for module in TRAIN_KINDS:
        module.register_train(inner)
