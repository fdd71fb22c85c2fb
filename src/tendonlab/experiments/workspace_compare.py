"""Experiment 2: the measured workspace against the model's (thesis section 6.2, Figs 6.5-6.7).

The thesis compares the two point clouds as *sets*: it aligns them by their highest points and
takes, for every measured point, the distance to the nearest model point (2.93 mm mean, 7.47 mm
max). Set distances are blind to *which* action reached a point, so they flatter the model: a
point of the wrong action that happens to lie near the cloud counts as right. Since every
measured row has its action, this module adds the stronger comparison the thesis could not
make:

``thesis``      highest-point alignment (translation only), nearest-point distances.
``set_rigid``   nearest-point distances after a rigid registration (rotation and translation).
``rigid``       per-action error: model tip of action i against measured tip of action i, after
                the best rigid registration on those correspondences (Kabsch, best cable mapping).
``calibrated``  per-action error of the calibrated model (:mod:`tendonlab.kinematics.calibration`)
                on rows held out of its fit (and on all rows).

Orientation for the thesis method: the text aligns the highest points only (a translation); the
two frames' axes must already agree. Our tracker frame is not the model's (the robot axis is
about -y there), so the model cloud is first turned by the rotation of the rigid registration,
and the "highest point" is the extreme point along the robot axis (the straight tip). Only the
translation then follows the thesis's procedure.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tendonlab.data import Dataset, DatasetError
from tendonlab.experiments.reproduce import Context, Figure, Row, Step, StepResult
from tendonlab.geometry import RigidTransform
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.base import ForwardMap, KinematicModel
from tendonlab.kinematics.calibration import DEFAULT_HOLDOUT, Calibration, calibrate
from tendonlab.metrics import error_stats
from tendonlab.plotting import COLOURS, new_figure, save, styled, views
from tendonlab.robots.twin import DataTwin

THESIS = {"mean_mm": 2.93, "max_mm": 7.47, "source": "thesis section 6.2, Fig. 6.7"}
#: Points drawn in the plots (a random subset beyond this; the statistics use every point).
_PLOT_POINTS = 6000
#: Points of each cloud in the overlay (fewer: two clouds on one panel).
_OVERLAY_POINTS = 2500


@dataclass
class WorkspaceComparison:
    """Result of :func:`compare_workspaces`: JSON-ready ``summary`` plus arrays for the plots.

    Examples
    --------
    19 measured rows (the 5 mm grid) that are the nominal model shifted 5 mm along z: every
    method finds no error:

    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 5.0, 10.0)
    >>> data = Dataset(actions, ConstantCurvature().forward(actions) + [0.0, 0.0, 5.0], {"frame": "tracker", "max_displacement": 10.0})
    >>> result = compare_workspaces(data)
    >>> result.measured.shape, result.rigid_errors.shape, [m["key"] for m in result.summary["methods"]]
    ((19, 3), (19,), ['thesis', 'set_rigid', 'rigid', 'calibrated', 'calibrated_all'])
    >>> bool(result.method("rigid")["mean"] < 1e-6), result.method("calibrated")["n"]
    (True, 2)
    """

    summary: dict
    measured: np.ndarray  # (N, 3) mm, tracker frame
    model_aligned: np.ndarray  # (N, 3) mm, the model cloud after the thesis alignment
    thesis_distances: np.ndarray  # (N,) mm
    rigid_errors: np.ndarray  # (N,) mm
    calibrated_errors: np.ndarray  # (N,) mm, calibrated model on every row
    calibration: Calibration | None = None
    extra: dict = field(default_factory=dict)

    def method(self, key: str) -> dict:
        """The summary's statistics row of one method (``"thesis"``, ``"rigid"``, ``"calibrated"``...)."""
        return next(m for m in self.summary["methods"] if m["key"] == key)


