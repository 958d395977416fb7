"""Many closed loops in one compiled, thread-parallel call: one row per (gains, scenario).

The row kernels (``sdirk_run``, ``bdf_run``, ``rodas_run``, ``fixed_run``) are called here
with exactly the types :func:`ehss.simulate.simulate` calls them with, so that one compiled
specialisation of each serves both. numba compiles the body of a ``prange`` loop with
``error_model="numpy"`` and its callees inherit that unless they set their own, so the row
kernels set it (a division by zero gives inf or NaN, which the run's checks report as
status NONFINITE, instead of raising); every count and flag of a row reaches the kernels
in its settings row (kernels/settings.py), so no literal argument is typed differently
here (docs/numerics.md).

Rows under a zero-order hold run :data:`~ehss.kernels.fixed.LANES` at a time in lockstep
(:func:`~ehss.kernels.fixed.zoh_lanes`), each the same operations in the same order as it
would alone.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .bdf import bdf_run
from .common import N_METRICS
from .fixed import LANES, fixed_run, zoh_lanes
from .rodas import rodas_run
from .sdirk import sdirk_run
from .settings import (
    METHOD_BDF,
    METHOD_FIXED,
    METHOD_RODAS,
    METHOD_SDIRK,
    N_SETTINGS,
    S_CAP,
    S_HOLD,
    S_METHOD,
    S_STORE,
)


@nb.njit(cache=True)
def _lockstep(S):
    """True when every row is a zero-order hold with row 0's settings but for the cap."""
    for i in range(S.shape[0]):
        if S[i, S_METHOD] != METHOD_FIXED or S[i, S_HOLD] == 0.0:
            return False
        for c in range(N_SETTINGS):
            if c != S_CAP and S[i, c] != S[0, c]:
                return False
    return True


@nb.njit(cache=True, parallel=True)
def batch_run(X0, PP, rp, CP, DP, atol, S, XG, UG, out, noise, dim=None):
    """Run row i with initial state X0[i], plant PP[i], controller CP[i], design DP[i] and
    settings S[i] (kernels/settings.py: the method ``S[i, S_METHOD]``, its objective cap
    ``S[i, S_CAP]``, inf for none, and ``S[i, S_STORE]``, whether the grid is kept).

    ``out[i]`` gets the metrics; where the grid is kept the position [m] and applied
    current [A] on the objective grid go into XG[i], UG[i] (rows of a failed run hold what
    was reached, the rest is left as passed in). ``dim``: the state size as a compile-time
    constant for SDIRK and BDF (:func:`ehss.kernels.linalg.size_tag`) or None. ``noise``:
    the zero-order hold's sensor-noise table (:func:`ehss.kernels.fixed.noise_table` of
    seed ``S[i, S_NSEED]``; an empty (0, 4) array with -1 for none).
    """
    n_rows = X0.shape[0]
    n = X0.shape[1]
    if n_rows > 0 and _lockstep(S):
        grid = S[0, S_STORE] != 0.0
        ns = XG.shape[1] if grid else 1
        for c in nb.prange((n_rows + LANES - 1) // LANES):
            lo = c * LANES
            hi = min(lo + LANES, n_rows)
            X = np.full((hi - lo, ns, n), np.nan)  # NaN: as below
            U = np.full((hi - lo, ns), np.nan)
            M = np.empty((hi - lo, N_METRICS))
            zoh_lanes(X0[lo:hi], PP[lo:hi], rp, CP[lo:hi], DP[lo:hi], S[lo:hi], X, U, M, noise)
            for r in range(hi - lo):
                out[lo + r, :] = M[r]
                if grid:
                    for j in range(ns):
                        XG[lo + r, j] = X[r, j, 0]
                        UG[lo + r, j] = U[r, j]
        return
    for i in nb.prange(n_rows):
        s = S[i]
        grid = s[S_STORE] != 0.0
        method = int(s[S_METHOD])
        ns = XG.shape[1] if grid else 1
        # NaN, not np.empty: a run that ends before recording a sample (a step budget
        # refused at t = 0) must not hand uninitialised memory to the grid
        X = np.full((ns, n), np.nan)
        U = np.full(ns, np.nan)
        m = np.empty(N_METRICS)
        if method == METHOD_SDIRK:
            sdirk_run(X0[i], PP[i], rp, CP[i], DP[i], atol, s, X, U, m, dim)
        elif method == METHOD_BDF:
            bdf_run(X0[i], PP[i], rp, CP[i], DP[i], atol, s, X, U, m, dim)
        elif method == METHOD_RODAS:
            rodas_run(X0[i], PP[i], rp, CP[i], DP[i], atol, s, X, U, m)
        else:
            fixed_run(X0[i], PP[i], rp, CP[i], DP[i], s, X, U, m, noise)
        out[i, :] = m
        if grid:
            for j in range(ns):
                XG[i, j] = X[j, 0]
                UG[i, j] = U[j]
