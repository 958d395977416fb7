"""Fixed-step kernels: classical RK4 with the law re-evaluated in every stage (the converged
fine-step reference for chattering loops), and the digital controller under a zero-order
hold: u and the controller-state rates are computed once per sample period from the
measured signals (:func:`~ehss.kernels.common.sampled_control`) and held while the plant is
integrated with RK4 substeps; the controller states advance by one Euler step per sample
and are projected back into their admissible set (``project`` of the controller's module).

The zero-order hold runs rows in lockstep (:func:`zoh_lanes`): one sample of every row,
then each RK4 stage of every row. One row's sample is a chain of dependent operations (the
plant's stages, the law), which the processor runs one after another; the rows' chains
are independent and overlap. Each row does the same operations in the same order as it
would alone (docs/tuning.md, "The digital loop's cost").
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .._jit import LEAF
from ..controllers.registry import project_states
from ..plant import P_NTAIL, P_PD, hash_normal
from ..plants.registry import plant_only_rates
from .common import (
    M_NRHS,
    M_NSTEP,
    M_STATUS,
    M_TFAIL,
    N_METRICS,
    NP,
    _check_state,
    _init_metrics,
    _record,
    _track_u,
    closed_loop,
    sampled_control,
)
from .settings import (
    S_CAP,
    S_DT,
    S_DT_OBJ,
    S_HOLD,
    S_MAX_STEPS,
    S_NSEED,
    S_NSUB,
    S_REFINE,
    S_T_FINAL,
)
from .status import ST_MAXSTEPS


@nb.njit(**LEAF, inline="always")
def _plant_axpy(yt, y, a, k, tail):
    """yt = y + a k on the plant's states: the measured block and the tail from ``tail``
    (the controller's states stay held under the zero-order hold)."""
    for i in range(NP):
        yt[i] = y[i] + a * k[i]
    for i in range(tail, yt.shape[0]):
        yt[i] = y[i] + a * k[i]


# Rows of a zero-order-hold batch run in one lockstep loop: 2 rows take 0.49x the time
# per row of one (the chains overlap), 4 rows 0.48x and 8 rows 0.49x; 4 leaves room for rows
# that stop early (docs/tuning.md, "The digital loop's cost").
LANES = 4


@nb.njit(cache=True)
def noise_table(seed, n):
    """The sensors' standard normals hash_normal(seed, k, channel) of samples k < n and the
    four channels (position, velocity, load pressure, acceleration) as an (n, 4) array."""
    out = np.empty((n, 4))
    for k in range(n):
        for c in range(4):
            out[k, c] = hash_normal(seed, k, c)
    return out


@nb.njit(**LEAF, inline="always")
def _rk4_stage(t, Y, YT, K, a, U, PP, alive, tail):
    """One stage of every live row: YT[l] = Y[l] + a K[l] on the plant's states, then the
    rates at (t, YT[l]) into the next K (``K`` is (k_in, k_out))."""
    k_in, k_out = K
    for l in range(Y.shape[0]):
        if alive[l]:
            _plant_axpy(YT[l], Y[l], a, k_in[l], tail)
            plant_only_rates(t, YT[l], U[l], PP[l], k_out[l])


@nb.njit(**LEAF)
def _zoh_steps(Y, work, loop, S, rec, noise, alive):
    """The zero-order hold over the rows of ``Y`` (each row's initial state, advanced in
    place). ``work``: (YT, K1, K2, K3, K4, ZD, HELD, U), each with a row per run; ``loop``:
    (PP, rp, CP, DP); ``S``: the rows' settings (they share all but the cap); ``rec``: (X, U,
    M), their stored samples and metrics; ``noise``: the shared sensor-noise table
    (:func:`noise_table` drawn with seed S[0, S_NSEED]); ``alive``: True for every row."""
    YT, K1, K2, K3, K4, ZD, HELD, UL = work
    PP, rp, CP, DP = loop
    XR, UR, MR = rec
    n_rows, n = Y.shape
    s = S[0]
    tail = n - int(PP[0, P_NTAIL])  # the plant's states after the controller's start here
    dt = s[S_DT]
    nsub = int(s[S_NSUB])
    nseed = int(s[S_NSEED])
    n_steps = int(round(s[S_T_FINAL] / dt))
    stride = int(round(s[S_DT_OBJ] / int(s[S_REFINE]) / dt))
    hs = dt / nsub
    n_alive = n_rows
    for k in range(n_steps + 1):
        t = k * dt
        for l in range(n_rows):
            if not alive[l]:
                continue
            y = Y[l]
            m = MR[l]
            pd = PP[l, P_PD]
            u = sampled_control(k, t, y, PP[l], rp, CP[l], DP[l], ZD[l], HELD[l], noise, nseed)
            UL[l] = u
            if k % stride == 0:
                _record(k // stride, t, y, u, rp, S[l], (XR[l], UR[l], m))
            _track_u(u, y, pd, m)
            if not _check_state(t, y, u, pd, S[l, S_CAP], m) or k == n_steps:
                alive[l] = False
                n_alive -= 1
                m[M_NSTEP] = k  # a row that stops at sample k took k steps and k + 1 laws
                m[M_NRHS] = k + 1 + 4 * nsub * k
        if n_alive == 0:
            break
        for _ in range(nsub):
            ts = t
            for l in range(n_rows):
                if alive[l]:
                    plant_only_rates(ts, Y[l], UL[l], PP[l], K1[l])
            _rk4_stage(ts + 0.5 * hs, Y, YT, (K1, K2), 0.5 * hs, UL, PP, alive, tail)
            _rk4_stage(ts + 0.5 * hs, Y, YT, (K2, K3), 0.5 * hs, UL, PP, alive, tail)
            _rk4_stage(ts + hs, Y, YT, (K3, K4), hs, UL, PP, alive, tail)
            for l in range(n_rows):
                if alive[l]:
                    y, k1, k2, k3, k4 = Y[l], K1[l], K2[l], K3[l], K4[l]
                    for i in range(NP):
                        y[i] += hs / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                    for i in range(tail, n):
                        y[i] += hs / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            t = ts + hs
        for l in range(n_rows):
            if alive[l]:
                for i in range(NP, tail):
                    Y[l, i] += dt * ZD[l, i]
                project_states(Y[l, NP:], CP[l])


@nb.njit(cache=True, error_model="numpy")  # as in the batch: see kernels/batch.py
def zoh_lanes(X0, PP, rp, CP, DP, S, X, U, M, noise):
    """Digital controllers under a zero-order hold, the rows in lockstep: row l from X0[l]
    with plant PP[l], controller CP[l], design DP[l] and settings S[l] (shared but for the
    cap S[l, S_CAP]). X[l], U[l] receive its stored samples (as ``fixed_run``'s X, U) and
    M[l] its metrics; ``noise``: the sensor-noise table of seed S[0, S_NSEED] (an empty
    (0, 4) table with -1: every draw computed)."""
    n_rows, n = X0.shape
    Y = X0.copy()
    for l in range(n_rows):
        _init_metrics(M[l])
    work = (np.empty((n_rows, n)), np.empty((n_rows, n)), np.empty((n_rows, n)),
            np.empty((n_rows, n)), np.empty((n_rows, n)), np.empty((n_rows, n)),
            np.zeros((n_rows, 1)), np.empty(n_rows))  # fmt: skip
    # the delayed current of a one-sample computation delay [A] starts at 0 (HELD)
    _zoh_steps(Y, work, (PP, rp, CP, DP), S, (X, U, M), noise, np.ones(n_rows, np.bool_))


@nb.njit(cache=True, error_model="numpy")  # as in the batch: see kernels/batch.py
def fixed_run(x0, pp, rp, cp, dp, s, X, U, m, noise):
    """Fixed-step RK4 (continuous law) or zero-order hold (``s[S_HOLD]``) of period
    ``s[S_DT]`` [s]; ``noise`` is the hold's sensor-noise table (:func:`zoh_lanes`); the
    other arguments are :func:`ehss.kernels.sdirk.sdirk_run`'s.

    The step must divide the storage step dt_obj / refine (checked by the caller). The hold
    is :func:`zoh_lanes` with one row.
    """
    n = x0.shape[0]
    if s[S_HOLD] != 0.0:
        M = np.empty((1, N_METRICS))
        zoh_lanes(x0.reshape((1, n)), pp.reshape((1, pp.shape[0])), rp,
                  cp.reshape((1, cp.shape[0])), dp.reshape((1, dp.shape[0])),
                  s.reshape((1, s.shape[0])), X.reshape((1, X.shape[0], n)),
                  U.reshape((1, U.shape[0])), M, noise)  # fmt: skip
        m[:] = M[0]
        return
    _init_metrics(m)
    y = x0.copy()
    yt = np.empty(n)
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    dt = s[S_DT]
    n_steps = int(round(s[S_T_FINAL] / dt))
    stride = int(round(s[S_DT_OBJ] / int(s[S_REFINE]) / dt))
    pd = pp[P_PD]
    rec = (X, U, m)
    cap = s[S_CAP]
    if n_steps > int(s[S_MAX_STEPS]):  # the budget bounds the continuous RK4 reference
        m[M_STATUS] = ST_MAXSTEPS
        m[M_TFAIL] = 0.0
        return
    taken = 0
    for k in range(n_steps + 1):
        t = k * dt
        taken = k
        u = closed_loop(t, y, pp, rp, cp, dp, k1)
        if k % stride == 0:
            _record(k // stride, t, y, u, rp, s, rec)
        _track_u(u, y, pd, m)
        if not _check_state(t, y, u, pd, cap, m):
            break
        if k == n_steps:
            break
        for i in range(n):
            yt[i] = y[i] + 0.5 * dt * k1[i]
        closed_loop(t + 0.5 * dt, yt, pp, rp, cp, dp, k2)
        for i in range(n):
            yt[i] = y[i] + 0.5 * dt * k2[i]
        closed_loop(t + 0.5 * dt, yt, pp, rp, cp, dp, k3)
        for i in range(n):
            yt[i] = y[i] + dt * k3[i]
        closed_loop(t + dt, yt, pp, rp, cp, dp, k4)
        for i in range(n):
            y[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    m[M_NSTEP] = taken
    m[M_NRHS] = 1 + 4 * taken
