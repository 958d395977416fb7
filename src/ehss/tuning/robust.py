"""The objective of a tuning problem: candidates x scenarios x references, aggregated.

For each reference, :class:`RobustObjective` makes ONE :func:`ehss.simulate.simulate_batch`
call with ``plants=`` (rows = candidates x scenarios), scores every run with the problem's
cost (weighted terms plus constraint penalties; a failed run or a violated hard constraint
is +inf), sums the references with their weights per scenario and reduces the scenarios
with the problem's :class:`ehss.uncertainty.stats.Aggregate`.
"""

from __future__ import annotations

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

    Rows of ``X`` hold the tuned gains (``problem.names`` order); the other gains keep the
    controller's fixed values. Picklable, so it runs on process pools and Dask workers.
    Counters: ``n_calls`` (candidates evaluated), ``n_runs`` (closed-loop runs),
    ``n_failed_runs`` (runs that failed or broke a hard constraint). ``deterministic =
    True``: the optimizer may answer repeated points from its memo.
    """

    deterministic = True

    def __init__(self, problem, plants):
        super().__init__(problem)
        self.problem = problem
        self.plants = list(plants)
        self.n_calls = 0
        self.n_runs = 0
        self.n_failed_runs = 0

    def scenario_costs(self, X) -> np.ndarray:
        """(n_candidates, n_scenarios): the reference-weighted cost of each run."""
        p = self.problem
        G = self.full_gains(X)
        total = np.zeros((G.shape[0], len(self.plants)))
        for ref in p.references:
            if ref.weight == 0:
                continue
            res = simulate_batch(
                p.plant, p.controller, ref.signal, G, plants=self.plants,
                objective=p.objective, integrator=p.integrator, grid=p.needs_grid,
                columns=p.controller.tunable_names(),
            )  # fmt: skip
            cost, _ = run_costs(p, res, ref)
            self.n_runs += cost.size
            self.n_failed_runs += int(np.isinf(cost).sum())
            total = total + ref.weight * cost.reshape(G.shape[0], len(self.plants))
        self.n_calls += G.shape[0]
        return total

    def __call__(self, X):
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        agg = self.problem.aggregate
        costs = self.scenario_costs(X)
        out = agg(costs, axis=-1, nominal_index=0 if agg.kind == "nominal" else None)
        out = np.atleast_1d(np.asarray(out, dtype=float))
        out = np.where(np.isnan(out), np.inf, out)
        return float(out[0]) if single else out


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
