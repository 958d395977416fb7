"""Table 2 at the paper's budget, tuning integrators side by side.
(The compiled right-hand side is the same code in every configuration: its own speed-up is
measured by ``bench_seam.py`` between two trees.)
Run: python benchmarks/bench_table2.py [--runs N] [--variants ...] [--configs ...]

Runs Table 2's ABC tuning (the registry's spec: colony 50, 100 cycles, the seeds of
``ehss reproduce``, vectorized deferred ABC with exact abandonment) once per configuration
and run, alternating the order of the configurations from run to run, and prints per run the
wall time, the best Obj and lambda, and the failed evaluations; then, per configuration, the
total wall time, its ratio to the first configuration (measured in this same run of the
script) and the largest relative difference of a run's best Obj from the first's.

Configurations (``--configs``):

- ``before``: SDIRK from t = 0 with the 20 000-step budget, ``h_max`` 0.05 s and no
  step-rate check;
- ``sdirk``: ``before`` with the chattering recogniser (``tuning_max_step_rate``);
- ``prev``: ``auto``, i.e. SDIRK after its 10 ms BDF start-up (``Integrator.bdf_startup``)
  for the paper variant and BDF (box-constrained Newton) for the certainty-equivalence
  reading, with the recogniser and ``h_max`` 0.2 s;
- ``now``: the registry's ``spec.integrator()``: ``prev`` with ``h_max`` 1 s
  (``tuning_h_max``), a 0.2 s BDF start-up (``tuning_bdf_startup``) and the pressure's
  absolute tolerance at rtol x 1e7 Pa (``tuning_atol_scale``);
- ``bdf``: BDF for both variants (docs/numerics.md says why not for the paper variant);
- ``now-nomemo``: ``now`` with the optimizer's memo of repeated points off
  (``bee_colony(memoize=False)``; every other configuration runs with it, the default).

Each run is the registry's ABC call (``ehss.experiments.kinds.table2.problem`` through
``ehss.tuning.solve`` uses the same ``bee_colony`` arguments), here with the integrator
swapped and the memo switchable.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from ehss.controllers import AdaptiveBackstepping
from ehss.experiments.common import make_plant
from ehss.experiments.registry import resolve
from ehss.objective import Objective
from ehss.optimize import bee_colony
from ehss.references import parse_reference
from ehss.tuning import ClosedLoopObjective


def integrators(spec):
    now = spec.integrator()
    prev = dataclasses.replace(now, h_max=0.2, bdf_startup=0.01)
    sdirk = dataclasses.replace(now, method="sdirk", bdf_startup=0.0, h_max=0.05)
    return {
        "before": dataclasses.replace(sdirk, max_step_rate=math.inf),
        "sdirk": sdirk,
        "prev": prev,
        "now": now,
        "bdf": dataclasses.replace(now, method="bdf"),
        "now-nomemo": now,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=None, help="runs per variant (default: spec)")
    ap.add_argument("--variants", nargs="+", default=None)
    ap.add_argument("--configs", nargs="+", default=["before", "now"],
                    choices=["before", "sdirk", "prev", "now", "bdf", "now-nomemo"])  # fmt: skip
    args = ap.parse_args(argv)
    spec = resolve("table2")
    n_runs = spec.n_runs if args.runs is None else args.runs
    variants = spec.variants if args.variants is None else tuple(args.variants)
    integ = integrators(spec)
    print(
        f"Table 2: {n_runs} of {spec.n_runs} runs x colony {spec.colony_size} x "
        f"{spec.max_cycles} cycles, variants {variants}; configurations {args.configs}"
    )
    seeds = np.random.SeedSequence(spec.seed).spawn(spec.n_runs)[:n_runs]
    plant, ref = make_plant(spec), parse_reference(spec.reference)
    # compile every kernel first (cached on disk; not part of any timing)
    for c in args.configs:
        ClosedLoopObjective(plant, AdaptiveBackstepping(), ref, integrator=integ[c])(
            np.array([13.0, 1e-9])
        )
    wall = {c: 0.0 for c in args.configs}
    worst = {c: 0.0 for c in args.configs}
    for variant in variants:
        ctrl = AdaptiveBackstepping(variant=variant)
        for k, seed in enumerate(seeds, start=1):
            order = args.configs if k % 2 else args.configs[::-1]
            out = {}
            for c in order:
                func = ClosedLoopObjective(plant, ctrl, ref, objective=Objective(
                    t_final=spec.t_final), integrator=integ[c])  # fmt: skip
                t0 = time.perf_counter()
                res = bee_colony(
                    func, [spec.lam_bounds, spec.gamma_bounds], colony_size=spec.colony_size,
                    max_cycles=spec.max_cycles, rng=np.random.default_rng(seed),
                    updating=spec.updating, scale=("linear", "log"), vectorized=True,
                    memoize=c != "now-nomemo",
                )  # fmt: skip
                out[c] = (res, time.perf_counter() - t0)
                wall[c] += out[c][1]
            first = out[args.configs[0]][0].fun
            row = f"{variant[:5]} run {k}:"
            for c in args.configs:
                r, w = out[c]
                d = abs(r.fun - first) / first
                worst[c] = max(worst[c], d)
                row += (
                    f" | {c} {w:6.1f} s Obj {r.fun:.10f} lambda {r.x[0]:.4f} "
                    f"failed {r.n_failed:3d} from memo {r.n_cached:4d} (rel. diff {d:.1e})"
                )
            print(row, flush=True)
    base = wall[args.configs[0]]
    for c in args.configs:
        print(
            f"{c:>6}: {wall[c]:7.1f} s in all, ratio to {args.configs[0]} {wall[c] / base:.3f}; "
            f"largest relative difference of a run's best Obj {worst[c]:.1e}"
        )


if __name__ == "__main__":
    main()
