"""Benchmark scenario batches. Run: python benchmarks/bench_scenarios.py [--n 256]

Prints, from one run on this machine: the wall time per run of ABC-BSC (Table 2 gains,
0.2 m step, 20 s) on the nominal plant alone (one-row batch), and per run inside
``ehss.uncertainty.run_scenarios`` over n Latin hypercube scenarios of
examples/uncertainty.toml (one compiled ``simulate_batch(..., plants=...)`` call for all
scenarios), with the ratio of the two, and the same with envelopes (grid output). Compile
time is excluded (one warm-up call first). Both use the step budget ``--max-steps`` (as the
tuning runs do): without one, a scenario whose loop chatters costs millions of steps (one of
8 scenarios of the example took 3e6 steps, 29 s, on this machine).

With ``--command`` it also runs ``ehss robustness`` in a fresh process on the same n
scenarios (the same gains, the 0.2 m step, 20 s, the same step budget) and prints its wall
time (process start, compile-cache load, runs, figures and report included) and its peak
resident memory (``getrusage(RUSAGE_CHILDREN).ru_maxrss``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ehss import uncertainty as unc
from ehss.controllers import AdaptiveBackstepping
from ehss.plant import plant_from_name
from ehss.references import step
from ehss.simulate import Integrator, simulate_batch

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "uncertainty.toml"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=64, help="scenarios")
    ap.add_argument("--repeat", type=int, default=5, help="single-run repetitions")
    ap.add_argument("--max-steps", type=int, default=20000, help="step budget per run")
    ap.add_argument("--lam", type=float, default=16.0, help="ABC-BSC lambda [1/s]")
    ap.add_argument("--gamma-a", type=float, default=1e-10, help="ABC-BSC gamma_a")
    ap.add_argument("--command", action="store_true", help="also time `ehss robustness`")
    args = ap.parse_args(argv)
    integ = Integrator(max_steps=args.max_steps)
    plant = plant_from_name("vibrator-ground")
    ctrl = AdaptiveBackstepping().with_gains([args.lam, args.gamma_a])
    ref = step(0.2)
    gains = ctrl.gains.to_vector()[None]
    simulate_batch(plant, ctrl, ref, gains, integrator=integ)  # warm-up / compile
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(args.repeat):
        simulate_batch(plant, ctrl, ref, gains, integrator=integ)
    single = (time.perf_counter() - t0) / args.repeat
    single_cpu = (time.process_time() - c0) / args.repeat
    spec = dataclasses.replace(unc.load_uncertainty(EXAMPLE, plant), n=args.n)
    scen = spec.sample()
    c0 = time.process_time()
    res = unc.run_scenarios({"ABC-BSC": ctrl}, plant, scen, {"step": ref}, integrator=integ)
    per_run_cpu = (time.process_time() - c0) / len(scen)
    per_run = res.wall_time / len(scen)
    s = res.summary()["ABC-BSC"]["step"]["objective"]
    print(f"single run (nominal plant):          {1e3 * single:8.2f} ms")
    env = unc.run_scenarios({"ABC-BSC": ctrl}, plant, scen, {"step": ref}, integrator=integ,
                            envelopes=True)  # fmt: skip
    print(f"per run in {len(scen)} scenarios:            {1e3 * per_run:8.2f} ms")
    print(f"  with envelopes of e1 and u:         {1e3 * env.wall_time / len(scen):8.2f} ms")
    print(f"ratio scenario / single:             {per_run / single:8.3f} (wall, "
          f"{os.cpu_count()} cores)")  # fmt: skip
    print(f"CPU time per run: single {1e3 * single_cpu:.2f} ms, in the batch "
          f"{1e3 * per_run_cpu:.2f} ms, ratio {per_run_cpu / single_cpu:.3f}")  # fmt: skip
    print(f"Obj over scenarios: mean {s['mean']:.5g}, q05 {s['q05']:.5g}, q95 {s['q95']:.5g}, "
          f"worst {s['worst']:.5g}")  # fmt: skip
    print(f"failed {s['n_failed']}/{s['n']}: {s['failure_reasons']}")
    if args.command:
        _time_command(args)


def _time_command(args) -> None:
    gains = {"controller": "adaptive-backstepping",
             "gains": {"lam": args.lam, "gamma_a": args.gamma_a}, "settings": {}}  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        gfile = Path(tmp) / "best.json"
        gfile.write_text(json.dumps(gains))
        out = Path(tmp) / "out"
        cmd = [sys.executable, "-m", "ehss.cli", "robustness", "--controller",
               "adaptive-backstepping", "--gains", str(gfile), "--uncertainty", str(EXAMPLE),
               "--n", str(args.n), "--reference", "step:0.2", "--max-steps",
               str(args.max_steps), "--out", str(out)]  # fmt: skip
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, env=dict(os.environ), capture_output=True)
        wall = time.perf_counter() - t0
        rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
        summ = json.loads((out / "summary.json").read_text())
    print(f"ehss robustness, {args.n} LHS scenarios: wall {wall:.1f} s (in-process study "
          f"{summ['wall_time_s']:.1f} s, simulation {summ['simulation_wall_time_s']:.1f} s), "
          f"peak RSS {rss:.0f} MiB (summary: {summ['peak_rss_MiB']:.0f} MiB)")  # fmt: skip


if __name__ == "__main__":
    main()
