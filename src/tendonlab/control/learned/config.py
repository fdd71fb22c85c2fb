"""What decides a supervised training run: the network and training configs, the named presets,
and the constants of the refinement (all lengths mm)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

ACTIVATIONS = ("tanh", "silu", "gelu", "relu", "softplus")
#: Secondary objectives of the inverse (more than three cables leave a target's command redundant):
#: ``none`` (the refined network's command), ``least-pull`` (the least total pull on the forward model)
#: or ``least-taut-pull`` (the least total pull among the commands that keep every cable taut).
OBJECTIVES = ("none", "least-pull", "least-taut-pull")


@dataclass(frozen=True)
class NetConfig:
    """One network: ``depth`` hidden layers of ``width`` units with ``activation``.

    ``init_scale`` multiplies PyTorch's default initialisation of the first layer (a random-
    feature network wants features that vary across the input range: 2-4).

    Examples
    --------
    >>> NetConfig(depth=1, width=64)
    NetConfig(depth=1, width=64, activation='tanh', init_scale=1.0)
    >>> NetConfig(activation="sigmoid")
    Traceback (most recent call last):
    ...
    ValueError: activation 'sigmoid' is not one of tanh, silu, gelu, relu, softplus
    """

    depth: int = 2
    width: int = 128
    activation: str = "tanh"
    init_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation {self.activation!r} is not one of {', '.join(ACTIVATIONS)}")
        if int(self.depth) != self.depth or self.depth < 1 or int(self.width) != self.width or self.width < 1:
            raise ValueError(f"depth and width must be integers >= 1, got depth={self.depth}, width={self.width}")


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a training run (saved in the checkpoint and the run folder).

    ``lr`` is Adam's learning rate, ``batch`` rows per mini-batch, ``ridge`` the relative ridge of
    the closed-form readout, ``memory_scale`` mm of command, ``refine`` Gauss-Newton steps at
    predict time. ``objective`` (one of :data:`OBJECTIVES`): ``least-pull`` makes the refinement
    the least-total-pull search on the forward model (:func:`~tendonlab.kinematics.redundancy.least_pull`,
    ``refine`` steps per stage) from the network's command and ``starts - 1`` training rows; for
    robots with more than three cables, trained on rows of least pull. ``least-taut-pull``: the
    same among the commands that keep every cable taut
    (:func:`~tendonlab.kinematics.redundancy.least_taut_pull`), the robot's segments of
    ``cables_per_segment`` cables each and compressed by at least ``taut_margin`` mm, trained on
    rows of least taut pull.

    Examples
    --------
    >>> config = TrainConfig(inverse_epochs=5, refine=0)
    >>> config.inverse, config.to_dict()["forward"]["width"], TrainConfig.from_dict(config.to_dict()) == config
    (NetConfig(depth=2, width=96, activation='tanh', init_scale=1.0), 1500, True)
    >>> TrainConfig(lr=0)
    Traceback (most recent call last):
    ...
    ValueError: lr must be > 0, got 0
    """

    inverse: NetConfig = field(default_factory=lambda: NetConfig(depth=2, width=96, activation="tanh"))
    forward: NetConfig = field(default_factory=lambda: NetConfig(depth=1, width=1500, activation="tanh", init_scale=5.0))
    inverse_epochs: int = 40
    forward_epochs: int = 0
    lr: float = 3e-3
    batch: int = 512
    weight_decay: float = 0.0
    readout: str = "lstsq"  # forward output layer: "lstsq" (closed form) or "adam"
    ridge: float = 1e-6
    val_fraction: float = 0.1
    refine: int = 3  # Gauss-Newton steps on the forward model at predict time
    memory: bool = True  # keep the forward network's training residuals (see SupervisedModel)
    memory_scale: float = 0.1  # mm of command: length scale of the residual memory's weights
    starts: int = 3  # refinement starts: the inverse network's answer + the nearest training rows
    objective: str = "none"
    cables_per_segment: int = 3  # the segment layout that decides which commands are taut (least-taut-pull)
    taut_margin: float = 0.0  # mm each segment stays compressed by (least-taut-pull)
    seed: int = 0
    # One torch thread: on a 2-core machine shared with other jobs, two OpenMP threads spin and
    # wait on each other (measured: 40 epochs of the default in 5 s with 1 thread, 40-80 s with 2).
    threads: int = 1

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, got {self.objective!r}")
        if self.readout not in ("lstsq", "adam"):
            raise ValueError(f"readout must be 'lstsq' or 'adam', got {self.readout!r}")
        for name in ("inverse_epochs", "forward_epochs", "batch", "refine", "threads", "cables_per_segment"):
            value = getattr(self, name)
            least = 1 if name in ("batch", "threads", "cables_per_segment") else 0
            if int(value) != value or value < least:
                raise ValueError(f"{name} must be an integer >= {least}, got {value}")
        if not (self.taut_margin >= 0.0):
            raise ValueError(f"taut_margin must be mm >= 0, got {self.taut_margin}")
        if not (self.lr > 0):
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")

    def to_dict(self) -> dict:
        """The config as plain JSON values (nested dicts for the two networks)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "TrainConfig":
        """The inverse of :meth:`to_dict`."""
        data = dict(data)
        for key in ("inverse", "forward"):
            if isinstance(data.get(key), dict):
                data[key] = NetConfig(**data[key])
        return cls(**data)


#: Named recipes. ``thesis``: Algorithm 5 -- Adam, MSE, 2000 epochs, three hidden layers, no
#: closed-form readout and no refinement (the open-loop network of the thesis).
PRESETS: dict[str, TrainConfig] = {
    "default": TrainConfig(),
    "thesis": TrainConfig(
        inverse=NetConfig(depth=3, width=64, activation="relu"),
        forward=NetConfig(depth=3, width=64, activation="relu"),
        inverse_epochs=2000,
        forward_epochs=2000,
        lr=1e-3,
        batch=32,
        readout="adam",
        refine=0,
    ),
    # More than three cables: the inverse learns the least-pull rows, the wider forward network
    # the whole rail box (rows of a grid besides them), the refinement keeps the least pull.
    "redundant": TrainConfig(
        inverse=NetConfig(depth=2, width=128, activation="tanh"),
        forward=NetConfig(depth=1, width=3000, activation="tanh", init_scale=1.5),
        inverse_epochs=60,
        refine=8,
        starts=3,
        objective="least-pull",
    ),
    "fast": TrainConfig(
        inverse=NetConfig(depth=2, width=64, activation="tanh"),
        forward=NetConfig(depth=1, width=600, activation="tanh", init_scale=5.0),
        inverse_epochs=15,
        refine=3,
    ),
}
#: Fewest training rows a supervised model is trained on, and fewest validation rows a run with
#: ``val_fraction > 0`` must keep (a run without validation is asked for by ``val_fraction=0``).
MIN_TRAIN_ROWS = 10
MIN_VALIDATION_ROWS = 1
#: Training rows of the thesis (section 4.3): 29,600, the rest for testing.
THESIS_TRAIN_ROWS = 29600
#: Refinement: predicted misses below this are converged (mm); above RESTART_MM, restart from
#: the nearest training rows.
CONVERGED_MM = 1e-4
RESTART_MM = 0.3
