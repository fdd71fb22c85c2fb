"""Learned inverse and forward models (thesis section 4.3, Algorithm 5), inference in numpy.

A :class:`SupervisedModel` holds two small multilayer perceptrons trained on a
:class:`~tendonlab.data.Dataset` (:func:`~tendonlab.control.learned.training.train_supervised`):

* the **inverse** network, target ``(N, 3)`` mm -> commands ``(N, n)`` mm. Its output layer is
  ``d = M * (sigmoid(r) - min_i sigmoid(r_i))`` (``M`` the rail): every output is on the rails and
  its smallest cable is exactly at zero by construction, nothing is clipped afterwards.
* the **forward** network, commands -> tip, used to refine the inverse's answer (``refine``
  Gauss-Newton steps on the predicted tip, :func:`~tendonlab.kinematics.canonical.canonical_step`,
  open loop: no measurement) and to give Jacobians for closed-loop feedback.

Checkpoints (:meth:`SupervisedModel.save`, :func:`load_model`) are one ``.safetensors`` file:
tensors plus a JSON header (config, normalisation, rails, frame, units, dataset fingerprint,
version; :mod:`~tendonlab.control.learned.checkpoint`); loading never unpickles.
:func:`load_model` reads either kind of model file, supervised or residual.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tendonlab._version import __version__
from tendonlab.control.base import ControllerError
from tendonlab.control.learned.checkpoint import (
    RESIDUAL,
    SUPERVISED,
    build,
    check_layers,
    header_field,
    pack_layers,
    read_checkpoint,
    unpack_layers,
    write_checkpoint,
)
from tendonlab.control.learned.config import CONVERGED_MM, NetConfig, TrainConfig
from tendonlab.control.learned.memory import ResidualMemory
from tendonlab.control.learned.mlp import Normaliser, NumpyMLP
from tendonlab.control.learned.refine import refine as refine_commands
from tendonlab.control.learned.residual import ResidualModel, load_frame, load_normaliser, load_residual
from tendonlab.kinematics.base import as_batch
from tendonlab.kinematics.redundancy import least_pull, least_taut_pull, pull_starts
from tendonlab.rails import Rails


class SupervisedModel:
    """Trained inverse and forward networks with their normalisation, rails and frame.

    ``inverse(targets)``: ``(N, 3)`` mm -> ``(N, n)`` mm canonical commands on the rails.
    ``forward(d)``: ``(N, n)`` mm -> ``(N, 3)`` mm; ``jacobian(d)``: ``(N, 3, n)``.
    Single ``(3,)`` / ``(n,)`` inputs give outputs without the batch axis. ``compiled``: run the
    refinement compiled where it applies (:mod:`~tendonlab.control.learned.refine`; None, the
    default: one target and small batches, where numba is installed; True: every call; False:
    always the one solver in numpy).

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.control.learned.config import NetConfig, TrainConfig
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                              # (61, 3) mm
    >>> data = Dataset(actions, ConstantCurvature().forward(actions))     # tips (61, 3) mm, base frame
    >>> tiny = TrainConfig(inverse=NetConfig(1, 16), forward=NetConfig(1, 64, init_scale=5.0), inverse_epochs=1, val_fraction=0)
    >>> from tendonlab.control.learned.training import train_supervised
    >>> model = train_supervised(data, tiny).model
    >>> targets = ConstantCurvature().forward(np.array([[2.0, 0.0, 0.0], [0.0, 1.0, 3.0]]))   # (2, 3) mm
    >>> d = model.inverse(targets)                                              # (2, 3) mm, refined
    >>> d.shape, bool((d.min(axis=1) == 0).all()), bool((d >= 0).all() and (d <= 10).all())   # canonical, on the rails
    ((2, 3), True, True)
    >>> model.forward(d).shape, model.jacobian(d).shape, model.inverse(targets[0]).shape
    ((2, 3), (2, 3, 3), (3,))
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
        self._jacobian_scale = self.tip_norm.std[None, :, None] * (2.0 / self.rails.max_displacement)
        #: Run the refinement compiled (numba) where it applies: None for one target and small
        #: batches when numba is installed, True always (an error without numba), False never.
        self.compiled: bool | None = None
        self.memory = None
        self._memory = None
        self._kernel = None  # the compiled refinement's arguments (refine.py), built on first use
        self._memory_at_rows = None  # its memory terms at the training commands, likewise
        self._tip_tree = None
        if memory is not None:
            self.set_memory(*memory)

    # The residual memory (:class:`~tendonlab.control.learned.memory.ResidualMemory`): the forward
    # network's residuals at its training commands, their weighted mean added near a command.
    def set_memory(self, actions: np.ndarray, residuals: np.ndarray) -> None:
        """Keep the residuals ``(N, 3)`` mm of the forward network at training commands ``(N, n)`` mm."""
        from scipy.spatial import cKDTree

        self.memory = (np.asarray(actions, dtype=float), np.asarray(residuals, dtype=float))
        self._memory = ResidualMemory(*self.memory, self.config.memory_scale)
        self._kernel = self._memory_at_rows = None
        # The training tips (network + residual): extra starting points of the refinement.
        self._tips = self._fwd(self._d_in(self.memory[0])) * self.tip_norm.std + self.tip_norm.mean + self.memory[1]
        self._tip_tree = cKDTree(self._tips)

    def _memory_term(self, d: np.ndarray, compiled: bool | None | str = "model") -> np.ndarray:
        """The memory term at ``d``; ``compiled``: the lookup's (default the model's ``compiled``)."""
        if self._memory is None:
            return 0.0
        return self._memory.term(d, compiled=self.compiled if compiled == "model" else compiled)

    @property
    def n_cables(self) -> int:
        """Number of cables ``n``."""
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
        """Predicted tips ``(N, 3)`` mm of commands ``(N, n)`` mm (network + residual memory)."""
        arr, single = as_batch(d, self.n_cables, "commands (mm)")
        tip = self._fwd(self._d_in(arr)) * self.tip_norm.std + self.tip_norm.mean + self._memory_term(arr)
        return tip[0] if single else tip

    def jacobian(self, d) -> np.ndarray:
        """``(N, 3, n)`` d(tip)/d(command) of the forward network (mm/mm) at commands ``(N, n)`` mm."""
        return self.forward_and_jacobian(d, tips=False)[1]

    def forward_and_jacobian(self, d, *, tips: bool = True) -> tuple[np.ndarray | None, np.ndarray]:
        """:meth:`forward` ``(N, 3)`` mm (None unless ``tips``) and :meth:`jacobian` ``(N, 3, n)``
        at commands ``(N, n)`` mm, in one pass through the forward network.

        Example: ``tip, J = model.forward_and_jacobian(np.zeros((1, 3)))``.
        """
        arr, single = as_batch(d, self.n_cables, "commands (mm)")
        tip, J = self._tip_and_jacobian(arr, tips)
        if single:
            return (None if tip is None else tip[0]), J[0]
        return tip, J

    def _tip_and_jacobian(self, d: np.ndarray, tips: bool = True, compiled: bool | None | str = "model") -> tuple[np.ndarray | None, np.ndarray]:
        """:meth:`forward_and_jacobian` of a checked batch ``(N, n)`` mm (the refinement's inner
        call; ``compiled``: the memory lookup's, see :meth:`_memory_term`)."""
        y, J = self._fwd.value_and_jacobian(self._d_in(d), value=tips)
        J *= self._jacobian_scale
        tip = None if y is None else y * self.tip_norm.std + self.tip_norm.mean + self._memory_term(d, compiled)
        return tip, J

    def inverse(self, targets, *, refine: int | None = None, with_tips: bool = False):
        """Commands for targets: the inverse network, then ``refine`` Gauss-Newton steps on the
        forward model's predicted tip (default: the trained config's ``refine``), for the whole
        batch at once (each row's commands are the same as alone). ``with_tips``: also return the
        predicted tips of the commands ``(N, 3)`` mm (the refinement's own, no extra pass).

        Where the refined command still misses the target on the model by more than
        :data:`RESTART_MM`, the refinement is run again from the commands of the
        ``config.starts - 1`` training rows whose tips are nearest the target, and the command
        whose predicted tip is closest is kept: near a step in the measured map the network's
        start can be caught on the wrong side. A step that makes the predicted error worse is
        halved once, then refused.

        With ``config.objective == "least-pull"`` the refinement is the least-total-pull search
        on the forward model (:func:`~tendonlab.kinematics.redundancy.least_pull`, ``refine``
        steps per stage) from the network's command and the ``config.starts - 1``
        :func:`~tendonlab.kinematics.redundancy.pull_starts` of the training rows: of the commands
        the model predicts to reach the target, the one of least total pull (a target the model
        cannot reach gets its nearest predicted tip's). ``least-taut-pull``: the same search among the
        commands that keep every cable taut (:func:`~tendonlab.kinematics.redundancy.least_taut_pull`,
        the segments of ``config.cables_per_segment`` cables, each compressed by at least
        ``config.taut_margin`` mm).
        """
        p, single = _points(targets)
        steps = self.config.refine if refine is None else int(refine)
        if steps == 0:
            d = self.inverse_raw(p)
            return _with_tips(d, self.forward(d) if with_tips else None, single)
        k = self.config.starts - 1
        if self.config.objective in ("least-pull", "least-taut-pull"):
            d = self.inverse_raw(p)
            starts = d[:, None, :]
            if self._tip_tree is not None and k > 0:
                starts = np.concatenate([starts, pull_starts(self.memory[0], self._tips, p, k, tree=self._tip_tree)], axis=1)
            if self.config.objective == "least-pull":
                found = least_pull(self, p, tol=CONVERGED_MM, on_miss="project", starts=starts, iterations=steps)
            else:
                found = least_taut_pull(self, p, cables_per_segment=self.config.cables_per_segment, margin=self.config.taut_margin,
                                        tol=CONVERGED_MM, on_miss="project", starts=starts, iterations=steps)
            return _with_tips(found.solution, self.forward(found.solution) if with_tips else None, single)
        solution, res = refine_commands(self, p, steps)  # the inverse network's commands, refined
        return _with_tips(solution, p + res if with_tips else None, single)

    # -------------------------------------------------------------------------- files
    def to_header(self) -> dict:
        """The checkpoint's JSON header: format, version, units, frame, rails, config, normalisation."""
        return SUPERVISED.stamp({
            "tendonlab": __version__,
            "units": {"targets": "mm", "commands": "mm"},
            "frame": self.frame,
            "rails": self.rails.to_dict(),
            "config": self.config.to_dict(),
            "tip_normalisation": self.tip_norm.to_dict(),
            "metadata": self.metadata,
        })

    def save(self, path, *, overwrite: bool = False) -> Path:
        """One ``.safetensors`` file; refuses to replace an existing one unless ``overwrite``."""
        tensors = {**pack_layers("inverse", self._inv.layers), **pack_layers("forward", self._fwd.layers)}
        if self.memory is not None:
            tensors["memory.actions"] = self.memory[0]
            tensors["memory.residuals"] = self.memory[1]
        return write_checkpoint(path, SUPERVISED, self.to_header(), tensors, overwrite=overwrite)


