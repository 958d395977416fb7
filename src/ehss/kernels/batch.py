"""Many closed loops in one compiled, thread-parallel call: one row per (gains, scenario).

The row kernels (``sdirk_run``, ``bdf_run``, ``rodas_run``, ``fixed_run``) are called here
with exactly the types :func:`ehss.simulate.simulate` calls them with, so that one compiled
specialisation of each serves both. Two things made them differ until 2026-12-18, and the
batch kernel compiled its own copy of all four (87 s of a fresh install's compilation, on a
2-core machine, against 36 s now): numba compiles the body of a ``prange`` loop with
``error_model="numpy"`` and its callees inherit that unless they set their own (so the row
kernels now set it: a division by zero gives inf or NaN, which the run's checks report as
status NONFINITE, instead of raising), and a literal ``1`` passed for ``refine`` is typed
``Literal[int](1)`` (so ``refine`` is now an argument). Results are bit-identical; the
batch's speed per row is unchanged within noise (docs/numerics.md).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .bdf import bdf_run
from .common import N_METRICS
from .fixed import fixed_run
from .rodas import rodas_run
from .sdirk import sdirk_run

METHOD_SDIRK, METHOD_FIXED, METHOD_RODAS, METHOD_BDF = 0, 1, 2, 3
# The error-controlled methods of ``Integrator.method`` and their codes here.
ADAPTIVE_METHODS = {"sdirk": METHOD_SDIRK, "rodas": METHOD_RODAS, "bdf": METHOD_BDF}


@nb.njit(cache=True, parallel=True)
def batch_run(
    X0, t_final, PP, rp, CP, DP, caps, method, rtol, atol, h_init, h_max, max_steps, max_rate,
    startup, dt, hold, nsub, dt_obj, refine, t_late, g1, g2, grid, XG, UG, out, dim=None,
):  # fmt: skip
    """Run row i with initial state X0[i], plant PP[i], controller CP[i], design DP[i].

    ``method``: METHOD_SDIRK, METHOD_FIXED (RK4 or ZOH) or METHOD_RODAS. ``caps[i]`` is the
    objective cap of row i (inf: none). ``out[i]`` gets the metrics; with ``grid`` the
    position [m] and applied current [A] on the objective grid go into XG[i], UG[i]
    (rows of a failed run hold what was reached, the rest is left as passed in).
    ``refine`` is 1 (a variable, so that the row kernels' specialisation is simulate's).
    ``dim``: the state size as a compile-time constant for SDIRK and BDF
    (:func:`ehss.kernels.linalg.size_tag`) or None.
    """
    n_rows = X0.shape[0]
    n = X0.shape[1]
    for i in nb.prange(n_rows):
        ns = XG.shape[1] if grid else 1
        # NaN, not np.empty: a run that ends before recording a sample (a step budget
        # refused at t = 0) must not hand uninitialised memory to the grid
        X = np.full((ns, n), np.nan)
        U = np.full(ns, np.nan)
        m = np.empty(N_METRICS)
        if method == METHOD_SDIRK:
            sdirk_run(
                X0[i], t_final, PP[i], rp, CP[i], DP[i], rtol, atol, h_init, h_max, max_steps,
                max_rate, startup, dt_obj, refine, t_late, g1, g2, caps[i], grid, X, U, m, dim,
            )  # fmt: skip
        elif method == METHOD_BDF:
            bdf_run(
                X0[i], t_final, PP[i], rp, CP[i], DP[i], rtol, atol, h_init, h_max, max_steps,
                max_rate, startup, dt_obj, refine, t_late, g1, g2, caps[i], grid, X, U, m, dim,
            )  # fmt: skip
        elif method == METHOD_RODAS:
            rodas_run(
                X0[i], t_final, PP[i], rp, CP[i], DP[i], rtol, atol, h_init, h_max, max_steps,
                max_rate, startup, dt_obj, refine, t_late, g1, g2, caps[i], grid, X, U, m,
            )  # fmt: skip
        else:
            fixed_run(
                X0[i], t_final, PP[i], rp, CP[i], DP[i], dt, hold, nsub, max_steps,
                dt_obj, refine, t_late, g1, g2, caps[i], grid, X, U, m,
            )  # fmt: skip
        out[i, :] = m
        if grid:
            for j in range(ns):
                XG[i, j] = X[j, 0]
                UG[i, j] = U[j]
