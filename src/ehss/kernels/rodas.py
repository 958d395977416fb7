"""Hairer & Wanner's RODAS (Rosenbrock, order 4(3), 6 stages, L-stable, stiffly accurate)
with the coefficients of ``rodas.f`` (METH = 1), a finite-difference Jacobian, Gustafsson's
predictive step-size control and the method's third-order dense output, so steps are chosen
by accuracy alone and the objective grid is read off the dense output. Fast on smooth loops
(the certainty-equivalence variant), very slow on the paper variant (kept for comparison).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .._jit import LEAF
from ..plant import P_PD
from .common import (
    M_NREJ,
    M_NRHS,
    M_NSTEP,
    M_STATUS,
    M_TFAIL,
    _check_state,
    _rate_ok,
    _record,
    _track_u,
    closed_loop,
    control_only,
    fd_jacobian,
    grid_size,
    start_run,
)
from .linalg import _lu, _solve
from .settings import S_CAP, S_H_INIT, S_H_MAX, S_MAX_RATE, S_MAX_STEPS, S_RTOL
from .status import ST_MAXSTEPS, ST_UNDERFLOW

# RODAS (rodas.f, METH = 1) coefficients.
_C2, _C3, _C4 = 0.386, 0.21, 0.63
_D1, _D2, _D3, _D4 = 0.25, -0.1043, 0.1035, -0.3620000000000023e-01
_A21 = 0.1544000000000000e01
_A31, _A32 = 0.9466785280815826e00, 0.2557011698983284e00
_A41, _A42, _A43 = 0.3314825187068521e01, 0.2896124015972201e01, 0.9986419139977817e00
_A51, _A52, _A53, _A54 = (
    0.1221224509226641e01,
    0.6019134481288629e01,
    0.1253708332932087e02,
    -0.6878860361058950e00,
)
_C21 = -0.5668800000000000e01
_C31, _C32 = -0.2430093356833875e01, -0.2063599157091915e00
_C41, _C42, _C43 = -0.1073529058151375e00, -0.9594562251023355e01, -0.2047028614809616e02
_C51, _C52, _C53, _C54 = (
    0.7496443313967647e01,
    -0.1024680431464352e02,
    -0.3399990352819905e02,
    0.1170890893206160e02,
)
_C61, _C62, _C63, _C64, _C65 = (
    0.8083246795921522e01,
    -0.7981132988064893e01,
    -0.3152159432874371e02,
    0.1631930543123136e02,
    -0.6058818238834054e01,
)
_GAM = 0.25
_D21, _D22, _D23, _D24, _D25 = (
    0.1012623508344586e02,
    -0.7487995877610167e01,
    -0.3480091861555747e02,
    -0.7992771707568823e01,
    0.1025137723295662e01,
)
_D31, _D32, _D33, _D34, _D35 = (
    -0.6762803392801253e00,
    0.6087714651680015e01,
    0.1643084320892478e02,
    0.2476722511418386e02,
    -0.6594389125716872e01,
)


@nb.njit(**LEAF)
def _stages(t, h, y, loop, atol, rtol, ws):
    """RODAS's six stages of the step [t, t + h] from y, on the Jacobian J and df/dt ``ft``
    in ``ws``; the new state into ``ynew``, the stages into k1 .. k6.

    Returns (err, RHS evaluations): err is the error estimate [1], inf where the iteration
    matrix is singular."""
    (f0, ft, fp, yt, ynew, k1, k2, k3, k4, k5, k6), (J, E), piv = ws
    pp, rp, cp, dp = loop
    n = y.shape[0]
    fac = 1.0 / (_GAM * h)
    for i in range(n):
        for c in range(n):
            E[i, c] = -J[i, c]
        E[i, i] += fac
    if not _lu(E, piv):
        return math.inf, 0
    for i in range(n):
        k1[i] = f0[i] + h * _D1 * ft[i]
    _solve(E, piv, k1)
    for i in range(n):
        yt[i] = y[i] + _A21 * k1[i]
    closed_loop(t + _C2 * h, yt, pp, rp, cp, dp, fp)
    for i in range(n):
        k2[i] = fp[i] + h * _D2 * ft[i] + _C21 * k1[i] / h
    _solve(E, piv, k2)
    for i in range(n):
        yt[i] = y[i] + _A31 * k1[i] + _A32 * k2[i]
    closed_loop(t + _C3 * h, yt, pp, rp, cp, dp, fp)
    for i in range(n):
        k3[i] = fp[i] + h * _D3 * ft[i] + (_C31 * k1[i] + _C32 * k2[i]) / h
    _solve(E, piv, k3)
    for i in range(n):
        yt[i] = y[i] + _A41 * k1[i] + _A42 * k2[i] + _A43 * k3[i]
    closed_loop(t + _C4 * h, yt, pp, rp, cp, dp, fp)
    for i in range(n):
        k4[i] = fp[i] + h * _D4 * ft[i] + (_C41 * k1[i] + _C42 * k2[i] + _C43 * k3[i]) / h
    _solve(E, piv, k4)
    for i in range(n):
        yt[i] = y[i] + _A51 * k1[i] + _A52 * k2[i] + _A53 * k3[i] + _A54 * k4[i]
    closed_loop(t + h, yt, pp, rp, cp, dp, fp)
    for i in range(n):
        k5[i] = fp[i] + (_C51 * k1[i] + _C52 * k2[i] + _C53 * k3[i] + _C54 * k4[i]) / h
    _solve(E, piv, k5)
    for i in range(n):
        yt[i] += k5[i]
    closed_loop(t + h, yt, pp, rp, cp, dp, fp)
    for i in range(n):
        k6[i] = (
            fp[i]
            + (_C61 * k1[i] + _C62 * k2[i] + _C63 * k3[i] + _C64 * k4[i] + _C65 * k5[i])
            / h
        )
    _solve(E, piv, k6)
    err = 0.0
    for i in range(n):
        ynew[i] = yt[i] + k6[i]
        sk = atol[i] + rtol * max(abs(y[i]), abs(ynew[i]))
        err += (k6[i] / sk) ** 2
    return math.sqrt(err / n), 5


@nb.njit(**LEAF)
def _dense_to_grid(j_next, t, h, y, loop, s, rec, ws):
    """Record the grid points in (t, t + h] of the accepted step from its third-order
    dense output, u from the law there. Returns (the next grid index, RHS evaluations)."""
    (f0, ft, fp, yt, ynew, k1, k2, k3, k4, k5, k6), mats, piv = ws
    pp, rp, cp, dp = loop
    n = y.shape[0]
    n_out, dt_store = grid_size(s)
    nrhs = 0
    t_new = t + h
    while j_next <= n_out and j_next * dt_store <= t_new * (1.0 + 1e-13):
        tj = j_next * dt_store
        sj = (tj - t) / h
        s1 = 1.0 - sj
        for i in range(n):
            c3 = _D21 * k1[i] + _D22 * k2[i] + _D23 * k3[i] + _D24 * k4[i] + _D25 * k5[i]
            c4 = _D31 * k1[i] + _D32 * k2[i] + _D33 * k3[i] + _D34 * k4[i] + _D35 * k5[i]
            yt[i] = y[i] * s1 + sj * (ynew[i] + s1 * (c3 + sj * c4))
        uj = control_only(tj, yt, pp, rp, cp, dp, fp)
        nrhs += 1
        _record(j_next, tj, yt, uj, rp, s, rec)
        j_next += 1
    return j_next, nrhs


@nb.njit(cache=True, error_model="numpy")  # as in the batch: see kernels/batch.py
def rodas_run(x0, pp, rp, cp, dp, atol, s, X, U, m):
    """Integrate the closed loop with RODAS on [0, t_final]; metrics into ``m``.

    The arguments are :func:`ehss.kernels.sdirk.sdirk_run`'s (no ``dim``: RODAS, off the
    tuning path, has one generic version); ``s[S_STARTUP]`` (SDIRK's BDF start-up) is not
    used: RODAS runs from t = 0."""
    n = x0.shape[0]
    pd = pp[P_PD]
    loop = (pp, rp, cp, dp)
    rec = (X, U, m)
    rtol = s[S_RTOL]
    max_steps = int(s[S_MAX_STEPS])
    f0 = np.empty(n)
    ft = np.empty(n)
    fp = np.empty(n)
    yt = np.empty(n)
    ynew = np.empty(n)
    vec = (f0, ft, fp, yt, ynew, np.empty(n), np.empty(n), np.empty(n), np.empty(n),
           np.empty(n), np.empty(n))  # fmt: skip
    J = np.empty((n, n))
    ws = (vec, (J, np.empty((n, n))), np.empty(n, dtype=np.int64))
    sq = math.sqrt(2.220446049250313e-16)

    y, u, n_out, dt_store, ok = start_run(x0, loop, s, rec, f0)
    if not ok:
        return
    win = np.array([-1.0, 0.0])
    t = 0.0
    nrhs = 1
    j_next = 1
    h = s[S_H_INIT]
    h_old = h
    err_old = 1.0
    first = True
    reject = False
    nstep = 0
    nrej = 0
    while j_next <= n_out:
        if nstep >= max_steps:
            m[M_STATUS] = ST_MAXSTEPS
            m[M_TFAIL] = t
            break
        # Jacobian by forward differences, and df/dt for the non-autonomous reference.
        fd_jacobian(t, y, f0, loop, atol, rtol, J, yt, fp)
        dtt = sq * max(t, 1.0)
        closed_loop(t + dtt, y, pp, rp, cp, dp, fp)
        for i in range(n):
            ft[i] = (fp[i] - f0[i]) / dtt
        nrhs += n + 1
        t_end = n_out * dt_store
        while True:
            h = min(h, s[S_H_MAX], t_end - t)
            if h < 1e-14 * max(1.0, t):
                m[M_STATUS] = ST_UNDERFLOW
                m[M_TFAIL] = t
                m[M_NSTEP], m[M_NREJ], m[M_NRHS] = nstep, nrej, nrhs
                return
            err, used = _stages(t, h, y, loop, atol, rtol, ws)
            nrhs += used
            if not math.isfinite(err):
                h *= 0.2
                reject = True
                nrej += 1
                continue
            # Gustafsson predictive step-size control (Hairer & Wanner IV.8).
            fac = max(1.0 / 6.0, min(5.0, err**0.25 / 0.9))
            h_new = h / fac
            if err <= 1.0:
                if not first:
                    facp = (h_old / h) * (err * err / err_old) ** 0.25 / 0.9
                    facp = max(1.0 / 6.0, min(5.0, facp))
                    fac = max(fac, facp)
                    h_new = h / fac
                first = False
                h_old = h
                err_old = max(0.01, err)
                if reject:
                    h_new = min(h_new, h)
                reject = False
                break
            h = h_new
            reject = True
            nrej += 1
        # Accepted: dense output onto the grid points in (t, t + h].
        j_next, used = _dense_to_grid(j_next, t, h, y, loop, s, rec, ws)
        nrhs += used
        t = t + h
        y[:] = ynew
        nstep += 1
        u = closed_loop(t, y, pp, rp, cp, dp, f0)
        nrhs += 1
        _track_u(u, y, pd, m)
        if not (_check_state(t, y, u, pd, s[S_CAP], m)
                and _rate_ok(t, nstep, win, s[S_MAX_RATE], m)):  # fmt: skip
            break
        h = h_new
    m[M_NSTEP], m[M_NREJ], m[M_NRHS] = nstep, nrej, nrhs
