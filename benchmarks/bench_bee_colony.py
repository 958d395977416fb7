"""Benchmark of ehss.optimize.bee_colony: quality, optimizer overhead, Dask speed-up.

Usage::

    python benchmarks/bench_bee_colony.py            # full: 500 000 evaluations per run
    python benchmarks/bench_bee_colony.py --quick    # a smoke run in well under a minute

Prints
1. quality on 30-D Sphere, Rastrigin, Griewank, Rosenbrock (colony 50 = 25 sources,
   limit = SN x D, 500 000 evaluations) in canonical (immediate) and deferred modes;
2. optimizer overhead per evaluation (wall time minus time inside the objective, per
   evaluation) in both modes, against a plain-loop ABC measured in the same run;
3. the Dask speed-up (LocalCluster, 2 single-threaded workers) on ~20 ms evaluations.
"""

from __future__ import annotations

import argparse
import functools
import logging
import math
import platform
import statistics
import sys
import time

import numpy as np

from ehss.optimize import bee_colony


# --- test functions (Karaboga & Akay 2009 boxes) ------------------------------------------
def sphere(x):
    return float(np.dot(x, x))


def rastrigin(x):
    return float(10.0 * x.size + np.sum(x * x - 10.0 * np.cos(2.0 * np.pi * x)))


def griewank(x):
    i = np.arange(1, x.size + 1)
    return float(1.0 + np.dot(x, x) / 4000.0 - np.prod(np.cos(x / np.sqrt(i))))


def rosenbrock(x):
    return float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (x[:-1] - 1.0) ** 2))


PROBLEMS = {
    "Sphere": (sphere, 100.0),
    "Rastrigin": (rastrigin, 5.12),
    "Griewank": (griewank, 600.0),
    "Rosenbrock": (rosenbrock, 30.0),
}


def quality(evals: int, runs: int, dim: int = 30, sn: int = 25) -> None:
    print(f"\n## Quality: D={dim}, colony {2 * sn} (SN={sn}), limit=SN*D={sn * dim}, "
          f"{evals} evaluations, {runs} run(s), seeds 0..{runs - 1}")  # fmt: skip
    print(f"{'function':<11} {'mode':<10} {'mean':>11} {'median':>11} {'best':>11} "
          f"{'worst':>11} {'s/run':>6}")  # fmt: skip
    for name, (f, half) in PROBLEMS.items():
        for mode in ("immediate", "deferred"):
            vals, t0 = [], time.perf_counter()
            for seed in range(runs):
                r = bee_colony(f, [(-half, half)] * dim, n_sources=sn, max_cycles=None,
                               max_evals=evals, rng=seed, updating=mode)  # fmt: skip
                vals.append(r.fun)
            dt = (time.perf_counter() - t0) / runs
            print(f"{name:<11} {mode:<10} {statistics.fmean(vals):11.3e} "
                  f"{statistics.median(vals):11.3e} {min(vals):11.3e} {max(vals):11.3e} "
                  f"{dt:6.2f}")  # fmt: skip
            sys.stdout.flush()


# --- overhead ----------------------------------------------------------------------------------
def cheap(x):
    """A trivial pure-Python objective (one element read, one multiply)."""
    v = x[0]
    return v * v


def plain_loop_abc(f, lo, hi, sn, limit, evals, seed):
    """The shortest correct canonical ABC loop: the baseline for the overhead."""
    rng = np.random.default_rng(seed)
    D = len(lo)
    X = lo + (hi - lo) * rng.random((sn, D))
    rows = list(X)
    P = X.tolist()
    F = [float(f(r.copy())) for r in rows]
    T = [0] * sn
    lo_l, hi_l = lo.tolist(), hi.tolist()
    n = sn
    best = min(F)
    while n < evals:
        for phase in (0, 1):
            if phase == 0:
                tg = list(range(sn))
            else:
                fit = [1.0 / (1.0 + v) if v >= 0 else 1.0 + abs(v) for v in F]
                m = max(fit)
                p = [0.9 * q / m + 0.1 for q in fit]
                tg, i = [], 0
                while len(tg) < sn:
                    if rng.random() < p[i]:
                        tg.append(i)
                    i = (i + 1) % sn
            js = rng.integers(0, D, sn).tolist()
            ks = rng.integers(0, sn - 1, sn).tolist()
            ph = rng.uniform(-1.0, 1.0, sn).tolist()
            for i, j, k, phi in zip(tg, js, ks, ph, strict=True):
                if k >= i:
                    k += 1
                xi = P[i]
                vj = xi[j] + phi * (xi[j] - P[k][j])
                vj = min(max(vj, lo_l[j]), hi_l[j])
                v = rows[i].copy()
                v[j] = vj
                fv = float(f(v))
                n += 1
                if fv < F[i]:
                    F[i], T[i], xi[j] = fv, 0, vj
                    rows[i][j] = vj
                    best = min(best, fv)
                else:
                    T[i] += 1
        i = max(range(sn), key=T.__getitem__)
        if T[i] >= limit:
            u = lo + (hi - lo) * rng.random(D)
            P[i] = u.tolist()
            rows[i][:] = u
            F[i], T[i] = float(f(u.copy())), 0
            n += 1
    return best, n


