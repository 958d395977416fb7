"""Turn a reproduction's saved results into figures, tables and the report (md + html)."""

from __future__ import annotations

import csv
import math

import numpy as np

from .. import report
from ..io import atomic_path, dumps_strict
from ..references import parse_reference
from .registry import REGISTRY

__all__ = ["build_report", "INTERPRETATIONS"]

COMPARE = (
    ("ise", "ISE [m^2 s]"),
    ("iae", "IAE [m s]"),
    ("late_max_abs_e1", "max|e1|, t>10 s [m]"),
    ("steady_state_e1", "e1(t_f) [m]"),
    ("max_abs_u", "max|u| [A]"),
    ("total_variation_u", "TV(u) [A]"),
    ("objective", "Obj"),
)

# (paper equation, what the paper says, what we do) -- PAPER-SPEC sections 1-7.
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


def _acceleration(plant, x):
    p, ld = plant.params, plant.load
    xi1, xi2, xi3 = x[:, 0], x[:, 1], x[:, 2]
    beta = ld.theta[0] + ld.theta[1] * xi1**2 + ld.theta[2] * xi2**2 + ld.theta[3] * xi3**2
    b = p.damping + ld.friction_offset + ld.friction_amplitude * np.tanh(xi2 / ld.friction_velocity)
    return (p.piston_area * xi3 - b * xi2 - beta * xi1) / p.mass


def _error_norm_sq(plant, res, reference):
    r, r1, r2, _ = reference(res.t)
    a = _acceleration(plant, res.x)
    return (res.x[:, 0] - r) ** 2 + (res.x[:, 1] - r1) ** 2 + (a - r2) ** 2


def _fmt(v, digits=6):
    if isinstance(v, float | np.floating):
        if not math.isfinite(v):
            return "inf" if v > 0 else str(v)
        return f"{v:.{digits}g}"
    return str(v)


def _table2_section(rep, summaries):
    spec = rep.spec("table2")
    paper = spec.paper_values
    tables, figures, body = [], [], []
    for variant, s in summaries.items():
        runs = s["runs"]
        header = ["", *[str(r["run"]) for r in runs], "mean", "rel. spread"]
        objs = [r["objective"] for r in runs]
        rows = [
            ["Obj (ours)", *[_fmt(v) for v in objs], _fmt(s["objective_mean"]),
             _fmt(s["objective_spread_rel"], 3)],
            ["gamma_a (ours)", *[_fmt(r["gamma_a"], 3) for r in runs], "", ""],
            ["lambda (ours)", *[_fmt(r["lam"]) for r in runs], _fmt(s["lam_mean"]), ""],
            ["failed candidates", *[str(r["n_failed"]) for r in runs], "", ""],
        ]  # fmt: skip
        if len(runs) == len(paper.get("objective", [])):
            rows += [
                ["Obj (paper)", *[_fmt(v) for v in paper["objective"]], "", ""],
                ["gamma_1 (paper)", *[_fmt(v, 3) for v in paper["gamma_a"]], "", ""],
                ["lambda (paper)", *[_fmt(v) for v in paper["lam"]], "", ""],
            ]
        tables.append({"caption": f"Table 2, variant '{variant}'", "header": header, "rows": rows})
        conv = rep.out / "table2" / variant / "convergence.csv"
        data = np.loadtxt(conv, delimiter=",", skiprows=1, ndmin=2)
        png = report.plot_convergence(
            [data[:, i] for i in range(1, data.shape[1])],
            rep.out / "table2" / f"convergence_{variant}.png",
            labels=[f"run {r['run']}" for r in runs],
            title=f"ABC best-so-far Obj, variant '{variant}'",
        )
        figures.append((png, f"Convergence of the {len(runs)} ABC runs ({variant})"))
        spread = s["objective_spread_rel"]
        agree = "agree" if spread < 1e-3 else "do NOT agree"
        body.append(
            f"- **{variant}**: {len(runs)} runs of colony {spec.colony_size}, "
            f"{spec.max_cycles} cycles ({runs[0]['nfev']} evaluations each); best Obj "
            f"{_fmt(s['best']['objective'])} at lambda = {_fmt(s['best']['lam'])}, gamma_a = "
            f"{_fmt(s['best']['gamma_a'], 3)}. The runs {agree} with each other "
            f"(relative spread of Obj {spread:.2e}, threshold 1e-3). Wall time "
            f"{s['wall_time_s']:.1f} s."
        )
    body.append(
        "\nThe paper reports Obj = 2.1368 at lambda = 13.5585, gamma_1 = 1e-10. Under this "
        "package's interpretation (PAPER-SPEC), Obj falls monotonically with lambda over "
        "[9, 16] and is flat in gamma_a (the xi3^2 estimate saturates at its box bound in "
        "about a millisecond for every gamma_a), so ABC lands on the upper bound lambda = 16; "
        "the objective scale (0.17-0.37 for the paper variant) differs from the paper's 2.1368 "
        "because the paper leaves the constants of Phi, the load coefficients and the friction "
        "model undefined (see the interpretation table). The landscape below shows why. "
        "Candidates that exceed the tuning step budget (chattering loops near lambda = 12-13 "
        f"for the paper variant, {spec.tuning_max_steps} steps) score +inf; they are never "
        "near the optimum."
    )
    return {"title": "Table 2: ABC tuning runs", "body": "\n".join(body), "figures": figures,
            "tables": tables}  # fmt: skip


