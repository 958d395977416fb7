"""Multi-objective tuning: ``[objective] kind = "pareto"`` problems and their fronts.

A Pareto problem is a tuning problem (:mod:`ehss.tuning.problem`) whose ``[objective]`` table
says ``kind = "pareto"`` and lists 2 or 3 objectives instead of ``[objective.terms]``::

    [objective]
    kind = "pareto"
    t_final = 20.0
    reference_point = [5.0, 40.0]     # optional, in the objectives' units
    [[objective.objectives]]
    metric = "obj_tracking"           # one of PARETO_METRICS
    [[objective.objectives]]
    metric = "total_variation_u"
    aggregate = "cvar"                # nominal | mean | worst | cvar (alpha) | mean+kstd (k);
    alpha = 0.9                       # default: the [uncertainty] aggregate, else nominal

``[optimizer] method`` is ``"moabc"`` (:func:`ehss.optimize.mo_bee_colony`, the default) or
``"nsga2"`` (pymoo's NSGA-II at the same budget, ``pip install 'ehss[pareto]'``), with
``archive`` (the size of the front kept, default the colony). The constraints
(``[[objective.constraint]]``), plant, references, controller, uncertainty and execution
tables are those of a scalar problem. Schema and outputs: docs/pareto.md.

Per run (one gain row, one reference, one plant) each objective is the metric of the
kernels' metric vector (:data:`ehss.objective.METRICS`); the references combine by their
weights (a weighted sum for the integral metrics, the largest weighted value for the peak
ones), a penalty constraint adds ``weight * excess`` to every objective, and a failed run
or a violated ``reject`` constraint scores +inf in every objective. Each objective is then
reduced over the scenarios by its own aggregate.
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import json
import math
import time
from collections.abc import Mapping
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..io import atomic_path, dumps_strict, write_json_atomic
from ..objective import METRIC_INDEX
from ..optimize.pareto import ReferencePointError, hypervolume, knee_point
from .problem import TuningProblem, problem_from_dict, read_problem_file
from .robust import TunedGains, run_costs

__all__ = [
    "PARETO_METRICS",
    "ParetoProblemError",
    "ParetoObjectiveSpec",
    "ParetoProblem",
    "ParetoObjective",
    "is_pareto_file",
    "load_pareto_problem",
    "pareto_problem_from_dict",
    "solve_pareto",
    "run_pareto_tuning",
    "read_front",
    "gains_from_front",
    "check_front",
    "simulate_front_point",
    "tune_command",
    "plot_front",
    "ReferencePointError",
]

#: Metrics a Pareto objective may use: name -> (unit, how references combine, description).
PARETO_METRICS = {
    "obj": ("m^2 + A^2", "sum", "the paper's Obj (Gamma1 sum e1^2 + Gamma2 sum u^2)"),
    "obj_tracking": ("1", "sum", "Obj's tracking term Gamma1 sum e1^2 on the sample grid"),
    "obj_effort": ("1", "sum", "Obj's effort term Gamma2 sum u^2 on the sample grid"),
    "ise": ("m^2 s", "sum", "integral of e1^2"),
    "iae": ("m s", "sum", "integral of |e1|"),
    "late_max_abs_e1": ("m", "max", "max |e1| over t > t_late"),
    "total_variation_u": ("A", "sum", "total variation of u over accepted steps"),
    "max_abs_u": ("A", "max", "peak valve current over accepted steps"),
    "peak_pressure_ratio": ("1", "max", "max |xi3| / P_d over accepted steps"),
}
PARETO_AGGREGATES = ("nominal", "mean", "worst", "cvar", "mean+kstd")
PARETO_OPTIMIZERS = ("moabc", "nsga2")
KINDS = ("scalar", "pareto")
_FAILED = 1e100  # what NSGA-II sees for a failed candidate (pymoo needs finite values)


class ParetoProblemError(ValueError):
    """A Pareto problem file is invalid (the message names the file and the key)."""


@dataclasses.dataclass(frozen=True)
class ParetoObjectiveSpec:
    """One objective: a metric of :data:`PARETO_METRICS` and its aggregate over scenarios."""

    metric: str
    aggregate: object  # ehss.uncertainty.stats.Aggregate

    @property
    def unit(self) -> str:
        return PARETO_METRICS[self.metric][0]

    @property
    def label(self) -> str:
        kind = self.aggregate.label()
        return self.metric if kind == "nominal" else f"{self.metric}[{kind}]"

    def to_dict(self) -> dict:
        return {
            "metric": self.metric,
            "aggregate": self.aggregate.kind,
            **({"alpha": self.aggregate.alpha} if self.aggregate.kind == "cvar" else {}),
            **({"k": self.aggregate.k} if self.aggregate.kind == "mean+kstd" else {}),
        }


@dataclasses.dataclass(frozen=True)
class ParetoProblem:
    """A validated Pareto problem: the scalar problem ``base`` (plant, references,
    controller, constraints, uncertainty, optimizer budget, execution) and the objectives."""

    base: TuningProblem
    objectives: tuple[ParetoObjectiveSpec, ...]
    reference_point: tuple[float, ...] | None = None
    method: str = "moabc"
    archive: int = 50

    @property
    def source(self) -> str:
        return self.base.source

    @property
    def labels(self) -> list[str]:
        return [o.label for o in self.objectives]

    def with_optimizer(self, **changes) -> ParetoProblem:
        """A copy with the base's optimizer settings changed (``colony``, ``seed``, ...)."""
        return dataclasses.replace(self, base=self.base.with_optimizer(**changes))

    def budget(self) -> int:
        """Evaluations of one run: ``max_evals``, else colony/2 x (1 + 2 max_cycles)."""
        o = self.base.optimizer
        if o.max_evals is not None:
            return int(o.max_evals)
        return o.n_sources * (1 + 2 * int(o.max_cycles))

    def to_dict(self) -> dict:
        """The resolved problem, readable by :func:`pareto_problem_from_dict`."""
        d = self.base.to_dict()
        obj = {k: v for k, v in d["objective"].items() if k != "terms"}
        obj["kind"] = "pareto"
        obj["objectives"] = [o.to_dict() for o in self.objectives]
        if self.reference_point is not None:
            obj["reference_point"] = list(self.reference_point)
        d["objective"] = obj
        d["optimizer"] = {**d["optimizer"], "method": self.method, "archive": self.archive}
        return d


