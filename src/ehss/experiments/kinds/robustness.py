"""Robustness: the paper's titular claim tested.

Three studies, every compared controller with its tuned gains, on one scenario set
(common random numbers):

- ``constant``: a Latin hypercube over m_t, B, P_s, the load coefficients theta_0..3 and
  the leakage coefficients alpha, gamma (+-20 % each; the friction offset is left out: its
  nominal bound of 9 kg/s is already near F_max = 10 kg/s, and +20 % would leave the
  Theorem's assumption), on the 0.2 m step and the sum of sines;
- ``varying``: slowly time-varying m_t(t) and d(t), and a supply-pressure dip, on the step;
- ``digital``: each controller under a zero-order hold of 1e-4 s and 1e-3 s with sensor
  noise, a 1 um encoder and a valve current limit, on the step.

The controllers' design models stay Table 1 in every scenario: only the plant changes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ...io import write_json_atomic
from ...plant import Disturbance, Sensors, Variation
from ...references import parse_reference
from ...simulate import Integrator, simulate_batch
from ...uncertainty import robustness_study, uncertainty_from_dict
from ..common import _fmt, _log, make_plant
from ..handlers import register_kind

# The paper's sentences each study tests (Abstract, Sections 3 and 5).
SENTENCES = {
    "constant": '"the proposed solution is robust against parameter uncertainties and '
    'disturbance" (Sec. 5); "robust to uncertainties in the system\'s parameters and '
    'external disturbance" (Sec. 3)',
    "varying": '"the proposed scheme can handle the effects of various types of slowly '
    'time-varying m(t) and d(t)" (Sec. 5)',
    "digital": "(not in the paper) the same loops run as a digital controller would: "
    "sampled, with sensor noise, an encoder and a valve current limit",
}

# Sensor noise of the digital study: a 1 um encoder, velocity from it at 1e-3 m/s, a load
# pressure transducer of 0.1 % of P_d (3e4 Pa), and an accelerometer of 0.1 m/s^2.
SENSORS = Sensors(position_noise=1e-6, velocity_noise=1e-3, pressure_noise=3e4,
                  acceleration_noise=0.1, position_resolution=1e-6, seed=7)  # fmt: skip
# Valve current limit [A]. Table 1's valve passes about 0.2 m^3/s per A at half the supply
# pressure: 0.1 A is already 1200 l/min, far above any valve for a 1.5e-3 m^2 piston, so it
# is the loosest defensible rating (it clips the paper variant's ampere-level spike).
CURRENT_LIMIT = 0.1


def _varying_cases(plant, spec):
    T = spec.t_final
    return {
        "m(t): m_t (1 + 0.2 sin(2 pi t / 10 s))": plant.replace(
            variation=Variation(mass_amplitude=0.2, mass_omega=2 * math.pi / 10.0)),
        "d(t): 0.05 + 0.05 sin(2 pi t / 5 s) m/s": plant.replace(
            disturbance=Disturbance(offset=0.05, amplitude=0.05, omega=2 * math.pi / 5.0)),
        "d(t): 0.05 m/s, +0.05 step at T/2, +-0.02 noise held 0.5 s": plant.replace(
            disturbance=Disturbance(offset=0.05, step=0.05, step_time=T / 2,
                                    noise_amplitude=0.02, noise_hold=0.5, noise_seed=3)),
        "P_s dip: -30 % over 2 s from T/4": plant.replace(
            variation=Variation(supply_drop=0.3 * plant.params.supply_pressure,
                                drop_start=T / 4, drop_duration=2.0)),
    }  # fmt: skip


def run(rep, key) -> dict:
    spec = rep.spec(key)
    plant = make_plant(spec)
    ctrls = {label: c for label, c, _ in rep.controllers(spec)}
    objective = rep.objective(spec)
    folder = rep.out / "robustness"
    table = dict(spec.uncertainty, n=spec.n_scenarios, seed=spec.seed)
    uspec = uncertainty_from_dict(table, plant, source=f"registry[{key}]")
    scenarios = uspec.sample()
    refs = {r: parse_reference(r) for r in spec.robust_references}
    prov = {"controllers": ", ".join(ctrls), "scenarios": f"{len(scenarios)} {uspec.sampler}"}
    # a chattering continuous loop is cut at the budget (recorded as a failure with that
    # reason); a digital loop takes t_final / sample_period steps and is not bounded. The
    # largest step is the Integrator's default, not the tuning runs': plants here vary in
    # time (supply drops, mass changes), which a long step could pass over.
    integ = spec.integrator(
        spec.robust_max_steps, spec.robust_max_step_rate, h_max=Integrator.h_max
    )
    study = robustness_study(
        ctrls, plant, scenarios, refs, objective=objective, integrator=integ,
        out=folder / "constant", progress=rep.progress, log=_log,
        title="Robustness to parameter uncertainty", provenance=prov,
        captions={k: SENTENCES["constant"] for k in ("ecdf", "envelope", "sensitivity")},
    )  # fmt: skip
    # nominal runs (the same plant without uncertainty) for the ledger's comparisons
    nominal = {}
    for label, c in ctrls.items():
        for r, ref in refs.items():
            b = simulate_batch(plant, c, ref, c.gains.to_vector()[None, :],
                               objective=objective, integrator=integ)  # fmt: skip
            nominal[(label, r)] = b
    evidence = {"robustness": {}, "varying": {}}
    for r in refs:
        evidence["robustness"][r] = {}
        for label in ctrls:
            res = study.results
            late = res.metric("late_max_abs_e1", label, r)
            obj = res.metric("objective", label, r)
            ok = res.success[res.controllers.index(label), res.references.index(r)]
            nb = nominal[(label, r)]
            why = [m for m, good in zip(res.messages(label, r), ok, strict=True) if not good]
            evidence["robustness"][r][label] = {
                "failure_rate": float(1.0 - ok.mean()),
                "reasons": {m: why.count(m) for m in sorted(set(why))},
                "q95_late": float(np.quantile(late, 0.95)) if ok.all() else math.inf,
                "q95_objective": float(np.quantile(obj, 0.95)) if ok.all() else math.inf,
                "nominal_late": float(nb.metrics[0, 5]) if nb.success[0] else math.inf,
                "nominal_objective": float(nb.objective[0]),
            }
    # slowly time-varying parameters: one run per case and controller, on the first reference
    ref0 = next(iter(refs))
    varying = {}
    for case, p in _varying_cases(plant, spec).items():
        varying[case] = {}
        for label, c in ctrls.items():
            b = simulate_batch(p, c, refs[ref0], c.gains.to_vector()[None, :],
                               objective=objective, integrator=integ)  # fmt: skip
            nl = evidence["robustness"][ref0][label]["nominal_late"]
            varying[case][label] = {
                "success": bool(b.success[0]),
                "late_max_abs_e1": float(b.metrics[0, 5]) if b.success[0] else math.inf,
                "nominal_late": nl, "objective": float(b.objective[0]),
                "message": b.messages()[0],
            }  # fmt: skip
    evidence["varying"] = varying
    # digital implementation: ZOH with noise, encoder and current limit
    digital = {}
    noisy = plant.replace(sensors=SENSORS, current_limit=CURRENT_LIMIT)
    for period in spec.digital_periods:
        for label, c in ctrls.items():
            kw = {"sample_period": period}
            if hasattr(c, "current_limit"):
                kw["current_limit"] = CURRENT_LIMIT  # the PID's anti-windup knows the limit
            d = dataclasses.replace(c, **kw)
            b = simulate_batch(noisy, d, refs[ref0], d.gains.to_vector()[None, :],
                               objective=objective, integrator=integ)  # fmt: skip
            digital[f"{label} @ {period:g} s"] = {
                "success": bool(b.success[0]), "objective": float(b.objective[0]),
                "late_max_abs_e1": float(b.metrics[0, 5]) if b.success[0] else math.inf,
                "max_abs_u": float(b.metrics[0, 7]), "tv_u": float(b.metrics[0, 8]),
                "message": b.messages()[0],
            }  # fmt: skip
    out = {"evidence": evidence, "digital": digital, "n_scenarios": len(scenarios),
           "wall_time_s": study.results.wall_time, "peak_rss_MiB": study.peak_rss_mib,
           "files": {k: str(v) for k, v in study.files.items()}}  # fmt: skip
    write_json_atomic(folder / "robustness.json", out)
    _log(f"robustness: {len(scenarios)} scenarios x {len(ctrls)} controllers x {len(refs)} "
         f"references in {study.results.wall_time:.1f} s, "
         f"peak RSS {study.peak_rss_mib:.0f} MiB")  # fmt: skip
    return out


def section(rep, produced):
    value = next(v for k, v in produced.items() if rep.spec(k).kind == "robustness")
    ev = value["evidence"]
    figs = []
    short = "tests: robust against parameter uncertainties and disturbance (Sec. 5)"
    for k, p in value["files"].items():
        kind, _, rest = k.partition(":")
        if kind == "ecdf" or (kind in ("envelope", "sensitivity") and rest.startswith("ABC-BSC")):
            figs.append((p, f"{kind} {rest.replace(':', ', ')}; {short}"))
    rows = []
    for r, per in ev["robustness"].items():
        for label, m in per.items():
            why = "; ".join(f"{n} x {msg}" for msg, n in m.get("reasons", {}).items())
            rows.append([r, label, f"{100 * m['failure_rate']:.1f}",
                         _fmt(m["nominal_objective"], 4), _fmt(m["q95_objective"], 4),
                         _fmt(m["nominal_late"], 3), _fmt(m["q95_late"], 3),
                         why or "-"])  # fmt: skip
    vrows = [[case, label, "yes" if m["success"] else f"no ({m['message']})",
              _fmt(m["late_max_abs_e1"], 3), _fmt(m["nominal_late"], 3)]
             for case, per in ev["varying"].items() for label, m in per.items()]  # fmt: skip
    drows = [[k, "yes" if m["success"] else f"no ({m['message']})", _fmt(m["objective"], 4),
              _fmt(m["late_max_abs_e1"], 3), _fmt(m["max_abs_u"], 3), _fmt(m["tv_u"], 3)]
             for k, m in value["digital"].items()]  # fmt: skip
    return {
        "title": "Robustness: parameter uncertainty, time-varying parameters, a digital loop",
        "body": (
            f"Tests {SENTENCES['constant']}. {value['n_scenarios']} Latin-hypercube scenarios "
            f"(+-20 %: m_t, B, P_s, theta_0..3, alpha, gamma), the same for every controller, "
            f"each with its tuned gains and a Table 1 design model; {value['wall_time_s']:.1f} s "
            f"of simulation, peak RSS {value['peak_rss_MiB']:.0f} MiB. The full per-scenario "
            "data, envelopes and report are under robustness/constant/. Time-varying cases test "
            f"{SENTENCES['varying']}. The digital loop: {SENTENCES['digital']} (noise std 1 um, "
            f"1e-3 m/s, 3e4 Pa, 0.1 m/s^2; 1 um encoder; |u| <= {CURRENT_LIMIT} A)."
        ),
        "figures": figs,
        "tables": [
            {"caption": "Parameter uncertainty (failure %, Obj and late max|e1| [m], nominal "
                        "and 95 % quantile)",
             "header": ["reference", "controller", "failed [%]", "Obj nominal", "Obj q95",
                        "late max|e1| nominal", "late max|e1| q95", "why failed"],
             "rows": rows},
            {"caption": "Slowly time-varying parameters (0.2 m step)",
             "header": ["case", "controller", "ran", "late max|e1| [m]", "constant [m]"],
             "rows": vrows},
            {"caption": "Digital implementation (0.2 m step)",
             "header": ["controller @ period", "ran", "Obj", "late max|e1| [m]", "max|u| [A]",
                        "TV(u) [A]"], "rows": drows},
        ],
    }  # fmt: skip


register_kind("robustness", run=run, section=section, order=40)
