"""Exact early abandonment on Table 2. Run: python benchmarks/bench_abandon.py [--runs N]

Runs Table 2's ABC tuning (the registry's spec: colony 50, 100 cycles, both variants, the
same seeds as ``ehss reproduce``) twice per run, with ``abandon=False`` and ``abandon=True``,
in alternating order, on the same objective settings, and prints per run: the wall times,
the simulated time (seconds of closed loop integrated, summed over every evaluation) with
and without, the number of abandoned evaluations, and whether the two ABC trajectories are
identical (sources, their Obj, trial counters, best point and value, cycle and per-evaluation
best-so-far histories, scouts, number of evaluations). ``--runs`` and ``--cycles`` reduce the
budget (the output says which was used).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ehss.controllers import AdaptiveBackstepping
from ehss.experiments.registry import resolve
from ehss.experiments.runner import make_plant, parse_reference
from ehss.objective import Objective
from ehss.optimize import bee_colony
from ehss.tuning import ClosedLoopObjective

SAME = ("population", "population_energies", "trials", "x", "history", "history_evals")


def identical(a, b) -> bool:
    """The two ABC runs took the same trajectory, bit for bit."""
    return (
        all(np.array_equal(a[k], b[k]) for k in SAME)
        and a.fun == b.fun
        and (a.nfev, a.nit, a.scouts) == (b.nfev, b.nit, b.scouts)
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=None, help="runs per variant (default: spec)")
    ap.add_argument("--cycles", type=int, default=None, help="cycles (default: spec)")
    ap.add_argument("--variants", nargs="+", default=None)
    args = ap.parse_args(argv)
    spec = resolve("table2")
    n_runs = spec.n_runs if args.runs is None else args.runs
    cycles = spec.max_cycles if args.cycles is None else args.cycles
    variants = spec.variants if args.variants is None else tuple(args.variants)
    full = (n_runs, cycles) == (spec.n_runs, spec.max_cycles)
    print(f"Table 2: {n_runs} of {spec.n_runs} runs x colony {spec.colony_size} x {cycles} of "
          f"{spec.max_cycles} cycles, variants {variants} ({'paper budget' if full else 'reduced'}"
          f"); rtol {spec.tuning_rtol:g}, step budget {spec.tuning_max_steps}")  # fmt: skip
    seeds = np.random.SeedSequence(spec.seed).spawn(spec.n_runs)[:n_runs]
    totals = {False: [0.0, 0.0], True: [0.0, 0.0]}  # wall s, simulated s
    all_same = True
    for variant in variants:
        func_kw = dict(
            objective=Objective(t_final=spec.t_final),
            integrator=spec.integrator(),
        )
        plant, ref = make_plant(spec), parse_reference(spec.reference)
        ctrl = AdaptiveBackstepping(variant=variant)
        for k, seed in enumerate(seeds, start=1):
            out = {}
            for abandon in (False, True) if k % 2 else (True, False):
                func = ClosedLoopObjective(plant, ctrl, ref, **func_kw)
                t0 = time.perf_counter()
                res = bee_colony(
                    func, [spec.lam_bounds, spec.gamma_bounds], colony_size=spec.colony_size,
                    max_cycles=cycles, rng=np.random.default_rng(seed), updating=spec.updating,
                    scale=("linear", "log"), vectorized=True, abandon=abandon,
                )  # fmt: skip
                out[abandon] = (res, time.perf_counter() - t0, func.simulated_time)
            (a, wa, sa), (b, wb, sb) = out[False], out[True]
            same = identical(a, b)
            all_same &= same
            for ab, w, s in ((False, wa, sa), (True, wb, sb)):
                totals[ab][0] += w
                totals[ab][1] += s
            print(f"{variant} run {k}: Obj {b.fun:.6f} at lambda {b.x[0]:.4f}; identical "
                  f"trajectory: {same}; {b.n_abandoned} of {b.nfev} evaluations abandoned; "
                  f"simulated {sa:.0f} s -> {sb:.0f} s ({1 - sb / sa:.1%} saved); wall "
                  f"{wa:.1f} s -> {wb:.1f} s ({wa / wb:.2f}x)")  # fmt: skip
    (wa, sa), (wb, sb) = totals[False], totals[True]
    print(f"\ntotal: simulated {sa:.0f} s -> {sb:.0f} s ({1 - sb / sa:.1%} saved); wall "
          f"{wa:.1f} s -> {wb:.1f} s ({wa / wb:.2f}x); every trajectory identical: "
          f"{all_same}")  # fmt: skip


if __name__ == "__main__":
    main()
