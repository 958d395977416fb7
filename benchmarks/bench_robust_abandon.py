"""Exact early abandonment over scenarios on examples/robust.toml, and the batch layout.

python benchmarks/bench_robust_abandon.py abandon [--cycles 100] [--other-cycles 20]
    Robust tuning of examples/robust.toml (32 LHS scenarios, colony 50) with
    ``abandon=False`` and ``abandon=True`` in one process, for the file's aggregate (CVaR
    0.9) at --cycles cycles and for mean and worst at --other-cycles (the output says which
    budget each used). Per aggregate: wall and CPU times (all threads of the process; less
    sensitive to other load on the machine) and their ratios, closed-loop runs and
    simulated seconds with and without (and the fraction saved), the evaluations flagged as
    lower bounds, and whether the two ABC runs follow the same trajectory (bee_colony's
    abandonment contract: sources, their values, trial counters, best point and value, cycle
    and per-evaluation histories, scouts, nfev, every exact evaluation value; n_failed may
    be smaller with abandonment, a trial stopped before it would fail is a loss).
    --fresh-copies evaluates one candidate at a time on a fresh copy of the objective per
    half batch, as a process pool of 2 gets it, in this process (so the counters add up).
python benchmarks/bench_robust_abandon.py count [--problem FILE] [--cycles N]
    Where the runs go with abandonment on, for any robust problem file (default
    examples/robust.toml; --cycles overrides its budget): the candidates evaluated, those
    stopped at their cap and those that ran every scenario (the ones that win, and the
    initial sources and scouts), their share of the runs, and the wall time.
python benchmarks/bench_robust_abandon.py layout [--repeat 3]
    One compiled batch of candidates x scenarios against one batch of scenarios per
    candidate, for the full evaluation (``scenario_costs``) and for the bounded one, on 50
    candidates spread over the box and 50 near the optimum; prints the best of --repeat wall
    times of each and whether the values are identical.
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import time
from pathlib import Path

import numpy as np

from ehss.optimize import bee_colony
from ehss.tuning import RobustObjective, load_problem
from ehss.tuning.run import _abc_kwargs, _scenarios
from ehss.uncertainty.stats import Aggregate

ROBUST = Path(__file__).resolve().parents[1] / "examples" / "robust.toml"
SAME = ("population", "population_energies", "trials", "x", "history", "history_evals")


def same_run(a, b) -> bool:
    """bee_colony's abandonment contract between ``a`` (without) and ``b`` (with)."""
    low = b.history_is_lower_bound
    return (
        all(np.array_equal(a[k], b[k]) for k in SAME)
        and a.fun == b.fun
        and (a.nfev, a.nit, a.scouts) == (b.nfev, b.nit, b.scouts)
        and b.n_failed <= a.n_failed  # a trial abandoned before it would fail is a loss
        and np.array_equal(a.history_values[~low], b.history_values[~low])
        and bool(np.all(b.history_values[low] <= a.history_values[low]))
    )


class FreshCopies:
    """A map-like that evaluates each half of a batch on a fresh pickled copy of the
    objective, as a process pool of 2 gets it, in this process; sums the copies' counters
    into ``func``."""

    def __init__(self, func):
        self.func = func

    def __call__(self, safe, items):
        items = list(items)
        out, h = [], (len(items) + 1) // 2
        for part in (items[:h], items[h:]):
            copy = pickle.loads(pickle.dumps(safe))
            f = getattr(copy.func, "__self__", copy.func)  # bounded or the objective
            f.n_runs = f.n_abandoned_runs = 0
            f.simulated_time = 0.0
            out += [copy(x) for x in part]
            self.func.n_runs += f.n_runs
            self.func.n_abandoned_runs += f.n_abandoned_runs
            self.func.simulated_time += f.simulated_time
        return out


def tune(problem, plants, abandon: bool, chunk: int, copies: bool = False):
    """``ehss.tuning.solve``'s ABC run, with the objective kept for its counters."""
    func = RobustObjective(problem, plants, chunk=chunk)
    kw = _abc_kwargs(problem, 1, None, None, False, False, abandon=abandon)
    if copies:
        kw.update(workers=FreshCopies(func), vectorized=False)
    t0, c0 = time.perf_counter(), time.process_time()
    res = bee_colony(func, problem.bounds, **kw)
    func.cpu_time = time.process_time() - c0  # every thread of this process [s]
    return res, time.perf_counter() - t0, func


