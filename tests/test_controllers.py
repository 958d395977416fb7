"""Controllers (docs/interpretations.md, sections 3 and 4): the law's derivation, its
compiled form, options.

The backstepping law is checked in two steps: sympy derives alpha6 e3' along the plant and
we check that it splits into the terms docs/interpretations.md, section 3 names (the
alpha6 [...] bracket of g, beta w, the disturbance coefficient, the leakage term A3 xi3, the
friction bounds, the coefficient of u); then the compiled law evaluated at random states is
compared with v rebuilt in Python from those sympy expressions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from ehss import references as R
from ehss.controllers import (
    AdaptiveBackstepping,
    BacksteppingGains,
    SlidingMode,
    SlidingModeGains,
    controller_from_name,
    fixed_gain_backstepping,
)
from ehss.controllers.backstepping import coefficients
from ehss.kernels import control_only
from ehss.plant import Disturbance, EHSSParams, LoadModel, Plant, acceleration, plant_from_name

# ---------------------------------------------------------------------------------------
# Symbolic derivation of alpha6 e3'

xi1, xi2, xi3, u, d = sp.symbols("xi1 xi2 xi3 u d", real=True)
beta, Df, L, sq = sp.symbols("beta Delta_f L sqrtdp", real=True)  # L = alpha/(1+gamma|u|)
m, b0, S, Bm, Vt, k, alpha, lam = sp.symbols("m b0 S B V_t k alpha lambda", positive=True)
r3 = sp.Symbol("r3", real=True)  # r'''
a6 = 1 / lam**4

# plant (MyEq4) with beta and Delta f frozen (their slow variation is not in the law)
b = b0 + Df
acc = (S * xi3 - b * xi2 - beta * xi1) / m
f = sp.Matrix([xi2 + d, acc, 4 * Bm / Vt * (k * u * sq - L * xi3 - S * xi2)])
state = sp.Matrix([xi1, xi2, xi3])
# e3 = a - r'': its time derivative along the dynamics
e3dot = (sp.Matrix([acc]).jacobian(state) * f)[0] - r3
A6E3 = sp.expand(a6 * e3dot)

# the pieces docs/interpretations.md, section 3 names
G_BRACKET = a6 * ((b0**2 / m**2 - 4 * Bm * S**2 / (m * Vt)) * xi2 - b0 * S / m**2 * xi3 - r3)
A1, A2, A3 = a6 * b0 / m**2, a6 / m, 4 * Bm * S * alpha * a6 / (m * Vt)
W = A1 * xi1 - A2 * xi2
U_COEF = 4 * a6 * S * Bm * k * sq / (m * Vt)


def _part(expr, **zero):
    return sp.expand(expr.subs({sp.Symbol(n, real=True): v for n, v in zero.items()}))


def test_sympy_known_model_terms_are_the_alpha6_bracket_of_g():
    known = A6E3.subs({beta: 0, Df: 0, d: 0, L: 0, u: 0})
    assert sp.simplify(known - G_BRACKET) == 0
    # alpha6 multiplies every model term, the xi3 term included (the paper drops it there)
    assert sp.simplify(sp.diff(known, xi3) - a6 * (-b0 * S / m**2)) == 0
    assert sp.simplify(sp.diff(known, r3) + a6) == 0


def test_sympy_beta_terms_are_beta_w_and_disturbance_coefficient():
    beta_part = sp.expand(sp.diff(A6E3, beta).subs({Df: 0, d: 0}))
    assert sp.simplify(beta_part - W) == 0
    # d enters alpha6 e3' as -A2 beta d; with alpha4 e1' = alpha4 (e2 + d) this is the
    # |alpha4 - A2 beta_hat| d_max of M
    assert sp.simplify(sp.diff(A6E3, d) + A2 * beta) == 0


def test_sympy_leakage_friction_and_input_terms():
    # leakage at |u| = 0 (L = alpha): -A3 xi3
    assert sp.simplify(sp.diff(A6E3, L).subs(L, alpha) * alpha + A3 * xi3) == 0
    # friction perturbation terms, and the bounds F1..F3 (MyEq87) that dominate them
    fr = sp.expand(A6E3 - A6E3.subs(Df, 0)).subs({d: 0})
    Fmax = sp.Symbol("F_max", positive=True)
    F1, F2, F3 = Fmax / m**2, (2 * b0 * Fmax + Fmax**2) / m**2, S * Fmax / m**2
    coeff_xi1 = sp.diff(fr, xi1)
    coeff_xi2 = sp.diff(fr, xi2)
    coeff_xi3 = sp.diff(fr, xi3)
    assert sp.simplify(coeff_xi1 - a6 * Df * beta / m**2) == 0
    assert sp.simplify(coeff_xi2 - a6 * (2 * b0 * Df + Df**2) / m**2) == 0
    assert sp.simplify(coeff_xi3 + a6 * S * Df / m**2) == 0
    for c, bound in ((coeff_xi1 / beta, F1), (coeff_xi2, F2), (-coeff_xi3, F3)):
        sub = {Df: Fmax, m: 70, b0: 590, S: 1.5e-3, lam: 9, Fmax: 10}
        assert abs(float(c.subs(sub))) <= float((a6 * bound).subs(sub)) * (1 + 1e-12)
    # the coefficient of u: alpha6 (S/m)(4B/V_t) k sqrt(dp), what the law divides by
    assert sp.simplify(sp.diff(A6E3, u) - U_COEF) == 0
    # nothing else is in alpha6 e3'
    rest = A6E3 - G_BRACKET - beta * W + A2 * beta * d + A3 * xi3 * L / alpha - U_COEF * u
    rest -= a6 * Df * (beta * xi1 + (2 * b0 + Df) * xi2 - S * xi3) / m**2
    assert sp.simplify(rest) == 0


# numeric versions of the derived pieces (Table 1 values)
_NUM = {m: 70.0, b0: 590.0, S: 1.5e-3, Bm: 2.2e9, Vt: 1e-3, k: 5.12e-5, alpha: 4.1816e-12}
_bracket = sp.lambdify((xi1, xi2, xi3, r3, lam), G_BRACKET.subs(_NUM))
_w = sp.lambdify((xi1, xi2, lam), W.subs(_NUM))
_A2 = sp.lambdify((lam,), A2.subs(_NUM))
_A3 = sp.lambdify((lam,), A3.subs(_NUM))


def _v_from_spec(t, x, ctrl, plant, ref):
    """v of docs/interpretations.md, section 3 in plain Python, from the sympy pieces;
    returns (v, h, w)."""
    p = plant.params
    lam_, _ = ctrl.gains.lam, ctrl.gains.gamma_a
    al4, al5, al6 = 1.5 + lam_, 1 + 1 / lam_**3 + 1 / (2 * lam_), 1 / lam_**4
    r, rd, rdd, rddd = (float(v) for v in ref(t))
    x1, x2, x3 = x[:3]
    th = np.asarray(x[3:7])
    phi = np.array([1.0, x1**2, x2**2, x3**2])
    beta_true = np.dot(plant.load.theta, phi)
    b_true = (
        p.damping
        + plant.load.friction_offset
        + plant.load.friction_amplitude * math.tanh(x2 / plant.load.friction_velocity)
    )
    a = (p.piston_area * x3 - b_true * x2 - beta_true * x1) / p.mass  # measured acceleration
    e1, e2, e3 = x1 - r, x2 - rd, a - rdd
    h = al4 * e1 + al5 * e2 + al6 * e3
    g = (e2 + lam_ * e1) + al4 * e2 + al5 * e3 + _bracket(x1, x2, x3, rddd, lam_)
    w = _w(x1, x2, lam_)
    beta_hat = th @ phi
    lo, hi = np.array(ctrl.theta_min), np.array(ctrl.theta_max)
    beta_hi, dbeta = hi @ phi, (hi - lo) @ phi
    m_ = p.mass
    F1 = ctrl.F_max / m_**2
    F2 = (2 * p.damping * ctrl.F_max + ctrl.F_max**2) / m_**2
    F3 = p.piston_area * ctrl.F_max / m_**2
    Phi = (
        abs(beta_hat * w)
        + _A3(lam_) * abs(x3)
        + al6 * F1 * abs(x1) * beta_hi
        + _A2(lam_) * ctrl.d_max * dbeta
    )
    M = (
        abs(g)
        + abs(al4 - _A2(lam_) * beta_hat) * ctrl.d_max
        + Phi
        + al6 * F3 * abs(x3)
        + al6 * F2 * abs(x2)
    )
    eps, ko = ctrl.epsilon, ctrl.k_o
    if ctrl.variant == "paper":
        v = -(M**2) * h / (M * abs(h) + eps) - ko * h
    else:
        Mc = M - abs(g) - abs(beta_hat * w)
        v = -(g + beta_hat * w) - Mc**2 * h / (Mc * abs(h) + eps) - ko * h
    return v, h, w


def _random_states(rng, n, ctrl, pd):
    lo, hi = np.array(ctrl.theta_min), np.array(ctrl.theta_max)
    out = []
    for _ in range(n):
        x = [rng.uniform(-0.3, 0.3), rng.uniform(-1, 1), rng.uniform(-0.999, 0.999) * pd]
        th = lo + (hi - lo) * rng.uniform(0.05, 0.95, 4)
        out.append(np.concatenate([x, th]))
    # near supply pressure (the 0.01 P_d floor is active) and small states
    out.append(np.concatenate([[0.1, 0.2, 0.9995 * pd], ctrl.theta0]))
    out.append(np.concatenate([[0.01, -0.02, -0.9995 * pd], ctrl.theta0]))
    out.append(np.concatenate([[1e-4, 1e-4, 1e3], ctrl.theta0]))
    return out


def _u(t, x, ctrl, plant, ref):
    """u and z' of the compiled law at (t, x), the plant measured exactly."""
    scratch = np.zeros(3 + ctrl.n_states)
    x = np.asarray(x, float)
    uu = control_only(
        t, x, plant.to_vector(), ref.to_vector(), ctrl.to_vector(), ctrl.design_vector(), scratch
    )
    return uu, scratch[3:]


