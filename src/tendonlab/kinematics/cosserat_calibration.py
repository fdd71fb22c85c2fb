"""Calibration of the Cosserat rod to measured data: the constant-curvature protocol, more physics.

:func:`calibrate_cosserat` fits a single-segment :class:`~tendonlab.kinematics.cosserat.CosseratRod`
and the rigid registration ``T_tracker_base`` to a :class:`~tendonlab.data.Dataset` by least
squares on corresponding rows, with the held-out protocol and the file format of
:func:`tendonlab.kinematics.calibration.calibrate` (same split, same report fields, a
:class:`~tendonlab.kinematics.calibration.Calibration` whose model is a
:class:`~tendonlab.kinematics.calibrated.CalibratedModel` around the rod).

It starts from the constant-curvature calibration (cable mapping, registration, length and gain:
with parallel inextensible tendons and no load the rod *is* that model), then fits what
:data:`COSSERAT_FITTABLE` names:

* ``length`` (mm) and ``marker`` (the tracked point in the tip frame, 3 mm);
* ``bending`` EI, ``torsion`` GJ, ``axial`` EA (log scale);
* ``radii`` (one per tendon, mm), ``angles`` (the tendons' angles but the first's, rad; the first
  one's angle is the same thing as a turn of the base about its axis, so it stays at the
  constant-curvature phi offset);
* ``compliance`` (one per tendon, mm/N) and ``slack`` (one per tendon, mm; negative: preload);
* ``gravity``: the distributed self-weight as a vector in the base frame (N/mm: its direction is
  where gravity points, its length the weight per length) and ``tip_load``, a constant force at
  the tip (N, base frame: the marker's weight and whatever else pulls there).

Forces are only known up to a common scale from positions alone (a stiffer rod under a heavier
load with stiffer tendons takes the same shapes), so EI stays at the base model's value and the
loads are fitted in its units: with the robot's measured weight per length ``w``, every fitted
stiffness scales by ``w / |gravity|`` (``bending`` fits EI instead and then refuses ``gravity``
and ``tip_load``). The rod is fitted on a seeded
subsample of the training rows (``rows``), every row's boundary-value problem warm-started from
its previous solution; the Jacobian of the residuals is the implicit-function derivative of the
solved rods (one batched pass per parameter).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from tendonlab.kinematics.base import WorkspaceError
from tendonlab.kinematics.calibrated import CalibratedModel, CalibrationError
from tendonlab.kinematics.calibration import Calibration, calibrate
from tendonlab.kinematics.cosserat import CosseratRod
from tendonlab.kinematics.cosserat_solve import _fd_jacobian, _t, shoot, solve_rod
from tendonlab.kinematics.cosserat_tensors import RodTensors
from tendonlab.metrics import residual_stats

__all__ = ["COSSERAT_DEFAULT_FIT", "COSSERAT_FITTABLE", "calibrate_cosserat"]

COSSERAT_FITTABLE = ("length", "marker", "bending", "profile", "torsion", "axial", "radii", "angles", "compliance", "slack", "gravity",
                     "tip_load")
COSSERAT_DEFAULT_FIT = tuple(p for p in COSSERAT_FITTABLE if p != "bending")
#: Typical tendon compliance change (mm/N) in the fit's scaling.
COMPLIANCE_SCALE = 0.01
#: RK4 steps of the rod while it is fitted (the calibrated rod keeps its own, finer grid).
FIT_STEPS = 8
#: Rows of the training split the rod is fitted on (seeded subsample) unless told otherwise.
DEFAULT_ROWS = 1000


def _layout(fit: tuple, n: int, pieces: int = 1) -> list:
    """``[(name, size, lower, upper)]`` of the physical parameter vector (sizes 0 dropped)."""
    sizes = {"profile": (pieces - 1, -4.0, 4.0), "length": (1, 10.0, 1000.0), "marker": (3, -50.0, 50.0), "bending": (1, -5.0, 5.0), "torsion": (1, -5.0, 5.0),
             "axial": (1, -5.0, 5.0), "radii": (n, 0.2, 100.0), "angles": (n - 1, -1.0, 1.0), "compliance": (n, 0.0, 10.0),
             "slack": (n, -1.0, 2.0), "gravity": (3, -1.0, 1.0), "tip_load": (3, -10.0, 10.0)}
    return [(name, *sizes[name]) for name in COSSERAT_FITTABLE if name in fit and sizes[name][0] > 0]


class _Rods:
    """The map from the parameter vector ``[rotvec(3), t(3), physical...]`` to rods."""

    def __init__(self, base: CosseratRod, fit: tuple, pieces: int = 1):
        self.base = base
        self.seg = base.segments[0]
        self.n = base.n_cables
        self.pieces = pieces
        self.layout = _layout(fit, self.n, pieces)
        self.angles0 = self.seg.offsets()
        self.angles0 = np.arctan2(self.angles0[:, 1], self.angles0[:, 0])

    def initial(self) -> np.ndarray:
        s, b = self.seg, self.base
        values = {"length": [s.length], "marker": list(b.marker), "bending": [0.0], "profile": [0.0] * (self.pieces - 1),
                  "torsion": [0.0], "axial": [0.0],
                  "radii": list(np.broadcast_to(s.tendon_radius, (self.n,))), "angles": [0.0] * (self.n - 1),
                  # a start inside the bound (the solver's steps shrink near a bound it starts on)
                  "compliance": [max(c, 0.2 * COMPLIANCE_SCALE) for c in b.compliance], "slack": list(b.slack),
                  "gravity": list(s.weight * np.asarray(b.gravity)), "tip_load": list(b.tip_force)}
        return np.concatenate([values[name] for name, *_ in self.layout])

    def scales(self) -> np.ndarray:
        """Typical changes of each parameter (the least-squares ``x_scale``)."""
        typical = {"length": 1.0, "marker": 1.0, "bending": 0.3, "profile": 0.3, "torsion": 0.3, "axial": 0.3, "radii": 0.1,
                   "angles": 0.02, "compliance": COMPLIANCE_SCALE, "slack": 0.1, "gravity": 1e-2, "tip_load": 0.1}
        return np.concatenate([[typical[name]] * size for name, size, *_ in self.layout])

    def bounds(self):
        lo = np.concatenate([[low] * size for _, size, low, _ in self.layout])
        hi = np.concatenate([[high] * size for _, size, _, high in self.layout])
        return lo, hi

    def rod(self, x: np.ndarray) -> CosseratRod:
        """The base-frame rod of physical parameters ``x``."""
        v, at = {}, 0
        for name, size, *_ in self.layout:
            v[name] = np.asarray(x[at : at + size], dtype=float)
            at += size
        s, b = self.seg, self.base
        angles = self.angles0.copy()
        if "angles" in v:
            angles[1:] += v["angles"]
        seg = replace(
            s,
            length=float(v["length"][0]) if "length" in v else s.length,
            bending_stiffness=s.bending_stiffness * math.exp(v["bending"][0]) if "bending" in v else s.bending_stiffness,
            torsional_stiffness=s.torsional_stiffness * math.exp(v["torsion"][0]) if "torsion" in v else s.torsional_stiffness,
            axial_stiffness=s.axial_stiffness * math.exp(v["axial"][0]) if "axial" in v else s.axial_stiffness,
            tendon_radius=tuple(v["radii"]) if "radii" in v else s.tendon_radius,
            tendon_angles=tuple(float(a) for a in angles),
        )
        if "gravity" in v:
            w = float(np.linalg.norm(v["gravity"]))
            seg = replace(seg, weight=w)
        # A stiffness profile: equal pieces, the tendons pass through all and end at the last.
        beta = np.r_[0.0, v.get("profile", np.zeros(self.pieces - 1))]
        piece = replace(seg, length=seg.length / self.pieces)
        passive = {"n_tendons": 0, "tendon_radius": 1.0, "tendon_angles": None}  # tendons only pass through
        segments = tuple(replace(piece, bending_stiffness=piece.bending_stiffness * math.exp(b_k), **(passive if k < self.pieces - 1 else {}))
                         for k, b_k in enumerate(beta))
        changes = {"segments": segments}
        if "marker" in v:
            changes["marker"] = tuple(v["marker"])
        if "compliance" in v:
            changes["compliance"] = tuple(v["compliance"])
        if "slack" in v:
            changes["slack"] = tuple(v["slack"])
        if "gravity" in v:
            w = float(np.linalg.norm(v["gravity"]))
            changes["gravity"] = tuple(v["gravity"] / w) if w > 0 else b.gravity
        if "tip_load" in v:
            changes["tip_force"] = tuple(float(f) for f in v["tip_load"])
        return replace(b, **changes)


def _rotation(rotvec: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rotvec).as_matrix()


class _Fit:
    """Residuals and their Jacobian for ``scipy.optimize.least_squares``, with warm starts."""

    def __init__(self, rods: _Rods, actions: np.ndarray, tips: np.ndarray, order):
        self.rods = rods
        self.d = actions[:, list(order)]
        self.tips = tips
        self.y = None
        self.cache = {}

    def _solve(self, x):
        key = x.tobytes()
        if key not in self.cache:
            rod = replace(self.rods.rod(x[6:]), steps=FIT_STEPS)
            tens = rod.tensors()
            try:
                sol = rod.solve(self.d, start=self.y)
            except (WorkspaceError, np.linalg.LinAlgError):  # a rod the solver cannot settle: no warm start from it
                sol = solve_rod(tens, self.d, tolerance=1e-10)
            if sol.converged.all():
                self.y = sol.unknowns
            self.cache = {key: (rod, tens, sol)}
        return self.cache[key]

    def residual(self, x) -> np.ndarray:
        _, _, sol = self._solve(x)
        return (sol.tip @ _rotation(x[:3]).T + x[3:6] - self.tips).ravel()

    def jacobian(self, x) -> np.ndarray:
        _, tens, sol = self._solve(x)
        y, d = sol.unknowns, self.d
        N, m = y.shape
        rows = np.arange(N)
        Jy, Jty = _fd_jacobian(tens, y, d, rows, with_tip=True)
        phys = x[6:]
        P = len(phys)
        h = 1e-6 * np.maximum(1.0, np.abs(phys))
        perturbed = [replace(self.rods.rod(phys + h[j] * np.eye(P)[j]), steps=FIT_STEPS).tensors() for j in range(P)]
        dF = np.empty((N, m, P))
        dtip = np.empty((N, 3, P))
        per = max(1, 2048 // (P + 1))
        for start in range(0, N, per):
            sl = slice(start, start + per)
            k = len(y[sl])
            stacked = RodTensors.concat([tens] + perturbed, [k] * (P + 1))
            shot = shoot(stacked, _t(np.tile(y[sl], (P + 1, 1))), _t(np.tile(d[sl], (P + 1, 1))))
            r = shot.residual.numpy().reshape(P + 1, k, m)
            tp = shot.tip.numpy().reshape(P + 1, k, 3)
            dF[sl] = ((r[1:] - r[:1]) / h[:, None, None]).transpose(1, 2, 0)
            dtip[sl] = ((tp[1:] - tp[:1]) / h[:, None, None]).transpose(1, 2, 0)
        total = dtip - Jty @ np.linalg.solve(Jy, dF)  # (N, 3, P): the implicit-function derivative
        R = _rotation(x[:3])
        J = np.empty((N, 3, 6 + P))
        J[:, :, 6:] = np.einsum("ij,njp->nip", R, total)
        for k in range(3):
            e = np.zeros(3)
            e[k] = 1e-7
            J[:, :, k] = (sol.tip @ (_rotation(x[:3] + e) - R).T) / 1e-7
        J[:, :, 3:6] = np.eye(3)
        return J.reshape(N * 3, 6 + P)


def calibrate_cosserat(
    dataset,
    *,
    fit: tuple = COSSERAT_DEFAULT_FIT,
    base: CosseratRod | None = None,
    holdout: float = 0.0,
    seed: int = 0,
    rows: int = DEFAULT_ROWS,
    loss: str = "linear",
    max_evaluations: int = 60,
    pieces: int = 1,
) -> Calibration:
    """Fit a single-segment Cosserat rod to ``dataset`` (see the module docstring).

    ``fit``: names of :data:`COSSERAT_FITTABLE` (default :data:`COSSERAT_DEFAULT_FIT`); ``base``:
    the rod whose other parameters are kept (default the thesis rod); ``holdout``/``seed``: the
    held-out split of :func:`~tendonlab.kinematics.calibration.calibrate`; ``rows``: size of the
    seeded subsample of the training rows the rod is fitted on; ``max_evaluations``: of the
    least-squares solver; ``pieces``: the rod as that many equal pieces whose bending stiffness
    ``profile`` may differ (the tendons end at the last). Returns a
    :class:`~tendonlab.kinematics.calibration.Calibration`.

    Examples
    --------
    >>> from tendonlab.data import Dataset
    >>> from tendonlab.kinematics.grid import action_grid
    >>> d = action_grid(3, 10.0)
    >>> data = Dataset(d, CosseratRod().forward(d) + [1.0, 2.0, 3.0], {"frame": "tracker"})
    >>> cal = calibrate_cosserat(data, fit=("length",), rows=7, max_evaluations=2)
    >>> cal.report["fitted_parameters"], round(cal.model.model.length, 1)
    (['length'], 110.0)
    >>> round(cal.report["after"]["fitted_rows"]["max"], 1)
    0.0
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    unknown = set(fit) - set(COSSERAT_FITTABLE)
    if unknown:
        raise CalibrationError(f"fit: unknown parameter(s) {sorted(unknown)}; fittable: {', '.join(COSSERAT_FITTABLE)}")
    if "bending" in fit and {"gravity", "tip_load"} & set(fit):
        raise CalibrationError("fit: 'bending' with 'gravity' or 'tip_load': forces are known only up to a common scale from "
                               "positions; fit the loads (in units of the base EI) or EI (under the base loads), not both")
    if not 0.0 <= holdout < 1.0:
        raise CalibrationError(f"holdout must be in [0, 1), got {holdout}")
    cc = calibrate(dataset, holdout=holdout, seed=seed)
    ccm = cc.model
    if base is None:
        base = CosseratRod(max_displacement=dataset.rails.max_displacement)
    if len(base.segments) != 1 or base.n_cables != dataset.n_cables:
        raise CalibrationError(f"calibrate_cosserat fits a single segment of {dataset.n_cables} tendons; base has "
                               f"{len(base.segments)} segments, {base.n_cables} tendons")
    # The start: the constant-curvature calibration (the unloaded rod with taut tendons is that model).
    seg = replace(base.segments[0], length=ccm.model.length, tendon_radius=ccm.model.cable_radius, tendon_angles=None,
                  angle_offset=ccm.model.cable_angle_offset)
    base = replace(base, segments=(seg,))
    train, test = dataset.split(1.0 - holdout, seed) if holdout > 0 else (dataset, None)
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.permutation(len(train))[:rows]) if len(train) > rows else np.arange(len(train))
    sub = train.subset(pick)
    if int(pieces) != pieces or pieces < 1:
        raise CalibrationError(f"pieces must be an integer >= 1, got {pieces}")
    rods = _Rods(base, tuple(fit), int(pieces))
    x0 = np.r_[Rotation.from_matrix(ccm.rotation).as_rotvec(), ccm.translation, rods.initial()]
    lo, hi = rods.bounds()
    lo, hi = np.r_[[-np.inf] * 6, lo], np.r_[[np.inf] * 6, hi]
    problem = _Fit(rods, sub.actions, sub.tips, ccm.cable_order)
    # The solver works on dimensionless changes from the start (x = x0 + scale * delta), so that its
    # first trust region is one typical change of every parameter.
    scale = np.r_[[0.01] * 3, [1.0] * 3, rods.scales()]
    x0 = np.clip(x0, lo, hi)
    sol = least_squares(lambda delta: problem.residual(x0 + scale * delta), np.zeros_like(x0),
                        jac=lambda delta: problem.jacobian(x0 + scale * delta) * scale, bounds=((lo - x0) / scale, (hi - x0) / scale),
                        loss=loss, f_scale=1.0, max_nfev=max_evaluations)
    x = x0 + scale * sol.x
    rod = rods.rod(x[6:])
    model = CalibratedModel(rod, _rotation(x[:3]), x[3:6].copy(), ccm.cable_order)
    after = model.forward(sub.actions) - sub.tips
    report = {
        "model_kind": "cosserat",
        "source": str(dataset.metadata.get("source", "")),
        "dataset_fingerprint": dataset.fingerprint(),
        "rows": len(dataset),
        "rows_fitted": len(sub),
        "rows_training": len(train),
        "rows_held_out": 0 if test is None else len(test),
        "holdout_seed": seed,
        "fitted_parameters": list(fit),
        "loss": loss,
        "base_model": base.to_dict(),
        "parameters": _describe(rod, model),
        "solver": {"status": int(sol.status), "evaluations": int(sol.nfev), "fit_steps": FIT_STEPS,
                   "rms_fitted_mm": float(math.sqrt(3 * np.mean(sol.fun**2)))},
        "before": {"method": "calibrated constant-curvature model (the start)", "fitted_rows": cc.report["after"]["fitted_rows"]},
        "after": {"method": "calibrated Cosserat rod", "fitted_rows": residual_stats(after)},
    }
    if test is not None:
        report["before"]["held_out_rows"] = cc.report["after"]["held_out_rows"]
        report["after"]["held_out_rows"] = residual_stats(model.forward(test.actions) - test.tips)
    return Calibration(model, report)


