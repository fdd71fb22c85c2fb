"""The model as a prior (thesis future work): a calibrated physical model plus a learned correction.

``tip(d) = prior(d) + g(d)``: ``prior`` is a model calibrated to the training rows (tracker frame;
:data:`PRIOR_KINDS`: the constant-curvature model of :func:`tendonlab.kinematics.calibration.
calibrate`, or the Cosserat rod of :func:`tendonlab.kinematics.cosserat_calibration.
calibrate_cosserat`), ``g`` a small network fitted to what the prior gets wrong. The inverse starts at the prior's analytic inverse (nearest
reachable point) and takes Gauss-Newton steps on the corrected forward map
(:func:`~tendonlab.control.feedback.canonical_step`), so its commands are canonical and on the
rails by construction. With few measured rows the prior carries the shape of the workspace and
the network only a smooth, small correction: that is what makes it learn from hundreds of rows
where a pure network needs thousands.

The correction network is one tanh layer of random features with a ridge-regularised
least-squares readout (float64), its ridge chosen by a seeded 5-fold cross-validation over a
short grid; residuals are normalised by their training statistics, saved with the model.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from tendonlab.control.base import ControllerError
from tendonlab.control.learned.checkpoint import RESIDUAL, build, check_layers, header_field, pack_layers, unpack_layers, write_checkpoint
from tendonlab.control.learned.config import ACTIVATIONS
from tendonlab.control.learned.mlp import Normaliser, NumpyMLP
from tendonlab.data import Dataset
from tendonlab.frames import FRAMES
from tendonlab.kinematics.base import InvertibleModel
from tendonlab.kinematics.calibrated import CalibratedModel
from tendonlab.kinematics.calibration import calibrate
from tendonlab.kinematics.canonical import canonical_step
from tendonlab.rails import Rails


@dataclass(frozen=True)
class ResidualConfig:
    """The correction network: ``width`` random tanh features; their scale (how fast they vary
    over the rails) and the readout's ridge are chosen together by cross-validation among
    ``init_scales`` and ``ridges``; ``refine`` Gauss-Newton steps at predict time, ``seed``.

    Examples
    --------
    >>> ResidualConfig(width=20, refine=2)
    ResidualConfig(width=20, init_scales=(0.75, 1.0, 1.5), ridges=(1e-06, 0.0001, 0.001, 0.01, 0.1), refine=2, seed=0)
    """

    width: int = 400
    init_scales: tuple = (0.75, 1.0, 1.5)
    ridges: tuple = (1e-6, 1e-4, 1e-3, 1e-2, 1e-1)
    refine: int = 4
    seed: int = 0


class ResidualModel:
    """Calibrated prior plus correction; same interface as
    :class:`~tendonlab.control.learned.model.SupervisedModel`: ``forward`` ``(N, n)`` mm ->
    ``(N, 3)`` mm, ``jacobian`` ``(N, 3, n)``, ``inverse`` ``(N, 3)`` mm -> ``(N, n)`` mm.

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                                    # (61, 3) mm
    >>> tips = ConstantCurvature().forward(actions) + [100.0, 0.0, 0.0]         # (61, 3) mm, "measured"
    >>> model = train_residual(Dataset(actions, tips, {"frame": "tracker"}), ResidualConfig(width=20))
    >>> d = model.inverse(tips[[5, 17]])                                       # (2, 3) mm
    >>> np.round(d, 2), actions[[5, 17]]
    (array([[0. , 2.5, 0. ], [0. , 7.5, 5. ]]), array([[0. , 2.5, 0. ], [0. , 7.5, 5. ]]))
    >>> model.forward(d).shape, model.jacobian(d).shape, model.frame
    ((2, 3), (2, 3, 3), 'tracker')
    """

    def __init__(self, prior: InvertibleModel, correction: NumpyMLP, res_norm: Normaliser, rails: Rails, *, config: ResidualConfig,
                 frame: str = "tracker", metadata: dict | None = None) -> None:
        self.prior = prior
        self.correction = correction
        self.res_norm = res_norm
        self.rails = rails
        self.config = config
        self.frame = frame
        self.metadata = dict(metadata or {})

    def _d_in(self, d):
        return d * (2.0 / self.rails.max_displacement) - 1.0

    def forward(self, d) -> np.ndarray:
        """Tips ``(N, 3)`` mm of commands ``(N, n)`` mm: prior plus correction."""
        arr = np.atleast_2d(np.asarray(d, dtype=float))
        tip = np.asarray(self.prior.forward(arr)) + self.correction(self._d_in(arr)) * self.res_norm.std + self.res_norm.mean
        return tip[0] if np.ndim(d) == 1 else tip

    def jacobian(self, d) -> np.ndarray:
        """``(N, 3, n)`` d(tip)/d(command) (mm/mm) of :meth:`forward`."""
        arr = np.atleast_2d(np.asarray(d, dtype=float))
        J = np.asarray(self.prior.jacobian(arr)) + self.correction.jacobian(self._d_in(arr)) * self.res_norm.std[None, :, None] * (2.0 / self.rails.max_displacement)
        return J[0] if np.ndim(d) == 1 else J

    def inverse(self, targets, *, refine: int | None = None, with_tips: bool = False):
        """Commands ``(N, n)`` mm for targets ``(N, 3)`` mm: the prior's nearest reachable answer,
        then ``refine`` Gauss-Newton steps on :meth:`forward` (default: the config's);
        ``with_tips``: also return the tips :meth:`forward` gives for them ``(N, 3)`` mm."""
        p = np.atleast_2d(np.asarray(targets, dtype=float))
        d = np.asarray(self.prior.inverse(p, on_miss="project"))
        for _ in range(self.config.refine if refine is None else int(refine)):
            d = canonical_step(d, self.jacobian(d), p - self.forward(d), self.rails)
        single = np.ndim(targets) == 1
        out = d[0] if single else d
        if not with_tips:
            return out
        tips = self.forward(d)
        return out, (tips[0] if single else tips)

    inverse_raw = inverse

    # -------------------------------------------------------------------------- files
    def save(self, path, *, overwrite: bool = False) -> Path:
        """One ``.safetensors`` file; refuses to replace an existing one unless ``overwrite``."""
        header = {
            "units": {"targets": "mm", "commands": "mm"},
            "frame": self.frame, "rails": self.rails.to_dict(), "config": {**asdict(self.config), "ridges": list(self.config.ridges), "init_scales": list(self.config.init_scales)},
            "activation": self.correction.activation, "prior": self.prior.to_dict(),
            "residual_normalisation": self.res_norm.to_dict(), "metadata": self.metadata,
        }
        return write_checkpoint(path, RESIDUAL, header, pack_layers("correction", self.correction.layers), overwrite=overwrite)


def load_residual(path, header: dict, tensors: dict) -> ResidualModel:
    """The residual model of a checkpoint's header and tensors (read by
    :func:`~tendonlab.control.learned.checkpoint.read_checkpoint`); every field is checked.

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                                    # (61, 3) mm
    >>> tips = ConstantCurvature().forward(actions) + [100.0, 0.0, 0.0]         # (61, 3) mm, "measured"
    >>> model = train_residual(Dataset(actions, tips, {"frame": "tracker"}), ResidualConfig(width=20))
    >>> from tendonlab.control.learned.checkpoint import read_checkpoint
    >>> fmt, header, tensors = read_checkpoint(model.save("residual.safetensors"))
    >>> fmt.name, load_residual("residual.safetensors", header, tensors).config.width
    ('tendonlab-residual', 20)
    """
    cfg = dict(header_field(header, "config", dict, path))
    for key in ("ridges", "init_scales"):
        if key in cfg:
            cfg[key] = tuple(header_field(cfg, key, list, path))
    config = build(ResidualConfig, cfg, path, "config")
    rails = build(Rails, header_field(header, "rails", dict, path), path, "rails")
    try:
        prior = CalibratedModel.from_dict(header_field(header, "prior", dict, path), where=str(path))
    except (TypeError, KeyError, ValueError) as exc:
        raise ControllerError(f"{path}: field 'prior': {exc}") from None
    layers = unpack_layers(tensors, "correction")
    if not layers:
        raise ControllerError(f"{path}: no correction network in the file")
    check_layers(layers, rails.n_cables, 3, path, "correction network")
    activation = header_field(header, "activation", str, path, default="tanh")
    if activation not in ACTIVATIONS:
        raise ControllerError(f"{path}: field 'activation': {activation!r} is not one of {', '.join(ACTIVATIONS)}")
    net = NumpyMLP(layers, activation)
    return ResidualModel(
        prior, net, load_normaliser(header_field(header, "residual_normalisation", dict, path), path, "residual_normalisation"),
        rails, config=config, frame=load_frame(header, path, "tracker"),
        metadata={**header_field(header, "metadata", dict, path, default={}), "path": str(path)},
    )


def load_normaliser(data: dict, path, what: str) -> Normaliser:
    """A stored :class:`Normaliser` of 3 finite means and positive standard deviations.

    Examples
    --------
    >>> load_normaliser({"mean": [0, 0, 100], "std": [1, 1, 2]}, "m.safetensors", "tip_normalisation").std
    array([1., 1., 2.])
    >>> load_normaliser({"mean": [0, 0, 0], "std": [1, 0, 1]}, "m.safetensors", "tip_normalisation")
    Traceback (most recent call last):
    ...
    tendonlab.control.base.ControllerError: m.safetensors: field 'tip_normalisation': mean [0.0, 0.0, 0.0] and std [1.0, 0.0, 1.0] must be 3 finite numbers each, std > 0
    """
    try:
        norm = Normaliser.from_dict(data)
    except (KeyError, TypeError, ValueError) as exc:
        raise ControllerError(f"{path}: field {what!r}: {exc!r} is missing or not numbers") from None
    if norm.mean.shape != (3,) or norm.std.shape != (3,) or not np.isfinite(norm.mean).all() or not (norm.std > 0).all() \
            or not np.isfinite(norm.std).all():
        raise ControllerError(f"{path}: field {what!r}: mean {norm.mean.tolist()} and std {norm.std.tolist()} "
                              "must be 3 finite numbers each, std > 0")
    return norm


def load_frame(header: dict, path, default: str) -> str:
    """A stored model's frame: ``"base"`` or ``"tracker"`` (``default`` if absent).

    Examples
    --------
    >>> load_frame({}, "m.safetensors", "base"), load_frame({"frame": "tracker"}, "m.safetensors", "base")
    ('base', 'tracker')
    >>> load_frame({"frame": "world"}, "m.safetensors", "base")
    Traceback (most recent call last):
    ...
    tendonlab.control.base.ControllerError: m.safetensors: field 'frame': 'world' is not one of base, tracker
    """
    frame = header_field(header, "frame", str, path, default=default)
    if frame not in FRAMES:
        raise ControllerError(f"{path}: field 'frame': {frame!r} is not one of {', '.join(FRAMES)}")
    return frame


def _features(X: np.ndarray, A: np.ndarray, c: np.ndarray) -> np.ndarray:
    return np.tanh(X @ A.T + c)


#: The calibrated models a residual model can be trained on (``prior=`` of :func:`train_residual`).
PRIOR_KINDS = ("cc", "cosserat")


def calibrated_prior(dataset: Dataset, kind: str = "cc") -> InvertibleModel:
    """The model of ``kind`` (:data:`PRIOR_KINDS`) calibrated to every row of ``dataset``
    (tracker frame), the prior of a residual model.

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                                    # (61, 3) mm
    >>> tips = ConstantCurvature().forward(actions) + [100.0, 0.0, 0.0]         # (61, 3) mm, "measured"
    >>> prior = calibrated_prior(Dataset(actions, tips, {"frame": "tracker"}))
    >>> type(prior).__name__, float(np.abs(prior.forward(actions) - tips).max()) < 0.01   # mm
    ('CalibratedModel', True)
    >>> calibrated_prior(Dataset(actions, tips, {"frame": "tracker"}), "pcc")
    Traceback (most recent call last):
    ...
    tendonlab.control.base.ControllerError: prior: 'pcc' is not one of cc, cosserat
    """
    if kind == "cc":
        return calibrate(dataset).model
    if kind == "cosserat":
        from tendonlab.kinematics.cosserat_calibration import calibrate_cosserat  # lazy: torch

        return calibrate_cosserat(dataset).model
    raise ControllerError(f"prior: {kind!r} is not one of {', '.join(PRIOR_KINDS)}")


def train_residual(dataset: Dataset, config: ResidualConfig | None = None, *, prior: InvertibleModel | str | None = None) -> ResidualModel:
    """Fit the correction to the residuals of ``prior`` on ``dataset``: a model, or the kind of
    model to calibrate on ``dataset`` first (:data:`PRIOR_KINDS`, default ``"cc"``). ``dataset``:
    commands ``(N, n)`` mm and tips ``(N, 3)`` mm (its frame is the model's).

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                                    # (61, 3) mm
    >>> tips = ConstantCurvature().forward(actions) + [100.0, 0.0, 0.0]         # (61, 3) mm, "measured"
    >>> model = train_residual(Dataset(actions, tips, {"frame": "tracker"}), ResidualConfig(width=20))
    >>> model.metadata["train_rows"], model.rails, model.frame
    (61, Rails(n_cables=3, max_displacement=10.0), 'tracker')
    >>> float(np.abs(model.forward(actions) - tips).max()) < 0.05                  # mm
    True
    """
    config = config or ResidualConfig()
    if prior is None or isinstance(prior, str):
        prior = calibrated_prior(dataset, prior or "cc")
    limit = dataset.rails.max_displacement
    rails = Rails(dataset.n_cables, limit)
    X = dataset.actions * (2.0 / limit) - 1.0
    R = dataset.tips - np.asarray(prior.forward(dataset.actions))
    norm = Normaliser.fit(R)
    Y = (R - norm.mean) / norm.std
    rng = np.random.default_rng(config.seed)
    n = dataset.n_cables
    # One seeded draw of features, scaled by each candidate: a larger scale varies faster.
    A0 = rng.normal(0.0, 1.0, (config.width, n))
    c0 = rng.uniform(-1.0, 1.0, config.width)

    def design(scale):
        return np.column_stack([_features(X, scale * A0, scale * c0), np.ones(len(X))])

    def solve(Hs, Ys, ridge):
        G = Hs.T @ Hs
        G[np.diag_indices_from(G)] += ridge * len(Hs)
        return np.linalg.solve(G, Hs.T @ Ys)

    # Scale and ridge by seeded 5-fold cross-validation: few rows need smoother features and
    # more regularisation than many.
    folds = np.array_split(rng.permutation(len(X)), 5)
    scores = {}
    for scale in config.init_scales:
        H = design(scale)
        for ridge in config.ridges:
            err = 0.0
            for k in range(5):
                test = folds[k]
                fit = np.concatenate([folds[j] for j in range(5) if j != k])
                W = solve(H[fit], Y[fit], ridge)
                err += float(((H[test] @ W - Y[test]) ** 2).sum())
            scores[scale, ridge] = err
    scale, ridge = min(scores, key=scores.get)
    W = solve(design(scale), Y, ridge)
    net = NumpyMLP([(scale * A0, scale * c0), (W[:-1].T, W[-1])], "tanh")
    # No training time in the header: a seeded run writes the same file, SHA-256 included.
    meta = {"dataset_fingerprint": dataset.fingerprint(), "train_rows": len(dataset), "ridge": ridge, "init_scale": scale}
    return ResidualModel(prior, net, norm, rails, config=config, frame=dataset.frame, metadata=meta)