def abandon(cycles: int, other_cycles: int, kinds, chunk: int, copies: bool) -> None:
    base = load_problem(ROBUST)
    _, plants = _scenarios(base)
    tune(base.with_optimizer(colony=4, max_cycles=0), plants[:2], True, chunk)  # compile
    for kind in kinds:
        agg = base.aggregate if kind == "cvar" else Aggregate(kind)
        n_cyc = cycles if kind == "cvar" else other_cycles
        p = dataclasses.replace(base, uncertainty=dataclasses.replace(base.uncertainty,
                                                                      aggregate=agg))  # fmt: skip
        p = p.with_optimizer(max_cycles=n_cyc)
        (a, wa, fa), (b, wb, fb) = (tune(p, plants, ab, chunk, copies) for ab in (False, True))
        budget = "the file's budget" if n_cyc == base.optimizer.max_cycles else "reduced"
        where = "fresh copies per half batch" if copies else "vectorized, in process"
        print(f"{agg.label()}: {len(plants)} scenarios, colony {p.optimizer.colony}, {n_cyc} "
              f"cycles ({budget}), chunk {chunk}, {where}")  # fmt: skip
        print(f"  best {b.fun:.6g} at lam {b.x[0]:.6g}, gamma_a {b.x[1]:.6g}; {b.nfev} "
              f"evaluations ({b.n_cached} from the memo), {b.n_abandoned} flagged lower "
              f"bounds, failed {a.n_failed} -> {b.n_failed}; same trajectory: "
              f"{same_run(a, b)}")  # fmt: skip
        print(f"  wall {wa:.1f} s -> {wb:.1f} s ({wa / wb:.2f}x); CPU {fa.cpu_time:.1f} s -> "
              f"{fb.cpu_time:.1f} s ({fa.cpu_time / fb.cpu_time:.2f}x); runs {fa.n_runs} -> "
              f"{fb.n_runs} ({1 - fb.n_runs / fa.n_runs:.1%} saved; {fb.n_abandoned_runs} "
              f"stopped at a run cap); simulated {fa.simulated_time:.0f} s -> "
              f"{fb.simulated_time:.0f} s ({1 - fb.simulated_time / fa.simulated_time:.1%} "
              f"saved)")  # fmt: skip


def count(path: str, cycles: int | None) -> None:
    p = load_problem(Path(path))
    if cycles is not None:
        p = p.with_optimizer(max_cycles=cycles)
    _, plants = _scenarios(p)
    tune(p.with_optimizer(colony=4, max_cycles=0), plants[:2], True, 4)  # compile
    res, wall, f = tune(p, plants, True, 4)
    full = f.n_calls - f.n_abandoned  # candidates whose every scenario ran
    runs_full = full * len(plants)
    print(f"{path}: {len(plants)} scenarios, colony {p.optimizer.colony}, "
          f"{p.optimizer.max_cycles} cycles; best {res.fun:.6g} at {res.x.tolist()}")
    print(f"  {f.n_calls} candidates evaluated, {f.n_abandoned} stopped at their cap, {full} "
          f"ran every scenario; runs {f.n_runs} ({runs_full} of them, {runs_full / f.n_runs:.1%},"
          f" by the candidates that ran every scenario; {f.n_abandoned_runs} stopped at a run "
          f"cap); simulated {f.simulated_time:.0f} s = {f.simulated_time / p.objective.t_final:.0f}"
          f" full runs; wall {wall:.1f} s, CPU {f.cpu_time:.1f} s")  # fmt: skip


def best_of(repeat: int, fn):
    out, best = None, np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def layout(repeat: int) -> None:
    p = load_problem(ROBUST)
    _, plants = _scenarios(p)
    f = RobustObjective(p, plants)
    rng = np.random.default_rng(1)
    lo, hi = np.log10([1e-10, 1e-7])
    spread = np.column_stack([rng.uniform(9.0, 16.0, 50), 10 ** rng.uniform(lo, hi, 50)])
    near = np.column_stack([np.minimum(16.0, rng.normal(15.9, 0.1, 50)),
                            2.7e-10 * 10 ** rng.normal(0.0, 0.05, 50)])  # fmt: skip
    f(spread[:2])  # compile outside the timing
    for name, X in (("spread over the box", spread), ("near the optimum", near)):
        full = f(X)
        caps = np.roll(full, 1)  # another point's value as the cap, as in ABC
        cases = (
            ("full", lambda X=X: f.scenario_costs(X),
             lambda X=X: np.vstack([f.scenario_costs(x[None]) for x in X])),
            ("bounded", lambda X=X, c=caps: f.bounded(X, c),
             lambda X=X, c=caps: np.array([f.bounded(x, ci) for x, ci in zip(X, c, strict=True)])),
        )  # fmt: skip
        for what, one, per in cases:
            v1, t1 = best_of(repeat, one)
            v2, t2 = best_of(repeat, per)
            print(f"{name}, {what}: one batch of {len(X)} x {len(plants)} {t1:.2f} s, one "
                  f"batch per candidate {t2:.2f} s ({t2 / t1:.2f}x); identical: "
                  f"{np.array_equal(v1, v2)}")  # fmt: skip


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("abandon")
    a.add_argument("--cycles", type=int, default=100, help="cycles of the CVaR run")
    a.add_argument("--other-cycles", type=int, default=20, help="cycles of mean and worst")
    a.add_argument("--aggregates", nargs="+", default=["cvar", "mean", "worst"],
                   choices=["cvar", "mean", "worst", "mean+kstd"])  # fmt: skip
    a.add_argument("--chunk", type=int, default=4, help="scenarios per candidate per batch")
    a.add_argument("--fresh-copies", action="store_true",
                   help="evaluate as a process pool of 2 would (a fresh copy of the objective "
                        "per half batch), in this process")  # fmt: skip
    c = sub.add_parser("count")
    c.add_argument("--problem", default=str(ROBUST), help="a robust problem file")
    c.add_argument("--cycles", type=int, default=None, help="ABC cycles (default: the file's)")
    lay = sub.add_parser("layout")
    lay.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    if args.cmd == "abandon":
        abandon(args.cycles, args.other_cycles, args.aggregates, args.chunk, args.fresh_copies)
    elif args.cmd == "count":
        count(args.problem, args.cycles)
    else:
        layout(args.repeat)


if __name__ == "__main__":
    main()
