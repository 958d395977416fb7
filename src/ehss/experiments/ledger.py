"""A ledger of the paper's claims, each judged from measured results.

Every claim is a function ``claim(evidence, variant) -> Verdict | None`` of plain numbers
(``None``: the experiments it needs were not run). Nothing here is fixed prose: the
criterion is stated, the numbers are the measured ones, and the verdict follows from them,
so a different result flips the verdict (tests/test_ledger.py does exactly that).

Evidence (all optional; built by :func:`evidence_from` from a reproduction)::

    responses:  {reference: {label: {"success", "ise", "late_max_abs_e1",
                 "total_variation_u", "oscillations", "objective", and how the run ended:
                 "message", "failure_time_s", "steps", "step_rate", "peak_pressure_ratio"}}}
    table2:     {variant: {"spread_rel", "lam", "gamma_a", "objective",
                 "budget": (runs, colony, cycles)}}
    bound:      {variant: {"max_late": ||e||^2 for t > 10 s, "bound": the Theorem's}}
    robustness: {reference: {label: {"failure_rate", "q95_objective", "nominal_objective",
                 "q95_late", "nominal_late"}}}
    varying:    {case: {label: {"success", "late_max_abs_e1", "nominal_late"}}}
    spool:      {label: {"nominal_objective", "keeps_down_to_hz", "loses_at_hz",
                 "rows": [(bandwidth [Hz], success, objective)]}}
    rechecks:   [{"setting": str, "variant": str | None, "responses": ..., "bound": ...}]

A late metric of ``None`` was not measured (the run ends before the late window, t > 10 s):
the claims that read it are *not judged*, as is a Table 2 run at less than the paper's
budget. ``rechecks`` are the deciding runs repeated under a second numerical setting and at
neighbouring gains of the flat valley (:func:`rechecks`); a claim whose verdict changes
under one of them is *fragile* and counts neither as holding nor as failing
(docs/numerics.md, section 'Chattering').

Labels: ``ABC-BSC (paper)`` / ``ABC-BSC (CE)`` (per variant), ``BSC``, ``SMC``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Verdict", "CLAIMS", "judge", "HOLDS", "PARTLY", "FAILS", "FRAGILE", "NOT_JUDGED",
           "tally"]  # fmt: skip

HOLDS, PARTLY, FAILS = "holds", "partly", "does not hold"
FRAGILE, NOT_JUDGED = "fragile", "not judged at the quick budget"
# The paper's Table 2 budget: (runs, colony, cycles); a smaller one does not test claim (6).
TABLE2_BUDGET = (8, 50, 100)
STEPS = ("step:0.2", "step:0.3")
SINES = ("sum-of-sines:0.05", "sine:0.05")


@dataclass(frozen=True)
class Verdict:
    claim: str  # the paper's sentence, shortened
    variant: str
    criterion: str
    verdict: str
    numbers: str
    # (setting, verdict, numbers) of each recheck that read this claim's evidence
    outcomes: tuple = ()
    as_run: str = ""  # the verdict from the reproduction's own runs (before the rechecks)


def _abc(variant: str) -> str:
    return "ABC-BSC (paper)" if variant == "paper" else "ABC-BSC (CE)"


def _tally(checks: list[bool]) -> str:
    if not checks:
        return FAILS
    if all(checks):
        return HOLDS
    return PARTLY if any(checks) else FAILS


def _f(v, d=3) -> str:
    if v is None:
        return "-"
    return "inf" if v == float("inf") else f"{v:.{d}g}"


def _late_unmeasured(ev, claim: str, variant: str, criterion: str, values) -> Verdict | None:
    """A not-judged verdict where a late value the claim reads is ``None`` (not measured:
    the runs end before the late window), else None."""
    if all(v is not None for v in values):
        return None
    t_late, t_final = ev.get("late_window", (10.0, float("nan")))
    return Verdict(claim, variant, criterion, NOT_JUDGED,
                   f"the runs end at t = {_f(t_final)} s, before the late window t > "
                   f"{_f(t_late)} s: late max|e1| is not measured")  # fmt: skip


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
    claim = "(2) SMC has the smaller tracking error but chatters at steady state"
    criterion = ("on the steps: SMC's late max|e1| below ABC-BSC's and its TV(u) > 10x "
                 "ABC-BSC's")  # fmt: skip
    late = [m[lb]["late_max_abs_e1"] for _, m in runs for lb in (abc, "SMC")]
    skip = _late_unmeasured(ev, claim, variant, criterion, late)
    if skip is not None:
        return skip
    checks, nums = [], []
    for ref, m in runs:
        e_s, e_a = m["SMC"]["late_max_abs_e1"], m[abc]["late_max_abs_e1"]
        tv_s, tv_a = m["SMC"]["total_variation_u"], m[abc]["total_variation_u"]
        checks.append(e_s < e_a and tv_s > 10 * tv_a)
        nums.append(f"{ref}: late max|e1| SMC {_f(e_s)} vs {_f(e_a)} m, TV SMC {_f(tv_s)} vs "
                    f"{_f(tv_a)} A")  # fmt: skip
    return Verdict(claim, variant, criterion, _tally(checks), "; ".join(nums))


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
    claim = "(4) SMC loses stability on sinusoidal references"
    criterion = "SMC's run fails, or its late max|e1| exceeds 10x ABC-BSC's"
    late = [m[lb]["late_max_abs_e1"] for _, m in runs for lb in (abc, "SMC") if m[lb]["success"]]
    skip = _late_unmeasured(ev, claim, variant, criterion, late)
    if skip is not None:
        return skip
    checks, nums = [], []
    for ref, m in runs:
        s = m["SMC"]
        lost = (not s["success"]) or s["late_max_abs_e1"] > 10 * m[abc]["late_max_abs_e1"]
        checks.append(lost)
        state = "failed" if not s["success"] else "ran"
        nums.append(f"{ref}: SMC {state}, late max|e1| {_f(s['late_max_abs_e1'])} m vs "
                    f"ABC-BSC {_f(m[abc]['late_max_abs_e1'])}")  # fmt: skip
    return Verdict(claim, variant, criterion, _tally(checks), "; ".join(nums))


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
    claim = "(6) the 8 ABC runs agree, at lambda 13.5585, gamma 1e-10, Obj 2.1368"
    criterion = ("spread of Obj < 1e-3 relative (agreement); lambda within 0.01, gamma_a "
                 "within 1e-11 and Obj within 1 % of the paper's (location)")  # fmt: skip
    budget = t.get("budget")
    if budget is not None and any(b < p for b, p in zip(budget, TABLE2_BUDGET, strict=True)):
        return Verdict(claim, variant, criterion, NOT_JUDGED,
                       f"Table 2 ran {budget[0]} runs of colony {budget[1]}, {budget[2]} cycles, "
                       f"not the paper's {TABLE2_BUDGET[0]} of colony {TABLE2_BUDGET[1]}, "
                       f"{TABLE2_BUDGET[2]} cycles")  # fmt: skip
    agree = t["spread_rel"] < 1e-3
    at = abs(t["lam"] - 13.5585) < 0.01 and abs(t["gamma_a"] - 1e-10) < 1e-11
    obj = abs(t["objective"] - 2.1368) < 0.01 * 2.1368
    verdict = HOLDS if (agree and at and obj) else (PARTLY if agree else FAILS)
    return Verdict(
        claim, variant, criterion, verdict,
        f"spread {_f(t['spread_rel'])}; best lambda {t['lam']:.4f}, gamma_a "
        f"{_f(t['gamma_a'])}, Obj {t['objective']:.6g}",
    )  # fmt: skip


def ultimate_bound(ev, variant):
    b = ev.get("bound", {}).get(variant)
    if b is None:
        return None
    claim = "(7) the ultimate bound of the Theorem holds"
    criterion = ("||e||^2 = e1^2 + e2^2 + e3^2 stays below d_max^2/(lambda sigma_min) for t > "
                 "10 s (r = 0.2 m)")  # fmt: skip
    skip = _late_unmeasured(ev, claim, variant, criterion, [b["max_late"]])
    if skip is not None:
        return skip
    return Verdict(
        claim,
        variant,
        criterion,
        HOLDS if b["max_late"] <= b["bound"] else FAILS,
        f"max ||e||^2 {_f(b['max_late'])} vs bound {_f(b['bound'])}",
    )


def robust_to_uncertainty(ev, variant):
    abc = _abc(variant)
    rob = ev.get("robustness", {})
    runs = [(ref, m[abc]) for ref, m in rob.items() if abc in m]
    if not runs:
        return None
    claim = "(8) robust to parameter uncertainty and disturbance"
    criterion = ("no scenario fails and the 95 % quantile of late max|e1| stays within 2x the "
                 "nominal, on each reference")  # fmt: skip
    skip = _late_unmeasured(
        ev, claim, variant, criterion, [r[k] for _, r in runs for k in ("q95_late", "nominal_late")]
    )
    if skip is not None:
        return skip
    checks, nums = [], []
    for ref, r in runs:
        ok = r["failure_rate"] == 0 and r["q95_late"] <= 2 * r["nominal_late"]
        checks.append(ok)
        why = "; ".join(f"{n} x {m}" for m, n in r.get("reasons", {}).items())
        why = f" ({why})" if why else ""
        nums.append(f"{ref}: {100 * r['failure_rate']:.1f} % failed{why}, q95 late max|e1| "
                    f"{_f(r['q95_late'])} vs nominal {_f(r['nominal_late'])} m, q95 Obj "
                    f"{_f(r['q95_objective'])} vs {_f(r['nominal_objective'])}")  # fmt: skip
    return Verdict(claim, variant, criterion, _tally(checks), "; ".join(nums))


def time_varying(ev, variant):
    abc = _abc(variant)
    runs = [(case, m[abc]) for case, m in ev.get("varying", {}).items() if abc in m]
    if not runs:
        return None
    claim = "(9) handles slowly time-varying m(t) and d(t)"
    criterion = ("each time-varying case runs and its late max|e1| stays within 2x the "
                 "constant case")  # fmt: skip
    skip = _late_unmeasured(ev, claim, variant, criterion,
                            [r[k] for _, r in runs for k in ("late_max_abs_e1", "nominal_late")
                             if r["success"] or k == "nominal_late"])  # fmt: skip
    if skip is not None:
        return skip
    checks, nums = [], []
    for case, r in runs:
        checks.append(r["success"] and r["late_max_abs_e1"] <= 2 * r["nominal_late"])
        tail = "" if r["success"] else " (failed)"
        nums.append(f"{case}: late max|e1| {_f(r['late_max_abs_e1'])} vs constant "
                    f"{_f(r['nominal_late'])} m{tail}")  # fmt: skip
    return Verdict(claim, variant, criterion, _tally(checks), "; ".join(nums))


def spool_negligible(ev, variant):
    # the real valves' band and the loss factor, as the experiment applies them
    from .kinds.spool_dynamics import LOSS_FACTOR as SPOOL_LOSS
    from .kinds.spool_dynamics import REAL_VALVES_HZ

    abc = _abc(variant)
    s = ev.get("spool", {}).get(abc)
    if s is None:
        return None
    lo, hi = REAL_VALVES_HZ
    claim = "(10) the spool dynamics can be neglected (Assumption 3)"
    criterion = (f"with a second-order spool at every swept bandwidth down to {lo:g} Hz (real "
                 f"servo valves: {lo:g}-{hi:g} Hz) the run does not fail and Obj stays within "
                 f"{SPOOL_LOSS:g}x its value without a spool")  # fmt: skip
    nominal = s["nominal_objective"]

    def kept(down_to):
        rows = [r for r in s["rows"] if r[0] >= down_to]
        return bool(rows) and all(ok and obj <= SPOOL_LOSS * nominal for _, ok, obj in rows)

    verdict = HOLDS if kept(lo) else (PARTLY if kept(hi) else FAILS)
    at = {r[0]: r for r in s["rows"]}
    where = "; ".join(
        f"at {b:g} Hz " + (f"Obj {_f(at[b][2])}" if at[b][1] else "failed")
        for b in (hi, lo) if b in at
    )
    keeps, loses = s["keeps_down_to_hz"], s["loses_at_hz"]
    if loses is None:
        span = "keeps it at every swept bandwidth"
    elif keeps is None:
        span = f"loses {SPOOL_LOSS:g}x already at the highest swept bandwidth, {loses:g} Hz"
    else:
        span = f"keeps it down to {keeps:g} Hz, loses {SPOOL_LOSS:g}x at {loses:g} Hz"
    numbers = f"Obj without spool {_f(nominal)}; {span}; {where}"
    return Verdict(claim, variant, criterion, verdict, numbers)


CLAIMS: tuple[Callable, ...] = (
    smoother_control, smc_smaller_error_but_chatters, step03_better, smc_unstable_on_sines,
    sines_better_than_bsc, table2_agreement, ultimate_bound, robust_to_uncertainty,
    time_varying, spool_negligible,
)  # fmt: skip

# The evidence groups each claim reads: a recheck that repeats none of them leaves the
# claim's verdict as it is and is not listed beside it.
READS = {
    smoother_control: ("responses",), smc_smaller_error_but_chatters: ("responses",),
    step03_better: ("responses",), smc_unstable_on_sines: ("responses",),
    sines_better_than_bsc: ("responses",), ultimate_bound: ("bound",),
    spool_negligible: ("spool",),
}  # fmt: skip


def _merged(ev: dict, recheck: dict) -> dict:
    """``ev`` with the runs a recheck repeated replaced by their repeats (run by run)."""
    out = dict(ev)
    rep = recheck.get("responses", {})
    out["responses"] = {ref: {**runs, **rep.get(ref, {})}
                        for ref, runs in ev.get("responses", {}).items()}  # fmt: skip
    out["bound"] = {**ev.get("bound", {}), **recheck.get("bound", {})}
    out["spool"] = {**ev.get("spool", {}), **recheck.get("spool", {})}
    return out


def _with_rechecks(ev: dict, claim: Callable, variant: str, base: Verdict) -> Verdict:
    """``base`` with the claim's verdict under each recheck of its evidence in
    ``outcomes``; FRAGILE where one of them differs from it."""
    reads = READS.get(claim, ())
    outcomes = []
    for r in ev.get("rechecks", []):
        if r.get("variant") not in (None, variant) or not any(g in r for g in reads):
            continue
        v = claim(_merged(ev, r), variant)
        if v is not None and v.verdict != NOT_JUDGED:
            outcomes.append((r["setting"], v.verdict, v.numbers))
    fragile = any(o[1] != base.verdict for o in outcomes)
    return dataclasses.replace(base, verdict=FRAGILE if fragile else base.verdict,
                               outcomes=tuple(outcomes))  # fmt: skip


def recheck_text(v: Verdict) -> str:
    """The report's column of the rechecks: the settings with the same verdict, or (fragile)
    every outcome side by side with the verdict as run."""
    if not v.outcomes:
        return "-" if v.verdict != NOT_JUDGED else "not rechecked"
    if v.verdict != FRAGILE:
        return "same verdict under: " + "; ".join(o[0] for o in v.outcomes)
    side = " — ".join(f"{s}: **{o}** ({n})" for s, o, n in v.outcomes)
    return f"as run: **{v.as_run}** — {side}"


def judge(evidence: dict, variants=("paper", "certainty-equivalence")) -> list[Verdict]:
    """Every claim for every variant that the evidence covers; a verdict that changes under
    one of the evidence's ``rechecks`` is FRAGILE."""
    out = []
    for claim in CLAIMS:
        for v in variants:
            verdict = claim(evidence, v)
            if verdict is None:
                continue
            if verdict.verdict != NOT_JUDGED:
                checked = _with_rechecks(evidence, claim, v, verdict)
                verdict = dataclasses.replace(checked, as_run=verdict.verdict)
            out.append(verdict)
    return out


