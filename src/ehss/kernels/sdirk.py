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

from .._jit import LEAF, PART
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
    grid_size,
    start_run,
)
from .linalg import _apply, _inverse, _lu, _norm, _size, _solve
from .settings import (
    S_CAP,
    S_DT_OBJ,
    S_H_INIT,
    S_H_MAX,
    S_MAX_RATE,
    S_MAX_STEPS,
    S_REFINE,
    S_RTOL,
    S_STARTUP,
    S_STORE,
    S_T_FINAL,
)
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
def _hermite_x1(tj, step):
    """xi1 [m] of :func:`ehss.kernels.common._hermite` at tj (its component 0, the same
    operations): all a grid point needs when the states are not stored. ``step`` = (t, h,
    y, f0, Y, f1)."""
    t, h, y, f0, Y, f1 = step
    h00, h10, h01, h11 = _hermite_weights((tj - t) / h)
    return h00 * y[0] + h10 * h * f0[0] + h01 * Y[0] + h11 * h * f1[0]


@nb.njit(**LEAF)
def _x1_coeffs(b, xb, step):
    """What :func:`_x1_ok` needs of a step [t, t + h] (``step`` = (t, h, y, f0, Y, f1)) and
    the endpoint (b, xb) before it (xi1 [m] at b), computed once per step for every grid
    point it crosses (bit for bit the same test as computing them per point)."""
    hb = _hermite_x1(b, step)
    t, h = step[0], step[1]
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
def _record_crossed(j0, j1, dt_store, step, yt, u_cross, rp, s, rec, dim=None):
    """Record the grid points j0 .. j1 - 1 inside the step [t, t + h] (``step`` = (t, h, y,
    f0, Y, f1)): the cubic Hermite state (only xi1 when the states are not stored: all
    ``_record`` reads then) and the u of :func:`_crossed_u`."""
    store = s[S_STORE] != 0.0
    for j in range(j0, j1):
        tj = j * dt_store
        if store:
            _hermite(tj, step, yt, dim)
        else:
            yt[0] = _hermite_x1(tj, step)
        _record(j, tj, yt, u_cross[j - j0], rp, s, rec, dim)


@nb.njit(**PART)
def _stages(t, h, loop, atol, rtol, ws, theta_max, dim=None):
    """Solve the five stages of the step [t, t + h] by simplified Newton on the iteration
    matrix E = I - h gamma J, factored in ``ws`` (and inverted where rtol >= INVERSE_RTOL).

    ``ws``: :func:`_workspace`'s arrays; the stage slopes go into K, the new solution into Y
    (stiffly accurate). Estimates the box puts on a bound are held there (``held``; every
    component held in some stage is marked in ``step_held``). Returns (converged,
    theta_max, RHS evaluations): ``theta_max`` is the largest Newton contraction seen
    (updated from the value passed)."""
    (y, f0, f1, fp, yt, Y, base, dY, tmp), (K, J, E, Ei), piv, (held, step_held) = ws
    pp, rp, cp, dp = loop
    n = _size(dim, y)
    use_inverse = rtol >= INVERSE_RTOL
    nrhs = 0
    s = 0
    while s < 5:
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
            closed_loop(ts, Y, pp, rp, cp, dp, fp)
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
            return False, theta_max, nrhs
        for i in range(n):
            K[s, i] = (Y[i] - base[i]) / _SG
        s += 1
    return True, theta_max, nrhs


@nb.njit(**PART)
def _step_error(rtol, atol, use_inverse, ws, dim=None):
    """The filtered error estimate of the step just solved: E^-1 (the embedded difference
    of the stages), components held on a bound left out; its weighted RMS norm [1]."""
    (y, f0, f1, fp, yt, Y, base, dY, tmp), (K, J, E, Ei), piv, (held, step_held) = ws
    n = _size(dim, y)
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
    return _norm(dY, Y, atol, rtol, dim)


