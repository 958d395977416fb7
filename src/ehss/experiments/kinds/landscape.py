"""Obj over the (lambda, gamma_a) box (not in the paper)."""

from __future__ import annotations

import numpy as np

from ... import report
from ...controllers import AdaptiveBackstepping
from ...io import atomic_path
from ...references import parse_reference
from ...simulate import simulate_batch
from ..common import (
    _GRID_FIELDS,
    _fmt,
    _log,
    _read_json,
    _write_json,
    fingerprint,
    make_plant,
)
from ..handlers import register_kind
from ..registry import REGISTRY


def run(rep, key) -> dict:
    spec = rep.spec(key)
    lam = np.linspace(*spec.lam_bounds, spec.grid_lam)
    gam = np.geomspace(*spec.gamma_bounds, spec.grid_gamma)
    L, G = np.meshgrid(lam, gam)
    out = {}
    for variant in spec.variants:
        path = rep.out / "landscape" / f"{variant}.csv"
        side = path.with_suffix(".json")
        fp = fingerprint(spec, _GRID_FIELDS, variant=variant)
        if rep.resume and path.exists():
            saved, why = _read_json(side)
            if why is None and (not isinstance(saved, dict) or saved.get("fingerprint") != fp):
                why = "computed for another configuration (fingerprint differs)"
            if why is None:
                try:
                    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
                    out[variant] = (lam, gam, data[:, 2].reshape(G.shape))
                    continue
                except ValueError as exc:
                    why = f"unreadable: {exc}"
            _log(f"landscape[{variant}]: {path} is not reusable ({why}); computing it again")
        res = simulate_batch(
            make_plant(spec), AdaptiveBackstepping(variant=variant),
            parse_reference(spec.reference), np.column_stack([L.ravel(), G.ravel()]),
            objective=rep.objective(spec),
            integrator=spec.integrator(),
        )  # fmt: skip
        obj = res.objective.reshape(G.shape)
        with atomic_path(path) as tmp:
            np.savetxt(
                tmp, np.column_stack([L.ravel(), G.ravel(), res.objective, res.status]),
                delimiter=",", header="lam,gamma_a,objective,status", comments="",
            )  # fmt: skip
        _write_json(side, {"fingerprint": fp, "csv": path.name})
        out[variant] = (lam, gam, obj)
        _log(
            f"landscape[{variant}]: {obj.size} cells in {res.wall_time:.1f} s, "
            f"{int((~np.isfinite(obj)).sum())} failed or over the step budget"
        )
    return out


def section(rep, produced):
    land = next(v for k, v in produced.items() if REGISTRY[k].kind == "landscape")
    summaries = next((v for k, v in produced.items() if REGISTRY[k].kind == "table2"), None)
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


register_kind("landscape", run=run, section=section, order=90)
