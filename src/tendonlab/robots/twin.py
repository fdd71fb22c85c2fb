"""A data twin: a Robot that answers from a measured grid dataset (thesis sections 5.3, 6.2).

The ARM-Lab dataset measures the tip after every *canonical* action on a grid: every combination
of ``0, step, ..., max`` with at least one cable at zero (Algorithm 6). Those actions lie on the
three faces ``d_k = 0`` of the actuation cube; each face is a regular 2-D grid in the other two
cables. :class:`DataTwin` gives the tip for any command on the rails:

1. **Face part.** The command's canonical part ``c = d - min(d)`` lies on a face; its tip is the
   bilinear interpolation of the four surrounding grid nodes on that face. At measured nodes this
   returns the measurement itself; along the edges shared by two faces both faces agree, because
   the edge nodes are the same nodes.
2. **Equal-pull part.** ``d = c + m * (1, ..., 1)`` with ``m = min(d)``: pulling every cable by
   ``m`` does not bend the robot, it only shortens (compresses) the backbone, and the grid never
   measured it. That part comes from the calibrated model (:mod:`tendonlab.kinematics.calibration`,
   tracker frame): ``tip(d) = face(c) + model(d) - model(c)``. By default the model is calibrated
   on the same dataset when the twin is built; pass ``model=`` to use another one (a
   :class:`~tendonlab.kinematics.calibration.CalibratedModel` in the data's frame).
3. **Missing nodes.** A grid node without a row (the shared ARM-Lab copy lacks about 10 %) is
   filled before interpolating: a least-squares quadratic in the *bending vector*
   ``b = sum_i d_i e_i`` through the 12 nearest measured lattice nodes (growing the
   neighbourhood until it holds enough nodes). In ``b`` the canonical grid is one triangular
   lattice across all three faces, so nodes at face edges have neighbours on both sides. Where
   that fit is more than twice as rough as the typical fill (its neighbourhood straddles a step
   in the data, such as the offset in the ARM-Lab collection described in
   ``docs/results-realdata.md``), each of the six closed half-planes through the node bounded by a
   grid line is fitted instead (radius 3 steps) and the smoothest kept ("one-sided" fills). The
   filled nodes are listed by :meth:`DataTwin.fill_report`.

Optional non-idealities, seeded: ``noise_std`` (mm, Gaussian per axis on every
:meth:`~DataTwin.measure`, like motion-capture noise) and ``repeat_std`` (mm, Gaussian per axis,
drawn once per move: the pose scatter between repeats of one command). Both default to 0, which
makes the twin deterministic: the interpolated measurement itself.

Robot SPEC: ``twin:PATH`` (any file :meth:`Dataset.load` reads, ARM-Lab files included), with
options after ``?``: ``twin:data.csv?noise=0.1&repeat=0.05&calibration=cal.json``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tendonlab.data import Dataset, DatasetError
from tendonlab.kinematics.base import ForwardMap, KinematicModel
from tendonlab.kinematics.calibrated import load_calibrated_model
from tendonlab.kinematics.calibration import calibrate
from tendonlab.kinematics.reachability import ReachableSurface
from tendonlab.rails import ROUNDOFF_MM, Rails
from tendonlab.robots.base import Robot
from tendonlab.robots.twin_grid import GridTwinData
from tendonlab.tracking.base import check_frames


class DataTwin(Robot):
    """A Robot whose tip comes from a measured grid dataset (see the module docstring).

    ``dataset``: a :class:`Dataset` on a canonical 3-cable grid (ARM-Lab layout) or a path to one.
    ``model``: the model of the equal-pull part in the data's frame, kept as
    :attr:`calibration_model`; default: calibrated on ``dataset``
    (:func:`tendonlab.kinematics.calibration.calibrate`). :attr:`model` is the twin itself. ``noise_std``,
    ``repeat_std``: mm, seeded by ``seed``.

    Examples
    --------
    >>> from tendonlab.data import Dataset
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> from tendonlab.kinematics.grid import action_grid
    >>> d = action_grid(3, 5.0)
    >>> twin = DataTwin(Dataset(d, ConstantCurvature().forward(d)), model=ConstantCurvature(), seed=0)
    >>> _ = twin.move([0.0, 5.0, 0.0])
    >>> twin.measure().round(2).tolist()
    [-30.13, -17.4, 100.49]
    >>> twin.forward(np.array([[0.0, 2.5, 0.0], [5.0, 0.0, 0.0]])).shape
    (2, 3)
    """

    frame = "tracker"

    def __init__(
        self,
        dataset: Dataset | str | Path,
        *,
        model: ForwardMap | None = None,
        noise_std: float = 0.0,
        repeat_std: float = 0.0,
        seed: int | np.random.Generator | None = None,
        name: str | None = None,
        format: str | None = None,
    ) -> None:
        source = None
        if not isinstance(dataset, Dataset):
            source = str(dataset)
            dataset = Dataset.load(dataset, format=format)
        for label, value in (("noise_std", noise_std), ("repeat_std", repeat_std)):
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"data twin: {label} must be a finite number of mm >= 0, got {value}")
        self.dataset = dataset
        self.grid = GridTwinData(dataset)
        limit = dataset.rails.max_displacement
        if self.grid.max_displacement > limit + ROUNDOFF_MM:
            raise DatasetError(
                f"data twin: the grid reaches {self.grid.max_displacement:g} mm, above the dataset's rail {limit:g} mm"
            )
        # The twin knows only what was measured: its rails end where the grid ends.
        self.rails = Rails(3, self.grid.max_displacement)
        if model is None:
            self.calibration = calibrate(dataset)
            model = self.calibration.model
        else:
            self.calibration = None
        self.calibration_model = model
        self.noise_std = float(noise_std)
        self.repeat_std = float(repeat_std)
        self._rng = np.random.default_rng(seed)
        self.frame = dataset.frame
        self.name = name or f"twin:{source or dataset.metadata.get('source', 'dataset')}"
        super().__init__()
        self._offset = np.zeros(3)

    # --------------------------------------------------------------- the noise-free map
    def reachable_surface(self, *, step: float = 0.1) -> ReachableSurface:
        """The exact reachable set of the twin's noise-free map, searched from its measured tips."""
        return ReachableSurface.from_forward(self.forward, self.dataset.actions, self.dataset.tips, self.rails)

    def forward(self, d) -> np.ndarray:
        """Noise-free tip ``(N, 3)`` mm for displacements ``(N, 3)`` mm on the rails (``(3,)`` -> ``(3,)``)."""
        arr = self.rails.check(d, what=f"{self.name} prediction")
        single = arr.ndim == 1
        arr = np.atleast_2d(arr)
        equal = arr.min(axis=1, keepdims=True)
        c = arr - equal
        tips = self.grid.face_tips(c)
        pulled = equal[:, 0] > 0
        if pulled.any():
            # The equal pull only compresses the backbone: its effect from the model.
            cal = self.calibration_model
            tips[pulled] += np.asarray(cal.forward(arr[pulled])) - np.asarray(cal.forward(c[pulled]))
        return tips[0] if single else tips

    @property
    def model(self) -> "DataTwin":
        """The twin's noise-free map is the twin itself (:meth:`forward`, in the data's frame)."""
        return self

    # ------------------------------------------------------------------------ the Robot
    def reseed(self, seed: int | None) -> None:
        """A new noise generator from ``seed``, at home without a repeatability offset."""
        self._rng = np.random.default_rng(seed)
        self._offset = np.zeros(3)
        self._position = np.zeros(self.rails.n_cables)

    def _home(self) -> None:
        self._offset = self._rng.normal(0.0, self.repeat_std, 3) if self.repeat_std else np.zeros(3)

    def _move(self, command: np.ndarray) -> None:
        self._offset = self._rng.normal(0.0, self.repeat_std, 3) if self.repeat_std else np.zeros(3)

    def true_tip(self) -> np.ndarray:
        """The tip ``(3,)`` mm of the last command without tracker noise: the noise-free map plus
        the pose scatter of the move (``repeat_std``; the pose really is there)."""
        return self.forward(self._position) + self._offset

    def measure_many(self, actions) -> np.ndarray | None:
        """The twin's tips ``(N, 3)`` mm of ``actions`` in one batch when it is deterministic (no
        ``noise_std``, no ``repeat_std``); None otherwise."""
        if self.noise_std or self.repeat_std:
            return None
        return self._batched(actions, self.forward)

    def measure(self, frames: int | None = None) -> np.ndarray:
        """The tip ``(3,)`` mm of the last command (data frame), with the pose scatter of the move
        and, if ``noise_std`` is set, tracker noise: the mean of ``frames`` (default 1)
        independent draws, as ``frames`` camera frames of a still robot give."""
        n = 1 if frames is None else check_frames(frames, f"measure on {self.name}")
        tip = self.true_tip()
        if self.noise_std:
            tip = tip + self._rng.normal(0.0, self.noise_std, (n, 3)).mean(axis=0)
        return tip

    # ------------------------------------------------------------------------ reporting
    def fill_report(self, *, list_limit: int | None = None) -> dict:
        """Grid size, measured and filled node counts, and the filled actions (mm)."""
        filled = self.grid.filled_nodes
        listed = filled if list_limit is None else filled[:list_limit]
        return {
            "grid_step_mm": self.grid.step,
            "grid_max_mm": self.grid.max_displacement,
            "grid_nodes": int(len(self.grid.nodes)),
            "measured_nodes": int(self.grid.measured_nodes.sum()),
            "filled_nodes": int(len(filled)),
            "fill_method": "least-squares quadratic in the bending vector over the 12 nearest measured lattice nodes "
            "(1.75 steps; grown if too few); one-sided (best closed half-plane, 3 steps) where that fit is rough",
            "one_sided_fills": int((self.grid.fill_kind == "one-sided").sum()),
            "nearest_fills": int((self.grid.fill_kind == "nearest").sum()),
            "filled_actions_mm": np.round(listed, 6).tolist(),
        }

    def describe(self) -> dict:
        """The robot's metadata with the dataset's fingerprint, the grid fill report, the noise
        (mm) and the equal-pull model."""
        cal = self.calibration_model
        model = cal.to_dict() if isinstance(cal, KinematicModel) else {"type": type(cal).__name__}
        report = self.fill_report(list_limit=0)
        report.pop("filled_actions_mm")
        return {
            **super().describe(),
            "twin": {
                "dataset_fingerprint": self.dataset.fingerprint(),
                "rows": len(self.dataset),
                **report,
                "noise_std_mm": self.noise_std,
                "repeat_std_mm": self.repeat_std,
                "equal_pull_model": model,
            },
        }


