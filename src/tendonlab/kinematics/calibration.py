"""Calibration of the constant-curvature model to measured data (thesis sections 5.3, 6.2).

A measured dataset pairs cable displacements with tip positions in the *tracker* frame. The
nominal model (:class:`~tendonlab.kinematics.ConstantCurvature`) predicts tips in its *base*
frame, for cables numbered as in its own convention. Calibration finds, by least squares on
corresponding rows (action ``i`` measured -> action ``i`` modelled):

* the **cable mapping**: which data column drives which model cable. Of the six orderings of
  three cables, the three cyclic ones differ only by a 120 degree turn about the robot axis,
  which the rotation absorbs; only the *handedness* (data ordered as the model or mirrored) is
  identifiable. One ordering of each handedness is fitted and the better one kept.
* the **rigid transform** ``T_tracker_base`` (rotation and translation, 6 parameters);
* the **physical parameters** the data identifies: the backbone ``length`` (mm) and the
  ``cable_radius`` (mm), which acts as the bending gain (bending angle = 2|b| / (n r)).

The bending-plane offset ``cable_angle_offset`` (phi offset) cannot be told apart from a turn of
the base frame about the robot axis, so it is not fitted separately: the fitted rotation is split
into a *swing* (the smallest rotation taking the base z axis onto the robot axis in the tracker
frame) and a *twist* about that axis, and the twist is reported as the model's phi offset. With
that convention the calibrated model is ``p = R_swing @ ConstantCurvature(L, r, offset).forward(d
reordered) + t``; it is exactly the fitted least-squares solution.

:class:`CalibratedModel` composes the nominal model with that mapping and transform and offers the
same interface (``rails``, ``forward``, ``jacobian``, ``inverse``, ``backbone``, ``pose``,
``canonical``, ``to_dict``), in the tracker frame; it is what the robot SPEC
``cc:CALIBRATION.json`` loads (:func:`load_calibrated_model`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from tendonlab.atomic import write_text
from tendonlab.geometry import RigidTransform
from tendonlab.kinematics.calibrated import CalibratedModel, CalibrationError, model_kind, swing_twist
from tendonlab.kinematics.constant_curvature import ConstantCurvature
from tendonlab.metrics import residual_stats
from tendonlab.plotting import new_figure, save, styled

#: Parameters of the model that :func:`calibrate` may fit (besides mapping and rigid transform).
#: ``slack`` is one dead band per cable (mm of pull that does not yet act), n parameters.
FITTABLE = ("length", "cable_radius", "slack")
#: What :func:`calibrate` fits unless told otherwise.
DEFAULT_FIT = ("length", "cable_radius")
CALIBRATION_VERSION = 1
#: Bounds of the physical parameters during the fit (mm): wide, only to keep the model valid.
_BOUNDS = {"length": (10.0, 1000.0), "cable_radius": (0.2, 100.0), "slack": (0.0, 2.0)}
#: Rows of the subsample on which the cable mapping is chosen (see :func:`calibrate`).
_PROBE_ROWS = 3000


@dataclass
class Calibration:
    """What :func:`calibrate` found: the model and a report (residuals, parameters, mapping fits).

    Examples
    --------
    >>> from tendonlab.data import Dataset
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> from tendonlab.kinematics.calibration import calibrate
    >>> from tendonlab.kinematics.grid import action_grid
    >>> d = action_grid(3, 10.0)
    >>> data = Dataset(d, ConstantCurvature().forward(d) + [1.0, 2.0, 3.0], {"frame": "tracker"})
    >>> cal = calibrate(data)
    >>> cal.report["rows_fitted"], round(cal.report["after"]["fitted_rows"]["max"], 3)
    (7, 0.0)
    >>> cal.save("cal.json").name
    'cal.json'
    """

    model: CalibratedModel
    report: dict

    def to_dict(self) -> dict:
        """The calibration file's content: format version, model kind (``"cc"`` or ``"cosserat"``),
        calibrated model and report."""
        return {"tendonlab_calibration": CALIBRATION_VERSION, "model_kind": model_kind(self.model),
                "calibrated_model": self.model.to_dict(), "report": self.report}

    def save(self, path, *, overwrite: bool = False) -> Path:
        """Write the calibration JSON; refuses to replace a file unless ``overwrite``."""
        path = Path(path)
        if path.exists() and not overwrite:
            raise CalibrationError(f"{path}: exists already; not overwriting a calibration (choose another path)")
        return write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")


# -------------------------------------------------------------------------------- fitting
def _orderings(n: int) -> list[tuple[int, ...]]:
    """One cable ordering per handedness: the identity and the mirror (cable 1 kept first)."""
    identity = tuple(range(n))
    mirror = (0, *range(n - 1, 0, -1))
    return [identity, mirror]


def _split(x: np.ndarray, names: tuple[str, ...], n: int) -> tuple[dict, np.ndarray | None]:
    """Parameter vector ``[rotvec(3), t(3), *physical, *slack(n)]`` -> (physical dict, slack)."""
    scalar = [p for p in names if p != "slack"]
    params = dict(zip(scalar, (float(v) for v in x[6 : 6 + len(scalar)])))
    slack = np.asarray(x[6 + len(scalar) :], dtype=float) if "slack" in names else None
    return params, slack


def _compose(base: ConstantCurvature, x: np.ndarray, names: tuple[str, ...], order, frame: str = "tracker") -> CalibratedModel:
    """Parameter vector -> calibrated model in ``frame`` (rotation split into swing and twist, see module doc)."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(x[:3]).as_matrix()
    params, slack = _split(x, names, base.n_cables)
    swing, twist = swing_twist(R)
    offset = math.remainder(base.cable_angle_offset + twist, 2 * math.pi)
    model = replace(base, cable_angle_offset=offset, **params)
    return CalibratedModel(model, swing, x[3:6].copy(), order, frame=frame, slack=None if slack is None else tuple(slack))