# ------------------------------------------------------------------------------------------
# parsing
# ------------------------------------------------------------------------------------------
def _kind(data: Mapping, source: str) -> str:
    obj = data.get("objective", {})
    kind = obj.get("kind", "scalar") if isinstance(obj, Mapping) else "scalar"
    if kind not in KINDS:
        close = difflib.get_close_matches(str(kind), KINDS, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ParetoProblemError(f"{source}: objective.kind: expected one of {list(KINDS)}, "
                                 f"got {kind!r}{hint}")  # fmt: skip
    return kind


def is_pareto_file(path) -> bool:
    """True when the problem file at ``path`` says ``[objective] kind = "pareto"``."""
    return _kind(read_problem_file(path), str(path)) == "pareto"


def _objective_spec(err, key: str, item, default) -> ParetoObjectiveSpec:
    from ..uncertainty.stats import Aggregate

    if not isinstance(item, Mapping):
        raise err(key, f"expected a table with a metric, got {item!r}")
    unknown = sorted(set(item) - {"metric", "aggregate", "alpha", "k"})
    if unknown:
        raise err(key, f"unknown key(s) {unknown} (valid: metric, aggregate, alpha, k)")
    metric = item.get("metric")
    if metric not in PARETO_METRICS:
        close = difflib.get_close_matches(str(metric), list(PARETO_METRICS), n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise err(f"{key}.metric", f"unknown metric {metric!r}{hint} (valid: "
                  f"{', '.join(PARETO_METRICS)})")  # fmt: skip
    kind = item.get("aggregate", default.kind)
    if kind not in PARETO_AGGREGATES:
        raise err(f"{key}.aggregate", f"expected one of {list(PARETO_AGGREGATES)}, got {kind!r}")
    alpha = item.get("alpha", default.alpha if default.kind == "cvar" else 0.9)
    if isinstance(alpha, bool) or not isinstance(alpha, int | float) or not 0 <= alpha < 1:
        raise err(f"{key}.alpha", f"expected a number in [0, 1), got {alpha!r}")
    k = item.get("k", default.k)
    if isinstance(k, bool) or not isinstance(k, int | float) or not (math.isfinite(k) and k >= 0):
        raise err(f"{key}.k", f"expected a finite number >= 0, got {k!r}")
    return ParetoObjectiveSpec(metric, Aggregate(kind, float(alpha), float(k)))


def pareto_problem_from_dict(data: Mapping, source: str = "<dict>") -> ParetoProblem:
    """Validate a Pareto problem (parsed TOML or resolved JSON) into a :class:`ParetoProblem`.

    Raises
    ------
    ParetoProblemError
        ``source: key.path: ...`` for the Pareto keys (a kind other than "pareto", fewer than
        2 or more than 3 objectives, an unknown metric or aggregate, a bad reference point or
        optimizer); the scalar problem's own ValueError for every other key.
    """

    def err(key, msg):
        return ParetoProblemError(f"{source}: {key}: {msg}")

    if _kind(data, source) != "pareto":
        raise err("objective.kind", "expected 'pareto' for a multi-objective problem")
    data = dict(data)
    obj = dict(data["objective"])
    obj.pop("kind")
    if "terms" in obj:
        raise err("objective.terms", "a pareto problem lists its objectives in "
                  "[[objective.objectives]], not [objective.terms]")  # fmt: skip
    items = obj.pop("objectives", None)
    ref = obj.pop("reference_point", None)
    opt = dict(data.get("optimizer", {}) or {})
    method = opt.pop("method", "moabc")
    if method not in PARETO_OPTIMIZERS:
        raise err("optimizer.method", f"expected one of {list(PARETO_OPTIMIZERS)} for a pareto "
                  f"problem, got {method!r}")  # fmt: skip
    archive = opt.pop("archive", None)
    data["objective"], data["optimizer"] = obj, opt
    base = problem_from_dict(data, source=source)
    if not isinstance(items, list) or not 2 <= len(items) <= 3:
        n = len(items) if isinstance(items, list) else 0
        raise err("objective.objectives", f"kind = 'pareto' needs 2 or 3 objectives "
                  f"([[objective.objectives]] tables), got {n}")  # fmt: skip
    default = base.aggregate
    specs = tuple(_objective_spec(err, f"objective.objectives[{i}]", it, default)
                  for i, it in enumerate(items))  # fmt: skip
    if len({s.label for s in specs}) < len(specs):
        raise err("objective.objectives", f"the objectives repeat: {[s.label for s in specs]}")
    if base.uncertainty is None and any(s.aggregate.kind != "nominal" for s in specs):
        bad = [s.label for s in specs if s.aggregate.kind != "nominal"]
        raise err("objective.objectives", f"{bad} aggregate over scenarios, but the problem has "
                  "no [uncertainty] table")  # fmt: skip
    if ref is not None:
        ok = isinstance(ref, list) and len(ref) == len(specs) and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in ref)  # fmt: skip
        if not ok:
            raise err("objective.reference_point", f"expected {len(specs)} finite numbers (one "
                      f"per objective, in its unit), got {ref!r}")  # fmt: skip
        ref = tuple(float(v) for v in ref)
    if archive is None:
        archive = base.optimizer.colony
    if isinstance(archive, bool) or not isinstance(archive, int) or archive < 2:
        raise err("optimizer.archive", f"expected an integer >= 2, got {archive!r}")
    return ParetoProblem(base, specs, ref, method, int(archive))


def load_pareto_problem(path) -> ParetoProblem:
    """Read and validate a Pareto problem file (TOML or the resolved ``.json``)."""
    return pareto_problem_from_dict(read_problem_file(path), source=str(path))


# ------------------------------------------------------------------------------------------
# the objective
# ------------------------------------------------------------------------------------------
def _plants(problem: ParetoProblem):
    """(plants, nominal_index or None, scenario slice): what the objectives need."""
    base = problem.base
    if base.uncertainty is None:
        return [base.plant], 0, slice(0, 1)
    scen = [s for s in problem.objectives if s.aggregate.kind != "nominal"]
    if not scen:
        return [base.plant], 0, slice(0, 1)
    sset = base.uncertainty.sample()
    plants = sset.plants(base.plant)
    if len(scen) == len(problem.objectives):
        return plants, None, slice(0, len(plants))
    return [base.plant, *plants], 0, slice(1, 1 + len(plants))


class ParetoObjective(TunedGains):
    """``f(X) -> (n, M)``: the objectives of a Pareto problem over its plants.

    Rows of ``X`` hold the tuned gains (``problem.base.names`` order). One
    :func:`ehss.simulate.simulate_batch` call per reference (rows = candidates x plants).
    Picklable (process pools, Dask); a 1-D ``x`` gives an (M,) array.
    """

    deterministic = True

    def __init__(self, problem: ParetoProblem, plants=None):
        self.problem = problem
        if plants is None:
            self.plants, self._nominal, self._scen = _plants(problem)
        else:
            self.plants, self._nominal, self._scen = list(plants), 0, slice(0, len(plants))
        TunedGains.__init__(self, problem.base)
        self.n_calls = 0

    def run_values(self, X) -> np.ndarray:
        """(n, n_plants, M): each objective's metric per candidate and plant (references
        combined, penalties added; +inf for a failed run or a rejected one)."""
        from ..simulate import simulate_batch

        p = self.problem.base
        G = self.full_gains(X)
        n, S, M = G.shape[0], len(self.plants), len(self.problem.objectives)
        total = np.zeros((n, S, M))
        cons = SimpleNamespace(terms=(), constraints=p.constraints, objective=p.objective)
        for ref in p.references:
            if ref.weight == 0:
                continue
            res = simulate_batch(
                p.plant, p.controller, ref.signal, G, plants=self.plants,
                objective=p.objective, integrator=p.integrator, grid=p.needs_grid,
                columns=p.controller.tunable_names(),
            )  # fmt: skip
            penalty, _ = run_costs(cons, res, ref)  # 0 + penalties, inf: failed or rejected
            m = res.metrics
            for k, spec in enumerate(self.problem.objectives):
                v = _metric(m, spec.metric, p.objective)
                v = np.where(res.success & np.isfinite(penalty), v + penalty, np.inf)
                v = ref.weight * v.reshape(n, S)
                if PARETO_METRICS[spec.metric][1] == "sum":
                    total[:, :, k] += v
                else:
                    total[:, :, k] = np.maximum(total[:, :, k], v)
        self.n_calls += n
        return total

    def __call__(self, X):
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        V = self.run_values(X)
        out = np.empty((V.shape[0], V.shape[2]))
        for k, spec in enumerate(self.problem.objectives):
            agg = spec.aggregate
            if agg.kind == "nominal":
                out[:, k] = V[:, self._nominal, k]
            else:
                out[:, k] = agg(V[:, self._scen, k], axis=-1)
        out = np.where(np.isfinite(out), out, np.inf)
        return out[0] if single else out


def _metric(m: np.ndarray, name: str, objective) -> np.ndarray:
    if name == "obj":
        return m[:, METRIC_INDEX["objective"]].copy()
    if name == "obj_tracking":
        return objective.weight_error * m[:, METRIC_INDEX["sum_e1_sq"]]
    if name == "obj_effort":
        return objective.weight_control * m[:, METRIC_INDEX["sum_u_sq"]]
    return m[:, METRIC_INDEX[name]].copy()


# ------------------------------------------------------------------------------------------
# solving
# ------------------------------------------------------------------------------------------
def _rng(problem: ParetoProblem) -> np.random.Generator:
    o = problem.base.optimizer
    return np.random.default_rng(np.random.SeedSequence(o.seed).spawn(o.stream + 1)[o.stream])


def _nsga2(func, problem: ParetoProblem, budget: int):
    """pymoo's NSGA-II (population = the colony, SBX and polynomial mutation, pymoo's
    defaults) at ``budget`` evaluations, log dimensions searched in log10."""
    try:
        from pymoo.algorithms.moo.nsga2 import NSGA2
        from pymoo.core.problem import Problem
    except ImportError as exc:
        raise ValueError("optimizer.method = 'nsga2' needs pymoo: pip install "
                         "'ehss[pareto]'") from exc  # fmt: skip
    from scipy.optimize import OptimizeResult

    base = problem.base
    log = np.array([s == "log" for s in base.scales])
    lo = np.array([b[0] for b in base.bounds])
    hi = np.array([b[1] for b in base.bounds])
    M = len(problem.objectives)
    nfev = [0]

    class _P(Problem):
        def __init__(self):
            super().__init__(n_var=lo.size, n_obj=M, xl=np.where(log, np.log10(lo), lo),
                             xu=np.where(log, np.log10(hi), hi))  # fmt: skip

        def _evaluate(self, U, out, *args, **kwargs):
            F = np.asarray(func(np.where(log, 10.0**U, U)), dtype=float).reshape(-1, M)
            nfev[0] += F.shape[0]
            out["F"] = np.where(np.isfinite(F), F, _FAILED)

    seed = int(_rng(problem).integers(0, 2**31 - 1))
    prob = _P()
    algo = NSGA2(pop_size=base.optimizer.colony)
    algo.setup(prob, termination=("n_eval", budget), seed=seed, verbose=False)
    while algo.has_next() and nfev[0] < budget:
        pop = algo.ask()
        pop = pop[: budget - nfev[0]]  # the last generation cut to the budget, as the MOABC's
        algo.evaluator.eval(prob, pop)
        algo.tell(infills=pop)
    res = algo.result()
    F = np.atleast_2d(res.F)
    U = np.atleast_2d(res.X)
    keep = (F < _FAILED).all(axis=1)
    return OptimizeResult(x=np.where(log, 10.0 ** U[keep], U[keep]), fun=F[keep],
                          nfev=nfev[0], nit=int(algo.n_gen), stop_reason="max_evals",
                          n_failed=0)  # fmt: skip


def solve_pareto(problem: ParetoProblem, *, plants=None, workers=1, scheduler=None,
                 checkpoint=None, resume=False, progress=False, method=None):  # fmt: skip
    """The front of ``problem``: an ``OptimizeResult`` with ``x`` (n, D) gains and ``fun``
    (n, M) objectives of the non-dominated points, ``nfev``, ``nit``, ``wall_time``.

    ``method`` overrides the problem's (``"moabc"`` or ``"nsga2"``); both spend exactly
    :meth:`ParetoProblem.budget` evaluations (the MOABC's scouts count in it: its last cycle
    may be cut short). ``workers``, ``scheduler``, ``checkpoint``
    and ``resume`` are those of :func:`ehss.tuning.solve` (checkpoints: MOABC only).
    """
    from ..optimize.mo_bee_colony import mo_bee_colony

    func = ParetoObjective(problem, plants)
    method = problem.method if method is None else method
    t0 = time.perf_counter()
    if method == "nsga2":
        res = _nsga2(func, problem, problem.budget())
    else:
        o = problem.base.optimizer
        if scheduler:
            kw = {"workers": scheduler}
        elif not (isinstance(workers, int) and workers == 1):
            kw = {"workers": workers}
        else:
            kw = {"vectorized": True}
        res = mo_bee_colony(
            func, problem.base.bounds, len(problem.objectives), n_sources=o.n_sources,
            archive_size=problem.archive, limit=o.limit, max_cycles=o.max_cycles,
            max_evals=problem.budget(), rng=_rng(problem), scale=problem.base.scales,
            checkpoint=checkpoint, resume=bool(resume and checkpoint and Path(checkpoint).exists()),
            progress=progress, **kw,
        )  # fmt: skip
    order = np.lexsort(res.fun.T[::-1])  # the front sorted by its first objective
    res.x, res.fun = res.x[order], res.fun[order]
    res.wall_time = time.perf_counter() - t0
    return res


def default_reference_point(F) -> np.ndarray:
    """The front's nadir plus 10 % of its range per objective (of |nadir|, or 1, where the
    range is 0): every extreme point of the front strictly dominates it."""
    F = np.asarray(F, dtype=float)
    lo, hi = F.min(axis=0), F.max(axis=0)
    span = np.where(hi > lo, hi - lo, np.where(hi != 0, np.abs(hi), 1.0))
    return hi + 0.1 * span


# ------------------------------------------------------------------------------------------
# outputs
# ------------------------------------------------------------------------------------------
def _gains_of(base: TuningProblem, x) -> dict:
    from .run import controller_with

    ctrl = controller_with(base, x)
    return {
        **ctrl.gains.as_dict(),
        **{n: float(getattr(ctrl, n)) for n in base.names if n in ctrl.SETTING_SLOTS},
    }


def _front_record(problem: ParetoProblem, res, ref, ref_source, hv, knee) -> dict:
    base, o = problem.base, problem.base.optimizer
    return {
        "kind": "pareto",
        "controller": base.controller_name,
        "tuned": list(base.names),
        "objectives": [{**s.to_dict(), "label": s.label, "unit": s.unit}
                       for s in problem.objectives],
        "points": [
            {"point": k, "gains": {n: float(v) for n, v in zip(base.names, x, strict=True)},
             "objectives": {lab: float(v) for lab, v in zip(problem.labels, f, strict=True)}}
            for k, (x, f) in enumerate(zip(res.x, res.fun, strict=True))
        ],
        "knee": knee,
        "reference_point": None if ref is None else [float(v) for v in ref],
        "reference_point_source": ref_source,
        "hypervolume": hv,
        "optimizer": problem.method, "nfev": int(res.nfev), "nit": int(res.nit),
        "wall_time_s": float(res.wall_time), "seed": o.seed, "stream": o.stream,
        "problem": base.source,
    }  # fmt: skip


def _write_front_csv(path, problem: ParetoProblem, res, knee) -> None:
    names = problem.base.names
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["point", *names, *problem.labels, "knee"])
        for k, (x, f) in enumerate(zip(res.x, res.fun, strict=True)):
            w.writerow([k, *(repr(float(v)) for v in x), *(repr(float(v)) for v in f),
                        int(k == knee)])  # fmt: skip


