"""Robust tuning: the paper's gains tuned for an uncertain plant and a digital controller.

Two problems, each tuned nominally and robustly (CVaR_0.9 over the robustness
experiment's +-20 % ranges) through ``ehss.tuning`` (the machinery of ``ehss tune``), then
compared out of sample on a fresh, larger scenario set:

- ``gains``: lambda and gamma_a;
- ``gains+k_o+epsilon``: the same with the robust term's k_o and epsilon.

Controller: the certainty-equivalence variant as a digital loop (zero-order hold at
``robust_sample_period`` with the robustness study's sensor noise and encoder). The paper
variant is not tuned here: with that sensor noise it fails at every lambda of the box at
both 1e-4 s and 1e-3 s (the check below records it), so it has nothing to tune.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ...controllers import AdaptiveBackstepping
from ...simulate import simulate_batch
from ...tuning import problem_from_dict, tune
from ..common import _fmt, _log, make_plant, tuning_problem_dict
from ..handlers import register_kind
from ..registry import REGISTRY
from .robustness import SENSORS


def _problem(spec, tuned: dict, robust: bool) -> dict:
    """The Table 2 problem (:func:`~ehss.experiments.common.tuning_problem_dict`) of the
    digital certainty-equivalence loop with the robustness study's sensors, over the
    robustness experiment's scenarios (CVaR_0.9 when ``robust``, else the nominal plant)."""
    settings = {"variant": "certainty-equivalence", "sample_period": spec.robust_sample_period}
    d = tuning_problem_dict(spec, "adaptive-backstepping", tuned, settings=settings)
    d["plant"]["sensors"] = dataclasses.asdict(SENSORS)
    unc = {k: v for k, v in spec.uncertainty.items()}
    unc.update(
        n=spec.n_scenarios,
        seed=spec.seed + 1,
        out_of_sample={"seed": spec.seed + 2, "n": spec.oos_scenarios},
        aggregate={"kind": "cvar", "alpha": 0.9} if robust else {"kind": "nominal"},
    )
    d["uncertainty"] = unc
    return d


def _digital_check(spec) -> dict:
    """Which lambda of the box survive each sample period with the sensor noise."""
    plant = make_plant(spec).replace(sensors=SENSORS)
    lam = np.linspace(*spec.lam_bounds, 8)
    G = np.column_stack([lam, np.full(lam.size, spec.gamma_bounds[0])])
    out = {}
    for variant in ("paper", "certainty-equivalence"):
        for period in spec.digital_periods:
            ctrl = AdaptiveBackstepping(variant=variant, sample_period=period)
            b = simulate_batch(plant, ctrl, spec.reference, G,
                               integrator=spec.integrator())  # fmt: skip
            out[f"{variant} @ {period:g} s"] = {
                "lam": lam.tolist(),
                "ok": b.success.tolist(),
                "objective": [float(v) for v in b.objective],
            }
    return out


def run(rep, key) -> dict:
    spec = rep.spec(key)
    box = {"lam": {"low": spec.lam_bounds[0], "high": spec.lam_bounds[1], "scale": "linear"},
           "gamma_a": {"low": spec.gamma_bounds[0], "high": spec.gamma_bounds[1],
                       "scale": "log"}}  # fmt: skip
    problems = {
        "gains": box,
        "gains+k_o+epsilon": {**box, "k_o": {"low": 0.1, "high": 10.0, "scale": "log"},
                              "epsilon": {"low": 1e-6, "high": 1e-1, "scale": "log"}},
    }  # fmt: skip
    out = {"check": _digital_check(spec), "problems": {}}
    jobs = {}
    for name, tuned in problems.items():
        folder = rep.out / "robust_tuning" / name.replace("+", "_")
        problem = problem_from_dict(_problem(spec, tuned, robust=True), f"registry[{key}]")
        jobs[name] = (problem, folder, rep.resume and (folder / "best.json").exists())
    done = dict(rep.independent_runs("robust-tuning", _tune, jobs))  # in processes by default
    for name in problems:  # in the problems' order, whichever finished first
        out["problems"][name] = done[name]
    return out