@pytest.mark.parametrize("variant", ["paper", "certainty-equivalence"])
@pytest.mark.parametrize("lam_", [9.0, 13.5585, 16.0])
def test_compiled_law_times_u_coefficient_is_v(variant, lam_):
    plant = plant_from_name("vibrator-ground")
    ctrl = AdaptiveBackstepping(gains=BacksteppingGains(lam_, 3e-9), variant=variant)
    ref = R.sum_of_sines()
    pd = plant.params.pressure_difference
    rng = np.random.default_rng(int(lam_ * 7) + len(variant))
    p = plant.params
    for x in _random_states(rng, 40, ctrl, pd):
        t = rng.uniform(0, 20)
        uu, zdot = _u(t, x, ctrl, plant, ref)
        v, h, w = _v_from_spec(t, x, ctrl, plant, ref)
        x3 = x[2]
        if variant == "paper":
            dp = pd - abs(x3)
        else:
            dp = pd - math.copysign(1.0, v) * x3
        gain = (
            4
            * (1 / lam_**4)
            * p.piston_area
            * p.bulk_modulus
            * p.valve_gain
            * math.sqrt(max(dp, 0.01 * pd))
            / (p.mass * p.total_volume)
        )
        assert uu * gain == pytest.approx(v, rel=1e-9, abs=1e-14 * (abs(v) + 1))
        # interior of the box: theta_hat' = gamma_a h w phi
        phi = np.array([1.0, x[0] ** 2, x[1] ** 2, x3**2])
        if np.all(x[4:7] > 0):  # (theta0 sits on the lower bound of components 1..3)
            np.testing.assert_allclose(zdot, 3e-9 * h * w * phi, rtol=1e-9, atol=1e-300)


