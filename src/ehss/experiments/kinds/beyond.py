"""Beyond the paper: controllers the paper does not compare (PID, adaptive robust control),
tuned by ABC on the Table 2 problem (same plant, reference, objective, budget and seeds),
so the figures and the comparison table set them against ABC-BSC, BSC and SMC."""

from __future__ import annotations

import time

import numpy as np

from ...controllers import REGISTRY as CONTROLLERS
from ...controllers import controller_from_name
from ...optimize import bee_colony
from ...references import parse_reference
from ...tuning import ClosedLoopObjective
from ..common import (
    _TUNING_FIELDS,
    _fmt,
    _log,
    _write_json,
    fingerprint,
    make_plant,
    reload_run,
    write_convergence,
)
from ..handlers import register_kind
from .table2 import _checkpoint_for


def run(rep, key) -> dict:
    spec = rep.spec(key)
    return {name: _tune(rep, spec, name) for name in spec.tune_controllers}


def _tune(rep, spec, name: str) -> dict:
    cls = CONTROLLERS[name]
    gt = cls.gains_type
    folder = rep.out / "beyond" / name
    folder.mkdir(parents=True, exist_ok=True)
    func = ClosedLoopObjective(
        make_plant(spec), controller_from_name(name), parse_reference(spec.reference),
        objective=rep.objective(spec),
        integrator=spec.integrator(),
    )  # fmt: skip
    runs = []
    t0 = time.perf_counter()
    for k, seed in enumerate(np.random.SeedSequence(spec.seed).spawn(spec.n_runs), start=1):
        done = folder / f"run{k}.json"
        label = f"beyond[{name}] run {k}/{spec.n_runs}"
        fp = fingerprint(spec, _TUNING_FIELDS, controller=name, run=k)
        saved = reload_run(rep, done, fp, label)
        if saved is not None:
            runs.append(saved)
            continue
        ckpt = _checkpoint_for(rep, folder / f"run{k}.ckpt.npz", fp, label)
        tr = time.perf_counter()
        res = bee_colony(
            func, gt.bounds(), colony_size=spec.colony_size, max_cycles=spec.max_cycles,
            rng=np.random.default_rng(seed), updating=spec.updating, scale=gt.SCALES,
            checkpoint=ckpt, resume=rep.resume and ckpt.exists(), progress=rep.progress,
            **rep.eval_kwargs(),
        )  # fmt: skip
        run = {
            "run": k, "fingerprint": fp, "controller": name,
            "objective": float(res.fun),
            "gains": dict(zip(gt.NAMES, (float(v) for v in res.x), strict=True)),
            "nfev": int(res.nfev), "n_failed": int(res.n_failed),
            "n_abandoned": int(res.n_abandoned), "n_cached": int(res.n_cached),
            "stop_reason": str(res.stop_reason),
            "history": [float(v) for v in res.history],
            "wall_time_s": time.perf_counter() - tr,
        }  # fmt: skip
        _write_json(done, run)
        runs.append(run)
        _log(f"{label}: Obj {run['objective']:.6f} at {run['gains']} ({run['nfev']} "
             f"evaluations, {run['n_failed']} failed, {run['wall_time_s']:.1f} s)")  # fmt: skip
    objs = np.array([r["objective"] for r in runs])
    best = runs[int(np.argmin(objs))]
    summary = {
        "controller": name,
        "runs": [{k: v for k, v in r.items() if k != "history"} for r in runs],
        "best": {"objective": best["objective"], "gains": best["gains"]},
        "objective_spread_rel": float((objs.max() - objs.min()) / objs.min()),
        "bounds": dict(zip(gt.NAMES, gt.bounds(), strict=True)),
        "wall_time_s": time.perf_counter() - t0,
    }
    write_convergence(folder / "convergence.csv", runs)
    _write_json(folder / "summary.json", summary)
    return summary


def section(rep, produced):
    from ... import report

    summaries = next(v for k, v in produced.items() if rep.spec(k).kind == "beyond")
    spec = next(rep.spec(k) for k in produced if rep.spec(k).kind == "beyond")
    rows, curves = [], {}
    for name, s in summaries.items():
        gt = CONTROLLERS[name].gains_type
        at_bound = [
            g for g, (lo, hi) in zip(gt.NAMES, gt.bounds(), strict=True)
            if np.isclose(s["best"]["gains"][g], lo, rtol=1e-6)
            or np.isclose(s["best"]["gains"][g], hi, rtol=1e-6)
        ]  # fmt: skip
        rows.append([
            name, _fmt(s["best"]["objective"]),
            ", ".join(f"{g} = {_fmt(v, 5)}" for g, v in s["best"]["gains"].items()),
            ", ".join(at_bound) or "none",
            f"{s['objective_spread_rel']:.2g}", f"{s['wall_time_s']:.0f}",
        ])  # fmt: skip
        data = np.loadtxt(rep.out / "beyond" / name / "convergence.csv", delimiter=",",
                          skiprows=1, ndmin=2)  # fmt: skip
        curves[name] = data[:, 1:].min(axis=1)
    png = rep.out / "beyond" / "convergence.png"
    report.plot_convergence(list(curves.values()), png, labels=list(curves),
                            title="ABC convergence (best of the runs)")  # fmt: skip
    return {
        "title": "Beyond the paper: PID and adaptive robust control, tuned by ABC",
        "body": (
            f"Each controller tuned by {spec.n_runs} ABC runs (colony {spec.colony_size}, "
            f"{spec.max_cycles} cycles, seed {spec.seed}) on the Table 2 problem: "
            f"{spec.plant} plant, r = {spec.reference}, d = {spec.disturbance} m/s, Obj over "
            f"{spec.t_final:g} s, inside each controller's documented gain box. Their "
            "responses are in the figures and the comparison table below."
        ),
        "figures": [(png, "Best Obj per cycle")],
        "tables": [{
            "caption": "Tuned gains",
            "header": ["controller", "Obj", "best gains", "gains on a bound",
                       "spread of the runs (rel.)", "wall [s]"],
            "rows": rows,
        }],
    }  # fmt: skip


register_kind("beyond", run=run, section=section, order=5)
