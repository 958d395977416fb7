"""Stepped-sine frequency response: the shared fit against known linear answers, the
nonlinear loop through ehss.simulate, bandwidth / phase lag, strict output files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ehss.analysis.frequency import (
    MINUS_3DB,
    LinearPID,
    bandwidth,
    fit_fundamental,
    frequency_response,
    parse_frequencies,
    phase_lag_at,
    pid_loop_response,
    sine_grid,
    stepped_sine,
    write_frequency_response,
)
from ehss.controllers import controller_from_name
from ehss.plant import plant_from_name


def _reject(name):
    raise ValueError(f"non-strict JSON constant {name}")


def test_fit_fundamental_recovers_amplitude_phase_and_ignores_offset():
    t = np.linspace(0.0, 3.0, 3001)
    w = 2 * math.pi * 2.0
    y = 0.3 * np.sin(w * t + 0.7) + 5.0
    ph = fit_fundamental(t, y, w)
    assert abs(ph) == pytest.approx(0.3, rel=1e-12)
    assert np.angle(ph) == pytest.approx(0.7, abs=1e-12)


def _first_order_run(tau, amplitude):
    """Exact response of y' = (r - y)/tau, y(0) = 0, to r = A sin(w t)."""

    def run(w, t_final, dt):
        t = np.arange(int(round(t_final / dt)) + 1) * dt
        wt = w * tau
        y = amplitude / (1 + wt**2) * (np.sin(w * t) - wt * np.cos(w * t) + wt * np.exp(-t / tau))
        return t, amplitude * np.sin(w * t), y, True, "ok"

    return run


def test_stepped_sine_of_first_order_system_matches_analytic():
    tau = 0.05
    omegas = np.geomspace(1.0, 200.0, 25)
    # settle 1 s = 20 tau: the transient left is e^-20 ~ 2e-9
    resp = stepped_sine(_first_order_run(tau, 0.01), omegas, 0.01, settle_time=1.0)
    exact = 1.0 / (1.0 + 1j * omegas * tau)
    np.testing.assert_allclose(resp.gain, exact, rtol=1e-6)
    # -3 dB at 1/tau = 20 rad/s; log interpolation between grid points of ratio 1.25
    assert resp.bandwidth() == pytest.approx(1 / tau, rel=0.02)
    lag = resp.phase_lag_at([20.0])[0]
    assert lag == pytest.approx(45.0, abs=0.5)


def test_bandwidth_and_phase_lag_rules():
    w = np.array([1.0, 10.0, 100.0])
    assert bandwidth(w, [0.0, -1.0, -2.0]) is None  # never crosses
    assert bandwidth(w, [-4.0, -5.0, -6.0]) is None  # does not track at all
    bw = bandwidth(w, [0.0, 0.0, 2 * MINUS_3DB])  # crosses halfway in log omega
    assert bw == pytest.approx(math.sqrt(1000.0), rel=1e-12)
    assert phase_lag_at(w, [0.0, -10.0, -20.0], [math.sqrt(10.0)]) == [pytest.approx(5.0)]
    with pytest.raises(ValueError, match="measured range"):
        phase_lag_at(w, [0.0, -10.0, -20.0], [1000.0])


def test_sine_grid_is_on_the_engine_quantum():
    for w in (0.5, 3.0, 77.0, 400.0, 3000.0):
        t_final, dt = sine_grid(w, settle_periods=2, fit_periods=3, settle_time=0.5,
                                samples_per_period=50, quantum=1e-5)  # fmt: skip
        assert abs(dt / 1e-5 - round(dt / 1e-5)) < 1e-6
        assert dt <= max(2 * math.pi / w / 50, 1e-5) + 1e-15
        assert t_final >= 5 * 2 * math.pi / w - 1e-12 and t_final >= 0.5
        assert abs(t_final / dt - round(t_final / dt)) < 1e-6


def test_parse_frequencies():
    assert parse_frequencies("1,2,5").tolist() == [1.0, 2.0, 5.0]
    np.testing.assert_allclose(parse_frequencies("log:1:100:3"), [1.0, 10.0, 100.0])
    for bad in ("1,x", "5,2", "log:1:100", "0,1", "log:10:1:5", "-1,2"):
        with pytest.raises(ValueError, match="rad/s"):
            parse_frequencies(bad)


@pytest.mark.slow
def test_nonlinear_loop_through_simulate_tracks_and_fails_at_force_limit():
    plant = plant_from_name("vibrator-ground")
    ctrl = controller_from_name("sliding-mode")
    # force limit: A w^2 m_t <= S P_d -> w <= 254 rad/s at A = 1 cm
    resp = frequency_response(plant, ctrl, [20.0, 100.0, 600.0], amplitude=0.01,
                              settle_periods=1, fit_periods=2, settle_time=0.3)  # fmt: skip
    assert resp.success.tolist() == [True, True, False]
    assert "P_d" in resp.messages[2]
    assert np.all(np.abs(resp.magnitude_db[:2]) < 0.2)
    assert np.all(np.abs(resp.phase_deg[:2]) < 1.0)
    assert resp.bandwidth() is None


