"""Robust tuning through Dask distributed: the scaling curve, the overhead and a projection.

Usage::

    python benchmarks/bench_dask.py                  # examples/robust.toml, 3 cycles
    python benchmarks/bench_dask.py --cycles 10      # another reduced budget
    python benchmarks/bench_dask.py --full           # the file's budget (100 cycles)
    python benchmarks/bench_dask.py --workers 1 2 4  # other cluster sizes
    python benchmarks/bench_dask.py --json out.json  # the numbers as strict JSON too

Runs the robust tuning of ``examples/robust.toml`` (CVaR_0.9 over 32 scenarios, colony 50 =
25 sources, so 25 candidates per ABC phase) with per-candidate evaluation:

1. serial, in this process (``SerialMap``, one numba thread): the baseline;
2. a ``distributed.LocalCluster`` of each ``--workers`` size (processes, one thread each,
   ``NUMBA_NUM_THREADS=1`` in every worker), given to the optimizer as a client;
3. an external ``dask scheduler`` on 127.0.0.1 with ``dask worker`` processes (started here
   with subprocess and stopped at the end), reached by its address: the ``DaskMap(ADDRESS)``
   that ``ehss.tuning.solve(..., scheduler=ADDRESS)`` and ``ehss tune --scheduler`` build.

Every run starts from warm workers (each evaluated one candidate first, which loads the
compiled kernels from numba's cache) and must give the same result bit for bit (x, cost,
history, nfev); the benchmark checks it and exits 1 otherwise.

Prints the wall time, the speed-up against the serial run, the efficiency (speed-up /
workers) and the compute time summed over the candidates where they ran (above the serial
run's when the cores are shared with other work) of each run; the overhead (a trivial
task's round trip, the scheduler's cost per task, and per ABC phase the wall time seen by
the client minus the slowest chunk's compute time inside a worker); and the projection to
N workers of the model in docs/optimizer.md, section "Scaling out":

    T(N) = T_driver + sum over phases b of [ C_b(N) + o + (min(N, n_b) - N_o) t_task ]

``C_b(N)``: the slowest of the ``min(N, n_b)`` contiguous chunks of phase b, from the
per-candidate compute times of the serial run; ``o``: the measured overhead per phase at
``N_o`` workers; ``t_task``: the scheduler's cost per task; ``T_driver``: the optimizer's
own time between phases. A phase has at most 25 candidates, so beyond 25 workers nothing
is gained. Beside it, the same model with one task per candidate handed to the first free
worker (``n_b`` tasks per phase) instead of contiguous chunks: not what ``DaskMap`` does.
"""

from __future__ import annotations

import argparse
import heapq
import json
import logging
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ehss.io import dumps_strict
from ehss.optimize import DaskMap, SerialMap
from ehss.optimize._backends import _split
from ehss.tuning import load_problem, solve
from ehss.tuning.robust import make_objective
from ehss.tuning.run import _scenarios

ROOT = Path(__file__).resolve().parents[1]
ROBUST = ROOT / "examples" / "robust.toml"
DEFAULT_CYCLES = 3
ONE_THREAD = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


class Timed:
    """``x -> (func(x), seconds)``: the compute time of one candidate where it runs."""

    def __init__(self, func):
        self.func = func

    def __call__(self, x):
        t0 = time.perf_counter()
        out = self.func(x)
        return out, time.perf_counter() - t0


class TimedMap:
    """A map-like around a back-end (wrapping only the function it ships, so the back-end
    runs as it does for the optimizer) that records, per batch (ABC phase), its size, its wall
    time seen here, the compute time of each candidate and the slowest chunk's compute time
    (the back-end's contiguous split, one chunk per worker)."""

    def __init__(self, inner, n_workers: int):
        self.inner, self.n_workers = inner, n_workers
        self.batches: list[dict] = []

    def __call__(self, func, iterable):
        items = list(iterable)
        t0 = time.perf_counter()
        out = self.inner(Timed(func), items)
        wall = time.perf_counter() - t0
        times = [t for _, t in out]
        chunks = [sum(times[a:b]) for a, b in _split(len(items), self.n_workers)] if items else []
        self.batches.append({"n": len(items), "wall_s": wall, "times_s": times,
                             "slowest_chunk_s": max(chunks, default=0.0)})  # fmt: skip
        return [r for r, _ in out]