def tally(verdicts: list[Verdict]) -> dict:
    """How many verdicts hold, partly, do not, are fragile or not judged (the first three
    exclude the last two)."""
    return {k: sum(v.verdict == k for v in verdicts)
            for k in (HOLDS, PARTLY, FAILS, FRAGILE, NOT_JUDGED)}  # fmt: skip


# ------------------------------------------------------------------ from a reproduction


def oscillations(res, t_max: float = 5.0) -> int:
    """Sign changes of e1 after its first zero crossing, for t < t_max [s] (overshoots)."""
    import numpy as np

    e = res.e1[res.t < t_max]
    s = np.sign(e[np.abs(e) > 1e-6])
    return max(int(np.count_nonzero(np.diff(s))) - 1, 0) if s.size > 1 else 0


def _late_window_empty(objective: dict) -> bool:
    return objective["t_late"] >= objective["t_final"]


def response_metrics(res) -> dict:
    """The claims' numbers of one run; a late max|e1| of None where the run's horizon ends
    before the late window; how it ended (its status message, the time [s] and its step
    rate [steps per s of simulated time], for a failed run)."""
    m = res.metrics
    late = m["late_max_abs_e1"] if res.success else float("inf")
    if _late_window_empty(res.settings["objective"]):
        late = None
    t_end = res.stats.get("failure_time_s") or res.settings["objective"]["t_final"]
    return {
        "success": bool(res.success),
        "ise": m["ise"] if res.success else float("inf"),
        "late_max_abs_e1": late,
        "total_variation_u": m["total_variation_u"] if res.success else float("inf"),
        "oscillations": oscillations(res),
        "objective": res.objective,
        "message": res.message,
        "failure_time_s": res.stats.get("failure_time_s"),
        "steps": int(res.stats["steps"]),
        "step_rate": res.stats["steps"] / t_end if t_end else float("inf"),
        "peak_pressure_ratio": float(m["peak_pressure_ratio"]),
    }


