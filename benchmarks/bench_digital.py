"""Where a digital loop's time goes. Run: python benchmarks/bench_digital.py

The robust-tuning experiment's loop: ABC-BSC (certainty-equivalence reading) at its robust
optimum (lambda ``--lam`` = 11.04, gamma_a 1e-10) under a zero-order hold at ``--period``
(1e-4 s) with the robustness study's sensors (noise on every channel, a 1 um encoder), on
the vibrator-ground plant, a 0.2 m step over ``--t-final`` seconds. Prints (this machine,
compile time excluded, median of ``--repeat``):

1. ms per run: the loop as tuned; without sensor noise; with 2 RK4 substeps; and the
   continuous loop (BDF at Table 2's tuning tolerance) for comparison, each as a ratio to
   the first;
2. the cost split of one sample period, from compiled loops over the same number of
   samples whose iterations do not wait on each other: the control law (``control_only``),
   one RK4 step of the plant (four ``plant_only_rates``) and, for scale, the four sensor
   draws (``hash_normal``) that the shared noise table saves after a process's first run,
   against the whole run's time per sample (its table drawn already);
3. the accuracy of the 1-substep hold against a 16-substep reference (the plant's
   integration between samples; the law and the noise are the same): max position error
   and relative Obj error;
4. the batch: ``--rows`` scenarios (the mass spread over +-20 %) at the same gains as one
   ``simulate_batch`` call (rows in lockstep, ``ehss.kernels.LANES`` at a time, the shared
   sensor-noise table) against as many single runs, ns per row and sample, on one thread
   and on every thread, and whether the rows' metrics equal the single runs' bit for bit.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numba as nb
import numpy as np

from ehss.controllers import AdaptiveBackstepping
from ehss.experiments.kinds.robustness import SENSORS
from ehss.kernels import control_only
from ehss.objective import METRICS, Objective
from ehss.plant import Disturbance, hash_normal, plant_from_name
from ehss.plants.registry import plant_only_rates
from ehss.references import step
from ehss.simulate import Integrator, simulate, simulate_batch


@nb.njit(cache=True)
def _law_loop(n, dt, x, pp, rp, cp, dp, scratch):
    acc = 0.0
    for k in range(n):
        acc += control_only(k * dt, x, pp, rp, cp, dp, scratch)
    return acc


@nb.njit(cache=True)
def _noise_loop(n, seed):
    acc = 0.0
    for k in range(n):
        for ch in range(4):
            acc += hash_normal(seed, k, ch)
    return acc


@nb.njit(cache=True)
def _plant_loop(n, dt, x, u, pp, out):
    acc = 0.0
    for k in range(n):
        for _ in range(4):
            plant_only_rates(k * dt, x, u, pp, out)
            acc += out[2]
    return acc


def _median(fn, repeat):
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--period", type=float, default=1e-4, help="sample period [s]")
    ap.add_argument("--t-final", type=float, default=5.0, help="horizon [s]")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--lam", type=float, default=11.04, help="the law's lambda [1]")
    ap.add_argument("--rows", type=int, default=16, help="scenarios of the batch")
    a = ap.parse_args(argv)
    plant = plant_from_name("vibrator-ground", disturbance=Disturbance(offset=0.1))
    noisy = plant.replace(sensors=SENSORS)
    ctrl = AdaptiveBackstepping.from_settings(variant="certainty-equivalence",
                                              sample_period=a.period, lam=a.lam, gamma_a=1e-10)
    obj = Objective(t_final=a.t_final)
    ref = step(0.2)
    cases = {
        "as tuned (1 substep, noise)": (noisy, ctrl, Integrator()),
        "without sensor noise": (plant, ctrl, Integrator()),
        "2 RK4 substeps": (noisy, ctrl, Integrator(zoh_substeps=2)),
        "continuous loop, BDF rtol 1e-7": (
            plant, dataclasses.replace(ctrl, sample_period=None),
            Integrator(method="bdf", rtol=1e-7)),
    }  # fmt: skip
    print(f"digital loop at {a.period:g} s, t_final {a.t_final:g} s, median of {a.repeat}")
    base = None
    for label, (p, c, integ) in cases.items():
        wall = _median(lambda p=p, c=c, integ=integ: simulate(p, c, ref, objective=obj,
                                                               integrator=integ), a.repeat)
        res = simulate(p, c, ref, objective=obj, integrator=integ)
        base = base or wall
        end = f"Obj {res.objective:.6f}" if res.success else f"FAILED: {res.message}"
        print(f"  {label:<34} {1e3 * wall:9.2f} ms  x {wall / base:5.2f}  {end}")
    n = int(round(a.t_final / a.period))
    pp, rp, cp, dp = noisy.to_vector(), ref.to_vector(), ctrl.to_vector(), ctrl.design_vector()
    x = np.concatenate([[0.1, 0.01, 1e6], ctrl.initial_state(noisy)])
    scratch = np.empty(x.size)
    t_law = _median(lambda: _law_loop(n, a.period, x, pp, rp, cp, dp, scratch), a.repeat)
    t_noise = _median(lambda: _noise_loop(n, 7), a.repeat)
    t_plant = _median(lambda: _plant_loop(n, a.period, x, 1e-3, pp, scratch), a.repeat)
    print(f"per sample ({n} samples): whole run {1e9 * base / n:7.1f} ns; law "
          f"{1e9 * t_law / n:6.1f} ns, one RK4 step of the plant {1e9 * t_plant / n:6.1f} ns; "
          f"the rest (storage, metrics, checks, the estimates' update, the stages' wait on "
          f"each other) {1e9 * (base - t_law - t_plant) / n:6.1f} ns; 4 sensor draws, read "
          f"from the table instead, {1e9 * t_noise / n:6.1f} ns")
    _batch(noisy, ctrl, ref, obj, n, a)
    one = simulate(noisy, ctrl, ref, objective=obj)
    fine = simulate(noisy, ctrl, ref, objective=obj, integrator=Integrator(zoh_substeps=16))
    if not (one.success and fine.success):
        print(f"1 substep: {one.message}; 16 substeps: {fine.message} (fragile: the verdict "
              "depends on the plant's integration between samples)")
        return
    print(f"1 substep against 16: max |dx1| {np.max(np.abs(one.x[:, 0] - fine.x[:, 0])):.2e} m, "
          f"Obj {abs(one.objective / fine.objective - 1):.2e} relative")


def _batch(noisy, ctrl, ref, obj, n, a):
    """Section 4: one batch of scenarios against single runs."""
    from ehss.kernels import LANES

    masses = np.linspace(0.8, 1.2, a.rows) * noisy.params.mass
    plants = [noisy.replace(params=dataclasses.replace(noisy.params, mass=m)) for m in masses]
    g = np.array([[a.lam, 1e-10]])  # (lambda, gamma_a) as in main
    singles = [simulate(p, ctrl, ref, objective=obj) for p in plants]
    b = simulate_batch(plants[0], ctrl, ref, g, plants=plants, objective=obj)
    same = all(np.array_equal(b.metrics[i], [s.metrics[name] for name, _, _ in METRICS],
                              equal_nan=True) for i, s in enumerate(singles))  # fmt: skip
    threads = nb.get_num_threads()
    print(f"batch of {a.rows} scenarios (lockstep {LANES} rows, shared noise table), "
          f"ns per row and sample; identical to the single runs: {same}")
    for label, k in (("one thread", 1), (f"{threads} threads", threads)):
        nb.set_num_threads(k)
        t_single = _median(lambda: [simulate(p, ctrl, ref, objective=obj) for p in plants],
                           a.repeat)
        t_batch = _median(lambda: simulate_batch(plants[0], ctrl, ref, g, plants=plants,
                                                 objective=obj, grid=False), a.repeat)
        per = 1e9 / (n * a.rows)
        print(f"  {label:<11} single runs {t_single * per:7.1f}   batch {t_batch * per:7.1f}"
              f"   x {t_batch / t_single:5.2f}")
    nb.set_num_threads(threads)


if __name__ == "__main__":
    main()
