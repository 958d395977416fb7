"""Plant and references (docs/interpretations.md, sections 1 and 2): physics, numerics,
validation."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import brentq

from ehss import references as R
from ehss.plant import (
    P_PD,
    P_UMODE,
    PAPER,
    TANH_ONE,
    TANH_SERIES,
    Disturbance,
    EHSSParams,
    LoadModel,
    Plant,
    fast_tanh,
    orifice_root,
    plant_from_name,
    pressure_rate,
)

# Table 1, written out again here: the hand-written right-hand sides below check the
# package's default plant against it through its dynamics.
B, VT, S, M, B0 = 2.2e9, 1e-3, 1.5e-3, 70.0, 590.0
K, ALPHA, GAMMA = 5.12e-5, 4.1816e-12, 8571.0
PD = 300e5 - 1e5


def _hand_rhs(t, x, u, theta, fc, fa, fv, d0, damp, dw, dph):
    """MyEq4 written from docs/interpretations.md, section 1 (no laminar region: callers keep
    dp >> the laminar pressure)."""
    xi1, xi2, xi3 = x
    d = d0 + damp * math.sin(dw * t + dph)
    beta = theta[0] + theta[1] * xi1**2 + theta[2] * xi2**2 + theta[3] * xi3**2
    b = B0 + fc + fa * math.tanh(xi2 / fv)
    sgn = math.copysign(1.0, u) if u != 0 else 0.0
    flow = K * u * math.sqrt(PD - sgn * xi3)
    leak = ALPHA * xi3 / (1.0 + GAMMA * abs(u))
    return np.array(
        [
            xi2 + d,
            (S * xi3 - b * xi2 - beta * xi1) / M,
            4.0 * B / VT * (flow - leak - S * xi2),
        ]
    )


@pytest.mark.parametrize("u", [0.012, -0.007, 0.0])
@pytest.mark.parametrize("x", [(0.05, 0.1, 2.0e6), (-0.13, -0.31, -4.5e6)])
def test_rhs_vibrator_ground_by_hand(x, u):
    dist = Disturbance(offset=0.1, amplitude=0.03, omega=2.0, phase=0.4)
    plant = plant_from_name("vibrator-ground", disturbance=dist)
    t = 0.37
    got = plant.rhs(t, x, u)
    want = _hand_rhs(t, x, u, (12500.0, 52500.0, 100.0, 1e-10), 5.0, 4.0, 0.05, 0.1, 0.03, 2.0, 0.4)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=0)
    # the vibrator-ground stiffness really differs from the nominal one here
    beta = 12500.0 + 52500.0 * x[0] ** 2 + 100.0 * x[1] ** 2 + 1e-10 * x[2] ** 2
    assert abs(beta - 15000.0) > 100.0


@pytest.mark.parametrize("u", [0.012, -0.007])
def test_rhs_nominal_by_hand(u):
    plant = plant_from_name("nominal")  # default disturbance d = 0.1
    x = (0.05, 0.1, 2.0e6)
    got = plant.rhs(1.0, x, u)
    want = _hand_rhs(1.0, x, u, (15000.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.05, 0.1, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=0)
    assert got[0] == pytest.approx(0.1 + 0.1, rel=1e-15)


def test_rest_is_an_equilibrium_without_disturbance():
    for name in ("nominal", "vibrator-ground"):
        plant = plant_from_name(name, disturbance=Disturbance.zero())
        np.testing.assert_array_equal(plant.rhs(0.0, (0.0, 0.0, 0.0), 0.0), np.zeros(3))
    # with d = 0.1 only the kinematic line moves
    plant = plant_from_name("nominal")
    np.testing.assert_array_equal(plant.rhs(0.0, (0.0, 0.0, 0.0), 0.0), [0.1, 0.0, 0.0])


def test_held_position_equilibrium_balances_flow_and_leakage():
    """At xi1* with xi2 = 0 the spring needs xi3* = beta xi1*/S; the valve must supply the
    leakage alpha xi3/(1 + gamma u) through k u sqrt(P_d - xi3). Solve for u by hand."""
    plant = plant_from_name("nominal", disturbance=Disturbance.zero())
    xi1 = 0.2
    xi3 = 15000.0 * xi1 / S  # 2e6 Pa
    u = brentq(
        lambda u: K * u * math.sqrt(PD - xi3) - ALPHA * xi3 / (1 + GAMMA * u), 0.0, 1.0, xtol=1e-18
    )
    assert u > 0
    f = plant.rhs(0.0, (xi1, 0.0, xi3), u)
    # scales: xi2' ~ S xi3 / m = 43 m/s^2, xi3' ~ 4B/Vt * S*1 m/s = 1.3e10 Pa/s
    assert f[0] == 0.0
    assert abs(f[1]) < 1e-12 * 43.0
    assert abs(f[2]) < 1e-9 * 4 * B / VT * K * u * math.sqrt(PD)
    # the same u with the wrong sign drives the pressure down
    assert plant.rhs(0.0, (xi1, 0.0, xi3), -u)[2] < 0


def test_orifice_law_is_sqrt_above_the_laminar_pressure_and_c1_at_it():
    p_lam = PAPER.laminar_pressure
    assert 0 < p_lam < 1e-3 * PD  # a region small against the working pressures
    for dp in (p_lam, 1.0001 * p_lam, 5e4, 1e6, PD):
        assert orifice_root(dp, p_lam) == math.sqrt(dp)
    assert orifice_root(0.0, p_lam) == 0.0
    assert orifice_root(-5.0, p_lam) == 0.0
    # continuity and C1 at the threshold (one-sided differences)
    h = 1e-3
    below = orifice_root(p_lam - h, p_lam)
    assert below == pytest.approx(math.sqrt(p_lam), abs=2 * h / (2 * math.sqrt(p_lam)))
    slope_below = (orifice_root(p_lam, p_lam) - orifice_root(p_lam - h, p_lam)) / h
    slope_above = (orifice_root(p_lam + h, p_lam) - orifice_root(p_lam, p_lam)) / h
    assert slope_below == pytest.approx(1 / (2 * math.sqrt(p_lam)), rel=1e-5)
    assert slope_above == pytest.approx(1 / (2 * math.sqrt(p_lam)), rel=1e-5)
    # Lipschitz at 0 (the pure sqrt is not): finite slope 3 / (2 sqrt p_lam)
    assert orifice_root(1e-9, p_lam) / 1e-9 == pytest.approx(3 / (2 * math.sqrt(p_lam)), rel=1e-9)
    # inside the region: between 0 and sqrt, monotone
    dps = np.linspace(0, p_lam, 101)
    vals = np.array([orifice_root(d, p_lam) for d in dps])
    assert np.all(np.diff(vals) > 0)
    assert np.all(vals <= np.sqrt(dps) + 1e-12)
    # laminar_pressure = 0 gives the paper's pure square root
    assert orifice_root(10.0, 0.0) == math.sqrt(10.0)


@given(st.floats(min_value=-40.0, max_value=40.0, allow_nan=False))
def test_fast_tanh_is_tanh_to_a_few_ulp(x):
    exact = math.tanh(x)
    assert abs(fast_tanh(x) - exact) <= 1.5e-15 * abs(exact)
    assert fast_tanh(-x) == -fast_tanh(x)


def test_fast_tanh_across_its_branches_and_at_the_edges():
    # dense sweeps over each branch: the series, the exp formula, the saturated tail
    xs = np.concatenate(
        [
            np.geomspace(1e-300, TANH_SERIES, 20001),
            np.linspace(TANH_SERIES, TANH_ONE, 200001),
            [np.nextafter(TANH_SERIES, 0.0), np.nextafter(TANH_ONE, 30.0), 19.06, 30.0],
        ]
    )
    rel = [abs(fast_tanh(x) - math.tanh(x)) / math.tanh(x) for x in xs]
    assert max(rel) <= 1.5e-15
    assert fast_tanh(0.0) == 0.0
    assert fast_tanh(math.inf) == 1.0 and fast_tanh(-math.inf) == -1.0
    assert math.isnan(fast_tanh(math.nan))


def test_orifice_region_reaches_the_plant_rhs():
    """Near supply pressure (P_d - xi3 = 0.4 laminar_pressure) the rhs uses the regularised
    root; with laminar_pressure = 0 it is the pure sqrt."""
    p_lam = PAPER.laminar_pressure
    dp = 0.4 * p_lam
    x = (0.0, 0.0, PD - dp)
    u = 0.01
    reg = plant_from_name("nominal", disturbance=Disturbance.zero()).rhs(0.0, x, u)[2]
    pure = plant_from_name(
        "nominal", params=EHSSParams(laminar_pressure=0.0), disturbance=Disturbance.zero()
    ).rhs(0.0, x, u)[2]
    c = 4 * B / VT
    leak = ALPHA * x[2] / (1 + GAMMA * u)
    assert pure == pytest.approx(c * (K * u * math.sqrt(dp) - leak), rel=1e-12)
    root = dp * (3 - dp / p_lam) / (2 * math.sqrt(p_lam))
    assert reg == pytest.approx(c * (K * u * root - leak), rel=1e-12)
    assert reg != pure
    # past P_d the argument is clamped: no valve flow, only leakage
    x = (0.0, 0.0, PD * (1 + 1e-6))
    f = plant_from_name("nominal", disturbance=Disturbance.zero()).rhs(0.0, x, u)[2]
    assert f == pytest.approx(-c * ALPHA * x[2] / (1 + GAMMA * u), rel=1e-12)


def test_valve_branch_switches_with_u_and_frozen_branches_continue_it_smoothly():
    """xi3' switches branch at u = 0 (sqrt(P_d -+ xi3), |u| in the leakage): continuous,
    with a slope jump in u computed here by hand; a frozen branch (P_UMODE = +-1, what SDIRK
    integrates between located switches) is the model on its own side and smooth across 0."""
    p = plant_from_name("nominal", disturbance=Disturbance.zero()).to_vector()
    pd, xi2, xi3 = p[P_PD], 0.01, 2e6
    assert p[P_UMODE] == 0.0  # the model's own switching by default

    def rate(u, mode):
        q = p.copy()
        q[P_UMODE] = mode
        return pressure_rate(xi2, xi3, u, q, pd)

    for u in (1e-3, 1e-6):
        assert rate(u, 1.0) == rate(u, 0.0) and rate(-u, -1.0) == rate(-u, 0.0)
        assert rate(u, -1.0) != rate(u, 0.0)
    assert rate(0.0, 1.0) == rate(0.0, -1.0) == rate(0.0, 0.0)
    du = 1e-9
    right = (rate(du, 0.0) - rate(0.0, 0.0)) / du
    left = (rate(0.0, 0.0) - rate(-du, 0.0)) / du
    c = 4 * B / VT
    jump = c * (K * (math.sqrt(PD - xi3) - math.sqrt(PD + xi3)) + 2 * ALPHA * GAMMA * xi3)
    assert right - left == pytest.approx(jump, rel=1e-4)
    assert abs(jump) > 0.3 * abs(right)  # the leakage term makes it a large kink
    for mode in (1.0, -1.0):  # one slope through 0
        r = (rate(du, mode) - rate(0.0, mode)) / du
        lft = (rate(0.0, mode) - rate(-du, mode)) / du
        assert r == pytest.approx(lft, rel=1e-5)


@pytest.mark.parametrize(
    "kwargs, field, value",
    [
        ({"mass": -70.0}, "mass", "-70.0"),
        ({"total_volume": 0.0}, "total_volume", "0.0"),
        ({"bulk_modulus": float("nan")}, "bulk_modulus", "nan"),
        ({"leakage": -1e-12}, "leakage", "-1e-12"),
        ({"laminar_pressure": float("inf")}, "laminar_pressure", "inf"),
        ({"spring": float("nan")}, "spring", "nan"),
    ],
)
def test_params_validation_names_field_and_value(kwargs, field, value):
    with pytest.raises(ValueError, match=rf"{field}.*{re.escape(value)}"):
        EHSSParams(**kwargs)


def test_supply_below_return_is_rejected():
    with pytest.raises(ValueError, match=r"supply_pressure.*P_s=1000.0.*P_r=2000.0"):
        EHSSParams(supply_pressure=1000.0, return_pressure=2000.0)


@pytest.mark.parametrize("xi3", [PD, -PD, 1.5 * PD])
def test_initial_pressure_at_or_past_pd_is_rejected(xi3):
    with pytest.raises(ValueError, match=rf"x0\[2\].*{re.escape(repr(float(xi3)))}"):
        Plant(x0=(0.0, 0.0, xi3))
    Plant(x0=(0.0, 0.0, math.copysign(0.999 * PD, xi3)))  # just inside is fine


def test_other_validation_errors():
    with pytest.raises(ValueError, match=r"x0.*nan"):
        Plant(x0=(0.0, float("nan"), 0.0))
    with pytest.raises(ValueError, match=r"x0"):
        Plant(x0=(0.0, 0.0))
    with pytest.raises(ValueError, match=r"theta"):
        LoadModel(theta=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match=r"friction_velocity.*0.0"):
        LoadModel(friction_velocity=0.0)
    with pytest.raises(ValueError, match=r"offset.*nan"):
        Disturbance(offset=float("nan"))
    with pytest.raises(ValueError, match=r"nominal.*vibrator-ground.*'bogus'"):
        plant_from_name("bogus")


def test_friction_perturbation_stays_below_f_max():
    """The plant's friction perturbation (MyEq85a) stays inside the F_max that the
    controllers' bounds assume."""
    from ehss.controllers import AdaptiveBackstepping, SlidingMode

    load = LoadModel()
    bound = load.max_friction_perturbation
    assert bound < min(AdaptiveBackstepping().F_max, SlidingMode().F_max)
    plant = plant_from_name("vibrator-ground", disturbance=Disturbance.zero())
    # b(xi) xi2 read back from the rhs at xi1 = xi3 = 0
    fc, fa, fv = load.friction_offset, load.friction_amplitude, load.friction_velocity
    for xi2 in (-1.0, -0.05, 0.01, 0.5, 3.0):
        b = -plant.rhs(0.0, (0.0, xi2, 0.0), 0.0)[1] * M / xi2
        assert abs(b - B0) <= bound * (1 + 1e-12)
        assert b == pytest.approx(B0 + fc + fa * math.tanh(xi2 / fv), rel=1e-14)