def test_paper_variant_law_is_odd_in_h_and_ce_cancels_known_terms():
    """At h = 0 the paper variant commands nothing; the CE variant commands -(g + beta_hat w)."""
    plant = plant_from_name("vibrator-ground")
    ref = R.step(0.2)
    for variant in ("paper", "certainty-equivalence"):
        ctrl = AdaptiveBackstepping(gains=BacksteppingGains(9.0, 1e-10), variant=variant)
        # choose xi2 so that h = 0 at xi1 = 0.15, xi3 = 1e6 (h is affine in xi2 through a)
        x = np.array([0.15, 0.0, 1e6, *ctrl.theta0])
        _, h0, _ = _v_from_spec(0.0, x, ctrl, plant, ref)
        x2 = x.copy()
        x2[1] = 1e-3
        _, h1, _ = _v_from_spec(0.0, x2, ctrl, plant, ref)
        x[1] = -h0 * 1e-3 / (h1 - h0)
        for _ in range(3):  # the tanh friction makes it mildly nonlinear
            _, hh, _ = _v_from_spec(0.0, x, ctrl, plant, ref)
            x[1] -= hh * 1e-3 / (h1 - h0)
        v, h, _ = _v_from_spec(0.0, x, ctrl, plant, ref)
        assert abs(h) < 1e-12
        uu, _ = _u(0.0, x, ctrl, plant, ref)
        if variant == "paper":
            assert abs(uu) < 1e-6 * 0.01
        else:
            assert abs(v) > 1e-8 and uu * v > 0