def _tune(problem, folder, resume, progress, kw) -> dict:
    """One problem through ``ehss.tuning.tune`` (``Reproduction.independent_runs``); its
    best record, less what the report does not show. ``kw`` (how candidates are evaluated)
    is not used: the problem's own ``[execution]`` (one vectorized batch) decides."""
    best = tune(problem, folder, resume=resume, progress=progress, log=_log)
    keep = ("gains", "objective", "out_of_sample", "nominal_tuned", "wall_time_s")
    return {k: best[k] for k in keep if k in best}


def section(rep, produced):
    key = next(k for k in produced if rep.spec(k).kind == "robust-tuning")
    spec = rep.spec(key)
    value = produced[key]
    rows = []
    for name, p in value["problems"].items():
        cases = (("robust (CVaR 0.9)", p, "tuned"),
                 ("nominal", p.get("nominal_tuned", {}), "nominal-tuned"))  # fmt: skip
        for label, rec, oos_key in cases:
            gains = rec.get("gains", {})
            oos = p.get("out_of_sample", {}).get(oos_key, {})
            at_bound = np.isclose(gains.get("lam", np.nan), spec.lam_bounds[1], rtol=1e-6)
            rows.append([
                name, label, ", ".join(f"{g} = {_fmt(v, 5)}" for g, v in gains.items()),
                "yes" if at_bound else "no", _fmt(oos.get("mean", float("nan")), 4),
                _fmt(oos.get("CVaR_0.9", float("nan")), 4),
                f"{oos.get('n_failed', '?')}/{oos.get('n', '?')}",
            ])  # fmt: skip
    check_rows = []
    for case, c in value["check"].items():
        ok = [f"{lam:.2f}" for lam, good in zip(c["lam"], c["ok"], strict=True) if good]
        check_rows.append([case, ", ".join(ok) or "none"])
    leaves = [r for r in rows if r[3] == "no"]
    tuned_case = value["check"].get(f"certainty-equivalence @ {spec.robust_sample_period:g} s")
    why = ""
    if tuned_case is not None:
        ok = [lam for lam, good in zip(tuned_case["lam"], tuned_case["ok"], strict=True) if good]
        top = max(ok) if ok else None
        if top is not None and top < spec.lam_bounds[1]:
            why = (f" Why: with this sensor noise the loop runs only up to lambda = {top:.2f} "
                   f"of the checked grid (it fails above), so the upper bound is not "
                   "admissible.")  # fmt: skip
        elif top is not None:
            why = " The loop runs up to the upper bound on the checked grid."
    verdict = (
        f"The optimum leaves the lambda = {spec.lam_bounds[1]:g} bound in {len(leaves)} of "
        f"{len(rows)} tunings.{why}"
    )
    paper = REGISTRY["table2"]  # the paper's ABC budget, as Table 2 runs it
    budget = ("the paper's budget" if (spec.colony_size, spec.max_cycles)
              == (paper.colony_size, paper.max_cycles) else "a reduced budget")  # fmt: skip
    return {
        "title": "Robust tuning: uncertain plant, digital controller",
        "body": (
            f"Certainty-equivalence backstepping under a zero-order hold of "
            f"{spec.robust_sample_period:g} s with sensor noise, tuned by ABC (colony "
            f"{spec.colony_size}, {spec.max_cycles} cycles: {budget}) for the nominal "
            f"plant and for CVaR_0.9 over {spec.n_scenarios} Latin-hypercube scenarios, then "
            f"scored on {spec.oos_scenarios} fresh scenarios (another seed). " + verdict
            + " Full per-problem reports: robust_tuning/*/report.html."
        ),
        "figures": [
            (f, f"Out of sample, {f.parent.name}: ECDF of the cost, robust vs nominal tuning")
            for f in sorted((rep.out / "robust_tuning").glob("*/out_of_sample_ecdf.png"))
        ],
        "tables": [
            {"caption": "Tuned gains and their out-of-sample cost",
             "header": ["problem", "tuned for", "gains", "lambda on its upper bound",
                        "out-of-sample mean", "out-of-sample CVaR 0.9", "failed"],
             "rows": rows},
            {"caption": "Digital loops with sensor noise: lambda that run (0.2 m step)",
             "header": ["variant @ sample period", "stable lambda"], "rows": check_rows},
        ],
    }  # fmt: skip


register_kind("robust-tuning", run=run, section=section, order=45)
