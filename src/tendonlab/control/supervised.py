"""Learned inverse and forward models (thesis section 4.3, Algorithm 5), in PyTorch.

A :class:`SupervisedModel` holds two small multilayer perceptrons trained on a
:class:`~tendonlab.data.Dataset`:

* the **inverse** network, target ``(N, 3)`` mm -> commands ``(N, n)`` mm. Its output layer is
  ``d = M * (sigmoid(r) - min_i sigmoid(r_i))`` (``M`` the rail): every output is on the rails and
  its smallest cable is exactly at zero by construction, nothing is clipped afterwards.
* the **forward** network, commands -> tip, used to refine the inverse's answer (``refine``
  Gauss-Newton steps on the predicted tip, :func:`~tendonlab.control.feedback.canonical_step`,
  open loop: no measurement) and to give Jacobians for closed-loop feedback.

Training (:func:`train`): inputs and outputs are normalised with statistics of the training split
only (saved with the model), Adam on mini-batches with a cosine learning-rate schedule, MSE loss;
the forward network's output layer is then solved in closed form (``readout="lstsq"``: linear
least squares on the last hidden features, float64), which gives the accuracy the targets need in
seconds instead of thousands of epochs. ``epochs=0`` with a wide single layer makes that a random-
feature network. The thesis's own recipe is the ``thesis`` preset (:data:`PRESETS`).

Checkpoints (:meth:`SupervisedModel.save`, :func:`load_model`) are one ``.safetensors`` file:
tensors plus a JSON header (config, normalisation, rails, frame, units, dataset fingerprint,
version); loading never unpickles.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from tendonlab.control.base import Controller, ControllerError
from tendonlab.jsonutil import to_jsonable
from tendonlab.kinematics.base import as_batch
from tendonlab.rails import Rails

FORMAT = "tendonlab-supervised"
FORMAT_VERSION = 1
ACTIVATIONS = ("tanh", "silu", "gelu", "relu", "softplus")


@dataclass(frozen=True)
class NetConfig:
    """One network: ``depth`` hidden layers of ``width`` units with ``activation``.

    ``init_scale`` multiplies PyTorch's default initialisation of the first layer (a random-
    feature network wants features that vary across the input range: 2-4).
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
    """Everything that decides a training run (saved in the checkpoint and the run folder)."""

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
    seed: int = 0
    # One torch thread: on a 2-core machine shared with other jobs, two OpenMP threads spin and
    # wait on each other (measured: 40 epochs of the default in 5 s with 1 thread, 40-80 s with 2).
    threads: int = 1

    def __post_init__(self) -> None:
        if self.readout not in ("lstsq", "adam"):
            raise ValueError(f"readout must be 'lstsq' or 'adam', got {self.readout!r}")
        for name in ("inverse_epochs", "forward_epochs", "batch", "refine", "threads"):
            value = getattr(self, name)
            if int(value) != value or value < (1 if name in ("batch", "threads") else 0):
                raise ValueError(f"{name} must be an integer >= {1 if name in ('batch', 'threads') else 0}, got {value}")
        if not (self.lr > 0):
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "TrainConfig":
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
    "fast": TrainConfig(
        inverse=NetConfig(depth=2, width=64, activation="tanh"),
        forward=NetConfig(depth=1, width=600, activation="tanh", init_scale=5.0),
        inverse_epochs=15,
        refine=3,
    ),
}
#: Training rows of the thesis (section 4.3): 29,600, the rest for testing.
THESIS_TRAIN_ROWS = 29600
#: Refinement: predicted misses below this are converged (mm); above RESTART_MM, restart from
#: the nearest training rows.
CONVERGED_MM = 1e-4
RESTART_MM = 0.3


# ------------------------------------------------------------------------------ numpy MLP
def _act(name: str, z: np.ndarray) -> np.ndarray:
    if name == "tanh":
        return np.tanh(z)
    if name == "relu":
        return np.maximum(z, 0.0)
    if name == "silu":
        return z / (1.0 + np.exp(-z))
    if name == "softplus":
        return np.logaddexp(0.0, z)
    from scipy.special import erf

    return 0.5 * z * (1.0 + erf(z / np.sqrt(2.0)))  # gelu (exact, as torch's default)


