"""Per-run cost and accuracy of the plant models. Run: python benchmarks/bench_plants.py

Prints, from one run on this machine (compile time excluded: one warm-up call of each
first; the kernels are cached on disk), for a PID position loop (the controller's default
gains on its plant's design model) on a step over ``--t-final`` seconds:

- the paper model (Table 1, nominal load), with and without a second-order spool at
  ``--spool-hz``;
- ``valve-cylinder`` as the paper's plant (examples/plants/paper.toml) and as the industrial
  axis (examples/plants/industrial_axis.toml: single rod, air, friction, end stops), with and
  without its spool;

each with the compiled SDIRK and BDF at rtol 1e-8: the median wall time per run over
``--repeat`` runs, its ratio to the paper model's in the same run, the steps and RHS
evaluations, and the error against scipy's Radau at rtol 1e-10 on the same closed loop (max
|position error| over the step height, and the relative Obj error).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np

from ehss.controllers.pid import PID
from ehss.objective import Objective
from ehss.plant import Disturbance, EHSSParams, Plant, Spool, nominal_load
from ehss.plants import load_plant_file
from ehss.simulate import Integrator, simulate

ROOT = Path(__file__).resolve().parents[1]


def plants(spool_hz: float) -> dict:
    params = EHSSParams()
    paper = Plant(params=params, load=nominal_load(params), disturbance=Disturbance(offset=0.0))
    vc_paper = load_plant_file(ROOT / "examples" / "plants" / "paper.toml")
    axis = load_plant_file(ROOT / "examples" / "plants" / "industrial_axis.toml")
    no_spool = dataclasses.replace(axis, valve=dataclasses.replace(axis.valve, spool="none"))
    return {
        "paper model": (paper, 0.02),
        f"paper model + spool {spool_hz:g} Hz": (paper.replace(spool=Spool(spool_hz)), 0.02),
        "valve-cylinder, paper.toml": (vc_paper, 0.02),
        "valve-cylinder, industrial axis, no spool": (no_spool, 0.02),
        f"valve-cylinder, industrial axis, spool {axis.valve.bandwidth_hz:g} Hz": (axis, 0.02),
    }


def timed(plant, ctrl, ref, objective, integrator, repeat: int):
    simulate(plant, ctrl, ref, objective=objective, integrator=integrator)  # warm-up
    times, res = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = simulate(plant, ctrl, ref, objective=objective, integrator=integrator)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), res


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-final", type=float, default=2.0, help="horizon [s] (default 2)")
    ap.add_argument("--repeat", type=int, default=7, help="timed runs per case (median)")
    ap.add_argument("--spool-hz", type=float, default=100.0, help="the paper model's spool [Hz]")
    a = ap.parse_args(argv)
    objective = Objective(t_final=a.t_final)
    print(f"PID on a step, t_final {a.t_final:g} s, median of {a.repeat} runs; error against "
          "scipy Radau at rtol 1e-10")  # fmt: skip
    print(f"{'plant':<48} {'method':<6} {'ms/run':>8} {'x paper':>8} {'steps':>7} "
          f"{'RHS':>8} {'max|dx|/step':>12} {'dObj/Obj':>9}")  # fmt: skip
    base = {}
    for label, (plant, height) in plants(a.spool_hz).items():
        ctrl = PID(design=plant.design_params)
        ref = f"step:{height:g}"
        exact = simulate(plant, ctrl, ref, objective=objective,
                         integrator=Integrator(method="radau", rtol=1e-10))  # fmt: skip
        for method in ("sdirk", "bdf"):
            integ = Integrator(method=method, rtol=1e-8)
            wall, res = timed(plant, ctrl, ref, objective, integ, a.repeat)
            base.setdefault(method, wall)
            dx = np.max(np.abs(res.x[:, 0] - exact.x[:, 0])) / height
            dobj = abs(res.objective / exact.objective - 1.0)
            print(f"{label:<48} {method:<6} {1e3 * wall:8.3f} {wall / base[method]:8.2f} "
                  f"{res.stats['steps']:7d} {res.stats['rhs_evaluations']:8d} {dx:12.2e} "
                  f"{dobj:9.2e}")  # fmt: skip


if __name__ == "__main__":
    main()