@nb.njit(**PART)
def _attempt(t, h, t_stop, loop, atol, s, ws, fresh, dim=None):
    """Take one step from (t, y) of at most h [s], ending at ``t_stop`` at the latest,
    retried with shorter steps (and a fresh Jacobian first, where ``fresh`` is False) until
    Newton converges and the error estimate passes.

    Returns (ok, h, h_new, theta_max, fresh, rejected, RHS evaluations): ``ok`` False is a
    step size underflow; h is the step taken, h_new the next one proposed."""
    (y, f0, f1, fp, yt, Y, base, dY, tmp), (K, J, E, Ei), piv, (held, step_held) = ws
    n = _size(dim, y)
    rtol = s[S_RTOL]
    h_max = s[S_H_MAX]
    use_inverse = rtol >= INVERSE_RTOL
    theta_max = 0.0
    cut = False
    nrej = 0
    nrhs = 0
    while True:
        h_free = min(h, h_max)
        h = min(h_free, t_stop - t)
        if h < 1e-14 * max(1.0, t):
            return False, h, h, theta_max, fresh, nrej, nrhs
        for i in range(n):
            for c in range(n):
                E[i, c] = -h * _SG * J[i, c]
            E[i, i] += 1.0
        converged = _lu(E, piv, dim)
        if converged and use_inverse:
            _inverse(E, piv, Ei, dim)
        for i in range(n):
            step_held[i] = False
        if converged:
            converged, theta_max, used = _stages(t, h, loop, atol, rtol, ws, theta_max, dim)
            nrhs += used
        if not converged:
            nrej += 1
            if not fresh:
                # A stale Jacobian may be to blame: refresh it before shortening h.
                fd_jacobian(t, y, f0, loop, atol, rtol, J, yt, fp, dim)
                nrhs += n
                fresh = True
            else:
                h *= 0.25
                cut = True
            continue
        # Y is the new solution (stiffly accurate); filtered error estimate.
        err = _step_error(rtol, atol, use_inverse, ws, dim)
        if not math.isfinite(err):
            h *= 0.25
            nrej += 1
            continue
        fac = min(4.0, max(0.2, 0.9 * err ** (-0.25))) if err > 0.0 else 4.0
        if err <= 1.0:
            h_new = max(h * fac, h_free) if h < h_free else h * fac
            if cut:  # no growth right after Newton failed (Hairer & Wanner's rule)
                h_new = min(h_new, h)
            return True, h, h_new, theta_max, fresh, nrej, nrhs
        h *= max(0.2, fac)
        nrej += 1


@nb.njit(cache=True)
def _start(x0, loop, wloop, atol, s, rec, f0, dim=None):
    """The start of an SDIRK run: the BDF start-up of ``s[S_STARTUP]`` seconds (rounded to
    the objective grid) or none; ``loop``: (pp, rp, cp, dp), ``wloop``: the same with the
    plant vector whose valve branch SDIRK freezes (``P_UMODE``).

    Returns (ok, t, y, u, j_next, h, nstep, nrej, nrhs): ``ok`` False where the run has
    already ended (its metrics written); else the state y reached at t [s] with its u [A]
    and x' in ``f0``, the next grid index, the first step [s] and the counts so far."""
    X, U, m = rec
    pw, rp, cp, dp = wloop
    n = _size(dim, x0)
    dt_obj = s[S_DT_OBJ]
    n_start = int(round(s[S_STARTUP] / dt_obj))
    wasted = 0  # RHS evaluations of a BDF start-up that failed (SDIRK then starts over)
    if 0 < n_start < int(round(s[S_T_FINAL] / dt_obj)):
        y_end = np.empty(n + 1)
        s0 = s.copy()
        s0[S_T_FINAL] = n_start * dt_obj
        bdf_core(x0, loop, atol, s0, rec, y_end, dim)
        if m[M_STATUS] == ST_ABANDONED:
            # the partial Obj reached the cap: the run is lost whoever integrates it
            return False, 0.0, x0, 0.0, 0, 0.0, 0, 0, 0
        if m[M_STATUS] == ST_OK:
            refine = int(s[S_REFINE])
            dt_store = grid_size(s)[1]
            t = n_start * refine * dt_store
            y = y_end[:n].copy()
            u = closed_loop(t, y, pw, rp, cp, dp, f0)
            h = min(y_end[n], s[S_H_MAX])
            return (True, t, y, u, n_start * refine + 1, h, int(m[M_NSTEP]), int(m[M_NREJ]),
                    int(m[M_NRHS]) + 1)  # fmt: skip
        # a numerical failure of BDF (step size underflow where the load pressure leaves
        # P_d, measured under perturbed plants) is not a verdict: SDIRK from t = 0
        wasted = int(m[M_NRHS])
    y, u, n_out, dt_store, ok = start_run(x0, wloop, s, rec, f0)
    m[M_NRHS] += wasted
    return ok, 0.0, y, u, 1, s[S_H_INIT], 0, 0, 1 + wasted


