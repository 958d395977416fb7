"""The objective of a tuning problem: candidates x scenarios x references, aggregated.

For each reference, :class:`RobustObjective` makes ONE :func:`ehss.simulate.simulate_batch`
call with ``plants=`` (rows = candidates x scenarios), scores every run with the problem's
cost (weighted terms plus constraint penalties; a failed run or a violated hard constraint
is +inf), sums the references with their weights per scenario and reduces the scenarios
with the problem's :class:`ehss.uncertainty.stats.Aggregate`. Its bounded evaluation (the
optimizer's cap) runs the scenarios in chunks, one such call per chunk on the rows still
open, and stops a candidate once a lower bound of its aggregate reaches its cap
(docs/tuning.md, section "Exact early abandonment over scenarios").
"""

from __future__ import annotations

import math

import numpy as np

from ..objective import METRIC_INDEX
from ..simulate import simulate_batch
from .adapter import ClosedLoopObjective
from .problem import SETTLING_BAND

__all__ = ["RobustObjective", "make_objective", "run_costs", "grid_metrics"]

_KERNEL_TERM = {
    "obj": "objective",
    "ise": "ise",
    "iae": "iae",
    "late_max_abs_e1": "late_max_abs_e1",
    "total_variation_u": "total_variation_u",
    "max_abs_u": "max_abs_u",
    "peak_pressure_ratio": "peak_pressure_ratio",
}


def grid_metrics(t, x_grid, r_grid, r_final: float) -> dict:
    """ITAE [m s^2], overshoot [1] and settling time [s] from sampled position.

    ITAE = sum_{k>=1} t_k |e1(t_k)| dt (rectangle rule, like the kernels' ISE/IAE);
    overshoot = max(0, max_k sign(r_f) (xi1_k - r_f)) / |r_f|; settling time = the last grid
    time at which |e1| > SETTLING_BAND |r_f| (2 %; 0 if never). Rows with NaN samples (a
    failure) give NaN.
    """
    dt = t[1] - t[0]
    e = x_grid - r_grid[None, :]
    itae = (t[None, 1:] * np.abs(e[:, 1:])).sum(axis=1) * dt
    out = {"itae": itae}
    if r_final != 0.0:
        s = np.sign(r_final)
        over = np.maximum(0.0, np.max(s * (x_grid - r_final), axis=1)) / abs(r_final)
        outside = np.abs(x_grid - r_final) > SETTLING_BAND * abs(r_final)
        last = np.where(outside.any(axis=1), x_grid.shape[1] - 1 - np.argmax(outside[:, ::-1],
                        axis=1), -1)  # fmt: skip
        settle = np.where(last < 0, 0.0, t[np.clip(last, 0, None)])
        out["overshoot"] = over
        out["settling_time"] = settle
    bad = np.isnan(x_grid).any(axis=1)
    for k in out:
        out[k] = np.where(bad, np.nan, out[k])
    return out


def run_costs(problem, res, reference) -> tuple[np.ndarray, dict]:
    """Cost of every row of a BatchResult under ``problem`` (+inf for failures/rejects).

    Returns ``(cost, metrics)`` with ``metrics`` the per-row values of every term and
    constraint metric used (NaN where the run failed).
    """
    m = res.metrics
    values = {}
    used = [n for n, _ in problem.terms] + [c.metric for c in problem.constraints]
    grid = None
    for name in dict.fromkeys(used):
        if name in _KERNEL_TERM:
            v = m[:, METRIC_INDEX[_KERNEL_TERM[name]]].copy()
        else:
            if grid is None:
                sig = reference.signal
                r = sig(res.t_grid)[0]
                r_final = float(sig(np.array([problem.objective.t_final]))[0][0])
                grid = grid_metrics(res.t_grid, res.x_grid, r, r_final)
            v = grid[name].copy()
        v[~res.success] = np.nan
        values[name] = v
    cost = np.zeros(m.shape[0])
    for name, w in problem.terms:
        cost = cost + w * values[name]
    for c in problem.constraints:
        v = values[c.metric]
        if c.mode == "reject":
            cost = np.where(v > c.max, np.inf, cost)
        else:
            cost = cost + c.weight * np.maximum(0.0, v - c.max)
    cost = np.where(res.success & np.isfinite(cost), cost, np.inf)
    return cost, values


