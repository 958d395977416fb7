"""Compiled integrators of the closed loop (private; the public entry is ehss.simulate).

Three kernels share one bookkeeping routine (:func:`_record`) that samples the solution on
the output grid, accumulates the objective and metrics, and stores the time series:

- :func:`sdirk_run` -- SDIRK4 (Hairer & Wanner IV.6, L-stable, stiffly accurate, order
  4(3)) with simplified Newton iterations on each stage and a filtered error estimate; the
  default. Newton, unlike a Rosenbrock linearisation, copes with the paper variant's
  boundary layer M^2 h / (M |h| + eps), whose curvature is extreme, and with the orifice
  law pinned at supply pressure.
- :func:`rodas_run` -- Hairer & Wanner's RODAS (Rosenbrock, order 4(3), 6 stages,
  L-stable, stiffly accurate) with the coefficients of ``rodas.f`` (METH = 1), a
  finite-difference Jacobian, Gustafsson's predictive step-size control and the method's
  third-order dense output, so steps are chosen by accuracy alone and the 0.01 s objective
  grid is read off the dense output. The loop is stiff (PAPER-SPEC 7): fast modes reach
  -4e5 1/s, which an explicit method must resolve but an L-stable one steps over.
- :func:`fixed_run` -- classical RK4 at a fixed step with the control law re-evaluated in
  every stage (a converged fine-step reference for chattering loops), or, with ``hold``,
  the plant under a zero-order hold: u and the estimate rates are computed once per sample
  period and held (the estimates advance by one Euler step per sample, clipped to the
  projection box).

Non-smooth terms (|h|, sign(u), the projection) are left to the step-size control: a step
that straddles a kink has a large error estimate and is rejected and shortened.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .controllers import backstepping as _bs
from .controllers import control_law
from .plant import P_PD, plant_rhs
from .references import reference_eval

# Metric slots (see simulate.METRICS for names and units).
M_OBJ, M_SE1, M_SU2, M_ISE, M_IAE, M_LATE, M_SS, M_UMAX, M_TV, M_PMAX = range(10)
M_NSTEP, M_NREJ, M_NRHS, M_STATUS, M_TFAIL, M_UPREV = range(10, 16)
N_METRICS = 16

# |xi3| may exceed P_d by this fraction before a run counts as failed: the clamped orifice
# law stops the valve flow at P_d, so a smaller excess is integration error, not physics.
PRESSURE_MARGIN = 1e-4

ST_OK, ST_PRESSURE, ST_NONFINITE, ST_UNDERFLOW, ST_MAXSTEPS = 0, 1, 2, 3, 4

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


@nb.njit(cache=True)
def closed_loop(t, x, pp, rp, cp, out):
    """Write x' of plant + controller states into ``out``; return u [A]."""
    u = control_law(t, x, cp, pp, rp, out[3:])
    plant_rhs(t, x, u, pp, out)
    return u


@nb.njit(cache=True)
def control_only(t, x, pp, rp, cp, scratch):
    return control_law(t, x, cp, pp, rp, scratch[3:])


@nb.njit(cache=True)
def _init_metrics(m):
    m[:] = 0.0
    m[M_TFAIL] = np.nan
    m[M_UPREV] = np.nan


@nb.njit(cache=True)
def _record(j, t, y, u, rp, dt_obj, refine, t_late, g1, g2, store, X, U, m):
    """Sample point j (time t) of the output grid: objective, metrics, storage."""
    if store:
        X[j, :] = y
        U[j] = u
    if j > 0 and j % refine == 0:
        r = reference_eval(t, rp)[0]
        e1 = y[0] - r
        m[M_SE1] += e1 * e1
        m[M_SU2] += u * u
        m[M_OBJ] += g1 * e1 * e1 + g2 * u * u
        m[M_ISE] += e1 * e1 * dt_obj
        m[M_IAE] += abs(e1) * dt_obj
        if t > t_late and abs(e1) > m[M_LATE]:
            m[M_LATE] = abs(e1)
        m[M_SS] = e1


@nb.njit(cache=True)
def _track_u(u, y, pd, m):
    """Per accepted step: peak current, total variation of u, peak |xi3| / P_d."""
    if abs(u) > m[M_UMAX]:
        m[M_UMAX] = abs(u)
    if not math.isnan(m[M_UPREV]):
        m[M_TV] += abs(u - m[M_UPREV])
    m[M_UPREV] = u
    p = abs(y[2]) / pd
    if p > m[M_PMAX]:
        m[M_PMAX] = p