def test_model_acceleration_option_uses_nominal_friction_and_beta_hat():
    plant = plant_from_name("vibrator-ground")
    ref = R.sine()
    ctrl = AdaptiveBackstepping(acceleration="model", variant="certainty-equivalence")
    meas = ctrl.replace(acceleration="measured")
    th = np.array(ctrl.theta0)
    x = np.array([0.05, 0.3, 2e6, *th])
    # a plant whose true acceleration is the controller's model makes both options agree
    model_plant = Plant(
        load=LoadModel(theta=tuple(th), friction_offset=0.0, friction_amplitude=0.0)
    )
    assert _u(1.0, x, ctrl, plant, ref)[0] == pytest.approx(
        _u(1.0, x, meas, model_plant, ref)[0], rel=1e-12
    )
    assert _u(1.0, x, ctrl, plant, ref)[0] != pytest.approx(
        _u(1.0, x, meas, plant, ref)[0], rel=1e-6
    )


# ---------------------------------------------------------------------------------------
# Projection


def test_projection_stops_outward_rate_at_the_bounds():
    plant = plant_from_name("vibrator-ground")
    ref = R.step(0.2)
    ctrl = AdaptiveBackstepping(gains=BacksteppingGains(9.0, 1e-8), projection_layer=1e-3)
    lo, hi = np.array(ctrl.theta_min), np.array(ctrl.theta_max)
    mid = 0.5 * (lo + hi)
    checked = {"out_hi": 0, "in_hi": 0, "out_lo": 0}
    rng = np.random.default_rng(3)
    for _ in range(30):
        x3 = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-1, 1), rng.uniform(-5e6, 5e6)])
        _, free = _u(0.0, np.concatenate([x3, mid]), ctrl, plant, ref)
        for i in range(4):
            if free[i] == 0:
                continue
            at_hi = mid.copy()
            at_hi[i] = hi[i]
            _, z = _u(0.0, np.concatenate([x3, at_hi]), ctrl, plant, ref)
            if free[i] > 0:  # outward at the upper bound: stopped
                assert z[i] == 0.0
                checked["out_hi"] += 1
            else:  # inward: untouched
                assert z[i] == free[i]
                checked["in_hi"] += 1
            at_lo = mid.copy()
            at_lo[i] = lo[i]
            _, z = _u(0.0, np.concatenate([x3, at_lo]), ctrl, plant, ref)
            if free[i] < 0:
                assert z[i] == 0.0
                checked["out_lo"] += 1
            else:
                assert z[i] == free[i]
            # inside the layer the outward rate fades linearly with the gap
            width = 1e-3 * (hi[i] - lo[i])
            layer = mid.copy()
            layer[i] = hi[i] - 0.25 * width if free[i] > 0 else lo[i] + 0.25 * width
            _, z = _u(0.0, np.concatenate([x3, layer]), ctrl, plant, ref)
            assert z[i] == pytest.approx(0.25 * free[i], rel=1e-9)
            # the other components are unaffected by where theta_i sits
            others = [j for j in range(4) if j != i]
            np.testing.assert_allclose(z[others], free[others], rtol=1e-6)
    assert min(checked.values()) > 0


