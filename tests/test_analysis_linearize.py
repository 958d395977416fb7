"""Linearisation of MyEq4: analytic Jacobians vs central differences of the compiled RHS,
Merritt's hydraulic natural frequency and damping for Table 1, python-control objects."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ehss.analysis import (
    OperatingPoint,
    equilibrium,
    hydraulic_damping,
    hydraulic_natural_frequency,
    jacobians,
)
from ehss.plant import PAPER, Disturbance, Plant, plant_from_name, plant_rhs

PD = PAPER.pressure_difference

# (xi1 [m], xi2 [m/s], xi3 [Pa], u [A]): the origin, a loaded moving point, u < 0, u = 0
# with a load pressure, and a point in the laminar band (P_d - xi3 < laminar_pressure).
POINTS = [
    (0.0, 0.0, 0.0, 0.0),
    (0.02, 0.05, 2.0e6, 1.0e-3),
    (-0.03, -0.2, -5.0e6, -2.0e-3),
    (0.01, 0.01, 3.0e6, 0.0),
    (0.1, 0.3, PD - 400.0, 5.0e-4),
    (0.0, 0.001, 1.0e5, 1e-6),
]


def _fd(plant, op, h_rel=1e-6):
    """Central differences of the compiled plant_rhs in x and u."""
    pp = plant.to_vector()
    x0 = np.array(op[:3], dtype=float)
    u0 = float(op[3])
    scale = np.array([0.01, 0.1, 1e6, 1e-3])
    out_p, out_m = np.empty(3), np.empty(3)
    J = np.zeros((3, 4))
    for j in range(4):
        h = h_rel * scale[j]
        xp, xm, up, um = x0.copy(), x0.copy(), u0, u0
        if j < 3:
            xp[j] += h
            xm[j] -= h
        else:
            up, um = u0 + h, u0 - h
        plant_rhs(0.0, xp, up, pp, out_p)
        plant_rhs(0.0, xm, um, pp, out_m)
        J[:, j] = (out_p - out_m) / (2 * h)
    return J


@pytest.mark.parametrize("load", ["nominal", "vibrator-ground"])
@pytest.mark.parametrize("op", POINTS)
def test_jacobians_match_central_differences_of_compiled_rhs(load, op):
    plant = plant_from_name(load)
    A, B = jacobians(plant, op)
    J = _fd(plant, op)
    analytic = np.hstack([A, B])
    # relative to the row scale (each row mixes units)
    for i in range(3):
        row_scale = np.abs(analytic[i]).max()
        np.testing.assert_allclose(analytic[i], J[i], rtol=0, atol=2e-6 * row_scale)
    assert A[0, 1] == 1.0 and A[2, 0] == 0.0


def test_jacobians_follow_time_varying_mass_and_supply():
    from ehss.plant import Variation

    var = Variation(mass_amplitude=0.3, mass_omega=2.0, supply_drop=5e6, drop_start=0.5,
                    drop_duration=1.0)  # fmt: skip
    plant = plant_from_name("vibrator-ground").replace(variation=var)
    op = (0.02, 0.05, 2.0e6, 1.0e-3)
    t = 0.9
    A, B = jacobians(plant, op, t=t)
    A0, _ = jacobians(plant, op)
    pp = plant.to_vector()
    out_p, out_m = np.empty(3), np.empty(3)
    x = np.array(op[:3])
    for j, h in enumerate((1e-8, 1e-7, 1.0)):
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        plant_rhs(t, xp, op[3], pp, out_p)
        plant_rhs(t, xm, op[3], pp, out_m)
        np.testing.assert_allclose(A[:, j], (out_p - out_m) / (2 * h), rtol=1e-5, atol=1e-9)
    assert A[1, 2] != pytest.approx(A0[1, 2], rel=0.05)  # the mass differs at t = 0.9 s


def test_jacobian_entries_at_origin_are_table1_coefficients():
    plant = plant_from_name("nominal")
    A, B = jacobians(plant, OperatingPoint())
    p = PAPER
    c = 4 * p.bulk_modulus / p.total_volume
    assert A[1, 0] == pytest.approx(-p.true_stiffness / p.mass, rel=1e-14)
    assert A[1, 1] == pytest.approx(-p.damping / p.mass, rel=1e-14)
    assert A[1, 2] == pytest.approx(p.piston_area / p.mass, rel=1e-14)
    assert A[2, 1] == pytest.approx(-c * p.piston_area, rel=1e-14)
    assert A[2, 2] == pytest.approx(-c * p.leakage, rel=1e-14)  # K_c = 0 at null
    assert B[2, 0] == pytest.approx(c * p.valve_gain * math.sqrt(p.pressure_difference), rel=1e-14)


def test_bad_operating_point_named():
    plant = plant_from_name("nominal")
    with pytest.raises(ValueError, match="xi3"):
        jacobians(plant, (0.0, 0.0, 1.1 * PD, 0.0))
    with pytest.raises(ValueError, match="OperatingPoint.u"):
        OperatingPoint(u=math.nan)
    with pytest.raises(ValueError, match="4 entries"):
        jacobians(plant, (0.0, 0.0))


@pytest.mark.parametrize("load", ["nominal", "vibrator-ground"])
def test_equilibrium_zeroes_the_rhs(load):
    plant = plant_from_name(load)  # d = 0.1 m/s: rest needs xi2 = -d
    for pos in (0.0, 0.05, -0.1):
        op = equilibrium(plant, pos)
        f = plant.rhs(0.0, op.state, op.u)
        assert abs(f[0]) < 1e-15 and abs(f[1]) < 1e-6 and abs(f[2]) < 1e-2
        assert op.xi1 == pos and op.xi2 == pytest.approx(-0.1)


ct = pytest.importorskip("control")


def test_table1_natural_frequency_and_damping_within_one_percent_of_merritt():
    from ehss.analysis import linearize

    plant = Plant(params=PAPER, load=plant_from_name("nominal").load,
                  disturbance=Disturbance.zero())  # fmt: skip
    lin = linearize(plant, equilibrium(plant, 0.0))
    modes = lin.modes()
    omega_h = hydraulic_natural_frequency(plant)
    # the formula with Table 1 numbers, written out
    assert omega_h == pytest.approx(math.sqrt(4 * 2.2e9 * 1.5e-3**2 / (1e-3 * 70.0)), rel=1e-14)
    assert modes["omega"] == pytest.approx(omega_h, rel=0.01)
    # from the characteristic polynomial: omega^2 ~ omega_h^2 (1 + K/K_h + B_p K_ce / S^2),
    # the terms Merritt's formula neglects (load spring, damping x flow-pressure coefficient)
    kh = 4 * 2.2e9 * 1.5e-3**2 / 1e-3
    corr = 1 + 15000.0 / kh + 590.0 * 4.1816e-12 / 1.5e-3**2
    assert modes["omega"] == pytest.approx(omega_h * math.sqrt(corr), rel=1e-5)
    # damping: K_ce = alpha at null (critically centred valve), B_p = b0
    zeta_h = hydraulic_damping(plant, PAPER.leakage, PAPER.damping)
    assert lin.flow_pressure_coefficient == pytest.approx(PAPER.leakage, rel=1e-12)
    assert modes["zeta"] == pytest.approx(zeta_h, rel=0.01)
    assert 0.03 < zeta_h < 0.06  # leakage-dominated, lightly damped


def test_statespace_and_transfer_function_agree():
    from ehss.analysis import linearize

    plant = plant_from_name("vibrator-ground")
    lin = linearize(plant, (0.01, 0.05, 2e6, 1e-3))
    w = np.logspace(-1, 4, 30)
    g_np = lin.frequency_response(w)
    g_tf = np.array([complex(lin.tf(1j * wi)) for wi in w])
    g_ss = np.array([complex(lin.ss(1j * wi)) for wi in w])
    np.testing.assert_allclose(g_tf, g_np, rtol=1e-10)
    np.testing.assert_allclose(g_ss, g_np, rtol=1e-10)
    # integrating at low frequency: |G| ~ K_q / (S w) below omega_h when the spring is small
    lo = 0.5
    kq = lin.flow_gain
    assert abs(lin.frequency_response(lo)[0]) * lo == pytest.approx(
        kq / PAPER.piston_area, rel=0.05
    )
    assert np.allclose(lin.drift, plant.rhs(0.0, (0.01, 0.05, 2e6), 1e-3))


def test_iosystem_matches_compiled_rhs_and_simulates():
    from ehss.analysis import plant_iosystem

    plant = plant_from_name("vibrator-ground")
    sys = plant_iosystem(plant)
    x = np.array([0.01, 0.02, 1e6])
    np.testing.assert_array_equal(sys.dynamics(0.3, x, np.array([1e-3])), plant.rhs(0.3, x, 1e-3))
    t = np.linspace(0.0, 0.05, 51)
    tol = {"rtol": 1e-9, "atol": [1e-12, 1e-10, 1e-3]}
    resp = ct.input_output_response(
        sys, t, 1e-4 * np.sin(100 * t), [0.0, 0.0, 0.0], solve_ivp_method="Radau",
        solve_ivp_kwargs=tol,
    )  # fmt: skip
    assert resp.outputs.shape == (51,)
    from scipy.integrate import solve_ivp

    # python-control interpolates the input linearly between the time points
    def u_of(tt):
        return np.interp(tt, t, 1e-4 * np.sin(100 * t))

    ref = solve_ivp(lambda tt, xx: plant.rhs(tt, xx, u_of(tt)), (0.0, 0.05),
                    [0.0, 0.0, 0.0], method="Radau", t_eval=t, **tol)  # fmt: skip
    np.testing.assert_allclose(resp.outputs, ref.y[0], rtol=0, atol=1e-8)
    assert resp.outputs[-1] > 0.004  # the 0.1 m/s disturbance moves the rod ~5 mm in 50 ms
