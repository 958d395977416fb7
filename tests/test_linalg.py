"""The small dense linear algebra of the implicit kernels (kernels/linalg.py), on the
iteration matrices the integrators actually factor: E = I - h gamma J with J the closed
loop's finite-difference Jacobian, whose rows span many orders of magnitude (a position in
m, a load pressure in Pa, an estimate of order 1e-9)."""

from __future__ import annotations

import numpy as np
import pytest

from ehss import references as R
from ehss.controllers import AdaptiveBackstepping
from ehss.controllers.adaptive_robust import AdaptiveRobust
from ehss.kernels.common import closed_loop, fd_jacobian
from ehss.kernels.linalg import _apply, _inverse, _lu, _solve
from ehss.objective import Objective
from ehss.plant import P_PD, plant_from_name
from ehss.simulate import Integrator, _prepare, simulate


def iteration_matrices(ctrl, hs=(1e-7, 1e-5, 1e-3, 0.2)):
    """(E, y, atol): E = I - h / 4 J (SDIRK's gamma) at random states y of the plant's range."""
    plant = plant_from_name("vibrator-ground")
    pp, rp, cp, dp, x0, atol = _prepare(plant, ctrl, R.step(0.2), Objective(), Integrator())
    rng = np.random.default_rng(3)
    n = x0.size
    out = []
    for _ in range(4):
        y = x0.copy()
        y[0] = rng.uniform(0.0, 0.2)
        y[1] = rng.uniform(-0.05, 0.05)
        y[2] = rng.uniform(-0.5, 0.5) * pp[0]
        f0, J, yt, fp = np.empty(n), np.empty((n, n)), np.empty(n), np.empty(n)
        closed_loop(0.1, y, pp, rp, cp, dp, f0)
        fd_jacobian(0.1, y, f0, (pp, rp, cp, dp), atol, 1e-7, J, yt, fp)
        out += [(np.eye(n) - 0.25 * h * J, y, atol) for h in hs]
    return out


def exact_solve(E, b):
    """E^-1 b to 40 digits (mpmath, which sympy brings), rounded to floats."""
    import mpmath

    with mpmath.workdps(40):
        x = mpmath.lu_solve(mpmath.matrix(E.tolist()), mpmath.matrix(b.tolist()))
        return np.array([float(v) for v in x])


@pytest.mark.parametrize(
    "ctrl",
    [AdaptiveBackstepping(variant="paper").with_gains([16.0, 6e-9]), AdaptiveRobust()],
    ids=["paper", "arc"],
)
def test_inverse_from_the_factors_solves_like_the_substitutions(ctrl):
    """The product with the explicit inverse is as accurate as the substitutions, against a
    40-digit solve, in the weighted norm that the Newton iteration and the error estimate
    use (rtol 1e-7; the raw condition numbers, 1e12-1e26, are mostly scaling): within 10x
    of the substitutions' error or 1e-9 (measured: 1e-19 to 7e-8 of the tolerance unit for
    both), and far below Newton's stopping tolerance, 1e-2 of that unit."""
    rng = np.random.default_rng(0)
    for E, y, atol in iteration_matrices(ctrl):
        n = E.shape[0]
        F, piv = E.copy(), np.empty(n, dtype=np.int64)
        assert _lu(F, piv)
        W = np.empty((n, n))
        _inverse(F, piv, W)
        w = 1.0 / (atol + 1e-7 * np.abs(y))  # the weights of kernels.linalg._norm
        for _ in range(5):
            b = rng.normal(size=n) / w  # a residual of tolerance size in each component
            x_ref = exact_solve(E, b)
            x_lu, x_inv = b.copy(), b.copy()
            _solve(F, piv, x_lu)
            _apply(W, x_inv, np.empty(n))
            size = max(1.0, np.sqrt(np.mean((w * x_ref) ** 2)))
            err_lu, err_inv = (
                np.sqrt(np.mean((w * (x - x_ref)) ** 2)) / size for x in (x_lu, x_inv)
            )
            assert err_inv <= max(10.0 * err_lu, 1e-9)
            assert max(err_lu, err_inv) <= 1e-6