def _stats_row(key: str, method: str, distances: np.ndarray, **more) -> dict:
    """One row of the summary's ``methods``: ``mean``/``median``/``max``/``rms``/``p95`` of
    ``distances`` ``(N,)`` mm (:func:`tendonlab.metrics.error_stats`) and ``n``, plus ``more``."""
    d = np.asarray(distances, dtype=float)
    s = error_stats(d, quantiles=(0.95,))
    return {
        "key": key,
        "method": method,
        "mean": s["mean_mm"],
        "median": s["median_mm"],
        "max": s["max_mm"],
        "rms": float(np.sqrt(np.mean(d * d))),
        "p95": s["p95_mm"],
        "n": int(len(d)),
        **more,
    }


def nearest_distances(points: np.ndarray, cloud: np.ndarray) -> np.ndarray:
    """Distance from each of ``points`` ``(N, 3)`` to the nearest point of ``cloud`` ``(M, 3)`` (mm).

    Examples
    --------
    >>> nearest_distances(np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]]), np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])).tolist()
    [0.0, 5.0]
    """
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(np.asarray(cloud, dtype=float)).query(np.asarray(points, dtype=float))
    return dist


def highest_point_alignment(measured: np.ndarray, model: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Translation ``(3,)`` mm that puts the model cloud's ``(M, 3)`` extreme point along ``axis``
    on the measured one's ``(N, 3)``.

    Examples
    --------
    >>> measured = np.array([[0.0, 0.0, 100.0], [0.0, 0.0, 110.0]])
    >>> model = np.array([[0.0, 0.0, 98.0], [0.0, 1.0, 108.0]])
    >>> highest_point_alignment(measured, model, np.array([0.0, 0.0, 1.0])).tolist()
    [0.0, -1.0, 2.0]
    """
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return measured[np.argmax(measured @ axis)] - model[np.argmax(model @ axis)]


def _best_rigid(model: ForwardMap, actions: np.ndarray, tips: np.ndarray):
    """Rigid registration of the model's tips on the measured ones, over both cable handednesses."""
    n = actions.shape[1]
    best = None
    for order in (tuple(range(n)), (0, *range(n - 1, 0, -1))):
        pred = np.asarray(model.forward(actions[:, list(order)]), dtype=float)
        rigid = RigidTransform.fit(pred, tips)
        R, t = rigid.rotation, rigid.translation
        err = np.linalg.norm(rigid.residuals(pred, tips), axis=1)
        if best is None or err.mean() < best[0].mean():
            best = (err, R, t, order, pred)
    return best


def compare_workspaces(
    dataset: Dataset,
    model: ForwardMap | None = None,
    *,
    holdout: float = DEFAULT_HOLDOUT,
    seed: int = 0,
    calibration_base: ConstantCurvature | None = None,
) -> WorkspaceComparison:
    """Compare a measured :class:`~tendonlab.data.Dataset` with a model's workspace (see module doc).

    ``model``: a forward map, a model or a data twin (default the nominal constant-curvature
    model); the summary records a kinematic model's ``to_dict()``, else the map's type name.
    ``holdout``: fraction of rows the calibration does not see; its errors are reported on them.
    ``calibration_base``: the :class:`ConstantCurvature` to calibrate (default: ``model`` if it is
    one, else the nominal model).

    Examples
    --------
    19 measured rows (the 5 mm grid) that are the nominal model shifted 5 mm along z: the
    rigid registration finds the shift, and no error is left:

    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 5.0, 10.0)
    >>> data = Dataset(actions, ConstantCurvature().forward(actions) + [0.0, 0.0, 5.0], {"frame": "tracker", "max_displacement": 10.0})
    >>> result = compare_workspaces(data)
    >>> alignment = result.summary["alignment"]
    >>> bool(np.allclose(alignment["translation_rigid_mm"], [0.0, 0.0, 5.0], atol=1e-6))
    True
    >>> bool(result.method("thesis")["max"] < 1e-6), bool(result.method("rigid")["max"] < 1e-6)
    (True, True)
    >>> compare_workspaces(data.subset(np.arange(5)))
    Traceback (most recent call last):
    ...
    ValueError: dataset: 5 rows; a workspace comparison needs at least 10
    """
    if model is None:
        model = ConstantCurvature(max_displacement=dataset.rails.max_displacement)
    if len(dataset) < 10:
        raise ValueError(f"dataset: {len(dataset)} rows; a workspace comparison needs at least 10")
    actions, measured = dataset.actions, dataset.tips
    model_tips = np.asarray(model.forward(actions), dtype=float)

    # Per-action errors after a rigid registration (the orientation also serves the thesis method).
    rigid_err, R, t, order, _ = _best_rigid(model, actions, measured)
    axis = R[:, 2]  # the model's base z (the robot axis, base to tip) in the measured frame
    turned = model_tips @ R.T
    shift = highest_point_alignment(measured, turned, axis)
    aligned = turned + shift
    thesis_d = nearest_distances(measured, aligned)
    thesis_back = nearest_distances(aligned, measured)
    set_rigid = nearest_distances(measured, model_tips @ R.T + t)

    if calibration_base is None:
        calibration_base = model if isinstance(model, ConstantCurvature) else ConstantCurvature(
            max_displacement=dataset.rails.max_displacement
        )
    cal = calibrate(dataset, base=calibration_base, holdout=holdout, seed=seed)
    calibrated_err = np.linalg.norm(cal.model.forward(actions) - measured, axis=1)
    held = cal.report["after"].get("held_out_rows")
    if holdout > 0:
        _, test = dataset.split(1.0 - holdout, seed)
        held_err = np.linalg.norm(cal.model.forward(test.actions) - test.tips, axis=1)
    else:
        held_err = calibrated_err

    model_name = model.to_dict() if isinstance(model, KinematicModel) else {"type": type(model).__name__}
    methods = [
        _stats_row(
            "thesis",
            "thesis: clouds aligned by their highest points (translation; orientation from the rigid "
            "registration), distance from each measured point to the nearest model point",
            thesis_d,
            reverse={"mean": float(thesis_back.mean()), "max": float(thesis_back.max()), "note": "model -> nearest measured"},
        ),
        _stats_row("set_rigid", "nearest-point distances after rigid registration (rotation + translation)", set_rigid),
        _stats_row(
            "rigid",
            "per-action error after rigid registration on corresponding rows (Kabsch, best cable mapping)",
            rigid_err,
            cable_order=list(order),
        ),
        _stats_row(
            "calibrated",
            f"per-action error of the calibrated model on the {len(held_err)} rows held out of its fit"
            if holdout > 0
            else "per-action error of the calibrated model on every row (in-sample)",
            held_err,
        ),
        _stats_row("calibrated_all", "per-action error of the calibrated model on every row (in-sample for 90 %)", calibrated_err),
    ]
    if getattr(model, "frame", None) == "tracker" and dataset.frame == "tracker":
        # A model already in the data's frame (a calibration file): its own per-action error, no registration.
        own = np.linalg.norm(model_tips - measured, axis=1)
        test_rows = dataset.split(1.0 - holdout, seed)[1] if holdout > 0 else None
        held_own = own if test_rows is None else np.linalg.norm(np.asarray(model.forward(test_rows.actions)) - test_rows.tips, axis=1)
        methods.append(_stats_row("model_held_out", f"per-action error of the given model as it is, on the {len(held_own)} rows of the "
                                  f"held-out split (seed {seed}, fraction {holdout:g})", held_own))
        methods.append(_stats_row("model_all", "per-action error of the given model as it is, on every row", own))
    summary = {
        "dataset": {
            "source": str(dataset.metadata.get("source", "")),
            "rows": len(dataset),
            "frame": dataset.frame,
            "fingerprint": dataset.fingerprint(),
        },
        "model": model_name,
        "thesis": THESIS,
        "methods": methods,
        "alignment": {
            "rotation": R.tolist(),
            "translation_rigid_mm": t.tolist(),
            "translation_highest_point_mm": shift.tolist(),
            "robot_axis": axis.tolist(),
        },
        "calibration": {
            "parameters": cal.report["parameters"],
            "before": cal.report["before"],
            "after": cal.report["after"],
            "holdout": holdout,
            "seed": seed,
        },
        "units": "mm",
    }
    if held is None:
        summary["calibration"]["note"] = "no rows held out: the calibrated errors are in-sample"
    return WorkspaceComparison(summary, measured, aligned, thesis_d, rigid_err, calibrated_err, cal)


# ------------------------------------------------------------------------------ plots
def _subset(n: int, limit: int, seed: int = 0) -> np.ndarray:
    if n <= limit:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, limit, replace=False))


