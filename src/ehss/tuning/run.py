"""Run a tuning problem: the optimizer, the out-of-sample check and the files of ``ehss tune``.

:func:`solve` runs the problem's optimizer on a list of plants and returns an
``OptimizeResult``; :func:`tune` does everything ``ehss tune`` does and writes DIR:

``best.json``            controller, every gain, its settings, the best cost (``ehss simulate
                         --problem P --gains best.json`` reads it back)
``problem.resolved.json`` the problem with every default filled in (``load_problem`` reads it)
``convergence.csv/.png``  best-so-far cost per cycle (ABC) or generation (DE)
``responses_K.png``       the tuned loop on reference K (nominal plant)
``out_of_sample.csv/.json``, ``out_of_sample_ecdf.png``  (with an ``[uncertainty]`` table)
``report.md``, ``report.html``
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import time
from pathlib import Path

import numpy as np

from ..io import (
    OutputLock,
    atomic_path,
    dumps_strict,
    loads_strict,
    refuse_symlinks,
    write_json_atomic,
)
from ..optimize._backends import _is_dask_client, connect_scheduler
from .problem import TuningProblem, save_problem
from .robust import RobustObjective, make_objective

__all__ = ["solve", "tune", "abc_budget", "controller_with", "oos_costs"]


def _rng(problem: TuningProblem) -> np.random.Generator:
    """Child ``stream`` of ``SeedSequence(seed)``: the registry's Table 2 run k is stream k-1."""
    o = problem.optimizer
    return np.random.default_rng(np.random.SeedSequence(o.seed).spawn(o.stream + 1)[o.stream])


def abc_budget(problem: TuningProblem) -> int:
    """Evaluations the ABC spends at most without scouts: SN + cycles x 2 SN (or max_evals)."""
    o = problem.optimizer
    if o.max_evals is not None:
        return int(o.max_evals)
    return o.n_sources * (1 + 2 * int(o.max_cycles))


def _eval_kwargs(workers, scheduler) -> dict:
    if scheduler:
        return {"workers": scheduler, "vectorized": False}
    if not (isinstance(workers, int) and workers == 1):
        return {"workers": workers, "vectorized": False}
    return {"vectorized": True}


# What DE sees for a failed candidate: finite (scipy needs it) and small enough that the
# spread of the population energies it computes does not overflow.
_DE_FAILED = 1e100