def test_write_frequency_response_strict_files(tmp_path):
    tau = 0.05
    omegas = np.geomspace(2.0, 200.0, 15)
    resp = stepped_sine(_first_order_run(tau, 0.01), omegas, 0.01, settle_time=1.0)
    resp.success[1] = False  # a failed point must become null, not NaN
    resp.gain[1] = complex(np.nan, np.nan)
    resp.messages[1] = "load pressure reached P_d"
    summary = write_frequency_response(
        resp, tmp_path, linear=1 / (1 + 1j * omegas * tau), phase_at=[10.0],
        settings={"controller": "first-order"},
    )  # fmt: skip
    data = json.loads((tmp_path / "summary.json").read_text(), parse_constant=_reject)
    assert data == summary
    assert data["points"][1]["magnitude_dB"] is None and data["n_failed"] == 1
    assert data["bandwidth_rad_s"] == pytest.approx(20.0, rel=0.05)
    assert data["linear"]["phase_lag_deg"][0]["lag_deg"] == pytest.approx(
        math.degrees(math.atan(0.5)), abs=0.6
    )
    rows = (tmp_path / "frequency_response.csv").read_text().splitlines()
    assert rows[0].startswith("omega_rad_s,f_Hz,magnitude_m_per_m,magnitude_dB,phase_deg")
    assert len(rows) == 1 + omegas.size
    assert (tmp_path / "bode.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


PID = LinearPID(kp=0.1, ki=0.2, kd=1e-4, tau_d=1e-3, derivative="error")


def test_pid_loop_response_is_the_textbook_closed_loop():
    plant = plant_from_name("nominal")
    w = np.array([0.1, 18.6])
    T = pid_loop_response(plant, PID, w)
    # well below omega_h the plant is ~ K_q/(S s): T ~ C k/(s + C k), k = K_q / S
    k = 5.12e-5 * math.sqrt(plant.params.pressure_difference) / 1.5e-3
    s = 1j * w[0]
    C = PID.kp + PID.ki / s + PID.kd * s / (PID.tau_d * s + 1)
    assert T[0] == pytest.approx(C * k / (s + C * k), rel=2e-3)
    assert abs(T[1]) < 1 and abs(T[1]) > 0.5


ct = pytest.importorskip("control")


def test_stepped_sine_of_linear_pid_loop_matches_its_bode_curve():
    from ehss.analysis.frequency import linear_stepped_sine, pid_closed_loop

    plant = plant_from_name("nominal")
    loop = pid_closed_loop(plant, PID)
    omegas = np.geomspace(2.0, 300.0, 8)
    resp = linear_stepped_sine(loop, omegas, 0.01, settle_periods=3, fit_periods=3,
                               settle_time=2.0, samples_per_period=100)  # fmt: skip
    exact_ct = np.array([complex(loop(1j * w)) for w in omegas])
    exact_np = pid_loop_response(plant, PID, omegas)
    np.testing.assert_allclose(exact_ct, exact_np, rtol=1e-9)
    np.testing.assert_allclose(resp.gain, exact_np, rtol=2e-3, atol=2e-4)
    dense = np.geomspace(2.0, 300.0, 400)
    bw_exact = bandwidth(dense, 20 * np.log10(np.abs(pid_loop_response(plant, PID, dense))))
    assert resp.bandwidth() == pytest.approx(bw_exact, rel=0.05)


@pytest.mark.slow
def test_registered_pid_small_signal_matches_linearised_loop():
    """The nonlinear loop (ehss.simulate) at 0.1 mm against T(j w) of the linearised loop."""
    from ehss.analysis.frequency import pid_gains_of
    from ehss.plant import Disturbance

    plant = plant_from_name("vibrator-ground", disturbance=Disturbance.zero())
    ctrl = controller_from_name("pid")
    lin_pid = pid_gains_of(ctrl)
    assert lin_pid.kp == ctrl.gains.kp and lin_pid.derivative == "measurement"
    assert pid_gains_of(controller_from_name("sliding-mode")) is None
    w = np.array([5.0, 13.0, 30.0, 200.0])
    resp = frequency_response(plant, ctrl, w, amplitude=1e-4, settle_time=2.0)
    T = pid_loop_response(plant, lin_pid, w)
    assert resp.success.all()
    np.testing.assert_allclose(resp.magnitude_db, 20 * np.log10(np.abs(T)), atol=0.01)
    np.testing.assert_allclose(resp.phase_deg, np.degrees(np.unwrap(np.angle(T))), atol=0.2)
    assert resp.magnitude_db[2] < MINUS_3DB < resp.magnitude_db[1]  # crossing in band


def test_pid_closed_loop_transfer_function_with_feedforward_and_measured_derivative():
    from ehss.analysis.frequency import pid_closed_loop

    plant = plant_from_name("vibrator-ground")
    pid = LinearPID(kp=0.1, ki=0.3, kd=1e-5, tau_d=1e-3, feedforward=1.0)
    loop = pid_closed_loop(plant, pid)
    w = np.geomspace(0.5, 2000.0, 12)
    np.testing.assert_allclose(np.array([complex(loop(1j * wi)) for wi in w]),
                               pid_loop_response(plant, pid, w), rtol=1e-6)  # fmt: skip
    # (minreal cancels the duplicated poles of the feedforward sum at its default tolerance)
    # full feedforward: |T| -> 1 at low frequency whatever the gains
    assert abs(pid_loop_response(plant, pid, [1e-3])[0]) == pytest.approx(1.0, abs=1e-3)