@nb.njit(cache=True)
def _check_state(t, y, pd, m):
    """Flag a failed run: non-finite state or |xi3| >= P_d (PAPER-SPEC 1, 5)."""
    for i in range(y.shape[0]):
        if not math.isfinite(y[i]):
            m[M_STATUS] = ST_NONFINITE
            m[M_TFAIL] = t
            return False
    if abs(y[2]) >= pd * (1.0 + PRESSURE_MARGIN):
        m[M_STATUS] = ST_PRESSURE
        m[M_TFAIL] = t
        return False
    return True


@nb.njit(cache=True)
def _lu(a, piv):
    """In-place LU with partial pivoting of a small dense matrix; False if singular."""
    n = a.shape[0]
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                p = i
        if big == 0.0 or not math.isfinite(big):
            return False
        piv[k] = p
        if p != k:
            for j in range(n):
                tmp = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = tmp
        inv = 1.0 / a[k, k]
        for i in range(k + 1, n):
            a[i, k] *= inv
            f = a[i, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= f * a[k, j]
    return True


@nb.njit(cache=True)
def _solve(a, piv, b):
    """Solve in place with the factors of :func:`_lu`."""
    n = a.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
    for i in range(n):
        s = b[i]
        for j in range(i):
            s -= a[i, j] * b[j]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= a[i, j] * b[j]
        b[i] = s / a[i, i]


@nb.njit(cache=True)
def rodas_run(
    x0, t_final, pp, rp, cp, rtol, atol, h_init, h_max, max_steps,
    dt_obj, refine, t_late, g1, g2, store, X, U, m,
):  # fmt: skip
    """Integrate the closed loop with RODAS on [0, t_final]; metrics into ``m``."""
    n = x0.shape[0]
    pd = pp[P_PD]
    _init_metrics(m)
    y = x0.copy()
    f0 = np.empty(n)
    ft = np.empty(n)
    fp = np.empty(n)
    yt = np.empty(n)
    ynew = np.empty(n)
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    k5 = np.empty(n)
    k6 = np.empty(n)
    J = np.empty((n, n))
    E = np.empty((n, n))
    piv = np.empty(n, dtype=np.int64)
    sq = math.sqrt(2.220446049250313e-16)

    t = 0.0
    u = closed_loop(t, y, pp, rp, cp, f0)
    nrhs = 1
    _record(0, t, y, u, rp, dt_obj, refine, t_late, g1, g2, store, X, U, m)
    _track_u(u, y, pd, m)
    n_out = int(round(t_final / dt_obj)) * refine
    dt_store = dt_obj / refine
    j_next = 1
    h = h_init
    h_old = h
    err_old = 1.0
    first = True
    reject = False
    nstep = 0
    nrej = 0
    if not _check_state(t, y, pd, m):
        m[M_NRHS] = nrhs
        return
    while j_next <= n_out:
        if nstep >= max_steps:
            m[M_STATUS] = ST_MAXSTEPS
            m[M_TFAIL] = t
            break
        # Jacobian by forward differences, and df/dt for the non-autonomous reference.
        for c in range(n):
            yt[:] = y
            d = sq * max(abs(y[c]), atol[c] / rtol)
            yt[c] += d
            closed_loop(t, yt, pp, rp, cp, fp)
            for i in range(n):
                J[i, c] = (fp[i] - f0[i]) / d
        dtt = sq * max(t, 1.0)
        closed_loop(t + dtt, y, pp, rp, cp, fp)
        for i in range(n):
            ft[i] = (fp[i] - f0[i]) / dtt
        nrhs += n + 1
        t_end = n_out * dt_store
        while True:
            h = min(h, h_max, t_end - t)
            if h < 1e-14 * max(1.0, t):
                m[M_STATUS] = ST_UNDERFLOW
                m[M_TFAIL] = t
                m[M_NSTEP], m[M_NREJ], m[M_NRHS] = nstep, nrej, nrhs
                return
            fac = 1.0 / (_GAM * h)
            for i in range(n):
                for c in range(n):
                    E[i, c] = -J[i, c]
                E[i, i] += fac
            ok = _lu(E, piv)
            err = np.inf
            if ok:
                for i in range(n):
                    k1[i] = f0[i] + h * _D1 * ft[i]
                _solve(E, piv, k1)
                for i in range(n):
                    yt[i] = y[i] + _A21 * k1[i]
                closed_loop(t + _C2 * h, yt, pp, rp, cp, fp)
                for i in range(n):
                    k2[i] = fp[i] + h * _D2 * ft[i] + _C21 * k1[i] / h
                _solve(E, piv, k2)
                for i in range(n):
                    yt[i] = y[i] + _A31 * k1[i] + _A32 * k2[i]
                closed_loop(t + _C3 * h, yt, pp, rp, cp, fp)
                for i in range(n):
                    k3[i] = fp[i] + h * _D3 * ft[i] + (_C31 * k1[i] + _C32 * k2[i]) / h
                _solve(E, piv, k3)
                for i in range(n):
                    yt[i] = y[i] + _A41 * k1[i] + _A42 * k2[i] + _A43 * k3[i]
                closed_loop(t + _C4 * h, yt, pp, rp, cp, fp)
                for i in range(n):
                    k4[i] = (
                        fp[i] + h * _D4 * ft[i] + (_C41 * k1[i] + _C42 * k2[i] + _C43 * k3[i]) / h
                    )
                _solve(E, piv, k4)
                for i in range(n):
                    yt[i] = y[i] + _A51 * k1[i] + _A52 * k2[i] + _A53 * k3[i] + _A54 * k4[i]
                closed_loop(t + h, yt, pp, rp, cp, fp)
                for i in range(n):
                    k5[i] = fp[i] + (_C51 * k1[i] + _C52 * k2[i] + _C53 * k3[i] + _C54 * k4[i]) / h
                _solve(E, piv, k5)
                for i in range(n):
                    yt[i] += k5[i]
                closed_loop(t + h, yt, pp, rp, cp, fp)
                for i in range(n):
                    k6[i] = (
                        fp[i]
                        + (_C61 * k1[i] + _C62 * k2[i] + _C63 * k3[i] + _C64 * k4[i] + _C65 * k5[i])
                        / h
                    )
                _solve(E, piv, k6)
                nrhs += 5
                err = 0.0
                for i in range(n):
                    ynew[i] = yt[i] + k6[i]
                    sk = atol[i] + rtol * max(abs(y[i]), abs(ynew[i]))
                    err += (k6[i] / sk) ** 2
                err = math.sqrt(err / n)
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
        t_new = t + h
        while j_next <= n_out and j_next * dt_store <= t_new * (1.0 + 1e-13):
            tj = j_next * dt_store
            s = (tj - t) / h
            s1 = 1.0 - s
            for i in range(n):
                c3 = _D21 * k1[i] + _D22 * k2[i] + _D23 * k3[i] + _D24 * k4[i] + _D25 * k5[i]
                c4 = _D31 * k1[i] + _D32 * k2[i] + _D33 * k3[i] + _D34 * k4[i] + _D35 * k5[i]
                yt[i] = y[i] * s1 + s * (ynew[i] + s1 * (c3 + s * c4))
            uj = control_only(tj, yt, pp, rp, cp, fp)
            nrhs += 1
            _record(j_next, tj, yt, uj, rp, dt_obj, refine, t_late, g1, g2, store, X, U, m)
            j_next += 1
        t = t_new
        y[:] = ynew
        nstep += 1
        u = closed_loop(t, y, pp, rp, cp, f0)
        nrhs += 1
        _track_u(u, y, pd, m)
        if not _check_state(t, y, pd, m):
            break
        h = h_new
    m[M_NSTEP], m[M_NREJ], m[M_NRHS] = nstep, nrej, nrhs


# SDIRK4 (Hairer & Wanner, Solving ODEs II, Table IV.6.5): L-stable, stiffly accurate,
# order 4 with an embedded order-3 solution; every stage is solved by simplified Newton.
_SG = 0.25
_SA = (
    (0.25, 0.0, 0.0, 0.0, 0.0),
    (0.5, 0.25, 0.0, 0.0, 0.0),
    (17.0 / 50.0, -1.0 / 25.0, 0.25, 0.0, 0.0),
    (371.0 / 1360.0, -137.0 / 2720.0, 15.0 / 544.0, 0.25, 0.0),
    (25.0 / 24.0, -49.0 / 48.0, 125.0 / 16.0, -85.0 / 12.0, 0.25),
)
_SC = (0.25, 0.75, 11.0 / 20.0, 0.5, 1.0)
_SE = (  # b - b_hat
    25.0 / 24.0 - 59.0 / 48.0,
    -49.0 / 48.0 + 17.0 / 96.0,
    125.0 / 16.0 - 225.0 / 32.0,
    -85.0 / 12.0 + 85.0 / 12.0,
    0.25,
)


@nb.njit(cache=True)
def _norm(v, y, atol, rtol):
    s = 0.0
    for i in range(v.shape[0]):
        s += (v[i] / (atol[i] + rtol * abs(y[i]))) ** 2
    return math.sqrt(s / v.shape[0])


# Recompute the Jacobian after a step whose Newton contraction exceeded this.
JAC_THETA = 0.1
# Newton stops when its estimated remaining error is below this fraction of the tolerance.
NEWTON_KAPPA = 0.01


@nb.njit(cache=True)
def _fd_jacobian(t, y, f0, pp, rp, cp, atol, rtol, J, yt, fp):
    """Forward-difference Jacobian of the closed loop at (t, y), f0 = f(t, y)."""
    n = y.shape[0]
    sq = 1.4901161193847656e-08
    for c in range(n):
        yt[:] = y
        d = sq * max(abs(y[c]), atol[c] / rtol)
        yt[c] += d
        closed_loop(t, yt, pp, rp, cp, fp)
        for i in range(n):
            J[i, c] = (fp[i] - f0[i]) / d


# After an interpolation check fails, this many steps land on the grid before crossing again.
LAND_AFTER_MISS = 8
# Absolute part of the interpolation tolerance for u [A]: rtol * (|u| + U_SCALE).
U_SCALE = 1e-2


@nb.njit(cache=True)
def _hermite_weights(s):
    """Cubic Hermite basis at s = (tj - t) / h: weights of y, h f0, Y, h f1."""
    return (
        (1.0 + 2.0 * s) * (1.0 - s) ** 2,
        s * (1.0 - s) ** 2,
        s * s * (3.0 - 2.0 * s),
        s * s * (s - 1.0),
    )


@nb.njit(cache=True)
def _hermite(tj, t, h, y, f0, Y, f1, out):
    """Cubic Hermite state at tj in [t, t + h] from both endpoints and their slopes."""
    h00, h10, h01, h11 = _hermite_weights((tj - t) / h)
    for i in range(y.shape[0]):
        out[i] = h00 * y[i] + h10 * h * f0[i] + h01 * Y[i] + h11 * h * f1[i]


@nb.njit(cache=True)
def _x1_between_ok(tj, b, xb, t, h, y, f0, Y, f1, tol):
    """Is the cubic Hermite xi1 at tj in (t, t + h) within ``tol`` [m]?

    Estimate: the change at tj when the quartic through the previous endpoint (b, xb)
    replaces the cubic, (xb - H(b)) (tj - t)^2 (tj - t - h)^2 / ((b - t)^2 (b - t - h)^2).
    """
    h00, h10, h01, h11 = _hermite_weights((b - t) / h)
    hb = h00 * y[0] + h10 * h * f0[0] + h01 * Y[0] + h11 * h * f1[0]
    w = ((tj - t) * (tj - t - h)) ** 2 / ((b - t) * (b - t - h)) ** 2
    return abs((xb - hb) * w) <= tol


@nb.njit(cache=True)
def _quadratic(x, b, ub, t, u0, t_new, u1):
    """Lagrange quadratic through (b, ub), (t, u0), (t_new, u1), evaluated at x."""
    return (
        ub * (x - t) * (x - t_new) / ((b - t) * (b - t_new))
        + u0 * (x - b) * (x - t_new) / ((t - b) * (t - t_new))
        + u1 * (x - b) * (x - t) / ((t_new - b) * (t_new - t))
    )


@nb.njit(cache=True)
def _u_between(tj, th, uh, t, u0, t_new, u1, rtol):
    """u at tj in (t, t_new) by the cubic through four step endpoints (th[0], th[1], t, t_new).

    The error estimate is the difference to the quadratic through the last three; where it
    exceeds rtol * (|u| + U_SCALE) the point is not trusted and NaN is returned.
    """
    a, b = th[0], th[1]
    q = _quadratic(tj, b, uh[1], t, u0, t_new, u1)
    # cubic: the Newton term through (a, uh[0]) added to the quadratic
    qa = _quadratic(a, b, uh[1], t, u0, t_new, u1)
    c = q + (uh[0] - qa) * (tj - b) * (tj - t) * (tj - t_new) / ((a - b) * (a - t) * (a - t_new))
    if abs(c - q) > rtol * (abs(c) + U_SCALE):
        return math.nan
    return c


@nb.njit(cache=True)
def sdirk_run(
    x0, t_final, pp, rp, cp, rtol, atol, h_init, h_max, max_steps,
    dt_obj, refine, t_late, g1, g2, store, X, U, m,
):  # fmt: skip
    """Integrate the closed loop with SDIRK4 + simplified Newton; metrics into ``m``.

    Output on the grid: a step may cross grid points when u, interpolated directly, is
    accurate there (``_u_between``); otherwise the step is redone to land on the next
    point. u is never re-evaluated at interpolated states: the paper variant's high-gain
    law turns a state interpolation error of 1e-9 into a 1e-3 relative error of u^2.
    States on the grid (e1, storage) are cubic Hermite between step endpoints.
    """
    n = x0.shape[0]
    pd = pp[P_PD]
    _init_metrics(m)
    y = x0.copy()
    f0 = np.empty(n)
    f1 = np.empty(n)
    fp = np.empty(n)
    yt = np.empty(n)
    Y = np.empty(n)
    base = np.empty(n)
    dY = np.empty(n)
    K = np.empty((5, n))
    J = np.empty((n, n))
    E = np.empty((n, n))
    piv = np.empty(n, dtype=np.int64)

    t = 0.0
    u = closed_loop(t, y, pp, rp, cp, f0)
    nrhs = 1
    _record(0, t, y, u, rp, dt_obj, refine, t_late, g1, g2, store, X, U, m)
    _track_u(u, y, pd, m)
    n_out = int(round(t_final / dt_obj)) * refine
    dt_store = dt_obj / refine
    t_end = n_out * dt_store
    j_next = 1
    h = h_init
    nstep = 0
    nrej = 0
    need_jac = True
    fresh = False
    # The two step endpoints (time, u) before t, for interpolating u; u0 = u(t).
    th = np.zeros(2)
    uh = np.zeros(2)
    x1_prev = 0.0  # xi1 [m] at th[1]
    n_hist = 0
    u0 = u
    land = 0  # steps still forced to land on the grid after a failed interpolation check
    if not _check_state(t, y, pd, m):
        m[M_NRHS] = nrhs
        return
    while j_next <= n_out:
        if nstep >= max_steps:
            m[M_STATUS] = ST_MAXSTEPS
            m[M_TFAIL] = t
            break
        if need_jac:
            _fd_jacobian(t, y, f0, pp, rp, cp, atol, rtol, J, yt, fp)
            nrhs += n
            fresh = True
            need_jac = False
        theta_max = 0.0
        while True:
            # Cross grid points only with two endpoints of history for u; else land.
            h_free = min(h, h_max)
            if n_hist == 2 and land == 0:
                h = min(h_free, t_end - t)
            else:
                h = min(h_free, j_next * dt_store - t)
            if h < 1e-14 * max(1.0, t):
                m[M_STATUS] = ST_UNDERFLOW
                m[M_TFAIL] = t
                m[M_NSTEP], m[M_NREJ], m[M_NRHS] = nstep, nrej, nrhs
                return
            for i in range(n):
                for c in range(n):
                    E[i, c] = -h * _SG * J[i, c]
                E[i, i] += 1.0
            converged = _lu(E, piv)
            s = 0
            while converged and s < 5:
                for i in range(n):
                    acc = y[i]
                    for j in range(s):
                        acc += _SA[s][j] * K[j, i]
                    base[i] = acc
                # Predictor: the explicit part plus gamma times the previous stage's slope.
                if s == 0:
                    for i in range(n):
                        Y[i] = base[i] + _SG * h * f0[i]
                else:
                    for i in range(n):
                        Y[i] = base[i] + _SG * K[s - 1, i]
                ts = t + _SC[s] * h
                dn_old = 0.0
                ok = False
                for it in range(10):
                    closed_loop(ts, Y, pp, rp, cp, fp)
                    nrhs += 1
                    for i in range(n):
                        dY[i] = base[i] + h * _SG * fp[i] - Y[i]
                    _solve(E, piv, dY)
                    for i in range(n):
                        Y[i] += dY[i]
                    dn = _norm(dY, Y, atol, rtol)
                    if not math.isfinite(dn):
                        break
                    if it > 0:
                        theta = dn / dn_old if dn_old > 0.0 else 0.0
                        if theta > theta_max:
                            theta_max = theta
                        if theta >= 0.99:
                            break
                        if theta / (1.0 - theta) * dn <= NEWTON_KAPPA:
                            ok = True
                            break
                    elif dn <= 1e-3:
                        ok = True
                        break
                    dn_old = dn
                if not ok:
                    converged = False
                    break
                for i in range(n):
                    K[s, i] = (Y[i] - base[i]) / _SG
                s += 1
            if not converged:
                nrej += 1
                if not fresh:
                    # A stale Jacobian may be to blame: refresh it before shortening h.
                    _fd_jacobian(t, y, f0, pp, rp, cp, atol, rtol, J, yt, fp)
                    nrhs += n
                    fresh = True
                else:
                    h *= 0.25
                continue
            # Y is the new solution (stiffly accurate); filtered error estimate.
            for i in range(n):
                acc = 0.0
                for j in range(5):
                    acc += _SE[j] * K[j, i]
                dY[i] = acc
            _solve(E, piv, dY)
            err = _norm(dY, Y, atol, rtol)
            if not math.isfinite(err):
                h *= 0.25
                nrej += 1
                continue
            fac = min(4.0, max(0.2, 0.9 * err ** (-0.25))) if err > 0.0 else 4.0
            if err <= 1.0:
                h_new = max(h * fac, h_free) if h < h_free else h * fac
                break
            h *= max(0.2, fac)
            nrej += 1
        # Simplified Newton keeps the Jacobian while it converges fast (Hairer & Wanner IV.8).
        need_jac = theta_max > JAC_THETA
        fresh = False
        t_new = t + h
        u = closed_loop(t_new, Y, pp, rp, cp, f1)
        nrhs += 1
        # Grid points strictly inside (t, t_new): u interpolated, checked, else redo.
        j_last = j_next
        while j_last <= n_out and j_last * dt_store < t_new - 1e-12 * max(1.0, t_new):
            j_last += 1
        if j_last > j_next:
            ok = True
            for j in range(j_next, j_last):
                tj = j * dt_store
                if not (
                    math.isfinite(_u_between(tj, th, uh, t, u0, t_new, u, rtol))
                    and _x1_between_ok(tj, th[1], x1_prev, t, h, y, f0, Y, f1, atol[0])
                ):
                    ok = False
                    break
            if not ok:
                # u or xi1 not smooth enough over this step: redo it landing on the grid.
                land = LAND_AFTER_MISS
                h = j_next * dt_store - t
                nrej += 1
                continue
            for j in range(j_next, j_last):
                tj = j * dt_store
                uj = _u_between(tj, th, uh, t, u0, t_new, u, rtol)
                _hermite(tj, t, h, y, f0, Y, f1, yt)
                _record(j, tj, yt, uj, rp, dt_obj, refine, t_late, g1, g2, store, X, U, m)
            j_next = j_last
        if j_next <= n_out and abs(t_new - j_next * dt_store) <= 1e-12 * max(1.0, t_new):
            t_new = j_next * dt_store
            _record(j_next, t_new, Y, u, rp, dt_obj, refine, t_late, g1, g2, store, X, U, m)
            j_next += 1
        th[0], th[1] = th[1], t
        uh[0], uh[1] = uh[1], u0
        x1_prev = y[0]
        n_hist = min(n_hist + 1, 2)
        if land > 0:
            land -= 1
        u0 = u
        t = t_new
        y[:] = Y
        f0[:] = f1
        nstep += 1
        _track_u(u, y, pd, m)
        if not _check_state(t, y, pd, m):
            break
        h = h_new
    m[M_NSTEP], m[M_NREJ], m[M_NRHS] = nstep, nrej, nrhs


@nb.njit(cache=True)
def _clip_estimates(y, cp):
    """Zero-order-hold analogue of Proj: keep theta_hat in its box."""
    if int(cp[0]) == _bs.CODE and cp[_bs.C_LAW] == 0.0:
        for i in range(4):
            lo = cp[_bs.C_THMIN + i]
            hi = cp[_bs.C_THMAX + i]
            if y[3 + i] < lo:
                y[3 + i] = lo
            elif y[3 + i] > hi:
                y[3 + i] = hi


@nb.njit(cache=True)
def fixed_run(
    x0, t_final, pp, rp, cp, dt, hold, nsub, max_steps,
    dt_obj, refine, t_late, g1, g2, store, X, U, m,
):  # fmt: skip
    """Fixed-step RK4 (continuous law) or zero-order hold of period ``dt`` (``hold``).

    ``dt`` must divide the storage step dt_obj / refine (checked by the caller).
    """
    n = x0.shape[0]
    pd = pp[P_PD]
    _init_metrics(m)
    y = x0.copy()
    yt = np.empty(n)
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    zd = np.empty(n)
    n_steps = int(round(t_final / dt))
    stride = int(round(dt_obj / refine / dt))
    nrhs = 0
    if n_steps > max_steps:
        m[M_STATUS] = ST_MAXSTEPS
        m[M_TFAIL] = 0.0
        return
    taken = 0
    for k in range(n_steps + 1):
        t = k * dt
        taken = k
        u = closed_loop(t, y, pp, rp, cp, zd)  # zd[3:] = held estimate rates under ZOH
        nrhs += 1
        if k % stride == 0:
            _record(k // stride, t, y, u, rp, dt_obj, refine, t_late, g1, g2, store, X, U, m)
        _track_u(u, y, pd, m)
        if not _check_state(t, y, pd, m):
            break
        if k == n_steps:
            break
        if hold:
            hs = dt / nsub
            for _ in range(nsub):
                ts = t
                plant_rhs(ts, y, u, pp, k1)
                for i in range(3):
                    yt[i] = y[i] + 0.5 * hs * k1[i]
                plant_rhs(ts + 0.5 * hs, yt, u, pp, k2)
                for i in range(3):
                    yt[i] = y[i] + 0.5 * hs * k2[i]
                plant_rhs(ts + 0.5 * hs, yt, u, pp, k3)
                for i in range(3):
                    yt[i] = y[i] + hs * k3[i]
                plant_rhs(ts + hs, yt, u, pp, k4)
                for i in range(3):
                    y[i] += hs / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                t = ts + hs
            for i in range(3, n):
                y[i] += dt * zd[i]
            _clip_estimates(y, cp)
            nrhs += 4 * nsub
        else:
            for i in range(n):
                k1[i] = zd[i]
                yt[i] = y[i] + 0.5 * dt * k1[i]
            closed_loop(t + 0.5 * dt, yt, pp, rp, cp, k2)
            for i in range(n):
                yt[i] = y[i] + 0.5 * dt * k2[i]
            closed_loop(t + 0.5 * dt, yt, pp, rp, cp, k3)
            for i in range(n):
                yt[i] = y[i] + dt * k3[i]
            closed_loop(t + dt, yt, pp, rp, cp, k4)
            for i in range(n):
                y[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            nrhs += 3
    m[M_NSTEP] = taken
    m[M_NRHS] = nrhs


@nb.njit(cache=True, parallel=True)
def batch_run(
    gains, slots, x0, t_final, pp, rp, cp, method, rtol, atol, h_init, h_max, max_steps,
    dt, hold, nsub, dt_obj, refine, t_late, g1, g2, out,
):  # fmt: skip
    """Run one closed loop per row of ``gains`` (written into ``cp[slots]``), in parallel.

    ``method`` 0 = SDIRK4, 1 = fixed step / ZOH, 2 = RODAS; ``out[i]`` gets the metrics of row i.
    """
    n_cand = gains.shape[0]
    for i in nb.prange(n_cand):
        c = cp.copy()
        for s in range(slots.shape[0]):
            c[slots[s]] = gains[i, s]
        X = np.empty((1, x0.shape[0]))
        U = np.empty(1)
        m = np.empty(N_METRICS)
        if method == 0:
            sdirk_run(
                x0, t_final, pp, rp, c, rtol, atol, h_init, h_max, max_steps,
                dt_obj, refine, t_late, g1, g2, False, X, U, m,
            )  # fmt: skip
        elif method == 2:
            rodas_run(
                x0, t_final, pp, rp, c, rtol, atol, h_init, h_max, max_steps,
                dt_obj, refine, t_late, g1, g2, False, X, U, m,
            )  # fmt: skip
        else:
            fixed_run(
                x0, t_final, pp, rp, c, dt, hold, nsub, max_steps,
                dt_obj, refine, t_late, g1, g2, False, X, U, m,
            )  # fmt: skip
        out[i, :] = m
