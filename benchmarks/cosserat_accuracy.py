"""Cosserat rod: closed forms, a scipy reference, and throughput against that reference.

    python benchmarks/cosserat_accuracy.py [--configs 12] [--batch 4096] [--threads 1] [--json]

1. Closed forms, as errors relative to the rod's length (target 1e-6):
   * no load, parallel tendons: constant curvature, the constant-curvature model's tip;
   * one taut tendon: the closed-form arc (curvature tau r / EI, tau from the tendon's compliance);
   * a cantilever under a small tip load: Euler-Bernoulli ``F L^3 / (3 EI)``;
   * a uniform load: ``w L^4 / (8 EI)``.
2. A straightforward reference written here: Rucker & Webster's equations (A, B, G, H matrices,
   one ``numpy.linalg.solve`` per step) integrated by ``scipy.integrate.solve_ivp`` (RK45,
   rtol 1e-10) and shot by ``scipy.optimize.root`` (hybr), on random commands with self-weight
   and a tip load; the batched torch solver must agree to 1e-6 of the length.
3. Throughput: configurations per second of the reference (one at a time) and of the batched
   solver (``--batch`` random commands at once), and the batched solver's time for one command.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

L = 110.0


def hat(x):
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


class Reference:
    """Shooting with scipy on the fully constrained rod of ``rod`` (one configuration at a time)."""

    def __init__(self, rod):
        seg = rod.segments[0]
        self.L = seg.length
        self.Kse = np.diag([seg.shear_stiffness, seg.shear_stiffness, seg.axial_stiffness])
        self.Kbt = np.diag([seg.bending_stiffness, seg.bending_stiffness, seg.torsional_stiffness])
        off = seg.offsets()
        self.r = np.c_[off, np.zeros(len(off))]
        self.fe = seg.weight * np.asarray(rod.gravity)
        self.Ft = np.asarray(rod.tip_force)
        self.Mt = np.asarray(rod.tip_moment)
        self.F = seg.bending_stiffness / self.L**2
        self.comp = np.asarray(rod.compliance)
        self.gain = self.L * (1 / seg.axial_stiffness + (self.r**2).sum(1) / seg.bending_stiffness) + self.comp

    def rhs(self, s, y, tau):
        R = y[3:12].reshape(3, 3)
        v, u = y[12:15], y[15:18]
        A = np.zeros((3, 3))
        B = np.zeros((3, 3))
        G = np.zeros((3, 3))
        H = np.zeros((3, 3))
        a = np.zeros(3)
        b = np.zeros(3)
        lengths = np.zeros(len(tau))
        for i, ri in enumerate(self.r):
            pd = hat(u) @ ri + v  # the tendon's tangent in the body frame
            nrm = np.linalg.norm(pd)
            Ai = -tau[i] * hat(pd) @ hat(pd) / nrm**3
            Bi = hat(ri) @ Ai
            A += Ai
            B += Bi
            G -= Ai @ hat(ri)
            H -= Bi @ hat(ri)
            ai = Ai @ (hat(u) @ pd)
            a += ai
            b += hat(ri) @ ai
            lengths[i] = nrm
        e3 = np.array([0.0, 0.0, 1.0])
        c = -hat(u) @ self.Kbt @ u - hat(v) @ self.Kse @ (v - e3) - b
        d = -hat(u) @ self.Kse @ (v - e3) - R.T @ self.fe - a
        xi = np.linalg.solve(np.block([[self.Kse + A, G], [B, self.Kbt + H]]), np.r_[d, c])
        return np.r_[R @ v, (R @ hat(u)).ravel(), xi, lengths]

    def shoot(self, x, dcmd):
        from scipy.integrate import solve_ivp

        n0, m0, z = x[:3] * self.F, x[3:6] * self.F * self.L, x[6:]
        tau = self.F * np.maximum(z, 0.0)
        v0 = np.linalg.solve(self.Kse, n0) + [0.0, 0.0, 1.0]
        u0 = np.linalg.solve(self.Kbt, m0)
        y0 = np.r_[np.zeros(3), np.eye(3).ravel(), v0, u0, np.zeros(len(tau))]
        sol = solve_ivp(self.rhs, (0.0, self.L), y0, method="RK45", rtol=1e-10, atol=1e-12, args=(tau,))
        y = sol.y[:, -1]
        R = y[3:12].reshape(3, 3)
        v, u = y[12:15], y[15:18]
        nL = R @ self.Kse @ (v - [0.0, 0.0, 1.0])
        mL = R @ self.Kbt @ u
        for i, ri in enumerate(self.r):
            pd = hat(u) @ ri + v
            t = R @ pd / np.linalg.norm(pd)
            nL = nL + tau[i] * t
            mL = mL + tau[i] * np.cross(R @ ri, t)
        e = self.L - y[18:] + self.comp * tau - dcmd + self.F * self.gain * np.minimum(z, 0.0)
        res = np.r_[(nL - self.Ft) / self.F, (mL - self.Mt) / (self.F * self.L), e]
        return res, y[:3]

    def solve(self, dcmd, x0):
        from scipy.optimize import root

        out = root(lambda x: self.shoot(x, dcmd)[0], x0, method="hybr", options={"xtol": 1e-13})
        return self.shoot(out.x, dcmd)[1], out


def closed_forms():
    from tendonlab.kinematics import ConstantCurvature
    from tendonlab.kinematics.cosserat import CosseratRod, RodSegment

    out = {}
    rod = CosseratRod()
    d = np.array([[5.0, 0.0, 0.0], [3.0, 2.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 10.0], [2.0, 7.0, 0.0], [0.0, 1.0, 9.5]])
    out["no_load_vs_constant_curvature"] = float(np.abs(rod.forward(d) - ConstantCurvature().forward(d)).max() / L)
    seg = RodSegment(axial_stiffness=500.0)
    one = CosseratRod(segments=(seg,))
    tau = 4.0 / (L * (1 / 500.0 + 25.0 / seg.bending_stiffness))
    theta = tau * 5.0 / seg.bending_stiffness * L
    s = L * (1 - tau / 500.0)
    exact = [0.0, s / theta * (1 - math.cos(theta)), s / theta * math.sin(theta)]
    out["one_tendon_arc"] = float(np.abs(one.forward([4.0, 0.0, 0.0]) - exact).max() / L)
    stiff = RodSegment(shear_stiffness=1e12)
    cant = CosseratRod(segments=(stiff,), slack=5.0, tip_force=(1e-3, 0.0, 0.0))
    out["cantilever_tip_load"] = float(abs(cant.forward([0.0, 0.0, 0.0])[0] - 1e-3 * L**3 / (3 * stiff.bending_stiffness)) / L)
    heavy = CosseratRod(segments=(replace_weight(stiff, 1e-5),), slack=5.0, gravity=(0.0, -1.0, 0.0))
    out["uniform_load"] = float(abs(heavy.forward([0.0, 0.0, 0.0])[1] + 1e-5 * L**4 / (8 * stiff.bending_stiffness)) / L)
    return out


def replace_weight(seg, w):
    from dataclasses import replace

    return replace(seg, weight=w)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", type=int, default=12, help="random commands solved by the scipy reference (default 12)")
    ap.add_argument("--batch", type=int, default=4096, help="random commands in the batched throughput run (default 4096)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1; the machine is shared)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print the full result as JSON")
    args = ap.parse_args()

    import torch

    from tendonlab.kinematics.cosserat import CosseratRod, RodSegment
    from tendonlab.kinematics.cosserat_solve import linear_start

    torch.set_num_threads(args.threads)
    load = os.getloadavg()
    result = {"closed_form_error_over_length": closed_forms()}

    rod = CosseratRod(segments=(RodSegment(weight=9e-4),), gravity=(0.0, -1.0, 0.0), tip_force=(0.0, -0.02, 0.0))
    rng = np.random.default_rng(args.seed)
    d = rng.uniform(0.0, 10.0, (args.configs, 3))
    d[np.arange(args.configs), rng.integers(0, 3, args.configs)] = 0.0  # canonical: one cable at zero
    ref = Reference(rod)
    starts = linear_start(rod.tensors(), d)
    t0 = time.perf_counter()
    c0 = time.process_time()
    ref_tips = np.array([ref.solve(row, x0)[0] for row, x0 in zip(d, starts)])
    ref_wall, ref_cpu = time.perf_counter() - t0, time.process_time() - c0
    tips = rod.forward(d)
    result["scipy_reference"] = {
        "configs": args.configs,
        "max_tip_difference_mm": float(np.abs(tips - ref_tips).max()),
        "max_tip_difference_over_length": float(np.abs(tips - ref_tips).max() / L),
        "seconds_per_config_wall": ref_wall / args.configs,
        "seconds_per_config_cpu": ref_cpu / args.configs,
    }
    big = rng.uniform(0.0, 10.0, (args.batch, 3))
    big[np.arange(args.batch), rng.integers(0, 3, args.batch)] = 0.0
    fresh = CosseratRod(segments=rod.segments, gravity=rod.gravity, tip_force=rod.tip_force)
    t0 = time.perf_counter()
    c0 = time.process_time()
    fresh.forward(big)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    single = []
    for row in big[:5]:
        one = CosseratRod(segments=rod.segments, gravity=rod.gravity, tip_force=rod.tip_force)
        t1 = time.perf_counter()
        one.forward(row)
        single.append(time.perf_counter() - t1)
    result["batched"] = {
        "configs": args.batch,
        "seconds_per_config_wall": wall / args.batch,
        "seconds_per_config_cpu": cpu / args.batch,
        "single_config_seconds_median": float(np.median(single)),
        "speedup_over_reference_wall": (ref_wall / args.configs) / (wall / args.batch),
        "speedup_over_reference_cpu": (ref_cpu / args.configs) / (cpu / args.batch),
    }
    result["steps"] = rod.steps
    result["torch_threads"] = args.threads
    result["loadavg_before"] = [round(x, 2) for x in load]
    result["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        cf = result["closed_form_error_over_length"]
        print("closed forms (error / length): " + ", ".join(f"{k} {v:.1e}" for k, v in cf.items()))
        s = result["scipy_reference"]
        print(f"scipy reference: {s['configs']} configs, max tip difference {s['max_tip_difference_mm']:.2e} mm "
              f"({s['max_tip_difference_over_length']:.1e} of the length), {s['seconds_per_config_wall']:.3f} s per config")
        b = result["batched"]
        print(f"batched: {b['configs']} configs, {b['seconds_per_config_wall'] * 1e3:.3f} ms per config (wall), "
              f"{b['speedup_over_reference_wall']:.0f}x the reference (cpu: {b['speedup_over_reference_cpu']:.0f}x); "
              f"one config alone {b['single_config_seconds_median']:.3f} s")
        print(f"load average {result['loadavg_before']} -> {result['loadavg_after']}")


if __name__ == "__main__":
    main()