def time_calls(f, dim: int, n: int) -> float:
    """Seconds per call of ``f`` on a fresh copy of a (dim,) array, copy excluded."""
    x = np.linspace(-1.0, 1.0, dim)
    xs = [x.copy() for _ in range(1000)]
    t0 = time.perf_counter()
    for _ in range(n // 1000):
        for y in xs:
            f(y)
    return (time.perf_counter() - t0) / (n // 1000 * 1000)


def _timed(repeats: int, fn) -> float:
    """Best wall seconds per evaluation over ``repeats`` runs of ``fn() -> nfev``."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        nfev = fn()
        best = min(best, (time.perf_counter() - t0) / nfev)
    return best


def _run_plain(lo, hi, sn: int, limit: int, evals: int) -> int:
    return plain_loop_abc(cheap, lo, hi, sn, limit, evals, 0)[1]


def _run_cheap(bounds, evals: int, mode: str, limit: int) -> int:
    res = bee_colony(
        cheap, bounds, max_cycles=None, max_evals=evals, rng=0, updating=mode, limit=limit
    )
    return res.nfev


def overhead(evals: int, repeats: int) -> None:
    print(f"\n## Optimizer overhead per evaluation ({evals} evaluations, best of {repeats}; "
          "objective = trivial pure-Python function, its own cost subtracted)")  # fmt: skip
    print(f"{'D':>3} {'variant':<28} {'wall us/eval':>12} {'overhead us':>11} {'ratio':>6}")
    for dim in (2, 30):
        lo, hi = np.full(dim, -5.0), np.full(dim, 5.0)
        t_call = min(time_calls(cheap, dim, 200_000) for _ in range(3))
        sn, limit = 25, 25 * dim
        bounds = list(zip(lo.tolist(), hi.tolist(), strict=True))
        rows = {
            "plain loop (baseline)": _timed(
                repeats, functools.partial(_run_plain, lo, hi, sn, limit, evals)
            )
        }
        for mode in ("immediate", "deferred"):
            rows[f"bee_colony {mode}"] = _timed(
                repeats, functools.partial(_run_cheap, bounds, evals, mode, limit)
            )
        base = rows["plain loop (baseline)"] - t_call
        for name, t in rows.items():
            oh = t - t_call
            print(f"{dim:>3} {name:<28} {t * 1e6:12.2f} {oh * 1e6:11.2f} {oh / base:6.2f}")
        print(f"{dim:>3} {'(objective call itself)':<28} {t_call * 1e6:12.2f}")
        sys.stdout.flush()


# --- Dask ---------------------------------------------------------------------------------------
def slow_sleep(x, seconds=0.02):
    time.sleep(seconds)
    return float(np.dot(x, x))


def slow_busy(x, seconds=0.02):
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end:
        pass
    return float(np.dot(x, x))


def dask_speedup(cycles: int) -> None:
    try:
        import distributed
    except ImportError:
        print("\n## Dask: skipped (install with pip install 'ehss[dask]')")
        return
    print(f"\n## Dask speed-up: LocalCluster(n_workers=2, threads_per_worker=1, processes=True), "
          f"SN=25 (batches of 25), {cycles} cycles, 20 ms per evaluation")  # fmt: skip
    kw = dict(n_sources=25, max_cycles=cycles, rng=0, updating="deferred", limit=10**6)
    box = [(-5.0, 5.0)] * 2
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as cluster,
        distributed.Client(cluster) as client,
    ):  # fmt: skip
        client.wait_for_workers(2)
        bee_colony(slow_sleep, box, workers=client, **{**kw, "max_cycles": 1})  # warm-up
        print(f"{'objective':<10} {'serial s':>9} {'dask s':>8} {'speed-up':>9} "
              f"{'efficiency':>10} {'2 procs s':>9} {'eff.':>5} {'same':>5}")  # fmt: skip
        for name, f in (("sleep", slow_sleep), ("busy-loop", slow_busy)):
            t0 = time.perf_counter()
            a = bee_colony(f, box, **kw)
            ts = time.perf_counter() - t0
            t0 = time.perf_counter()
            b = bee_colony(f, box, workers=client, **kw)
            td = time.perf_counter() - t0
            t0 = time.perf_counter()
            c = bee_colony(f, box, workers=2, **kw)
            tp = time.perf_counter() - t0
            same = bool(
                np.array_equal(a.history_evals, b.history_evals)
                and np.array_equal(a.population, b.population)
                and np.array_equal(a.population, c.population)
            )
            print(f"{name:<10} {ts:9.2f} {td:8.2f} {ts / td:9.2f} {ts / td / 2:10.2f} "
                  f"{tp:9.2f} {ts / tp / 2:5.2f} {same!s:>5}")  # fmt: skip
            sys.stdout.flush()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small budgets (smoke run)")
    parser.add_argument("--runs", type=int, default=None, help="quality runs per cell")
    parser.add_argument("--part", choices=["all", "quality", "overhead", "dask"], default="all")
    ns = parser.parse_args(argv)
    evals = 50_000 if ns.quick else 500_000
    runs = ns.runs or (1 if ns.quick else 5)
    print(f"# bench_bee_colony  python {platform.python_version()}  numpy {np.__version__}  "
          f"{platform.machine()}  quick={ns.quick}")  # fmt: skip
    if ns.part in ("all", "quality"):
        quality(evals, runs)
    if ns.part in ("all", "overhead"):
        overhead(20_000 if ns.quick else 200_000, 2 if ns.quick else 5)
    if ns.part in ("all", "dask"):
        dask_speedup(1 if ns.quick else 4)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