def bound_evidence(spec, res) -> dict:
    """Claim (7)'s numbers of the 0.2 m step run ``res`` of ``spec``: max ||e||^2 for
    t > 10 s (None where the run ends before) and the Theorem's bound [m^2]."""
    import numpy as np

    from ..references import parse_reference
    from .common import _error_norm_sq, make_plant
    from .common import ultimate_bound as theorem_bound

    lam = res.settings["gains"][0]
    e2 = _error_norm_sq(make_plant(spec), res, parse_reference(spec.reference))
    late = res.t > 10.0
    return {"max_late": float(np.max(e2[late])) if late.any() else None,
            "bound": theorem_bound(lam, spec.disturbance)}  # fmt: skip


def evidence_from(rep, produced: dict) -> dict:
    """The evidence dict of :func:`judge` from what a reproduction produced."""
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
                    ev.setdefault("bound", {})[variant] = bound_evidence(spec, res)
        elif spec.kind == "table2":
            for variant, s in value.items():
                ev.setdefault("table2", {})[variant] = {
                    "spread_rel": s["objective_spread_rel"], "lam": s["best"]["lam"],
                    "gamma_a": s["best"]["gamma_a"], "objective": s["best"]["objective"],
                    "budget": (len(s["runs"]), spec.colony_size, spec.max_cycles),
                }  # fmt: skip
        elif spec.kind == "robustness":
            for name, part in value.get("evidence", {}).items():
                ev.setdefault(name, {}).update(_unmeasured_late(rep, spec, part))
        elif spec.kind == "spool-dynamics":
            from .kinds.spool_dynamics import RECHECK_RTOL_FACTOR, evidence

            ev["spool"] = evidence(value, "sweep")
            ev["spool_rechecks"] = [{"setting": f"spool sweep at rtol x {RECHECK_RTOL_FACTOR:g}",
                                     "variant": None, "spool": evidence(value, "recheck")}]
        if spec.kind in ("response", "robustness"):
            objective = rep.objective(spec)
            if objective.t_late >= spec.t_final:
                ev["late_window"] = (objective.t_late, spec.t_final)
    return ev


