"""Experiment 4: following a trajectory (thesis Algorithm 9, sections 5.5 and 6.4, Figs 6.10-6.15).

The reproduce step (key ``sl_following``, order 50) trains the inverse model on the simulated
structure-1 dataset and follows a model circle on structures 1, 2 and 3 (the latter two with the
structure-1 model, as the thesis did; plus fine-tuning on a small dataset of each), and with
``--data`` the data circle on the real-data twin, with :func:`tendonlab.control.follow.follow`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from tendonlab.control.collect import run_actions
from tendonlab.control.feedback import FeedbackController
from tendonlab.control.follow import follow, plot_errors, plot_path
from tendonlab.control.learned.config import PRESETS
from tendonlab.control.learned.controller import SupervisedController
from tendonlab.control.learned.training import train_supervised
from tendonlab.data import Dataset
from tendonlab.experiments.reproduce import Context, Figure, Row, Step, StepResult
from tendonlab.kinematics.grid import action_grid
from tendonlab.robots import make_robot
from tendonlab.robots.twin import DataTwin
from tendonlab.trajectories import circle_from_data, onto_surface

#: The thesis's results of Experiment 4 (section 6.4), mm.
THESIS = {
    "structure1": {"mean": 5.37, "max": 7.3, "min": 2.91, "figs": ("Fig. 6.10", "Fig. 6.11")},
    "structure2": {"mean": 20.15, "max": 27.02, "min": 14.35, "figs": ("Fig. 6.12", "Fig. 6.13")},
    "structure3": {"mean": 13.74, "max": 18.96, "min": 7.72, "figs": ("Fig. 6.14", "Fig. 6.15")},
}


# ------------------------------------------------------------------------------ reproduce
def _structure1_dataset(ctx: Context):
    """The simulated structure-1 dataset of the collection step (a prerequisite of this step)."""
    return ctx.artifact("dataset_collection", "dataset")


def _small_dataset(spec: str, seed: int, step: float):
    actions = action_grid(3, step, 10.0)
    with make_robot(spec, seed=seed + 101) as robot:
        tips = run_actions(robot, actions)
    return Dataset(actions, tips, {"robot": spec, "frame": "base"})


def _in_base_frame(result, calibration):
    """A following result's points (tracker frame) in the robot's base frame, by ``calibration``."""
    to_base = calibration.model.to_base
    moved = {k: to_base(getattr(result, k)) for k in ("targets", "tips", "home_tips", "projections", "true_tips")
             if getattr(result, k) is not None}
    return replace(result, **moved)


def _figures(ctx, result, stem: str, title: str, thesis_figs: tuple[str, str] | None, frame: str = "base frame"):
    plot_path(result, ctx.path(f"{stem}_path.png"), title=f"{title}: path", frame=frame)
    plot_errors(result, ctx.path(f"{stem}_errors.png"), title=f"{title}: error per point")
    return [
        Figure(f"{stem}_path.png", f"{title}: measured tips against the target circle", thesis_figs[0] if thesis_figs else ""),
        Figure(f"{stem}_errors.png", f"{title}: error per trajectory point", thesis_figs[1] if thesis_figs else ""),
    ]


def run_step(ctx: Context) -> StepResult:
    """The ``sl_following`` step: train on the collected structure-1 dataset, follow the data
    circle on the three simulated structures (open loop, ``--feedback 3``, fine-tuned), and with
    ``ctx.data`` on its data twin; errors in mm.

    It trains a network and follows several circles (minutes): run it with
    ``reproduce("report", quick=True, only=["sl_following"])``, which collects the dataset it
    reads first.

    Examples
    --------
    Without the dataset step's result it refuses at once:

    >>> from pathlib import Path
    >>> run_step(Context(out=Path("report"), quick=True))
    Traceback (most recent call last):
    ...
    RuntimeError: reproduce step 'dataset_collection' has not run; run it first (declare it in needs)
    """
    metrics: dict = {}
    rows: list[Row] = []
    figures: list[Figure] = []
    config = PRESETS["fast" if ctx.quick else "default"]
    config = replace(config, seed=ctx.seed)

    # ------------------------------------------------------------- simulated structures
    dataset = _structure1_dataset(ctx)
    trained = train_supervised(dataset, config, progress=False)
    model = trained.model
    metrics["sim_train_seconds"] = round(trained.seconds, 2)
    metrics["sim_train_rows"] = model.metadata["train_rows"]
    controller = SupervisedController(model, name="model (sim structure 1)", max_distance=None)
    circle = circle_from_data(dataset, points=100 if not ctx.quick else 50)
    metrics["circle"] = {k: circle.metadata[k] for k in ("axis", "height_mm", "centre_mm", "radius_mm", "points")}
    fine_step = 1.0 if ctx.quick else 0.5
    for structure in ("structure1", "structure2", "structure3"):
        spec = f"sim:{structure}"
        with make_robot(spec, seed=ctx.seed) as robot:
            res = follow(controller, robot, circle, surface="auto")
            fb = follow(FeedbackController(controller, model.jacobian, 3), robot, circle, surface="auto")
        entry = {"open_loop": res.summary(), "feedback3": fb.summary()}
        thesis = THESIS[structure]
        label = f"sim {structure}"
        rows += [
            Row(f"{label}: mean error, open loop", res.measured_errors.mean(), thesis["mean"], "mm", "model trained on structure 1"),
            Row(f"{label}: max / min error, open loop", f"{res.measured_errors.max():.2f} / {res.measured_errors.min():.2f}", f"{thesis['max']} / {thesis['min']}", "mm"),
            Row(f"{label}: mean error, --feedback 3", fb.measured_errors.mean(), "", "mm", "thesis future work"),
            Row(f"{label}: reachability floor of the circle (mean)", res.floor.mean(), "", "mm", "distance of the targets to the model surface"),
        ]
        figures += _figures(ctx, res, f"sl_{structure}", f"SL model on simulated {structure}", thesis["figs"])
        if structure != "structure1":
            small = _small_dataset(spec, ctx.seed, fine_step)
            tuned = train_supervised(small, replace(config, inverse_epochs=max(5, config.inverse_epochs // 2), ridge=1e-3, val_fraction=0.0), init=model).model
            tuned_ctrl = SupervisedController(tuned, name=f"fine-tuned on {structure}", max_distance=None)
            with make_robot(spec, seed=ctx.seed) as robot:
                ft = follow(tuned_ctrl, robot, circle, surface="auto")
            entry["fine_tuned"] = {**ft.summary(), "fine_tune_rows": len(small)}
            rows.append(Row(f"{label}: mean error after fine-tuning on {len(small)} rows", ft.measured_errors.mean(), "", "mm", f"{fine_step:g} mm grid"))
        metrics[f"sim_{structure}"] = entry

    # ----------------------------------------------------------------- real data twin
    if ctx.data is not None:
        data = Dataset.load(ctx.data, format=ctx.data_format)
        train_set, test_set = data.split(0.9, seed=ctx.seed)
        real = train_supervised(train_set, config, progress=False, validation=test_set)
        twin = DataTwin(data)
        real_ctrl = SupervisedController(real.model, name="model (measured data)", max_distance=None)
        test = test_set.subset(np.arange(min(len(test_set), 500 if ctx.quick else 2000)))
        held = np.linalg.norm(twin.forward(real.model.inverse(test.tips)) - test.tips, axis=1)
        surface = twin.reachable_surface()
        thesis_circle = circle_from_data(data)
        on_surface = onto_surface(thesis_circle, surface)
        res = follow(real_ctrl, twin, thesis_circle, surface=surface)
        res_on = follow(real_ctrl, twin, on_surface, surface=surface)
        fb_on = follow(FeedbackController(real_ctrl, real.model.jacobian, 3), twin, on_surface, surface=surface)
        metrics["twin"] = {
            "train_seconds": round(real.seconds, 2),
            "train_rows": len(train_set),
            "heldout_rows": len(test),
            "heldout_tip_error_mean_mm": float(held.mean()),
            "heldout_tip_error_median_mm": float(np.median(held)),
            "thesis_circle": res.summary(),
            "surface_circle_open_loop": res_on.summary(),
            "surface_circle_feedback3": fb_on.summary(),
        }
        rows += [
            Row(f"supervised model at {len(test)} held-out measured tips, mean tip error (through the data twin)", held.mean(), "", "mm",
                "model trained on 90 % of the rows", target=("<=", 0.25)),
            Row("data twin: thesis-style circle, mean error", res.measured_errors.mean(), THESIS["structure1"]["mean"], "mm",
                f"floor {res.floor.mean():.3f} mm"),
            Row("data twin: thesis-style circle, mean above its floor", res.measured_errors.mean() - res.floor.mean(), "", "mm", "", target=("<=", 0.3)),
            Row("data twin: circle on the reachable surface, open loop", res_on.measured_errors.mean(), "", "mm", "", target=("<=", 0.20)),
            Row("data twin: circle on the reachable surface, --feedback 3", fb_on.measured_errors.mean(), "", "mm", "", target=("<=", 0.10)),
        ]
        # Drawn in the robot's base frame: the calibrated registration of Experiment 2.
        calibration = ctx.artifact("workspace_compare", "comparison").calibration
        figures += _figures(ctx, _in_base_frame(res, calibration), "sl_twin", "SL model on the data twin (structure 1)",
                            THESIS["structure1"]["figs"], frame="robot base frame")
    text = (
        "The inverse model is trained on the simulated structure-1 dataset and follows the section-5.5 "
        "circle made from that dataset on all three simulated structures (structures 2 and 3 with the "
        "structure-1 model, as the thesis; then fine-tuned on a small grid of each). Simulated structures "
        "are settings, not measurements. With --data, the model trained on 90 % of the measured rows follows "
        "the thesis-style circle and the same circle moved onto the twin's reachable surface."
    )
    return StepResult(metrics, rows, figures, text=text)


REPRODUCE = Step(
    key="sl_following",
    title="Experiment 4: trajectory following with the supervised model (sections 5.5, 6.4)",
    run=run_step,
    needs=("dataset_collection", "workspace_compare"),  # the dataset; the calibration that draws --data in the robot frame
)