def _landscape_section(rep, land, summaries):
    figures = []
    body = []
    for variant, (lam, gam, obj) in land.items():
        pts = []
        if summaries and variant in summaries:
            pts = [(r["lam"], r["gamma_a"]) for r in summaries[variant]["runs"]]
        png = report.plot_landscape(
            lam, gam, obj, rep.out / "landscape" / f"{variant}.png", abc_points=pts,
            paper_point=(13.5585, 1e-10), title=f"Obj over the box, variant '{variant}'",
        )  # fmt: skip
        figures.append((png, f"Obj over (lambda, gamma_a), {variant}; white: ABC results"))
        finite = np.isfinite(obj)
        if finite.any():
            i, j = np.unravel_index(np.nanargmin(np.where(finite, obj, np.nan)), obj.shape)
            cols = finite.any(axis=0)
            masked = np.where(finite, obj, np.nan)[:, cols]
            span = np.nanmax(masked, axis=0) - np.nanmin(masked, axis=0)
            body.append(
                f"- **{variant}**: grid minimum Obj {_fmt(obj[i, j])} at lambda = "
                f"{_fmt(lam[j])}, gamma_a = {_fmt(gam[i], 3)}; largest change of Obj along "
                f"gamma_a at fixed lambda {_fmt(float(np.nanmax(span)), 3)}; "
                f"{int((~finite).sum())} of {obj.size} cells failed or exceeded the step budget."
            )
    return {"title": "Landscape of the objective", "body": "\n".join(body), "figures": figures,
            "tables": []}  # fmt: skip


def _response_sections(rep, produced):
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
        gains_note = "; ".join(
            f"{v}: {rep.tuned_gains(v)[1]} lambda = {_fmt(rep.tuned_gains(v)[0][0])}, "
            f"gamma_a = {_fmt(rep.tuned_gains(v)[0][1], 3)}"
            for v in spec.variants
        )
        body = (
            f"Reference {spec.reference} (m), disturbance d = {spec.disturbance} m/s, "
            f"{spec.plant} plant. ABC-BSC gains — {gains_note}. BSC: lambda = {spec.bsc_lam}, "
            f"gamma_a = {spec.bsc_gamma}. SMC runs through a zero-order hold of "
            f"{spec.smc_sample_period:g} s; the backstepping laws run continuously.\n\n"
            + "\n".join(lines)
        )
        figures = [(png, f"{spec.paper_ref}: {spec.title}")]
        if not bound_done and key == "fig5" and "ABC-BSC (paper)" in results:
            res = results["ABC-BSC (paper)"]
            if res.success:
                from .runner import make_plant, ultimate_bound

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


