"""Table 2: eight ABC tuning runs per controller variant, and its report section."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ... import report
from ..common import (
    _fmt,
    _log,
    _write_json,
    abc_run,
    plan_runs,
    tuning_problem,
    write_convergence,
)
from ..handlers import RunSet, register_kind
from ..registry import REGISTRY, ExperimentSpec


def runs(rep, key) -> RunSet:
    """Both variants' runs as one set (the paper variant's longer runs first, then the
    certainty-equivalence ones fill the processes as they free up)."""
    spec = rep.spec(key)
    plans = {variant: _plan(rep, spec, variant) for variant in spec.variants}
    jobs, meta = {}, {}
    for variant, plan in plans.items():
        for k, seed, fp, problem, ckpt, resume in plan["todo"]:
            jobs[variant, k] = (problem, ckpt, resume)
            meta[variant, k] = (seed, fp)

    def finish(job, res):  # saved as each run ends
        variant, k = job
        plans[variant]["runs"][k] = _finish_run(
            plans[variant]["folder"], variant, spec, k, *meta[job], res
        )

    def done():
        return {variant: _summarize(spec, variant, plan) for variant, plan in plans.items()}

    n = spec.n_runs * len(spec.variants)
    return RunSet("table2", abc_run, jobs, finish, done, spec.expected_time_s / n)


def problem(spec: ExperimentSpec, variant: str):
    """Table 2's tuning problem for ``variant`` (``examples/table2.toml`` is the paper
    variant's at the registry's budget): lambda [1] on a linear scale, gamma_a [1] on a log
    scale, in the spec's boxes."""
    (lam_lo, lam_hi), (g_lo, g_hi) = spec.lam_bounds, spec.gamma_bounds
    tune = {"lam": {"low": lam_lo, "high": lam_hi, "scale": "linear"},
            "gamma_a": {"low": g_lo, "high": g_hi, "scale": "log"}}  # fmt: skip
    return tuning_problem(spec, "adaptive-backstepping", tune, settings={"variant": variant})


def _plan(rep, spec: ExperimentSpec, variant: str) -> dict:
    """Variant ``variant``'s saved runs (on resume) and the runs still to do."""
    folder = rep.out / "table2" / variant
    return plan_runs(rep, spec, folder, f"table2[{variant}]", problem(spec, variant),
                     variant=variant)  # fmt: skip


def _summarize(spec: ExperimentSpec, variant: str, plan: dict) -> dict:
    """The variant's summary.json (written last: the variant is complete) and convergence."""
    folder = plan["folder"]
    runs = [plan["runs"][k] for k in sorted(plan["runs"])]
    objs = np.array([r["objective"] for r in runs])
    best = runs[int(np.argmin(objs))]
    summary = {
        "variant": variant,
        "runs": [{k: v for k, v in r.items() if k != "history"} for r in runs],
        "objective_mean": float(objs.mean()),
        "objective_std": float(objs.std(ddof=1)) if objs.size > 1 else 0.0,
        "objective_spread_rel": float((objs.max() - objs.min()) / objs.min()),
        "lam_mean": float(np.mean([r["lam"] for r in runs])),
        "best": {
            "objective": best["objective"],
            "lam": best["lam"],
            "gamma_a": best["gamma_a"],
        },
        "paper": spec.paper_values,
        # the runs' own wall times, added (they may have run side by side in processes)
        "wall_time_s": float(sum(r["wall_time_s"] for r in runs)),
    }
    write_convergence(folder / "convergence.csv", runs)
    _write_json(folder / "summary.json", summary)  # last: the variant is complete
    return summary


def _finish_run(folder: Path, variant: str, spec: ExperimentSpec, k: int, seed, fp: str,
                res: dict) -> dict:  # fmt: skip
    """Save run ``k`` (run<k>.json) and log it; returns the saved record."""
    res = dict(res)
    lam, gamma_a = res.pop("x")
    run = {
        "run": k,
        "fingerprint": fp,
        "seed_entropy": str(seed.entropy),
        "seed_spawn_key": list(seed.spawn_key),
        "objective": res.pop("objective"),
        "lam": lam,
        "gamma_a": gamma_a,
        **res,
    }
    _write_json(folder / f"run{k}.json", run)
    _log(
        f"table2[{variant}] run {k}/{spec.n_runs}: Obj {run['objective']:.6f} at "
        f"lambda {run['lam']:.4f}, gamma_a {run['gamma_a']:.3g} "
        f"({run['nfev']} evaluations, {run['n_failed']} failed, "
        f"{run['wall_time_s']:.1f} s)"
    )
    return run


def section(rep, produced):
    summaries = next(v for k, v in produced.items() if REGISTRY[k].kind == "table2")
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
            f"(relative spread of Obj {spread:.2e}, threshold 1e-3). The runs took "
            f"{s['wall_time_s']:.1f} s in all (their wall times added)."
        )
    body.append("\n" + _findings(rep, spec, summaries, produced))
    return {"title": "Table 2: ABC tuning runs", "body": "\n".join(body), "figures": figures,
            "tables": tables}  # fmt: skip


register_kind("table2", section=section, order=0, independent=runs)


def _findings(rep, spec, summaries, produced) -> str:
    """What Table 2 shows, computed: where ABC lands, and (with the landscape) whether Obj
    falls with lambda and is flat in gamma_a."""
    hi = spec.lam_bounds[1]
    parts = []
    for variant, s in summaries.items():
        at = np.isclose(s["best"]["lam"], hi, rtol=1e-6)
        parts.append(
            f"{variant}: ABC lands {'on the upper bound' if at else 'inside the box, at'} "
            f"lambda = {_fmt(s['best']['lam'])}"
        )
    text = (
        "The paper reports Obj = 2.1368 at lambda = 13.5585, gamma_1 = 1e-10. Here: "
        + "; ".join(parts)
        + "."
    )
    land = next((v for k, v in produced.items() if rep.spec(k).kind == "landscape"), None)
    if land:
        facts = []
        for variant, (_lam, _gam, obj) in land.items():
            ok = np.isfinite(obj)
            falls = all(np.all(np.diff(row[np.isfinite(row)]) < 0) for row in obj)
            cols = [obj[ok[:, j], j] for j in range(obj.shape[1]) if ok[:, j].sum() > 1]
            spread = max(((c.max() - c.min()) / c.min() for c in cols), default=float("nan"))
            trend = "falls monotonically" if falls else "does not fall monotonically"
            facts.append(
                f"{variant}: Obj {trend} with lambda on every gamma_a row of the landscape, "
                f"and varies by at most "
                f"{spread:.2g} (relative) with gamma_a at fixed lambda; "
                f"{int((~ok).sum())} of {obj.size} cells failed or ran past the step budget"
            )
        text += " Landscape: " + "; ".join(facts) + "."
    text += (
        " The objective's scale differs from the paper's because the paper leaves the "
        "constants of Phi, the load coefficients and the friction model undefined (see the "
        f"interpretation table). Candidates past the tuning step budget "
        f"({spec.tuning_max_steps} steps) score +inf; the failed counts are in the table."
    )
    return text