def test_linearised_open_loop_poles():
    """docs/interpretations.md, section 1: poles near -0.03 and -22.6 +- 532j (nominal load,
    d = 0, x = 0, u = 0)."""
    plant = plant_from_name("nominal", disturbance=Disturbance.zero())
    scale = np.array([1e-4, 1e-3, 1e2])
    J = np.empty((3, 3))
    for j in range(3):
        dx = np.zeros(3)
        dx[j] = scale[j]
        J[:, j] = (plant.rhs(0.0, dx, 0.0) - plant.rhs(0.0, -dx, 0.0)) / (2 * scale[j])
    poles = np.linalg.eigvals(J)
    real = poles[np.abs(poles.imag) < 1e-9].real
    cplx = poles[poles.imag > 1e-9]
    assert real.size == 1 and cplx.size == 1
    # docs/interpretations.md, section 1 rounds to one digit (the pole is at -0.0278)
    assert real[0] == pytest.approx(-0.03, abs=0.005)
    assert cplx[0].real == pytest.approx(-22.6, rel=0.02)
    assert cplx[0].imag == pytest.approx(532.0, rel=0.02)
    # hydraulic resonance about 85 Hz
    assert abs(cplx[0]) / (2 * math.pi) == pytest.approx(85.0, rel=0.02)
    # the Jacobian is linear here: the difference quotient equals the analytic one
    c = 4 * B / VT
    analytic = np.array(
        [[0, 1, 0], [-15000.0 / M, -B0 / M, S / M], [0, -c * S, -c * ALPHA]], dtype=float
    )
    np.testing.assert_allclose(J, analytic, rtol=1e-9, atol=1e-12)


