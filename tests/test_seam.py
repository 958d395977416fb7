"""The controller/plant seam: registry, compiled dispatch, design model, plant options.

Every case compares against an independent run or a hand evaluation; the "bit for bit"
cases compare full metric vectors with ==.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ehss.cli import build_parser, main
from ehss.controllers import (
    REGISTRY,
    AdaptiveBackstepping,
    BacksteppingGains,
    SlidingMode,
    controller_from_name,
    register,
)
from ehss.controllers.pid import PID
from ehss.kernels import Status
from ehss.objective import Objective
from ehss.plant import (
    PAPER,
    Disturbance,
    Plant,
    Sensors,
    Variation,
    plant_from_name,
)
from ehss.references import parse_reference
from ehss.simulate import simulate, simulate_batch

PLANT = plant_from_name("vibrator-ground")
STEP = parse_reference("step:0.2")
SHORT = Objective(t_final=1.0)


def _same(a, b):
    """Metric dictionaries equal bit for bit (NaN == NaN)."""
    assert a.keys() == b.keys()
    for k in a:
        va, vb = a[k], b[k]
        if isinstance(va, float) and math.isnan(va):
            assert isinstance(vb, float) and math.isnan(vb), k
        else:
            assert va == vb, (k, va, vb)


def test_registry_lists_every_kind_and_codes_are_distinct_laws():
    assert {"adaptive-backstepping", "backstepping", "sliding-mode", "pid"} <= set(REGISTRY)
    codes = {name: int(cls().to_vector()[0]) for name, cls in REGISTRY.items()}
    # fixed-gain backstepping shares the adaptive law; the others are distinct laws
    assert codes["backstepping"] == codes["adaptive-backstepping"]
    assert len({codes["adaptive-backstepping"], codes["sliding-mode"], codes["pid"]}) == 3


def test_unknown_kind_code_fails_cleanly_and_never_runs_another_law():
    @dataclasses.dataclass(frozen=True)
    class Bogus(SlidingMode):
        def to_vector(self):
            v = SlidingMode(boundary_layer=self.boundary_layer).to_vector()
            v[0] = 99.0  # no such law
            return v

    res = simulate(PLANT, Bogus(boundary_layer=50.0), STEP, objective=SHORT)
    assert not res.success and res.status == Status.NONFINITE
    assert res.stats["failure_time_s"] == 0.0
    b = simulate_batch(PLANT, Bogus(boundary_layer=50.0), STEP, [[40.0, 50.0]], objective=SHORT)
    assert b.status.tolist() == [int(Status.NONFINITE)] and b.objective[0] == math.inf


def test_huge_gain_is_a_failed_run_not_a_crash_and_the_batch_keeps_valid_rows():
    res = simulate(PLANT, AdaptiveBackstepping(gains=BacksteppingGains(1e300, 1e-10)), STEP)
    assert not res.success and res.status == Status.NONFINITE
    b = simulate_batch(
        PLANT, AdaptiveBackstepping(), STEP, [[9.0, 1e-10], [1e300, 1e-10]], objective=SHORT
    )
    single = simulate(PLANT, AdaptiveBackstepping(gains=BacksteppingGains(9.0, 1e-10)), STEP,
                      objective=SHORT)  # fmt: skip
    assert b.success.tolist() == [True, False]
    assert b.objective[0] == single.objective


def test_registered_toy_controller_shows_in_the_cli_and_simulates(tmp_path, capsys):
    @dataclasses.dataclass(frozen=True)
    class ToyPID(PID):
        name = "toy-pid"
        title = "a PID registered at run time"

    ToyPID.__module__ = PID.__module__  # reuses the compiled PID law
    register(ToyPID)
    try:
        parser = build_parser()
        sub = parser._subparsers._group_actions[0].choices["simulate"]
        assert "toy-pid" in sub.format_help()
        out = tmp_path / "toy"
        rc = main(["simulate", "--controller", "toy-pid", "--set", "kp=0.1", "--t-final", "0.5",
                   "--out", str(out)])  # fmt: skip
        assert rc == 0 and (out / "summary.json").exists()
        # ... and a tuning problem names it
        from ehss.tuning import problem_from_dict

        prob = problem_from_dict({
            "controller": {"name": "toy-pid", "tune": {"kp": {}}},
            "references": [{"r": "step:0.2"}], "objective": {"t_final": 0.5},
        })  # fmt: skip
        assert prob.controller_name == "toy-pid" and prob.names == ("kp",)
        ref = simulate(PLANT, PID(), STEP, objective=Objective(t_final=0.5))
        toy = simulate(PLANT, ToyPID(), STEP, objective=Objective(t_final=0.5))
        _same(ref.metrics, toy.metrics)
    finally:
        REGISTRY.pop("toy-pid")


def test_set_keys_come_from_the_controller_fields(tmp_path, capsys):
    out = str(tmp_path / "x")
    assert main(["simulate", "--controller", "pid", "--set", "lam=9", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "unknown key 'lam'" in err and "'kp'" in err and "'anti_windup'" in err
    assert main(["simulate", "--controller", "pid", "--set", "anti_windup=back-calculation",
                 "--set", "kp=0.05", "--t-final", "0.2", "--out", out]) == 0  # fmt: skip


# --------------------------------------------------------------------- the design model


def test_perturbing_only_the_plant_changes_the_response_not_the_controller():
    ctrl = AdaptiveBackstepping()
    heavy = PLANT.replace(params=dataclasses.replace(PAPER, mass=90.0, bulk_modulus=1.8e9))
    cp0, dp0 = ctrl.to_vector(), ctrl.design_vector()
    a = simulate(PLANT, ctrl, STEP, objective=SHORT)
    b = simulate(heavy, ctrl, STEP, objective=SHORT)
    assert np.array_equal(ctrl.to_vector(), cp0) and np.array_equal(ctrl.design_vector(), dp0)
    assert a.success and b.success and a.objective != b.objective


@pytest.mark.parametrize("name", ["adaptive-backstepping", "sliding-mode", "pid"])
def test_perturbing_plant_and_design_alike_is_the_perfectly_known_run(name):
    """design = plant constants gives what a law reading the true plant gives: compare with
    the controller whose design *is* the perturbed params, against Table 1 plant/design."""
    params = dataclasses.replace(PAPER, mass=80.0, damping=650.0, leakage=5e-12, valve_gain=4.6e-5)
    kw = {"sliding-mode": {"boundary_layer": 50.0}, "pid": {"feedforward": 1.0}}.get(name, {})
    known = controller_from_name(name, design=params, **kw)
    plant = PLANT.replace(params=params)
    ref = parse_reference("sine:0.05")  # r' != 0: the PID's feedforward reads the design too
    res = simulate(plant, known, ref, objective=SHORT)
    assert res.success
    # the design vector carries exactly the plant's constants in the EHSSParams slots
    assert np.array_equal(known.design_vector()[:9], plant.to_vector()[:9])
    # and a mismatched design gives another response
    other = simulate(plant, controller_from_name(name, **kw), ref, objective=SHORT)
    assert other.metrics["objective"] != res.metrics["objective"]


def test_design_rejects_non_params():
    with pytest.raises(ValueError, match="design must be an ehss.plant.EHSSParams"):
        AdaptiveBackstepping(design={"mass": 70.0})
    # a dict is accepted where settings come from files
    c = controller_from_name("pid", design={"mass": 75.0})
    assert c.design.mass == 75.0


# --------------------------------------------------------------------- plant options


def test_zero_variation_noise_free_sensors_and_no_limit_are_bit_for_bit():
    base = simulate(PLANT, AdaptiveBackstepping(sample_period=1e-4), STEP, objective=SHORT)
    zero = PLANT.replace(
        variation=Variation(mass_amplitude=0.0, mass_omega=3.0, supply_drop=0.0),
        disturbance=Disturbance(offset=0.1, step=0.0, noise_amplitude=0.0),
        sensors=Sensors(seed=17),
        current_limit=None,
    )
    again = simulate(zero, AdaptiveBackstepping(sample_period=1e-4), STEP, objective=SHORT)
    _same(base.metrics, again.metrics)
    assert np.array_equal(base.x, again.x)
    cont = simulate(PLANT, AdaptiveBackstepping(), STEP, objective=SHORT)
    cont2 = simulate(zero.replace(sensors=Sensors()), AdaptiveBackstepping(), STEP,
                     objective=SHORT)  # fmt: skip
    _same(cont.metrics, cont2.metrics)


def test_current_limit_below_peak_clips_the_applied_current():
    free = simulate(PLANT, PID(), STEP, objective=SHORT)
    lim = 0.5 * free.metrics["max_abs_u"]
    clipped = simulate(PLANT.replace(current_limit=lim), PID(current_limit=lim), STEP,
                       objective=SHORT)  # fmt: skip
    assert clipped.success
    assert clipped.metrics["max_abs_u"] == pytest.approx(lim, rel=1e-12)
    assert np.abs(clipped.u).max() <= lim * (1 + 1e-12)
    assert clipped.metrics["objective"] != free.metrics["objective"]


def test_time_varying_mass_and_supply_dip_change_the_run_and_are_reproducible():
    ctrl = AdaptiveBackstepping(variant="certainty-equivalence")
    var = PLANT.replace(
        variation=Variation(
            mass_amplitude=0.2,
            mass_omega=2 * math.pi / 0.5,
            supply_drop=5e6,
            drop_start=0.2,
            drop_duration=0.3,
        )
    )
    a = simulate(PLANT, ctrl, STEP, objective=SHORT)
    b = simulate(var, ctrl, STEP, objective=SHORT)
    c = simulate(var, ctrl, STEP, objective=SHORT)
    assert b.success and a.objective != b.objective
    _same(b.metrics, c.metrics)
    # the plant's mass at t: m (1 + 0.2 sin(w t)); check the rhs against a hand evaluation
    x = np.array([0.05, 0.1, 1e6])
    t = 0.1
    p = var.params
    m_t = p.mass * (1 + 0.2 * math.sin(2 * math.pi / 0.5 * t))
    f = var.rhs(t, x, 0.0)
    beta = 12500 + 52500 * x[0] ** 2 + 100 * x[1] ** 2 + 1e-10 * x[2] ** 2
    b_f = 590 + 5 + 4 * math.tanh(x[1] / 0.05)
    assert f[1] == pytest.approx((1.5e-3 * x[2] - b_f * x[1] - beta * x[0]) / m_t, rel=1e-13)


def test_disturbance_step_and_noise_are_bounded_and_seeded():
    ctrl = AdaptiveBackstepping(variant="certainty-equivalence")
    d = Disturbance(offset=0.05, step=0.05, step_time=0.3, noise_amplitude=0.02, noise_hold=0.05,
                    noise_seed=3)  # fmt: skip
    assert d.bound == pytest.approx(0.12)
    pl = PLANT.replace(disturbance=d)
    t = np.linspace(0, 1, 2001)
    vals = np.array([pl.rhs(tt, np.zeros(3), 0.0)[0] for tt in t])
    assert np.all(np.abs(vals) <= d.bound + 1e-15)
    assert np.all(np.abs(vals[t < 0.3] - 0.05) <= 0.02) and np.all(vals[t >= 0.3] >= 0.08)
    # piecewise constant over the hold interval, and a different seed gives another d(t)
    other = PLANT.replace(disturbance=dataclasses.replace(d, noise_seed=4))
    vals2 = np.array([other.rhs(tt, np.zeros(3), 0.0)[0] for tt in t])
    assert not np.array_equal(vals, vals2)
    assert len(np.unique(vals[(t > 0.31) & (t < 0.34)])) == 1
    r1 = simulate(pl, ctrl, STEP, objective=SHORT)
    r2 = simulate(pl, ctrl, STEP, objective=SHORT)
    assert r1.success
    _same(r1.metrics, r2.metrics)


def test_sensor_noise_needs_a_sample_period_and_is_reproducible():
    noisy = PLANT.replace(
        sensors=Sensors(
            position_noise=1e-5,
            velocity_noise=1e-3,
            pressure_noise=1e4,
            position_resolution=1e-6,
            seed=5,
        )
    )
    with pytest.raises(ValueError, match="sample_period"):
        simulate(noisy, AdaptiveBackstepping(), STEP, objective=SHORT)
    ctrl = AdaptiveBackstepping(variant="certainty-equivalence", sample_period=1e-4)
    a = simulate(noisy, ctrl, STEP, objective=SHORT)
    b = simulate(noisy, ctrl, STEP, objective=SHORT)
    clean = simulate(PLANT, ctrl, STEP, objective=SHORT)
    assert a.success
    _same(a.metrics, b.metrics)
    assert a.metrics["objective"] != clean.metrics["objective"]
    assert a.metrics["total_variation_u"] > clean.metrics["total_variation_u"]


def test_one_sample_delay_shifts_the_applied_current_by_one_period():
    ctrl = PID(sample_period=1e-3)
    obj = Objective(t_final=0.1)
    now = simulate(PLANT, ctrl, STEP, objective=obj, refine=10)
    late = simulate(PLANT.replace(sensors=Sensors(delay=True)), ctrl, STEP, objective=obj,
                    refine=10)  # fmt: skip
    # first sample: nothing computed yet, so 0 A is applied; then the computed currents
    assert late.u[0] == 0.0 and now.u[0] != 0.0
    assert late.u[1] == pytest.approx(now.u[0], rel=1e-12)


def test_sensors_and_variation_validation_name_the_field():
    with pytest.raises(ValueError, match=r"Sensors.position_noise.*-1"):
        Sensors(position_noise=-1.0)
    with pytest.raises(ValueError, match=r"Variation.mass_amplitude"):
        Variation(mass_amplitude=1.5)
    with pytest.raises(ValueError, match=r"current_limit.*0"):
        Plant(current_limit=0.0)
    with pytest.raises(ValueError, match=r"supply_drop"):
        Plant(variation=Variation(supply_drop=3e7))
    with pytest.raises(ValueError, match=r"noise_seed"):
        Disturbance(noise_seed=-1)


# --------------------------------------------------------------------- batch over plants


def test_batch_over_plants_equals_single_runs_row_by_row():
    ctrl = AdaptiveBackstepping(variant="certainty-equivalence")
    plants = [PLANT, PLANT.replace(params=dataclasses.replace(PAPER, mass=85.0)),
              PLANT.replace(disturbance=Disturbance(offset=0.05))]  # fmt: skip
    gains = np.array([[12.0, 1e-9], [16.0, 1e-8]])
    b = simulate_batch(PLANT, ctrl, STEP, gains, plants=plants, objective=SHORT, grid=True)
    assert b.objective.shape == (6,) and b.by_plant(b.objective).shape == (2, 3)
    for i, g in enumerate(gains):
        for j, p in enumerate(plants):
            single = simulate(p, ctrl.with_gains(g), STEP, objective=SHORT)
            row = i * 3 + j
            assert b.objective[row] == single.objective
            assert np.array_equal(b.x_grid[row], single.x[:, 0])
            assert np.array_equal(b.u_grid[row], single.u)


def test_batch_grid_of_a_run_refused_at_t0_is_nan_not_uninitialised_memory():
    """RK4 refuses a horizon longer than its step budget before its first sample; the
    grid row then holds NaN everywhere, never the uninitialised memory of an np.empty
    scratch."""
    from ehss.controllers import controller_from_name
    from ehss.simulate import Integrator

    ctrl = controller_from_name("sliding-mode")
    gains = np.array([[40.0, 50.0], [60.0, 80.0]])
    b = simulate_batch(PLANT, ctrl, STEP, gains, objective=SHORT,
                       integrator=Integrator(max_steps=10), grid=True)  # fmt: skip
    assert b.status.tolist() == [int(Status.MAX_STEPS)] * 2
    assert np.isnan(b.x_grid).all() and np.isnan(b.u_grid).all()


def test_batch_caps_abandon_with_a_lower_bound_and_leave_others_exact():
    ctrl = AdaptiveBackstepping()
    gains = np.array([[9.0, 1e-10], [16.0, 1e-10]])
    full = simulate_batch(PLANT, ctrl, STEP, gains, objective=SHORT)
    cap = np.array([0.5 * full.objective[0], np.inf])
    capped = simulate_batch(PLANT, ctrl, STEP, gains, objective=SHORT, caps=cap)
    assert capped.abandoned.tolist() == [True, False]
    assert cap[0] <= capped.objective[0] <= full.objective[0]
    assert capped.objective[1] == full.objective[1]
    assert capped.metrics[0, 10] < full.metrics[0, 10]  # fewer steps: the run stopped early


def test_batch_columns_tune_settings_beside_the_gains():
    """k_o and epsilon are tunable settings: a batch over (lam, k_o, epsilon) equals
    single runs of controllers built with those values."""
    ctrl = AdaptiveBackstepping(variant="certainty-equivalence")
    assert ctrl.tunable_names() == ("lam", "gamma_a", "k_o", "epsilon")
    rows = np.array([[12.0, 2.0, 1e-4], [15.0, 0.5, 1e-3]])
    b = simulate_batch(PLANT, ctrl, STEP, rows, objective=SHORT, columns=("lam", "k_o", "epsilon"))
    for row, obj in zip(rows, b.objective, strict=True):
        single = ctrl.replace(gains=BacksteppingGains(row[0], ctrl.gains.gamma_a), k_o=row[1],
                              epsilon=row[2])  # fmt: skip
        assert simulate(PLANT, single, STEP, objective=SHORT).objective == obj
    v = ctrl.tunable_vector()
    assert ctrl.with_tunables(v) == ctrl
    with pytest.raises(ValueError, match="no gain or tunable setting 'variant'"):
        simulate_batch(PLANT, ctrl, STEP, rows[:, :1], columns=("variant",))


def test_one_status_enum_names_every_code_and_message():
    from ehss.kernels import MESSAGES
    from ehss.objective import METRICS
    from ehss.simulate import STATUS_MESSAGES

    desc = dict((n, d) for n, _, d in METRICS)["status"]
    for st in Status:
        assert f"{int(st)} " in desc and STATUS_MESSAGES[int(st)] == MESSAGES[st]