def load_model(path) -> SupervisedModel | ResidualModel:
    """Load a model file written by :meth:`SupervisedModel.save` or :meth:`ResidualModel.save`
    (no pickle); its SHA-256 and every field are checked, a bad one is named.

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.control.learned.config import NetConfig, TrainConfig
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                              # (61, 3) mm
    >>> data = Dataset(actions, ConstantCurvature().forward(actions))     # tips (61, 3) mm, base frame
    >>> tiny = TrainConfig(inverse=NetConfig(1, 16), forward=NetConfig(1, 64, init_scale=5.0), inverse_epochs=1, val_fraction=0)
    >>> from tendonlab.control.learned.training import train_supervised
    >>> model = train_supervised(data, tiny).model
    >>> loaded = load_model(model.save("model.safetensors"))
    >>> type(loaded).__name__, loaded.rails, loaded.frame, loaded.metadata["format_version"]
    ('SupervisedModel', Rails(n_cables=3, max_displacement=10.0), 'base', 2)
    >>> bool(np.array_equal(loaded.inverse(data.tips[:4]), model.inverse(data.tips[:4])))
    True
    >>> load_model("missing.safetensors")
    Traceback (most recent call last):
    ...
    tendonlab.control.base.ControllerError: missing.safetensors: no such model file
    """
    path = Path(path)
    fmt, header, tensors = read_checkpoint(path)
    if fmt == RESIDUAL:
        return load_residual(path, header, tensors)
    rails = build(Rails, header_field(header, "rails", dict, path), path, "rails")
    config = build(TrainConfig, _net_configs(header_field(header, "config", dict, path), path), path, "config")
    tip_norm = load_normaliser(header_field(header, "tip_normalisation", dict, path), path, "tip_normalisation")
    frame = load_frame(header, path, "base")
    metadata = header_field(header, "metadata", dict, path, default={})

    def layers(prefix: str, n_in: int, n_out: int):
        out = unpack_layers(tensors, prefix)
        if not out:
            raise ControllerError(f"{path}: no {prefix} network in the file")
        check_layers(out, n_in, n_out, path, f"{prefix} network")
        return out

    memory = None
    if "memory.actions" in tensors:
        memory = (tensors["memory.actions"], tensors.get("memory.residuals"))
        if memory[1] is None or memory[0].ndim != 2 or memory[0].shape[1] != rails.n_cables or memory[1].shape != (len(memory[0]), 3):
            raise ControllerError(f"{path}: residual memory: tensors memory.actions and memory.residuals are not (M, {rails.n_cables}) and (M, 3)")
    return SupervisedModel(
        inverse_layers=layers("inverse", 3, rails.n_cables),
        forward_layers=layers("forward", rails.n_cables, 3),
        config=config,
        tip_norm=tip_norm,
        rails=rails,
        frame=frame,
        metadata={**metadata, "path": str(path), "format_version": header["version"]},
        memory=memory,
    )