def robot_frame(result: WorkspaceComparison, points: np.ndarray) -> np.ndarray:
    """Points ``(N, 3)`` mm of the measured frame in the robot's base frame, by the calibrated
    registration (``T_tracker_base`` of the calibration); unchanged without a calibration.

    Examples
    --------
    Tracker-frame rows 5 mm above the nominal model's: back in the base frame, the tips are
    the model's:

    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 5.0, 10.0)
    >>> data = Dataset(actions, ConstantCurvature().forward(actions) + [0.0, 0.0, 5.0], {"frame": "tracker", "max_displacement": 10.0})
    >>> result = compare_workspaces(data)
    >>> bool(np.allclose(robot_frame(result, data.tips), ConstantCurvature().forward(actions), atol=1e-3))
    True
    """
    if result.calibration is None:
        return np.asarray(points, dtype=float)
    return result.calibration.model.to_base(points)


def plot_overlay(result: WorkspaceComparison, path, *, title: str = "Measured vs model workspace") -> Path:
    """The two clouds after the thesis's highest-point alignment (cf. Fig. 6.6), as equal-aspect
    top and side views in the robot's base frame (the calibrated registration; a rigid motion,
    so the nearest-point distances are those of the table): model points as open blue circles,
    measured points as small orange dots on top (the colours do not blend).

    Examples
    --------
    A comparison made by hand (:func:`compare_workspaces` makes one from a dataset): 19
    points, each model point on its measured one:

    >>> from tendonlab.kinematics.grid import action_grid
    >>> tips = ConstantCurvature().forward(action_grid(3, 5.0, 10.0))     # (19, 3) mm
    >>> errors = np.linspace(0.1, 1.0, len(tips))                          # (19,) mm
    >>> methods = [{"key": "thesis", "mean": 0.55}, {"key": "calibrated", "mean": 0.55}]
    >>> result = WorkspaceComparison({"methods": methods}, tips, tips, errors, errors, errors)
    >>> plot_overlay(result, "overlay.png").name
    'overlay.png'
    """
    k = _subset(len(result.measured), _OVERLAY_POINTS)
    return views(
        path,
        [
            (robot_frame(result, result.model_aligned[k]), "model (aligned by its highest point)",
             {"s": 9, "marker": "o", "facecolors": "none", "edgecolors": COLOURS["blue"], "linewidths": 0.5}),
            (robot_frame(result, result.measured[k]), "measured", {"s": 2, "color": COLOURS["orange"]}),
        ],
        title=f"{title} (thesis alignment, mean distance {result.method('thesis')['mean']:.3f} mm)",
        frame="robot base frame",
    )


