"""PID: the compiled law against a plain numpy evaluation, anti-windup, tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ehss.controllers.pid import PID, PIDGains
from ehss.kernels import control_only
from ehss.objective import Objective
from ehss.plant import PAPER, plant_from_name
from ehss.references import parse_reference, sum_of_sines
from ehss.simulate import simulate

PLANT = plant_from_name("vibrator-ground")


def _law(ctrl, t, x, ref):
    scratch = np.zeros(5)
    u = control_only(t, np.asarray(x, float), PLANT.to_vector(), ref.to_vector(),
                     ctrl.to_vector(), ctrl.design_vector(), scratch)  # fmt: skip
    return u, scratch[3:]


def _numpy_pid(ctrl, t, x, ref):
    """The module docstring's equations, written out independently."""
    g = ctrl.gains
    r, r1, _, _ = ref(t)
    e = r - x[0]
    dw = (x[0] - x[4]) / g.tau_d
    ff = (
        ctrl.feedforward
        * PAPER.piston_area
        * r1
        / (PAPER.valve_gain * math.sqrt(PAPER.pressure_difference / 2))
    )
    uc = g.kp * e + g.ki * x[3] - g.kd * dw + ff
    lim = math.inf if ctrl.current_limit is None else ctrl.current_limit
    u = min(max(uc, -lim), lim)
    if ctrl.anti_windup == "clamping":
        rate = 0.0 if (u != uc and e * uc > 0) else e
    elif ctrl.anti_windup == "back-calculation":
        rate = e + (u - uc) / (g.ki * ctrl.tracking_time)
    else:
        rate = e
    return u, np.array([rate, dw])


@pytest.mark.parametrize("aw", ["clamping", "back-calculation", "none"])
@pytest.mark.parametrize("limit", [None, 0.05])
def test_compiled_pid_matches_numpy_at_random_states(aw, limit):
    rng = np.random.default_rng(3 + (limit is None))
    ref = sum_of_sines()
    for _ in range(30):
        g = PIDGains(kp=rng.uniform(0.01, 1), ki=rng.uniform(0.01, 10), kd=rng.uniform(0, 1e-3),
                     tau_d=rng.uniform(1e-4, 1e-2))  # fmt: skip
        ctrl = PID(gains=g, anti_windup=aw, current_limit=limit, feedforward=rng.uniform(0, 1))
        x = [rng.uniform(-0.3, 0.3), rng.uniform(-1, 1), rng.uniform(-1e7, 1e7),
             rng.uniform(-0.1, 0.1), rng.uniform(-0.3, 0.3)]  # fmt: skip
        t = rng.uniform(0, 20)
        u, z = _law(ctrl, t, x, ref)
        u_ref, z_ref = _numpy_pid(ctrl, t, x, ref)
        assert u == pytest.approx(u_ref, rel=1e-12, abs=1e-15)
        np.testing.assert_allclose(z, z_ref, rtol=1e-12, atol=1e-15)


def test_integrator_stops_winding_at_the_current_limit():
    """A limit far below what the step needs: with clamping the integral stays where it was
    when the output saturated; without anti-windup it keeps growing."""
    lim = 0.005
    obj = Objective(t_final=2.0)
    plant = PLANT.replace(current_limit=lim)
    ref = parse_reference("step:0.2")
    clamp = simulate(plant, PID(current_limit=lim), ref, objective=obj)
    wind = simulate(plant, PID(current_limit=lim, anti_windup="none"), ref, objective=obj)
    back = simulate(plant, PID(current_limit=lim, anti_windup="back-calculation"), ref,
                    objective=obj)  # fmt: skip
    assert clamp.success and wind.success and back.success
    i_clamp, i_wind, i_back = (r.x[:, 3] for r in (clamp, wind, back))
    sat = np.abs(clamp.u) >= lim * (1 - 1e-12)
    assert sat[:15].all()  # saturated for the first 0.15 s (measured)
    # while saturated with e > 0, clamping holds the integral at 0 (no winding) ...
    assert np.all(i_clamp[:15] == 0.0)
    # ... without anti-windup it winds up (measured 0.0198 m s at 0.2 s) and overshoots
    assert i_wind[20] > 0.01 and i_back[20] < 0
    assert wind.e1.max() > 3 * clamp.e1.max() > 0  # measured 50 mm vs 8 mm
    assert np.abs(clamp.u).max() <= lim * (1 + 1e-12)


@pytest.mark.parametrize("ref", ["step:0.2", "step:0.3", "sine:0.05", "sum-of-sines:0.05"])
@pytest.mark.parametrize("sample_period", [None, 1e-4])
def test_pid_tracks_every_reference(ref, sample_period):
    res = simulate(PLANT, PID(sample_period=sample_period), parse_reference(ref))
    assert res.success
    # measured: late max|e1| 0 (steps, integral action), 0.8 mm (sine), 9.6 mm (sum of sines)
    assert res.metrics["late_max_abs_e1"] < 1.2e-2


def test_pid_gains_validation():
    with pytest.raises(ValueError, match=r"gains.kp.*> 0.*-1"):
        PIDGains(kp=-1.0)
    with pytest.raises(ValueError, match=r"anti_windup"):
        PID(anti_windup="maybe")
    with pytest.raises(ValueError, match=r"current_limit"):
        PID(current_limit=-1.0)