def noop(i):
    return i


def round_trips(client, repeats: int = 30, burst: int = 200) -> dict:
    """A trivial task's round trip (median of ``repeats``, seconds) and the scheduler's cost
    per task (``burst`` trivial tasks submitted at once: wall / burst)."""
    one = []
    for i in range(repeats):
        t0 = time.perf_counter()
        client.submit(noop, i, pure=False).result()
        one.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    client.gather(client.map(noop, range(burst), pure=False))
    return {"round_trip_s": statistics.median(one),
            "per_task_s": (time.perf_counter() - t0) / burst}  # fmt: skip


def warm(client, func, x0, n_workers: int) -> float:
    """Every worker evaluates one candidate (loads the kernels); returns the wall time."""
    client.wait_for_workers(n_workers, timeout=120)
    workers = sorted(client.scheduler_info()["workers"])
    t0 = time.perf_counter()
    client.gather([client.submit(func, x0, workers=[w], allow_other_workers=False, pure=False)
                   for w in workers])  # fmt: skip
    return time.perf_counter() - t0


def worker_threads(client) -> list[int]:
    import numba

    return sorted(client.run(lambda: numba.config.NUMBA_NUM_THREADS).values())


def same(a, b) -> bool:
    return (np.array_equal(a.x, b.x) and a.fun == b.fun and a.nfev == b.nfev
            and np.array_equal(np.asarray(a.history), np.asarray(b.history)))  # fmt: skip


def overhead_per_phase(batches) -> float:
    """Median over phases of (wall time seen by the client - slowest chunk's compute)."""
    return statistics.median(b["wall_s"] - b["slowest_chunk_s"] for b in batches if b["n"])


def run_serial(problem, plants, x0) -> dict:
    import numba

    numba.set_num_threads(1)
    func = make_objective(problem, plants)
    t0 = time.perf_counter()
    func(x0)
    warm_s = time.perf_counter() - t0
    tm = TimedMap(SerialMap(), 1)
    t0 = time.perf_counter()
    res = solve(problem, plants, workers=tm)
    wall = time.perf_counter() - t0
    return {"label": "serial (in process)", "workers": 1, "wall_s": wall, "warm_s": warm_s,
            "res": res, "batches": tm.batches}  # fmt: skip


def run_local(problem, plants, x0, n: int) -> dict:
    import dask
    import distributed

    # Before the worker process starts: numba reads NUMBA_NUM_THREADS once, at its import
    # (a spawned worker imports this script, hence ehss and numba, before the Nanny's
    # ``env`` would apply).
    pre = {f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in ONE_THREAD.items()}
    with (
        dask.config.set(pre),
        distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                 dashboard_address=None, silence_logs=logging.ERROR) as cluster,
        distributed.Client(cluster) as client,
    ):  # fmt: skip
        func = make_objective(problem, plants)
        warm_s = warm(client, func, x0, n)
        threads = worker_threads(client)
        trips = round_trips(client)
        tm = TimedMap(DaskMap(client), n)
        t0 = time.perf_counter()
        res = solve(problem, plants, workers=tm)
        wall = time.perf_counter() - t0
    return {"label": f"LocalCluster, {n} worker(s)", "workers": n, "wall_s": wall,
            "warm_s": warm_s, "numba_threads": threads, "res": res, "batches": tm.batches,
            **trips}  # fmt: skip


def _start(cmd, env, log):
    # In this process's session, as LocalCluster's workers are: with the kernel's autogroup
    # scheduling, a process started with setsid forms a scheduling group by itself and gets
    # a larger share of cores that other work uses too, which would favour these runs.
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)