class TunedGains:
    """Rows of tuned values (``problem.names`` order) as full gain-and-setting vectors of
    the problem's controller (``tunable_names()`` order); the other entries keep the
    controller's fixed values. Shared by the scalar and the Pareto objectives."""

    def __init__(self, problem):
        names = problem.controller.tunable_names()
        self._cols = [names.index(n) for n in problem.names]
        self._base = problem.controller.tunable_vector()

    def full_gains(self, X) -> np.ndarray:
        """Every gain and tunable setting (``tunable_names()`` order) for each row of ``X``."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        G = np.tile(self._base, (X.shape[0], 1))
        G[:, self._cols] = X
        return G


class RobustObjective(TunedGains):
    """``f(X) -> cost`` of a tuning problem over a list of plants (scenarios).

    Parameters
    ----------
    problem : TuningProblem
    plants : list of Plant
        The scenarios (the nominal plant alone for a nominal tuning). The controller keeps its
        design model on every one of them.
    chunk : int
        Scenarios per candidate in the first compiled batch of :meth:`bounded` (>= 1); each
        later batch runs as many more as are done (``chunk``, then doubling).

    Rows of ``X`` hold the tuned gains (``problem.names`` order); the other gains keep the
    controller's fixed values. Picklable, so it runs on process pools and Dask workers.

    It implements the optimizer's bounded-evaluation protocol (docs/optimizer.md):
    :meth:`bounded` evaluates a candidate's scenarios worst first, in chunks, keeps an exact
    lower bound of the aggregate and stops once it reaches the cap (docs/tuning.md, section
    "Exact early abandonment over scenarios").

    Counters: ``n_calls`` (candidates evaluated), ``n_runs`` (closed-loop runs),
    ``n_failed_runs`` (runs that failed or broke a hard constraint), ``n_abandoned``
    (candidates stopped at their cap), ``n_abandoned_runs`` (runs stopped at their own cap)
    and ``simulated_time`` [s] (closed-loop time integrated over all runs: ``t_final`` for a
    complete run, the stop time for a failed or abandoned one). ``deterministic = True``:
    the optimizer may answer repeated points from its memo.
    """

    deterministic = True

    def __init__(self, problem, plants, *, chunk: int = 4):
        super().__init__(problem)
        if not (isinstance(chunk, int | np.integer) and chunk >= 1):
            raise ValueError(f"chunk must be an integer >= 1, got {chunk!r}")
        self.problem = problem
        self.plants = list(plants)
        self.chunk = int(chunk)
        self.n_calls = 0
        self.n_runs = 0
        self.n_failed_runs = 0
        self.n_abandoned = 0
        self.n_abandoned_runs = 0
        self.simulated_time = 0.0
        # the cap of a bounded call is its parent's value: value -> that point's scenario
        # costs, the order in which a candidate's scenarios are run (most recent last)
        self._parents: dict[float, np.ndarray] = {}

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_parents"] = {}  # an evaluation order only: not worth pickling to workers
        return state

    def _run(self, G, rows=None, run_caps=None) -> tuple[np.ndarray, np.ndarray]:
        """(cost, lower) of the ``rows`` of candidates ``G`` x scenarios (default all).

        ``cost`` is the reference-weighted cost of each run; where ``lower`` is True a run
        stopped at its cap in ``run_caps`` (per row, on the kernel's Obj) and ``cost`` is
        only a lower bound of it (see :meth:`_lower_bounds`)."""
        p = self.problem
        n = G.shape[0] * len(self.plants) if rows is None else len(rows)
        total = np.zeros(n)
        lower = np.zeros(n, dtype=bool)
        for ref in p.references:
            if ref.weight == 0:
                continue
            res = simulate_batch(
                p.plant, p.controller, ref.signal, G, plants=self.plants,
                objective=p.objective, integrator=p.integrator, grid=p.needs_grid,
                columns=p.controller.tunable_names(), caps=run_caps, rows=rows,
            )  # fmt: skip
            cost, _ = run_costs(p, res, ref)
            cut = res.abandoned
            if cut.any():  # only with run caps, hence with one weighted reference
                cost[cut] = self._obj_weight() * res.objective[cut]
                lower |= cut
            stop = res.metrics[:, METRIC_INDEX["failure_time"]]
            self.simulated_time += float(
                np.where(res.success | np.isnan(stop), p.objective.t_final, stop).sum()
            )
            self.n_runs += cost.size
            self.n_failed_runs += int(np.isinf(cost).sum())
            self.n_abandoned_runs += int(cut.sum())
            total = total + ref.weight * cost
        return total, lower

    def _obj_weight(self) -> float:
        """Weight of the paper's Obj among the cost terms (0 if it is not one)."""
        return float(dict(self.problem.terms).get("obj", 0.0))

    def _run_cap_scale(self) -> float:
        """Kernel-Obj units per unit of scenario cost, or 0 where a run cap says nothing.

        A scenario's cost is ``w_ref (w_obj Obj + other terms + penalties)`` with every term
        and weight >= 0, so it is >= ``w_ref w_obj Obj_partial`` for a run stopped at its
        cap (IEEE products and sums of non-negative numbers are monotone): with one
        weighted reference and the Obj term. Otherwise runs get no cap (0)."""
        refs = [r for r in self.problem.references if r.weight != 0]
        w = self._obj_weight()
        if len(refs) != 1 or w <= 0:
            return 0.0
        return 1.0 / (refs[0].weight * w)

    def scenario_costs(self, X) -> np.ndarray:
        """(n_candidates, n_scenarios): the reference-weighted cost of each run."""
        G = self.full_gains(X)
        total, _ = self._run(G)
        self.n_calls += G.shape[0]
        return total.reshape(G.shape[0], len(self.plants))

    def _aggregate(self, costs) -> np.ndarray:
        """The problem's aggregate of each row of ``costs``, NaN as +inf."""
        agg = self.problem.aggregate
        out = agg(costs, axis=-1, nominal_index=0 if agg.kind == "nominal" else None)
        out = np.atleast_1d(np.asarray(out, dtype=float))
        return np.where(np.isnan(out), np.inf, out)

    def _remember(self, values, costs) -> None:
        for f, c in zip(values.tolist(), costs, strict=True):
            if f < math.inf:
                self._parents.pop(f, None)
                self._parents[f] = c.copy()
        while len(self._parents) > _PARENTS:
            del self._parents[next(iter(self._parents))]  # the least recently used

    def __call__(self, X):
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        costs = self.scenario_costs(X)
        out = self._aggregate(costs)
        self._remember(out, costs)
        return float(out[0]) if single else out

    def bounded(self, X, caps):
        """The aggregate of each row where it is ``< caps[i]``, else a lower bound ``>= caps[i]``.

        Parameters
        ----------
        X : array (n, n_tuned) or (n_tuned,)
            Rows of tuned values (``problem.names`` order); a single row gives a float.
        caps : array (n,) or float
            Cost caps (the aggregate's unit); ``inf`` for none.

        Returns
        -------
        ndarray (n,) or float
            Exactly what ``self(X)`` returns where that is below the cap; elsewhere the
            lower bound of docs/tuning.md, section "Exact early abandonment over scenarios"
            (+inf for a failed scenario).
        """
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        G = self.full_gains(X)
        caps = np.broadcast_to(np.asarray(caps, dtype=float).ravel(), (G.shape[0],))
        out = _CappedEvaluation(self, G, caps).run()
        self.n_calls += G.shape[0]
        return float(out[0]) if single else out


_PARENTS = 10_000  # points whose scenario costs RobustObjective keeps for the order


class _CappedEvaluation:
    """One :meth:`RobustObjective.bounded` call: candidates ``G`` under ``caps``.

    State per candidate i and scenario j: ``known[i, j]`` the exact cost, a lower bound
    (``lower[i, j]``: the run stopped at its cap) or 0 (not run yet; every cost is >= 0);
    ``done[i, j]`` where it is exact. The aggregate of ``known`` is a lower bound of the
    candidate's value (docs/tuning.md, section "Exact early abandonment over scenarios").
    """

    def __init__(self, f: RobustObjective, G: np.ndarray, caps: np.ndarray):
        self.f, self.G, self.caps = f, G, caps
        n_c, n_s = G.shape[0], len(f.plants)
        self.n_s = n_s
        self.known = np.zeros((n_c, n_s))
        self.lower = np.zeros((n_c, n_s), dtype=bool)
        self.done = np.zeros((n_c, n_s), dtype=bool)
        self.kind = f.problem.aggregate.kind
        # only the nominal scenario enters the nominal aggregate
        self.needed = 1 if self.kind == "nominal" else n_s
        self.order = [self._order(float(c)) for c in caps]
        self.next = np.zeros(n_c, dtype=int)  # position in each candidate's order
        self.value = np.full(n_c, np.nan)

    def _order(self, cap: float) -> np.ndarray:
        """Scenarios worst first by the parent's costs (the point whose value is the cap);
        where that point is unknown, by the costs of the last point evaluated in full (the
        hard scenarios are much the same for nearby gains), else in the given order
        (docs/tuning.md: the order changes no value)."""
        seen = self.f._parents
        if self.needed == 1:
            return np.zeros(1, dtype=int)
        if cap in seen:
            seen[cap] = seen.pop(cap)  # recently used
        elif not seen:
            return np.arange(self.n_s)
        return np.argsort(-seen[next(reversed(seen))], kind="stable")

    def bound(self, idx) -> np.ndarray:
        """Lower bounds of the aggregate of candidates ``idx`` from ``known``. mean + k std
        uses the mean's bound (mean + k std >= mean, std >= 0)."""
        if self.kind == "mean+kstd":
            return self.known[idx].mean(axis=-1)  # costs >= 0: no NaN
        return self.f._aggregate(self.known[idx])

    def allowance(self, idx) -> np.ndarray:
        """Per candidate of ``idx``: a cost that one not-yet-run scenario must reach for the
        bound to reach the cap, the other unknown scenarios at 0 (a run's cap)."""
        k, cap = self.known[idx], self.caps[idx]
        n = self.n_s
        if self.kind in ("worst", "nominal"):
            return cap.copy()
        if self.kind in ("mean", "mean+kstd"):
            return n * cap - k.sum(axis=1)
        # CVaR: sum_r w_r s_(r) / m over the costs sorted worst first, w_r = clip(m - r, 0, 1);
        # the new cost v at rank r gives A_r + w_r v, the bound is the largest such (the
        # sorted assignment), so the least v that reaches m cap is min_r (m cap - A_r) / w_r
        m = (1.0 - self.f.problem.aggregate.alpha) * n
        w = np.clip(m - np.arange(n), 0.0, 1.0)
        s = -np.sort(-k, axis=1)[:, : n - 1]  # without one 0: the new scenario's own slot
        head = np.concatenate([np.zeros((len(idx), 1)), np.cumsum(w[None, :-1] * s, axis=1)], 1)
        tail = np.cumsum((w[None, 1:] * s)[:, ::-1], axis=1)[:, ::-1]
        tail = np.concatenate([tail, np.zeros((len(idx), 1))], axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            v = np.where(w > 0, (m * cap[:, None] - head - tail) / np.where(w > 0, w, 1), np.inf)
        return v.min(axis=1)

    def _decide(self, idx) -> np.ndarray:
        """Set the value of the candidates of ``idx`` that are decided; return the others.
        Decided: every needed scenario exact, a failed scenario (the value is +inf), or the
        bound at or above the cap (the value is that lower bound)."""
        done = self.done[idx]
        full = done.all(axis=1) if self.needed == self.n_s else done[:, 0]
        b = self.bound(idx)
        full |= b == math.inf
        exact = self.f._aggregate(self.known[idx])
        fin = full | (b >= self.caps[idx])
        self.value[idx[full]] = exact[full]
        cut = fin & ~full
        self.value[idx[cut]] = b[cut]
        self.f.n_abandoned += int(cut.sum())
        self.f._remember(exact[full], self.known[idx[full]])
        return idx[~fin]

    def _pairs(self, alive) -> tuple[np.ndarray, np.ndarray]:
        """Rows (candidate x scenario product indices) of the next chunk and their caps."""
        scale = self.f._run_cap_scale()
        room = self.allowance(alive) if scale else None
        slack = 1e-12 * self.n_s * np.abs(self.caps[alive])  # see docs/tuning.md
        rows, caps = [], []
        for a, i in enumerate(alive.tolist()):
            # a run stopped at its cap whose candidate is still open runs again in full
            for j in np.flatnonzero(self.lower[i]).tolist():
                rows.append(i * self.n_s + j)
                caps.append(math.inf)
            # chunk, then twice what is done: most losers stop after their first chunk,
            # and a candidate that survives it is likely to need every scenario (a winner)
            order, at = self.order[i], self.next[i]
            stop = min(len(order), at + max(self.f.chunk, at))
            for j in order[at:stop].tolist():
                rows.append(i * self.n_s + j)
                caps.append(math.inf if not scale else max(0.0, room[a] + slack[a]) * scale)
            self.next[i] = stop
        return np.array(rows, dtype=np.intp), np.array(caps)

    def run(self) -> np.ndarray:
        alive = self._decide(np.arange(self.G.shape[0]))
        while alive.size:
            rows, run_caps = self._pairs(alive)
            if rows.size == 0:  # pragma: no cover - every needed scenario is exact
                raise AssertionError("no scenario left for an open candidate")
            cost, low = self.f._run(self.G, rows, run_caps)
            i, j = np.divmod(rows, self.n_s)
            self.known[i, j] = cost
            self.lower[i, j] = low
            self.done[i, j] = ~low
            alive = self._decide(alive)
        return self.value


def is_plain(problem) -> bool:
    """True when the cost is exactly the paper's Obj of one reference on one plant, with every
    gain tuned in the controller's order: then :class:`ClosedLoopObjective` (the registry's own
    adapter, with exact early abandonment) is the objective."""
    return (
        len(problem.references) == 1
        and problem.references[0].weight == 1.0
        and problem.terms == (("obj", 1.0),)
        and not problem.constraints
        and problem.names == tuple(problem.controller.gains_type.NAMES)
    )


def make_objective(problem, plants):
    """The optimizer's objective for ``problem`` on ``plants`` (see :func:`is_plain`)."""
    if len(plants) == 1 and is_plain(problem):
        return ClosedLoopObjective(
            plants[0], problem.controller, problem.references[0].signal,
            objective=problem.objective, integrator=problem.integrator,
        )  # fmt: skip
    return RobustObjective(problem, plants)
