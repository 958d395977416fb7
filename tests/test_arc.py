"""Adaptive robust control (docs/arc.md): the derivation by sympy, the Lyapunov identity,
estimates in their box, tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from ehss.controllers.adaptive_robust import (
    ADAPTATION_WEIGHTS,
    AdaptiveRobust,
    ARCGains,
    alpha2_parts,
)
from ehss.kernels import closed_loop, control_only
from ehss.plant import PAPER, Disturbance, EHSSParams, LoadModel, Plant, plant_from_name
from ehss.references import parse_reference, sum_of_sines
from ehss.simulate import simulate

PLANT = plant_from_name("vibrator-ground")


def _sympy_law(ctrl: AdaptiveRobust):
    """u and theta_hat' of the ARC design, derived here from the tuning-function recipe
    (Krstic, Kanellakopoulos & Kokotovic 1995, Ch. 4) with sympy's own derivatives."""
    x1, x2, x3, td, tk, tb = sp.symbols("x1 x2 x3 td tk tb", real=True)
    r0, r1, r2, r3 = sp.symbols("r0 r1 r2 r3", real=True)
    p = ctrl.design
    m, S = p.mass, p.piston_area
    Q = 4 * p.bulk_modulus / p.total_volume
    g = ctrl.gains
    c1, k2, k3 = g.k1, g.k2, g.k3
    G = [g.gamma * w for w in ADAPTATION_WEIGHTS]
    th = sp.Matrix([td, tk, tb])
    phi1 = sp.Matrix([1, 0, 0])
    phi2 = sp.Matrix([0, -x1 / m, -x2 / m])
    T1, T2, T3 = ctrl.theta_hi
    B2 = T1 * x1**2 + T2 * x2**2 + T3 * ctrl.pressure_bound**2
    d2sq = 2 * (ctrl.F_max**2 * x2**2 + B2**2 * x1**2) / m**2
    K2 = k2 + d2sq / (4 * ctrl.eps2)

    def ddt_ref(f):  # the reference part of d/dt
        return sp.diff(f, r0) * r1 + sp.diff(f, r1) * r2 + sp.diff(f, r2) * r3

    def grad_th(f):
        return sp.Matrix([[sp.diff(f, v) for v in (td, tk, tb)]])

    Gm = sp.diag(*G)
    z1 = x1 - r0
    a1 = r1 - c1 * z1 - td
    z2 = x2 - a1
    w1 = phi1
    tau1 = w1 * z1
    w2 = phi2 - sp.diff(a1, x1) * phi1
    tau2 = tau1 + w2 * z2
    a2 = (-z1 - K2 * z2 - (th.T * w2)[0] + sp.diff(a1, x1) * x2 + ddt_ref(a1)
          + (grad_th(a1) * Gm * tau2)[0])  # fmt: skip
    z3 = S / m * x3 - a2
    w3 = -sp.diff(a2, x1) * phi1 - sp.diff(a2, x2) * phi2
    tau3 = tau2 + w3 * z3
    leak = S / m * Q * ctrl.leakage_max * x3
    h3sq = 2 * (sp.diff(a2, x2) ** 2 * d2sq + leak**2)
    K3 = k3 + h3sq / (4 * ctrl.eps3)
    nu = (S / m * Q * S * x2 - z2 - K3 * z3 - (th.T * w3)[0] + sp.diff(a2, x1) * x2
          + sp.diff(a2, x2) * S * x3 / m + ddt_ref(a2) + (grad_th(a2) * Gm * tau3)[0]
          + (grad_th(a1) * Gm * w3)[0] * z2)  # fmt: skip
    rates = Gm * tau3
    args = (x1, x2, x3, td, tk, tb, r0, r1, r2, r3)
    return sp.lambdify(args, nu, "math"), sp.lambdify(args, list(rates), "math"), Q


@pytest.mark.parametrize("gains", [ARCGains(), ARCGains(80.0, 200.0, 2000.0, 0.5)])
def test_compiled_arc_law_is_the_sympy_derivation(gains):
    ctrl = AdaptiveRobust(gains=gains)
    nu_f, rate_f, Q = _sympy_law(ctrl)
    ref = sum_of_sines()
    p = PAPER
    rng = np.random.default_rng(7)
    for _ in range(25):
        x = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.5, 0.5), rng.uniform(-0.8, 0.8) * 3e7,
                      rng.uniform(-0.09, 0.09), rng.uniform(10500, 19500),
                      rng.uniform(510, 690)])  # fmt: skip
        t = rng.uniform(0, 20)
        r = ref(t)
        scratch = np.zeros(6)
        u = control_only(t, x, PLANT.to_vector(), ref.to_vector(), ctrl.to_vector(),
                         ctrl.design_vector(), scratch)  # fmt: skip
        nu = nu_f(*x, *r)
        sgn = math.copysign(1.0, nu)
        root = math.sqrt(max(p.pressure_difference - sgn * x[2], 0.01 * p.pressure_difference))
        u_ref = nu / (p.piston_area / p.mass * Q * p.valve_gain * root)
        assert u == pytest.approx(u_ref, rel=1e-8, abs=1e-12)
        np.testing.assert_allclose(scratch[3:], rate_f(*x, *r), rtol=1e-8, atol=1e-12)