@nb.njit(cache=True)
def _workspace(y, f0, n):
    """SDIRK's work arrays around the state ``y`` and its slope ``f0``: vectors (y, f0, f1,
    fp, yt, Y, base, dY, tmp), matrices (K: the stage slopes, J, E = I - h gamma J and E^-1
    where used), the pivots, and the masks (held, step_held) of estimates on a bound."""
    vec = (y, f0, np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
           np.empty(n), np.empty(n))  # fmt: skip
    mats = (np.empty((5, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n)))
    flags = (np.zeros(n, dtype=np.bool_), np.zeros(n, dtype=np.bool_))
    return vec, mats, np.empty(n, dtype=np.int64), flags


@nb.njit(cache=True, error_model="numpy")  # as in the batch: see kernels/batch.py
def sdirk_run(x0, pp, rp, cp, dp, atol, s, X, U, m, dim=None):
    """Integrate the closed loop with SDIRK4 + simplified Newton; metrics into ``m``.

    ``pp``, ``rp``, ``cp``, ``dp``: the plant, reference, controller and design vectors;
    ``atol``: absolute tolerance per state; ``s``: the settings (kernels/settings.py);
    X, U: the states and u [A] on the storage grid (when ``s[S_STORE]``); ``dim``: the
    state size as a compile-time constant (:func:`ehss.kernels.linalg.size_tag`) or None.

    The first ``s[S_STARTUP]`` seconds (rounded to the objective grid; 0: none) are
    integrated by BDF (:func:`ehss.kernels.bdf.bdf_core`), and SDIRK continues from the
    state reached: the start-up, where the load pressure sits at supply and the estimates
    run into their bounds, costs SDIRK's five Newton-solved stages most of a run's RHS
    evaluations, while the Hopf chattering that BDF would damp (docs/numerics.md) only
    sets in later. Steps, rejections and RHS evaluations of both phases add up; the step
    budget is shared. A start-up that fails for a numerical reason (any status but
    abandoned) is discarded and SDIRK runs from t = 0 (its RHS evaluations are still
    counted): only SDIRK's verdict makes a run fail.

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
    # The plant vector with the valve's flow branch frozen between switches (P_UMODE).
    pw = pp.copy()
    pw[P_UMODE] = 0.0
    wloop = (pw, rp, cp, dp)
    rec = (X, U, m)
    f0 = np.empty(n)
    start = _start(x0, (pp, rp, cp, dp), wloop, atol, s, rec, f0, dim)
    if start[0]:
        # the two step endpoints (time [s], u [A]) before t, the step-rate window, u at the
        # grid points a step crosses
        aux = (np.zeros(2), np.zeros(2), np.array([-1.0, 0.0]), np.empty(grid_size(s)[0] + 1))
        _steps(start, wloop, atol, s, rec, _workspace(start[2], f0, n), aux, dim)


@nb.njit(**LEAF)
def _steps(start, loop, atol, s, rec, ws, aux, dim=None):
    """SDIRK's steps from ``start`` (:func:`_start`) to the end of the grid or a failure;
    the counts into the metrics. ``loop``: (pw, rp, cp, dp), ``pw`` the plant vector whose
    valve branch is frozen over each step; ``ws``: the work arrays (:func:`_workspace`);
    ``aux`` = (th, uh, win, u_cross): the two step endpoints (time, u) before t, the
    step-rate window (:func:`ehss.kernels.common._rate_ok`), u at the grid points a step
    crosses, as checked.

    Compiled without numba's runtime (``LEAF``, the arrays allocated by the caller), with
    the parts of a step inlined (``PART``: see ehss._jit)."""
    (y, f0, f1, fp, yt, Y, base, dY, tmp), (K, J, E, Ei), piv, (held, step_held) = ws
    th, uh, win, u_cross = aux
    pw, rp, cp, dp = loop
    m = rec[2]
    _ok, t, _y, u, j_next, h, nstep, nrej, nrhs = start
    n = _size(dim, y)
    pd = pw[P_PD]
    rtol = s[S_RTOL]
    max_steps = int(s[S_MAX_STEPS])
    max_rate = s[S_MAX_RATE]
    n_out, dt_store = grid_size(s)
    # The valve's flow branch (the sign of u) is frozen over each step; a step whose end
    # has the other sign is redone to end just past the switch, located on the step's
    # interpolant, and the branch changes there: no step straddles the kink of xi3' in u.
    pw[P_UMODE] = 1.0 if u >= 0.0 else -1.0
    located = False  # the step being taken was shortened to end at a located switch
    flips = 0  # branch changes at the current t without a step taken (a guard against Zeno)
    t_end = n_out * dt_store
    need_jac = True
    fresh = False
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
            fd_jacobian(t, y, f0, loop, atol, rtol, J, yt, fp, dim)
            nrhs += n
            fresh = True
            need_jac = False
        # Cross grid points only with two endpoints of history for u; else land.
        t_stop = t_end if n_hist == 2 and land == 0 else j_next * dt_store
        ok, h, h_new, theta_max, fresh, rej, used = _attempt(
            t, h, t_stop, loop, atol, s, ws, fresh, dim
        )
        nrej += rej
        nrhs += used
        if not ok:
            m[M_STATUS] = ST_UNDERFLOW
            m[M_TFAIL] = t
            m[M_NSTEP], m[M_NREJ], m[M_NRHS] = nstep, nrej, nrhs
            return
        # Simplified Newton keeps the Jacobian while it converges fast (Hairer & Wanner IV.8).
        need_jac = theta_max > JAC_THETA
        fresh = False
        t_new = t + h
        u = closed_loop(t_new, Y, pw, rp, cp, dp, f1)
        nrhs += 1
        step = (t, h, y, f0, Y, f1)
        switch = u * pw[P_UMODE] < 0.0  # never on a step under the model's switching (0)
        if switch and not located:
            ts = _switch_time(step, u0, u, K, -1, loop, yt, fp, dim)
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
            kx = _x1_coeffs(th[1], x1_prev, step)
            if not _crossed_u(j_next, j_last, dt_store, ku, kx, rtol, atol[0], u_cross):
                # u or xi1 not smooth enough over this step: redo it landing on the grid.
                land = LAND_AFTER_MISS
                h = j_next * dt_store - t
                nrej += 1
                located = False  # a switch inside the shorter step is located again
                continue
            _record_crossed(j_next, j_last, dt_store, step, yt, u_cross, rp, s, rec, dim)
            j_next = j_last
        if j_next <= n_out and abs(t_new - j_next * dt_store) <= 1e-12 * max(1.0, t_new):
            t_new = j_next * dt_store
            _record(j_next, t_new, Y, u, rp, s, rec, dim)
            j_next += 1
        if _branch_after_step(pw, located, switch, u, u0):
            u = closed_loop(t_new, Y, pw, rp, cp, dp, f1)
            nrhs += 1
            need_jac = True
        located = False
        flips = 0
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
        if not (_check_state(t, y, u, pd, s[S_CAP], m, dim)
                and _rate_ok(t, nstep, win, max_rate, m)):  # fmt: skip
            break
        h = h_new
    m[M_NSTEP], m[M_NREJ], m[M_NRHS] = nstep, nrej, nrhs
