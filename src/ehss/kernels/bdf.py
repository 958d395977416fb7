"""Variable-order BDF (numerical differentiation formulas, orders 1-5) with a quasi-constant
step size and simplified Newton: the method of SUNDIALS CVODE and of scipy's ``BDF``
(Shampine & Reichelt, "The MATLAB ODE suite", SIAM J. Sci. Comput. 18, 1997), compiled.

Why: one step costs one to three RHS evaluations (the Newton iterations of a single stage)
and a Jacobian is formed only when Newton fails with a stale one, so a smooth 20 s run of
the closed loop needs a few thousand RHS evaluations where SDIRK4's five stages need
14 000 to 26 000 (docs/numerics.md). The step history is kept as the backward differences
D of the interpolating polynomial, which is also the dense output: a step crosses the
output grid freely and the state at a grid point is that polynomial, of the order the error
control runs at (unlike a cubic Hermite between SDIRK's endpoints, it is as accurate as the
step itself, so u may be re-evaluated there; tests compare Obj with Radau at 1e-6). u at a
grid point inside a step is interpolated between step endpoints as SDIRK does it
(``_u_at``: the cubic through four endpoints, checked against the quadratic through
three) and comes from the law at the polynomial's state only where that check fails: one
law evaluation per grid point, as many as the RHS evaluations of a smooth run, was a tenth
of its time (docs/numerics.md). u at each accepted step endpoint (peak current, total
variation, the interpolation) is that of the last Newton iterate, whose state is within the
Newton tolerance of the endpoint.

Box-constrained Newton: the controller states with a projection (the adaptive laws'
estimates) never leave their box in the continuous solution, so every Newton correction is
cut where it would take them out (``project_states``), and a component held at its bound
by that cut is left out of the step's error estimate. Without it, a thin estimate box
(theta_hat3: width 1e-9, atol 1e-16) crossed by long high-order steps gave Obj errors up
to 5e-5 relative at some points, unseen by the error estimate (docs/numerics.md). A
component so held stays on its bound while its projected rate is zero (it points outward):
its residual is then not iterated, as in SDIRK's stages.

The valve switch, as in SDIRK: each step integrates the orifice branch of u at its start
(``P_UMODE``), a step whose end has the other sign is redone to end at u = 0, located on the
step's polynomial (``_switch_time``), and BDF restarts at order 1 on the new branch (the
solution has a kink there, which the history's polynomial does not represent).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .._jit import LEAF, PART
from ..controllers.registry import project_states
from ..plant import P_PD, P_UMODE
from .common import (
    M_NREJ,
    M_NRHS,
    M_NSTEP,
    M_STATUS,
    M_TFAIL,
    NP,
    SWITCH_RTOL,
    U_SCALE,
    _box_correction,
    _branch_after_step,
    _check_state,
    _dense,
    _dense_x1,
    _hold_residual,
    _rate_ok,
    _record,
    _switch_time,
    _track_u,
    _u_at,
    _u_coeffs,
    _zero_held,
    closed_loop,
    control_only,
    fd_jacobian,
    grid_size,
    start_run,
)
from .linalg import _lu, _norm, _size, _solve
from .settings import S_CAP, S_H_INIT, S_H_MAX, S_MAX_RATE, S_MAX_STEPS, S_RTOL, S_STORE
from .status import ST_MAXSTEPS, ST_UNDERFLOW

MAX_ORDER = 5
NEWTON_MAXITER = 4
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
# NDF coefficients (Shampine & Reichelt, Table 1; kappa = 0 at order 5 is plain BDF5).
_KAPPA = np.array([0.0, -0.1850, -1.0 / 9.0, -0.0823, -0.0415, 0.0])
_GAMMA = np.concatenate((np.zeros(1), np.cumsum(1.0 / np.arange(1, MAX_ORDER + 1))))
_ALPHA = (1.0 - _KAPPA) * _GAMMA
_ERRC = _KAPPA * _GAMMA + 1.0 / np.arange(1, MAX_ORDER + 2)


@nb.njit(**LEAF)
def _compute_r(order, factor, out):
    """The (order+1)^2 matrix that maps differences at step h to differences at factor*h."""
    for j in range(order + 1):
        out[0, j] = 1.0
    for i in range(1, order + 1):
        for j in range(order + 1):
            if j == 0:
                out[i, j] = 0.0
            else:
                out[i, j] = out[i - 1, j] * (i - 1 - factor * j) / i


def _u_table():
    """U = R(order, 1) of :func:`_compute_r` for every order, computed once at import by
    its Python function (no compilation; the same double-precision operations, so the
    same numbers as computing it per call)."""
    tab = np.zeros((MAX_ORDER + 1, MAX_ORDER + 1, MAX_ORDER + 1))
    for order in range(MAX_ORDER + 1):
        _compute_r.py_func(order, 1.0, tab[order])
    return tab


_U = _u_table()
# _u_coeffs's result before a step has computed it (the type the kernel's variable has)
_U_UNSET = (math.nan,) * 11


@nb.njit(**LEAF)
def _change_d(D, order, factor, R, RU, tmp, dim=None):
    """Rescale the difference array D to a new step size h * factor (in place); the
    order's U = R(order, 1) comes from the table ``_U``."""
    _compute_r(order, factor, R)
    k = order + 1
    # U is upper triangular (U[q, j] = 0 exactly for q > j: the factor (q - 1 - j) of its
    # recursion), so RU = R U sums over q <= j only; and RU's column 0 is (1, 0, ..., 0)
    # (R[i, 0] = 0 for i >= 1, U[0, 0] = 1), so D's row 0 stays. The terms left out are
    # exact zeros: the same doubles as the full products.
    for i in range(k):
        for j in range(k):
            s = 0.0
            for q in range(j + 1):
                s += R[i, q] * _U[order, q, j]
            RU[i, j] = s
    n = D.shape[1] if dim is None else len(dim)
    for j in range(1, k):  # D[1:k] <- (RU^T D[:k])[1:]
        for c in range(n):
            s = 0.0
            for i in range(k):
                s += RU[i, j] * D[i, c]
            tmp[j, c] = s
    for j in range(1, k):
        for c in range(n):
            D[j, c] = tmp[j, c]