@styled
def plot_histogram(result: WorkspaceComparison, path) -> Path:
    """Distances of the thesis method next to the per-action errors (cf. Fig. 6.7).

    Examples
    --------
    A comparison made by hand (:func:`compare_workspaces` makes one from a dataset):

    >>> from tendonlab.kinematics.grid import action_grid
    >>> tips = ConstantCurvature().forward(action_grid(3, 5.0, 10.0))     # (19, 3) mm
    >>> errors = np.linspace(0.1, 1.0, len(tips))                          # (19,) mm
    >>> methods = [{"key": "thesis", "mean": 0.55}, {"key": "calibrated", "mean": 0.55}]
    >>> result = WorkspaceComparison({"methods": methods}, tips, tips, errors, errors, errors)
    >>> plot_histogram(result, "histogram.png").name
    'histogram.png'
    """
    fig = new_figure((7.0, 4.4))
    ax = fig.add_subplot()
    held = result.method("calibrated")
    series = [
        (result.thesis_distances, "thesis method: nearest point after highest-point alignment"),
        (result.rigid_errors, "per action, rigid registration"),
        (result.calibrated_errors, "per action, calibrated model, every row"),
    ]
    top = max(float(np.percentile(s, 99.5)) for s, _ in series)
    bins = np.linspace(0.0, top, int(np.clip(np.sqrt(len(result.measured)), 15, 60)))
    for values, label in series:
        ax.hist(values, bins=bins, histtype="step", linewidth=1.4, label=f"{label} (mean {values.mean():.3f} mm)")
    if THESIS["mean_mm"] <= 1.5 * top:
        ax.axvline(THESIS["mean_mm"], color="k", linestyle="--", linewidth=0.8, label=f"thesis mean {THESIS['mean_mm']} mm")
    else:  # far beyond our distances: named, not drawn (it would squeeze the histograms)
        ax.plot([], [], color="k", linestyle="--", linewidth=0.8, label=f"thesis mean {THESIS['mean_mm']} mm (beyond the axis)")
    ax.set_xlabel("distance / error [mm]")
    ax.set_ylabel("points")
    ax.set_title(f"Measured vs model: distances (calibrated, held-out rows: mean {held['mean']:.3f} mm)")
    ax.legend()
    return save(fig, path)


