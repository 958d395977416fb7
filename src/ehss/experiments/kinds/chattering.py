"""The paper variant's chattering (docs/interpretations.md, section 8), its cause (|g| in M)
and the smooth bound."""

from __future__ import annotations

import dataclasses

from ... import report
from ...controllers import AdaptiveBackstepping, BacksteppingGains
from ..common import (
    _fmt,
    _log,
)
from ..handlers import register_kind
from ..registry import REGISTRY


def _cases(rep, key):
    """(reference, lambda, g_bound, spec, label, controller) of every case."""
    spec = rep.spec(key)
    for ref, lam in spec.paper_values["cases"]:
        case = dataclasses.replace(spec, reference=ref)
        for g_bound in ("abs", "smooth", "none"):
            label = f"{ref} lambda={lam:g} M with {g_bound}"
            ctrl = AdaptiveBackstepping(
                gains=BacksteppingGains(lam, 1e-10), g_bound=g_bound, label=label
            )
            yield ref, lam, g_bound, case, label, ctrl


def plan(rep, key) -> list:
    return [(case, label, ctrl) for *_, case, label, ctrl in _cases(rep, key)]


def run(rep, key) -> dict:
    """The chattering cases of docs/interpretations.md, section 8, with |g|, sqrt(g^2 + 1) and
    no g in M."""
    out = {}
    for ref, lam, g_bound, case, label, ctrl in _cases(rep, key):
        res = rep.simulation(case, label, ctrl)
        out[label] = (ref, lam, g_bound, res)
        _log(
            f"chattering: {label}: TV(u) {res.metrics['total_variation_u']:.3g}, "
            f"sum e1^2 {res.metrics['sum_e1_sq']:.6g} ({res.stats['wall_time_s']:.1f} s)"
        )
    return out


def section(rep, produced):
    results = next(v for k, v in produced.items() if REGISTRY[k].kind == "chattering")
    rows, figures = [], []
    by_ref: dict = {}
    for ref, lam, g_bound, res in results.values():
        m = res.metrics
        rows.append([
            ref, _fmt(lam), g_bound,
            _fmt(m["total_variation_u"], 4) if res.success else "failed",
            _fmt(m["sum_e1_sq"], 6), _fmt(m["late_max_abs_e1"], 4), _fmt(m["max_abs_u"], 3),
            _fmt(m["peak_pressure_ratio"], 4), str(res.stats["steps"]),
            f"{res.stats['wall_time_s']:.2f}",
        ])  # fmt: skip
        if res.success:
            by_ref.setdefault(ref, []).append((f"M with {g_bound}", res))
    for ref, items in by_ref.items():
        png = report.plot_response(
            [r for _, r in items], [lb for lb, _ in items],
            rep.out / "chattering" / f"{ref.replace(':', '_')}.png",
            title=f"Paper variant on {ref}: |g| in M vs smooth bound", panels=("error", "control"),
        )  # fmt: skip
        figures.append((png, f"Tracking error and control input on {ref}"))
    header = ["reference", "lambda", "g in M", "TV(u) [A]", "sum e1^2 [m^2]",
              "max|e1|, t>10 s [m]", "max|u| [A]", "max|xi3|/P_d", "steps", "wall [s]"]  # fmt: skip
    body = (
        "**Cause.** g contains a5 e3 and h = a4 e1 + a5 e2 + a6 e3, so g = kappa h + (slow "
        "terms) with kappa = a5 lambda^4 - b0/m (35 047 at lambda = 13.5585, 6 926 at 9). "
        "Through |g|, the robust gain M is a very high-gain function of the fast state h, and "
        "the boundary layer M^2 h/(M|h| + eps) loses its negative slope where g < 0 and "
        "kappa h (M h + 2 eps) > M eps: a Hopf bifurcation of the fast loop. The disturbance d "
        "pushes h into that region (the valve must deliver the flow for xi2 = r' - d), which "
        "is why the chattering needs d, grows with eps and lambda, and is absent in the "
        "certainty-equivalence reading (no |g| in its robust gain). Linearised at the "
        "would-be sliding point on 0.05 sin t, lambda = 13.5585, the fast pair crosses the "
        "imaginary axis at t = 1.5 s (-37 +- 2.7e4j) and is unstable over t = 1.6-4.8 s of "
        "every period, exactly the chattering windows. Smoothing sign(u) in the valve, "
        "dropping |beta_hat w| or a smaller eps do not remove it.\n\n"
        '**Fix (option `g_bound="smooth"`).** M uses sqrt(g^2 + delta^2) >= |g| with delta = '
        '1, so the domination argument still holds; `g_bound="none"` drops g from M (not '
        "covered by the printed proof). The table shows both against the default."
    )
    return {
        "title": "Chattering of the paper variant: cause and fix",
        "body": body,
        "figures": figures,
        "tables": [{"caption": "Chattering cases", "header": header, "rows": rows}],
    }


register_kind("chattering", run=run, section=section, order=30, plan=plan)
