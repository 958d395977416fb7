"""Benchmark of the multi-objective ABC (ehss.optimize.mo_bee_colony) against pymoo's NSGA-II.

Usage::

    python benchmarks/bench_pareto.py                 # ZDT1/ZDT2 at 25 000 evaluations and
                                                      # the servo problem, 5 seeds each
    python benchmarks/bench_pareto.py --quick         # a smoke run in well under a minute
    python benchmarks/bench_pareto.py --json out.json # the numbers as strict JSON too

Prints
1. ZDT1 and ZDT2 with 30 variables: the hypervolume (reference point (1.1, 1.1)) of the
   MOABC's archive (colony 100 = 50 sources, archive 100) and of NSGA-II's final front
   (population 100, pymoo's defaults: SBX, polynomial mutation), both at 25 000
   evaluations, over seeds 0..4: mean, standard deviation, min, max, and the ratio of the
   means;
2. the servo problem (the Table 2 plant, reference and integrator, the adaptive backstepping
   law, lambda and gamma_a tuned; objectives Obj's tracking term and an effort term), both
   optimizers through :func:`ehss.tuning.pareto.solve_pareto` at the same budget, over
   streams 0..4 of the registry's seed: the hypervolume against one reference point, the
   nadir of every front of the comparison plus 10 % of its range.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from ehss.io import dumps_strict
from ehss.optimize.mo_bee_colony import mo_bee_colony
from ehss.optimize.pareto import hypervolume

ZDT_REF = (1.1, 1.1)


def zdt1(X):
    f1 = X[:, 0]
    g = 1.0 + 9.0 * X[:, 1:].mean(axis=1)
    return np.column_stack([f1, g * (1.0 - np.sqrt(f1 / g))])


def zdt2(X):
    f1 = X[:, 0]
    g = 1.0 + 9.0 * X[:, 1:].mean(axis=1)
    return np.column_stack([f1, g * (1.0 - (f1 / g) ** 2)])


def nsga2_front(f, n_var: int, evals: int, seed: int) -> np.ndarray:
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    class P(Problem):
        def __init__(self):
            super().__init__(n_var=n_var, n_obj=2, xl=0.0, xu=1.0)

        def _evaluate(self, x, out, *args, **kwargs):
            out["F"] = f(x)

    res = minimize(P(), NSGA2(pop_size=100), ("n_eval", evals), seed=seed, verbose=False)
    return np.atleast_2d(res.F)


def _stats(values) -> dict:
    v = [float(x) for x in values]
    return {"mean": statistics.fmean(v), "std": statistics.stdev(v) if len(v) > 1 else 0.0,
            "min": min(v), "max": max(v), "values": v}  # fmt: skip


def zdt(evals: int, seeds: int, dim: int = 30) -> dict:
    print(f"\n## ZDT, {dim} variables, {evals} evaluations, seeds 0..{seeds - 1}, "
          f"hypervolume with reference point {ZDT_REF}")  # fmt: skip
    print(
        "| problem | MOABC mean | std | min | max | NSGA-II mean | std | min | max | "
        "ratio of means | MOABC s/run | NSGA-II s/run |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    out = {}
    for name, f in (("ZDT1", zdt1), ("ZDT2", zdt2)):
        t0 = time.perf_counter()
        ours = [hypervolume(mo_bee_colony(f, [(0.0, 1.0)] * dim, 2, max_evals=evals, rng=s,
                                          vectorized=True).fun, ZDT_REF, require_dominated=False)
                for s in range(seeds)]  # fmt: skip
        t1 = time.perf_counter()
        theirs = [hypervolume(nsga2_front(f, dim, evals, s), ZDT_REF, require_dominated=False)
                  for s in range(seeds)]  # fmt: skip
        t2 = time.perf_counter()
        a, b = _stats(ours), _stats(theirs)
        ratio = a["mean"] / b["mean"] if b["mean"] > 0 else float("inf")
        out[name] = {
            "moabc": a,
            "nsga2": b,
            "ratio": ratio,
            "moabc_s_per_run": (t1 - t0) / seeds,
            "nsga2_s_per_run": (t2 - t1) / seeds,
        }
        print(
            f"| {name} | {a['mean']:.6f} | {a['std']:.2e} | {a['min']:.6f} | {a['max']:.6f} "
            f"| {b['mean']:.6f} | {b['std']:.2e} | {b['min']:.6f} | {b['max']:.6f} | "
            f"{ratio:.5f} | {(t1 - t0) / seeds:.2f} | {(t2 - t1) / seeds:.2f} |"
        )
    return out


def servo_problem(effort: str, colony: int, cycles: int, stream: int):
    from ehss.tuning.pareto import pareto_problem_from_dict

    d = {
        "plant": {"load": "vibrator-ground"},
        "disturbance": {"offset": 0.1},
        "references": [{"r": "step:0.2", "weight": 1.0}],
        "controller": {"name": "adaptive-backstepping", "settings": {"variant": "paper"},
                       "tune": {"lam": {}, "gamma_a": {}}},
        "objective": {"kind": "pareto", "t_final": 20.0,
                      "objectives": [{"metric": "obj_tracking"}, {"metric": effort}],
                      "integrator": {"rtol": 1e-7, "max_steps": 20000, "max_step_rate": 20000.0,
                                     "h_max": 1.0, "bdf_startup": 0.2,
                                     "atol_scale": [0.01, 0.1, 1e7]}},
        "optimizer": {"colony": colony, "max_cycles": cycles, "seed": 20160524,
                      "stream": stream},
    }  # fmt: skip
    return pareto_problem_from_dict(d, source=f"bench_pareto servo ({effort})")


def servo(effort: str, colony: int, cycles: int, seeds: int) -> dict:
    from ehss.tuning.pareto import default_reference_point, solve_pareto

    fronts = {"moabc": [], "nsga2": []}
    times = {"moabc": [], "nsga2": []}
    budget = None
    for s in range(seeds):
        problem = servo_problem(effort, colony, cycles, s)
        budget = problem.budget()
        for method in fronts:
            res = solve_pareto(problem, method=method)
            assert res.nfev == budget, (method, res.nfev, budget)
            fronts[method].append(res.fun)
            times[method].append(res.wall_time)
    ref = default_reference_point(np.vstack([F for v in fronts.values() for F in v]))
    hv = {m: _stats([hypervolume(F, ref) for F in v]) for m, v in fronts.items()}
    print(
        f"\n## Servo problem (Table 2, paper variant): obj_tracking vs {effort}, colony "
        f"{colony}, {budget} evaluations per run, streams 0..{seeds - 1}; reference point "
        f"{[float(f'{v:.6g}') for v in ref]} (the union's nadir + 10 % of its range)"
    )
    print("| optimizer | hypervolume mean | std | min | max | points (mean) | s/run |")
    print("|---|---|---|---|---|---|---|")
    for m in fronts:
        h = hv[m]
        npts = statistics.fmean(len(F) for F in fronts[m])
        print(
            f"| {m} | {h['mean']:.6g} | {h['std']:.2g} | {h['min']:.6g} | {h['max']:.6g} | "
            f"{npts:.1f} | {statistics.fmean(times[m]):.1f} |"
        )
    return {"effort": effort, "budget": budget, "reference_point": ref.tolist(),
            "hypervolume": hv, "s_per_run": {m: statistics.fmean(t) for m, t in times.items()},
            "ratio": hv["moabc"]["mean"] / hv["nsga2"]["mean"]}  # fmt: skip


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small budgets (a smoke run)")
    parser.add_argument("--json", type=Path, help="also write the numbers as strict JSON")
    parser.add_argument("--skip-servo", action="store_true", help="ZDT only")
    parser.add_argument("--skip-zdt", action="store_true", help="the servo problem only")
    args = parser.parse_args(argv)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    seeds = 2 if args.quick else 5
    result = {}
    if not args.skip_zdt:
        result["zdt"] = zdt(5000 if args.quick else 25000, seeds)
    if not args.skip_servo:
        colony, cycles = (8, 2) if args.quick else (50, 40)
        result["servo"] = [servo(e, colony, cycles, seeds)
                           for e in ("obj_effort", "total_variation_u")]  # fmt: skip
    if args.json:
        args.json.write_text(dumps_strict(result) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