def plot_error_map(result: WorkspaceComparison, path, *, errors=None, label="calibrated per-action error") -> Path:
    """Each measured point coloured by its error (default: the calibrated model's, every row),
    equal-aspect top and side views in the robot's base frame, with the colourbar; the largest
    errors are drawn on top.

    Examples
    --------
    A comparison made by hand (:func:`compare_workspaces` makes one from a dataset):

    >>> from tendonlab.kinematics.grid import action_grid
    >>> tips = ConstantCurvature().forward(action_grid(3, 5.0, 10.0))     # (19, 3) mm
    >>> errors = np.linspace(0.1, 1.0, len(tips))                          # (19,) mm
    >>> methods = [{"key": "thesis", "mean": 0.55}, {"key": "calibrated", "mean": 0.55}]
    >>> result = WorkspaceComparison({"methods": methods}, tips, tips, errors, errors, errors)
    >>> plot_error_map(result, "errors.png").name
    'errors.png'
    """
    errors = result.calibrated_errors if errors is None else np.asarray(errors, dtype=float)
    k = _subset(len(result.measured), _PLOT_POINTS)
    k = k[np.argsort(errors[k])]
    return views(
        path,
        [(robot_frame(result, result.measured[k]), "", {"c": errors[k], "cmap": "viridis", "s": 4})],
        title=f"Error on the measured workspace (mean {errors.mean():.3f} mm)",
        colourbar=f"{label} [mm]",
        frame="robot base frame",
    )


