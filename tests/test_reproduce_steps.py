"""The reproduce steps of Experiments 2 and 4 in quick mode: their metrics, figures and prerequisites.

One quick run of ``sl_following`` and ``workspace_compare`` (both read the simulated structure-1
dataset of ``dataset_collection``, which runs first as their prerequisite); the bounds are the
quick run's values (seed 0) with a wide margin.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from tendonlab.data import Dataset
from tendonlab.experiments.following import THESIS as EXP4
from tendonlab.experiments.reproduce import (
    Row,
    Step,
    StepResult,
    _report,
    _section,
    format_value,
    load_steps,
    plan,
    reproduce,
    target_counts,
)
from tendonlab.experiments.rl import heldout_twin
from tendonlab.experiments.workspace_compare import THESIS as EXP2
from tendonlab.experiments.workspace_compare import twin_leaveout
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
    measured_open, measured_fb = open_loop["measured_error"]["mean_mm"], feedback["measured_error"]["mean_mm"]
    # Quick run: 2.1 mm mean, nearly all of it the circle's distance to the reachable surface.
    assert measured_open < 3.5 < EXP4["structure1"]["mean"]
    assert measured_open - open_loop["floor_mean_mm"] < 0.5
    assert measured_fb <= measured_open + 0.05
    assert feedback["true_error"]["mean_mm"] <= open_loop["true_error"]["mean_mm"] + 0.05
    assert open_loop["points"] == feedback["points"] == m["circle"]["points"]


@pytest.mark.parametrize("structure", ["structure2", "structure3"])
def test_sl_following_on_another_structure_needs_feedback_or_fine_tuning(run, structure):
    m = run[1]["sl_following"]
    entry = m[f"sim_{structure}"]
    open_loop = entry["open_loop"]["measured_error"]["mean_mm"]
    # The structure-1 model misses the other structures by far more than its own (quick: 18, 13 mm).
    assert open_loop > 2.5 * m["sim_structure1"]["open_loop"]["measured_error"]["mean_mm"]
    assert entry["open_loop"]["measured_error"]["mean_above_floor_mm"] > 5.0
    # Three corrective moves and fine-tuning on a small grid each remove much of it (quick: 9/3, 7/3 mm).
    assert entry["feedback3"]["measured_error"]["mean_mm"] < 0.7 * open_loop
    assert entry["fine_tuned"]["measured_error"]["mean_mm"] < 0.7 * open_loop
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
    assert f"| {EXP2['mean_mm']:g} mm |" in report and f"| {EXP2['max_mm']:g} mm |" in report  # the thesis's values beside ours


# ------------------------------------------------------------------ the report's rows and targets
def _one_step_report(rows: list[Row]) -> str:
    step = Step("demo", "Demo step", run=lambda ctx: None)
    result = StepResult({}, rows)
    section = _section(step, result, 0.1)
    metrics = {"demo": {"targets": [r.target_record() for r in rows if r.target is not None]}}
    return _report({"tendonlab": "0", "started": "now", "quick": True, "seed": 0, "data": None}, [section], target_counts(metrics))


def test_a_row_with_a_target_shows_pass_and_fail():
    met = Row("random targets within 0.5 mm", 100.0, unit="%", target=(">=", 99))
    missed = Row("circle mean error", 0.417, unit="mm", note="shortened", target=("<=", 0.10))
    plain = Row("collection time", 2.7, unit="s")
    assert met.passed is True and missed.passed is False and plain.passed is None
    report = _one_step_report([met, missed, plain])
    assert "| random targets within 0.5 mm | 100 % |  | target \u2265 99 %: pass |  |" in report
    assert "| circle mean error | 0.417 mm |  | target \u2264 0.1 mm: **FAIL** | shortened |" in report
    assert "| collection time | 2.7 s |  |  |  |" in report
    assert "Targets: 1 of 2 met; missed (1): circle mean error." in report
    assert Row("nan", float("nan"), unit="mm", target=("<", 1.0)).passed is False


def test_a_target_needs_a_known_comparison_and_a_number():
    with pytest.raises(ValueError, match="comparison '=<' is not one of"):
        Row("x", 1.0, target=("=<", 2.0))
    with pytest.raises(ValueError, match="a target needs a number to judge"):
        Row("x", "1.0 / 2.0", target=("<=", 2.0))


def test_numbers_print_by_their_unit():
    assert format_value(100.0, "%") == "100 %" and format_value(99.53, "%") == "99.5 %"
    assert format_value(0.50512, "mm") == "0.505 mm" and format_value(9261) == "9,261"
    assert format_value(2.93, "mm", given=True) == "2.93 mm" and format_value("not measured", "mm") == "not measured"
    assert format_value("1.2 x 1.2 x 0.5", "mm") == "1.2 x 1.2 x 0.5 mm"


def test_every_target_of_a_run_is_counted_in_metrics(run):
    out, metrics = run
    counts = target_counts(metrics)
    assert counts["pass"] + counts["fail"] >= 1  # the twin's leave-out target of Experiment 2
    report = (out / "report.md").read_text()
    assert f"Targets: {counts['pass']} of {counts['pass'] + counts['fail']} met" in report
    assert "Seeding:" in report


def test_a_resumed_report_counts_the_targets_of_the_kept_steps(run, tmp_path):
    import shutil

    out = tmp_path / "R"
    shutil.copytree(run[0], out)
    before = target_counts(json.loads((out / "metrics.json").read_text()))
    reproduce(out, quick=True, only=["model_workspace"], progress=False, resume=True)
    after = json.loads((out / "metrics.json").read_text())
    assert "model_workspace" in after and target_counts(after) == before  # the workspace rows have no target
    total = before["pass"] + before["fail"]
    assert f"Targets: {before['pass']} of {total} met" in (out / "report.md").read_text()


# ------------------------------------------------------------------ one value per quantity
def test_the_twin_leave_out_is_one_split(run):
    """The RL step's twin and its targets come from Experiment 2's one leave-out split."""
    out, metrics = run
    path = out / "dataset_sim_structure1.parquet"
    leaveout = twin_leaveout(Dataset.load(path), seed=0)
    assert leaveout.errors.mean() == pytest.approx(metrics["workspace_compare"]["twin_leaveout"]["mean"], abs=1e-12)
    twin, held, floor = heldout_twin(path, seed=0, targets=40)
    assert set(map(tuple, held.actions)) <= set(map(tuple, leaveout.held.actions))
    np.testing.assert_allclose(floor, np.linalg.norm(twin.forward(held.actions) - held.tips, axis=1))
    assert len(twin.forward(held.actions)) == 40 and float(np.max(floor)) <= float(leaveout.errors.max())
    # The RL step reads that split from Experiment 2 rather than making its own.
    assert "workspace_compare" in [s.key for s, _ in plan(load_steps(), ["rl_following"])]


# ------------------------------------------------------------------ wording for users
_INTERNAL = re.compile(r"\bissues? ?#?\d+|\bthe lead\b|\blead engineer|\bhelper session|\bcommit [0-9a-f]{7}|\bthe brief\b", re.I)


def test_no_project_internal_wording_in_user_facing_text():
    root = Path(__file__).resolve().parents[1]
    files = [root / "README.md", *root.glob("docs/**/*.md"), *root.glob("src/tendonlab/**/*.py"), *root.glob("benchmarks/*.py"), *root.glob("scripts/*.py")]
    hits = [f"{p.relative_to(root)}:{i}: {line.strip()}" for p in files for i, line in enumerate(p.read_text().splitlines(), 1)
            if _INTERNAL.search(line)]
    assert not hits, "project-internal wording in user-facing text:\n" + "\n".join(hits)


# ------------------------------------------------------------------ the documentation's figures
def test_docs_figures_script_copies_the_report_figures_with_their_captions(run, tmp_path):
    import importlib.util

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("docs_figures", root / "scripts" / "docs_figures.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    out, _ = run
    page = tmp_path / "figures.md"
    assert script.main(["--report", str(out), "--out", str(tmp_path / "figures"), "--page", str(page)]) == 0
    text = page.read_text()
    pngs = sorted(p.name for p in (tmp_path / "figures").glob("*.png"))
    assert "sl_structure1_path.png" in pngs and "exp2_fig6_6_workspace_overlay.png" in pngs
    assert all(f"](figures/{name})" in text for name in pngs)
    assert all((tmp_path / "figures" / name).stat().st_size < 200 * 1024 for name in pngs)
    assert "generated by `python scripts/docs_figures.py" in text
    # The page in docs/ lists only figures that exist there.
    docs_page = (root / "docs" / "figures.md").read_text()
    for name in re.findall(r"\]\(figures/([^)]+)\)", docs_page):
        assert (root / "docs" / "figures" / name).stat().st_size < 200 * 1024, name