def _dact(name: str, z: np.ndarray) -> np.ndarray:
    if name == "tanh":
        return 1.0 - np.tanh(z) ** 2
    if name == "relu":
        return (z > 0).astype(z.dtype)
    if name in ("silu", "softplus"):
        s = 1.0 / (1.0 + np.exp(-z))
        return s * (1.0 + z * (1.0 - s)) if name == "silu" else s
    from scipy.special import erf

    return 0.5 * (1.0 + erf(z / np.sqrt(2.0))) + z * np.exp(-0.5 * z * z) / np.sqrt(2.0 * np.pi)


class NumpyMLP:
    """Inference of a trained MLP in float64 numpy: fast for one target (no torch dispatch)."""

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]], activation: str) -> None:
        self.layers = [(np.asarray(W, dtype=float), np.asarray(b, dtype=float)) for W, b in layers]
        self.activation = activation

    def __call__(self, x: np.ndarray) -> np.ndarray:
        h = x
        for W, b in self.layers[:-1]:
            h = _act(self.activation, h @ W.T + b)
        W, b = self.layers[-1]
        return h @ W.T + b

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``(N, out, in)`` d(output)/d(input)."""
        h = x
        J = None  # d(h)/d(x), (N, width, in); the identity before the first layer
        for W, b in self.layers[:-1]:
            z = h @ W.T + b
            WJ = W[None, :, :] if J is None else np.matmul(W, J)
            J = _dact(self.activation, z)[:, :, None] * WJ
            h = _act(self.activation, z)
        W = self.layers[-1][0]
        return np.broadcast_to(W, (x.shape[0],) + W.shape).copy() if J is None else np.matmul(W, J)


# ----------------------------------------------------------------------------- the model
@dataclass
class Normaliser:
    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, values: np.ndarray) -> "Normaliser":
        std = values.std(axis=0)
        return cls(values.mean(axis=0), np.where(std > 1e-12, std, 1.0))

    def to_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, data: dict) -> "Normaliser":
        return cls(np.asarray(data["mean"], dtype=float), np.asarray(data["std"], dtype=float))


class SupervisedModel:
    """Trained inverse and forward networks with their normalisation, rails and frame.

    ``inverse(targets)``: ``(N, 3)`` mm -> ``(N, n)`` mm canonical commands on the rails.
    ``forward(d)``: ``(N, n)`` mm -> ``(N, 3)`` mm; ``jacobian(d)``: ``(N, 3, n)``.
    Single ``(3,)`` / ``(n,)`` inputs give outputs without the batch axis.
    """

    def __init__(self, *, inverse_layers, forward_layers, config: TrainConfig, tip_norm: Normaliser, rails: Rails, frame: str,
                 metadata: dict | None = None, memory: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.config = config
        self.tip_norm = tip_norm
        self.rails = rails
        self.frame = frame
        self.metadata = dict(metadata or {})
        self._inv = NumpyMLP(inverse_layers, config.inverse.activation)
        self._fwd = NumpyMLP(forward_layers, config.forward.activation)
        self.memory = None
        self._tree = None
        self._tip_tree = None
        if memory is not None:
            self.set_memory(*memory)

    # The residual memory: the forward network is smooth, the measured map is not everywhere
    # (the ARM-Lab data has steps of several mm where the collection drifted). The model keeps
    # the network's residuals at its training commands and adds their Gaussian-weighted mean
    # near a command (weights exp(-(distance/scale)^2), fading to zero away from the data).
    def set_memory(self, actions: np.ndarray, residuals: np.ndarray) -> None:
        from scipy.spatial import cKDTree

        self.memory = (np.asarray(actions, dtype=float), np.asarray(residuals, dtype=float))
        self._tree = cKDTree(self.memory[0])
        # The training tips (network + residual): extra starting points of the refinement.
        self._tip_tree = cKDTree(self._fwd(self._d_in(self.memory[0])) * self.tip_norm.std + self.tip_norm.mean + self.memory[1])

    def _memory_term(self, d: np.ndarray) -> np.ndarray:
        if self._tree is None:
            return 0.0
        h = self.config.memory_scale
        dist, idx = self._tree.query(d, k=8, distance_upper_bound=3.0 * h)
        w = np.where(np.isfinite(dist), np.exp(-((np.where(np.isfinite(dist), dist, 0.0) / h) ** 2)), 0.0)
        idx = np.where(idx >= len(self.memory[0]), 0, idx)
        r = self.memory[1][idx]  # (N, k, 3)
        # The +0.05 pulls the correction towards zero where only far rows weigh in.
        return np.einsum("nk,nkj->nj", w, r) / (w.sum(axis=1, keepdims=True) + 0.05)

    @property
    def n_cables(self) -> int:
        return self.rails.n_cables

    # Inputs of both networks: targets normalised by the training statistics; commands mapped
    # from 0..M to -1..1 (the rail is known, so no statistics are needed).
    def _d_in(self, d: np.ndarray) -> np.ndarray:
        return d * (2.0 / self.rails.max_displacement) - 1.0

    def inverse_raw(self, targets) -> np.ndarray:
        """The inverse network alone (no refinement): ``(N, 3)`` mm -> ``(N, n)`` mm."""
        p, single = _points(targets)
        r = self._inv((p - self.tip_norm.mean) / self.tip_norm.std)
        s = 1.0 / (1.0 + np.exp(-r))
        d = self.rails.max_displacement * (s - s.min(axis=1, keepdims=True))
        return d[0] if single else d

    def forward(self, d) -> np.ndarray:
        arr, single = _commands(d, self.n_cables)
        tip = self._fwd(self._d_in(arr)) * self.tip_norm.std + self.tip_norm.mean + self._memory_term(arr)
        return tip[0] if single else tip

    def jacobian(self, d) -> np.ndarray:
        arr, single = _commands(d, self.n_cables)
        J = self._fwd.jacobian(self._d_in(arr)) * self.tip_norm.std[None, :, None] * (2.0 / self.rails.max_displacement)
        return J[0] if single else J

    def inverse(self, targets, *, refine: int | None = None) -> np.ndarray:
        """Commands for targets: the inverse network, then ``refine`` Gauss-Newton steps on the
        forward model's predicted tip (default: the trained config's ``refine``).

        Where the refined command still misses the target on the model by more than
        :data:`RESTART_MM`, the refinement is run again from the commands of the
        ``config.starts - 1`` training rows whose tips are nearest the target, and the command
        whose predicted tip is closest is kept: near a step in the measured map the network's
        start can be caught on the wrong side. A step that makes the predicted error worse is
        halved once, then refused.
        """
        p, single = _points(targets)
        d = self.inverse_raw(p)
        steps = self.config.refine if refine is None else int(refine)
        if steps == 0:
            return d[0] if single else d
        d, err = self._refine(d, p, steps)
        k = getattr(self.config, "starts", 1) - 1
        again = err > RESTART_MM
        if self._tip_tree is not None and k > 0 and again.any():
            q = p[again]
            _, idx = self._tip_tree.query(q, k=k)
            starts = self.memory[0][np.asarray(idx).reshape(len(q), k)].reshape(-1, self.n_cables)
            D, E = self._refine(starts, np.repeat(q, k, axis=0), steps)
            D, E = D.reshape(len(q), k, -1), E.reshape(len(q), k)
            best = np.argmin(E, axis=1)
            better = E[np.arange(len(q)), best] < err[again]
            rows = np.flatnonzero(again)[better]
            d[rows] = D[np.flatnonzero(better), best[better]]
        return d[0] if single else d

    def _refine(self, D: np.ndarray, P: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """Gauss-Newton on the forward model from commands ``D`` towards targets ``P``."""
        from tendonlab.kinematics.canonical import canonical_step

        D = D.copy()
        tips = self.forward(D)
        err = np.linalg.norm(tips - P, axis=1)
        for _ in range(steps):
            live = err > CONVERGED_MM
            if not live.any():
                break
            Dl, Pl, tl, el = D[live], P[live], tips[live], err[live]
            new = canonical_step(Dl, self.jacobian(Dl), Pl - tl, self.rails)
            new_tips = self.forward(new)
            new_err = np.linalg.norm(new_tips - Pl, axis=1)
            worse = new_err > el
            if worse.any():
                half = 0.5 * (new[worse] + Dl[worse])
                half = half - half.min(axis=1, keepdims=True)
                half_tips = self.forward(half)
                new[worse], new_tips[worse] = half, half_tips
                new_err[worse] = np.linalg.norm(half_tips - Pl[worse], axis=1)
                still = new_err > el
                new[still], new_tips[still], new_err[still] = Dl[still], tl[still], el[still]
            D[live], tips[live], err[live] = new, new_tips, new_err
        return D, err

    # -------------------------------------------------------------------------- files
    def to_header(self) -> dict:
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "tendonlab": _version(),
            "units": {"targets": "mm", "commands": "mm"},
            "frame": self.frame,
            "rails": self.rails.to_dict(),
            "config": self.config.to_dict(),
            "tip_normalisation": self.tip_norm.to_dict(),
            "metadata": self.metadata,
        }

    def save(self, path, *, overwrite: bool = False) -> Path:
        """One ``.safetensors`` file; refuses to replace an existing one unless ``overwrite``."""
        from safetensors.numpy import save_file

        path = Path(path)
        if path.exists() and not overwrite:
            raise ControllerError(f"{path}: exists already; not overwriting a model (choose another path)")
        path.parent.mkdir(parents=True, exist_ok=True)
        tensors = {}
        for prefix, net in (("inverse", self._inv), ("forward", self._fwd)):
            for i, (W, b) in enumerate(net.layers):
                tensors[f"{prefix}.{i}.weight"] = np.ascontiguousarray(W)
                tensors[f"{prefix}.{i}.bias"] = np.ascontiguousarray(b)
        if self.memory is not None:
            tensors["memory.actions"] = np.ascontiguousarray(self.memory[0])
            tensors["memory.residuals"] = np.ascontiguousarray(self.memory[1])
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        save_file(tensors, str(tmp), metadata={"tendonlab": json.dumps(self.to_header(), default=to_jsonable)})
        os.replace(tmp, path)
        return path

    def check_robot(self, robot) -> None:
        if robot.rails != self.rails:
            raise ControllerError(
                f"model trained for {self.rails.n_cables} cables on 0..{self.rails.max_displacement:g} mm rails; "
                f"{robot.name} has {robot.rails.n_cables} cables on 0..{robot.rails.max_displacement:g} mm"
            )


def load_model(path) -> SupervisedModel:
    """Load a checkpoint written by :meth:`SupervisedModel.save` (no pickle)."""
    from safetensors import safe_open

    path = Path(path)
    if not path.exists():
        raise ControllerError(f"{path}: no such model file")
    try:
        with safe_open(str(path), framework="numpy") as f:
            header = json.loads((f.metadata() or {}).get("tendonlab", "null"))
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as exc:  # safetensors raises several types on a damaged file
        raise ControllerError(f"{path}: not a readable safetensors model ({exc})") from None
    if isinstance(header, dict) and header.get("format") == "tendonlab-residual":
        from tendonlab.control.residual import load_residual

        return load_residual(path, header, tensors)
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ControllerError(f"{path}: not a tendonlab supervised model (format {header and header.get('format')!r})")
    if header.get("version", 0) > FORMAT_VERSION:
        raise ControllerError(f"{path}: model format version {header['version']} is newer than this tendonlab reads ({FORMAT_VERSION})")

    def layers(prefix: str):
        out, i = [], 0
        while f"{prefix}.{i}.weight" in tensors:
            out.append((tensors[f"{prefix}.{i}.weight"], tensors[f"{prefix}.{i}.bias"]))
            i += 1
        if not out:
            raise ControllerError(f"{path}: no {prefix} network in the file")
        return out

    rails = Rails(**header["rails"])
    return SupervisedModel(
        inverse_layers=layers("inverse"),
        forward_layers=layers("forward"),
        config=TrainConfig.from_dict(header["config"]),
        tip_norm=Normaliser.from_dict(header["tip_normalisation"]),
        rails=rails,
        frame=header.get("frame", "base"),
        metadata={**header.get("metadata", {}), "path": str(path), "format_version": header["version"]},
        memory=(tensors["memory.actions"], tensors["memory.residuals"]) if "memory.actions" in tensors else None,
    )


def _version() -> str:
    from tendonlab._version import __version__

    return __version__


def _points(p) -> tuple[np.ndarray, bool]:
    return as_batch(p, 3, "targets (mm)")


def _commands(d, n: int) -> tuple[np.ndarray, bool]:
    arr = np.asarray(d, dtype=float)
    single = arr.ndim == 1
    arr = np.atleast_2d(arr)
    if arr.ndim != 2 or arr.shape[1] != n:
        raise ValueError(f"commands: expected shape (N, {n}) mm, got {np.shape(d)}")
    return arr, single


# ------------------------------------------------------------------------------- training
@dataclass
class TrainResult:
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
            bar.set_postfix_str(f"{label} loss {train_curve[-1]:.2e}")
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


def train(dataset, config: TrainConfig | None = None, *, progress: bool = False, init: SupervisedModel | None = None, validation=None) -> TrainResult:
    """Train inverse and forward networks on ``dataset`` (a :class:`~tendonlab.data.Dataset`).

    ``validation``: a dataset for the validation curves and metrics; default: a seeded
    ``config.val_fraction`` split of ``dataset`` (statistics come from the training part only).
    ``init``: a model to fine-tune (its normalisation and architecture are kept).
    """
    import torch

    config = config or TrainConfig()
    started = time.perf_counter()
    torch.set_num_threads(max(1, min(config.threads, os.cpu_count() or 1)))
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    if validation is None and config.val_fraction > 0 and len(dataset) >= 20:
        train_set, validation = dataset.split(1.0 - config.val_fraction, seed=config.seed)
    else:
        train_set = dataset
    limit = float(dataset.metadata.get("max_displacement", 10.0))
    rails = Rails(dataset.n_cables, limit)
    if init is not None:
        if init.rails != rails:
            raise ControllerError(f"fine-tuning: the model has rails {init.rails}, the dataset {rails}")
        config = replace(config, inverse=init.config.inverse, forward=init.config.forward)
        tip_norm = init.tip_norm
    else:
        tip_norm = Normaliser.fit(train_set.tips)
    frame = str(dataset.metadata.get("frame", "base"))

    dtype = torch.float32
    P = torch.as_tensor((train_set.tips - tip_norm.mean) / tip_norm.std, dtype=dtype)
    D = torch.as_tensor(train_set.actions, dtype=dtype)
    Din = D * (2.0 / limit) - 1.0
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
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=max(total, 1), desc="train supervised", unit="epoch")
    history = {}
    history["inverse_train"], history["inverse_val"] = _adam(
        inv, inv_loss, P, D, Pv, Dv, epochs=config.inverse_epochs, lr=config.lr, batch=config.batch,
        weight_decay=config.weight_decay, generator=generator, torch=torch, bar=bar, label="inverse",
    )
    history["forward_train"], history["forward_val"] = _adam(
        fwd, fwd_loss, Din, P, Dvin, Pv, epochs=config.forward_epochs, lr=config.lr, batch=config.batch,
        weight_decay=config.weight_decay, generator=generator, torch=torch, bar=bar, label="forward",
    )
    if config.readout == "lstsq":
        _lstsq_readout(fwd, Din, P, config.ridge, torch)
        with torch.no_grad():
            history["forward_readout_train"] = float(fwd_loss(fwd(Din), P))
            if Pv is not None:
                history["forward_readout_val"] = float(fwd_loss(fwd(Dvin), Pv))
    if bar is not None:
        if total == 0:
            bar.update(1)
        bar.close()
    seconds = time.perf_counter() - started
    metadata = {
        "dataset_fingerprint": dataset.fingerprint(),
        "train_fingerprint": train_set.fingerprint(),
        "train_rows": len(train_set),
        "validation_rows": 0 if validation is None else len(validation),
        "dataset_source": str(dataset.metadata.get("source", "")),
        "robot": str(dataset.metadata.get("robot", "")),
        "structure": str(dataset.metadata.get("structure", "")),
        "train_seconds": round(seconds, 2),
        "fine_tuned_from": (init.metadata.get("path") or init.metadata.get("dataset_fingerprint")) if init is not None else None,
    }
    model = SupervisedModel(
        inverse_layers=_to_layers(inv), forward_layers=_to_layers(fwd), config=config,
        tip_norm=tip_norm, rails=rails, frame=frame, metadata=metadata,
    )
    if config.memory:
        model.set_memory(train_set.actions, train_set.tips - model.forward(train_set.actions))
    metrics = evaluate_offline(model, validation) if validation is not None and len(validation) else {}
    return TrainResult(model, history, metrics, seconds)


def evaluate_offline(model: SupervisedModel, dataset) -> dict:
    """Errors on a dataset without a robot: command error of the inverse (raw and refined, mm)
    and tip error of the forward network (mm), and the forward-predicted tip error of the inverse."""
    raw = model.inverse_raw(dataset.tips)
    refined = model.inverse(dataset.tips)
    fwd = model.forward(dataset.actions)
    return {
        "rows": len(dataset),
        "inverse_command_error_mean_mm": float(np.linalg.norm(raw - dataset.actions, axis=1).mean()),
        "refined_command_error_mean_mm": float(np.linalg.norm(refined - dataset.actions, axis=1).mean()),
        "forward_tip_error_mean_mm": float(np.linalg.norm(fwd - dataset.tips, axis=1).mean()),
        "forward_tip_error_max_mm": float(np.linalg.norm(fwd - dataset.tips, axis=1).max()),
        "refined_model_tip_error_mean_mm": float(np.linalg.norm(model.forward(refined) - dataset.tips, axis=1).mean()),
    }


# ----------------------------------------------------------------------------- controller
class SupervisedController(Controller):
    """The ``model:PATH`` controller: a :class:`SupervisedModel`'s inverse (refined) as commands."""

    def __init__(self, model: SupervisedModel, *, refine: int | None = None, name: str = "model", max_distance: float | None = 10.0) -> None:
        self.model = model
        self.max_distance = max_distance
        self.rails = model.rails
        self.frame = model.frame
        self.refine = refine
        self.name = name

    def predict(self, targets) -> np.ndarray:
        from tendonlab.control.analytic import refuse_far
        from tendonlab.kinematics.reachability import check_targets

        arr = np.asarray(targets, dtype=float)
        pts = check_targets(np.atleast_2d(arr))
        d = self.model.inverse(pts, refine=self.refine)
        if self.max_distance is not None:
            # The forward network's tip of the command: how far the target is from what it can reach.
            refuse_far(pts, self.model.forward(d), self.max_distance, self.name)
        return d[0] if arr.ndim == 1 else d

    def jacobian(self, d) -> np.ndarray:
        return self.model.jacobian(d)

    def forward(self, d) -> np.ndarray:
        return self.model.forward(d)

    def check_robot(self, robot) -> None:
        self.model.check_robot(robot)
        _check_frame(self, robot)


def _check_frame(controller, robot) -> None:
    frame = getattr(controller, "frame", None)
    if frame and getattr(robot, "frame", frame) != frame:
        raise ControllerError(
            f"{controller.name} works in the {frame!r} frame; {robot.name} measures in the {robot.frame!r} frame "
            "(a model trained on measured data drives the data twin or the bench; a simulated one a simulated robot)"
        )


def _model_kind(argument: str | None, options: dict) -> Controller:
    if not argument:
        raise ControllerError("controller SPEC 'model': needs a checkpoint path, e.g. model:runs/sl/model.safetensors")
    path, _, query = argument.partition("?")
    refine = None
    for item in filter(None, query.split("&")):
        key, _, value = item.partition("=")
        if key != "refine":
            raise ControllerError(f"controller SPEC 'model:{argument}': unknown option {item!r} (known: refine=K)")
        refine = int(value)
    max_distance = None if options.get("nearest") else options.get("max_distance", 10.0)
    return SupervisedController(load_model(path), refine=refine, name=f"model:{argument}", max_distance=max_distance)