def write_outputs(result: WorkspaceComparison, out, *, prefix: str = "") -> dict:
    """``compare.json``, the calibration and the three PNGs in ``out``; returns their names.

    Examples
    --------
    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 5.0, 10.0)
    >>> data = Dataset(actions, ConstantCurvature().forward(actions) + [0.0, 0.0, 5.0], {"frame": "tracker", "max_displacement": 10.0})
    >>> files = write_outputs(compare_workspaces(data), "compare", prefix="exp2_")
    >>> files["json"], sorted(p.name for p in Path("compare").iterdir())
    ('exp2_workspace_compare.json', ['exp2_calibration.json', 'exp2_error_on_workspace.png', 'exp2_fig6_6_workspace_overlay.png', 'exp2_fig6_7_distance_histogram.png', 'exp2_workspace_compare.json'])
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "overlay": f"{prefix}fig6_6_workspace_overlay.png",
        "histogram": f"{prefix}fig6_7_distance_histogram.png",
        "error_map": f"{prefix}error_on_workspace.png",
        "json": f"{prefix}workspace_compare.json",
        "calibration": f"{prefix}calibration.json",
    }
    plot_overlay(result, out / files["overlay"])
    plot_histogram(result, out / files["histogram"])
    plot_error_map(result, out / files["error_map"])
    (out / files["json"]).write_text(json.dumps(result.summary, indent=2) + "\n")
    if result.calibration is not None:
        result.calibration.save(out / files["calibration"], overwrite=True)  # our own output folder
    return files


def table(summary: dict) -> str:
    """A plain-text table of the methods, thesis values beside.

    Examples
    --------
    >>> summary = {"methods": [{"key": "thesis", "mean": 0.135, "median": 0.12, "max": 0.3, "n": 19},
    ...                        {"key": "rigid", "mean": 0.13, "median": 0.122, "max": 0.267, "n": 19}]}
    >>> print(table(summary))
    method               mean   median      max       n   (mm)
    thesis              0.135    0.120    0.300      19
    rigid               0.130    0.122    0.267      19
    thesis (6.2)         2.93              7.47
    """
    lines = [f"{'method':<16}{'mean':>9}{'median':>9}{'max':>9}{'n':>8}   (mm)"]
    for m in summary["methods"]:
        lines.append(f"{m['key']:<16}{m['mean']:>9.3f}{m['median']:>9.3f}{m['max']:>9.3f}{m['n']:>8d}")
    lines.append(f"{'thesis (6.2)':<16}{THESIS['mean_mm']:>9.2f}{'':>9}{THESIS['max_mm']:>9.2f}")
    return "\n".join(lines)


# -------------------------------------------------------------------------- reproduce
def _dataset_for(ctx: Context):
    if ctx.data is not None:
        return Dataset.load(ctx.data, format=ctx.data_format), str(ctx.data)
    return ctx.artifact("dataset_collection", "dataset"), "simulated structure 1 (dataset collection step)"


@dataclass
class TwinLeaveOut:
    """The data twin's leave-out test: ``twin`` built without the rows of ``held`` (a
    :class:`~tendonlab.data.Dataset`), and ``errors`` ``(len(held),)`` mm, the distance of the
    twin's tip to the measured one at each held-out action.

    Examples
    --------
    The twin of a grid dataset of the nominal model (61 rows), 20 % held out:

    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)
    >>> data = Dataset(actions, ConstantCurvature().forward(actions), {"frame": "base", "max_displacement": 10.0})
    >>> leaveout = twin_leaveout(data, fraction=0.2)
    >>> len(leaveout.held), leaveout.errors.shape, leaveout.stats()["n"]
    (12, (12,), 12)
    """

    twin: DataTwin
    held: Dataset
    errors: np.ndarray
    fraction: float

    def stats(self) -> dict:
        """``mean``/``median``/``max``/``rms``/``p95`` (mm) and ``n`` of :attr:`errors`."""
        return _stats_row("twin_leaveout", f"data twin built without {self.fraction:.0%} of the rows, at those rows", self.errors)


def twin_leaveout(dataset: Dataset, *, fraction: float = 0.1, seed: int = 0) -> TwinLeaveOut | None:
    """The one leave-out split of the report's data twin: ``dataset.split(fraction, seed)``
    holds out the first part, the twin is built on the rest; None when the rest is not a grid
    (a twin needs one).

    Examples
    --------
    A grid dataset of the nominal model (61 rows) and a dataset of random actions (no grid):

    >>> from tendonlab.kinematics.grid import action_grid
    >>> actions = action_grid(3, 2.5, 10.0)
    >>> grid = Dataset(actions, ConstantCurvature().forward(actions), {"frame": "base", "max_displacement": 10.0})
    >>> leaveout = twin_leaveout(grid, seed=0)
    >>> len(leaveout.held), leaveout.errors.shape
    (6, (6,))
    >>> scattered = np.random.default_rng(0).uniform(0.0, 10.0, (20, 3))
    >>> print(twin_leaveout(Dataset(scattered, ConstantCurvature().forward(scattered), {"max_displacement": 10.0})))
    None
    """
    held, kept = dataset.split(fraction, seed)
    try:
        twin = DataTwin(kept)
    except DatasetError:
        return None
    err = np.linalg.norm(twin.forward(held.actions) - held.tips, axis=1)
    return TwinLeaveOut(twin, held, err, fraction)


def _run(ctx: Context) -> StepResult:
    dataset, origin = _dataset_for(ctx)
    result = compare_workspaces(dataset, seed=ctx.seed)
    files = write_outputs(result, ctx.out, prefix="exp2_")
    leaveout = twin_leaveout(dataset, seed=ctx.seed)
    twin = leaveout.stats() if leaveout is not None else None
    th, rg, cal = result.method("thesis"), result.method("rigid"), result.method("calibrated")
    metrics = {"data": origin, **{m["key"]: {k: m[k] for k in ("mean", "median", "max", "n")} for m in result.summary["methods"]}}
    metrics["calibration"] = result.summary["calibration"]["parameters"]
    simulated = ctx.data is None
    note = "simulated structure 1 vs its own nominal model" if simulated else "real data"
    rows = [
        Row("nearest-point distance, mean (thesis method)", th["mean"], THESIS["mean_mm"], "mm", note),
        Row("nearest-point distance, max (thesis method)", th["max"], THESIS["max_mm"], "mm", note),
        Row("per-action error after rigid registration, mean", rg["mean"], "not measured", "mm", "stronger: same action"),
        Row("per-action error after rigid registration, max", rg["max"], "not measured", "mm", ""),
        Row("per-action error after calibration, mean (held-out rows)", cal["mean"], "not measured", "mm", f"{cal['n']} rows"),
        Row("per-action error after calibration, max (held-out rows)", cal["max"], "not measured", "mm", ""),
        Row("per-action error after calibration, mean (every row)", result.method("calibrated_all")["mean"], "not measured", "mm",
            "in-sample for the fitted rows; the error map's mean"),
    ]
    if twin is not None:
        metrics["twin_leaveout"] = {k: twin[k] for k in ("mean", "median", "max", "n")}
        rows.append(Row("data twin leave-out error, mean (10 % of the rows held out)", twin["mean"], "", "mm",
                        f"{twin['n']} rows, split seed {ctx.seed}", target=("<", 0.25)))
    p = result.summary["calibration"]["parameters"]
    text = (
        f"Data: {origin}, {len(dataset)} rows. Calibrated: length {p['length_mm']:.2f} mm, cable radius "
        f"{p['cable_radius_mm']:.3f} mm, phi offset {p['phi_offset_deg']:.1f} deg, cable mapping "
        f"{p['cable_order']} ({p['handedness']}). "
        + (
            "The simulated structure is the nominal model plus noise and backlash, so its distances "
            "are small by construction; pass `--data` for the real comparison."
            if simulated
            else ""
        )
    )
    figs = [
        Figure(files["overlay"], "Measured and model workspaces after highest-point alignment", "Fig. 6.6"),
        Figure(files["histogram"], "Nearest-point distances (thesis method) and per-action errors", "Fig. 6.7"),
        Figure(files["error_map"], "Calibrated model's per-action error on the measured workspace (every row)", "Fig. 6.5"),
    ]
    return StepResult(metrics, rows, figs, text=text, artifacts={"comparison": result, "twin_leaveout": leaveout})


REPRODUCE = Step(
    key="workspace_compare",
    title="Experiment 2: measured vs model workspace (section 6.2, Figs 6.5-6.7)",
    run=_run,
    needs=("dataset_collection",),
)