def _unmeasured_late(rep, spec, part: dict) -> dict:
    """The robustness evidence ``part`` with its late values None where the horizon ends
    before the late window (the study's kernels report 0 there), and +inf where a saved
    copy has null for it (strict JSON has no infinity)."""
    empty = rep.objective(spec).t_late >= spec.t_final
    keys = ("q95_late", "nominal_late", "late_max_abs_e1", "q95_objective", "nominal_objective")

    def value(k, v):
        if k not in keys:
            return v
        if empty and k != "q95_objective" and k != "nominal_objective":
            return None
        return float("inf") if v is None else v

    return {
        name: {label: {k: value(k, v) for k, v in m.items()} for label, m in per.items()}
        for name, per in part.items()
    }


# ------------------------------------------------------------------ rechecks

# The second numerical setting of the deciding runs: the figure runs' Integrator at a 10x
# tighter rtol (1e-8). At 1e-9 the paper variant's chattering run on the sum of sines
# takes more than 6 million SDIRK steps; BDF, the other method at hand, ends it in step-size
# underflow at t = 5.2 s (measured; docs/numerics.md, section 'Chattering').
RECHECK_RTOL_FACTOR = 0.1
# Neighbouring gains per variant inside the flat valley: this many other Table 2 runs (the
# nearest and the farthest from the best in (lambda, log gamma_a), scaled to the box).
N_NEIGHBOURS = 2
# Step budget of a recheck: RECHECK_STEP_FACTOR times the steps of the run it repeats plus
# RECHECK_EXTRA_STEPS, at most the Integrator's default. A rerun past it (a chattering loop)
# gives no outcome. At rtol 1e-8 the paper variant's chattering run on the sum of sines
# takes 1.8x the steps it takes at 1e-7 (4.4 million, about 10 s).
RECHECK_STEP_FACTOR = 4
RECHECK_EXTRA_STEPS = 100_000
# The deciding runs a recheck repeats: the sliding-mode law is a digital loop (zero-order
# hold, fixed steps), which the tolerance does not change, and its gains are not tuned.
RECHECKED = ("ABC-BSC (paper)", "ABC-BSC (CE)", "BSC")
# A failed run that took more steps per second of simulated time than this chattered
# (ExperimentSpec.tuning_max_step_rate, the tuning runs' recogniser).
CHATTER_STEP_RATE = 20000.0


