"""A ledger of the paper's claims, each judged from measured results.

Every claim is a function ``claim(evidence, variant) -> Verdict | None`` of plain numbers
(``None``: the experiments it needs were not run). Nothing here is fixed prose: the
criterion is stated, the numbers are the measured ones, and the verdict follows from them,
so a different result flips the verdict (tests/test_ledger.py does exactly that).

Evidence (all optional; built by :func:`evidence_from` from a reproduction)::

    responses:  {reference: {label: {"success", "ise", "late_max_abs_e1",
                 "total_variation_u", "oscillations", "objective"}}}
    table2:     {variant: {"spread_rel", "lam", "gamma_a", "objective"}}
    bound:      {variant: {"max_late": ||e||^2 for t > 10 s, "bound": the Theorem's}}
    robustness: {reference: {label: {"failure_rate", "q95_objective", "nominal_objective",
                 "q95_late", "nominal_late"}}}
    varying:    {case: {label: {"success", "late_max_abs_e1", "nominal_late"}}}

Labels: ``ABC-BSC (paper)`` / ``ABC-BSC (CE)`` (per variant), ``BSC``, ``SMC``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Verdict", "CLAIMS", "judge", "HOLDS", "PARTLY", "FAILS"]

HOLDS, PARTLY, FAILS = "holds", "partly", "does not hold"
STEPS = ("step:0.2", "step:0.3")
SINES = ("sum-of-sines:0.05", "sine:0.05")


@dataclass(frozen=True)
class Verdict:
    claim: str  # the paper's sentence, shortened
    variant: str
    criterion: str
    verdict: str
    numbers: str


def _abc(variant: str) -> str:
    return "ABC-BSC (paper)" if variant == "paper" else "ABC-BSC (CE)"


def _tally(checks: list[bool]) -> str:
    if not checks:
        return FAILS
    if all(checks):
        return HOLDS
    return PARTLY if any(checks) else FAILS


def _f(v, d=3) -> str:
    return "inf" if v == float("inf") else f"{v:.{d}g}"


def _runs(ev, refs, labels):
    """[(ref, {label: metrics})] for the references where every label was run."""
    out = []
    for ref in refs:
        got = ev.get("responses", {}).get(ref, {})
        if all(lb in got for lb in labels):
            out.append((ref, got))
    return out


def smoother_control(ev, variant):
    abc = _abc(variant)
    runs = _runs(ev, [*STEPS, *SINES], (abc, "SMC", "BSC"))
    if not runs:
        return None
    checks, nums = [], []
    for ref, m in runs:
        tv = {lb: m[lb]["total_variation_u"] for lb in (abc, "SMC", "BSC")}
        checks.append(tv[abc] < tv["SMC"] and tv[abc] < tv["BSC"])
        nums.append(f"{ref}: TV {_f(tv[abc])} vs SMC {_f(tv['SMC'])}, BSC {_f(tv['BSC'])} A")
    return Verdict(
        "(1) ABC-BSC's control is smoother than SMC's and BSC's", variant,
        "TV(u) of ABC-BSC below both, on each reference run", _tally(checks), "; ".join(nums),
    )  # fmt: skip


def smc_smaller_error_but_chatters(ev, variant):
    abc = _abc(variant)
    runs = _runs(ev, STEPS, (abc, "SMC"))
    if not runs:
        return None
    checks, nums = [], []
    for ref, m in runs:
        e_s, e_a = m["SMC"]["late_max_abs_e1"], m[abc]["late_max_abs_e1"]
        tv_s, tv_a = m["SMC"]["total_variation_u"], m[abc]["total_variation_u"]
        checks.append(e_s < e_a and tv_s > 10 * tv_a)
        nums.append(f"{ref}: late max|e1| SMC {_f(e_s)} vs {_f(e_a)} m, TV SMC {_f(tv_s)} vs "
                    f"{_f(tv_a)} A")  # fmt: skip
    return Verdict(
        "(2) SMC has the smaller tracking error but chatters at steady state", variant,
        "on the steps: SMC's late max|e1| below ABC-BSC's and its TV(u) > 10x ABC-BSC's",
        _tally(checks), "; ".join(nums),
    )  # fmt: skip


def step03_better(ev, variant):
    abc = _abc(variant)
    runs = _runs(ev, ("step:0.3",), (abc, "SMC", "BSC"))
    if not runs:
        return None
    m = runs[0][1]
    parts = {
        "tracking (ISE)": "ise", "smoothness (TV(u))": "total_variation_u",
        "transient oscillations (e1 sign changes, t < 5 s)": "oscillations",
    }  # fmt: skip
    checks, nums = [], []
    for what, key in parts.items():
        a, s, b = m[abc][key], m["SMC"][key], m["BSC"][key]
        checks.append(a < s and a < b if key != "oscillations" else a <= s and a <= b)
        nums.append(f"{what}: {_f(a)} vs SMC {_f(s)}, BSC {_f(b)}")
    return Verdict(
        "(3) at r = 0.3 m ABC-BSC tracks better, smoother, with fewer transient oscillations "
        "than SMC and BSC", variant, "each of ISE, TV(u), oscillation count below both (<= "
        "for the count)", _tally(checks), "; ".join(nums),
    )  # fmt: skip


def smc_unstable_on_sines(ev, variant):
    abc = _abc(variant)
    runs = _runs(ev, SINES, (abc, "SMC"))
    if not runs:
        return None
    checks, nums = [], []
    for ref, m in runs:
        s = m["SMC"]
        lost = (not s["success"]) or s["late_max_abs_e1"] > 10 * m[abc]["late_max_abs_e1"]
        checks.append(lost)
        state = "failed" if not s["success"] else "ran"
        nums.append(f"{ref}: SMC {state}, late max|e1| {_f(s['late_max_abs_e1'])} m vs "
                    f"ABC-BSC {_f(m[abc]['late_max_abs_e1'])}")  # fmt: skip
    return Verdict(
        "(4) SMC loses stability on sinusoidal references", variant,
        "SMC's run fails, or its late max|e1| exceeds 10x ABC-BSC's", _tally(checks),
        "; ".join(nums),
    )  # fmt: skip


def sines_better_than_bsc(ev, variant):
    abc = _abc(variant)
    runs = _runs(ev, SINES, (abc, "BSC"))
    if not runs:
        return None
    checks, nums = [], []
    for ref, m in runs:
        a, b = m[abc]["ise"], m["BSC"]["ise"]
        checks.append(m[abc]["success"] and a < b)
        nums.append(f"{ref}: ISE {_f(a)} vs BSC {_f(b)} m^2 s")
    return Verdict(
        "(5) ABC-BSC tracks the sinusoids better than untuned BSC", variant,
        "ISE of ABC-BSC below BSC's on each sinusoidal reference", _tally(checks),
        "; ".join(nums),
    )  # fmt: skip


def table2_agreement(ev, variant):
    t = ev.get("table2", {}).get(variant)
    if t is None:
        return None
    agree = t["spread_rel"] < 1e-3
    at = abs(t["lam"] - 13.5585) < 0.01 and abs(t["gamma_a"] - 1e-10) < 1e-11
    obj = abs(t["objective"] - 2.1368) < 0.01 * 2.1368
    verdict = HOLDS if (agree and at and obj) else (PARTLY if agree else FAILS)
    return Verdict(
        "(6) the 8 ABC runs agree, at lambda 13.5585, gamma 1e-10, Obj 2.1368", variant,
        "spread of Obj < 1e-3 relative (agreement); lambda within 0.01, gamma_a within 1e-11 "
        "and Obj within 1 % of the paper's (location)", verdict,
        f"spread {_f(t['spread_rel'])}; best lambda {t['lam']:.4f}, gamma_a "
        f"{_f(t['gamma_a'])}, Obj {t['objective']:.6g}",
    )  # fmt: skip


def ultimate_bound(ev, variant):
    b = ev.get("bound", {}).get(variant)
    if b is None:
        return None
    return Verdict(
        "(7) the ultimate bound of the Theorem holds", variant,
        "||e||^2 = e1^2 + e2^2 + e3^2 stays below d_max^2/(lambda sigma_min) for t > 10 s "
        "(r = 0.2 m)", HOLDS if b["max_late"] <= b["bound"] else FAILS,
        f"max ||e||^2 {_f(b['max_late'])} vs bound {_f(b['bound'])}",
    )  # fmt: skip


def robust_to_uncertainty(ev, variant):
    abc = _abc(variant)
    rob = ev.get("robustness", {})
    runs = [(ref, m[abc]) for ref, m in rob.items() if abc in m]
    if not runs:
        return None
    checks, nums = [], []
    for ref, r in runs:
        ok = r["failure_rate"] == 0 and r["q95_late"] <= 2 * r["nominal_late"]
        checks.append(ok)
        why = "; ".join(f"{n} x {m}" for m, n in r.get("reasons", {}).items())
        why = f" ({why})" if why else ""
        nums.append(f"{ref}: {100 * r['failure_rate']:.1f} % failed{why}, q95 late max|e1| "
                    f"{_f(r['q95_late'])} vs nominal {_f(r['nominal_late'])} m, q95 Obj "
                    f"{_f(r['q95_objective'])} vs {_f(r['nominal_objective'])}")  # fmt: skip
    return Verdict(
        "(8) robust to parameter uncertainty and disturbance", variant,
        "no scenario fails and the 95 % quantile of late max|e1| stays within 2x the "
        "nominal, on each reference", _tally(checks), "; ".join(nums),
    )  # fmt: skip


def time_varying(ev, variant):
    abc = _abc(variant)
    runs = [(case, m[abc]) for case, m in ev.get("varying", {}).items() if abc in m]
    if not runs:
        return None
    checks, nums = [], []
    for case, r in runs:
        checks.append(r["success"] and r["late_max_abs_e1"] <= 2 * r["nominal_late"])
        tail = "" if r["success"] else " (failed)"
        nums.append(f"{case}: late max|e1| {_f(r['late_max_abs_e1'])} vs constant "
                    f"{_f(r['nominal_late'])} m{tail}")  # fmt: skip
    return Verdict(
        "(9) handles slowly time-varying m(t) and d(t)", variant,
        "each time-varying case runs and its late max|e1| stays within 2x the constant case",
        _tally(checks), "; ".join(nums),
    )  # fmt: skip


CLAIMS: tuple[Callable, ...] = (
    smoother_control, smc_smaller_error_but_chatters, step03_better, smc_unstable_on_sines,
    sines_better_than_bsc, table2_agreement, ultimate_bound, robust_to_uncertainty,
    time_varying,
)  # fmt: skip


def judge(evidence: dict, variants=("paper", "certainty-equivalence")) -> list[Verdict]:
    """Every claim for every variant that the evidence covers."""
    out = []
    for claim in CLAIMS:
        for v in variants:
            verdict = claim(evidence, v)
            if verdict is not None:
                out.append(verdict)
    return out


# ------------------------------------------------------------------ from a reproduction


def oscillations(res, t_max: float = 5.0) -> int:
    """Sign changes of e1 after its first zero crossing, for t < t_max [s] (overshoots)."""
    import numpy as np

    e = res.e1[res.t < t_max]
    s = np.sign(e[np.abs(e) > 1e-6])
    return max(int(np.count_nonzero(np.diff(s))) - 1, 0) if s.size > 1 else 0


def response_metrics(res) -> dict:
    m = res.metrics
    return {
        "success": bool(res.success),
        "ise": m["ise"] if res.success else float("inf"),
        "late_max_abs_e1": m["late_max_abs_e1"] if res.success else float("inf"),
        "total_variation_u": m["total_variation_u"] if res.success else float("inf"),
        "oscillations": oscillations(res),
        "objective": res.objective,
    }


def evidence_from(rep, produced: dict) -> dict:
    """The evidence dict of :func:`judge` from what a reproduction produced."""
    import numpy as np

    from ..references import parse_reference
    from .common import _error_norm_sq, make_plant
    from .common import ultimate_bound as theorem_bound

    ev: dict = {}
    for key, value in produced.items():
        spec = rep.spec(key)
        if spec.kind == "response":
            ev.setdefault("responses", {})[spec.reference] = {
                lb: response_metrics(res) for lb, res in value.items()
            }
            if spec.reference == "step:0.2":
                for variant in spec.variants:
                    res = value.get(_abc(variant))
                    if res is None or not res.success:
                        continue
                    lam = res.settings["gains"][0]
                    e2 = _error_norm_sq(make_plant(spec), res, parse_reference(spec.reference))
                    late = res.t > 10.0
                    ev.setdefault("bound", {})[variant] = {
                        "max_late": float(np.max(e2[late])) if late.any() else float("inf"),
                        "bound": theorem_bound(lam, spec.disturbance),
                    }
        elif spec.kind == "table2":
            for variant, s in value.items():
                ev.setdefault("table2", {})[variant] = {
                    "spread_rel": s["objective_spread_rel"], "lam": s["best"]["lam"],
                    "gamma_a": s["best"]["gamma_a"], "objective": s["best"]["objective"],
                }  # fmt: skip
        elif spec.kind == "robustness":
            for name, part in value.get("evidence", {}).items():
                ev.setdefault(name, {}).update(part)
    return ev


def section(rep, produced: dict) -> dict | None:
    """The report's ledger: one row per claim and variant, and a computed summary."""
    spec_variants = ("paper", "certainty-equivalence")
    verdicts = judge(evidence_from(rep, produced), spec_variants)
    if not verdicts:
        return None
    rows = [[v.claim, v.variant, v.criterion, v.verdict, v.numbers] for v in verdicts]
    tally = []
    for variant in spec_variants:
        mine = [v for v in verdicts if v.variant == variant]
        if mine:
            n = {k: sum(v.verdict == k for v in mine) for k in (HOLDS, PARTLY, FAILS)}
            tally.append(
                f"{variant}: {n[HOLDS]} of {len(mine)} claims hold, {n[PARTLY]} partly, "
                f"{n[FAILS]} do not"
            )
    return {
        "title": "Ledger of the paper's claims, judged from these results",
        "body": (
            "Each claim of the paper is judged by the criterion stated beside it, from the "
            "numbers measured in this reproduction (nothing here is fixed text: different "
            "results give different verdicts). " + "; ".join(tally) + "."
        ),
        "figures": [],
        "tables": [{"caption": "Claims", "header": ["claim", "variant", "criterion",
                                                      "verdict", "measured"], "rows": rows}],
    }  # fmt: skip