def test_lyapunov_function_decreases_as_the_theorem_says_on_a_matched_plant():
    """Constant d, constant stiffness and viscous friction (all inside the boxes), no
    leakage, no unmodelled terms: V = (z1^2 + z2^2 + z3^2)/2 + theta_err' Gamma^-1
    theta_err / 2 has V' = -(k1 z1^2 + K2 z2^2 + K3 z3^2) exactly (checked by central
    differences along the closed loop, to 1e-7 relative)."""
    truth = np.array([0.07, 14000.0, 600.0])
    params = EHSSParams(leakage=0.0, spring_uncertainty=0.0, damping=truth[2])
    design = EHSSParams(leakage=0.0, spring_uncertainty=0.0)
    plant = Plant(params=params, load=LoadModel(name="matched", theta=(truth[1], 0, 0, 0),
                  friction_offset=0.0, friction_amplitude=0.0),
                  disturbance=Disturbance(offset=truth[0]))  # fmt: skip
    ctrl = AdaptiveRobust(gains=ARCGains(gamma=0.7), eps2=1e30, eps3=1e40, F_max=0.0,
                          theta_hi=(0.0, 0.0, 0.0), leakage_max=0.0, design=design)  # fmt: skip
    ref = sum_of_sines()
    pp, rp, cp, dp = plant.to_vector(), ref.to_vector(), ctrl.to_vector(), ctrl.design_vector()
    G = ctrl.gains.gamma * np.array(ADAPTATION_WEIGHTS)

    def V(t, x):
        r = ref(t)
        a = alpha2_parts(t, x[0], x[1], x[3], x[4], x[5], cp, dp, *r)
        z = (a[7], a[8], design.piston_area / design.mass * x[2] - a[0])
        return 0.5 * sum(v * v for v in z) + 0.5 * np.sum((x[3:] - truth) ** 2 / G), z

    rng = np.random.default_rng(1)
    for _ in range(10):
        x = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.3, 0.3), rng.uniform(-3e6, 3e6),
                      rng.uniform(-0.05, 0.05), rng.uniform(12000, 18000),
                      rng.uniform(550, 650)])  # fmt: skip
        t = rng.uniform(0, 5)
        f = np.empty(6)
        closed_loop(t, x, pp, rp, cp, dp, f)
        h = 1e-7
        vdot = (V(t + h, x + h * f)[0] - V(t - h, x - h * f)[0]) / (2 * h)
        z = V(t, x)[1]
        g = ctrl.gains
        assert vdot == pytest.approx(-(g.k1 * z[0] ** 2 + g.k2 * z[1] ** 2 + g.k3 * z[2] ** 2),
                                     rel=1e-7)  # fmt: skip


@pytest.mark.parametrize("ref", ["step:0.2", "step:0.3", "sine:0.05", "sum-of-sines:0.05"])
def test_arc_tracks_every_reference_with_estimates_in_their_box(ref):
    ctrl = AdaptiveRobust()
    res = simulate(PLANT, ctrl, parse_reference(ref))
    assert res.success
    # measured late max|e1|: 3.0 / 8.2 / 2.8 / 14.3 mm (steps 0.2, 0.3, sine, sum of sines)
    assert res.metrics["late_max_abs_e1"] < 0.02
    est = res.estimates
    lo = np.array([-ctrl.d_max, ctrl.beta_box[0], ctrl.b_box[0]])
    hi = np.array([ctrl.d_max, ctrl.beta_box[1], ctrl.b_box[1]])
    # continuous: the outward rate fades over a layer of 1e-3 of the range, so only the
    # integration error can cross the bound (measured at most 1.2e-5 of the range); under a
    # sample period the estimates are clipped exactly (below)
    span = hi - lo
    assert np.all(est >= lo - 1e-4 * span) and np.all(est <= hi + 1e-4 * span)


def test_arc_learns_the_constant_disturbance():
    """d = 0.1 m/s is inside the box: d_hat converges to it on the 0.2 m step (measured
    0.1000001 at 20 s)."""
    res = simulate(PLANT, AdaptiveRobust(), parse_reference("step:0.2"))
    assert res.estimates[-1, 0] == pytest.approx(0.1, rel=1e-3)


def test_arc_zero_order_hold_keeps_the_estimates_in_the_box():
    ctrl = AdaptiveRobust(gains=ARCGains(gamma=50.0), sample_period=1e-4)
    res = simulate(PLANT, ctrl, parse_reference("sine:0.05"))
    est = res.estimates
    assert np.all(np.abs(est[:, 0]) <= ctrl.d_max)
    assert np.all((est[:, 1] >= 1e4) & (est[:, 1] <= 2e4))


def test_arc_bad_settings_name_the_field():
    with pytest.raises(ValueError, match=r"eps2.*> 0.*-1"):
        AdaptiveRobust(eps2=-1.0)
    with pytest.raises(ValueError, match=r"beta_box"):
        AdaptiveRobust(beta_box=(2e4, 1e4))
    with pytest.raises(ValueError, match=r"gains.k1"):
        ARCGains(k1=0.0)
