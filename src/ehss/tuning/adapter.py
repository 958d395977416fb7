"""The optimizer adapter: a closed loop as an objective ``f(X) -> Obj`` for ABC and friends."""

from __future__ import annotations

import numpy as np

from ..objective import METRIC_INDEX, Objective
from ..simulate import Integrator, simulate_batch

__all__ = ["ClosedLoopObjective"]


class ClosedLoopObjective:
    """Vectorized objective for the optimizer: ``f(X) -> Obj`` for rows X of the controller's
    gains (``controller.gains_type.NAMES`` order, in their units).

    Calls :func:`ehss.simulate.simulate_batch` once per batch; failed candidates score +inf.
    Picklable (plain dataclasses inside), so it also runs on process pools and Dask workers.

    It implements the optimizer's bounded-evaluation protocol (docs/optimizer.md):
    :meth:`bounded` stops each run once its partial Obj, a running sum of non-negative terms,
    reaches the row's cap, so ``bee_colony`` abandons losing trials early with an unchanged
    trajectory. Counters: ``n_calls`` (rows evaluated), ``n_failed`` (rows that failed, an
    abandoned row is no failure), ``n_abandoned`` (rows stopped at their cap) and
    ``simulated_time`` [s] (closed-loop time integrated over all rows: ``t_final`` for a
    complete run, the stop time for a failed or abandoned one).

    ``deterministic = True`` (the optimizer's memo protocol): a row's value depends on the
    row alone, so ``bee_colony`` answers repeated points from its memo.
    """

    deterministic = True

    def __init__(self, plant, controller, reference, *, objective=None, integrator=None):
        self.plant = plant
        self.controller = controller
        self.reference = reference
        self.objective = objective or Objective()
        self.integrator = integrator or Integrator()
        self.n_calls = 0
        self.n_failed = 0
        self.n_abandoned = 0
        self.simulated_time = 0.0

    def batch(self, X, caps=None):
        """The :class:`~ehss.simulate.BatchResult` of the rows of ``X`` (optional caps)."""
        X = np.atleast_2d(X)
        res = simulate_batch(
            self.plant, self.controller, self.reference, X,
            objective=self.objective, integrator=self.integrator, caps=caps,
        )  # fmt: skip
        abandoned = res.abandoned
        stop = res.metrics[:, METRIC_INDEX["failure_time"]]
        self.n_calls += len(res.objective)
        self.n_failed += int((~res.success & ~abandoned).sum())
        self.n_abandoned += int(abandoned.sum())
        self.simulated_time += float(
            np.where(res.success | np.isnan(stop), self.objective.t_final, stop).sum()
        )
        return res

    def __call__(self, X):
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:
            return float(self.batch(X[None, :]).objective[0])
        return self.batch(X).objective

    def bounded(self, X, caps):
        """Obj of each row where it is ``< caps[i]``, else a lower bound ``>= caps[i]``.

        Parameters
        ----------
        X : array (n, n_gains) or (n_gains,)
            Gain rows (the controller's gains in ``gains_type.NAMES`` order, in their units);
            a single row gives a float.
        caps : array (n,) or float
            Objective caps [m^2 + A^2]; ``inf`` for none. A run stops once its partial Obj
            reaches its cap and reports that partial sum (status "abandoned").

        Returns
        -------
        ndarray (n,) or float
            Exactly what ``self(X)`` returns where that is below the cap (the cap check
            does not change the integration); +inf for failed runs.
        """
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:
            return float(self.batch(X[None, :], np.atleast_1d(caps)).objective[0])
        return self.batch(X, np.asarray(caps, dtype=float)).objective