def test_normalised_regressor_scales_component_rates():
    plant = plant_from_name("vibrator-ground")
    ref = R.step(0.2)
    raw = AdaptiveBackstepping(gains=BacksteppingGains(9.0, 1e-8))
    nrm = raw.replace(regressor="normalised")
    x = np.array([0.05, 0.2, 1e6, 15000.0, 1e5, 500.0, 5e-10])
    _, zr = _u(0.0, x, raw, plant, ref)
    _, zn = _u(0.0, x, nrm, plant, ref)
    rng_ = np.array(raw.theta_max) - np.array(raw.theta_min)
    np.testing.assert_allclose(zn, zr * (rng_ / rng_[0]) ** 2, rtol=1e-12)


# ---------------------------------------------------------------------------------------
# Sliding mode


def _smc_s(t, x, plant, ref, omega):
    p = plant.to_vector()
    r, rd, rdd, _ = ref(t)
    a = acceleration(x[0], x[1], x[2], p)
    return (a - rdd) + 2 * omega * (x[1] - rd) + omega**2 * (x[0] - r)


@pytest.mark.parametrize("phi", [0.0, 50.0])
def test_smc_reaching_law_when_the_model_matches(phi):
    """Nominal plant, Delta k_l = 0, no friction perturbation, no leakage, d = 0: the SMC
    model is exact (its design model is this plant's), so along the closed loop
    s' = -K sgn(s) (or -K sat(s/phi))."""
    params = EHSSParams(spring_uncertainty=0.0, leakage=0.0)
    plant = plant_from_name("nominal", params=params, disturbance=Disturbance.zero())
    assert plant.load.theta == (params.spring, 0.0, 0.0, 0.0)
    m_ = params.mass
    ctrl = SlidingMode(boundary_layer=phi, design=params)
    om, eta = ctrl.gains.omega, ctrl.gains.eta
    ref = R.sum_of_sines()
    pd = params.pressure_difference
    rng = np.random.default_rng(11)
    n_sign = 0
    for _ in range(40):
        x = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.5, 0.5), rng.uniform(-0.9, 0.9) * pd])
        t = rng.uniform(0, 20)
        uu, _ = _u(t, x, ctrl, plant, ref)
        f = plant.rhs(t, x, uu)
        hstep = 1e-7
        sdot = (
            _smc_s(t + hstep, x + hstep * f, plant, ref, om)
            - _smc_s(t - hstep, x - hstep * f, plant, ref, om)
        ) / (2 * hstep)
        s = _smc_s(t, x, plant, ref, om)
        # K of docs/interpretations.md, section 4 (and the module docstring), by hand
        # (leakage is 0 here)
        acc = (params.piston_area * x[2] - params.damping * x[1] - params.spring * x[0]) / m_
        lo, hi = np.array(ctrl.theta_min), np.array(ctrl.theta_max)
        ph = np.array([1.0, x[0] ** 2, x[1] ** 2, x[2] ** 2])
        K = (
            eta
            + om**2 * ctrl.d_max
            + (ctrl.F_max * abs(acc) + (hi - lo) @ ph * abs(x[1]) + hi @ ph * ctrl.d_max) / m_
        )
        sw = np.sign(s) if phi == 0 else np.clip(s / phi, -1, 1)
        n_sign += abs(sw) == 1.0
        # sdot is a difference of O(|s| + |a'|) terms; compare on that scale
        scale = abs(K) + abs(s) * 2 * om + 1e3
        assert sdot == pytest.approx(-K * sw, abs=1e-6 * scale)
    assert n_sign > 10


