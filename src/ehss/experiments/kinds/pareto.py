"""Tracking against effort: Pareto fronts of the Table 2 problem (beyond the paper).

The paper's Obj adds two terms, tracking (Gamma1 sum e1^2) and effort (Gamma2 sum u^2), both
sampled on the 10 ms grid. Here the two are objectives of their own, and each front is found
by the multi-objective ABC (:func:`ehss.optimize.mo_bee_colony`, through
:mod:`ehss.tuning.pareto`, the machinery of ``ehss tune`` on a ``kind = "pareto"`` problem)
for ABC-BSC in both readings (``variants``) and for PID and ARC (``tune_controllers``), on the
Table 2 plant, reference, disturbance and horizon, inside each controller's documented gain
box. Effort is read three ways (:data:`EFFORTS`): the sampled sum of Obj, the total variation
of u and the peak current, the last two over every accepted integrator step. The sampled sum
does not see the current spike of the first milliseconds (docs/pareto.md, section "The
pareto experiment"): every front is re-simulated on all three readings, so the table shows
how far the peak current moves along a front that the sampled effort calls almost flat.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ...controllers import REGISTRY as CONTROLLERS
from ...tuning.pareto import (
    PARETO_METRICS,
    ParetoObjective,
    ParetoObjectiveSpec,
    pareto_problem_from_dict,
    plot_front,
    run_pareto_tuning,
)
from ..common import _TUNING_FIELDS, _fmt, _log, _read_json, _write_json, fingerprint
from ..handlers import register_kind

#: The effort readings: the objective beside tracking (``obj_tracking``) in each front.
EFFORTS = ("obj_effort", "total_variation_u", "max_abs_u")


def _cases(spec) -> dict:
    """label -> (registered controller, its settings)."""
    cases = {f"ABC-BSC ({v})": ("adaptive-backstepping", {"variant": v}) for v in spec.variants}
    for name in spec.tune_controllers:
        label = {"pid": "PID", "adaptive-robust": "ARC"}.get(name, name)
        cases[label] = (name, {})
    return cases


def _slug(label: str) -> str:
    """A folder name for a label: ``ABC-BSC (paper)`` -> ``ABC-BSC_paper``."""
    return label.replace(" ", "_").replace("(", "").replace(")", "")


def _problem(spec, name: str, settings: dict, effort: str):
    gt = CONTROLLERS[name].gains_type
    tune = {g: {} for g in gt.NAMES}
    if name == "adaptive-backstepping":
        tune = {
            "lam": {"low": spec.lam_bounds[0], "high": spec.lam_bounds[1]},
            "gamma_a": {"low": spec.gamma_bounds[0], "high": spec.gamma_bounds[1]},
        }
    d = {
        "plant": {"load": spec.plant},
        "disturbance": {"offset": spec.disturbance},
        "references": [{"r": spec.reference, "weight": 1.0}],
        "controller": {"name": name, "settings": settings, "tune": tune},
        "objective": {"kind": "pareto", "t_final": spec.t_final,
                      "objectives": [{"metric": "obj_tracking"}, {"metric": effort}],
                      "integrator": {"method": spec.tuning_method, "rtol": spec.tuning_rtol,
                                     "max_steps": spec.tuning_max_steps,
                                     "max_step_rate": spec.tuning_max_step_rate,
                                     "h_max": spec.tuning_h_max,
                                     "bdf_startup": spec.tuning_bdf_startup,
                                     "atol_scale": list(spec.tuning_atol_scale)}},
        "optimizer": {"colony": spec.colony_size, "max_cycles": spec.max_cycles,
                      "seed": spec.seed},
    }  # fmt: skip
    return pareto_problem_from_dict(d, source=f"pareto[{name}, {effort}]")


def _cross(problem, front: dict) -> dict:
    """The front's points re-simulated on every effort reading: metric -> list."""
    agg = problem.objectives[0].aggregate
    specs = tuple(ParetoObjectiveSpec(m, agg) for m in ("obj_tracking", *EFFORTS))
    every = dataclasses.replace(problem, objectives=specs)
    X = np.array([[p["gains"][g] for g in problem.base.names] for p in front["points"]])
    F = ParetoObjective(every)(X)
    return {m: F[:, k].tolist() for k, m in enumerate(("obj_tracking", *EFFORTS))}