def _recheck_run(spec, controller, integrator, objective) -> dict:
    """One deciding run repeated (no dense output): the claims' numbers of it, and the
    bound's for the 0.2 m step."""
    from ..references import parse_reference
    from ..simulate import simulate
    from .common import make_plant

    res = simulate(make_plant(spec), controller, parse_reference(spec.reference),
                   objective=objective, integrator=integrator)  # fmt: skip
    res.settings["gains"] = list(controller.gains.to_vector())
    out = {"metrics": response_metrics(res), "budget": integrator.max_steps,
           "wall_time_s": res.stats["wall_time_s"]}  # fmt: skip
    if res.success and spec.reference == "step:0.2":
        out["bound"] = bound_evidence(spec, res)
    return out


def _neighbours(rep, produced: dict, spec, variant: str, gains) -> list:
    """(name, (lambda, gamma_a)) of the neighbouring gains of ``variant``: other Table 2
    runs, or (Table 2 not run) gamma_a 1 % and 10 % into the box of ``spec``."""
    import numpy as np

    t2 = next((v for k, v in produced.items() if rep.spec(k).kind == "table2"), None)
    runs = (t2 or {}).get(variant, {}).get("runs", [])
    (l0, l1), (g0, g1) = spec.lam_bounds, spec.gamma_bounds
    if runs:

        def dist(r):
            return float(
                np.hypot(
                    (r["lam"] - gains[0]) / (l1 - l0),
                    np.log(r["gamma_a"] / gains[1]) / np.log(g1 / g0),
                )
            )

        others = sorted((r for r in runs if dist(r) > 0), key=dist)
        picks = [others[0], others[-1]][:N_NEIGHBOURS] if others else []
        picks = list({r["run"]: r for r in picks}.values())
        return [
            (
                f"the gains of Table 2 run {r['run']} (lambda {r['lam']:.6g}, gamma_a "
                f"{r['gamma_a']:.4g})",
                (r["lam"], r["gamma_a"]),
            )
            for r in picks
        ]
    up = gains[1] * 1.1 <= g1
    return [(f"gamma_a {'x' if up else '/'} {f:g} (lambda {gains[0]:.6g}, gamma_a "
             f"{gains[1] * (f if up else 1 / f):.4g})", (gains[0], gains[1] * (f if up else 1 / f)))
            for f in (1.01, 1.1)][:N_NEIGHBOURS]  # fmt: skip