def test_smc_model_error_shows_up_with_the_true_spring():
    """With the true spring k_l + Delta k_l the reaching law is off by the unmodelled
    -Delta k_l xi2/m (the SMC's design model has k_l only)."""
    params = EHSSParams(leakage=0.0)
    plant = plant_from_name("nominal", params=params, disturbance=Disturbance.zero())
    ctrl = SlidingMode(boundary_layer=50.0, design=params)
    om, eta, phi = ctrl.gains.omega, ctrl.gains.eta, ctrl.boundary_layer
    ref = R.step(0.2)
    x = np.array([0.1, 0.4, 1e6])
    uu, _ = _u(0.0, x, ctrl, plant, ref)
    f = plant.rhs(0.0, x, uu)
    hs = 1e-7
    s_plus = _smc_s(hs, x + hs * f, plant, ref, om)
    sdot = (s_plus - _smc_s(-hs, x - hs * f, plant, ref, om)) / (2 * hs)
    s = _smc_s(0.0, x, plant, ref, om)
    params_nom = EHSSParams(spring_uncertainty=0.0, leakage=0.0)
    nominal = plant_from_name("nominal", params=params_nom, disturbance=Disturbance.zero())
    uu0, _ = _u(0.0, x, ctrl, nominal, ref)
    # same commanded K sat(s/phi) part (u differs only through the measured a)
    m_, dk = params.mass, params.spring_uncertainty
    acc_true = (params.piston_area * x[2] - params.damping * x[1]) / m_
    acc_true -= params.true_stiffness * x[0] / m_
    lo, hi = np.array(ctrl.theta_min), np.array(ctrl.theta_max)
    ph = np.array([1.0, x[0] ** 2, x[1] ** 2, x[2] ** 2])
    K = (
        eta
        + om**2 * ctrl.d_max
        + (ctrl.F_max * abs(acc_true) + (hi - lo) @ ph * abs(x[1]) + hi @ ph * ctrl.d_max) / m_
    )
    assert dk > 0
    assert sdot == pytest.approx(-K * np.clip(s / phi, -1, 1) - dk * x[1] / m_, rel=1e-6)
    assert uu != uu0


# ---------------------------------------------------------------------------------------
# Gains and options


def test_gains_vector_round_trip_and_slots():
    g = BacksteppingGains(11.25, 3.5e-9)
    assert BacksteppingGains.from_vector(g.to_vector()) == g
    np.testing.assert_array_equal(g.to_vector(), [11.25, 3.5e-9])
    ctrl = AdaptiveBackstepping().with_gains([11.25, 3.5e-9])
    assert ctrl.gains == g
    np.testing.assert_array_equal(ctrl.to_vector()[list(ctrl.gain_slots)], g.to_vector())
    sg = SlidingModeGains(55.0, 120.0)
    assert SlidingModeGains.from_vector(sg.to_vector()) == sg
    smc = SlidingMode().with_gains(np.array([55.0, 120.0]))
    np.testing.assert_array_equal(smc.to_vector()[list(smc.gain_slots)], [55.0, 120.0])
    # the tuning box: one (low, high) pair per gain that holds Table 2's optimum
    box = dict(zip(BacksteppingGains.NAMES, BacksteppingGains.bounds(), strict=True))
    assert box["lam"][0] < 13.5585 < box["lam"][1]
    assert box["gamma_a"][0] <= 1e-10 < box["gamma_a"][1]
    with pytest.raises(ValueError, match=r"2 entries \('lam', 'gamma_a'\).*\(3,\)"):
        BacksteppingGains.from_vector([1.0, 2.0, 3.0])


def test_coefficients_myeq14():
    a4, a5, a6_ = coefficients(2.0)
    assert (a4, a5, a6_) == (3.5, 1 + 1 / 8 + 1 / 4, 1 / 16)