def plot_front(fronts: Mapping, labels, path, *, knee=None, title: str = "") -> Path:
    """The front(s) as a scatter: one panel for 2 objectives, the three pairs for 3.

    ``fronts`` maps a name to an (n, M) array; ``knee`` is ``(name, index)`` of the point
    marked as the knee. ``labels`` name the M axes (with units). An axis whose values are
    all positive and span more than a factor of 100 is logarithmic.
    """
    from ..report.figures import _COLORS, _figure, _save, _style

    M = len(labels)
    pairs = [(0, 1)] if M == 2 else [(0, 1), (0, 2), (1, 2)]
    with _style():
        fig, axes = _figure((5.0 * len(pairs) if M == 3 else 5.5, 4.0), 1, len(pairs))
        for ax, (a, b) in zip(axes[0], pairs, strict=True):
            for c, (name, F) in enumerate(fronts.items()):
                F = np.atleast_2d(np.asarray(F, dtype=float))
                ax.scatter(F[:, a], F[:, b], s=12, color=_COLORS[c % len(_COLORS)], label=name)
            if knee is not None:
                F = np.atleast_2d(np.asarray(fronts[knee[0]], dtype=float))
                ax.scatter(F[knee[1], a], F[knee[1], b], s=90, marker="*", color="k",
                           zorder=5, label="knee")  # fmt: skip
            ax.set_xlabel(labels[a])
            ax.set_ylabel(labels[b])
            # a log axis where the values are positive and span more than two decades
            for k, set_scale in ((a, ax.set_xscale), (b, ax.set_yscale)):
                v = np.concatenate([np.atleast_2d(np.asarray(F, float))[:, k]
                                    for F in fronts.values()])  # fmt: skip
                v = v[np.isfinite(v)]
                if v.size and v.min() > 0 and v.max() > 100 * v.min():
                    set_scale("log")
            ax.grid(True)
        axes[0, 0].legend(loc="best", fontsize="small")
        if title:
            fig.suptitle(title)
        return _save(fig, path)