def produced_steps(rep, produced: dict, reference: str, label: str) -> int:
    """Steps of the reproduction's own run of ``label`` on ``reference``."""
    for key, value in produced.items():
        if rep.spec(key).kind == "response" and rep.spec(key).reference == reference:
            if label in value:
                return int(value[label].stats["steps"])
    return 0


def _recheck_jobs(rep, produced: dict) -> tuple[dict, dict]:
    """The rechecks' runs ``{(setting, variant, reference, label): (spec, controller,
    integrator, objective)}`` (the longest first) and ``{setting: variant}``."""
    from ..simulate import Integrator

    base: dict = {}
    for key in produced:
        spec = rep.spec(key)
        if spec.kind != "response" or any(ref == spec.reference for ref, _ in base):
            continue
        for label, ctrl, _ in rep.controllers(spec):
            if label in RECHECKED and label in produced[key]:
                base[spec.reference, label] = (spec, ctrl)
    jobs, settings, cost = {}, {}, {}
    rtol = Integrator.rtol * RECHECK_RTOL_FACTOR
    tight = f"rtol {rtol:g} (the figures' {Integrator.rtol:g})"
    for (ref, label), (spec, ctrl) in base.items():
        steps = produced_steps(rep, produced, ref, label)
        budget = min(RECHECK_STEP_FACTOR * steps + RECHECK_EXTRA_STEPS, Integrator.max_steps)
        objective = rep.objective(spec)
        job = (tight, None, ref, label)
        jobs[job] = (spec, ctrl, Integrator(rtol=rtol, max_steps=budget), objective)
        settings[tight], cost[job] = None, 1.8 * steps
        if label.startswith("ABC-BSC"):
            gains = ctrl.gains.to_vector()
            for name, near in _neighbours(rep, produced, spec, ctrl.variant, gains):
                job = (name, ctrl.variant, ref, label)
                jobs[job] = (spec, ctrl.with_gains(near), Integrator(max_steps=budget),
                             objective)  # fmt: skip
                settings[name], cost[job] = ctrl.variant, steps
    order = sorted(jobs, key=lambda j: -cost[j])
    return {j: jobs[j] for j in order}, settings