def test_fixed_gain_backstepping_is_the_adaptive_law_with_fixed_gains():
    """BSC runs the adaptive backstepping law itself: the same u and estimate rates as
    AdaptiveBackstepping at its gains; gamma_a = 0 freezes the estimates; the registry's
    names build these controllers."""
    plant = plant_from_name("vibrator-ground")
    ref = R.sum_of_sines()
    bsc = fixed_gain_backstepping()
    same_law = AdaptiveBackstepping(gains=bsc.gains)
    frozen = fixed_gain_backstepping(gamma_a=0.0)
    rng = np.random.default_rng(5)
    moving = 0
    for x in _random_states(rng, 10, bsc, plant.params.pressure_difference):
        t = rng.uniform(0, 20)
        u_bsc, z_bsc = _u(t, x, bsc, plant, ref)
        u_abc, z_abc = _u(t, x, same_law, plant, ref)
        assert u_bsc == u_abc and np.array_equal(z_bsc, z_abc)
        u_frozen, z_frozen = _u(t, x, frozen, plant, ref)
        assert u_frozen == u_bsc
        np.testing.assert_array_equal(z_frozen, 0.0)
        moving += bool(np.any(z_bsc != 0.0))
    assert moving > 0  # with gamma_a > 0 the estimates do move at these states
    assert controller_from_name("backstepping") == bsc
    assert controller_from_name("sliding-mode") == SlidingMode()
    assert controller_from_name("adaptive-backstepping") == AdaptiveBackstepping()


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"variant": "bogus"}, "variant"),
        ({"adaptation": "free"}, "adaptation"),
        ({"regressor": "whitened"}, "regressor"),
        ({"acceleration": "guessed"}, "acceleration"),
        ({"k_o": 0.0}, "k_o"),
        ({"epsilon": -1e-4}, "epsilon"),
        ({"epsilon": float("nan")}, "epsilon"),
        ({"d_max": -0.1}, "d_max"),
        ({"F_max": float("inf")}, "F_max"),
        ({"pressure_floor": 1.0}, "pressure_floor"),
        ({"projection_layer": 1.0}, "projection_layer"),
        ({"sample_period": 0.0}, "sample_period"),
        ({"theta0": (5000.0, 0.0, 0.0, 0.0)}, r"theta0\[0\]"),
        ({"theta_min": (1.0, 2.0)}, "theta_min"),
        ({"theta_max": (10000.0, 2e5, 1e3, 1e-9)}, "theta box"),
        ({"gains": (9.0, 1e-10)}, "gains"),
        ({"g_bound": "sqrt"}, r"g_bound.*'sqrt'"),
        ({"g_delta": 0.0}, "g_delta"),
    ],
)
def test_backstepping_bad_options_raise(kwargs, word):
    with pytest.raises(ValueError, match=word):
        AdaptiveBackstepping(**kwargs)


def test_bad_gains_and_smc_options_raise():
    with pytest.raises(ValueError, match=r"lam.*0\.0"):
        BacksteppingGains(0.0, 1e-10)
    with pytest.raises(ValueError, match=r"gamma_a.*-1e-10"):
        BacksteppingGains(9.0, -1e-10)
    with pytest.raises(ValueError, match=r"omega"):
        SlidingModeGains(omega=0.0)
    with pytest.raises(ValueError, match=r"boundary_layer.*-1"):
        SlidingMode(boundary_layer=-1.0)
    with pytest.raises(ValueError, match=r"sample_period"):
        SlidingMode(sample_period=float("nan"))
    with pytest.raises(ValueError, match=r"pressure_floor"):
        SlidingMode(pressure_floor=0.0)
    with pytest.raises(ValueError, match=r"adaptive-backstepping.*'no-such-law'"):
        controller_from_name("no-such-law")
    with pytest.raises(ValueError, match=r"unknown setting.*'lamda'"):
        controller_from_name("adaptive-backstepping", lamda=9.0)


def test_paper_literal_law_has_eight_states_and_drifts():
    """The paper-literal laws (kept as an option) have no error factor on the extra terms:
    even at zero error the estimates move (docs/interpretations.md, section 3: they drift
    without bound)."""
    ctrl = AdaptiveBackstepping(adaptation="paper-literal", gains=BacksteppingGains(9, 1e-8))
    plant = plant_from_name("vibrator-ground")
    assert ctrl.n_states == 8
    z0 = ctrl.initial_state(plant)
    np.testing.assert_allclose(z0[4:], np.array(ctrl.theta0) / 70.0)
    ref = R.step(0.0)
    x = np.concatenate([[0.0, 0.0, 0.0], z0])
    _, zdot = _u(0.0, x, ctrl, plant, ref)
    # xi1 = 0: the h w and extra terms vanish, the theta_d law does not
    np.testing.assert_array_equal(zdot[:4], 0.0)
    assert zdot[4] == pytest.approx(-1e-8 / 9**4 * 0.1, rel=1e-12)
