"""Turn a reproduction's saved results into figures, tables and the report (md + html)."""

from __future__ import annotations

from .. import report
from ..io import dumps_strict
from . import ledger
from .handlers import HANDLERS
from .registry import REGISTRY

__all__ = ["build_report", "INTERPRETATIONS"]

# (paper equation, what the paper says, what we do) -- docs/interpretations.md, sections 1-7.
INTERPRETATIONS = (
    ("Table 1", "gamma in s^-1", "gamma in 1/A (gamma|u| must be dimensionless)"),
    (
        "MyEq85",
        "beta = gamma3 xi1^2 + ..., no values",
        "phi = [1, xi1^2, xi2^2, xi3^2], theta* = [12500, 52500, 100, 1e-10]",
    ),
    (
        "MyEq85a",
        "Delta f unspecified",
        "Delta f = 5 + 4 tanh(xi2/0.05) kg/s, |Delta f| <= 9 < F_max",
    ),
    (
        "MyEq87",
        "bounds F_max, F_max^3, F_max",
        "F1 = F_max/m^2, F2 = (2 b0 F_max + F_max^2)/m^2, F3 = S F_max/m^2",
    ),
    ("MyEq99", "g without alpha6 on xi3", "alpha6 on every model term of e3' (sympy-checked)"),
    (
        "MyEq110",
        "v = -(M) - k_o h (one direction)",
        "v = -M^2 h/(M|h| + eps) - k_o h, eps = 1e-4, k_o = 1",
    ),
    (
        "MyEq110",
        "Phi undefined",
        "Phi = |beta_hat w| + A3|xi3| + alpha6 F1 |xi1| beta_hi + A2 d_max delta_beta",
    ),
    (
        "MyEq2ccc",
        "divides by undefined alpha3",
        "divides by alpha6; sqrt argument floored at 0.01 P_d",
    ),
    (
        "MyEq99aaa",
        "drift terms, theta_d law",
        "theta_hat' = gamma_a Proj(h w phi); theta_d = theta_hat/m_t",
    ),
    ("Table 2", "gamma bounds 1e-7 <= gamma <= 1e-10", "gamma_a in [1e-10, 1e-7]"),
    ("Theorem", "alpha1..alpha3 undefined", "(alpha1, alpha2, alpha3) = (alpha4, alpha5, alpha6)"),
    ("Sec. 5", "SMC not given", "s = e3 + 2 w e2 + w^2 e1, w = 40, eta = 50, ZOH 1e-4 s"),
    (
        "(ours)",
        "sqrt(P_d - sign(u) xi3)",
        "C1 laminar transition below 1e3 Pa (Lipschitz at 0); Obj changes < 1e-6",
    ),
    ("(ours)", "Proj a hard switch", "outward rate fades over 1e-6 of the box range (Lipschitz)"),
    (
        "(ours, option)",
        "|g| in M",
        "g_bound='smooth': sqrt(g^2 + 1) removes the chattering (default |g|)",
    ),
)


# Wall-time targets of the reproduction issue (2-core machine, full budget) [s].
TIME_TARGETS_S = {"table2": 60.0, "total": 180.0}


def _timing_table(rep, provenance: dict) -> dict:
    """Measured wall time per experiment [s], beside the target where one is set."""
    rows = []
    for key, sec in provenance["wall_time_s"].items():
        target = TIME_TARGETS_S.get(key)
        if target is None or rep.quick:
            verdict = ""
        else:
            verdict = f"{target:.0f} s: " + (
                "met" if sec <= target else f"missed ({sec / target:.1f}x)"
            )
        rows.append([key, f"{sec:.1f}", verdict])
    caption = "Wall time on this machine" + (
        " (resumed: only what ran this time)" if rep.resume else ""
    )
    for group in provenance.get("side_by_side", []):
        caption += (
            f"; {' and '.join(group)} ran side by side in one pool of processes, each "
            "timed from the pool's start to its last run (the times overlap)"
        )
    return {"caption": caption, "header": ["experiment", "wall time [s]", "target"], "rows": rows}


def build_report(rep, produced: dict, provenance: dict):
    """Write figures, tables, report.md and report.html into ``rep.out``; return html path.

    The ledger's rechecks (:func:`ledger.rechecks`) run here, after the experiments; their
    wall time is a row of the timing table (not in the experiments' total)."""
    checks = None
    if any(REGISTRY[k].kind == "response" for k in produced):
        checks = ledger.rechecks(rep, produced)
        times = {k: v for k, v in provenance["wall_time_s"].items() if k != "total"}
        times["ledger rechecks"] = round(checks["wall_time_s"], 2)
        if "total" in provenance["wall_time_s"]:
            times["total"] = provenance["wall_time_s"]["total"]
        provenance = {**provenance, "wall_time_s": times}
    sections = [{
        "title": "What was run",
        "body": (
            f"Reproduction of Ayinde & El-Ferik with package ehss {provenance['version']} "
            f"(git {provenance['git_revision'][:12]}), "
            + ("**quick smoke-test budget** (not the paper's)" if rep.quick else
               "the paper's full budget")
            + f". Experiments: {', '.join(provenance['experiments'])}. Total wall time "
            f"{provenance['wall_time_s'].get('total', float('nan')):.1f} s on this machine. "
            "What holds of the paper's claims, per variant, is in the ledger at the end."
        ),
        "figures": [], "tables": [_timing_table(rep, provenance)],
    }]  # fmt: skip
    kinds_run = {REGISTRY[k].kind for k in produced}
    for handler in sorted(HANDLERS.values(), key=lambda h: h.order):
        if handler.kind in kinds_run:
            made = handler.section(rep, produced)
            sections += made if isinstance(made, list) else [made]
    ledger_section = ledger.section(rep, produced, checks)
    if ledger_section is not None:
        sections.append(ledger_section)
    sections.append({
        "title": "Interpretations of the paper (docs/interpretations.md) behind every difference",
        "body": "Each row names a gap of the paper and how this package resolves it.",
        "figures": [],
        "tables": [{"caption": "Spec interpretations", "header": ["paper", "says", "we do"],
                    "rows": [list(r) for r in INTERPRETATIONS]}],
    })  # fmt: skip
    prov = dict(provenance)
    specs = {k: s.to_dict() for k, s in rep.specs.items()}
    prov["config"] = dumps_strict(specs, indent=None)[:2000]
    _, html = report.write_report(
        rep.out, "ehss: reproduction of Ayinde & El-Ferik", sections, prov
    )
    return html
