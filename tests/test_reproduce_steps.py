"""The reproduce steps of Experiments 2 and 4 in quick mode: their metrics, figures and prerequisites.

One quick run of ``sl_following`` and ``workspace_compare`` (both read the simulated structure-1
dataset of ``dataset_collection``, which runs first as their prerequisite); the bounds are the
quick run's values (seed 0) with a wide margin.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from tendonlab.experiments.following import THESIS as EXP4
from tendonlab.experiments.reproduce import reproduce
from tendonlab.experiments.workspace_compare import THESIS as EXP2
from tendonlab.kinematics import ConstantCurvature
from tendonlab.kinematics.grid import action_grid

STEPS = ["sl_following", "workspace_compare"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    metrics = reproduce(out, quick=True, only=STEPS, progress=False)
    return out, metrics


def test_the_prerequisite_ran_first_and_is_reported(run):
    out, metrics = run
    assert list(metrics) == ["dataset_collection", "workspace_compare", "sl_following"]
    config = json.loads((out / "config.json").read_text())
    assert config["prerequisites"] == ["dataset_collection"] and config["quick"] is True
    collected = metrics["dataset_collection"]
    assert collected["moves"] == len(action_grid(3, collected["step_mm"], 10.0))
    assert "Run as a prerequisite of workspace_compare, sl_following" in (out / "report.md").read_text()
    assert json.loads((out / "metrics.json").read_text()).keys() == metrics.keys()


def test_every_figure_of_the_report_exists(run):
    out, _ = run
    report = (out / "report.md").read_text()
    files = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    for stem in ("sl_structure1", "sl_structure2", "sl_structure3"):
        assert f"{stem}_path.png" in files and f"{stem}_errors.png" in files
    assert "exp2_fig6_6_workspace_overlay.png" in files
    for name in files:
        assert (out / name).stat().st_size > 1000, name
    for structure, thesis in EXP4.items():
        for fig in thesis["figs"]:
            assert f"cf. thesis {fig}" in report, (structure, fig)


def test_sl_following_on_structure1_follows_the_circle_to_its_floor(run):
    m = run[1]["sl_following"]
    assert 0 < m["sim_train_rows"] <= run[1]["dataset_collection"]["moves"]
    lo, hi = run[1]["dataset_collection"]["min_mm"][2], run[1]["dataset_collection"]["max_mm"][2]
    assert lo < m["circle"]["height_mm"] < hi and m["circle"]["radius_mm"] > 10.0
    s1 = m["sim_structure1"]
    open_loop, feedback = s1["open_loop"], s1["feedback3"]
    # Quick run: 2.1 mm mean, nearly all of it the circle's distance to the reachable surface.
    assert open_loop["mean_mm"] < 3.5 < EXP4["structure1"]["mean"]
    assert open_loop["mean_mm"] - open_loop["floor_mean_mm"] < 0.5
    assert feedback["mean_mm"] <= open_loop["mean_mm"] + 0.05
    assert open_loop["points"] == feedback["points"] == m["circle"]["points"]


@pytest.mark.parametrize("structure", ["structure2", "structure3"])
def test_sl_following_on_another_structure_needs_feedback_or_fine_tuning(run, structure):
    m = run[1]["sl_following"]
    entry = m[f"sim_{structure}"]
    open_loop = entry["open_loop"]["mean_mm"]
    # The structure-1 model misses the other structures by far more than its own (quick: 18, 13 mm).
    assert open_loop > 2.5 * m["sim_structure1"]["open_loop"]["mean_mm"]
    assert entry["open_loop"]["mean_above_floor_mm"] > 5.0
    # Three corrective moves and fine-tuning on a small grid each remove much of it (quick: 9/3, 7/3 mm).
    assert entry["feedback3"]["mean_mm"] < 0.7 * open_loop
    assert entry["fine_tuned"]["mean_mm"] < 0.7 * open_loop
    assert entry["fine_tuned"]["fine_tune_rows"] > 0


def test_workspace_compare_on_simulated_structure1(run):
    metrics = run[1]
    m = metrics["workspace_compare"]
    rows = metrics["dataset_collection"]["moves"]
    assert m["data"] == "simulated structure 1 (dataset collection step)"
    assert m["thesis"]["n"] == m["rigid"]["n"] == rows and m["calibrated"]["n"] == round(0.1 * rows)
    # Structure 1 is the nominal model plus 0.1 mm noise and backlash (quick: 0.31, 0.30, 0.24, 0.20 mm).
    assert m["thesis"]["mean"] < 1.0 and m["rigid"]["mean"] < 1.0
    assert m["calibrated"]["mean"] < 0.5 and m["calibrated"]["mean"] <= m["rigid"]["mean"]
    assert m["twin_leaveout"]["mean"] < 0.5
    nominal = ConstantCurvature()
    assert m["calibration"]["length_mm"] == pytest.approx(nominal.length, abs=1.0)
    assert m["calibration"]["cable_radius_mm"] == pytest.approx(nominal.cable_radius, abs=0.2)
    assert np.isfinite([m[k]["max"] for k in ("thesis", "rigid", "calibrated")]).all()


def test_workspace_compare_writes_its_summary_and_calibration(run):
    out, metrics = run
    summary = json.loads((out / "exp2_workspace_compare.json").read_text())
    assert summary["dataset"]["rows"] == metrics["dataset_collection"]["moves"]
    by_key = {row["key"]: row for row in summary["methods"]}
    assert by_key["calibrated"]["mean"] == metrics["workspace_compare"]["calibrated"]["mean"]
    calibration = json.loads((out / "exp2_calibration.json").read_text())
    assert calibration["report"]["parameters"] == summary["calibration"]["parameters"]
    report = (out / "report.md").read_text()
    assert f"| {EXP2['mean_mm']:.3f} |" in report and f"| {EXP2['max_mm']:.3f} |" in report  # the thesis's values beside ours
