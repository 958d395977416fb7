"""Figures 5-10: responses of every compared controller on one reference."""

from __future__ import annotations

import csv

from ... import report
from ...io import atomic_path
from ...references import parse_reference
from ..common import (
    COMPARE,
    _error_norm_sq,
    _fmt,
    _log,
    make_plant,
    ultimate_bound,
)
from ..handlers import register_kind
from ..registry import REGISTRY


def plan(rep, key) -> list:
    """Every compared controller on the entry's reference: (spec, label, controller)."""
    spec = rep.spec(key)
    return [(spec, label, ctrl) for label, ctrl, _ in rep.controllers(spec)]


def run(rep, key) -> dict:
    results = {}
    for spec, label, ctrl in plan(rep, key):
        res = rep.simulation(spec, label, ctrl)
        results[label] = res
        _log(
            f"{key}: {label} on {spec.reference}: "
            + (f"Obj {res.objective:.6f}" if res.success else f"FAILED ({res.message})")
            + f" ({res.stats['wall_time_s']:.1f} s)"
        )
    return results


def section(rep, produced):
    sections, comparison = [], []
    bound_done = False
    for key in [k for k in REGISTRY if k in produced and REGISTRY[k].kind == "response"]:
        spec = rep.spec(key)
        results = produced[key]
        labels = list(results)
        folder = rep.out / key
        folder.mkdir(parents=True, exist_ok=True)
        ok = [lb for lb in labels if results[lb].success]
        res_ok = [results[lb] for lb in ok]
        report.write_response_csv(res_ok, ok, folder / f"{key}.csv")
        if spec.panel == "control":
            png = report.plot_control_zoom(res_ok, ok, folder / f"{key}.png")
        else:
            png = report.plot_response(res_ok, ok, folder / f"{key}.png", title=spec.title)
        lines = []
        for lb in labels:
            res = results[lb]
            m = res.metrics
            if res.success:
                lines.append(
                    f"- {lb}: Obj {_fmt(res.objective)}, late max|e1| "
                    f"{_fmt(m['late_max_abs_e1'], 3)} m, max|u| {_fmt(m['max_abs_u'], 3)} A, "
                    f"TV(u) {_fmt(m['total_variation_u'], 3)} A, {res.stats['steps']} steps "
                    f"({res.stats['method']}, {res.stats['wall_time_s']:.2f} s)"
                )
            else:
                lines.append(
                    f"- {lb}: **failed** ({res.message} at t = {res.stats['failure_time_s']} s)"
                )
            if key in ("fig5", "fig7", "fig9", "fig10"):
                comparison.append([spec.reference, lb] + [
                    _fmt(m[name], 4) if res.success else "failed" for name, _ in COMPARE
                ])  # fmt: skip
        who = "; ".join(
            f"{lb}: `{c.name}`, "
            + ", ".join(f"{g} = {_fmt(v, 5)}" for g, v in c.gains.as_dict().items())
            + f" ({note}"
            + (f"; ZOH {c.sample_period:g} s" if c.sample_period else "; continuous")
            + ")"
            for lb, c, note in rep.controllers(spec)
        )
        body = (
            f"Reference {spec.reference} (m), disturbance d = {spec.disturbance} m/s, "
            f"{spec.plant} plant. Controllers — {who}.\n\n" + "\n".join(lines)
        )
        figures = [(png, f"{spec.paper_ref}: {spec.title}")]
        if not bound_done and key == "fig5" and "ABC-BSC (paper)" in results:
            res = results["ABC-BSC (paper)"]
            if res.success:
                lam = res.settings["gains"][0]
                bound = ultimate_bound(lam, 0.1)
                enorm = _error_norm_sq(make_plant(spec), res, parse_reference(spec.reference))
                tail = float(enorm[res.t > 0.5 * res.t[-1]].max())
                bpng = report.plot_bound(
                    res.t, enorm, bound, folder / "ultimate_bound.png",
                    title=f"||e||^2 vs the Theorem's bound, lambda = {lam:.4g}",
                )  # fmt: skip
                figures.append(
                    (bpng, "Ultimate bound of the Theorem against the simulated ||e(t)||^2")
                )
                holds = "holds" if tail <= bound else "is VIOLATED"
                body += (
                    f"\n\n**Ultimate bound.** For lambda = {lam:.6g}: d_max^2 / (lambda "
                    f"sigma_min(Phi Phi^T)) = {bound:.4g}; the simulated ||e||^2 over the "
                    f"second half of the run peaks at {tail:.4g}, so the bound {holds}. "
                    "alpha6/lambda^2 = 1/lambda^6 makes sigma_min tiny, so the bound is "
                    "loose by orders of magnitude: true but uninformative."
                )
                bound_done = True
        sections.append({"title": f"{spec.paper_ref}: {spec.title}", "body": body,
                         "figures": figures, "tables": []})  # fmt: skip
    if comparison:
        header = ["reference", "controller", *[h for _, h in COMPARE]]
        with atomic_path(rep.out / "comparison.csv") as tmp, open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            w.writerows(comparison)
        sections.append({
            "title": "Comparison on every reference",
            "body": "Metrics on the 0.01 s grid (ISE, IAE, errors) and over every accepted "
                    "integrator step (max|u|, total variation of u). Also in comparison.csv.",
            "figures": [], "tables": [{"caption": "ABC-BSC vs BSC vs SMC", "header": header,
                                       "rows": comparison}],
        })  # fmt: skip
    return sections


register_kind("response", run=run, section=section, order=10, plan=plan)
