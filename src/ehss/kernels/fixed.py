"""Fixed-step kernels: classical RK4 with the law re-evaluated in every stage (the converged
fine-step reference for chattering loops), and the digital controller under a zero-order
hold: u and the controller-state rates are computed once per sample period from the
measured signals (:func:`~ehss.kernels.common.sampled_control`) and held while the plant is
integrated with RK4 substeps; the controller states advance by one Euler step per sample
and are projected back into their admissible set (``project`` of the controller's module).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .._jit import LEAF
from ..controllers.registry import project_states
from ..plant import P_NTAIL, P_PD
from ..plants.registry import plant_only_rates
from .common import (
    M_NRHS,
    M_NSTEP,
    M_STATUS,
    M_TFAIL,
    NP,
    _check_state,
    _init_metrics,
    _record,
    _track_u,
    closed_loop,
    sampled_control,
)
from .settings import S_CAP, S_DT, S_DT_OBJ, S_HOLD, S_MAX_STEPS, S_NSUB, S_REFINE, S_T_FINAL
from .status import ST_MAXSTEPS


@nb.njit(**LEAF, inline="always")
def _plant_axpy(yt, y, a, k, tail):
    """yt = y + a k on the plant's states: the measured block and the tail from ``tail``
    (the controller's states stay held under the zero-order hold)."""
    for i in range(NP):
        yt[i] = y[i] + a * k[i]
    for i in range(tail, yt.shape[0]):
        yt[i] = y[i] + a * k[i]


@nb.njit(cache=True, error_model="numpy")  # as in the batch: see kernels/batch.py
def fixed_run(x0, pp, rp, cp, dp, s, X, U, m):
    """Fixed-step RK4 (continuous law) or zero-order hold (``s[S_HOLD]``) of period
    ``s[S_DT]`` [s]; the other arguments are :func:`ehss.kernels.sdirk.sdirk_run`'s.

    The step must divide the storage step dt_obj / refine (checked by the caller).
    """
    n = x0.shape[0]
    tail = n - int(pp[P_NTAIL])  # the plant's states after the controller's start here
    pd = pp[P_PD]
    rec = (X, U, m)
    dt = s[S_DT]
    hold = s[S_HOLD] != 0.0
    nsub = int(s[S_NSUB])
    cap = s[S_CAP]
    _init_metrics(m)
    y = x0.copy()
    yt = np.empty(n)
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    zd = np.empty(n)
    held = np.zeros(1)  # the delayed current of a one-sample computation delay [A]
    n_steps = int(round(s[S_T_FINAL] / dt))
    stride = int(round(s[S_DT_OBJ] / int(s[S_REFINE]) / dt))
    nrhs = 0
    # The budget bounds the continuous RK4 reference; a zero-order hold takes exactly one
    # step per sample period, a cost known before the run, and is never cut short.
    if n_steps > int(s[S_MAX_STEPS]) and not hold:
        m[M_STATUS] = ST_MAXSTEPS
        m[M_TFAIL] = 0.0
        return
    taken = 0
    for k in range(n_steps + 1):
        t = k * dt
        taken = k
        if hold:  # zd[NP:] = the held rates of the controller states
            u = sampled_control(k, t, y, pp, rp, cp, dp, zd, held)
        else:
            u = closed_loop(t, y, pp, rp, cp, dp, zd)
        nrhs += 1
        if k % stride == 0:
            _record(k // stride, t, y, u, rp, s, rec)
        _track_u(u, y, pd, m)
        if not _check_state(t, y, u, pd, cap, m):
            break
        if k == n_steps:
            break
        if hold:
            hs = dt / nsub
            for _ in range(nsub):
                ts = t
                plant_only_rates(ts, y, u, pp, k1)
                _plant_axpy(yt, y, 0.5 * hs, k1, tail)
                plant_only_rates(ts + 0.5 * hs, yt, u, pp, k2)
                _plant_axpy(yt, y, 0.5 * hs, k2, tail)
                plant_only_rates(ts + 0.5 * hs, yt, u, pp, k3)
                _plant_axpy(yt, y, hs, k3, tail)
                plant_only_rates(ts + hs, yt, u, pp, k4)
                for i in range(NP):
                    y[i] += hs / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                for i in range(tail, n):
                    y[i] += hs / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                t = ts + hs
            for i in range(NP, tail):
                y[i] += dt * zd[i]
            project_states(y[NP:], cp)
            nrhs += 4 * nsub
        else:
            for i in range(n):
                k1[i] = zd[i]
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
            nrhs += 3
    m[M_NSTEP] = taken
    m[M_NRHS] = nrhs