def _de(func, problem: TuningProblem, workers, budget: int | None = None):
    """scipy's differential evolution at the ABC's evaluation budget, log dims in log10."""
    from scipy.optimize import OptimizeResult, differential_evolution

    log = np.array([s == "log" for s in problem.scales])
    lo = np.array([b[0] for b in problem.bounds])
    hi = np.array([b[1] for b in problem.bounds])
    lo_u, hi_u = np.where(log, np.log10(lo), lo), np.where(log, np.log10(hi), hi)
    D = lo.size
    budget = abc_budget(problem) if budget is None else int(budget)
    popsize = max(1, math.ceil(problem.optimizer.n_sources / D))
    n_pop = max(5, popsize * D)  # scipy's population is never below 5
    maxiter = max(0, budget // n_pop - 1)
    best = [math.inf]
    history = []
    nfev = [0]

    def to_x(U):
        return np.where(log[:, None], 10.0**U, U).T  # (S, D)

    def f(U):  # scipy vectorized: U (D, S) -> (S,)
        U = np.asarray(U, dtype=float).reshape(D, -1)
        vals = np.asarray(func(to_x(U)), dtype=float).ravel()
        nfev[0] += vals.size
        best[0] = min(best[0], float(np.min(np.where(np.isfinite(vals), vals, np.inf))))
        return np.where(np.isfinite(vals), vals, _DE_FAILED)

    def cb(*_a, **_k):
        history.append(best[0])

    t0 = time.perf_counter()
    res = differential_evolution(
        f, list(zip(lo_u, hi_u, strict=True)), popsize=popsize, maxiter=maxiter, tol=0.0,
        atol=0.0, polish=False, vectorized=True, updating="deferred", init="latinhypercube",
        rng=_rng(problem), callback=cb,
    )  # fmt: skip
    x = np.where(log, 10.0**res.x, res.x)
    fun = float(res.fun) if res.fun < _DE_FAILED else math.inf
    return OptimizeResult(
        x=x, fun=fun, nfev=nfev[0], nit=int(res.nit), success=bool(np.isfinite(fun)),
        message=str(res.message), history=np.array(history), stop_reason="max_cycles",
        n_failed=0, wall_time=time.perf_counter() - t0,
    )  # fmt: skip


def _abc_kwargs(problem: TuningProblem, workers, scheduler, checkpoint, resume, progress,
                callback=None, abandon=True):  # fmt: skip
    """The keyword arguments of :func:`ehss.optimize.bee_colony` for the problem's ABC."""
    o = problem.optimizer
    return dict(
        colony_size=o.colony, limit=o.limit, max_cycles=o.max_cycles, max_evals=o.max_evals,
        max_time=o.max_time, rng=_rng(problem), updating=o.updating, scale=problem.scales,
        checkpoint=checkpoint, resume=bool(resume and checkpoint and Path(checkpoint).exists()),
        progress=progress, callback=callback, abandon=abandon, **_eval_kwargs(workers, scheduler),
    )  # fmt: skip


def cycle_log(log, every_s: float = 10.0):
    """A bee_colony callback that logs the best cost at most every ``every_s`` seconds (the
    progress of a run whose standard error is not a terminal); it never stops the run."""
    last = [time.perf_counter()]

    def callback(r) -> bool:
        now = time.perf_counter()
        if now - last[0] >= every_s:
            last[0] = now
            log(f"cycle {r.nit}: best cost {r.fun:.6g} after {r.nfev} evaluations")
        return False

    return callback


def solve(problem: TuningProblem, plants, *, workers=1, scheduler=None, checkpoint=None,
          resume=False, progress=False, budget=None, callback=None, abandon=True):  # fmt: skip
    """Minimise the problem's cost over ``plants`` with its optimizer.

    Parameters
    ----------
    problem : TuningProblem
    plants : list of Plant
        Scenarios (the nominal plant alone for a nominal tuning).
    workers : int, map-like or distributed.Client
        ``1``: one vectorized batch per ABC phase; else a process pool, a map or Dask.
    scheduler : str or distributed.Client, optional
        Dask scheduler address or client (overrides ``workers``).
    checkpoint, resume, progress
        As :func:`ehss.optimize.bee_colony` (ABC only).
    budget : int, optional
        Evaluations of differential evolution (default :func:`abc_budget`).
    callback : callable, optional
        ABC only: ``bee_colony``'s per-cycle callback (e.g. :func:`cycle_log`).
    abandon : bool
        ABC only: exact early abandonment (``bee_colony``'s ``abandon``; default True): a
        trial stops once a lower bound of its cost reaches its source's (docs/tuning.md,
        section "Exact early abandonment over scenarios"). The result is the same.

    Returns
    -------
    scipy.optimize.OptimizeResult
        ``x`` (tuned gains in ``problem.names`` order), ``fun`` (+inf if every candidate
        failed), ``nfev``, ``nit``, ``history`` (best after each cycle / generation).
    """
    from ..optimize import bee_colony

    func = make_objective(problem, plants)
    o = problem.optimizer
    if o.method == "differential_evolution":
        w = scheduler or workers
        return _de(func, problem, w, budget)
    t0 = time.perf_counter()
    kw = _abc_kwargs(problem, workers, scheduler, checkpoint, resume, progress, callback,
                     abandon)  # fmt: skip
    res = bee_colony(func, problem.bounds, **kw)
    res.wall_time = time.perf_counter() - t0
    return res


def controller_with(problem: TuningProblem, x):
    """The problem's controller with the tuned gains ``x`` (``problem.names`` order)."""
    G = RobustObjective(problem, [problem.plant]).full_gains(x)[0]
    return problem.controller.with_tunables(G)


def oos_costs(problem: TuningProblem, X, plants) -> np.ndarray:
    """(len(X), len(plants)) per-scenario cost of each gain row on ``plants``."""
    return RobustObjective(problem, plants).scenario_costs(np.atleast_2d(X))


def _scenarios(problem: TuningProblem):
    """(tuning set or None, plants the tuning runs on)."""
    if problem.uncertainty is None:
        return None, [problem.plant]
    sset = problem.uncertainty.sample()
    if problem.aggregate.kind == "nominal":
        return sset, [problem.plant]
    return sset, sset.plants(problem.plant)


def _best_record(problem: TuningProblem, res, label: str) -> dict:
    ctrl = controller_with(problem, res.x)
    settings = ctrl.settings()
    return {
        "controller": problem.controller_name,
        # the gains, and the tuned settings (k_o, epsilon, ...) beside them
        "gains": {
            **ctrl.gains.as_dict(),
            **{n: float(getattr(ctrl, n)) for n in problem.names if n in ctrl.SETTING_SLOTS},
        },  # fmt: skip
        "settings": settings,
        "tuned": list(problem.names),
        "objective": float(res.fun),
        "aggregate": label,
        "optimizer": problem.optimizer.method,
        "nfev": int(res.nfev),
        "nit": int(res.nit),
        "wall_time_s": float(res.wall_time),
        "history": [float(v) for v in res.history],
    }


def _provenance(problem: TuningProblem) -> dict:
    from ..provenance import stamp

    o = problem.optimizer
    return {**stamp(), "problem": problem.source, "optimizer": o.method, "seed": o.seed,
            "stream": o.stream}  # fmt: skip


# Files of one tuning result; a fresh (not resumed) run removes those of an earlier one
# before it writes its problem, best.json first (docs/tuning.md, "Outputs in DIR").
RESULT_FILES = ("best.json", "report.html", "report.md", "convergence.csv", "convergence.png",
                "out_of_sample.csv", "out_of_sample.json", "out_of_sample_ecdf.png",
                "optimizer.ckpt.npz", "optimizer_nominal.ckpt.npz")  # fmt: skip
_STAGE_PREFIX = ".tune-"


def _execution(problem: TuningProblem, workers, scheduler, scheduler_from_problem: bool):
    """(workers, scheduler) of a run, checked. A problem file's ``[execution] scheduler`` is
    used only with ``scheduler_from_problem`` (docs/tuning.md, "The problem file", on Execution)."""
    if scheduler is None and problem.scheduler:
        if not scheduler_from_problem:
            raise ValueError(
                f"{problem.source}: execution.scheduler = {problem.scheduler!r}: a problem file "
                "does not choose where ehss connects (Dask's protocol runs pickled code); "
                f"pass --scheduler {problem.scheduler} or --scheduler-from-problem to use it"
            )
        scheduler = problem.scheduler
    workers = problem.workers if workers is None else workers
    if scheduler is not None and not (isinstance(scheduler, str) and scheduler.strip()
                                      or _is_dask_client(scheduler)):  # fmt: skip
        raise ValueError(f"--scheduler must be an address such as 'tcp://host:8786', got "
                         f"{scheduler!r}")  # fmt: skip
    if not scheduler and not (isinstance(workers, int) and not isinstance(workers, bool)
                              and (workers >= 1 or workers == -1)):  # fmt: skip
        raise ValueError(f"--workers must be an integer >= 1 or -1 (all cores), got {workers!r}")
    return workers, scheduler


def _check_resume(problem: TuningProblem, saved: Path, resolved: dict) -> None:
    """Refuse ``--resume`` into a folder whose ``problem.resolved.json`` is another problem
    (a longer budget may resume) or cannot be read."""
    if not saved.exists():
        return
    try:
        old = loads_strict(saved.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"--resume: {saved} cannot be read ({exc}); use another --out or drop "
                         "--resume") from None  # fmt: skip
    budget = ("max_cycles", "max_evals", "max_time")
    if isinstance(old, dict) and isinstance(old.get("optimizer"), dict):
        old = {**old, "optimizer": {k: v for k, v in old["optimizer"].items()
                                    if k not in budget}}  # fmt: skip
    now = {**resolved, "optimizer": {k: v for k, v in resolved["optimizer"].items()
                                     if k not in budget}}  # fmt: skip
    if old != now:
        raise ValueError(
            f"--resume: {saved} holds another problem than {problem.source}; use another "
            "--out or drop --resume"
        )


def _check_solvers(problem, plants, sset, out: Path, workers, scheduler, resume) -> None:
    """Build (and close, without a run) every optimizer the run will use, so that a bad
    back-end or a checkpoint of another run is refused before the folder changes."""
    from ..optimize.bee_colony import BeeColonySolver

    o = problem.optimizer
    if o.method == "differential_evolution":
        if resume:
            raise ValueError("--resume: differential_evolution keeps no checkpoint; rerun "
                             "without --resume (or use optimizer.method = 'abc')")  # fmt: skip
        if scheduler or workers != 1:
            raise ValueError("differential_evolution evaluates in this process only: use "
                             "--workers 1 and no scheduler (or method 'abc')")  # fmt: skip
        return
    runs = [(plants, "optimizer.ckpt.npz")]
    if sset is not None and problem.aggregate.kind != "nominal":
        runs.append(([problem.plant], "optimizer_nominal.ckpt.npz"))
    for run_plants, name in runs:
        kw = _abc_kwargs(problem, workers, scheduler, out / name, resume, False)
        try:
            solver = BeeColonySolver(make_objective(problem, run_plants), problem.bounds, **kw)
        except ValueError as exc:
            raise ValueError(f"{out / name}: {exc}" if "state" in str(exc) else str(exc)) from None
        solver.close()


def _clear_result(out: Path) -> None:
    """Remove an earlier run's result (best.json first) and stale staging folders."""
    import shutil

    for name in RESULT_FILES:
        with contextlib.suppress(FileNotFoundError):
            (out / name).unlink()
    for png in out.glob("responses_*.png"):
        png.unlink()
    for stage in out.glob(f"{_STAGE_PREFIX}*"):
        shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def _staged(out: Path):
    """A staging folder inside ``out``; on success its files move into ``out``, best.json
    last, so a folder with a best.json holds one whole result; on any failure it goes."""
    import shutil
    import tempfile

    stage = Path(tempfile.mkdtemp(dir=out, prefix=f"{_STAGE_PREFIX}{os.getpid()}-"))
    try:
        yield stage
        names = sorted(p.name for p in stage.iterdir() if p.name != "best.json")
        refuse_symlinks(out, [*names, "best.json"])
        for name in [*names, "best.json"]:
            os.replace(stage / name, out / name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def connected(scheduler, timeout_s: float = 10.0):
    """The one Dask client of a run: a scheduler address is connected here (a one-line
    ValueError naming ``--scheduler`` and the address after ``timeout_s`` seconds, see
    :func:`~ehss.optimize._backends.connect_scheduler`) and closed on exit; a client or
    None passes through."""
    if not isinstance(scheduler, str):
        yield scheduler
        return
    client = connect_scheduler(scheduler, timeout_s)
    try:
        yield client
    finally:
        client.close()


def tune(problem: TuningProblem, out, *, resume=False, workers=None, scheduler=None,
         progress=False, log=print, scheduler_from_problem=False,
         scheduler_timeout=10.0) -> dict:  # fmt: skip
    """Run ``problem`` and write DIR (see the module docstring). The problem is validated
    already; ``workers``/``scheduler`` override the problem's ``[execution]`` (whose
    scheduler is used only with ``scheduler_from_problem``). One tune at a time writes into
    ``out`` (a lock file); every check runs before the folder changes, and the result is
    staged and moved in with best.json last. A scheduler (an address or a
    ``distributed.Client``) serves the whole run; an address that does not answer within
    ``scheduler_timeout`` seconds is a ValueError. Returns the best record (what best.json
    holds)."""
    out = Path(out)
    workers, scheduler = _execution(problem, workers, scheduler, scheduler_from_problem)
    # Connect first: an unreachable scheduler leaves no trace in ``out``.
    with connected(scheduler, scheduler_timeout) as client, OutputLock(out, "tune"):
        return _tune_locked(problem, out, resume, workers, client, progress, log)


def _tune_locked(problem, out, resume, workers, scheduler, progress, log) -> dict:
    resolved = loads_strict(dumps_strict(problem.to_dict()))
    saved = out / "problem.resolved.json"
    refuse_symlinks(out, ["problem.resolved.json", *RESULT_FILES])
    if resume:
        _check_resume(problem, saved, resolved)
    sset, plants = _scenarios(problem)
    _check_solvers(problem, plants, sset, out, workers, scheduler, resume)
    if not resume:
        _clear_result(out)
    else:
        for name in ("best.json", "report.html", "report.md"):
            with contextlib.suppress(FileNotFoundError):
                (out / name).unlink()  # replaced by the resumed run's, best.json first
    save_problem(problem, saved)
    agg = problem.aggregate
    log(
        f"tuning {problem.controller_name} ({', '.join(problem.names)}) with "
        f"{problem.optimizer.method} on {len(plants)} plant(s), aggregate {agg.label()}"
    )
    res = solve(
        problem,
        plants,
        workers=workers,
        scheduler=scheduler,
        checkpoint=out / "optimizer.ckpt.npz",
        resume=resume,
        progress=progress,
        callback=None if progress else cycle_log(log),
    )
    best = _best_record(problem, res, agg.label())
    runs = {"tuned": res}
    nominal_res = None
    if sset is not None and agg.kind != "nominal":
        log("tuning the nominal plant too (same optimizer) for the out-of-sample comparison")
        nominal_res = solve(problem, [problem.plant], workers=workers, scheduler=scheduler,
                            checkpoint=out / "optimizer_nominal.ckpt.npz", resume=resume,
                            progress=progress,
                            callback=None if progress else cycle_log(log))  # fmt: skip
        runs["nominal-tuned"] = nominal_res
        best["nominal_tuned"] = _best_record(problem, nominal_res, "nominal")
    with _staged(out) as stage:
        return _write_result(problem, stage, res, nominal_res, best, runs, sset, len(plants))


def _write_result(problem, out, res, nominal_res, best, runs, sset, n_plants) -> dict:
    """Write every result file of the run into ``out`` (the staging folder)."""
    from ..report import plot_convergence, plot_response, write_report
    from ..simulate import simulate

    # Convergence
    with atomic_path(out / "convergence.csv") as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run", "cycle", "best_cost"])
        for name, r in runs.items():
            for k, v in enumerate(r.history):
                w.writerow([name, k, repr(float(v)) if np.isfinite(v) else ""])
    hist = [np.asarray(r.history, dtype=float) for r in runs.values()]
    ok = all(np.isfinite(h).any() for h in hist)
    figures = []
    if ok:
        plot_convergence(hist, out / "convergence.png", labels=list(runs),
                         title=f"{problem.optimizer.method}: best-so-far cost")  # fmt: skip
        figures.append((out / "convergence.png", "Best-so-far cost per cycle"))
    # Responses on the nominal plant
    ctrls = {"tuned": controller_with(problem, res.x)}
    if nominal_res is not None:
        ctrls["nominal-tuned"] = controller_with(problem, nominal_res.x)
    resp_rows, resp_figs = [], []
    for k, ref in enumerate(problem.references):
        sims = [
            simulate(
                problem.plant,
                c,
                ref.signal,
                objective=problem.objective,
                integrator=problem.integrator,
                refine=5,
            )
            for c in ctrls.values()
        ]
        png = out / f"responses_{k}.png"
        plot_response(sims, list(ctrls), png, title=f"{problem.controller_name}, {ref.r}")
        resp_figs.append((png, f"Nominal plant, r = {ref.r}"))
        for name, s in zip(ctrls, sims, strict=True):
            resp_rows.append([ref.r, name, s.objective, s.metrics["max_abs_u"],
                              s.metrics["peak_pressure_ratio"], s.metrics["late_max_abs_e1"],
                              s.message])  # fmt: skip
    sections = [
        {"title": "Problem and result", "body": _summary_text(problem, best, n_plants),
         "tables": [{"caption": "Tuned gains", "header": ["gain", "low", "high", "scale",
                     "tuned", *(["nominal-tuned"] if nominal_res is not None else [])],
                     "rows": [[g.name, g.low, g.high, g.scale, best["gains"][g.name],
                               *([best["nominal_tuned"]["gains"][g.name]]
                                 if nominal_res is not None else [])]
                              for g in problem.tuned]}]},
        {"title": "Convergence", "figures": figures},
        {"title": "Tuned responses", "figures": resp_figs,
         "tables": [{"caption": "Nominal plant", "header": ["reference", "gains", "Obj",
                     "max |u| [A]", "max |xi3|/P_d", "late max |e1| [m]", "status"],
                     "rows": resp_rows}]},
    ]  # fmt: skip
    # Out of sample
    if sset is not None and problem.oos_seed is not None:
        fresh = sset.fresh(problem.oos_seed, problem.oos_n)
        if not sset.is_disjoint(fresh):  # pragma: no cover - a fresh seed of a random sampler
            raise ValueError("the out-of-sample set shares a scenario with the tuning set")
        X = np.array([res.x] + ([nominal_res.x] if nominal_res is not None else []))
        labels = ["tuned"] + (["nominal-tuned"] if nominal_res is not None else [])
        C = oos_costs(problem, X, fresh.plants(problem.plant))
        oos = _oos_section(problem, out, fresh, C, labels)
        best["out_of_sample"] = oos["summary"]
        sections.append(oos["section"])
    elif sset is not None:
        sections.append({"title": "Out of sample", "body": "The corners sampler has no random "
                         "draw: no out-of-sample set."})  # fmt: skip
    else:
        sections.append(
            {
                "title": "Out of sample",
                "body": "No [uncertainty] table: the "
                "problem is nominal, there is no scenario set to check against.",
            }
        )
    write_json_atomic(out / "best.json", best)
    write_report(out, f"ehss tune: {problem.controller_name}", sections, _provenance(problem))
    return best


def _summary_text(problem, best, n_plants) -> str:
    o = problem.optimizer
    terms = " + ".join(f"{w:g} {n}" for n, w in problem.terms)
    cons = "; ".join(f"{c.metric} <= {c.max:g} ({c.mode})" for c in problem.constraints)
    return (
        f"Controller **{problem.controller_name}**, tuned gains {', '.join(problem.names)}; "
        f"cost per run {terms}{'; constraints ' + cons if cons else ''}; "
        f"{len(problem.references)} reference(s); {n_plants} plant(s), aggregate "
        f"{problem.aggregate.label()}. Optimizer {o.method} (colony {o.colony}, seed {o.seed}, "
        f"stream {o.stream}): best cost {best['objective']:.6g} after {best['nfev']} "
        f"evaluations in {best['wall_time_s']:.1f} s."
    )


def _oos_section(problem, out, fresh, C, labels) -> dict:
    from ..uncertainty.plots import plot_ecdf
    from ..uncertainty.stats import Aggregate

    aggs = {
        "mean": Aggregate("mean"),
        "worst": Aggregate("worst"),
        "CVaR_0.9": Aggregate("cvar", 0.9),
        problem.aggregate.label(): problem.aggregate,
    }
    aggs = {k: a for k, a in aggs.items() if a.kind != "nominal"}  # fmt: skip
    rows, summary = [], {}
    for i, lab in enumerate(labels):
        c = C[i]
        fin = c[np.isfinite(c)]
        vals = {k: a(c) for k, a in aggs.items()}
        summary[lab] = {**vals, "median": float(np.median(fin)) if fin.size else None,
                        "n_failed": int(c.size - fin.size), "n": int(c.size)}  # fmt: skip
        rows.append([lab, *vals.values(), summary[lab]["median"], f"{c.size - fin.size}/{c.size}"])
    with atomic_path(out / "out_of_sample.csv") as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["scenario", *fresh.names, *(f"cost_{lab}" for lab in labels)])
        for j in range(len(fresh)):
            w.writerow([j, *(repr(float(v)) for v in fresh.values[j]),
                        *(repr(float(C[i, j])) if np.isfinite(C[i, j]) else ""
                          for i in range(len(labels)))])  # fmt: skip
    write_json_atomic(
        out / "out_of_sample.json",
        {"seed": fresh.seed, "n": len(fresh), "sampler": fresh.sampler, "summary": summary},
    )
    png = out / "out_of_sample_ecdf.png"
    plot_ecdf({lab: C[i] for i, lab in enumerate(labels)}, xlabel="cost per scenario",
              log=bool((C[np.isfinite(C)] > 0).all()), path=png)  # fmt: skip
    better = ""
    if len(labels) == 2:
        a, b = summary["tuned"], summary["nominal-tuned"]
        key = problem.aggregate.label()
        if a.get(key) is not None and b.get(key) is not None:
            rel = (b[key] - a[key]) / b[key] if b[key] else math.nan
            better = (f" On the fresh set the robustly tuned gains score {key} = {a[key]:.6g} "
                      f"against {b[key]:.6g} for the nominally tuned ones ({100 * rel:+.2f} % "
                      "relative to nominal-tuned).")  # fmt: skip
    body = (f"Fresh {fresh.sampler} set of {len(fresh)} scenarios (seed {fresh.seed}, disjoint "
            f"from the tuning set).{better}")  # fmt: skip
    return {
        "summary": summary,
        "section": {
            "title": "Out of sample",
            "body": body,
            "figures": [(png, "ECDF of the cost per scenario")],
            "tables": [
                {
                    "caption": "Cost over the fresh scenarios",
                    "header": ["gains", *aggs, "median", "failed"],
                    "rows": rows,
                }
            ],
        },
    }
