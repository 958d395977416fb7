"""BDF against SDIRK over random points of the Table 2 box.
Run: python benchmarks/bench_bdf_accuracy.py [--n 200] [--variant certainty-equivalence]

Why: ``Integrator(method="auto")`` runs BDF for the certainty-equivalence reading of the
adaptive backstepping law (``AdaptiveBackstepping.auto_method``) and SDIRK elsewhere. ABC
is adversarial: a tuning run finds the points where an integrator's error estimate fails,
so the accuracy of the method has to hold over the whole box, not at a few points. This
prints, for ``--n`` random (lambda, gamma_a) points (lambda uniform, gamma_a log-uniform
over the Table 2 box, seeded) plus the three former BDF outliers, the relative Obj error of
BDF and SDIRK at the tuning tolerance (rtol 1e-7, with the tuning step budget and
chattering recogniser) against SDIRK at rtol 1e-9 (which agrees with scipy Radau to about
1e-8: tests/test_simulate.py), their RHS evaluations and wall time per run (one core,
compilation excluded), and the points where a method failed.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ehss.controllers import AdaptiveBackstepping
from ehss.plant import plant_from_name
from ehss.references import step
from ehss.simulate import Integrator, simulate

# the points where BDF's Obj was off by 5.6e-6, 2.5e-4 (a nearby point) and 2e-3 (with a
# Newton shortcut since removed) before its box-constrained Newton
OUTLIERS = [(13.7830083420228, 5.896609960071147e-10), (10.963, 2.92e-9), (16.0, 1.8857e-08)]
TUNING = dict(rtol=1e-7, max_steps=20_000, max_step_rate=20_000.0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=200, help="random points (default 200)")
    ap.add_argument("--variant", default="certainty-equivalence",
                    choices=["paper", "certainty-equivalence"])  # fmt: skip
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args(argv)
    plant, ref = plant_from_name("vibrator-ground"), step(0.2)
    ctrl = AdaptiveBackstepping(variant=args.variant)
    (l0, l1), (g0, g1) = ctrl.gains_type.BOUNDS
    rng = np.random.default_rng(args.seed)
    pts = OUTLIERS + [
        (rng.uniform(l0, l1), 10 ** rng.uniform(np.log10(g0), np.log10(g1))) for _ in range(args.n)
    ]
    methods = {m: Integrator(method=m, **TUNING) for m in ("bdf", "sdirk")}
    reference = Integrator(method="sdirk", rtol=1e-9, max_steps=300_000)
    for integ in methods.values():  # compile (cached on disk), not timed
        simulate(plant, ctrl, ref, integrator=integ)
    err = {m: {} for m in methods}  # point index -> value, for the runs that finished
    rhs = {m: {} for m in methods}
    wall = {m: {} for m in methods}
    failed = {m: [] for m in methods}
    n_ref_failed = 0
    print(f"{args.variant}: {len(pts)} points (3 former outliers + {args.n} random, seed "
          f"{args.seed}); reference SDIRK rtol 1e-9")  # fmt: skip
    for k, (lam, gam) in enumerate(pts):
        c = ctrl.with_gains([lam, gam])
        r = simulate(plant, c, ref, integrator=reference)
        if not r.success:  # chattering or budget: no reference here
            n_ref_failed += 1
            continue
        for m, integ in methods.items():
            t0 = time.perf_counter()
            a = simulate(plant, c, ref, integrator=integ)
            w = time.perf_counter() - t0
            if not a.success:
                failed[m].append((lam, gam, a.status))
                continue
            err[m][k] = abs(a.objective - r.objective) / r.objective
            rhs[m][k] = a.stats["rhs_evaluations"]
            wall[m][k] = w
    print(f"points without a reference (it failed): {n_ref_failed}")
    for m in methods:
        e, n = np.array(list(err[m].values())), np.array(list(rhs[m].values()))
        w = np.array(list(wall[m].values())) * 1e3
        print(
            f"{m:>5}: {len(e)} runs; Obj error median {np.median(e):.1e}, max {e.max():.1e}, "
            f"above 1e-6: {(e > 1e-6).sum()}; RHS median {np.median(n):.0f}, mean "
            f"{n.mean():.0f}; ms per run median {np.median(w):.2f}, mean {w.mean():.2f}, max "
            f"{w.max():.1f}; failed {len(failed[m])} {failed[m][:5]}"
        )
    for k, (lam, gam) in enumerate(OUTLIERS):
        print(f"former outlier ({lam:.4f}, {gam:.3e}): " + ", ".join(
            f"{m} " + (f"{err[m][k]:.1e}" if k in err[m] else "failed or no reference")
            for m in methods))  # fmt: skip
    both = sorted(set(wall["bdf"]) & set(wall["sdirk"]))
    if both:
        ratio = np.array([wall["bdf"][k] / wall["sdirk"][k] for k in both])
        print(f"wall ratio bdf / sdirk at the {len(both)} points both finish: median "
              f"{np.median(ratio):.3f}, range {ratio.min():.3f}-{ratio.max():.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
