"""Cost of the exported controller and of the FMU plant path (docs/export.md, "Numbers").

    python benchmarks/bench_export.py [--calls 2000000] [--t-final 1.0] [--rounds 3]

1. The C step of every controller, compiled with ``-O2 -ffp-contract=off``, called
   ``--calls`` times from a C driver on inputs that change each call (so nothing is hoisted
   out of the loop): nanoseconds per call beside the sample period (1 ms here).
2. One digital closed loop (PID, 0.2 m step, ``--t-final`` s, 1 ms sample period) on the
   compiled path (:func:`ehss.simulate.simulate`) and on ehss's own plant FMU through FMPy
   (:func:`ehss.export.fmu_plant.simulate_fmu`): seconds per run (best of ``--rounds``,
   compile time excluded) and their ratio; the two Obj values agree bit for bit.
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from pathlib import Path

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "{header}"

int main(void)
{{
    {prefix}_state s;
    volatile double sink = 0.0;
    double acc = 0.0;
    long i, n = {calls};
    struct timespec a, b;
    {prefix}_init(&s);
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (i = 0; i < n; i++) {{
        double e = 1e-3 * (double)(i % 1000);
        acc += {prefix}_step(&s, 0.01 + e * 1e-2, 0.001 * e, 1e5 + 1e5 * e, 0.1 * e,
                             0.2, 0.0, 0.0, 0.0);
        if ((i & 1023) == 0) {prefix}_init(&s);  /* keep the states in range */
    }}
    clock_gettime(CLOCK_MONOTONIC, &b);
    sink = acc;
    (void)sink;
    printf("%.3f\n", ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / (double)n);
    return 0;
}}
"""


def bench_c_steps(calls: int) -> dict[str, float]:
    from ehss.controllers import REGISTRY
    from ehss.export.build import compiler
    from ehss.export.clib import write_controller
    from ehss.export.codegen import c_prefix
    from ehss.plant import plant_from_name

    plant = plant_from_name("vibrator-ground")
    out = {}
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        for name in sorted(REGISTRY):
            ctrl = REGISTRY[name](sample_period=1e-3)
            h, c = write_controller(ctrl, plant, d)
            prefix = c_prefix(name)
            drv = d / f"drv_{prefix}.c"
            drv.write_text(DRIVER.format(header=h.name, prefix=prefix, calls=calls))
            exe = d / f"bench_{prefix}"
            subprocess.run([compiler(), "-O2", "-std=c99", "-ffp-contract=off", f"-I{d}",
                            str(c), str(drv), "-o", str(exe), "-lm"], check=True)  # fmt: skip
            out[name] = float(subprocess.run([str(exe)], capture_output=True, text=True,
                                             check=True).stdout)  # fmt: skip
    return out


def bench_fmu_loop(t_final: float, rounds: int) -> dict[str, float]:
    from ehss.controllers import REGISTRY
    from ehss.export.fmu import plant_fmu
    from ehss.export.fmu_plant import FMUPlant, simulate_fmu
    from ehss.objective import Objective
    from ehss.plant import plant_from_name
    from ehss.references import step
    from ehss.simulate import simulate

    plant = plant_from_name("vibrator-ground", current_limit=0.05)
    ctrl = REGISTRY["pid"](sample_period=1e-3)
    ref = step(0.2)
    obj = Objective(t_final=t_final, sample_dt=0.01)
    with tempfile.TemporaryDirectory() as d:
        fp = FMUPlant(plant_fmu(plant, Path(d) / "axis.fmu"))
        try:
            native = simulate(plant, ctrl, ref, objective=obj)  # compile
            simulate_fmu(fp, ctrl, ref, obj, plant=plant)
            t_nat, t_fmu = [], []
            for _ in range(rounds):
                t0 = time.perf_counter()
                native = simulate(plant, ctrl, ref, objective=obj)
                t_nat.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                m, ok, _ = simulate_fmu(fp, ctrl, ref, obj, plant=plant)
                t_fmu.append(time.perf_counter() - t0)
        finally:
            fp.close()
    return {"compiled_s": min(t_nat), "fmu_s": min(t_fmu), "ratio": min(t_fmu) / min(t_nat),
            "same_obj": bool(ok and m[0] == native.objective),
            "samples": int(round(t_final / 1e-3))}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2_000_000)
    ap.add_argument("--t-final", type=float, default=1.0)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    print("C step (-O2 -ffp-contract=off), ns per call, sample period 1e-3 s = 1e6 ns:")
    for name, ns in bench_c_steps(args.calls).items():
        print(f"  {name:24s} {ns:8.1f} ns  ({ns / 1e6:.2e} of the period)")
    r = bench_fmu_loop(args.t_final, args.rounds)
    print(f"PID closed loop, {r['samples']} samples: compiled {r['compiled_s'] * 1e3:.2f} ms, "
          f"FMU through FMPy {r['fmu_s'] * 1e3:.1f} ms, ratio {r['ratio']:.0f}x "
          f"(same Obj bit for bit: {r['same_obj']})")


if __name__ == "__main__":
    main()
