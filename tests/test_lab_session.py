"""A lab's whole session on the virtual bench, from the command line only, over the line
protocol and over Modbus TCP: serve, collect, calibrate, train, make a circle, follow with
feedback through the bench and its NatNet stream, the console following in headless Chromium,
the replay of the run, and reproduce on the collected set (``benchmarks/lab_session.py``).

The browser steps need Debian's ``chromium`` and ``chromium-driver``: without them they are
left out, unless ``TENDONLAB_REQUIRE_BROWSER=1`` (set by ``.ci/run``), where the test fails.
"""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

import pytest

from tendonlab.data import read_dataset

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("lab_session", ROOT / "benchmarks" / "lab_session.py")
lab_session = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(lab_session)

REQUIRED = os.environ.get("TENDONLAB_REQUIRE_BROWSER") == "1"


@pytest.mark.parametrize("transport", ["line", "modbus"])
def test_the_lab_session_runs_end_to_end_from_the_command_line(tmp_path, transport):
    if transport == "modbus":
        pytest.importorskip("pymodbus", reason="the bench over Modbus needs the extra tendonlab[modbus]")
    missing = lab_session._browser.missing_browser()
    if missing and REQUIRED:
        pytest.fail(missing + "; TENDONLAB_REQUIRE_BROWSER=1 says this run must have one")
    browser = not missing and importlib.util.find_spec("viser") is not None
    work = tmp_path / transport
    result = lab_session.run_session(work, transport, browser=browser)
    # collect through the bench: the 1 mm canonical grid, in the tracker frame.
    data = read_dataset(work / "lab.parquet")
    assert len(data) == 331 and data.frame == "tracker"
    # follow on the bench with feedback: judged by the model (no robot model on a bench), every point done.
    summary = result["follow"]["summary"]
    assert summary["points"] == 20 and summary["robot"].startswith("bench:") and summary["frame"] == "tracker"
    assert summary["true_error"] is None and "floor_mean_mm" in summary
    # The simulated structure behind the bench, a 1 mm grid, feedback: well under a millimetre
    # (0.204-0.268 mm measured over bench seeds 1-5 on both transports, tracker noise included;
    # the test runs seed 1: 0.268 line, 0.239 Modbus).
    assert summary["measured_error"]["mean_mm"] < 1.0
    assert {"follow.csv", "summary.json", "path.png", "errors.png", "log.txt", "config.toml"} <= set(os.listdir(work / "run"))
    assert (work / "report" / "report.md").exists()
    if browser:
        assert "follow done: 20 targets" in result["console"]["log"]
        assert "follow done" in result["console"]["page"]
        page = result["replay"]["page"]
        assert "follow run" in page and "20 rows, tracker frame" in page
        assert result["replay"]["backbone_pixels"] > 500  # the robot is drawn, with the calibration's model
    assert json.loads((work / "run" / "summary.json").read_text())["frame"] == "tracker"
