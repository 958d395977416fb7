"""What adaptation does: the paper's scalar gain vs the normalised regressor."""

from __future__ import annotations

import math

import numpy as np

from ... import report
from ...controllers import AdaptiveBackstepping, BacksteppingGains
from ..common import (
    _fmt,
    _log,
    make_plant,
)
from ..handlers import register_kind
from ..registry import REGISTRY


def plan(rep, key) -> list:
    """The tuned law of each variant with both regressors at both ends of the gamma_a box:
    (spec, label, controller)."""
    spec = rep.spec(key)
    items = []
    for variant in spec.variants:
        gains, _ = rep.tuned_gains(variant)
        for regressor in ("raw", "normalised"):
            for gamma in spec.gamma_bounds:
                label = f"{variant}, {regressor}, gamma_a={gamma:.0e}"
                ctrl = AdaptiveBackstepping(
                    gains=BacksteppingGains(gains[0], gamma), variant=variant,
                    regressor=regressor, label=label,
                )  # fmt: skip
                items.append((spec, label, ctrl))
    return items


def run(rep, key) -> dict:
    """The tuned law with the paper's scalar gain vs the normalised regressor."""
    out = {}
    for spec, label, ctrl in plan(rep, key):
        out[label] = res = rep.simulation(spec, label, ctrl)
        _log(
            f"adaptation: {label}: "
            + (f"Obj {res.objective:.6f}" if res.success else f"FAILED ({res.message})")
        )
    return out


def section(rep, produced):
    results = next(v for k, v in produced.items() if REGISTRY[k].kind == "adaptation")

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
        _findings(results) + " The normalised regressor scales component i of the rate by "
        "(range_i / range_0)^2, which makes the gain isotropic in box-normalised coordinates. "
        f"True theta = {list(plant.load.theta)}; theta_hat(0) = [12500, 0, 0, 0]."
    )
    return {
        "title": "What adaptation does",
        "body": body,
        "figures": figures,
        "tables": [{"caption": "Final estimates and Obj", "header": header, "rows": rows}],
    }


register_kind("adaptation", run=run, section=section, order=20, plan=plan)


def _findings(results) -> str:
    """Per run of the paper's scalar gain: when theta_hat3 (the xi3^2 component) first
    reaches its box bound, and how far the other components move (share of their box)."""
    from ...controllers import AdaptiveBackstepping

    box = AdaptiveBackstepping()
    lo, hi = np.array(box.theta_min), np.array(box.theta_max)
    parts = []
    for label, res in results.items():
        if ", raw," not in label or not res.success:
            continue
        th = res.x[:, 3:7]
        at = np.nonzero(th[:, 3] >= hi[3] * (1 - 1e-6))[0]
        when = (
            f"reaches its bound at t = {res.t[at[0]]:.3g} s"
            if at.size
            else "never reaches its bound"
        )
        moved = np.max(np.abs(th[:, :3] - th[0, :3]) / (hi[:3] - lo[:3]))
        parts.append(f"{label}: theta_hat3 {when}; the others move by at most "
                     f"{100 * moved:.2g} % of their box")  # fmt: skip
    return ("With the paper's single scalar gain (raw regressor): " + "; ".join(parts) + "."
            if parts else "")  # fmt: skip