def _residual_fn(base: ConstantCurvature, names, order, actions, tips):
    """Residual vector of the parameter vector, without building dataclasses in the loop."""
    from scipy.spatial.transform import Rotation

    order = list(order)

    def fn(x: np.ndarray) -> np.ndarray:
        params, slack = _split(x, names, base.n_cables)
        model = replace(base, **params)
        d = actions if slack is None else np.maximum(actions - slack, 0.0)
        R = Rotation.from_rotvec(x[:3]).as_matrix()
        return (model.forward(d[:, order]) @ R.T + x[3:6] - tips).ravel()

    return fn


#: Fraction of rows the calibration commands (``calibrate``, ``workspace compare``) keep out of
#: the fit by default, to report the residuals on rows the fit did not see.
DEFAULT_HOLDOUT = 0.1


def calibrate(
    dataset,
    *,
    fit: tuple[str, ...] = DEFAULT_FIT,
    base: ConstantCurvature | None = None,
    holdout: float = 0.0,
    seed: int | np.random.Generator = 0,
    loss: str = "linear",
) -> Calibration:
    """Fit the constant-curvature model to a :class:`~tendonlab.data.Dataset` by least squares.

    ``fit``: which of :data:`FITTABLE` to fit (default :data:`DEFAULT_FIT`; the others stay at
    ``base``'s values, default the nominal thesis model with the dataset's rail; ``slack`` adds a
    dead band per cable, starting from 0). ``holdout``: fraction of rows (seeded
    random) kept out of the fit and reported separately. ``loss``: ``scipy.optimize.least_squares``
    loss (``"linear"``, ``"soft_l1"``, ``"huber"``, ...), robust losses with a 1 mm scale.

    Returns a :class:`Calibration` whose report holds the residuals *before* (nominal model with
    only a rigid registration, best cable mapping) and *after*, on the fitted rows and, with a
    holdout, on the held-out rows.

    Example::

        from tendonlab import Dataset
        data = Dataset.load("../shared/data/armlab/measured.csv")
        cal = calibrate(data, holdout=0.1)
        cal.report["after"]["held_out_rows"]["mean"]   # held-out error of the fitted model, mm
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    unknown = set(fit) - set(FITTABLE)
    if unknown:
        raise CalibrationError(f"fit: unknown parameter(s) {sorted(unknown)}; fittable: {', '.join(FITTABLE)}")
    names = tuple(p for p in FITTABLE if p in fit)
    if base is None:
        base = ConstantCurvature(
            n_cables=dataset.n_cables, max_displacement=dataset.rails.max_displacement
        )
    if dataset.n_cables != base.n_cables:
        raise CalibrationError(f"dataset has {dataset.n_cables} cables, the model {base.n_cables}")
    if not 0.0 <= holdout < 1.0:
        raise CalibrationError(f"holdout must be in [0, 1), got {holdout}")
    n_slack = base.n_cables if "slack" in names else 0
    needed = 6 + len(names) - (1 if n_slack else 0) + n_slack
    if holdout > 0:
        train, test = dataset.split(1.0 - holdout, seed)
    else:
        train, test = dataset, None
    if len(train) * 3 < 2 * needed or len(train) < 4:
        raise CalibrationError(f"dataset: {len(train)} rows to fit {needed} parameters; need at least {max(4, needed)}")
    # The bending must be seen: a dataset of straight poses identifies no gain or mapping.
    if np.ptp(train.actions, axis=0).max() <= 0:
        raise CalibrationError("dataset: every row has the same displacements; nothing to calibrate on")
    actions, tips = train.actions, train.tips

    scalar = [p for p in names if p != "slack"]
    lower = np.r_[[-np.inf] * 6, [_BOUNDS[p][0] for p in scalar], [_BOUNDS["slack"][0]] * n_slack]
    upper = np.r_[[np.inf] * 6, [_BOUNDS[p][1] for p in scalar], [_BOUNDS["slack"][1]] * n_slack]
    # Stage 1 picks the cable mapping on a seeded subsample (the mapping is obvious from a few
    # thousand rows, and a dense solve over 30,000 rows per candidate is the slow part); stage 2
    # refines the winner on every fitted row.
    rng = np.random.default_rng(seed if not isinstance(seed, np.random.Generator) else seed.integers(2**32))
    probe = np.sort(rng.permutation(len(train))[:_PROBE_ROWS]) if len(train) > _PROBE_ROWS else np.arange(len(train))
    candidates = []
    for order in _orderings(base.n_cables):
        # Start: the nominal model registered rigidly on the correspondences (closed form).
        nominal_tips = base.forward(actions[:, list(order)])
        rigid = RigidTransform.fit(nominal_tips, tips)
        R0, t0 = rigid.rotation, rigid.translation
        rigid_residual = rigid.residuals(nominal_tips, tips)
        x0 = np.r_[Rotation.from_matrix(R0).as_rotvec(), t0, [getattr(base, p) for p in scalar], [0.0] * n_slack]
        fn = _residual_fn(base, names, order, actions[probe], tips[probe])
        sol = least_squares(fn, x0, bounds=(lower, upper), x_scale="jac", loss=loss, f_scale=1.0)
        candidates.append(
            {
                "order": order,
                "x": sol.x,
                "cost": float(np.mean(sol.fun**2)),
                "rigid_residual": rigid_residual,
                "rigid": (R0, t0),
                "status": int(sol.status),
                "nfev": int(sol.nfev),
            }
        )
    best = min(candidates, key=lambda c: c["cost"])
    if len(probe) < len(train):
        fn = _residual_fn(base, names, best["order"], actions, tips)
        sol = least_squares(fn, best["x"], bounds=(lower, upper), x_scale="jac", loss=loss, f_scale=1.0)
        best.update(x=sol.x, cost=float(np.mean(sol.fun**2)), status=int(sol.status), nfev=best["nfev"] + int(sol.nfev))
    model = _compose(base, best["x"], names, best["order"], frame=dataset.frame)  # the data's frame
    after = model.forward(actions) - tips
    R0, t0 = best["rigid"]
    report = {
        "source": str(dataset.metadata.get("source", "")),
        "dataset_fingerprint": dataset.fingerprint(),
        "rows": len(dataset),
        "rows_fitted": len(train),
        "rows_held_out": 0 if test is None else len(test),
        "holdout_seed": seed if isinstance(seed, int) else None,
        "fitted_parameters": list(names),
        "loss": loss,
        "base_model": base.to_dict(),
        "parameters": {
            "length_mm": model.model.length,
            "cable_radius_mm": model.model.cable_radius,
            "phi_offset_rad": model.phi_offset,
            "phi_offset_deg": math.degrees(model.phi_offset),
            "cable_order": list(model.cable_order),
            "slack_mm": None if model.slack is None else list(model.slack),
            "handedness": "as the model" if list(best["order"]) == list(range(base.n_cables)) else "mirrored",
            "rotation": model.rotation.tolist(),
            "translation_mm": model.translation.tolist(),
            "robot_axis_in_tracker": model.rotation[:, 2].tolist(),
            "straight_tip_in_tracker_mm": model.forward(np.zeros(base.n_cables)).tolist(),
        },
        "orderings": [
            {
                "cable_order": list(c["order"]),
                "rms_residual_mm": math.sqrt(c["cost"] * 3),
                "fitted_on_rows": len(train) if c is best else len(probe),
                "rigid_only_mean_mm": float(np.linalg.norm(c["rigid_residual"], axis=1).mean()),
                "solver_status": c["status"],
                "evaluations": c["nfev"],
            }
            for c in candidates
        ],
        "before": {
            "method": "nominal model, rigid registration on corresponding rows (Kabsch), best cable mapping",
            "fitted_rows": residual_stats(best["rigid_residual"]),
        },
        "after": {"method": "calibrated model", "fitted_rows": residual_stats(after)},
    }
    if test is not None:
        nominal = base.forward(test.actions[:, list(best["order"])]) @ R0.T + t0
        report["before"]["held_out_rows"] = residual_stats(nominal - test.tips)
        report["after"]["held_out_rows"] = residual_stats(model.forward(test.actions) - test.tips)
    return Calibration(model, report)


@styled
def plot_residuals(cal: Calibration, dataset, path) -> Path:
    """Histogram of the per-row error ``(N,)`` mm of ``dataset`` (a :class:`~tendonlab.data.Dataset`)
    before (nominal model, rigid registration only) and after calibration ``cal``; a PNG at ``path``.

    Examples
    --------
    >>> from tendonlab.data import Dataset
    >>> from tendonlab.kinematics import ConstantCurvature
    >>> from tendonlab.kinematics.calibration import calibrate
    >>> from tendonlab.kinematics.grid import action_grid
    >>> d = action_grid(3, 10.0)
    >>> data = Dataset(d, ConstantCurvature().forward(d) + [1.0, 2.0, 3.0], {"frame": "tracker"})
    >>> plot_residuals(calibrate(data), data, "residuals.png").name
    'residuals.png'
    """
    order = list(cal.model.cable_order)
    base = ConstantCurvature(max_displacement=cal.model.rails.max_displacement)
    nominal = base.forward(dataset.actions[:, order])
    rigid = RigidTransform.fit(nominal, dataset.tips)
    before = np.linalg.norm(rigid.residuals(nominal, dataset.tips), axis=1)
    after = np.linalg.norm(cal.model.forward(dataset.actions) - dataset.tips, axis=1)
    fig = new_figure((6.4, 4.2))
    ax = fig.add_subplot()
    bins = np.linspace(0, float(np.percentile(before, 99.5)), 60)
    ax.hist(before, bins=bins, histtype="step", linewidth=1.4, label=f"nominal, rigid registration (mean {before.mean():.3f} mm)")
    ax.hist(after, bins=bins, histtype="step", linewidth=1.4, label=f"calibrated (mean {after.mean():.3f} mm)")
    ax.set_xlabel("per-action error [mm]")
    ax.set_ylabel("rows")
    ax.set_title("Calibration residuals")
    ax.legend()
    return save(fig, path)