def _adaptation_section(rep, results):
    from .runner import make_plant

    spec = rep.spec("adaptation")
    plant = make_plant(spec)
    rows, figures = [], []
    for variant in spec.variants:
        series, truth, t = {}, None, None
        for label, res in results.items():
            if not label.startswith(variant + ",") or not res.success:
                continue
            x = res.x
            phi = np.column_stack([np.ones(len(x)), x[:, 0] ** 2, x[:, 1] ** 2, x[:, 2] ** 2])
            series[label.split(", ", 1)[1]] = np.einsum("ij,ij->i", x[:, 3:7], phi)
            truth = phi @ np.array(plant.load.theta)
            t = res.t
        if series:
            png = report.plot_estimates(
                t, series, truth, rep.out / "adaptation" / f"beta_hat_{variant}.png",
                title=f"Stiffness estimate, variant '{variant}'",
            )  # fmt: skip
            figures.append((png, f"beta_hat(t) against the true beta(t), {variant}"))
    for label, res in results.items():
        th = res.x[-1, 3:7] if res.success else [math.nan] * 4
        rows.append([label, _fmt(res.objective), *[_fmt(v, 4) for v in th]])
    header = ["run", "Obj", "theta_hat0(20)", "theta_hat1(20)", "theta_hat2(20)", "theta_hat3(20)"]
    body = (
        "With the paper's single scalar gain, the xi3^2 component of theta_hat "
        "(phi_3 ~ (1e6 Pa)^2) hits its box bound within about a millisecond and the other "
        "components barely move, so Obj is flat in gamma_a. The normalised regressor scales "
        "component i of the rate by (range_i / range_0)^2, which makes the gain isotropic in "
        "box-normalised coordinates. True theta = "
        f"{list(plant.load.theta)}; theta_hat(0) = [12500, 0, 0, 0]."
    )
    return {
        "title": "What adaptation does",
        "body": body,
        "figures": figures,
        "tables": [{"caption": "Final estimates and Obj", "header": header, "rows": rows}],
    }


def _chattering_section(rep, results):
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
    return {"caption": caption, "header": ["experiment", "wall time [s]", "target"], "rows": rows}


def build_report(rep, produced: dict, provenance: dict):
    """Write figures, tables, report.md and report.html into ``rep.out``; return html path."""
    sections = [{
        "title": "What was run",
        "body": (
            f"Reproduction of Ayinde & El-Ferik with package ehss {provenance['version']} "
            f"(git {provenance['git_revision'][:12]}), "
            + ("**quick smoke-test budget** (not the paper's)" if rep.quick else
               "the paper's full budget")
            + f". Experiments: {', '.join(provenance['experiments'])}. Total wall time "
            f"{provenance['wall_time_s'].get('total', float('nan')):.1f} s on this machine. "
            "Recommendation: the *certainty-equivalence* variant is the one that matches the "
            "paper's qualitative claims (a smooth control of a few mA); the *paper* variant, "
            "as printed, saturates the load pressure and draws amperes in the first "
            "milliseconds and chatters for lambda near 12-13."
        ),
        "figures": [], "tables": [_timing_table(rep, provenance)],
    }]  # fmt: skip
    summaries = produced.get("table2")
    if summaries:
        sections.append(_table2_section(rep, summaries))
    if "landscape" in produced:
        sections.append(_landscape_section(rep, produced["landscape"], summaries))
    sections += _response_sections(rep, produced)
    if "adaptation" in produced:
        sections.append(_adaptation_section(rep, produced["adaptation"]))
    if "chattering" in produced:
        sections.append(_chattering_section(rep, produced["chattering"]))
    sections.append({
        "title": "Interpretations of the paper (PAPER-SPEC) behind every difference",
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
