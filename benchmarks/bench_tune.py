"""Robust tuning cost and ABC vs differential evolution on examples/robust.toml.

python benchmarks/bench_tune.py walltime [--cycles 1]
    Robust tuning (32 scenarios, colony 50) for --cycles cycles; prints the wall time,
    the time per closed-loop run and the extrapolation to the paper's 100 cycles.
python benchmarks/bench_tune.py compare [--seeds 8 --n 8 --colony 10 --cycles 6]
    ABC and differential_evolution at equal evaluation budget (DE gets the ABC's nfev)
    on the robust problem with --n scenarios; prints the best value of each seed.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from ehss.tuning import load_problem, solve
from ehss.tuning.run import _scenarios

ROBUST = Path(__file__).resolve().parents[1] / "examples" / "robust.toml"


def walltime(cycles: int) -> None:
    p = load_problem(ROBUST).with_optimizer(max_cycles=cycles)
    _, plants = _scenarios(p)
    solve(p.with_optimizer(colony=4, max_cycles=0), plants[:1])  # compile outside the timing
    t0 = time.perf_counter()
    res = solve(p, plants)
    wall = time.perf_counter() - t0
    runs = res.nfev * len(plants)
    full = p.optimizer.n_sources * (1 + 2 * 100)  # evaluations at 100 cycles, no scouts
    print(
        f"robust tuning, {len(plants)} scenarios, colony {p.optimizer.colony}, {cycles} "
        f"cycle(s): {res.nfev} evaluations = {runs} closed-loop runs in {wall:.1f} s "
        f"({1e3 * wall / runs:.1f} ms per run); best {res.fun:.6g}"
    )
    print(
        f"extrapolated to 100 cycles ({full} evaluations, {full * len(plants)} runs): "
        f"{wall / res.nfev * full / 60:.1f} min"
    )


def compare(seeds: int, n: int, colony: int, cycles: int) -> None:
    base = load_problem(ROBUST)
    base = dataclasses.replace(base, uncertainty=dataclasses.replace(base.uncertainty, n=n))
    base = base.with_optimizer(colony=colony, max_cycles=cycles)
    _, plants = _scenarios(base)
    rows = []
    for s in range(1, seeds + 1):
        t0 = time.perf_counter()
        abc = solve(base.with_optimizer(seed=s), plants)
        t1 = time.perf_counter()
        de = solve(base.with_optimizer(seed=s, method="differential_evolution"), plants,
                   budget=abc.nfev)  # fmt: skip
        t2 = time.perf_counter()
        rows.append((abc.fun, de.fun))
        print(
            f"seed {s}: ABC {abc.fun:.6g} ({abc.nfev} evals, {t1 - t0:.0f} s)  "
            f"DE {de.fun:.6g} ({de.nfev} evals, {t2 - t1:.0f} s)",
            flush=True,
        )
    a, d = np.array(rows).T
    print(
        f"{base.aggregate.label()} over {n} scenarios, colony {colony}, {cycles} cycles, "
        f"{seeds} seeds: ABC best {a.min():.6g} median {np.median(a):.6g} worst {a.max():.6g}; "
        f"DE best {d.min():.6g} median {np.median(d):.6g} worst {d.max():.6g}; "
        f"ABC < DE on {(a < d).sum()}/{seeds} seeds"
    )


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["walltime", "compare"])
    ap.add_argument("--cycles", type=int, default=None)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--n", type=int, default=8)
    ap.add_argument("--colony", type=int, default=10)
    a = ap.parse_args()
    from ehss._warnings import install

    install()  # a failed evaluation's warning as one line, as on the command line
    if a.what == "walltime":
        walltime(a.cycles or 1)
    else:
        compare(a.seeds, a.n, a.colony, a.cycles or 6)