def _check_resume(problem: ParetoProblem, saved: Path) -> None:
    try:
        old = json.loads(saved.read_text(encoding="utf-8"))
    except ValueError:
        old = None
    if old != json.loads(dumps_strict(problem.to_dict())):
        raise ValueError(f"--resume: {saved} holds another problem (or budget) than "
                         f"{problem.source}; use another --out or drop --resume")  # fmt: skip


def run_pareto_tuning(problem: ParetoProblem, out, *, resume=False, workers=None,
                      scheduler=None, progress=False, log=print,
                      scheduler_from_problem=False, scheduler_timeout=10.0) -> dict:  # fmt: skip
    """Run a Pareto problem and write DIR (what ``ehss tune`` does for ``kind = "pareto"``):

    ``front.csv``, ``front.json`` (gains and objectives of every point, the knee, the
    reference point and the hypervolume), ``front.png`` (the knee marked), ``best.json``
    (the knee point, readable by ``ehss simulate --problem P --gains best.json``),
    ``problem.resolved.json``, ``optimizer.ckpt.npz`` (MOABC), ``report.md``/``.html``.

    Returns the front record (what ``front.json`` holds). Raises
    :class:`~ehss.optimize.pareto.ReferencePointError` after writing the front when the
    problem's reference point is dominated by no point of it (``hypervolume`` null).
    A scheduler address is connected once, as by :func:`ehss.tuning.tune`.
    """
    from ..io import OutputLock
    from .run import _execution, connected

    out = Path(out)
    workers, scheduler = _execution(problem.base, workers, scheduler, scheduler_from_problem)
    # one tune per folder, as for a single-objective problem; connect first
    with connected(scheduler, scheduler_timeout) as client, OutputLock(out, "tune"):
        return _run_pareto_locked(problem, out, resume, workers, client, progress, log)