# ---------------------------------------------------------------------------------------
# References (docs/interpretations.md, section 2)


@pytest.mark.parametrize("ref", [R.sine(0.05, 1.0), R.sum_of_sines(), R.sine(0.3, 7.0)])
def test_reference_derivatives_match_finite_differences(ref):
    t = np.linspace(0.1, 19.0, 37)
    h = 1e-4
    vals = ref(t)
    for k in range(3):  # r^(k+1) vs central difference of r^(k)
        fd = (ref(t + h)[k] - ref(t - h)[k]) / (2 * h)
        scale = np.max(np.abs(vals[k + 1])) + 1e-300
        np.testing.assert_allclose(vals[k + 1], fd, rtol=0, atol=1e-6 * scale)


def test_reference_values_and_compiled_twin():
    ref = R.sum_of_sines()
    t = np.array([0.0, 0.3, 1.7, 12.25])
    r, r1, r2, r3 = ref(t)
    np.testing.assert_allclose(r, 0.05 * (np.sin(t) + np.sin(2 * t) + np.sin(3 * t)), rtol=1e-14)
    np.testing.assert_allclose(r3, -0.05 * (np.cos(t) + 8 * np.cos(2 * t) + 27 * np.cos(3 * t)))
    rp = ref.to_vector()
    for i, ti in enumerate(t):
        np.testing.assert_allclose(
            R.reference_eval(ti, rp), (r[i], r1[i], r2[i], r3[i]), rtol=1e-14
        )