@nb.njit(**LEAF)
def _accept_d(D, order, d, dim=None):
    """Update the differences for an accepted step with Newton's total correction ``d``
    (D^{j+1} y_n = D^j y_n - D^j y_{n-1})."""
    n = _size(dim, d)
    for c in range(n):
        D[order + 2, c] = d[c] - D[order + 1, c]
        D[order + 1, c] = d[c]
    for i in range(order, -1, -1):
        for c in range(n):
            D[i, c] += D[i + 1, c]


@nb.njit(**LEAF)
def _restart_d(D, y, f, h, dim=None):
    """Differences of a start at order 1 from state y with slope f and step h; returns 1."""
    n = _size(dim, y)
    for c in range(n):
        D[0, c] = y[c]
        D[1, c] = f[c] * h
    for i in range(2, D.shape[0]):
        for c in range(n):
            D[i, c] = 0.0
    return 1


@nb.njit(cache=True, error_model="numpy")  # as in the batch: see kernels/batch.py
def bdf_run(x0, pp, rp, cp, dp, atol, s, X, U, m, dim=None):
    """Integrate the closed loop with variable-order NDF/BDF; metrics into ``m``.

    Same arguments and outputs as :func:`ehss.kernels.sdirk.sdirk_run` (``s[S_STARTUP]`` is
    SDIRK's: this method is BDF throughout). Grid points inside an accepted step get the
    state of the step's interpolating polynomial and u interpolated between step endpoints
    where that passes its check, else from the law at the polynomial's state. ``dim``: the
    state size as a compile-time constant (:func:`ehss.kernels.linalg.size_tag`) or None.
    """
    y_end = np.empty(x0.shape[0] + 1)
    bdf_core(x0, (pp, rp, cp, dp), atol, s, (X, U, m), y_end, dim)


