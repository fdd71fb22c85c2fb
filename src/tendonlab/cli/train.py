"""``tendonlab train supervised|rl``: the ``train`` group; each kind lives in ``cli/train_KIND.py``.

A module of :data:`TRAIN_KINDS` defines ``register_train(inner)`` that adds its parser to the group.
"""

from __future__ import annotations

from tendonlab.cli import train_rl, train_supervised
from tendonlab.cli._common import command_parser, subcommands

#: The kinds of ``tendonlab train``, in the order its help lists them.
TRAIN_KINDS = (train_rl, train_supervised)


def register(sub) -> None:
    p = command_parser(
        sub, "train",
        help="train a controller (supervised network, RL agent)",
        description="Train a controller and write it with its run folder (log.txt, config.toml for --config): "
                    "`train supervised` fits the inverse and forward networks to a dataset, `train rl` an RL agent.",
        examples=["tendonlab train supervised --data measured.csv --out model.safetensors", "tendonlab train rl --out agent"],
    )
    inner = subcommands(p, "train_kind", "KIND")
    for module in TRAIN_KINDS:
        module.register_train(inner)
