"""Beyond the paper: controllers the paper does not compare (PID, adaptive robust control),
tuned by ABC on the Table 2 problem (same plant, reference, objective, budget and seeds),
so the figures and the comparison table set them against ABC-BSC, BSC and SMC."""

from __future__ import annotations

import numpy as np

from ...controllers import REGISTRY as CONTROLLERS
from ..common import _fmt, _log, _write_json, abc_run, plan_runs, tuning_problem, write_convergence
from ..handlers import RunSet, register_kind


def runs(rep, key) -> RunSet:
    """Every tuned controller's runs as one set."""
    spec = rep.spec(key)
    plans = {name: _plan(rep, spec, name) for name in spec.tune_controllers}
    jobs, fps = {}, {}
    for name, plan in plans.items():
        for k, _seed, fp, problem, ckpt, resume in plan["todo"]:
            jobs[name, k] = (problem, ckpt, resume)
            fps[name, k] = fp

    def finish(job, res):  # saved as each run ends
        name, k = job
        plans[name]["runs"][k] = _finish_run(plans[name], spec, name, k, fps[job], res)

    def done():
        return {name: _summarize(name, plan) for name, plan in plans.items()}

    n = spec.n_runs * max(1, len(spec.tune_controllers))
    return RunSet("beyond", abc_run, jobs, finish, done, spec.expected_time_s / n)


def problem(spec, name: str):
    """The Table 2 problem for registered controller ``name``: every gain tuned inside its
    documented box, on its documented scale."""
    gt = CONTROLLERS[name].gains_type
    tune = {g: {"low": lo, "high": hi, "scale": sc}
            for g, (lo, hi), sc in zip(gt.NAMES, gt.bounds(), gt.SCALES, strict=True)}  # fmt: skip
    return tuning_problem(spec, name, tune)


def _plan(rep, spec, name: str) -> dict:
    """Controller ``name``'s saved runs and the runs still to do."""
    folder = rep.out / "beyond" / name
    return plan_runs(rep, spec, folder, f"beyond[{name}]", problem(spec, name), controller=name)


def _finish_run(plan: dict, spec, name: str, k: int, fp: str, res: dict) -> dict:
    """Save run ``k`` of ``name`` (run<k>.json) and log it; returns the saved record."""
    gt = CONTROLLERS[name].gains_type
    res = dict(res)
    res.pop("nit")
    gains = dict(zip(gt.NAMES, res.pop("x"), strict=True))
    run = {"run": k, "fingerprint": fp, "controller": name, "objective": res.pop("objective"),
           "gains": gains, **res}  # fmt: skip
    _write_json(plan["folder"] / f"run{k}.json", run)
    _log(f"beyond[{name}] run {k}/{spec.n_runs}: Obj {run['objective']:.6f} at "
         f"{run['gains']} ({run['nfev']} evaluations, {run['n_failed']} failed, "
         f"{run['wall_time_s']:.1f} s)")  # fmt: skip
    return run


def _summarize(name: str, plan: dict) -> dict:
    """Controller ``name``'s summary.json and convergence.csv, from all its runs."""
    gt = CONTROLLERS[name].gains_type
    runs = [plan["runs"][k] for k in sorted(plan["runs"])]
    objs = np.array([r["objective"] for r in runs])
    best = runs[int(np.argmin(objs))]
    summary = {
        "controller": name,
        "runs": [{k: v for k, v in r.items() if k != "history"} for r in runs],
        "best": {"objective": best["objective"], "gains": best["gains"]},
        "objective_spread_rel": float((objs.max() - objs.min()) / objs.min()),
        "bounds": dict(zip(gt.NAMES, gt.bounds(), strict=True)),
        # the runs' own wall times (in processes they overlap, and reloaded ones cost none)
        "wall_time_s": float(sum(r["wall_time_s"] for r in runs)),
    }
    write_convergence(plan["folder"] / "convergence.csv", runs)
    _write_json(plan["folder"] / "summary.json", summary)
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


register_kind("beyond", section=section, order=5, independent=runs)
