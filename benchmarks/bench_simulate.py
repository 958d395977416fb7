"""Benchmark the closed-loop simulator (issue 2). Run: python benchmarks/bench_simulate.py

Prints, from one run on this machine: wall time of one 20 s run by scipy Radau (rtol 1e-8,
the reference), by the compiled single-run path, and per candidate by the batch path
(50 candidates over the Table 2 box, step 0.2 m), with steps, RHS evaluations and the
objective error against the reference; then a chattering candidate (lambda = 12).
Compile time is excluded (one warm-up call first; the kernels are cached on disk).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ehss.controllers import AdaptiveBackstepping
from ehss.plant import plant_from_name
from ehss.references import step
from ehss.simulate import Integrator, simulate, simulate_batch


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--variant", default="paper", choices=["paper", "certainty-equivalence"])
    ap.add_argument("--candidates", type=int, default=50)
    ap.add_argument("--radau-points", type=int, default=3)
    ap.add_argument("--skip-chatter", action="store_true")
    args = ap.parse_args(argv)
    plant = plant_from_name("vibrator-ground")
    ref = step(0.2)
    ctrl = AdaptiveBackstepping(variant=args.variant)
    simulate(plant, ctrl, ref, integrator=Integrator(rtol=1e-5))  # warm-up / compile
    simulate_batch(plant, ctrl, ref, [[13.0, 1e-9], [14.0, 1e-8]])

    rng = np.random.default_rng(0)
    G = np.column_stack([rng.uniform(9, 16, args.candidates),
                         10 ** rng.uniform(-10, -7, args.candidates)])  # fmt: skip
    # Radau references at fixed points (both corners, the paper's optimum): at some random
    # points (e.g. lambda 9.29, gamma_a 4.3e-8) Radau takes minutes on the start-up.
    G[0], G[1], G[2] = (9.0, 1e-10), (16.0, 1e-7), (13.5585, 1e-10)
    print(f"variant={args.variant}, step 0.2 m, vibrator-ground, 20 s")
    print(f"{'point':>22} {'radau s':>8} {'single ms':>9} {'ratio':>7} {'steps':>6} "
          f"{'rhs':>7} {'rel. err':>9}")  # fmt: skip
    ratios = []
    for lam, gam in G[: args.radau_points]:
        c = ctrl.with_gains([lam, gam])
        t0 = time.perf_counter()
        ref_res = simulate(plant, c, ref, integrator=Integrator(method="radau", rtol=1e-8))
        t_radau = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = simulate(plant, c, ref)
        t_single = time.perf_counter() - t0
        err = abs(res.objective - ref_res.objective) / ref_res.objective
        ratios.append(t_radau / t_single)
        print(f"({lam:6.3f}, {gam:8.2e}) {t_radau:8.3f} {t_single * 1e3:9.2f} "
              f"{t_radau / t_single:7.0f} {res.stats['steps']:6d} "
              f"{res.stats['rhs_evaluations']:7d} {err:9.1e}")  # fmt: skip
    for title, c, integ in (
        ("default settings", ctrl, Integrator()),
        ("tuning step budget 20 000", ctrl, Integrator(max_steps=20_000)),
        ("g_bound='smooth' (chattering fix)", ctrl.replace(g_bound="smooth"), Integrator()),
    ):
        b = simulate_batch(plant, c, ref, G, integrator=integ)
        per = b.wall_time / len(G)
        steps = b.metrics[:, 10]
        smooth = b.success & (b.metrics[:, 8] < 1.0e3)
        print(
            f"\nbatch, {title}: {len(G)} candidates in {b.wall_time:.3f} s on all cores = "
            f"{per * 1e3:.2f} ms per candidate; {int(b.success.sum())} succeeded; steps median "
            f"{np.median(steps):.0f}, max {steps.max():.0f}"
        )
        slow = np.argsort(b.metrics[:, 12])[-3:]
        for i in slow:
            print(
                f"  costliest: lambda {G[i, 0]:.3f}, gamma_a {G[i, 1]:.2e}: "
                f"{b.metrics[i, 10]:.0f} steps, {b.metrics[i, 12]:.0f} rhs, "
                f"TV(u) {b.metrics[i, 8]:.2f}, status {b.status[i]}"
            )
        del smooth
    if not args.skip_chatter:
        c = ctrl.with_gains([12.0, 1e-10])
        for rtol in (1e-6, 1e-7):
            t0 = time.perf_counter()
            res = simulate(plant, c, ref, integrator=Integrator(rtol=rtol))
            print(
                f"\nchattering candidate lambda = 12, rtol {rtol:g}: Obj {res.objective:.6f} "
                f"(spec RK4 reference 0.25154), TV(u) {res.metrics['total_variation_u']:.1f}, "
                f"{res.stats['steps']} steps, {time.perf_counter() - t0:.2f} s"
            )
    if ratios:
        print(
            f"\nspeed-up of the single-run path over scipy Radau: "
            f"{min(ratios):.0f}x to {max(ratios):.0f}x"
        )


if __name__ == "__main__":
    main()