# --------------------------------------------------------------------------- robot SPEC
def twin_robot(argument: str, options: dict) -> DataTwin:
    """Factory of the ``twin`` robot kind (:data:`tendonlab.robots.spec.ROBOTS`): ``argument`` the
    dataset path; ``options`` the SPEC's ``noise_std``, ``repeat_std`` (mm), ``calibration`` (JSON
    of the equal-pull model), ``format``, and ``name``, ``seed``.

    Examples
    --------
    >>> from tendonlab.data import Dataset
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> from tendonlab.kinematics.grid import action_grid
    >>> d = action_grid(3, 5.0)
    >>> Dataset(d, ConstantCurvature().forward(d)).save("grid.csv")
    >>> twin = twin_robot("grid.csv", {"name": "twin:grid.csv", "seed": 0})
    >>> type(twin).__name__, twin.frame, twin.move([0.0, 5.0, 0.0]).shape
    ('DataTwin', 'base', (3,))
    """
    calibration = options.get("calibration")
    return DataTwin(
        argument,
        model=load_calibrated_model(calibration) if calibration else None,
        noise_std=options.get("noise_std", 0.0),
        repeat_std=options.get("repeat_std", 0.0),
        seed=options.get("seed"),
        name=options.get("name"),
        format=options.get("format"),
    )