def test_inverse_with_row_exchanges_and_a_singular_matrix():
    A = np.array([[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [3.0, 0.0, 5.0]])
    F, piv = A.copy(), np.empty(3, dtype=np.int64)
    assert _lu(F, piv)
    assert list(piv) != [0, 1, 2]  # pivoting happened
    W = np.empty((3, 3))
    _inverse(F, piv, W)
    np.testing.assert_allclose(W, np.linalg.inv(A), rtol=1e-14, atol=1e-15)
    S = np.array([[1.0, 2.0], [2.0, 4.0]])
    assert not _lu(S.copy(), np.empty(2, dtype=np.int64))


def test_pressure_column_of_the_jacobian_keeps_the_steep_side_of_the_orifice_kink():
    """Pinned at supply (the adaptive robust law's first microseconds, u ~ 80 A) the load
    pressure settles a few hundredths of a pascal below P_d, where the valve flow stops: a
    difference step of 0.45 Pa toward P_d lands on the flat side. fd_jacobian steps the
    pressure toward zero, and its d(xi3')/d(xi3) is the steep slope below the kink (to
    1 %, against a 1e-4 Pa step), which the forward step misses by far."""
    plant = plant_from_name("vibrator-ground")
    ctrl = AdaptiveRobust().with_gains([200.0, 44.9, 1e4, 4.16e-3])
    integ = Integrator()
    res = simulate(plant, ctrl, R.step(0.2), objective=Objective(t_final=1e-5, sample_dt=1e-5),
                   integrator=integ, refine=1)  # fmt: skip
    pp, rp, cp, dp, x0, atol = _prepare(plant, ctrl, R.step(0.2), Objective(), integ)
    y, t = res.x[-1].copy(), 1e-5
    gap = pp[P_PD] - y[2]  # P_d - xi3 [Pa]
    n = y.size
    f0, J, yt, fp = np.empty(n), np.empty((n, n)), np.empty(n), np.empty(n)
    closed_loop(t, y, pp, rp, cp, dp, f0)
    step = 1.4901161193847656e-08 * abs(y[2])
    assert res.u[-1] > 10.0 and 0.0 < gap < step  # the case: u > 0, nearer the kink than a step
    fd_jacobian(t, y, f0, (pp, rp, cp, dp), atol, 1e-7, J, yt, fp)

    def rate(x3):
        z = y.copy()
        z[2] = x3
        out = np.empty(n)
        closed_loop(t, z, pp, rp, cp, dp, out)
        return out[2]

    steep = (f0[2] - rate(y[2] - 1e-4)) / 1e-4
    forward = (rate(y[2] + step) - f0[2]) / step
    assert steep < -1e8  # [1/s]: the pinned pressure's time constant is nanoseconds
    assert J[2, 2] == pytest.approx(steep, rel=1e-2)
    assert abs(forward - steep) > 0.5 * abs(steep)


def test_position_column_of_the_jacobian_resolves_the_boundary_layer_approach():
    """Just before the Table 2 optimum's second transit of the law's boundary layer (u about
    5e-7 A at 0.2153 s), d(xi3')/d(xi1) changes by tens of percent over a position step of
    1.5e-8 relative (3e-9 m). fd_jacobian's position and velocity columns step by 1e-11
    relative: their entries agree with a central difference at 1e-12 relative to 1e-3,
    where the sqrt(eps) forward step misses d(xi3')/d(xi1) by more than 10 %."""
    from ehss.kernels.common import FD_REL_STEP, FD_REL_STEP_MECH

    plant = plant_from_name("vibrator-ground")
    ctrl = AdaptiveBackstepping(variant="paper").with_gains([16.0, 4.13e-8])
    tight = Integrator(method="sdirk", rtol=1e-10, bdf_startup=0.0, max_steps=10**6)
    t = 0.2153
    res = simulate(plant, ctrl, R.step(0.2), objective=Objective(t_final=t, sample_dt=t / 10),
                   integrator=tight)  # fmt: skip
    pp, rp, cp, dp, x0, atol = _prepare(plant, ctrl, R.step(0.2), Objective(), Integrator())
    y, n = res.x[-1].copy(), res.x.shape[1]
    assert 0.0 < res.u[-1] < 1e-5  # [A]: the approach to the switch
    f0, J, yt, fp = np.empty(n), np.empty((n, n)), np.empty(n), np.empty(n)
    closed_loop(t, y, pp, rp, cp, dp, f0)
    fd_jacobian(t, y, f0, (pp, rp, cp, dp), atol, 1e-7, J, yt, fp)

    def rates(k, d):
        z = y.copy()
        z[k] += d
        out = np.empty(n)
        closed_loop(t, z, pp, rp, cp, dp, out)
        return out

    assert FD_REL_STEP_MECH < FD_REL_STEP
    for k in (0, 1):
        d = 1e-12 * max(abs(y[k]), atol[k] / 1e-7)
        central = (rates(k, d) - rates(k, -d)) / (2.0 * d)
        assert J[2, k] == pytest.approx(central[2], rel=1e-3)
    d = FD_REL_STEP * max(abs(y[0]), atol[0] / 1e-7)
    coarse = (rates(0, d)[2] - f0[2]) / d
    assert abs(coarse - J[2, 0]) > 0.1 * abs(J[2, 0])
