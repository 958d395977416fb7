"""Benchmark the python-control face of the plant against ehss.simulate.

Run: python benchmarks/bench_analysis.py [--t-final 1.0]

One closed loop, the same in every column: the vibrator-ground plant under the
certainty-equivalence adaptive backstepping law (lambda = 13.5585, gamma_a = 1e-9), step
0.2 m, rtol 1e-7. The python-control run interconnects ``ehss.analysis.plant_iosystem``
(full state out) with a controller ``nlsys`` whose update and output call the compiled law
``ehss.controllers.control_law`` (its design vector, the true acceleration measured), and
integrates it with ``control.input_output_response``
(scipy Radau, the atol of ehss.simulate). Printed: wall time of each, the ratio to the
default compiled ``ehss.simulate`` (SDIRK) measured in the same run, and the largest
difference of xi1 on the shared 0.01 s grid. Then the open-loop model of ``ehss identify``
(compiled RK4, held current) against the same plant in python-control on the example record.
Compile time is excluded (one warm-up call first).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def closed_loop_iosystem(plant, controller, reference):
    import control as ct

    from ehss.analysis import plant_iosystem
    from ehss.controllers import control_law
    from ehss.plant import acceleration_at
    from ehss.references import reference_eval

    pp, rp, cp = plant.to_vector(), reference.to_vector(), controller.to_vector()
    dp = controller.design_vector()
    n = controller.n_states

    def law(t, xi, z, zdot):
        # the continuous law measures the states and the true acceleration exactly
        r, r1, r2, r3 = reference_eval(float(t), rp)
        acc = acceleration_at(float(t), xi[0], xi[1], xi[2], pp)
        z = np.asarray(z, dtype=float)
        return control_law(float(t), xi[0], xi[1], xi[2], acc, z, cp, dp, r, r1, r2, r3, zdot)

    def upd(t, z, xi, params):
        zdot = np.zeros(n)
        law(t, xi, z, zdot)
        return zdot

    def out(t, z, xi, params):
        return np.array([law(t, xi, z, np.zeros(n))])

    ctrl = ct.nlsys(upd, out, states=[f"z{i}" for i in range(n)], inputs=["xi1", "xi2", "xi3"],
                    outputs=["u"], name="ehss-controller")  # fmt: skip
    plant_sys = plant_iosystem(plant, full_state=True)
    return ct.interconnect([plant_sys, ctrl], inplist=[], outlist=["xi1", "u"],
                           name="ehss-loop")  # fmt: skip


def main(argv=None):
    import control as ct

    from ehss.controllers import AdaptiveBackstepping, BacksteppingGains
    from ehss.objective import Objective
    from ehss.plant import plant_from_name
    from ehss.references import step
    from ehss.simulate import Integrator, default_atol, simulate

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--t-final", type=float, default=1.0, help="horizon [s]")
    args = ap.parse_args(argv)
    plant = plant_from_name("vibrator-ground")
    ctrl = AdaptiveBackstepping(gains=BacksteppingGains(13.5585, 1e-9),
                                variant="certainty-equivalence")  # fmt: skip
    ref = step(0.2)
    obj = Objective(t_final=args.t_final, t_late=0.0)
    integ = Integrator(rtol=1e-7)
    warm = Objective(t_final=0.05, t_late=0.0)
    simulate(plant, ctrl, ref, objective=warm)  # warm-up (compiled kernels, dispatch)
    simulate(plant, ctrl, ref, objective=warm, integrator=Integrator(method="radau"))
    t0 = time.perf_counter()
    fast = simulate(plant, ctrl, ref, objective=obj, integrator=integ)
    t_fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    rad = simulate(plant, ctrl, ref, objective=obj, integrator=Integrator(method="radau",
                                                                           rtol=1e-7))  # fmt: skip
    t_rad = time.perf_counter() - t0
    loop = closed_loop_iosystem(plant, ctrl, ref)
    x0 = np.concatenate([plant.x0, ctrl.initial_state(plant)])
    atol = default_atol(ctrl, integ)
    t0 = time.perf_counter()
    resp = ct.input_output_response(loop, fast.t, 0.0, x0, solve_ivp_method="Radau",
                                    solve_ivp_kwargs={"rtol": 1e-7, "atol": atol})  # fmt: skip
    t_ct = time.perf_counter() - t0
    xi1_ct = np.asarray(resp.outputs)[0]
    print(f"closed loop, {args.t_final:g} s, step 0.2 m, certainty-equivalence, rtol 1e-7")
    print(f"{'path':<44} {'wall [s]':>9} {'x SDIRK':>9} {'max|dxi1| [m]':>14}")
    print(f"{'ehss.simulate (compiled SDIRK, default)':<44} {t_fast:9.4f} {1.0:9.1f} {0:14.2e}")
    print(f"{'ehss.simulate(method=radau) (scipy)':<44} {t_rad:9.4f} {t_rad / t_fast:9.1f} "
          f"{np.abs(rad.x[:, 0] - fast.x[:, 0]).max():14.2e}")  # fmt: skip
    print(f"{'python-control input_output_response Radau':<44} {t_ct:9.4f} "
          f"{t_ct / t_fast:9.1f} {np.abs(xi1_ct - fast.x[:, 0]).max():14.2e}")  # fmt: skip

    from ehss.analysis import plant_iosystem
    from ehss.analysis.identify import load_record, simulate_open_loop
    from ehss.plant import Disturbance

    rec = load_record(Path(__file__).resolve().parents[1] / "examples"
                      / "identification_record.csv")  # fmt: skip
    pl = plant_from_name("vibrator-ground", disturbance=Disturbance.zero())
    simulate_open_loop(pl, rec.t[:20], rec.u[:20], (0, 0, 0))  # warm-up
    t0 = time.perf_counter()
    X = simulate_open_loop(pl, rec.t, rec.u, (0, 0, 0))
    t_rk4 = time.perf_counter() - t0
    sys_ = plant_iosystem(pl)
    # python-control interpolates u linearly; give it the held current as a staircase
    tt = np.repeat(rec.t, 2)[1:]
    uu = np.repeat(rec.u, 2)[:-1]
    tt[1::2] -= 1e-9
    t0 = time.perf_counter()
    r2 = ct.input_output_response(sys_, tt, uu, [0, 0, 0], solve_ivp_method="Radau",
                                  solve_ivp_kwargs={"rtol": 1e-8,
                                                    "atol": [1e-10, 1e-9, 1e-2]})  # fmt: skip
    t_ct2 = time.perf_counter() - t0
    y2 = np.interp(rec.t, tt, np.asarray(r2.outputs).ravel())
    print(f"\nopen loop, example record ({rec.t.size} samples, {rec.t[-1]:g} s, held current)")
    print(f"{'ehss identify model (compiled RK4)':<44} {t_rk4:9.4f} {1.0:9.1f}")
    print(f"{'python-control input_output_response Radau':<44} {t_ct2:9.4f} "
          f"{t_ct2 / t_rk4:9.0f}   max|dxi1| {np.abs(y2 - X[:, 0]).max():.2e} m")  # fmt: skip


if __name__ == "__main__":
    main()
