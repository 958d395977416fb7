"""What every integration method shares: the closed loop, the measured signals, the output
grid bookkeeping (objective and metrics accumulated on the fly) and the failure checks."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .._jit import LEAF
from ..controllers.registry import control_law, project_states
from ..plant import (
    N_PLANT_STATES,
    P_PD,
    P_SDELAY,
    P_SNA,
    P_SNP,
    P_SNV,
    P_SNX,
    P_SQX,
    P_SSEED,
    P_UMODE,
    X_PRESS,
    hash_normal,
    saturate_current,
)
from ..plants.registry import plant_rates, plant_signals
from ..references import reference_eval
from .linalg import _size
from .settings import S_CAP, S_DT_OBJ, S_G1, S_G2, S_REFINE, S_STORE, S_T_FINAL, S_T_LATE
from .status import ST_ABANDONED, ST_CHATTER, ST_NONFINITE, ST_PRESSURE, ST_UNDERFLOW

NP = N_PLANT_STATES  # controller states start at x[NP]
FD_REL_STEP = 1.4901161193847656e-08  # sqrt(machine epsilon): fd_jacobian's relative step
FD_REL_STEP_MECH = 1e-11  # its relative step for the position and velocity columns

# Metric slots (see objective.METRICS for names and units).
M_OBJ, M_SE1, M_SU2, M_ISE, M_IAE, M_LATE, M_SS, M_UMAX, M_TV, M_PMAX = range(10)
M_NSTEP, M_NREJ, M_NRHS, M_STATUS, M_TFAIL, M_UPREV = range(10, 16)
N_METRICS = 16

# Absolute part of the tolerance of u [A] interpolated between step endpoints:
# rtol * (|u| + scale). BDF, where a point that fails takes the law at the step polynomial's
# state (one law evaluation), checks with U_SCALE; SDIRK, where a point that fails redoes the
# step and lands on the grid for the next sdirk.LAND_AFTER_MISS steps (some 13 RHS evaluations
# each), with U_SCALE_CROSS: an absolute u error of rtol x 0.1 A moves the objective's
# sum of u^2 by about what the xi1 check's atol(xi1) = rtol x 0.01 m moves its sum of e1^2
# (docs/numerics.md).
U_SCALE = 1e-2
U_SCALE_CROSS = 1e-1

# The valve switch u = 0 is located to this fraction of the step that crosses it.
SWITCH_RTOL = 1e-9
# A step shortened to end at the switch that ends short of it switches there when u has
# fallen below this fraction of its value at the step's start.
SWITCH_NEAR = 1e-2

# |xi3| may exceed P_d by this fraction before a run counts as failed: the clamped orifice
# law stops the valve flow at P_d, so a smaller excess is integration error, not physics.
PRESSURE_MARGIN = 1e-4


@nb.njit(**LEAF)
def closed_loop(t, x, pp, rp, cp, dp, out):
    """Write x' of plant + controller states into ``out``; return the applied u [A].

    The continuous law measures the plant's signals (the measured block and the
    acceleration, ehss.plants.registry) exactly; the plant gets the commanded current
    limited to its ``current_limit``.
    """
    r, r1, r2, r3 = reference_eval(t, rp)
    y1, y2, y3, acc = plant_signals(t, x, pp)
    u = control_law(t, y1, y2, y3, acc, x[NP:], cp, dp, r, r1, r2, r3, out[NP:])
    u = saturate_current(u, pp)
    plant_rates(t, x, u, acc, pp, out)
    return u


@nb.njit(**LEAF, inline="always")
def _box_correction(y, dy, cp, yt, held, dim=None):
    """Cut the Newton correction ``dy`` of the controller states (x[NP:]) where y + dy
    would leave their admissible box; mark the components so cut in ``held``."""
    n = _size(dim, y)
    for c in range(NP, n):
        yt[c] = y[c] + dy[c]
    project_states(yt[NP:], cp)
    for c in range(NP, n):
        if yt[c] != y[c] + dy[c]:
            held[c] = True
            dy[c] = yt[c] - y[c]


@nb.njit(**LEAF, inline="always")
def _hold_residual(held, fp, r, dim=None):
    """Box-constrained Newton (SDIRK's stages, BDF's step): an estimate that the box put on
    its bound (``held``) stays there while its projected rate ``fp`` is zero, i.e. points
    outward, and its residual ``r`` is then no equation to solve (zeroed); one whose rate
    turns inward is released."""
    for c in range(NP, _size(dim, held)):
        if held[c]:
            if fp[c] != 0.0:
                held[c] = False
            else:
                r[c] = 0.0


@nb.njit(**LEAF, inline="always")
def _zero_held(held, dy, dim=None):
    """Zero the correction of the components held at their bound (the bound is exact)."""
    for c in range(NP, _size(dim, held)):
        if held[c]:
            dy[c] = 0.0


@nb.njit(**LEAF)
def fd_jacobian(t, y, f0, loop, atol, rtol, J, yt, fp, dim=None):
    """One-sided difference Jacobian ``J`` of the closed loop at (t, y), f0 = f(t, y).

    ``loop``: the closed loop's parameter vectors (pp, rp, cp, dp); ``yt``, ``fp``: scratch
    of the state's length.

    Column c steps by ``s max(|y_c|, atol_c / rtol)``, with s = sqrt(machine epsilon)
    (``FD_REL_STEP``) except for the position and the velocity, whose relative step is
    ``FD_REL_STEP_MECH`` = 1e-11, and every column steps forward except the load
    pressure's, which steps toward zero pressure.

    The position and velocity reach the control laws through the tracking errors (e1 =
    xi1 - r is about 1e-3 of xi1 near the set point) multiplied by the laws' high gains, and
    the adaptive laws' ``M^2 / (M |h| + eps)`` varies on the scale of |h| itself as h
    approaches its boundary layer: at the second transit of the Table 2 optimum (0.215 s)
    a step of 1.5e-8 of the position (3e-9 m) gives d(xi3')/d(xi1) 23-32 % off, a step of
    1e-10 of it or less within 2e-4 of each other (docs/numerics.md). At 1e-11 the
    difference's round-off is about 1e-5 of the column.

    The pressure column steps away from the orifice law's kink at |xi3| = P_d, where the
    valve flow stops. A loop that pins the pressure at supply (the adaptive robust law's
    first milliseconds) sits a few hundredths of a pascal below that kink, closer than the
    step (0.45 Pa); a forward step lands on the flat side and the Jacobian misses the steep
    slope that Newton needs (0.52x the adaptive robust law's batch time with the step
    toward zero; the others unchanged, docs/numerics.md).
    """
    pp, rp, cp, dp = loop
    n = _size(dim, y)
    for i in range(n):
        yt[i] = y[i]
    for c in range(n):
        s = FD_REL_STEP_MECH if c < X_PRESS else FD_REL_STEP
        d = s * max(abs(y[c]), atol[c] / rtol)
        if c == X_PRESS and y[c] > 0.0:
            d = -d
        yt[c] += d
        closed_loop(t, yt, pp, rp, cp, dp, fp)
        yt[c] = y[c]  # the closed loop only reads yt: one component to restore per column
        for i in range(n):
            J[i, c] = (fp[i] - f0[i]) / d


@nb.njit(**LEAF)
def control_only(t, x, pp, rp, cp, dp, scratch):
    """The applied u [A] at (t, x) without the plant's rates (scratch receives z')."""
    r, r1, r2, r3 = reference_eval(t, rp)
    y1, y2, y3, acc = plant_signals(t, x, pp)
    u = control_law(t, y1, y2, y3, acc, x[NP:], cp, dp, r, r1, r2, r3, scratch[NP:])
    return saturate_current(u, pp)


@nb.njit(**LEAF, inline="always")
def sensor_draw(seed, k, channel, noise, nseed):
    """hash_normal(seed, k, channel): read from ``noise[k, channel]`` where the table was
    drawn with this seed (``nseed``) and reaches sample k, else computed (the same number
    either way; docs/tuning.md, "The digital loop's cost")."""
    if seed == nseed and k < noise.shape[0]:
        return noise[k, channel]
    return hash_normal(seed, k, channel)


@nb.njit(**LEAF, inline="always")
def sampled_control(k, t, x, pp, rp, cp, dp, zdot, held, noise, nseed):
    """The digital controller at sample k: measure (noise, quantisation), compute, apply.

    ``held[0]`` carries the current computed one sample earlier (computation delay); the
    rates of the controller states (from the measured signals) go into ``zdot[NP:]``.
    Every sensor term is skipped when 0, so the ideal sensor is the exact continuous law.
    ``noise``, ``nseed``: a table of the sensors' standard normals and its seed
    (:func:`sensor_draw`; an empty table and -1 when there is none).
    """
    y1, y2, y3, acc = plant_signals(t, x, pp)
    seed = int(pp[P_SSEED])
    if pp[P_SNX] != 0.0:
        y1 += pp[P_SNX] * sensor_draw(seed, k, 0, noise, nseed)
    if pp[P_SNV] != 0.0:
        y2 += pp[P_SNV] * sensor_draw(seed, k, 1, noise, nseed)
    if pp[P_SNP] != 0.0:
        y3 += pp[P_SNP] * sensor_draw(seed, k, 2, noise, nseed)
    if pp[P_SNA] != 0.0:
        acc += pp[P_SNA] * sensor_draw(seed, k, 3, noise, nseed)
    if pp[P_SQX] != 0.0:
        y1 = pp[P_SQX] * math.floor(y1 / pp[P_SQX] + 0.5)
    r, r1, r2, r3 = reference_eval(t, rp)
    u = control_law(t, y1, y2, y3, acc, x[NP:], cp, dp, r, r1, r2, r3, zdot[NP:])
    u = saturate_current(u, pp)
    if pp[P_SDELAY] != 0.0:
        u, held[0] = held[0], u
    return u


@nb.njit(cache=True)
def _init_metrics(m):
    m[:] = 0.0
    m[M_TFAIL] = np.nan
    m[M_UPREV] = np.nan


@nb.njit(**LEAF)
def _record(j, t, y, u, rp, s, rec, dim=None):
    """Sample point j (time t [s]) of the output grid: objective, metrics, storage.

    ``s``: the run's settings (kernels/settings.py); ``rec``: its outputs (X, U, m), the
    stored states and u [A] (when ``s[S_STORE]``) and the metrics.

    Compiled without numba's runtime (``LEAF``; the row is copied by a loop, a slice
    assignment would need the runtime): called at each of a run's 2 000 grid points, it
    would take five reference-count updates on entry and five on exit with it (13 % of a
    certainty-equivalence run's samples with the other entries of the runtime,
    docs/numerics.md)."""
    X, U, m = rec
    refine = int(s[S_REFINE])
    if s[S_STORE] != 0.0:
        for c in range(_size(dim, y)):
            X[j, c] = y[c]
        U[j] = u
    if j > 0 and (refine == 1 or j % refine == 0):  # no integer division in the usual case
        dt_obj, g1, g2 = s[S_DT_OBJ], s[S_G1], s[S_G2]
        r = reference_eval(t, rp)[0]
        e1 = y[0] - r
        m[M_SE1] += e1 * e1
        m[M_SU2] += u * u
        m[M_OBJ] += g1 * e1 * e1 + g2 * u * u
        m[M_ISE] += e1 * e1 * dt_obj
        m[M_IAE] += abs(e1) * dt_obj
        if t > s[S_T_LATE] and abs(e1) > m[M_LATE]:
            m[M_LATE] = abs(e1)
        m[M_SS] = e1


@nb.njit(**LEAF)
def _quadratic(x, b, ub, t, u0, t_new, u1):
    """Lagrange quadratic through (b, ub), (t, u0), (t_new, u1), evaluated at x."""
    return (
        ub * (x - t) * (x - t_new) / ((b - t) * (b - t_new))
        + u0 * (x - b) * (x - t_new) / ((t - b) * (t - t_new))
        + u1 * (x - b) * (x - t) / ((t_new - b) * (t_new - t))
    )


@nb.njit(**LEAF)
def _u_coeffs(th, uh, t, u0, t_new, u1):
    """What :func:`_u_at` needs of a step (t, t_new] and the two endpoints before it: the
    nodes, values and denominators of the quadratic through the last three endpoints and
    the Newton term of the cubic through all four, computed once per step for all the grid
    points it crosses (the same operations as computing them per point: bit for bit the
    same u; a step of h_max = 1 s crosses 100 points)."""
    a, b = th[0], th[1]
    qa = _quadratic(a, b, uh[1], t, u0, t_new, u1)
    return (
        b, uh[1], t, u0, t_new, u1,
        (b - t) * (b - t_new), (t - b) * (t - t_new), (t_new - b) * (t_new - t),
        uh[0] - qa, (a - b) * (a - t) * (a - t_new),
    )  # fmt: skip


@nb.njit(**LEAF)
def _u_at(tj, k, rtol, u_scale):
    """u at tj by the cubic through four step endpoints, from :func:`_u_coeffs` ``k``.

    The error estimate is the difference to the quadratic through the last three; where it
    exceeds rtol * (|u| + u_scale) (``u_scale`` [A]: ``U_SCALE`` or ``U_SCALE_CROSS``) the
    point is not trusted and NaN is returned.
    """
    b, ub, t, u0, t_new, u1, db, dt, dn, na, da = k
    q = (
        ub * (tj - t) * (tj - t_new) / db
        + u0 * (tj - b) * (tj - t_new) / dt
        + u1 * (tj - b) * (tj - t) / dn
    )
    # cubic: the Newton term through (a, uh[0]) added to the quadratic
    c = q + na * (tj - b) * (tj - t) * (tj - t_new) / da
    if abs(c - q) > rtol * (abs(c) + u_scale):
        return math.nan
    return c


@nb.njit(**LEAF)
def _hermite_weights(s):
    """Cubic Hermite basis at s = (tj - t) / h: weights of y, h f0, Y, h f1."""
    return (
        (1.0 + 2.0 * s) * (1.0 - s) ** 2,
        s * (1.0 - s) ** 2,
        s * s * (3.0 - 2.0 * s),
        s * s * (s - 1.0),
    )


@nb.njit(**LEAF)
def _hermite(tj, step, out, dim=None):
    """Cubic Hermite state at tj in [t, t + h] from both endpoints and their slopes:
    ``step`` = (t, h, y, f0, Y, f1)."""
    t, h, y, f0, Y, f1 = step
    h00, h10, h01, h11 = _hermite_weights((tj - t) / h)
    for i in range(_size(dim, y)):
        out[i] = h00 * y[i] + h10 * h * f0[i] + h01 * Y[i] + h11 * h * f1[i]


@nb.njit(**LEAF)
def _dense(tj, t_new, h, order, D, out, dim=None):
    """The interpolating polynomial of the last accepted step (t_new - h, t_new] at tj."""
    n = _size(dim, out)
    for c in range(n):
        out[c] = D[0, c]
    p = 1.0
    for i in range(order):
        p *= (tj - (t_new - h * i)) / (h * (1 + i))
        for c in range(n):
            out[c] += D[i + 1, c] * p


@nb.njit(**LEAF)
def _dense_x1(tj, t_new, h, order, D):
    """Component 0 (xi1 [m]) of :func:`_dense` at tj, by the same operations."""
    out = D[0, 0]
    p = 1.0
    for i in range(order):
        p *= (tj - (t_new - h * i)) / (h * (1 + i))
        out += D[i + 1, 0] * p
    return out


@nb.njit(**LEAF)
def _switch_time(step, u0, u1, D, order, loop, yt, scratch, dim=None):
    """Where u changes sign on a step [t, t + h] whose endpoint u values u0, u1 [A] have
    opposite signs: Illinois regula falsi on u at the step's interpolated states, on the
    branch frozen over the step (smooth). ``step`` = (t, h, y, f0, Y, f1): the step and its
    endpoints' states and slopes. The interpolant is SDIRK's cubic Hermite through (y, f0)
    and (Y, f1) where ``order`` < 0, else BDF's polynomial of that order through the
    differences ``D`` (the step's, updated). ``loop``: (pp, rp, cp, dp); ``yt``,
    ``scratch``: work vectors. Returns a time at or just past the switch [s]."""
    pp, rp, cp, dp = loop
    t, h = step[0], step[1]
    a, b = t, t + h
    ua, ub = u0, u1
    side = 0
    for _ in range(60):
        if b - a <= SWITCH_RTOL * h:
            break
        c = b - ub * (b - a) / (ub - ua)
        if not (a < c < b):
            c = 0.5 * (a + b)
        if order < 0:
            _hermite(c, step, yt, dim)
        else:
            _dense(c, t + h, h, order, D, yt, dim)
        uc = control_only(c, yt, pp, rp, cp, dp, scratch)
        if uc == 0.0:
            return c
        if (uc > 0.0) == (ub > 0.0):
            b, ub = c, uc
            if side == 1:
                ua *= 0.5
            side = 1
        else:
            a, ua = c, uc
            if side == -1:
                ub *= 0.5
            side = -1
    return b


@nb.njit(**LEAF)
def _branch_after_step(pw, located, switch, u, u0):
    """After an accepted step of SDIRK or BDF: the valve's flow branch from its end on.

    ``switch``: u at the step's end has the other sign than the branch; ``located``: the
    step was shortened to end at a located switch, and one that ends a hair before it (the
    interpolant's accuracy) switches there when u has fallen close to zero over the step
    (below ``SWITCH_NEAR`` of u0). After a step under the model's own switching
    (``pw[P_UMODE]`` = 0) the branch is u's sign. Sets ``pw[P_UMODE]``; returns whether
    the branch changed (u and the slope must then be evaluated on the new one)."""
    if located and not switch:
        switch = abs(u) <= SWITCH_NEAR * abs(u0)
    if switch or pw[P_UMODE] == 0.0:
        pw[P_UMODE] = -pw[P_UMODE] if switch else (1.0 if u >= 0.0 else -1.0)
        return True
    return False


@nb.njit(**LEAF)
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


@nb.njit(**LEAF)
def _check_state(t, y, u, pd, cap, m, dim=None):
    """Flag a run that ends here: non-finite state or u, |xi3| >= P_d
    (docs/interpretations.md, sections 1 and 5), or the partial objective at or above
    ``cap`` (abandoned: the value is a lower bound)."""
    if not math.isfinite(u):
        m[M_STATUS] = ST_NONFINITE
        m[M_TFAIL] = t
        return False
    for i in range(_size(dim, y)):
        if not math.isfinite(y[i]):
            m[M_STATUS] = ST_NONFINITE
            m[M_TFAIL] = t
            return False
    if abs(y[2]) >= pd * (1.0 + PRESSURE_MARGIN):
        m[M_STATUS] = ST_PRESSURE
        m[M_TFAIL] = t
        return False
    if m[M_OBJ] >= cap:
        m[M_STATUS] = ST_ABANDONED
        m[M_TFAIL] = t
        return False
    return True


# The step-rate check (Integrator.max_step_rate) counts accepted steps over windows of this
# length [s], from the end of the first one (the start-up, whose short steps are physics).
RATE_WINDOW = 0.05
# With the recogniser on: a start-up of at least STALL_STEPS steps whose mean step is below
# STALL_STEP [s] has stalled (the hard start of the paper variant averages 1e-6 s).
STALL_STEPS = 2000
STALL_STEP = 1e-9


@nb.njit(**LEAF)
def _rate_ok(t, nstep, win, max_rate, m):
    """Per accepted step: False (status CHATTER) once more than ``max_rate * RATE_WINDOW``
    steps fall inside one window after the start-up. ``win`` = (window start [s], steps
    then), initially (-1, 0).

    Inside the start-up window short steps are physics, but a run whose mean step stays
    below ``STALL_STEP`` over ``STALL_STEPS`` steps is stuck (a start-up that would spend
    the whole step budget in microseconds): False, status UNDERFLOW.
    """
    if math.isinf(max_rate):
        return True
    if t < RATE_WINDOW:
        if nstep >= STALL_STEPS and t < nstep * STALL_STEP:
            m[M_STATUS] = ST_UNDERFLOW
            m[M_TFAIL] = t
            return False
        return True
    if win[0] < 0.0 or t - win[0] >= RATE_WINDOW:
        win[0] = t
        win[1] = nstep
        return True
    if nstep - win[1] > max_rate * RATE_WINDOW:
        m[M_STATUS] = ST_CHATTER
        m[M_TFAIL] = t
        return False
    return True


@nb.njit(cache=True)
def start_run(x0, loop, s, rec, f0):
    """The first point of an error-controlled run, the same for every method: reset the
    metrics, u(0) and x'(0) into ``f0``, record sample 0, check the state. ``loop``: (pp,
    rp, cp, dp); ``s``: the settings; ``rec``: the outputs (X, U, m).

    Returns (y, u, n_out, dt_store, ok): y is a copy of x0, n_out the last grid index,
    dt_store the storage step [s]. When ``ok`` is False the run has already ended (status
    set, one RHS evaluation counted).
    """
    pp, rp, cp, dp = loop
    m = rec[2]
    _init_metrics(m)
    y = x0.copy()
    pd = pp[P_PD]
    u = closed_loop(0.0, y, pp, rp, cp, dp, f0)
    _record(0, 0.0, y, u, rp, s, rec)
    _track_u(u, y, pd, m)
    n_out, dt_store = grid_size(s)
    ok = _check_state(0.0, y, u, pd, s[S_CAP], m)
    if not ok:
        m[M_NRHS] = 1
    return y, u, n_out, dt_store, ok


@nb.njit(**LEAF)
def grid_size(s):
    """(n_out, dt_store) of the settings ``s``: the last index of the storage grid and its
    step [s] (``refine`` stored samples per objective sample)."""
    refine = int(s[S_REFINE])
    dt_obj = s[S_DT_OBJ]
    return int(round(s[S_T_FINAL] / dt_obj)) * refine, dt_obj / refine
