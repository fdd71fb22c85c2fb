"""Forward kinematics throughput and latency, against a straightforward numpy eq. 4.2-4.5.

    python benchmarks/bench_kinematics.py [--n 1000000] [--repeats 5]

Both run in the same process on the same 1,000,000 random displacement triples; the best of
``repeats`` runs is reported for each. Target: tendonlab >= 3x the straightforward version;
one single-point call under 10 us.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from tendonlab.kinematics import ConstantCurvature


def straightforward_forward(d: np.ndarray, L: float = 110.0, r: float = 5.0) -> np.ndarray:
    """Eq. 4.3-4.5 then the translation column of eq. 4.2, as a user would write it in numpy."""
    l1, l2, l3 = (L - d[:, 0]), (L - d[:, 1]), (L - d[:, 2])
    phi = np.arctan2(np.sqrt(3) * (l2 + l3 - 2 * l1), 3 * (l2 - l3))
    q = np.sqrt(l1**2 + l2**2 + l3**2 - l1 * l2 - l1 * l3 - l2 * l3)
    kappa = 2 * q / (r * (l1 + l2 + l3))
    theta = 2 * q / (3 * r)
    x = np.cos(phi) * (1 - np.cos(theta)) / kappa
    y = np.sin(phi) * (1 - np.cos(theta)) / kappa
    z = np.sin(theta) / kappa
    return np.stack([x, y, z], axis=1)


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    model = ConstantCurvature()
    rng = np.random.default_rng(0)
    d = rng.uniform(0.01, 10, (args.n, 3))  # away from straight so the textbook form is defined
    ours = model.forward(d)
    ref = straightforward_forward(d)
    max_diff = float(np.abs(ours - ref).max())
    t_ours = best_of(lambda: model.forward(d), args.repeats)
    t_ref = best_of(lambda: straightforward_forward(d), args.repeats)
    one = d[0].copy()
    calls = 20000
    t = time.perf_counter()
    for _ in range(calls):
        model.forward(one)
    single_us = (time.perf_counter() - t) / calls * 1e6
    result = {
        "n": args.n,
        "tendonlab_s": round(t_ours, 4),
        "straightforward_s": round(t_ref, 4),
        "speedup": round(t_ref / t_ours, 2),
        "max_abs_difference_mm": max_diff,
        "single_point_us": round(single_us, 2),
        "machine": f"{platform.machine()}, {platform.python_version()}, numpy {np.__version__}",
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