def _net_configs(config: dict, path) -> dict:
    """The config's two network configs built (and checked) as :class:`NetConfig`."""
    out = dict(config)
    for key in ("inverse", "forward"):
        if key in out:
            out[key] = build(NetConfig, out[key], path, f"config.{key}")
    return out


def evaluate_offline(model: SupervisedModel | ResidualModel, dataset) -> dict:
    """Errors on a dataset without a robot: command error of the inverse (raw and refined, mm)
    and tip error of the forward network (mm), and the forward-predicted tip error of the inverse.

    Examples
    --------
    >>> from tendonlab import ConstantCurvature, Dataset
    >>> from tendonlab.control.learned.config import NetConfig, TrainConfig
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)                              # (61, 3) mm
    >>> data = Dataset(actions, ConstantCurvature().forward(actions))     # tips (61, 3) mm, base frame
    >>> tiny = TrainConfig(inverse=NetConfig(1, 16), forward=NetConfig(1, 64, init_scale=5.0), inverse_epochs=1, val_fraction=0)
    >>> from tendonlab.control.learned.training import train_supervised
    >>> model = train_supervised(data, tiny).model
    >>> report = evaluate_offline(model, data)
    >>> sorted(report)
    ['forward_tip_error_max_mm', 'forward_tip_error_mean_mm', 'inverse_command_error_mean_mm', 'refined_command_error_mean_mm', 'refined_model_tip_error_mean_mm', 'rows']
    >>> report["rows"], report["refined_command_error_mean_mm"] < report["inverse_command_error_mean_mm"]
    (61, True)
    """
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


def _with_tips(d: np.ndarray, tips: np.ndarray | None, single: bool):
    """What :meth:`SupervisedModel.inverse` returns: the commands, and the tips when given."""
    if single:
        d, tips = d[0], (None if tips is None else tips[0])
    return d if tips is None else (d, tips)


def _points(p) -> tuple[np.ndarray, bool]:
    return as_batch(p, 3, "targets (mm)")