@nb.njit(cache=True)
def _workspace(y, f0, n):
    """BDF's work arrays around the state ``y`` and its slope ``f0``: vectors (y, f0, fp,
    yt, y_new, y_pred, psi, d: Newton's total correction, dy), matrices (J, E = I - c J),
    the pivots, the mask ``held`` of estimates on a bound, and the history (D: the
    differences, D_step: those of a step being located, R, RU, tmp: for rescaling D)."""
    vec = (y, f0, np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
           np.empty(n), np.empty(n))  # fmt: skip
    mats = (np.empty((n, n)), np.empty((n, n)))
    hist = (
        np.zeros((MAX_ORDER + 3, n)), np.empty((MAX_ORDER + 3, n)),
        np.empty((MAX_ORDER + 1, MAX_ORDER + 1)), np.empty((MAX_ORDER + 1, MAX_ORDER + 1)),
        np.empty((MAX_ORDER + 1, n)),
    )  # fmt: skip
    return vec, mats, np.empty(n, dtype=np.int64), np.zeros(n, dtype=np.bool_), hist


@nb.njit(**PART)
def _predict(D, order, y_pred, psi, dim=None):
    """The predictor y_pred (the history's polynomial at the new step's end) and psi =
    sum gamma_i D[i] / alpha of the order, the known part of the implicit equation."""
    for c in range(_size(dim, y_pred)):
        s = 0.0
        for i in range(order + 1):
            s += D[i, c]
        y_pred[c] = s
        s = 0.0
        for i in range(1, order + 1):
            s += D[i, c] * _GAMMA[i]
        psi[c] = s / _ALPHA[order]


@nb.njit(**PART)
def _newton(t_new, cc, loop, atol, rtol, ws, need_lu, current_jac, dim=None):
    """Simplified Newton for the step's state y_new at t_new [s] (from the predictor, the
    total correction into ``d``), on E = I - cc J (factored again where ``need_lu``); a
    stale Jacobian (``current_jac`` False) is refreshed once at the predictor.

    Returns (converged, iterations, u_it, need_lu, current_jac, RHS evaluations): u_it [A]
    is u at the last iterate."""
    (y, f0, fp, yt, y_new, y_pred, psi, d, dy), (J, E), piv, held, hist = ws
    pp, rp, cp, dp = loop
    n = _size(dim, y)
    newton_tol = max(10.0 * 2.220446049250313e-16 / rtol, min(0.03, math.sqrt(rtol)))
    converged = False
    n_iter = 0
    u_it = math.nan
    nrhs = 0
    while True:  # Newton, refreshing a stale Jacobian once
        if need_lu:
            for i in range(n):
                for c in range(n):
                    E[i, c] = -cc * J[i, c]
                E[i, i] += 1.0
            if not _lu(E, piv, dim):
                break
            need_lu = False
        for c in range(n):
            y_new[c] = y_pred[c]
            d[c] = 0.0
        dn_old = -1.0
        for c in range(n):
            held[c] = False
        for k in range(NEWTON_MAXITER):
            u_it = closed_loop(t_new, y_new, pp, rp, cp, dp, fp)
            nrhs += 1
            n_iter = k + 1
            finite = True
            for c in range(n):
                dy[c] = cc * fp[c] - psi[c] - d[c]
                if not math.isfinite(dy[c]):
                    finite = False
            if not finite:
                break
            # an estimate held on its bound is not iterated (else the history's
            # extrapolation, which does not know the bound, pulls it back inside
            # at the next iteration, and Newton fails however short the step)
            _hold_residual(held, fp, dy, dim)
            _solve(E, piv, dy, dim)
            _zero_held(held, dy, dim)
            _box_correction(y_new, dy, cp, yt, held, dim)
            dn = _norm(dy, y_pred, atol, rtol, dim)
            if not math.isfinite(dn):
                break
            rate = dn / dn_old if dn_old > 0.0 else -1.0
            if rate >= 0.0 and (
                rate >= 1.0 or rate ** (NEWTON_MAXITER - k) / (1.0 - rate) * dn > newton_tol
            ):
                break
            for c in range(n):
                y_new[c] += dy[c]
                d[c] += dy[c]
            if dn == 0.0 or (rate >= 0.0 and rate / (1.0 - rate) * dn < newton_tol):
                converged = True
                break
            dn_old = dn
        if converged or current_jac:
            break
        closed_loop(t_new, y_pred, pp, rp, cp, dp, f0)
        fd_jacobian(t_new, y_pred, f0, loop, atol, rtol, J, yt, fp, dim)
        nrhs += n + 1
        current_jac = True
        need_lu = True
    return converged, n_iter, u_it, need_lu, current_jac, nrhs