def _describe(rod: CosseratRod, model: CalibratedModel) -> dict:
    """The fitted physical parameters, named with units, and where gravity points in the tracker frame."""
    s = rod.segments[-1]
    offs = s.offsets()
    return {
        "length_mm": rod.length,
        "bending_stiffness_Nmm2": s.bending_stiffness if len(rod.segments) == 1 else [p.bending_stiffness for p in rod.segments],
        "torsional_stiffness_Nmm2": s.torsional_stiffness,
        "axial_stiffness_N": s.axial_stiffness,
        "weight_N_per_mm": s.weight,
        "tendon_radius_mm": np.hypot(offs[:, 0], offs[:, 1]).tolist(),
        "tendon_angle_deg": np.degrees(np.arctan2(offs[:, 1], offs[:, 0])).tolist(),
        "compliance_mm_per_N": list(rod.compliance),
        "slack_mm": list(rod.slack),
        "marker_mm": list(rod.marker),
        "tip_load_N": list(rod.tip_force),
        "gravity_in_base": list(rod.gravity),
        "gravity_in_tracker": (model.rotation @ np.asarray(rod.gravity)).tolist(),
        "tip_load_in_tracker_N": (model.rotation @ np.asarray(rod.tip_force)).tolist(),
        "force_scale_note": "loads in units of the base EI: with the robot's weight per length w, scale stiffnesses by w / weight_N_per_mm",
        "cable_order": list(model.cable_order),
        "rotation": model.rotation.tolist(),
        "translation_mm": model.translation.tolist(),
        "robot_axis_in_tracker": model.rotation[:, 2].tolist(),
    }