def _one(rep, spec, label: str, name: str, settings: dict, effort: str) -> dict:
    folder = rep.out / "pareto" / _slug(label) / effort
    fp = fingerprint(spec, _TUNING_FIELDS, controller=name, settings=settings, effort=effort)
    saved, why = _read_json(folder / "case.json")
    if rep.resume and why is None and isinstance(saved, dict) and saved.get("fingerprint") == fp:
        return saved
    problem = _problem(spec, name, settings, effort)
    front = run_pareto_tuning(problem, folder, resume=rep.resume, log=_log)
    case = {"fingerprint": fp, "label": label, "controller": name, "settings": settings,
            "effort": effort, "front": front, "cross": _cross(problem, front)}  # fmt: skip
    _write_json(folder / "case.json", case)
    knee = front["points"][front["knee"]]
    _log(f"pareto[{label}, {effort}]: {len(front['points'])} points, knee "
         f"{knee['objectives']} at {knee['gains']} ({front['nfev']} evaluations, "
         f"{front['wall_time_s']:.1f} s)")  # fmt: skip
    return case


def run(rep, key) -> dict:
    spec = rep.spec(key)
    cases = {}
    for label, (name, settings) in _cases(spec).items():
        for effort in EFFORTS:
            cases[label, effort] = _one(rep, spec, label, name, settings, effort)
    summary = {
        f"{label} | {effort}": {
            "points": len(c["front"]["points"]), "knee": c["front"]["points"][c["front"]["knee"]],
            "hypervolume": c["front"]["hypervolume"],
            "reference_point": c["front"]["reference_point"],
            "range": {m: [min(v), max(v)] for m, v in c["cross"].items()},
        }
        for (label, effort), c in cases.items()
    }  # fmt: skip
    _write_json(rep.out / "pareto" / "summary.json", summary)
    return cases


def section(rep, produced):
    cases = next(v for k, v in produced.items() if rep.spec(k).kind == "pareto")
    spec = next(rep.spec(k) for k in produced if rep.spec(k).kind == "pareto")
    labels = list(dict.fromkeys(label for label, _ in cases))
    figures, rows = [], []
    for effort in EFFORTS:
        fronts = {lab: np.array([[p["objectives"][o["label"]] for o in c["front"]["objectives"]]
                                 for p in c["front"]["points"]])
                  for (lab, e), c in cases.items() if e == effort}  # fmt: skip
        png = rep.out / "pareto" / f"fronts_{effort}.png"
        unit = PARETO_METRICS[effort][0]
        plot_front(fronts, ["obj_tracking [1]", f"{effort} [{unit}]"], png,
                   title=f"Tracking against {effort}")  # fmt: skip
        figures.append((png, f"Fronts, tracking against {effort}"))
    # the spike: the fronts tuned on the sampled effort and on the peak current, both read
    # as peak current (re-simulated), one figure per controller
    for lab in labels:
        spike = {f"tuned on {e}": np.column_stack([cases[lab, e]["cross"]["obj_tracking"],
                                                   cases[lab, e]["cross"]["max_abs_u"]])
                 for e in ("obj_effort", "max_abs_u")}  # fmt: skip
        png = rep.out / "pareto" / f"spike_{_slug(lab)}.png"
        plot_front(spike, ["obj_tracking [1]", "max_abs_u [A]"], png,
                   title=f"{lab}: peak current along the fronts")  # fmt: skip
        figures.append((png, f"{lab}: peak current of the points of two fronts (re-simulated)"))
    for (lab, effort), c in cases.items():
        f = c["front"]
        knee = f["points"][f["knee"]]
        rng = {m: (min(v), max(v)) for m, v in c["cross"].items()}
        rows.append([
            lab, effort, len(f["points"]),
            ", ".join(f"{g} = {_fmt(v, 4)}" for g, v in knee["gains"].items()),
            _fmt(knee["objectives"]["obj_tracking"], 4), _fmt(knee["objectives"][effort], 4),
            *(f"{_fmt(rng[m][0], 3)} - {_fmt(rng[m][1], 3)}" for m in EFFORTS),
        ])  # fmt: skip
    return {
        "title": "Beyond the paper: tracking against effort (Pareto fronts)",
        "body": (
            f"Fronts of the Table 2 problem's two terms ({spec.plant} plant, r = "
            f"{spec.reference}, d = {spec.disturbance} m/s, {spec.t_final:g} s), found by the "
            f"multi-objective ABC (colony {spec.colony_size}, {spec.max_cycles} cycles, seed "
            f"{spec.seed}; docs/pareto.md) for each controller, with effort read as the "
            "sampled sum of Obj, the total variation of u and the peak current. Each front is "
            "re-simulated on all three readings: the columns give their range over the front. "
            "The sampled sum misses the first milliseconds' current spike, so along a front "
            "tuned on it the peak current moves far more than its effort objective does."
        ),
        "figures": figures,
        "tables": [{
            "caption": "Fronts (knee point; ranges over the front's points)",
            "header": ["controller", "effort objective", "points", "knee gains",
                       "knee tracking", "knee effort", *(f"{m} range" for m in EFFORTS)],
            "rows": rows,
        }],
    }  # fmt: skip


register_kind("pareto", run=run, section=section, order=6)
