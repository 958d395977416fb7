"""SDIRK4 (Hairer & Wanner IV.6, Table 6.5: L-stable, stiffly accurate, order 4(3)) with
simplified Newton iterations on each stage and a filtered error estimate; the default.
Newton, unlike a Rosenbrock linearisation, copes with the paper variant's boundary layer
M^2 h / (M |h| + eps), whose curvature is extreme, and with the orifice law pinned at
supply pressure. Steps cross output points where u, interpolated directly from step
endpoints, passes an error check, and land on them elsewhere. Steps end on the valve
switch u = 0, where the orifice law changes branch (located, not straddled).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .._jit import LEAF
from ..plant import P_PD, P_UMODE
from .bdf import bdf_core
from .common import (
    M_NREJ,
    M_NRHS,
    M_NSTEP,
    M_STATUS,
    M_TFAIL,
    NP,
    SWITCH_RTOL,
    U_SCALE_CROSS,
    _box_correction,
    _branch_after_step,
    _check_state,
    _hermite,
    _hermite_weights,
    _hold_residual,
    _rate_ok,
    _record,
    _switch_time,
    _track_u,
    _u_at,
    _u_coeffs,
    _zero_held,
    closed_loop,
    fd_jacobian,
    start_run,
)
from .linalg import _apply, _inverse, _lu, _norm, _size, _solve
from .status import ST_ABANDONED, ST_MAXSTEPS, ST_OK, ST_UNDERFLOW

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


# Recompute the Jacobian after a step whose Newton contraction exceeded this.
JAC_THETA = 0.1
# Newton stops when its estimated remaining error is below this fraction of the tolerance.
NEWTON_KAPPA = 0.01
# From this rtol up, the stage and error-estimate solves are products with the inverse of
# the iteration matrix (kernels/linalg.py: one factorisation serves some 12 solves, and a
# product costs a third of the substitutions; 0.90x per run, docs/numerics.md). Tighter
# references keep the substitutions, whose round-off is smaller (tests/test_linalg.py).
INVERSE_RTOL = 1e-9


# After an interpolation check fails, this many steps land on the grid before crossing again.
LAND_AFTER_MISS = 8


@nb.njit(**LEAF)
def _hermite_x1(tj, t, h, y, f0, Y, f1):
    """xi1 [m] of :func:`ehss.kernels.common._hermite` at tj (its component 0, the same
    operations): all a grid point needs when the states are not stored."""
    h00, h10, h01, h11 = _hermite_weights((tj - t) / h)
    return h00 * y[0] + h10 * h * f0[0] + h01 * Y[0] + h11 * h * f1[0]


@nb.njit(**LEAF)
def _x1_coeffs(b, xb, t, h, y, f0, Y, f1):
    """What :func:`_x1_ok` needs of a step [t, t + h] and the endpoint (b, xb) before it
    (xi1 [m] at b), computed once per step for every grid point it crosses (bit for bit
    the same test as computing them per point)."""
    hb = _hermite_x1(b, t, h, y, f0, Y, f1)
    return t, h, xb - hb, ((b - t) * (b - t - h)) ** 2


@nb.njit(**LEAF)
def _x1_ok(tj, k, tol):
    """Is the cubic Hermite xi1 at tj in (t, t + h) within ``tol`` [m]? ``k``: from
    :func:`_x1_coeffs`.

    Estimate: the change at tj when the quartic through the previous endpoint (b, xb)
    replaces the cubic, (xb - H(b)) (tj - t)^2 (tj - t - h)^2 / ((b - t)^2 (b - t - h)^2).
    """
    t, h, dx, den = k
    w = ((tj - t) * (tj - t - h)) ** 2 / den
    return abs(dx * w) <= tol


@nb.njit(**LEAF)
def _crossed_u(j0, j1, dt_store, ku, kx, rtol, tol, u_cross):
    """u at the grid points j0 .. j1 - 1 that a step crosses into ``u_cross[j - j0]``
    (:func:`ehss.kernels.common._u_at`); False at the first point where u or xi1 is not
    trusted (:func:`_x1_ok`, ``tol`` [m]). One call per step, not per point: a call with
    array arguments costs more than the arithmetic of a point."""
    for j in range(j0, j1):
        tj = j * dt_store
        uj = _u_at(tj, ku, rtol, U_SCALE_CROSS)
        if not (math.isfinite(uj) and _x1_ok(tj, kx, tol)):
            return False
        u_cross[j - j0] = uj
    return True


@nb.njit(**LEAF)
def _record_crossed(j0, j1, dt_store, t, h, y, f0, Y, f1, yt, u_cross, rp, dt_obj, refine,
                    t_late, g1, g2, store, X, U, m, dim=None):  # fmt: skip
    """Record the grid points j0 .. j1 - 1 inside the step [t, t + h]: the cubic Hermite
    state (only xi1 when the states are not stored: all ``_record`` reads then) and the u
    of :func:`_crossed_u`."""
    for j in range(j0, j1):
        tj = j * dt_store
        if store:
            _hermite(tj, t, h, y, f0, Y, f1, yt, dim)
        else:
            yt[0] = _hermite_x1(tj, t, h, y, f0, Y, f1)
        _record(j, tj, yt, u_cross[j - j0], rp, dt_obj, refine, t_late, g1, g2, store, X, U, m,
                dim)  # fmt: skip


@nb.njit(cache=True, error_model="numpy")  # as in the batch: see kernels/batch.py
def sdirk_run(
    x0, t_final, pp, rp, cp, dp, rtol, atol, h_init, h_max, max_steps, max_rate, startup,
    dt_obj, refine, t_late, g1, g2, cap, store, X, U, m, dim=None,
):  # fmt: skip
    """Integrate the closed loop with SDIRK4 + simplified Newton; metrics into ``m``.

    The first ``startup`` seconds (rounded to the objective grid; 0: none) are integrated by
    BDF (:func:`ehss.kernels.bdf.bdf_core`), and SDIRK continues from the state reached:
    the start-up, where the load pressure sits at supply and the estimates run into their
    bounds, costs SDIRK's five Newton-solved stages most of a run's RHS evaluations, while
    the Hopf chattering that BDF would damp (docs/numerics.md) only sets in later. Steps,
    rejections and RHS evaluations of both phases add up; the step budget is shared. A
    start-up that fails for a numerical reason (any status but abandoned) is discarded and
    SDIRK runs from t = 0 (its RHS evaluations are still counted): only SDIRK's verdict
    makes a run fail.

    Output on the grid: a step may cross grid points when u, interpolated directly, is
    accurate there (``_u_at``); otherwise the step is redone to land on the next
    point. u is never re-evaluated at interpolated states: the paper variant's high-gain
    law turns a state interpolation error of 1e-9 into a 1e-3 relative error of u^2.
    States on the grid (e1, storage) are cubic Hermite between step endpoints.

    The valve switch: the orifice law changes branch with the sign of u (``P_UMODE`` in
    :mod:`ehss.plant`), a kink of xi3' in u that a step straddling it cannot resolve
    (simplified Newton on a Jacobian from one side contracts at rates near 1 and fails
    again and again). Each step therefore runs on the branch of u at its start, continued
    smoothly across u = 0; a step whose end has the other sign is redone to end at the
    switch, located by regula falsi on u along the step's interpolant (``_switch_time``),
    and the branch changes there. Every step integrates a smooth right-hand side, and the
    solution is the model's (1.3e-7 relative in Obj at most on 40 Table 2 candidates; 12 %
    fewer RHS evaluations at lambda = 16, docs/numerics.md).
    """
    if dim is not None and len(dim) != x0.shape[0]:
        raise ValueError("dim must be size_tag(x0.size): the kernel indexes by its length")
    n = _size(dim, x0)
    pd = pp[P_PD]
    # The plant vector with the valve's flow branch frozen between switches (P_UMODE).
    pw = pp.copy()
    pw[P_UMODE] = 0.0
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
    Ei = np.empty((n, n))  # E^-1 where use_inverse
    use_inverse = rtol >= INVERSE_RTOL
    tmp = np.empty(n)
    piv = np.empty(n, dtype=np.int64)
    held = np.zeros(n, dtype=np.bool_)  # stage components held at an estimate's box bound
    step_held = np.zeros(n, dtype=np.bool_)  # held in some stage of this step

    n_start = int(round(startup / dt_obj))
    resumed = False
    wasted = 0  # RHS evaluations of a BDF start-up that failed (SDIRK then starts over)
    if 0 < n_start < int(round(t_final / dt_obj)):
        y_end = np.empty(n + 1)
        bdf_core(
            x0, n_start * dt_obj, pp, rp, cp, dp, rtol, atol, h_init, h_max, max_steps,
            max_rate, dt_obj, refine, t_late, g1, g2, cap, store, X, U, m, y_end, dim,
        )  # fmt: skip
        if m[M_STATUS] == ST_ABANDONED:
            return  # the partial Obj reached the cap: the run is lost whoever integrates it
        if m[M_STATUS] == ST_OK:
            resumed = True
        else:
            # a numerical failure of BDF (step size underflow where the load pressure
            # leaves P_d, measured under perturbed plants) is not a verdict: SDIRK from t = 0
            wasted = int(m[M_NRHS])
    if resumed:
        n_out = int(round(t_final / dt_obj)) * refine
        dt_store = dt_obj / refine
        j_next = n_start * refine + 1
        t = n_start * refine * dt_store
        y = y_end[:n].copy()
        u = closed_loop(t, y, pw, rp, cp, dp, f0)
        nrhs = int(m[M_NRHS]) + 1
        nstep = int(m[M_NSTEP])
        nrej = int(m[M_NREJ])
        h = min(y_end[n], h_max)
    else:
        y, u, n_out, dt_store, ok = start_run(
            x0, t_final, pw, rp, cp, dp, dt_obj, refine, t_late, g1, g2, cap, store, X, U, m, f0
        )
        m[M_NRHS] += wasted
        if not ok:
            return
        t = 0.0
        nrhs = 1 + wasted
        j_next = 1
        h = h_init
        nstep = 0
        nrej = 0
    # The valve's flow branch (the sign of u) is frozen over each step; a step whose end
    # has the other sign is redone to end just past the switch, located on the step's
    # interpolant, and the branch changes there: no step straddles the kink of xi3' in u.
    pw[P_UMODE] = 1.0 if u >= 0.0 else -1.0
    located = False  # the step being taken was shortened to end at a located switch
    flips = 0  # branch changes at the current t without a step taken (a guard against Zeno)
    win = np.array([-1.0, 0.0])
    t_end = n_out * dt_store
    u_cross = np.empty(n_out + 1)  # u at the grid points a step crosses, as checked
    need_jac = True
    fresh = False
    # The two step endpoints (time, u) before t, for interpolating u; u0 = u(t).
    th = np.zeros(2)
    uh = np.zeros(2)
    x1_prev = 0.0  # xi1 [m] at th[1]
    n_hist = 0
    u0 = u
    land = 0  # steps still forced to land on the grid after a failed interpolation check
    while j_next <= n_out:
        if nstep >= max_steps:
            m[M_STATUS] = ST_MAXSTEPS
            m[M_TFAIL] = t
            break
        if need_jac:
            fd_jacobian(t, y, f0, pw, rp, cp, dp, atol, rtol, J, yt, fp, dim)
            nrhs += n
            fresh = True
            need_jac = False
        theta_max = 0.0
        cut = False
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
            converged = _lu(E, piv, dim)
            if converged and use_inverse:
                _inverse(E, piv, Ei, dim)
            for i in range(n):
                step_held[i] = False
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
                for i in range(n):
                    held[i] = False
                for it in range(10):
                    closed_loop(ts, Y, pw, rp, cp, dp, fp)
                    nrhs += 1
                    for i in range(n):
                        dY[i] = base[i] + h * _SG * fp[i] - Y[i]
                    _hold_residual(held, fp, dY, dim)
                    if use_inverse:
                        _apply(Ei, dY, tmp, dim)
                    else:
                        _solve(E, piv, dY, dim)
                    _zero_held(held, dY, dim)
                    _box_correction(Y, dY, cp, yt, held, dim)
                    for c in range(NP, n):
                        if held[c]:
                            step_held[c] = True
                    for i in range(n):
                        Y[i] += dY[i]
                    dn = _norm(dY, Y, atol, rtol, dim)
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
                    fd_jacobian(t, y, f0, pw, rp, cp, dp, atol, rtol, J, yt, fp, dim)
                    nrhs += n
                    fresh = True
                else:
                    h *= 0.25
                    cut = True
                continue
            # Y is the new solution (stiffly accurate); filtered error estimate.
            for i in range(n):
                acc = 0.0
                for j in range(5):
                    acc += _SE[j] * K[j, i]
                dY[i] = 0.0 if step_held[i] else acc
            if use_inverse:
                _apply(Ei, dY, tmp, dim)
            else:
                _solve(E, piv, dY, dim)
            _zero_held(step_held, dY, dim)
            err = _norm(dY, Y, atol, rtol, dim)
            if not math.isfinite(err):
                h *= 0.25
                nrej += 1
                continue
            fac = min(4.0, max(0.2, 0.9 * err ** (-0.25))) if err > 0.0 else 4.0
            if err <= 1.0:
                h_new = max(h * fac, h_free) if h < h_free else h * fac
                if cut:  # no growth right after Newton failed (Hairer & Wanner's rule)
                    h_new = min(h_new, h)
                break
            h *= max(0.2, fac)
            nrej += 1
        # Simplified Newton keeps the Jacobian while it converges fast (Hairer & Wanner IV.8).
        need_jac = theta_max > JAC_THETA
        fresh = False
        t_new = t + h
        u = closed_loop(t_new, Y, pw, rp, cp, dp, f1)
        nrhs += 1
        switch = u * pw[P_UMODE] < 0.0  # never on a step under the model's switching (0)
        if switch and not located:
            ts = _switch_time(t, h, u0, u, pw, rp, cp, dp, yt, fp, y, f0, Y, f1, K, -1, dim)
            if ts - t > SWITCH_RTOL * h:
                # redo the step to end at the switch (its Jacobian kept unless Newton's
                # contraction asked for a new one)
                located = True
                h = ts - t
                nrej += 1
                continue
            # the step starts on the switch: change the branch here and step again; a branch
            # that sends u straight back (twice) leaves this one step to the model's own
            # switching (pw[P_UMODE] = 0), as without location
            flips += 1
            pw[P_UMODE] = -pw[P_UMODE] if flips <= 2 else 0.0
            closed_loop(t, y, pw, rp, cp, dp, f0)
            nrhs += 1
            need_jac = True
            nrej += 1
            continue
        # Grid points strictly inside (t, t_new): u interpolated, checked, else redo.
        j_last = j_next
        while j_last <= n_out and j_last * dt_store < t_new - 1e-12 * max(1.0, t_new):
            j_last += 1
        if j_last > j_next:
            ku = _u_coeffs(th, uh, t, u0, t_new, u)
            kx = _x1_coeffs(th[1], x1_prev, t, h, y, f0, Y, f1)
            if not _crossed_u(j_next, j_last, dt_store, ku, kx, rtol, atol[0], u_cross):
                # u or xi1 not smooth enough over this step: redo it landing on the grid.
                land = LAND_AFTER_MISS
                h = j_next * dt_store - t
                nrej += 1
                located = False  # a switch inside the shorter step is located again
                continue
            _record_crossed(
                j_next, j_last, dt_store, t, h, y, f0, Y, f1, yt, u_cross, rp, dt_obj, refine,
                t_late, g1, g2, store, X, U, m, dim,
            )  # fmt: skip
            j_next = j_last
        if j_next <= n_out and abs(t_new - j_next * dt_store) <= 1e-12 * max(1.0, t_new):
            t_new = j_next * dt_store
            _record(j_next, t_new, Y, u, rp, dt_obj, refine, t_late, g1, g2, store, X, U, m, dim)
            j_next += 1
        changed = _branch_after_step(pw, located, switch, u, u0)
        located = False
        flips = 0
        if changed:
            u = closed_loop(t_new, Y, pw, rp, cp, dp, f1)
            nrhs += 1
            need_jac = True
        th[0], th[1] = th[1], t
        uh[0], uh[1] = uh[1], u0
        x1_prev = y[0]
        n_hist = min(n_hist + 1, 2)
        if land > 0:
            land -= 1
        u0 = u
        t = t_new
        for i in range(n):
            y[i] = Y[i]
            f0[i] = f1[i]
        nstep += 1
        _track_u(u, y, pd, m)
        if not (_check_state(t, y, u, pd, cap, m, dim) and _rate_ok(t, nstep, win, max_rate, m)):
            break
        h = h_new
    m[M_NSTEP], m[M_NREJ], m[M_NRHS] = nstep, nrej, nrhs