def _run_pareto_locked(problem, out, resume, workers, scheduler, progress, log) -> dict:
    from ..report import write_report
    from .run import _provenance

    base = problem.base
    saved = out / "problem.resolved.json"
    if resume and saved.exists():
        _check_resume(problem, saved)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(saved, problem.to_dict())
    log(f"pareto tuning of {base.controller_name} ({', '.join(base.names)}) with "
        f"{problem.method}: objectives {', '.join(problem.labels)}, {problem.budget()} "
        "evaluations")  # fmt: skip
    res = solve_pareto(
        problem,
        workers=workers,
        scheduler=scheduler,
        checkpoint=out / "optimizer.ckpt.npz",
        resume=resume,
        progress=progress,
    )
    if len(res.fun) == 0:
        raise ValueError(f"{problem.source}: every candidate failed: no front")
    knee = knee_point(res.fun)
    error = None
    if problem.reference_point is not None:
        ref, ref_source = np.array(problem.reference_point), "problem"
    else:
        ref, ref_source = default_reference_point(res.fun), "nadir + 10 % of the range"
    try:
        hv = hypervolume(res.fun, ref)
    except ReferencePointError as exc:
        hv, error = None, exc
    record = _front_record(problem, res, ref, ref_source, hv, knee)
    write_json_atomic(out / "front.json", record)
    _write_front_csv(out / "front.csv", problem, res, knee)
    axes = [f"{s.label} [{s.unit}]" for s in problem.objectives]
    plot_front(
        {problem.method: res.fun},
        axes,
        out / "front.png",
        knee=(problem.method, knee),
        title=f"{base.controller_name}: Pareto front ({len(res.fun)} points)",
    )
    best = {
        "controller": base.controller_name, "gains": _gains_of(base, res.x[knee]),
        "settings": base.controller.settings(), "tuned": list(base.names), "point": knee,
        "objectives": record["points"][knee]["objectives"], "front": "front.json",
        "optimizer": problem.method, "nfev": int(res.nfev),
    }  # fmt: skip
    write_json_atomic(out / "best.json", best)
    hv_text = "no point dominates it" if hv is None else f"hypervolume {hv:.6g}"
    body = (
        f"Objectives {', '.join(problem.labels)}; {problem.method}, {res.nfev} evaluations "
        f"in {res.wall_time:.1f} s; {len(res.fun)} non-dominated points; knee point "
        f"{knee}; reference point {[float(v) for v in ref]} ({ref_source}): {hv_text}."
    )
    rows = [[k, *(f"{v:.6g}" for v in x), *(f"{v:.6g}" for v in f)]
            for k, (x, f) in enumerate(zip(res.x, res.fun, strict=True))]  # fmt: skip
    sections = [{"title": "Front", "body": body,
                 "figures": [(out / "front.png", "The front; the star is the knee")],
                 "tables": [{"caption": "Points", "header": ["point", *base.names, *axes],
                             "rows": rows}]}]  # fmt: skip
    write_report(
        out,
        f"ehss tune (pareto): {base.controller_name}",
        sections,
        {**_provenance(base), "optimizer": problem.method},
    )
    if error is not None:
        raise ReferencePointError(f"{problem.source}: objective.reference_point: {error} "
                                  f"(the front is written to {out})")  # fmt: skip
    return record