def _stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def run_external(problem, plants, x0, n: int) -> dict:
    """``dask scheduler`` + ``n`` ``dask worker`` processes on 127.0.0.1, torn down at the end;
    the optimizer gets the scheduler's address."""
    import distributed

    env = dict(os.environ, **ONE_THREAD)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"),
                                                      env.get("PYTHONPATH")]))  # fmt: skip
    procs = []
    with tempfile.TemporaryDirectory(prefix="ehss-bench-dask-") as tmp:
        sfile = Path(tmp) / "scheduler.json"
        log = open(Path(tmp) / "dask.log", "w")  # noqa: SIM115 - closed below
        try:
            procs.append(_start([sys.executable, "-m", "dask", "scheduler", "--host",
                                 "127.0.0.1", "--port", "0", "--no-dashboard",
                                 "--scheduler-file", str(sfile)], env, log))  # fmt: skip
            deadline = time.monotonic() + 60
            while not sfile.exists() or not sfile.read_text().strip():
                if time.monotonic() > deadline or procs[0].poll() is not None:
                    raise RuntimeError(f"dask scheduler did not start; see {log.name}")
                time.sleep(0.2)
            address = json.loads(sfile.read_text())["address"]
            for i in range(n):
                procs.append(_start([sys.executable, "-m", "dask", "worker", address,
                                     "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                     "--memory-limit", "0", "--name", f"ext-{i}",
                                     "--local-directory", tmp], env, log))  # fmt: skip
            func = make_objective(problem, plants)
            with distributed.Client(address, timeout=30) as client:
                warm_s = warm(client, func, x0, n)
                threads = worker_threads(client)
                trips = round_trips(client)
            dm = DaskMap(address)  # what solve(..., scheduler=address) builds, timed here
            tm = TimedMap(dm, n)
            try:
                t0 = time.perf_counter()
                res = solve(problem, plants, workers=tm)
                wall = time.perf_counter() - t0
            finally:
                dm.close()
        finally:
            _stop(procs[::-1])
            log.close()
    return {"label": f"external scheduler, {n} worker(s)", "workers": n, "wall_s": wall,
            "warm_s": warm_s, "numba_threads": threads, "res": res, "batches": tm.batches,
            **trips}  # fmt: skip


def projection(serial: dict, o: float, n_o: int, t_task: float, sizes) -> list[dict]:
    """The model of the module docstring at each N of ``sizes``, from the serial run's
    per-candidate times and the measured overheads."""
    batches = serial["batches"]
    driver = serial["wall_s"] - sum(b["wall_s"] for b in batches)
    out = []
    for n in sizes:
        t, g = driver, driver
        for b in batches:
            if not b["n"]:
                continue
            k = min(n, b["n"])
            t += max(sum(b["times_s"][i:j]) for i, j in _split(b["n"], k))
            t += o + (k - n_o) * t_task
            g += greedy(b["times_s"], k) + o + (b["n"] - n_o) * t_task
        sp = serial["wall_s"] / t
        out.append({"workers": n, "wall_s": t, "speedup": sp, "efficiency": sp / n,
                    "per_candidate_wall_s": g})  # fmt: skip
    return out


def greedy(times, n: int) -> float:
    """Makespan of one task per candidate, each in turn to the first free of ``n`` workers
    (what Dask does with unpinned tasks): the model's alternative to contiguous chunks."""
    free = [0.0] * n
    for t in times:
        heapq.heapreplace(free, free[0] + t)
    return max(free)


