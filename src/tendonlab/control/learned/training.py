"""Training of the supervised models in PyTorch (thesis section 4.3, Algorithm 5).

Inputs and outputs are normalised with statistics of the training split only (saved with the
model), Adam on mini-batches with a cosine learning-rate schedule, MSE loss; the forward network's
output layer is then solved in closed form (``readout="lstsq"``: linear least squares on the last
hidden features, float64), which gives the accuracy the targets need in seconds instead of
thousands of epochs. ``epochs=0`` with a wide single layer makes that a random-feature network.
The thesis's own recipe is the ``thesis`` preset (:data:`~tendonlab.control.learned.config.PRESETS`).

Torch is imported when training starts, not with this module.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, replace

import numpy as np

from tendonlab.control.base import ControllerError
from tendonlab.control.learned.config import MIN_TRAIN_ROWS, MIN_VALIDATION_ROWS, NetConfig, TrainConfig
from tendonlab.control.learned.mlp import Normaliser
from tendonlab.control.learned.model import SupervisedModel, evaluate_offline
from tendonlab.errors import DatasetError
from tendonlab.progress import Progress

log = logging.getLogger(__name__)
from tendonlab.rails import Rails


def check_rows(train_rows: int, validation_rows: int, *, validate: bool, where: str = "training") -> None:
    """Refuse fewer than :data:`MIN_TRAIN_ROWS` training rows, and (``validate``: unless no
    validation was asked for) fewer than :data:`MIN_VALIDATION_ROWS` validation rows.

    Examples
    --------
    >>> check_rows(50, 5, validate=True)        # passes
    >>> check_rows(5, 0, validate=False)
    Traceback (most recent call last):
    ...
    tendonlab.errors.DatasetError: training: 5 training rows, at least 10 are needed
    """
    if train_rows < MIN_TRAIN_ROWS:
        raise DatasetError(f"{where}: {train_rows} training rows, at least {MIN_TRAIN_ROWS} are needed")
    if validate and validation_rows < MIN_VALIDATION_ROWS:
        raise DatasetError(f"{where}: {validation_rows} validation rows, at least {MIN_VALIDATION_ROWS} needed; use more "
                           "rows, or a validation fraction of 0 (--val-fraction 0) to train without validation")


@dataclass
class TrainResult:
    """A training run: the model, its loss curves per epoch, validation metrics (mm), seconds.

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.control.learned.config import NetConfig, TrainConfig
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                              # (61, 3) mm
    >>> data = Dataset(actions, ConstantCurvature().forward(actions))     # tips (61, 3) mm, base frame
    >>> tiny = TrainConfig(inverse=NetConfig(1, 16), forward=NetConfig(1, 64, init_scale=5.0), inverse_epochs=1, val_fraction=0)
    >>> result = train_supervised(data, tiny)
    >>> sorted(result.history)
    ['forward_readout_train', 'forward_train', 'forward_val', 'inverse_train', 'inverse_val']
    >>> len(result.history["inverse_train"]), result.metrics, result.model.rails   # no validation: no metrics
    (1, {}, Rails(n_cables=3, max_displacement=10.0))
    """

    model: SupervisedModel
    history: dict  # loss curves: {"inverse_train": [...], "inverse_val": [...], "forward_train": ..., ...}
    metrics: dict
    seconds: float


def _torch_mlp(cfg: NetConfig, n_in: int, n_out: int, torch):
    acts = {"tanh": torch.nn.Tanh, "silu": torch.nn.SiLU, "gelu": torch.nn.GELU, "relu": torch.nn.ReLU, "softplus": torch.nn.Softplus}
    layers, width_in = [], n_in
    for _ in range(cfg.depth):
        layers += [torch.nn.Linear(width_in, cfg.width), acts[cfg.activation]()]
        width_in = cfg.width
    layers.append(torch.nn.Linear(width_in, n_out))
    net = torch.nn.Sequential(*layers)
    with torch.no_grad():
        first = net[0]
        first.weight.mul_(cfg.init_scale)
        first.bias.mul_(cfg.init_scale)
    return net


def _to_layers(net) -> list[tuple[np.ndarray, np.ndarray]]:
    import torch

    return [(m.weight.detach().double().numpy().copy(), m.bias.detach().double().numpy().copy()) for m in net if isinstance(m, torch.nn.Linear)]


def _from_layers(net, layers) -> None:
    import torch

    linears = [m for m in net if isinstance(m, torch.nn.Linear)]
    if len(linears) != len(layers):
        raise ControllerError(f"fine-tuning: the checkpoint has {len(layers)} layers, the config {len(linears)}")
    with torch.no_grad():
        for m, (W, b) in zip(linears, layers):
            if tuple(m.weight.shape) != W.shape:
                raise ControllerError(f"fine-tuning: layer shape {W.shape} in the checkpoint, {tuple(m.weight.shape)} in the config")
            m.weight.copy_(torch.as_tensor(W, dtype=m.weight.dtype))
            m.bias.copy_(torch.as_tensor(b, dtype=m.bias.dtype))


def _adam(net, loss_fn, X, Y, Xv, Yv, *, epochs, lr, batch, weight_decay, generator, torch, bar=None, label=""):
    """Mini-batch Adam with a cosine schedule; returns (train curve, val curve) per epoch."""
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(epochs, 1), eta_min=lr * 0.01)
    n = len(X)
    train_curve, val_curve = [], []
    for _ in range(epochs):
        perm = torch.randperm(n, generator=generator)
        total = 0.0
        for j in range(0, n, batch):
            idx = perm[j:j + batch]
            opt.zero_grad()
            loss = loss_fn(net(X[idx]), Y[idx])
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        sched.step()
        train_curve.append(total / n)
        if Xv is not None and len(Xv):
            with torch.no_grad():
                val_curve.append(float(loss_fn(net(Xv), Yv)))
        if bar is not None:
            bar.update(1)
            bar.set_postfix(**{f"{label}_loss": f"{train_curve[-1]:.2e}"})
    if epochs:
        log.info("%s network: %d epochs on %d rows, train loss %.3g%s", label, epochs, n, train_curve[-1],
                 f", validation loss {val_curve[-1]:.3g}" if val_curve else "")
    return train_curve, val_curve


def _lstsq_readout(net, X, Y, ridge, torch) -> None:
    """Solve the output layer of ``net`` for inputs ``X`` and targets ``Y`` (float64 ridge)."""
    with torch.no_grad():
        H = net[:-1](X).double()
        H1 = torch.cat([H, torch.ones(len(H), 1, dtype=torch.float64)], dim=1)
        G = H1.T @ H1
        G += ridge * torch.trace(G) / len(G) * torch.eye(len(G), dtype=torch.float64)
        sol = torch.linalg.solve(G, H1.T @ Y.double())
        net[-1].weight.copy_(sol[:-1].T.to(net[-1].weight.dtype))
        net[-1].bias.copy_(sol[-1].to(net[-1].bias.dtype))


def train_supervised(dataset, config: TrainConfig | None = None, *, progress: bool = False, init: SupervisedModel | None = None,
                     validation=None, forward_data=None) -> TrainResult:
    """Train inverse and forward networks on ``dataset`` (a :class:`~tendonlab.data.Dataset`:
    commands ``(N, n)`` mm, tips ``(N, 3)`` mm).

    ``validation``: a dataset for the validation curves and metrics; default: a seeded
    ``config.val_fraction`` split of ``dataset`` (statistics come from the training part only).
    ``init``: a model to fine-tune (its normalisation and architecture are kept).
    ``forward_data``: more rows (same cables, rails and frame) for the forward network only. A
    robot with more than three cables reaches a target with many commands: the inverse network
    learns one of them per target from ``dataset`` (rows of one secondary objective, e.g. least
    pull), the forward network also learns the rest of the rail box from these rows (a grid).

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.control.learned.config import NetConfig, TrainConfig
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                              # (61, 3) mm
    >>> data = Dataset(actions, ConstantCurvature().forward(actions))     # tips (61, 3) mm, base frame
    >>> tiny = TrainConfig(inverse=NetConfig(1, 16), forward=NetConfig(1, 64, init_scale=5.0), inverse_epochs=1, val_fraction=0)
    >>> result = train_supervised(data, TrainConfig(inverse=NetConfig(1, 16), forward=NetConfig(1, 64, init_scale=5.0),
    ...                                              inverse_epochs=2, val_fraction=0.2))
    >>> result.metrics["rows"], result.model.metadata["train_rows"]             # the seeded 20 % split
    (12, 49)
    >>> d = result.model.inverse(data.tips[:3])                                 # (3, 3) mm
    >>> d.shape, bool((d.min(axis=1) == 0).all())                               # canonical commands
    ((3, 3), True)
    """
    import torch

    config = config or TrainConfig()
    started = time.perf_counter()
    torch.set_num_threads(max(1, min(config.threads, os.cpu_count() or 1)))
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    if validation is None and config.val_fraction > 0:
        if len(dataset) < 20:
            raise DatasetError(f"training: {len(dataset)} rows are too few to split off a validation part "
                               f"(val_fraction {config.val_fraction:g} needs at least 20 rows here); pass a validation "
                               "dataset, or set val_fraction=0 to train without one")
        train_set, validation = dataset.split(1.0 - config.val_fraction, seed=config.seed)
    else:
        train_set = dataset
    check_rows(len(train_set), 0 if validation is None else len(validation), validate=validation is not None or config.val_fraction > 0)
    limit = dataset.rails.max_displacement
    rails = Rails(dataset.n_cables, limit)
    if forward_data is not None and (forward_data.rails != rails or forward_data.frame != dataset.frame):
        raise DatasetError(f"training: forward_data has {forward_data.rails.n_cables} cables on 0..{forward_data.rails.max_displacement:g} mm "
                           f"in the {forward_data.frame!r} frame; the dataset {rails.n_cables} on 0..{limit:g} mm in the {dataset.frame!r} frame")
    if init is not None:
        if init.rails != rails:
            raise ControllerError(f"fine-tuning: the model has rails {init.rails}, the dataset {rails}")
        config = replace(config, inverse=init.config.inverse, forward=init.config.forward)
        tip_norm = init.tip_norm
    else:
        tip_norm = Normaliser.fit(train_set.tips)
    frame = dataset.frame

    dtype = torch.float32
    P = torch.as_tensor((train_set.tips - tip_norm.mean) / tip_norm.std, dtype=dtype)
    D = torch.as_tensor(train_set.actions, dtype=dtype)
    fwd_actions, fwd_tips = train_set.actions, train_set.tips
    if forward_data is not None:
        fwd_actions = np.concatenate([fwd_actions, forward_data.actions])
        fwd_tips = np.concatenate([fwd_tips, forward_data.tips])
    Fin = torch.as_tensor(fwd_actions * (2.0 / limit) - 1.0, dtype=dtype)
    Fout = torch.as_tensor((fwd_tips - tip_norm.mean) / tip_norm.std, dtype=dtype)
    if validation is not None and len(validation):
        Pv = torch.as_tensor((validation.tips - tip_norm.mean) / tip_norm.std, dtype=dtype)
        Dv = torch.as_tensor(validation.actions, dtype=dtype)
        Dvin = Dv * (2.0 / limit) - 1.0
    else:
        Pv = Dv = Dvin = None

    inv = _torch_mlp(config.inverse, 3, dataset.n_cables, torch)
    fwd = _torch_mlp(config.forward, dataset.n_cables, 3, torch)
    if init is not None:
        _from_layers(inv, init._inv.layers)
        _from_layers(fwd, init._fwd.layers)

    def inv_out(r):
        s = torch.sigmoid(r)
        return limit * (s - s.min(dim=1, keepdim=True).values)

    def inv_loss(r, d):  # MSE in mm^2 of the valid command
        return ((inv_out(r) - d) ** 2).mean()

    def fwd_loss(y, p):  # MSE of the normalised tip
        return ((y - p) ** 2).mean()

    total = config.inverse_epochs + (config.forward_epochs if config.readout == "adam" or config.forward_epochs else 0)
    bar = Progress(max(total, 1), desc="train supervised", unit="epoch", enabled=progress)
    history = {}
    history["inverse_train"], history["inverse_val"] = _adam(
        inv, inv_loss, P, D, Pv, Dv, epochs=config.inverse_epochs, lr=config.lr, batch=config.batch,
        weight_decay=config.weight_decay, generator=generator, torch=torch, bar=bar, label="inverse",
    )
    history["forward_train"], history["forward_val"] = _adam(
        fwd, fwd_loss, Fin, Fout, Dvin, Pv, epochs=config.forward_epochs, lr=config.lr, batch=config.batch,
        weight_decay=config.weight_decay, generator=generator, torch=torch, bar=bar, label="forward",
    )
    if config.readout == "lstsq":
        _lstsq_readout(fwd, Fin, Fout, config.ridge, torch)
        with torch.no_grad():
            history["forward_readout_train"] = float(fwd_loss(fwd(Fin), Fout))
            if Pv is not None:
                history["forward_readout_val"] = float(fwd_loss(fwd(Dvin), Pv))
    if total == 0:
        bar.update(1)
    bar.close()
    seconds = time.perf_counter() - started
    log.info("trained on %d rows in %.1f s", len(train_set), seconds)
    metadata = {
        "dataset_fingerprint": dataset.fingerprint(),
        "train_fingerprint": train_set.fingerprint(),
        "train_rows": len(train_set),
        "forward_only_rows": 0 if forward_data is None else len(forward_data),
        "forward_data_fingerprint": None if forward_data is None else forward_data.fingerprint(),
        "validation_rows": 0 if validation is None else len(validation),
        "dataset_source": str(dataset.metadata.get("source", "")),
        "robot": str(dataset.metadata.get("robot", "")),
        "structure": str(dataset.metadata.get("structure", "")),
        "fine_tuned_from": (init.metadata.get("path") or init.metadata.get("dataset_fingerprint")) if init is not None else None,
    }
    model = SupervisedModel(
        inverse_layers=_to_layers(inv), forward_layers=_to_layers(fwd), config=config,
        tip_norm=tip_norm, rails=rails, frame=frame, metadata=metadata,
    )
    if config.memory:
        model.set_memory(fwd_actions, fwd_tips - model.forward(fwd_actions))
    metrics = evaluate_offline(model, validation) if validation is not None and len(validation) else {}
    return TrainResult(model, history, metrics, seconds)

