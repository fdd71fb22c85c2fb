"""Latency of a learned model's predict: one target at a time, and a batch of 3,025, in one run.

    python benchmarks/predict_latency.py [--data ../shared/data/armlab/measured.csv] [--model M.safetensors]

Loads ``--model`` (or trains the default supervised preset on a seeded 90 % of ``--data`` in a
child process, about 5-15 s, so that torch is not loaded where the latency is measured, as in
``tendonlab predict``), draws ``--batch`` measured tips (seeded) as targets and measures, warm,
through the ``model:`` controller's ``predict`` (refinement, restarts and the far-target check
included):

* one target per call, ``--batch`` calls (after ``--warmup`` calls): median, p95 and p99 wall time;
* all targets in one call, ``--repeats`` times: each wall time and the best;
* that the batch's commands equal the one-by-one commands (largest difference, mm).

With numba (the ``fast`` extra) installed, one target per call runs compiled and a large batch in
numpy (``SupervisedModel.compiled``, default None); ``--numpy`` measures the one solver in numpy
for both, ``--compiled`` the compiled refinement for both (the JSON's ``refinement`` says which ran).

The machine's load average is recorded before and after, with the CPU count, the BLAS thread
setting (``OPENBLAS_NUM_THREADS``; one thread is faster for these small products on a shared
machine), Python and numpy versions and the date. Prints a table and one JSON object
(``--json FILE`` also writes it).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "armlab" / "measured.csv"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(DEFAULT_DATA), help="measured dataset (default ../shared/data/armlab/measured.csv)")
    ap.add_argument("--model", default=None, help="a model checkpoint (default: train the default preset on --data)")
    ap.add_argument("--seed", type=int, default=0, help="split and target seed (default 0)")
    ap.add_argument("--batch", type=int, default=3025, help="targets (default 3025)")
    ap.add_argument("--warmup", type=int, default=100, help="single calls before timing (default 100)")
    ap.add_argument("--repeats", type=int, default=5, help="timed batch calls (default 5)")
    ap.add_argument("--numpy", action="store_true", help="refine with the one solver in numpy even where numba is installed")
    ap.add_argument("--compiled", action="store_true", help="refine compiled (numba) for the batch too")
    ap.add_argument("--json", default=None, metavar="FILE", help="also write the JSON result here")
    ap.add_argument("--train-to", default=None, metavar="FILE", help=argparse.SUPPRESS)  # the child's job
    args = ap.parse_args()

    from tendonlab.control.learned.controller import SupervisedController
    from tendonlab.control.learned.model import load_model
    from tendonlab.data import Dataset

    data = Dataset.load(args.data)
    if args.train_to:
        _train(data, args.seed, args.train_to)
        return
    trained = None
    if args.model:
        model = load_model(args.model)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "model.safetensors"
            started = time.perf_counter()
            subprocess.run([sys.executable, __file__, "--data", args.data, "--seed", str(args.seed), "--train-to", str(path)], check=True)
            trained = round(time.perf_counter() - started, 2)
            model = load_model(path)
    if args.numpy or args.compiled:
        model.compiled = args.compiled
    try:
        from tendonlab.control.learned.refine import compiled_applies

        refinement = {f"{rows} target(s) per call": "compiled (numba)" if compiled_applies(model, rows) else "numpy (the one solver)"
                      for rows in (1, args.batch)}
    except ImportError:  # code from before the compiled refinement
        refinement = "numpy (the one solver)"
    ctrl = SupervisedController(model, name="model")
    targets = data.tips[np.random.default_rng(args.seed).choice(len(data), args.batch, replace=False)]

    load_before = os.getloadavg()
    for i in range(args.warmup):
        ctrl.predict(targets[i % len(targets)])
    single, one_by_one = np.empty(len(targets)), np.empty((len(targets), model.rails.n_cables))
    for i, t in enumerate(targets):
        t0 = time.perf_counter()
        one_by_one[i] = ctrl.predict(t)
        single[i] = time.perf_counter() - t0
    batch_s = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        batch = ctrl.predict(targets)
        batch_s.append(time.perf_counter() - t0)
    load_after = os.getloadavg()

    out = {
        "date": datetime.now(timezone.utc).replace(microsecond=0).isoformat(),
        "machine": {
            "cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
            "loadavg_before": [round(x, 2) for x in load_before], "loadavg_after": [round(x, 2) for x in load_after],
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "(unset)"),
            "python": platform.python_version(), "numpy": np.__version__, "numba": _numba_version(),
        },
        "model": args.model or f"default preset trained on 90 % of {args.data} (seed {args.seed}), {trained} s with start-up",
        "forward_network": {"depth": model.config.forward.depth, "width": model.config.forward.width},
        "refine_steps": model.config.refine,
        "refinement": refinement,
        "targets": len(targets),
        "single_ms": {
            "median": round(1e3 * float(np.median(single)), 4),
            "p95": round(1e3 * float(np.percentile(single, 95)), 4),
            "p99": round(1e3 * float(np.percentile(single, 99)), 4),
            "max": round(1e3 * float(single.max()), 4),
        },
        "batch_s": {"best": round(min(batch_s), 4), "each": [round(s, 4) for s in batch_s]},
        "batch_minus_one_by_one_max_mm": float(np.abs(batch - one_by_one).max()),
    }
    rows = [
        ("one target, median (ms)", out["single_ms"]["median"], ""),
        ("one target, p95 (ms)", out["single_ms"]["p95"], "< 0.5"),
        (f"{len(targets)} targets in one batch, best (s)", out["batch_s"]["best"], "< 0.3"),
        ("batch vs one by one, largest difference (mm)", out["batch_minus_one_by_one_max_mm"], "~1e-9"),
    ]
    for name, value, target in rows:
        print(f"{name:48s} {value:12.6g}   {target}")
    print(f"refinement: {refinement}; load average before {out['machine']['loadavg_before']}, after {out['machine']['loadavg_after']}")
    text = json.dumps(out, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")


def _numba_version() -> str:
    try:
        import numba
    except ImportError:
        return "(not installed)"
    return numba.__version__


def _train(data, seed: int, path: str) -> None:
    """Train the default preset on a seeded 90 % of ``data`` and save it to ``path``."""
    from dataclasses import replace

    from tendonlab.control.learned.config import PRESETS
    from tendonlab.control.learned.training import train_supervised

    train_set, _ = data.split(0.9, seed=seed)
    train_supervised(train_set, replace(PRESETS["default"], seed=seed)).model.save(path)


if __name__ == "__main__":
    main()