def report(runs: list[dict], budget: str, sizes) -> dict:
    serial = runs[0]
    ref = serial["res"]
    identical = all(same(ref, r["res"]) for r in runs[1:])
    batches = serial["batches"]
    compute = sum(sum(b["times_s"]) for b in batches)
    print(
        f"budget: {budget}; {ref.nfev} evaluations in {len(batches)} phases "
        f"(at most {max(b['n'] for b in batches)} candidates each), best {ref.fun:.6g}"
    )
    print(
        f"serial compute {compute:.2f} s of {serial['wall_s']:.2f} s wall "
        f"({1e3 * compute / max(1, sum(b['n'] for b in batches)):.1f} ms per candidate)"
    )
    print(f"\n{'run':<36} {'workers':>7} {'wall s':>8} {'speed-up':>9} {'efficiency':>10} "
          f"{'compute s':>9} {'warm-up s':>9} {'numba threads':>13}")  # fmt: skip
    rows = []
    for r in runs:
        sp = serial["wall_s"] / r["wall_s"]
        comp = sum(sum(b["times_s"]) for b in r["batches"])  # inside the workers, summed
        rows.append({"run": r["label"], "workers": r["workers"], "wall_s": r["wall_s"],
                     "speedup": sp, "efficiency": sp / r["workers"], "compute_s": comp,
                     "numba_threads": r.get("numba_threads", [1])})  # fmt: skip
        print(f"{r['label']:<36} {r['workers']:>7} {r['wall_s']:>8.2f} {sp:>9.2f} "
              f"{sp / r['workers']:>10.2f} {comp:>9.2f} {r['warm_s']:>9.2f} "
              f"{str(r.get('numba_threads', [1])):>13}")  # fmt: skip
    print(
        f"\nresults identical across all runs (x, cost, history, nfev): "
        f"{'yes' if identical else 'NO'}"
    )
    print("\noverhead:")
    over = []
    for r in runs[1:]:
        line = (f"  {r['label']:<36} trivial task round trip {1e3 * r['round_trip_s']:.1f} ms, "
                f"scheduler cost per task {1e3 * r['per_task_s']:.2f} ms")  # fmt: skip
        o = overhead_per_phase(r["batches"])
        over.append((r["workers"], o))
        print(f"{line}, per phase (wall - slowest chunk) {1e3 * o:.1f} ms (median)")
    n_o = max(n for n, _ in over)
    o = statistics.median(v for n, v in over if n == n_o)
    t_task = statistics.median(r["per_task_s"] for r in runs[1:])
    proj = projection(serial, o, n_o, t_task, sizes)
    print(
        f"\nprojection (o = {1e3 * o:.1f} ms per phase at {n_o} worker(s), t_task = "
        f"{1e3 * t_task:.2f} ms; docs/optimizer.md, 'Scaling out'):"
    )
    print(f"  {'workers':>7} {'wall s':>8} {'speed-up':>9} {'efficiency':>10}   "
          f"{'one task per candidate: wall s':>30} {'speed-up':>9}")  # fmt: skip
    for p in proj:
        g = p["per_candidate_wall_s"]
        print(f"  {p['workers']:>7} {p['wall_s']:>8.2f} {p['speedup']:>9.2f} "
              f"{p['efficiency']:>10.2f}   {g:>30.2f} {serial['wall_s'] / g:>9.2f}")  # fmt: skip
    return {"budget": budget, "nfev": int(ref.nfev), "best": float(ref.fun),
            "identical": identical, "serial_compute_s": compute, "runs": rows,
            "overhead": [{"workers": n, "per_phase_s": v} for n, v in over],
            "round_trips": [{"run": r["label"], "round_trip_s": r["round_trip_s"],
                             "per_task_s": r["per_task_s"]} for r in runs[1:]],
            "projection": proj}  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--cycles",
        type=int,
        default=DEFAULT_CYCLES,
        help=f"ABC cycles (default {DEFAULT_CYCLES}, a reduced budget)",
    )
    ap.add_argument("--full", action="store_true", help="the problem file's budget")
    ap.add_argument(
        "--workers", type=int, nargs="+", default=[1, 2], help="cluster sizes (default 1 2)"
    )
    ap.add_argument(
        "--project",
        type=int,
        nargs="+",
        default=[1, 2, 4, 8, 13, 25, 50],
        help="worker counts of the projection",
    )
    ap.add_argument("--no-external", action="store_true", help="skip the external scheduler")
    ap.add_argument("--json", default=None, help="also write the numbers here")
    args = ap.parse_args(argv)  # fmt: skip
    base = load_problem(ROBUST)
    problem = base if args.full else base.with_optimizer(max_cycles=args.cycles)
    o = problem.optimizer
    budget = (
        f"{'full' if o.max_cycles == base.optimizer.max_cycles else 'reduced'}: "
        f"{ROBUST.relative_to(ROOT)}, colony {o.colony}, {o.max_cycles} cycles, "
        f"{problem.uncertainty.n} scenarios"
    )
    _, plants = _scenarios(problem)
    x0 = np.array([(lo + hi) / 2 for lo, hi in problem.bounds])
    print(
        f"budget: {budget}\n{platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores; load average "
        f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}",
        flush=True,
    )
    runs = [run_serial(problem, plants, x0)]
    for n in args.workers:
        runs.append(run_local(problem, plants, x0, n))
    if not args.no_external:
        for n in args.workers:
            runs.append(run_external(problem, plants, x0, n))
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}\n")
    rec = report(runs, budget, args.project)
    if args.json:
        Path(args.json).write_text(dumps_strict(rec), encoding="utf-8")
    return 0 if rec["identical"] else 1


if __name__ == "__main__":
    sys.exit(main())