def rechecks(rep, produced: dict) -> dict:
    """Repeat the runs that decide the response claims and the bound (:data:`RECHECKED` on
    each reference the figures ran) under the second numerical setting and at the
    neighbouring gains, in ``rep.run_workers`` processes where there are several. Returns
    ``{"rechecks": [...] (the evidence's), "runs": [...], "wall_time_s"}``, also saved as
    ``ledger/rechecks.json``."""
    import time

    from .common import _write_json, in_processes

    t0 = time.perf_counter()
    jobs, settings = _recheck_jobs(rep, produced)
    if rep.run_workers > 1 and len(jobs) > 1:
        done = dict(in_processes(_recheck_run, jobs, rep.run_workers))
    else:
        done = {job: _recheck_run(*args) for job, args in jobs.items()}
    out = {name: {"setting": name, "variant": variant, "responses": {}, "bound": {},
                  "no_outcome": []} for name, variant in settings.items()}  # fmt: skip
    runs = []
    for job in jobs:
        name, _, ref, label = job
        r, entry = done[job], out[name]
        m = r["metrics"]
        runs.append({"setting": name, "reference": ref, "label": label, **m,
                     "budget": r["budget"], "wall_time_s": r["wall_time_s"]})  # fmt: skip
        if m["message"].startswith("step budget"):  # no outcome: the run as reproduced stays
            entry["no_outcome"].append(f"{ref} {label}")
            continue
        entry["responses"].setdefault(ref, {})[label] = m
        if "bound" in r:
            v = "paper" if label == _abc("paper") else "certainty-equivalence"
            entry["bound"][v] = r["bound"]
    for entry in out.values():
        if entry["no_outcome"]:
            entry["setting"] += (f" ({', '.join(entry['no_outcome'])} past its step budget: "
                                 "as reproduced)")  # fmt: skip
    result = {"rechecks": list(out.values()), "runs": runs,
              "wall_time_s": time.perf_counter() - t0}  # fmt: skip
    _write_json(rep.out / "ledger" / "rechecks.json", result)
    return result


def _end_row(ref: str, label: str, run: str, m: dict, again: str) -> list[str]:
    rate, msg = m.get("step_rate", float("nan")), m.get("message", "failed")
    chatter = " (chattering)" if rate > CHATTER_STEP_RATE else ""
    return [ref, label, run, msg, _f(m.get("failure_time_s"), 4), _f(rate) + chatter,
            _f(m.get("peak_pressure_ratio"), 8), again]  # fmt: skip


def run_ends(ev: dict, checks: dict) -> list[list[str]]:
    """Rows of the failed deciding runs, as reproduced and in the rechecks: how each ended
    (pressure limit, step-size underflow, ...), when, its step rate (chattering above
    :data:`CHATTER_STEP_RATE`), its peak |xi3|/P_d, and how the second setting's rerun of
    a reproduced run ended. A recheck past its step budget is not listed (no outcome)."""
    tight = {(r["reference"], r["label"]): r for r in checks.get("runs", [])
             if r["setting"].startswith("rtol")}  # fmt: skip
    rows = []
    for ref, runs in ev.get("responses", {}).items():
        for label, m in runs.items():
            if m["success"] or label not in (*RECHECKED, "SMC"):
                continue
            t = tight.get((ref, label))
            if t is None:
                again = "not rerun (a fixed-step digital loop)" if label == "SMC" else "not rerun"
            elif t["success"]:
                again = "runs to the end"
            else:
                same = t["message"] == m.get("message")
                again = ("the same end" if same else t["message"]) + (
                    f" at t = {_f(t['failure_time_s'], 4)} s")  # fmt: skip
            rows.append(_end_row(ref, label, "as reproduced", m, again))
    for r in checks.get("runs", []):
        if not r["success"] and not r["message"].startswith("step budget"):
            rows.append(_end_row(r["reference"], r["label"], r["setting"], r, "-"))
    return rows