@nb.njit(**PART)
def _step_error(order, atol, rtol, ws, dim=None):
    """The error estimate [1] of the step just solved (a component held at its bound by
    the box is exact there)."""
    (y, f0, fp, yt, y_new, y_pred, psi, d, dy), mats, piv, held, hist = ws
    for c in range(_size(dim, y)):
        dy[c] = 0.0 if held[c] else _ERRC[order] * d[c]
    return _norm(dy, y_new, atol, rtol, dim)


@nb.njit(**LEAF)
def _locate(t, h_abs, u0, u_it, order, loop, ws, dim=None):
    """Where u changes sign on the step [t, t + h_abs] just solved: regula falsi on the
    step's polynomial (a copy of the differences, updated as if accepted)."""
    (y, f0, fp, yt, y_new, y_pred, psi, d, dy), mats, piv, held, hist = ws
    D, D_step = hist[0], hist[1]
    for i in range(order + 3):
        for c in range(_size(dim, y)):
            D_step[i, c] = D[i, c]
    _accept_d(D_step, order, d, dim)
    return _switch_time((t, h_abs, y, f0, y_new, fp), u0, u_it, D_step, order, loop, yt, fp, dim)


@nb.njit(**LEAF)
def _flip_branch(t, h_abs, flips, loop, atol, rtol, ws, dim=None):
    """The step starts on the switch: the other branch from t (a branch that sends u
    straight back twice leaves this step to the model's switching), x' on it into f0, the
    history restarted at order 1, a fresh Jacobian. Returns the order (1)."""
    (y, f0, fp, yt, y_new, y_pred, psi, d, dy), (J, E), piv, held, hist = ws
    pw, rp, cp, dp = loop
    pw[P_UMODE] = -pw[P_UMODE] if flips <= 2 else 0.0
    closed_loop(t, y, pw, rp, cp, dp, f0)
    order = _restart_d(hist[0], y, f0, h_abs, dim)
    fd_jacobian(t, y, f0, loop, atol, rtol, J, yt, fp, dim)
    return order