def read_front(path) -> dict:
    """The record of a ``front.json`` (checked for its keys)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the front file: {exc.strerror}") from None
    except ValueError as exc:
        raise ValueError(f"{path}: not valid JSON: {exc}") from None
    if (
        not isinstance(data, dict)
        or data.get("kind") != "pareto"
        or not isinstance(data.get("points"), list)
    ):
        raise ValueError(f"{path}: expected the front.json of a pareto tuning (kind 'pareto', "
                         "points)")  # fmt: skip
    return data


def gains_from_front(problem: ParetoProblem | TuningProblem, path, point: int):
    """The controller of ``problem`` with the gains of point ``point`` of a ``front.json``."""
    base = problem.base if isinstance(problem, ParetoProblem) else problem
    data = read_front(path)
    if data.get("controller") != base.controller_name:
        raise ValueError(f"{path}: controller: the front is of {data.get('controller')!r}, the "
                         f"problem {base.source} tunes {base.controller_name!r}")  # fmt: skip
    n = len(data["points"])
    if isinstance(point, bool) or not isinstance(point, int) or not 0 <= point < n:
        raise ValueError(f"--point: expected an integer in [0, {n - 1}] (the front has {n} "
                         f"points), got {point!r}")  # fmt: skip
    gains = data["points"][point].get("gains", {})
    missing = [g for g in base.names if g not in gains]
    if missing:
        raise ValueError(f"{path}: points[{point}].gains: missing {missing}")
    from .run import controller_with

    try:
        return controller_with(base, [float(gains[g]) for g in base.names])
    except ValueError as exc:
        raise ValueError(f"{path}: points[{point}].gains: {exc}") from None


def check_front(problem: ParetoProblem, path) -> np.ndarray:
    """Re-simulate every point of a ``front.json``: (n, M) stored minus recomputed values
    (zeros when the front is reproduced exactly)."""
    data = read_front(path)
    names = problem.base.names
    X = np.array([[p["gains"][g] for g in names] for p in data["points"]], dtype=float)
    F = np.array([[p["objectives"][lab] for lab in problem.labels] for p in data["points"]],
                 dtype=float)  # fmt: skip
    return F - ParetoObjective(problem)(X)


def _front_and_point(gains_path, point):
    """(front.json path, point) of ``--gains`` (a front.json, or a pareto best.json that
    names its front) and ``--point`` (None: the knee, or the point best.json holds)."""
    gains_path = Path(gains_path)
    try:
        data = json.loads(gains_path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{gains_path}: cannot read the gains file: {exc.strerror}") from None
    except ValueError as exc:
        raise ValueError(f"{gains_path}: not valid JSON: {exc}") from None
    if isinstance(data, dict) and data.get("kind") != "pareto" and "front" in data:
        front = gains_path.parent / str(data["front"])
        return front, data.get("point") if point is None else point
    if point is None:
        point = read_front(gains_path)["knee"]
    return gains_path, point


def simulate_front_point(problem_path, front_path, point: int | None, out, *, refine: int = 5,
                         log=print) -> int:  # fmt: skip
    """``ehss simulate --problem P --gains front.json --point K``: point K's controller on
    every reference of P (nominal plant), its objectives recomputed beside the stored ones;
    writes ``response_K.png`` per reference and ``summary.json``. ``front_path`` may also be
    the ``best.json`` of a pareto run; ``point`` None is the knee (or best.json's point).
    Returns the exit code (0: every reference ran)."""
    from ..io import OutputSet
    from ..report import plot_response
    from ..simulate import simulate

    front_path, point = _front_and_point(front_path, point)
    problem = load_pareto_problem(problem_path)
    base = problem.base
    ctrl = gains_from_front(problem, front_path, point)
    stored = read_front(front_path)["points"][point]
    x = ctrl.tunable_vector()[[ctrl.tunable_names().index(n) for n in base.names]]
    again = ParetoObjective(problem)(x)
    sims = [
        simulate(
            base.plant,
            ctrl,
            ref.signal,
            objective=base.objective,
            integrator=base.integrator,
            refine=refine,
        )
        for ref in base.references
    ]
    summary = {
        "controller": base.controller_name, "gains": ctrl.gains.as_dict(),
        "settings": ctrl.settings(), "problem": str(problem_path), "front": str(front_path),
        "point": point, "objectives_stored": stored["objectives"],
        "objectives": dict(zip(problem.labels, (float(v) for v in again), strict=True)),
        "references": [{"r": r.r, "weight": r.weight, **s.summary()}
                       for r, s in zip(base.references, sims, strict=True)],
    }  # fmt: skip
    out = Path(out)
    with OutputSet(out, last="summary.json") as files:
        for k, (ref, s) in enumerate(zip(base.references, sims, strict=True)):
            plot_response([s], [ctrl.label], files.path(f"response_{k}.png"),
                          title=f"{base.controller_name}, point {point}, {ref.r}")  # fmt: skip
        files.path("summary.json").write_text(dumps_strict(summary) + "\n")
    text = ", ".join(f"{k} = {v:.6g}" for k, v in summary["objectives"].items())
    log(f"{base.controller_name}, point {point} of {front_path}: {text} -> {out}")
    ok = all(s.success for s in sims) and bool(np.isfinite(again).all())
    return 0 if ok else 1


def tune_command(problem_path, out, *, colony=None, cycles=None, seed=None, resume=False,
                 workers=None, scheduler=None, progress=False, log=print,
                 echo=print, scheduler_from_problem=False,
                 scheduler_timeout=10.0) -> int:  # fmt: skip
    """``ehss tune P --out DIR`` for a pareto problem (``is_pareto_file(P)``): the command
    line's ``--colony``, ``--cycles``, ``--seed``, ``--resume``, ``--workers``,
    ``--scheduler``, ``--scheduler-from-problem``, ``--scheduler-timeout``; ``log`` gets the
    progress lines, ``echo`` the one-line result.
    Returns the exit code (0: a front was found)."""
    problem = load_pareto_problem(problem_path)
    changes = {k: v for k, v in (("colony", colony), ("max_cycles", cycles), ("seed", seed))
               if v is not None}  # fmt: skip
    for k, v in changes.items():
        if (
            isinstance(v, bool)
            or not isinstance(v, int)
            or v < (4 if k == "colony" else 0)
            or (k == "colony" and v % 2)
        ):
            what = "an even integer >= 4" if k == "colony" else "an integer >= 0"
            raise ValueError(f"--{k.replace('max_', '')}: expected {what}, got {v!r}")
    if changes:
        problem = problem.with_optimizer(**changes)
    rec = run_pareto_tuning(problem, out, resume=resume, workers=workers, scheduler=scheduler,
                            progress=progress, log=log,
                            scheduler_from_problem=scheduler_from_problem,
                            scheduler_timeout=scheduler_timeout)  # fmt: skip
    knee = rec["points"][rec["knee"]]
    objs = ", ".join(f"{k} = {v:.6g}" for k, v in knee["objectives"].items())
    echo(f"{len(rec['points'])} points, hypervolume {rec['hypervolume']:.6g}; knee point "
         f"{rec['knee']}: {objs} ({rec['nfev']} evaluations, {rec['wall_time_s']:.1f} s) "
         f"-> {out}")  # fmt: skip
    return 0