def test_step_is_constant_from_zero():
    ref = R.step(0.2)
    r, r1, r2, r3 = ref(np.array([0.0, 1.0, 20.0]))
    np.testing.assert_array_equal(r, 0.2)
    for d in (r1, r2, r3):
        np.testing.assert_array_equal(d, 0.0)
    assert R.reference_eval(0.0, ref.to_vector()) == (0.2, 0.0, 0.0, 0.0)
    assert ref.peak == 0.2
    assert R.sum_of_sines().peak == pytest.approx(0.15)


def test_parse_reference():
    assert R.parse_reference("step:0.3") == R.step(0.3)
    assert R.parse_reference("sine") == R.sine()
    assert R.parse_reference("sum-of-sines:0.05") == R.sum_of_sines(0.05)
    with pytest.raises(ValueError, match=r"\['sine', 'step', 'sum-of-sines'\].*'ramp'"):
        R.parse_reference("ramp:1")
    with pytest.raises(ValueError, match=r"amplitude.*'abc'"):
        R.parse_reference("step:abc")
    with pytest.raises(ValueError, match=r"finite"):
        R.parse_reference("step:inf")


def test_sinesum_validation():
    with pytest.raises(ValueError, match=r"at most 8 terms"):
        R.SineSum(terms=((1.0, 1.0, 0.0),) * 9)
    with pytest.raises(ValueError, match=r"terms\[1\]"):
        R.SineSum(terms=((1.0, 1.0, 0.0), (1.0, float("nan"), 0.0)))
    with pytest.raises(ValueError, match=r"offset"):
        R.SineSum(offset=float("inf"))