@nb.njit(**PART)
def _record_step(j_next, step, uhist, loop, s, rec, ws, dim=None):
    """Record the grid points inside (t, t_new] of the accepted step ``step`` = (t, t_new,
    h_abs, order, u0, u_it): the state of the step's polynomial; u interpolated between the
    step endpoints (``uhist`` = (th, uh, n_hist), the two endpoints before t) where its
    check passes, else from the law at the polynomial's state. Returns the next grid index."""
    (y, f0, fp, yt, y_new, y_pred, psi, d, dy), mats, piv, held, hist = ws
    pw, rp, cp, dp = loop
    D = hist[0]
    t, t_new, h_abs, order, u0, u_it = step
    th, uh, n_hist = uhist
    n = _size(dim, y)
    rtol = s[S_RTOL]
    store = s[S_STORE] != 0.0
    n_out, dt_store = grid_size(s)
    ku_new = True  # the step's interpolation coefficients of u not yet computed
    ku = _U_UNSET
    while j_next <= n_out and j_next * dt_store <= t_new + 1e-12 * max(1.0, t_new):
        tj = j_next * dt_store
        if abs(tj - t_new) <= 1e-12 * max(1.0, t_new):
            for c in range(n):
                yt[c] = y_new[c]
            uj = control_only(tj, yt, pw, rp, cp, dp, fp)
        else:
            uj = math.nan
            if n_hist == 2:
                if ku_new:
                    ku = _u_coeffs(th, uh, t, u0, t_new, u_it)
                    ku_new = False
                uj = _u_at(tj, ku, rtol, U_SCALE)
            if math.isfinite(uj) and not store:
                yt[0] = _dense_x1(tj, t_new, h_abs, order, D)  # all _record reads then
            else:
                _dense(tj, t_new, h_abs, order, D, yt, dim)
                # the estimates' polynomial may swing out of their box between
                # endpoints (an estimate held on a bound leaves a kink in the history);
                # the solution does not
                project_states(yt[NP:], cp)
                if not math.isfinite(uj):
                    uj = control_only(tj, yt, pw, rp, cp, dp, fp)
        _record(j_next, tj, yt, uj, rp, s, rec, dim)
        j_next += 1
    return j_next


@nb.njit(**PART)
def _next_order(order, err, safety, atol, rtol, ws, dim=None):
    """Order and step factor for the next steps: the one of orders k-1, k, k+1 whose error
    estimate allows the largest step. Returns (order, factor)."""
    (y, f0, fp, yt, y_new, y_pred, psi, d, dy), mats, piv, held, hist = ws
    D = hist[0]
    n = _size(dim, y)
    if order > 1:
        for c in range(n):
            dy[c] = _ERRC[order - 1] * D[order, c]
        e_m = _norm(dy, y, atol, rtol, dim)
    else:
        e_m = math.inf
    if order < MAX_ORDER:
        for c in range(n):
            dy[c] = _ERRC[order + 1] * D[order + 2, c]
        e_p = _norm(dy, y, atol, rtol, dim)
    else:
        e_p = math.inf
    f_m = e_m ** (-1.0 / order) if e_m > 0.0 else math.inf
    f_0 = err ** (-1.0 / (order + 1)) if err > 0.0 else math.inf
    f_p = e_p ** (-1.0 / (order + 2)) if e_p > 0.0 else math.inf
    best = f_0
    delta = 0
    if f_m > best:
        best = f_m
        delta = -1
    if f_p > best:
        best = f_p
        delta = 1
    return order + delta, min(MAX_FACTOR, safety * best)


@nb.njit(cache=True)
def _start(x0, loop, atol, s, rec, dim=None):
    """The first point of a BDF run (:func:`ehss.kernels.common.start_run`), its history
    at order 1 and its first Jacobian; ``loop``: (pp, rp, cp, dp).

    Returns (ok, wloop, ws, u, h_abs, order, nrhs): ``ok`` False where the run has already
    ended; ``wloop`` is ``loop`` with the plant vector whose valve branch is frozen between
    switches (``P_UMODE``), ``ws`` the work arrays (:func:`_workspace`), u [A] at t = 0,
    the first step [s], the order and the RHS evaluations so far."""
    pp, rp, cp, dp = loop
    n = _size(dim, x0)
    f0 = np.empty(n)
    # The plant vector with the valve's flow branch frozen between switches (P_UMODE), as
    # in SDIRK: every step integrates one branch, and steps end on the switch u = 0.
    pw = pp.copy()
    pw[P_UMODE] = 0.0
    wloop = (pw, rp, cp, dp)
    y, u, n_out, dt_store, ok = start_run(x0, wloop, s, rec, f0)
    ws = _workspace(y, f0, n)
    if not ok:
        return False, wloop, ws, u, 0.0, 0, 1
    vec, (J, E), piv, held, hist = ws
    pw[P_UMODE] = 1.0 if u >= 0.0 else -1.0
    h_abs = min(s[S_H_INIT], s[S_H_MAX], n_out * dt_store)
    order = _restart_d(hist[0], y, f0, h_abs, dim)
    nrhs = 1
    fd_jacobian(0.0, y, f0, wloop, atol, s[S_RTOL], J, vec[3], vec[2], dim)
    nrhs += n
    return True, wloop, ws, u, h_abs, order, nrhs