def section(rep, produced: dict, checks: dict | None = None) -> dict | None:
    """The report's ledger: one row per claim and variant (with the rechecks' outcomes),
    the failed deciding runs, and a computed summary. ``checks`` is :func:`rechecks`'s
    result (None: computed here)."""
    spec_variants = ("paper", "certainty-equivalence")
    ev = evidence_from(rep, produced)
    if not ev:
        return None
    if checks is None and ev.get("responses"):
        checks = rechecks(rep, produced)
    ev["rechecks"] = (checks or {}).get("rechecks", []) + ev.pop("spool_rechecks", [])
    verdicts = judge(ev, spec_variants)
    if not verdicts:
        return None
    rows = [[v.claim, v.variant, v.criterion, v.verdict, v.numbers, recheck_text(v)]
            for v in verdicts]  # fmt: skip
    summary = [
        tally_sentence(variant, [v for v in verdicts if v.variant == variant])
        for variant in spec_variants
        if any(v.variant == variant for v in verdicts)
    ]
    tables = [{"caption": "Claims", "header": ["claim", "variant", "criterion", "verdict",
                                               "measured", "under the rechecks"],
               "rows": rows}]  # fmt: skip
    ends = run_ends(ev, checks or {})
    if ends:
        tables.append({"caption": "Failed deciding runs: how each ended",
                       "header": ["reference", "controller", "run", "end", "at t [s]",
                                  "steps per s", "peak |xi3|/P_d", "at the second setting"],
                       "rows": ends})  # fmt: skip
    cost = (checks or {}).get("wall_time_s")
    write_verdicts(rep.out / "ledger" / "verdicts.json", verdicts, spec_variants)
    return {
        "title": "Ledger of the paper's claims, judged from these results",
        "body": (
            "Each claim of the paper is judged by the criterion stated beside it, from the "
            "numbers measured in this reproduction (nothing here is fixed text: different "
            "results give different verdicts). The runs that decide claims (1)-(5) and (7) "
            "are repeated under a second numerical setting and at neighbouring gains of the "
            "flat valley (claim (10): its spool sweep at a tenth of the tolerance); a verdict "
            "that changes under one of them is **fragile** and counts "
            "neither as holding nor as failing. " + "; ".join(summary) + "."
            + (f" The rechecks took {cost:.1f} s ({len(checks['runs'])} runs)." if cost else "")
        ),
        "figures": [],
        "tables": tables,
    }  # fmt: skip


def tally_sentence(variant: str, verdicts: list[Verdict]) -> str:
    """``paper: 3 of 9 claims hold, 3 partly, 3 do not`` (and the fragile and not-judged
    counts, where there are any)."""
    n = tally(verdicts)
    text = (f"{variant}: {n[HOLDS]} of {len(verdicts)} claims hold, {n[PARTLY]} partly, "
            f"{n[FAILS]} do not")  # fmt: skip
    if n[FRAGILE]:
        text += f", {n[FRAGILE]} fragile (counted in neither)"
    if n[NOT_JUDGED]:
        text += f", {n[NOT_JUDGED]} not judged at the quick budget"
    return text


def write_verdicts(path, verdicts: list[Verdict], variants) -> None:
    """``ledger/verdicts.json``: every verdict (with its rechecks' outcomes) and the tally
    per variant (what ``scripts/status_table.py`` reads)."""
    from .common import _write_json

    _write_json(path, {
        "verdicts": [dataclasses.asdict(v) for v in verdicts],
        "tally": {variant: tally([v for v in verdicts if v.variant == variant])
                  for variant in variants if any(v.variant == variant for v in verdicts)},
    })  # fmt: skip
