"""Simulation engine: the numbers of docs/interpretations.md section 8, integrator accuracy
and order, chattering, tracking, failures as results, batch path, persistence.

Cost is kept small: SDIRK runs take milliseconds; the few scipy Radau references take
0.2-1 s each; sliding-mode runs use a zero-order hold, a boundary layer or a short horizon.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ehss import kernels as K
from ehss import references as R
from ehss.controllers import (
    AdaptiveBackstepping,
    BacksteppingGains,
    SlidingMode,
    fixed_gain_backstepping,
)
from ehss.controllers.adaptive_robust import AdaptiveRobust
from ehss.controllers.backstepping import coefficients
from ehss.controllers.pid import PID
from ehss.kernels import Status
from ehss.objective import Objective
from ehss.plant import EHSSParams, plant_from_name
from ehss.simulate import (
    STATUS_MESSAGES,
    Integrator,
    SimulationResult,
    _prepare,
    resolve_method,
    simulate,
    simulate_batch,
)

PLANT = plant_from_name("vibrator-ground")
STEP = R.step(0.2)
RADAU = Integrator(method="radau", rtol=1e-8)


def paper(lam, gamma_a=1e-10, **kw):
    return AdaptiveBackstepping(gains=BacksteppingGains(lam, gamma_a), **kw)


def ce(lam, gamma_a=1e-10, **kw):
    return paper(lam, gamma_a, variant="certainty-equivalence", **kw)


# ---------------------------------------------------------------------------------------
# (1) docs/interpretations.md, section 8


@pytest.mark.parametrize(
    "lam, obj, se1, su2, e1_end",
    [
        (9.0, 0.372109, 0.371097, 1.0121e-3, 0.010080),
        (13.5585, 0.213126, 0.211888, 1.2377e-3, 0.006890),
    ],
)
def test_spec_section_8_table(lam, obj, se1, su2, e1_end):
    res = simulate(PLANT, paper(lam), STEP)
    assert res.success and res.status == 0 and res.message == "ok"
    assert res.stats["method"] == "sdirk"
    m = res.metrics
    assert res.objective == pytest.approx(obj, rel=1e-4)
    assert m["sum_e1_sq"] == pytest.approx(se1, rel=1e-4)
    assert m["sum_u_sq"] == pytest.approx(su2, rel=1e-3)
    assert m["objective"] == pytest.approx(m["sum_e1_sq"] + m["sum_u_sq"], rel=1e-14)
    e1 = res.e1
    assert e1[0] == -0.2  # a step is constant from t = 0
    assert e1[-1] == m["steady_state_e1"]
    assert abs(e1[-1] - e1_end) < 1e-5
    # Steady state predicted by h = 0 at equilibrium (xi2 = -d, a = 0): e1 = alpha5 d/alpha4.
    # Measured: |e1(20) - alpha5 d/alpha4| = 1.4e-5 m at lambda = 9, 1.5e-6 m at 13.5585.
    # It is not 0 because h is not exactly 0 at equilibrium: the valve must still supply
    # the leakage flow, and the boundary-layer term -M^2 h/(M|h| + eps) - k_o h can only
    # command that u with h ~ -v eps / M^2 != 0; the offset of e1 is that h over alpha4.
    a4, a5, _ = coefficients(lam)
    assert abs(e1[-1] - a5 * 0.1 / a4) < 2e-5
    # the tail has settled: e1 over the last 2 s moves by much less than the offset
    assert np.ptp(e1[-200:]) < 1e-6


@pytest.mark.parametrize("lam, obj", [(9.0, 0.993765), (13.5585, 0.822695), (16.0, 0.774518)])
def test_spec_certainty_equivalence_values(lam, obj):
    res = simulate(PLANT, ce(lam), STEP)
    assert res.success
    assert res.objective == pytest.approx(obj, rel=1e-4)
    # CE is smooth: peak currents of a few mA (measured 4.6 mA at 13.5585, 10.5 mA at 16),
    # no 0.8-8.5 A spike as in the paper variant
    assert res.metrics["max_abs_u"] < 0.02
    assert simulate(PLANT, paper(lam), STEP).metrics["max_abs_u"] > 0.5


def test_objective_falls_with_lambda_and_is_flat_in_gamma():
    """docs/interpretations.md, section 8: Obj falls with lambda over [9, 16] and barely
    depends on gamma_a."""
    g = np.array([[9.0, 1e-10], [11.0, 1e-10], [13.5585, 1e-10], [16.0, 1e-10], [16.0, 1e-7]])
    res = simulate_batch(PLANT, paper(9.0), STEP, g)
    assert res.success.all()
    assert np.all(np.diff(res.objective[:4]) < 0)
    assert abs(res.objective[4] - res.objective[3]) < 4e-5


# ---------------------------------------------------------------------------------------
# (2) SDIRK against scipy Radau


@pytest.mark.parametrize(
    "label, ctrl",
    [
        ("paper 9 1e-10", paper(9.0, 1e-10)),
        # Guards h_max = 0.05 s: with h_max = 1 s, u on the 0.01 s grid came from cubic-Hermite
        # states over long steps and the high-gain law put Obj off by 1.7e-4 (before u was
        # interpolated directly).
        ("paper 16 1e-7", paper(16.0, 1e-7)),
        ("paper 13.5585 1e-9", paper(13.5585, 1e-9)),
        ("ce 9 1e-10", ce(9.0, 1e-10)),
        ("ce 16 1e-7", ce(16.0, 1e-7)),
        # gamma_a = 0: the default gamma_a = 1e-8 agrees too (6e-7) but Radau needs 8 s there
        ("bsc lam 10 non-adaptive", fixed_gain_backstepping(gamma_a=0.0)),
        ("smc boundary layer 50", SlidingMode(boundary_layer=50.0)),
    ],
)
def test_error_controlled_methods_match_scipy_radau(label, ctrl):
    # The boundary-layer SMC law has a kink where |s| meets the layer; across it the local
    # error estimate of a Runge-Kutta method is unreliable, and at the default rtol 1e-7 e1
    # is off by up to 2e-6 m (layer 50 and 100). It runs at rtol 3e-8 here (measured 8.4e-8
    # m, 4.9e-7 m for layer 100); docs/numerics.md.
    # measured (steps cross grid points, u interpolated): relative Obj differences 7.4e-8,
    # 3.1e-8, 3.9e-9, 1.9e-8, 6.6e-8, 3.5e-8, 6.3e-8; max |e1| differences 1.5e-8, 5.7e-9,
    # 1.2e-9, 3.3e-9, 7.8e-9, 5.8e-8, 8.4e-8 m
    # BDF (opt-in) agrees on all of them too; measured relative Obj differences 4.3e-8,
    # 1.1e-7, 8.9e-8, 3.2e-8, 1.0e-8, 1.3e-7, 4.2e-8 (with the scipy-style Newton test).
    b = simulate(PLANT, ctrl, STEP, integrator=RADAU)
    assert b.stats["method"] == "radau" and b.success
    for method in ("sdirk", "bdf"):
        rtol = 3e-8 if isinstance(ctrl, SlidingMode) else 1e-7
        a = simulate(PLANT, ctrl, STEP, integrator=Integrator(method, rtol=rtol))
        assert a.stats["method"] == method and a.success
        assert abs(a.objective - b.objective) <= 1e-6 * b.objective, method
        assert np.max(np.abs(a.e1 - b.e1)) < 1e-6, method
        assert a.metrics["steady_state_e1"] == pytest.approx(
            b.metrics["steady_state_e1"], abs=1e-7
        ), method


@pytest.mark.parametrize("method", ["sdirk", "bdf"])
def test_steps_cross_the_output_grid_where_u_is_smooth(method):
    """Steps are not forced onto the 2000 grid points: in the quiet stretch they cross
    them (measured 847 SDIRK and 620 BDF steps for 2000 points, certainty-equivalence at
    (16, 1e-7)), and the stored grid u, interpolated between step endpoints by both
    methods, agrees with u evaluated at the stored states there."""
    ctrl = ce(16.0, 1e-7)
    a = simulate(PLANT, ctrl, STEP, integrator=Integrator(method))
    assert a.success and a.stats["steps"] < len(a.t) / 2
    pp, rp, cp, dp, _, _ = _prepare(PLANT, ctrl, STEP, Objective(), Integrator())
    scratch = np.empty(a.x.shape[1])
    late = np.arange(1000, len(a.t), 50)  # t >= 10 s: steps of h_max, points interpolated
    u_law = [K.control_only(a.t[i], a.x[i].copy(), pp, rp, cp, dp, scratch) for i in late]
    assert np.allclose(a.u[late], u_law, rtol=1e-4, atol=1e-9)


def test_bdf_grid_u_matches_radau():
    """BDF's u on the grid (interpolated between step endpoints where its check passes, the
    law at the step polynomial's state elsewhere) against Radau's (rtol 1e-8),
    certainty-equivalence on the step: measured 1.8e-9 A at (16, 1e-7) and 1.5e-9 A at
    (13.5585, 1e-10); 7.8e-9 and 3.2e-9 A when every point took the law."""
    for gains in ((16.0, 1e-7), (13.5585, 1e-10)):
        ctrl = ce(*gains)
        a = simulate(PLANT, ctrl, STEP, integrator=Integrator("bdf"))
        b = simulate(PLANT, ctrl, STEP, integrator=RADAU)
        assert a.success and b.success
        assert np.max(np.abs(a.u - b.u)) < 5e-9


def test_sdirk_grid_u_matches_radau_with_the_crossing_check():
    """SDIRK's crossed grid points take u from the endpoint cubic when it passes
    rtol (|u| + U_SCALE_CROSS) (0.1 A; BDF keeps 0.01 A, its fallback being one law
    evaluation): the paper variant at the Table 2 optimum with Table 2's integrator,
    against Radau (rtol 1e-8): measured u 9.6e-8 A and Obj 6.5e-8 relative (2.2e-8 A and
    6.4e-8 with 0.01 A, 12 % more RHS evaluations) with the 0.1 s start-up, 8.6e-8 A and
    1.9e-8 with Table 2's 0.2 s; the step grows past the 0.01 s grid from about 0.4 s on
    instead of landing on it until 0.8 s."""
    from ehss.experiments.registry import resolve

    assert K.common.U_SCALE_CROSS == 0.1 and K.common.U_SCALE == 0.01
    ctrl = paper(16.0, 4.13e-8)
    # the Integrator's atol: Table 2's looser pressure tolerance (1e7 Pa) moves u by up to
    # 1.6e-6 A in the start-up, which is not the crossing check's doing
    integ = dataclasses.replace(resolve("table2").integrator(), atol_scale=Integrator().atol_scale)
    a = simulate(PLANT, ctrl, STEP, integrator=integ)
    b = simulate(PLANT, ctrl, STEP, integrator=RADAU)
    assert a.success and b.success
    assert np.max(np.abs(a.u - b.u)) < 3e-7
    assert abs(a.objective - b.objective) <= 3e-7 * b.objective


def test_sampled_u_accurate_with_short_max_step():
    """Companion of the case above: with h_max = 0.05 s the paper variant at (16, 1e-7)
    agrees with Radau (measured Obj 3.1e-8 and 2.7e-8 relative, u 4.7e-8 and 7.8e-9 A at
    rtol 1e-7 and 1e-8)."""
    ctrl = paper(16.0, 1e-7)
    b = simulate(PLANT, ctrl, STEP, integrator=RADAU)
    for rtol in (1e-7, 1e-8):
        a = simulate(PLANT, ctrl, STEP, integrator=Integrator(rtol=rtol, h_max=0.05))
        assert abs(a.objective - b.objective) <= 1e-6 * b.objective
        assert np.max(np.abs(a.u - b.u)) < 1e-4


def test_smc_zero_order_hold_independent_of_substeps():
    """sign() has no Radau reference; under a ZOH the plant between samples is smooth, so
    the RK4 substep count must not matter (measured: Obj 1.1e-7 rel, e1 2.3e-7 m)."""
    ctrl = SlidingMode(sample_period=1e-4)
    a = simulate(PLANT, ctrl, STEP, integrator=Integrator(zoh_substeps=1))
    b = simulate(PLANT, ctrl, STEP, integrator=Integrator(zoh_substeps=4))
    assert a.stats["method"] == b.stats["method"] == "zoh"
    assert a.success and b.success
    assert abs(a.objective - b.objective) <= 1e-6 * b.objective
    assert np.max(np.abs(a.e1 - b.e1)) < 1e-6


# ---------------------------------------------------------------------------------------
# (3) Convergence


def test_rk4_kernel_is_fourth_order():
    """Smooth case: CE variant, gamma_a = 0 (no projection switch), 0.5 s of the step.

    (With adaptation on, the projection layer of the xi3^2 component, 1e-15 wide, is
    stiffer than any explicit step and RK4 plateaus 4e-10 m from SDIRK; at t_final = 0.5 and
    dt <= 4e-6 the error is at round-off, hence the larger steps here.)
    Measured errors of Obj: 2.52e-10, 1.52e-11, 4.7e-13 (ratios 16.6, 32.2; e1: 16.5,
    24.4). The finest level is 1e5 steps, whose round-off (a few 1e-13) is as large as its
    truncation error (about 1e-12): its ratio depends on the rounding of the reference's
    linear solves (27.8 or 32.2 with two orders of their operations, the reference moving
    by 8e-14). So the fourth order is asserted on the two coarser levels
    (ratio 16 +- 4) and the finest only has to keep converging.
    """
    ctrl = ce(13.5585, 0.0)
    ob = Objective(t_final=0.5)
    ref = simulate(PLANT, ctrl, STEP, objective=ob, integrator=Integrator("sdirk", rtol=1e-12))
    errs_obj, errs_e1 = [], []
    for dt in (2e-5, 1e-5, 5e-6):
        r = simulate(PLANT, ctrl, STEP, objective=ob, integrator=Integrator("rk4", dt=dt))
        assert r.stats["method"] == "rk4" and r.success
        assert r.stats["steps"] == round(0.5 / dt)
        errs_obj.append(abs(r.objective - ref.objective))
        errs_e1.append(np.max(np.abs(r.e1 - ref.e1)))
    for errs in (errs_obj, errs_e1):
        ratios = np.array(errs[:-1]) / np.array(errs[1:])
        assert 12 < ratios[0] < 20 and ratios[1] > 8, (errs, ratios)
    assert errs_obj[-1] < 1e-11


def test_sdirk_error_falls_with_rtol():
    ctrl = ce(13.5585, 1e-10)
    ob = Objective(t_final=0.5)
    ref = simulate(PLANT, ctrl, R.sine(), objective=ob, integrator=Integrator(rtol=1e-12))
    errs, steps = [], []
    for rtol in (1e-5, 1e-7, 1e-9):
        r = simulate(PLANT, ctrl, R.sine(), objective=ob, integrator=Integrator(rtol=rtol))
        e = np.max(np.abs(r.x[:, :3] - ref.x[:, :3]) / np.array([0.01, 0.1, 1e6]))
        errs.append(e)
        steps.append(r.stats["steps"])
        # the scaled global error stays within a modest multiple of the tolerance
        assert e < 100 * rtol
    assert errs[0] > 10 * errs[1] > 100 * errs[2]
    assert steps[0] < steps[1] < steps[2]


# ---------------------------------------------------------------------------------------
# (4) Chattering


def test_paper_variant_chatters_on_sinusoid_at_large_lambda():
    """docs/interpretations.md, section 8: at lambda = 13.5585 on 0.05 sin t the paper
    variant chatters (TV ~125 over 20 s); at lambda = 9 it does not. Two seconds suffice
    (measured TV 14.3 vs 0.097)."""
    ob = Objective(t_final=2.0)
    hi = simulate(PLANT, paper(13.5585), R.sine(), objective=ob)
    lo = simulate(PLANT, paper(9.0), R.sine(), objective=ob)
    assert hi.success and lo.success
    tv_hi, tv_lo = hi.metrics["total_variation_u"], lo.metrics["total_variation_u"]
    assert tv_hi > 5.0
    assert tv_hi > 50 * tv_lo
    # the tracking itself is fine: late error small in both
    assert np.max(np.abs(hi.e1[100:])) < 0.02


def test_chattering_run_agrees_with_converged_references():
    """Where the loop chatters (0.05 sin t, lambda = 13.5585, chattering from ~1.5 s) the
    reference for sum e1^2 is RODAS (Rosenbrock, another family than SDIRK) at rtol 1e-8 and
    for TV(u) SDIRK at rtol 1e-10 (TV 14.473, 14.286, 14.260, 14.251 at rtol 1e-7 .. 1e-10).
    Fixed-step RK4 at 1e-7 s is converged for sum e1^2 (5e-8 and 2.5e-8 s agree to 3e-8) and
    RODAS at 1e-8 / 1e-9 agrees with it to 9.1e-8 / 5.1e-8, at 0.4x its time
    (the 2e7 RK4 steps took 49 s of the suite). Fixed-step TV is no reference: it grows as dt
    falls (39.9, 53.8, 75.8 at 1e-7, 5e-8, 2.5e-8 s), the per-step jitter of a high-gain law
    summed over 2e7+ steps. Measured: sum e1^2 1.7e-6 relative, TV 1.6%."""
    ob = Objective(t_final=2.0)
    ctrl = paper(13.5585)
    a = simulate(PLANT, ctrl, R.sine(), objective=ob)
    fine = simulate(PLANT, ctrl, R.sine(), objective=ob, integrator=Integrator(rtol=1e-10))
    ref = simulate(PLANT, ctrl, R.sine(), objective=ob,
                   integrator=Integrator(method="rodas", rtol=1e-8))  # fmt: skip
    assert a.success and fine.success and ref.success
    assert ref.stats["method"] == "rodas" and ref.metrics["steps"] > 1e5  # resolved, not damped
    assert a.metrics["sum_e1_sq"] == pytest.approx(ref.metrics["sum_e1_sq"], rel=1e-5)
    assert fine.metrics["sum_e1_sq"] == pytest.approx(ref.metrics["sum_e1_sq"], rel=1e-5)
    tv, tv_ref = a.metrics["total_variation_u"], fine.metrics["total_variation_u"]
    assert tv == pytest.approx(tv_ref, rel=0.05)
    assert tv > 2.0 * a.metrics["max_abs_u"] + 3.0  # it does chatter (spike alone: ~8.5)


def test_smooth_g_bound_removes_the_chattering_and_keeps_the_tracking():
    """docs/numerics.md: |g| in M causes the chattering (Hopf bifurcation of the boundary
    layer). Over 2 s of 0.05 sin t at lambda = 13.5585 (measured): abs TV 14.5 with 102 871
    steps; smooth TV 9.19 (the start-up spike up to 4.26 A and back, nothing more) with 13 650
    steps; none TV 0.04 and no spike (peak 1.1 mA). sum e1^2 agrees to 3e-4 relative."""
    ob = Objective(t_final=2.0)
    runs = {
        gb: simulate(PLANT, paper(13.5585, g_bound=gb), R.sine(), objective=ob)
        for gb in ("abs", "smooth", "none")
    }
    assert all(r.success for r in runs.values())
    m = {gb: r.metrics for gb, r in runs.items()}
    spike = 2.0 * m["smooth"]["max_abs_u"]  # up to the peak and back down
    assert m["smooth"]["total_variation_u"] < spike + 1.0
    assert m["abs"]["total_variation_u"] > 2.0 * m["abs"]["max_abs_u"] + 3.0
    assert m["smooth"]["steps"] < m["abs"]["steps"] / 4
    assert m["none"]["total_variation_u"] < 0.1 and m["none"]["max_abs_u"] < 2e-3
    for gb in ("smooth", "none"):
        assert m[gb]["sum_e1_sq"] == pytest.approx(m["abs"]["sum_e1_sq"], rel=1e-3)


def test_smc_chatters_under_zero_order_hold_and_boundary_layer_cures_it():
    """Measured TV of u over 20 s: SMC ZOH 1e-4 s 3.25, same with boundary layer 50 0.017,
    CE backstepping 0.0096."""
    smc = simulate(PLANT, SlidingMode(sample_period=1e-4), STEP)
    smc_bl = simulate(PLANT, SlidingMode(sample_period=1e-4, boundary_layer=50.0), STEP)
    bsc = simulate(PLANT, ce(13.5585), STEP)
    assert smc.success and smc_bl.success and bsc.success
    tv = smc.metrics["total_variation_u"]
    assert tv > 1.0
    assert tv >= 10 * bsc.metrics["total_variation_u"]
    assert tv >= 10 * smc_bl.metrics["total_variation_u"]
    # chattering costs nothing in tracking: late error of the sign law stays small
    assert smc.metrics["late_max_abs_e1"] < 0.01


def test_continuous_smc_slides_smoothly_short_horizon():
    """Continuous sign() law (auto -> RK4 at 1e-5) barely chatters; the ZOH one does."""
    ob = Objective(t_final=2.0)
    cont = simulate(PLANT, SlidingMode(), STEP, objective=ob)
    zoh = simulate(PLANT, SlidingMode(sample_period=1e-4), STEP, objective=ob)
    assert cont.stats["method"] == "rk4" and zoh.stats["method"] == "zoh"
    assert cont.metrics["total_variation_u"] < 0.1  # measured 0.024
    assert zoh.metrics["total_variation_u"] > 5 * cont.metrics["total_variation_u"]  # 0.31


# ---------------------------------------------------------------------------------------
# (5) Tracking

REFS = {
    "step 0.2": R.step(0.2),
    "step 0.3": R.step(0.3),
    "sine": R.sine(),
    "sum of sines": R.sum_of_sines(),
}
# (controller, bound on max |e1| over t > 10 s [m]); measured maxima over the 4 references:
# paper lambda 9: 0.0108; CE 13.5585: 0.0075; BSC: 0.0098; SMC ZOH: 0.0051;
# SMC boundary layer 50 (continuous): 0.0302
TRACKERS = {
    "paper 9": (paper(9.0), 0.02),
    "ce 13.5585": (ce(13.5585), 0.015),
    "bsc": (fixed_gain_backstepping(), 0.02),
    "smc zoh": (SlidingMode(sample_period=1e-4), 0.01),
    "smc bl 50": (SlidingMode(boundary_layer=50.0), 0.06),
}


@pytest.mark.parametrize("ref_name", list(REFS))
@pytest.mark.parametrize("ctrl_name", list(TRACKERS))
def test_every_controller_tracks_every_reference(ctrl_name, ref_name):
    ctrl, bound = TRACKERS[ctrl_name]
    ref = REFS[ref_name]
    res = simulate(PLANT, ctrl, ref)
    assert res.success, res.message
    late = res.metrics["late_max_abs_e1"]
    np.testing.assert_allclose(late, np.max(np.abs(res.e1[res.t > 10.0])), rtol=1e-12)
    assert late < bound
    if not ref.terms:  # a step: the error really converged from e1(0) = -r
        assert res.e1[0] == -ref.offset and late < 0.2 * ref.offset


# ---------------------------------------------------------------------------------------
# (6) Failures are results; batch path


@pytest.mark.parametrize(
    "plant, ctrl, status",
    [
        (PLANT, paper(13.5585, k_o=1e9), 3),  # step size underflow at t ~ 6e-12 s
        (plant_from_name("vibrator-ground", params=EHSSParams(supply_pressure=2e5)), ce(9.0), 1),
        # docs/interpretations.md, section 4: diverges under ZOH
        (PLANT, paper(13.5585, sample_period=1e-5), 1),
    ],
)
def test_failed_run_is_a_result(plant, ctrl, status):
    res = simulate(plant, ctrl, STEP)
    assert res.success is False
    assert res.status == status
    assert res.objective == math.inf
    assert res.message == STATUS_MESSAGES[status] and len(res.message) > 10
    assert res.stats["failure_time_s"] is not None and res.stats["failure_time_s"] < 20.0
    assert res.summary()["objective"] == math.inf


@pytest.mark.parametrize("method", ["sdirk", "bdf"])
def test_batch_equals_single_run_for_each_error_controlled_method(method):
    g = np.array([[9.0, 1e-10], [16.0, 1e-7]])
    for ctrl in (ce(9.0), paper(9.0)):
        integ = Integrator(method)
        b = simulate_batch(PLANT, ctrl, STEP, g, integrator=integ)
        assert b.success.all()
        for i in range(len(g)):
            s = simulate(PLANT, ctrl.with_gains(g[i]), STEP, integrator=integ)
            assert s.stats["method"] == method
            assert s.objective == b.objective[i]
            assert s.metrics["steps"] == b.metrics[i, 10]


def test_sdirk_start_up_by_bdf_agrees_and_costs_a_fraction():
    """The hard start (9.3, 3e-8): SDIRK from t = 0 takes 20 556 RHS evaluations, 10 837
    with the default 10 ms BDF start-up (measured). Both agree with
    SDIRK at rtol 1e-9 from t = 0; off (0) is pure SDIRK."""
    ctrl = paper(9.3, 3e-8)
    ref = simulate(PLANT, ctrl, STEP, integrator=Integrator("sdirk", rtol=1e-9, bdf_startup=0.0))
    pure = simulate(PLANT, ctrl, STEP, integrator=Integrator("sdirk", bdf_startup=0.0))
    hybrid = simulate(PLANT, ctrl, STEP)
    assert Integrator().bdf_startup == 0.01 and hybrid.stats["method"] == "sdirk"
    for a in (pure, hybrid):
        assert a.success and abs(a.objective - ref.objective) <= 1e-6 * ref.objective
        assert np.max(np.abs(a.e1 - ref.e1)) < 1e-6
    assert hybrid.stats["rhs_evaluations"] < 0.6 * pure.stats["rhs_evaluations"]
    # a start-up as long as the run is no start-up: SDIRK from t = 0
    ob = Objective(t_final=0.5)
    whole = simulate(PLANT, ctrl, STEP, objective=ob, integrator=Integrator(bdf_startup=0.5))
    none = simulate(PLANT, ctrl, STEP, objective=ob, integrator=Integrator(bdf_startup=0.0))
    assert whole.objective == none.objective and whole.stats["steps"] == none.stats["steps"]


@pytest.mark.parametrize("variant", ["paper", "certainty-equivalence"])
def test_table2_tuning_runs_step_longer_at_the_same_accuracy(variant):
    """Table 2 tunes with ``h_max`` = 1 s (``tuning_h_max``; the Integrator's default is
    0.2 s), a 0.2 s BDF start-up (``tuning_bdf_startup``; default 0.01 s) and the
    pressure's absolute tolerance at rtol x 1e7 Pa (``tuning_atol_scale``; default 1e6 Pa:
    at the three points 1.1e-7, 5.1e-8, 1.3e-7 of the paper variant and 9.8e-8, 1.4e-7,
    1.4e-7 of certainty-equivalence against SDIRK at rtol 1e-9, against 2.0e-8, 4.7e-8,
    7.5e-8 and 5.6e-8, 5.2e-8, 1.1e-7 with 1e6 Pa, at 0.82-0.92x the RHS evaluations): at
    lambda = 16 and at two points inside the box the Obj stays within 3e-7 of SDIRK at rtol
    1e-9 (measured: 2.4e-7 at most, at (10.5, 5e-9) with the defaults), with fewer RHS
    evaluations in all. `beyond` keeps the 10 ms start-up (the
    robustness study's h_max: tests/test_cli_experiments.py)."""
    from ehss.experiments.registry import resolve

    tuning = resolve("table2").integrator()
    assert (tuning.h_max, tuning.bdf_startup, tuning.atol_scale) == (1.0, 0.2, (0.01, 0.1, 1e7))
    defaults = dataclasses.replace(
        tuning,
        h_max=Integrator().h_max,
        bdf_startup=Integrator().bdf_startup,
        atol_scale=Integrator().atol_scale,
    )
    assert resolve("beyond").integrator().bdf_startup == Integrator().bdf_startup
    rhs = {"tuning": 0, "defaults": 0}
    for lam, gamma_a in ((16.0, 4.13e-8), (14.5, 3e-8), (10.5, 5e-9)):
        ctrl = paper(lam, gamma_a, variant=variant)
        ref = simulate(PLANT, ctrl, STEP, integrator=Integrator("sdirk", rtol=1e-9))
        for name, integ in (("tuning", tuning), ("defaults", defaults)):
            r = simulate(PLANT, ctrl, STEP, integrator=integ)
            assert r.success and abs(r.objective / ref.objective - 1) <= 3e-7
            rhs[name] += r.stats["rhs_evaluations"]
    assert rhs["tuning"] < rhs["defaults"]


def test_sdirk_ends_its_steps_on_the_valve_switch():
    """u changes sign once in this lambda = 16 step response (near 0.21 s), where xi3' has
    a kink in u (the orifice's branch and the leakage's |u|). SDIRK ends a step on the
    located switch instead of straddling it: Obj and e1 as scipy Radau's (measured 2.8e-8
    relative and 5.2e-9 m; 7 571 RHS evaluations against 10 156 when steps straddled)."""
    ctrl = paper(16.0, 2.7069412997418423e-10)
    run = simulate(PLANT, ctrl, STEP)
    ref = simulate(PLANT, ctrl, STEP, integrator=RADAU)
    assert run.success and ref.success
    assert np.count_nonzero(np.diff(np.sign(run.u)) != 0) == 1
    assert abs(run.objective - ref.objective) <= 2e-7 * ref.objective
    assert np.max(np.abs(run.e1 - ref.e1)) < 5e-8


def test_a_steep_valve_switch_in_the_start_up_is_located_without_underflow():
    """SDIRK from t = 0 at (10.3413, 2.55e-8): at 3.8 ms u falls from +0.67 A to -1.26 A
    within 4 ns. The step shortened to the located switch ends a hair short of it (the
    interpolant is no better there), with u down to 0.8 % of its start: the branch changes
    there (SWITCH_NEAR) instead of locating ever closer until the step size underflows
    (what the first version of the switch location did). Agrees with rtol 1e-10: Obj
    2.3e-7 relative (measured; SDIRK at rtol 1e-9 is 1.8e-7 from rtol 1e-11 here, at
    1e-10 2.6e-9: this start is sensitive), e1 within 1e-6 m."""
    ctrl = paper(10.341313813140946, 2.553244960601728e-08)
    run = simulate(PLANT, ctrl, STEP, integrator=Integrator("sdirk", bdf_startup=0.0))
    ref = simulate(PLANT, ctrl, STEP, integrator=Integrator("sdirk", rtol=1e-10, bdf_startup=0.0))
    assert run.success and ref.success
    assert abs(run.objective - ref.objective) <= 5e-7 * ref.objective
    assert np.max(np.abs(run.e1 - ref.e1)) < 1e-6


def test_a_failed_bdf_start_up_falls_back_to_sdirk_from_zero():
    """Scenario 190 of a 200-scenario draw of the robustness study's space (seed 1) under
    Table 2-like gains: BDF underflows where the load pressure leaves P_d. That is no verdict
    on the loop: SDIRK runs from t = 0 instead, as with bdf_startup = 0, and the failed
    attempt's RHS evaluations are counted (docs/numerics.md, "Step control and the valve
    switch")."""
    from ehss.uncertainty.space import apply

    changes = {
        "params.mass": 65.74942024832453, "params.bulk_modulus": 2048067467.499392,
        "params.supply_pressure": 25037879.49571291, "load.theta[0]": 14031.44912813825,
        "load.theta[1]": 53645.661095780204, "load.theta[2]": 82.65669414882409,
        "load.theta[3]": 1.0036279688116887e-10, "params.leakage": 3.85595854225791e-12,
        "params.leakage_gain": 8689.998489847196,
    }  # fmt: skip
    plant = apply(PLANT, changes)
    ctrl = paper(16.0, 8.6e-08)
    ob = Objective(t_final=1.0)
    bdf = simulate(
        plant, ctrl, STEP, objective=Objective(t_final=0.01), integrator=Integrator("bdf")
    )
    assert bdf.status == Status.UNDERFLOW  # what the start-up meets
    pure = simulate(plant, ctrl, STEP, objective=ob, integrator=Integrator(bdf_startup=0.0))
    hybrid = simulate(plant, ctrl, STEP, objective=ob)
    assert pure.success and hybrid.success
    assert hybrid.objective == pure.objective and hybrid.stats["steps"] == pure.stats["steps"]
    assert hybrid.stats["rhs_evaluations"] > pure.stats["rhs_evaluations"]


@pytest.mark.parametrize(
    "lam, gamma_a",
    [(13.7830083420228, 5.896609960071147e-10), (10.963, 2.92e-9), (16.0, 1.8857153064886337e-08)],
)
def test_bdf_box_constrained_newton_on_the_former_outliers(lam, gamma_a):
    """Certainty-equivalence points where BDF's Obj was off by 5.6e-6, 2.5e-4 (at a nearby
    seed's point) and 2e-3 (with a Newton shortcut since removed) before its Newton
    corrections were kept inside the estimate box; ``auto`` runs BDF here now. Reference:
    SDIRK at rtol 1e-9 (measured: 2.0e-8, 2.2e-8, 3.5e-8)."""
    ctrl = ce(lam, gamma_a)
    ref = simulate(PLANT, ctrl, STEP, integrator=Integrator("sdirk", rtol=1e-9))
    a = simulate(PLANT, ctrl, STEP)
    assert a.stats["method"] == "bdf" and a.success and ref.success
    assert abs(a.objective - ref.objective) <= 1e-6 * ref.objective
    assert np.max(np.abs(a.e1 - ref.e1)) < 1e-6
    # the estimates stay in their box (the continuous solution does)
    lo, hi = np.array(ctrl.theta_min), np.array(ctrl.theta_max)
    slack = 1e-6 * (hi - lo)
    assert np.all(a.estimates >= lo - slack) and np.all(a.estimates <= hi + slack)


@pytest.mark.slow
def test_bdf_would_miss_the_hopf_chattering_that_sdirk_and_rk4_resolve():
    """One reason ``auto`` keeps SDIRK for the |g| law: at (12.401, 1.36e-8) the sliding point of
    the step is a Hopf pair and the loop chatters. RK4 at 1e-7 s (the reference) and SDIRK
    agree; BDF, at rtol 1e-7 and 1e-9 alike, damps the unresolved pair and converges to the
    smooth branch (measured over 1 s: Obj 0.1328991 RK4, 0.1329010 SDIRK from t = 0,
    0.1328945 SDIRK after its 10 ms BDF start-up, 0.1328927 BDF; TV 8.87 / 8.88 SDIRK, 6.44
    BDF; e1 4.1e-7 m off for SDIRK either way, 1.8e-6 m for BDF). Obj of a chattering run is
    this sensitive to the state at 10 ms: at rtol 1e-8 SDIRK gives -9.9e-6 and -8.7e-6
    relative to RK4 without and with the BDF start-up."""
    ob = Objective(t_final=1.0)
    ctrl = paper(12.401, 1.36e-8)
    rk4 = simulate(PLANT, ctrl, STEP, objective=ob,
                   integrator=Integrator("rk4", dt=1e-7, max_steps=10**8))  # fmt: skip
    sd = simulate(PLANT, ctrl, STEP, objective=ob)
    bdf = [simulate(PLANT, ctrl, STEP, objective=ob, integrator=Integrator("bdf", rtol=rt))
           for rt in (1e-7, 1e-9)]  # fmt: skip
    assert sd.stats["method"] == "sdirk" and rk4.success and sd.success
    assert sd.objective == pytest.approx(rk4.objective, rel=4e-5)
    assert np.max(np.abs(sd.e1 - rk4.e1)) < 1e-6
    for b in bdf:
        assert b.success and abs(b.objective - rk4.objective) > 4e-5 * rk4.objective
        assert np.max(np.abs(b.e1 - rk4.e1)) > 1e-6
        assert b.metrics["total_variation_u"] < sd.metrics["total_variation_u"] - 1.0
    # converged, to the wrong branch: tightening the tolerance does not bring it back
    assert bdf[0].objective == pytest.approx(bdf[1].objective, rel=1e-6)


def test_step_rate_recogniser_cuts_chattering_and_leaves_smooth_runs_alone():
    """Integrator.max_step_rate: the chattering candidate (12, 1e-10) is recognised after
    ~1 500 steps at t = 0.35 s (the 20 000-step budget took ~15x longer); a smooth run, and
    the hard start (9.3, 3e-8) whose ~8 800 steps fall in the first 10 ms, are unchanged
    bit for bit (measured)."""
    on = Integrator(max_steps=20000, max_step_rate=20000.0)
    off = Integrator(max_steps=20000)
    c = simulate(PLANT, paper(12.0, 1e-10), STEP, integrator=on)
    assert c.status == int(Status.CHATTER) and "chattering" in c.message
    assert c.stats["steps"] < 3000 and 0.05 < c.stats["failure_time_s"] < 0.5
    for lam, g in ((16.0, 1e-7), (9.3, 3e-8)):
        a = simulate(PLANT, paper(lam, g), STEP, integrator=on)
        b = simulate(PLANT, paper(lam, g), STEP, integrator=off)
        assert a.success and a.objective == b.objective and a.stats == {
            **b.stats, "wall_time_s": a.stats["wall_time_s"]}  # fmt: skip
    bt = simulate_batch(PLANT, paper(9.0), STEP, [[12.0, 1e-10], [16.0, 1e-7]], integrator=on)
    assert list(bt.status) == [int(Status.CHATTER), 0]
    with pytest.raises(ValueError, match=r"Integrator.max_step_rate.*-1"):
        Integrator(max_step_rate=-1.0)


def test_step_rate_recogniser_ends_a_stalled_start_up():
    """With the recogniser on, a start-up whose mean step stays below 1 ns over 2 000 steps
    has stalled (status UNDERFLOW). This ARC candidate's start-up stalled by itself (its
    whole 20 000-step budget before t = 3.3 us, 323 388 RHS) until the Jacobian's pressure
    column stepped away from the orifice kink (docs/numerics.md); the stall is now forced
    with h_max = 0.5 ns. The run stops after 2 000 steps of BDF and 2 000 of SDIRK from
    t = 0, about a tenth of the cost of spending the budget."""
    arc = AdaptiveRobust().with_gains([26.738, 484.99, 7027.99, 0.05758])
    tiny = {"max_steps": 20000, "h_max": 5e-10, "h_init": 5e-10}
    a = simulate(PLANT, arc, STEP, integrator=Integrator(max_step_rate=20000.0, **tiny))
    b = simulate(PLANT, arc, STEP, integrator=Integrator(**tiny))
    assert b.status == int(Status.MAX_STEPS) and b.stats["failure_time_s"] < 1e-5
    assert a.status == int(Status.UNDERFLOW) and a.stats["steps"] == 2000
    assert a.stats["failure_time_s"] < 2000 * 1e-9
    assert a.stats["rhs_evaluations"] < 0.2 * b.stats["rhs_evaluations"]
    # unforced, the candidate now completes within the budget
    assert simulate(PLANT, arc, STEP, integrator=Integrator(max_steps=20000)).success


def test_failed_zoh_run_reports_steps_taken():
    res = simulate(PLANT, paper(13.5585, sample_period=1e-5), STEP)
    assert not res.success
    t_fail = res.stats["failure_time_s"]
    assert res.stats["steps"] <= round(t_fail / 1e-5) + 1


def test_batch_bad_rows_and_agreement_with_single_runs():
    g = np.array([[9.0, 1e-10], [13.5585, 1e-10], [np.nan, 1e-9], [16.0, 1e-7], [9.0, np.inf]])
    ctrl = paper(9.0)
    b1 = simulate_batch(PLANT, ctrl, STEP, g)
    b2 = simulate_batch(PLANT, ctrl, STEP, g)
    assert list(b1.success) == [True, True, False, True, False]
    assert b1.objective[2] == math.inf and b1.objective[4] == math.inf
    assert b1.messages()[2] == STATUS_MESSAGES[2]
    # determinism: the same input twice gives the same output, bit for bit
    np.testing.assert_array_equal(b1.metrics, b2.metrics)
    np.testing.assert_array_equal(b1.objective, b2.objective)
    # batch == single run, bit for bit
    for i in (0, 1, 3):
        s = simulate(PLANT, ctrl.with_gains(g[i]), STEP)
        assert s.objective == b1.objective[i]
        assert s.metrics["steps"] == b1.metrics[i, 10]
    assert b1.objective[0] == pytest.approx(0.372109, rel=1e-4)


def test_batch_failed_candidates_do_not_raise():
    """P_s = 2 bar cannot hold the 0.2 m step (it needs xi3 ~ 2e6 Pa): every row fails."""
    weak = plant_from_name("vibrator-ground", params=EHSSParams(supply_pressure=2e5))
    b = simulate_batch(weak, paper(9.0), STEP, [[9.0, 1e-10], [16.0, 1e-7]])
    assert not b.success.any() and np.all(np.isinf(b.objective))
    np.testing.assert_array_equal(b.status, [1, 1])
    assert b.messages() == [STATUS_MESSAGES[1]] * 2
    assert np.all(b.metrics[:, 14] < 1.0)  # failure_time: within the first second


def test_batch_zero_order_hold_smc_matches_single():
    smc = SlidingMode(sample_period=1e-4)
    b = simulate_batch(PLANT, smc, STEP, [[40.0, 50.0], [60.0, 50.0]])
    assert b.objective[0] == simulate(PLANT, smc, STEP).objective
    assert b.objective[1] == simulate(PLANT, smc.with_gains([60.0, 50.0]), STEP).objective


def test_input_errors_raise():
    with pytest.raises(ValueError, match="radau"):
        simulate_batch(PLANT, paper(9.0), STEP, [[9.0, 1e-10]], integrator=RADAU)
    with pytest.raises(ValueError, match=r"shape \(n, 2\)"):
        simulate_batch(PLANT, paper(9.0), STEP, np.ones((2, 3)))
    with pytest.raises(ValueError, match="sample_period"):
        simulate(PLANT, SlidingMode(sample_period=3e-3), STEP)
    with pytest.raises(ValueError, match="Integrator.dt"):
        simulate(PLANT, ce(9.0), STEP, integrator=Integrator("rk4", dt=3e-3))
    with pytest.raises(ValueError, match="multiple of sample_dt"):
        simulate(PLANT, ce(9.0), STEP, objective=Objective(t_final=0.105))
    with pytest.raises(ValueError, match="refine"):
        simulate(PLANT, ce(9.0), STEP, refine=0)
    with pytest.raises(ValueError, match="plant"):
        simulate("vibrator-ground", ce(9.0), STEP)
    with pytest.raises(ValueError, match=r"Integrator.method.*'euler'"):
        Integrator(method="euler")
    with pytest.raises(ValueError, match="rtol"):
        Integrator(rtol=0.0)
    for bad in (-0.01, math.nan, math.inf):
        with pytest.raises(ValueError, match=r"Integrator.bdf_startup must be .*>= 0 \[s\]"):
            Integrator(bdf_startup=bad)
    with pytest.raises(ValueError, match="t_final"):
        Objective(t_final=-1.0)


def test_auto_method_selection():
    auto = Integrator()
    assert resolve_method(SlidingMode(), auto) == "rk4"
    assert resolve_method(SlidingMode(boundary_layer=1.0), auto) == "sdirk"
    assert resolve_method(SlidingMode(sample_period=1e-4), auto) == "sdirk"  # ZOH path anyway
    # BDF damps the paper variant's Hopf chattering and steps PID's lightly damped
    # resonance at its stability limit (docs/numerics.md): SDIRK there; the
    # certainty-equivalence reading (no |g| in its robust gain) runs BDF
    for ctrl in (paper(9.0), fixed_gain_backstepping(), PID(), AdaptiveRobust()):
        assert resolve_method(ctrl, auto) == "sdirk"
    assert resolve_method(ce(9.0), auto) == "bdf"
    assert resolve_method(fixed_gain_backstepping(variant="certainty-equivalence"), auto) == "bdf"
    literal = AdaptiveBackstepping(variant="certainty-equivalence", adaptation="paper-literal")
    assert resolve_method(literal, auto) == "sdirk"
    assert resolve_method(ce(9.0), Integrator("sdirk")) == "sdirk"
    assert resolve_method(paper(9.0), Integrator("bdf")) == "bdf"
    assert resolve_method(paper(9.0), Integrator("rodas")) == "rodas"


def test_rodas_agrees_on_smooth_variant_and_refine_keeps_objective():
    ob = Objective(t_final=5.0)
    a = simulate(PLANT, ce(13.5585), STEP, objective=ob)
    b = simulate(PLANT, ce(13.5585), STEP, objective=ob, integrator=Integrator("rodas"))
    assert b.stats["method"] == "rodas" and b.success
    assert b.objective == pytest.approx(a.objective, rel=1e-5)
    c = simulate(PLANT, ce(13.5585), STEP, objective=ob, refine=4)
    assert c.t.size == 4 * 500 + 1 and c.t[1] == pytest.approx(0.0025)
    np.testing.assert_allclose(c.e1[::4], a.e1, rtol=0, atol=1e-8)
    assert c.objective == pytest.approx(a.objective, rel=1e-7)


def test_custom_objective_weights():
    ob = Objective(t_final=2.0, weight_error=2.0, weight_control=0.5)
    r = simulate(PLANT, ce(9.0), STEP, objective=ob)
    m = r.metrics
    assert m["objective"] == pytest.approx(2 * m["sum_e1_sq"] + 0.5 * m["sum_u_sq"], rel=1e-13)
    np.testing.assert_allclose(m["sum_e1_sq"], np.sum(r.e1[1:] ** 2), rtol=1e-12)
    np.testing.assert_allclose(m["sum_u_sq"], np.sum(r.u[1:] ** 2), rtol=1e-12)
    np.testing.assert_allclose(m["ise"], 0.01 * m["sum_e1_sq"], rtol=1e-12)
    np.testing.assert_allclose(m["iae"], 0.01 * np.sum(np.abs(r.e1[1:])), rtol=1e-12)
    assert m["max_abs_u"] >= np.max(np.abs(r.u))


# ---------------------------------------------------------------------------------------
# (7) Persistence


def _same_meta(a: SimulationResult, b: SimulationResult):
    assert a.state_labels == b.state_labels
    assert (a.success, a.status, a.message) == (b.success, b.status, b.message)
    for key, val in a.metrics.items():
        if isinstance(val, float) and math.isnan(val):
            assert math.isnan(b.metrics[key])
        else:
            assert b.metrics[key] == val
    assert b.settings["integrator"]["method"] == a.settings["integrator"]["method"]
    assert b.stats["steps"] == a.stats["steps"]


@pytest.mark.parametrize("ctrl", [ce(9.0), SlidingMode(sample_period=1e-4)])
def test_save_load_round_trip(tmp_path, ctrl):
    res = simulate(PLANT, ctrl, R.sine(), objective=Objective(t_final=1.0), refine=2)
    p = res.save(tmp_path / "sub" / "run.npz")
    assert p.exists()
    back = SimulationResult.load(p)
    for name in ("t", "x", "u", "r"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
    _same_meta(res, back)
    assert back.objective == res.objective

    d = res.save(tmp_path / "csvdir")
    assert (d / "timeseries.csv").exists() and (d / "result.json").exists()
    header = (d / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header == ["t_s", *res.state_labels, "u_A", "r_m", "e1_m"]
    back = SimulationResult.load(d)
    np.testing.assert_allclose(back.t, res.t, rtol=1e-8, atol=0)
    for name in ("x", "u", "r"):
        np.testing.assert_allclose(getattr(back, name), getattr(res, name), rtol=1e-11, atol=0)
    np.testing.assert_allclose(back.e1, res.e1, rtol=0, atol=1e-12)
    assert back.x.shape == res.x.shape
    _same_meta(res, back)


def test_save_load_failed_run(tmp_path):
    res = simulate(PLANT, paper(13.5585, k_o=1e9), STEP, objective=Objective(t_final=1.0))
    back = SimulationResult.load(res.save(tmp_path / "fail.npz"))
    assert back.success is False and back.objective == math.inf
    assert back.message == res.message
    assert back.stats["failure_time_s"] == res.stats["failure_time_s"]