@nb.njit(cache=True)
def bdf_core(x0, loop, atol, s, rec, y_end, dim=None):
    """:func:`bdf_run` on ``loop`` = (pp, rp, cp, dp) into ``rec`` = (X, U, m), that also
    returns the state reached and the next step size [s] in ``y_end`` (n + 1 entries), for a
    method that continues from there (SDIRK's start-up)."""
    if dim is not None and len(dim) != x0.shape[0]:
        raise ValueError("dim must be size_tag(x0.size): the kernel indexes by its length")
    ok, wloop, ws, u, h_abs, order, nrhs = _start(x0, loop, atol, s, rec, dim)
    if ok:
        aux = (np.zeros(2), np.zeros(2), np.array([-1.0, 0.0]))
        _steps((u, h_abs, order, nrhs), wloop, atol, s, rec, ws, aux, y_end, dim)


@nb.njit(**LEAF)
def _steps(start, wloop, atol, s, rec, ws, aux, y_end, dim=None):
    """BDF's steps from ``start`` = (u [A] at t = 0, the first step [s], the order, the RHS
    evaluations so far) to the end of the grid or a failure; the counts into the metrics,
    the state reached and the next step into ``y_end``. ``wloop``: (pw, rp, cp, dp), ``pw``
    the plant vector whose valve branch is frozen over each step; ``ws``: the work arrays
    (:func:`_workspace`); ``aux`` = (th, uh, win): the two step endpoints (time [s], u [A])
    before t, and the step-rate window (:func:`ehss.kernels.common._rate_ok`).

    Compiled without numba's runtime (``LEAF``, the arrays allocated by the caller), with
    the parts of a step inlined (``PART``: see ehss._jit)."""
    (y, f0, fp, yt, y_new, y_pred, psi, d, dy), (J, E), piv, held, hist = ws
    D, R, RU, tmp = hist[0], hist[2], hist[3], hist[4]
    th, uh, win = aux
    pw, rp, cp, dp = wloop
    m = rec[2]
    u, h_abs, order, nrhs = start
    n = _size(dim, y)
    pd = pw[P_PD]
    rtol = s[S_RTOL]
    h_max = s[S_H_MAX]
    max_steps = int(s[S_MAX_STEPS])
    n_out, dt_store = grid_size(s)
    located = False  # the step being taken was shortened to end at a located switch
    flips = 0  # branch changes at the current t without a step taken (a guard against Zeno)
    restart = False  # the accepted step ended on the switch: restart at order 1
    t = 0.0
    t_end = n_out * dt_store
    j_next, n_equal, need_lu = 1, 0, True
    nstep, nrej = 0, 0
    n_hist = 0
    u0 = u
    while j_next <= n_out:
        if nstep >= max_steps:
            m[M_STATUS] = ST_MAXSTEPS
            m[M_TFAIL] = t
            break
        if h_abs > h_max:
            _change_d(D, order, h_max / h_abs, R, RU, tmp, dim)
            h_abs = h_max
            n_equal = 0
            need_lu = True
        current_jac = False
        while True:  # until a step is accepted
            if h_abs < 1e-14 * max(1.0, t):
                m[M_STATUS] = ST_UNDERFLOW
                m[M_TFAIL] = t
                m[M_NSTEP], m[M_NREJ], m[M_NRHS] = nstep, nrej, nrhs
                return
            if t + h_abs > t_end:
                _change_d(D, order, (t_end - t) / h_abs, R, RU, tmp, dim)
                h_abs = t_end - t
                n_equal = 0
                need_lu = True
            t_new = t + h_abs
            if t_end - t_new <= 1e-12 * max(1.0, t_end):
                t_new = t_end
            _predict(D, order, y_pred, psi, dim)
            converged, n_iter, u_it, need_lu, current_jac, used = _newton(
                t_new, h_abs / _ALPHA[order], wloop, atol, rtol, ws, need_lu, current_jac, dim
            )
            nrhs += used
            if not converged:
                nrej += 1
                _change_d(D, order, 0.5, R, RU, tmp, dim)
                h_abs *= 0.5
                n_equal = 0
                need_lu = True
                continue
            safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter)
            err = _step_error(order, atol, rtol, ws, dim)
            if err > 1.0:
                nrej += 1
                factor = max(MIN_FACTOR, safety * err ** (-1.0 / (order + 1)))
                _change_d(D, order, factor, R, RU, tmp, dim)
                h_abs *= factor
                n_equal = 0
                need_lu = True  # the iteration matrix depends on h
                continue
            switch = u_it * pw[P_UMODE] < 0.0  # never under the model's switching (0)
            if switch and not located:
                # locate u = 0 on the step's polynomial and redo the step to end there
                ts = _locate(t, h_abs, u0, u_it, order, wloop, ws, dim)
                if ts - t > SWITCH_RTOL * h_abs:
                    located = True
                    _change_d(D, order, (ts - t) / h_abs, R, RU, tmp, dim)
                    h_abs = ts - t
                    n_equal = 0
                    need_lu = True
                    nrej += 1
                    continue
                # the step starts on the switch: the other branch from t
                flips += 1
                order = _flip_branch(t, h_abs, flips, wloop, atol, rtol, ws, dim)
                nrhs += n + 1
                n_equal = 0
                need_lu = True
                current_jac = True
                nrej += 1
                continue
            break
        # accepted: update the differences (D^{j+1} y_n = D^j y_n - D^j y_{n-1})
        n_equal += 1
        _accept_d(D, order, d, dim)
        j_next = _record_step(
            j_next, (t, t_new, h_abs, order, u0, u_it), (th, uh, n_hist), wloop, s, rec, ws, dim
        )
        # u at the endpoint: that of the last Newton iterate, whose state is within the
        # Newton tolerance (a small fraction of the local error tolerance) of y_new
        u = u_it
        if _branch_after_step(pw, located, switch, u, u0):
            u = closed_loop(t_new, y_new, pw, rp, cp, dp, f0)
            nrhs += 1
            restart = True
        located = False
        flips = 0
        th[0], th[1] = th[1], t
        uh[0], uh[1] = uh[1], u0
        u0 = u
        n_hist = min(n_hist + 1, 2)
        t = t_new
        for c in range(n):
            y[c] = y_new[c]
        nstep += 1
        _track_u(u, y, pd, m)
        if not (_check_state(t, y, u, pd, s[S_CAP], m, dim)
                and _rate_ok(t, nstep, win, s[S_MAX_RATE], m)):  # fmt: skip
            break
        if restart:
            # past the switch the solution has a kink (xi3' in u): the history's polynomial
            # does not hold across it, so BDF restarts at order 1 on the new branch's slope
            restart = False
            order = _restart_d(D, y, f0, h_abs, dim)
            fd_jacobian(t, y, f0, wloop, atol, rtol, J, yt, fp, dim)
            nrhs += n
            n_equal = 0
            need_lu = True
            continue
        if n_equal < order + 1:
            continue
        order, factor = _next_order(order, err, safety, atol, rtol, ws, dim)
        _change_d(D, order, factor, R, RU, tmp, dim)
        h_abs *= factor
        n_equal = 0
        need_lu = True
    m[M_NSTEP], m[M_NREJ], m[M_NRHS] = nstep, nrej, nrhs
    for c in range(n):
        y_end[c] = y[c]
    y_end[n] = h_abs
