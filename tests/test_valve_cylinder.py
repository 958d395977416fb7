"""The valve-cylinder model against closed forms, balances and the paper's model.

See docs/plants.md for the equations. Trajectories are integrated by scipy's Radau at
tight tolerances on the compiled right-hand side (the model's own numbers, not a copy).
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from ehss.plant import EHSSParams, Plant, nominal_load, plant_rhs
from ehss.plants import load_plant_file
from ehss.plants.valve_cylinder import (
    Cylinder,
    EndStops,
    Fluid,
    Friction,
    Load,
    Valve,
    ValveCylinder,
    vc_flows,
    vc_power,
    vc_rhs,
)

ROOT = Path(__file__).resolve().parents[1]
PLANTS = ROOT / "examples" / "plants"


def rhs_of(plant: ValveCylinder, current):
    """f(t, y) of the compiled model under the current ``current(t)`` [A]."""
    p = plant.to_vector()
    f = np.empty(16)

    def rhs(t, y):
        out = np.empty_like(y)
        vc_rhs(t, y, float(current(t)), p, f, out)
        return out

    return rhs


def bare(**kw) -> ValveCylinder:
    """A lossless axis: no friction, no leakage, no spool, constant bulk modulus, no stops."""
    base = dict(
        cylinder=Cylinder(stroke=2.0),
        valve=Valve(laminar_pressure=0.0),
        fluid=Fluid(air_fraction=0.0),
        friction=Friction(),
        end_stops=EndStops(enabled=False),
        load=Load(mass=200.0),
    )
    base.update(kw)
    return ValveCylinder(**base)


def jacobian(fun, y, eps=1e-7):
    n = y.size
    J = np.empty((n, n))
    for j in range(n):
        h = eps * max(abs(y[j]), 1.0)
        yp, ym = y.copy(), y.copy()
        yp[j] += h
        ym[j] -= h
        J[:, j] = (fun(0.0, yp) - fun(0.0, ym)) / (2 * h)
    return J


@pytest.mark.parametrize("x", [0.05, 0.5, 1.0, 1.7])
def test_natural_frequency_matches_the_closed_form(x):
    plant = bare(initial_position=x)
    y = plant.initial_state()
    J = jacobian(rhs_of(plant, lambda t: 0.0), y)
    lam = np.linalg.eigvals(J)
    w_num = np.max(np.abs(lam.imag))
    c, b, m = plant.cylinder, plant.fluid.bulk_modulus, plant.load.mass
    w_closed = math.sqrt(b / m * (c.area_a**2 / c.volume_a(x) + c.area_b**2 / c.volume_b(x)))
    assert abs(w_num / w_closed - 1) < 1e-3
    assert abs(float(plant.natural_frequency(x)) / w_closed - 1) < 1e-12


def test_lowest_natural_frequency_over_the_stroke():
    plant = load_plant_file(PLANTS / "industrial_axis.toml")
    ch = plant.characteristics()
    x = np.linspace(0.0, plant.cylinder.stroke, 20001)
    f = plant.natural_frequency(x) / (2 * np.pi)
    assert ch["natural_frequency_min_hz"] <= f.min() + 1e-9
    assert abs(x[np.argmin(f)] - ch["natural_frequency_min_position_m"]) < 1e-3
    assert ch["natural_frequency_min_hz"] < ch["natural_frequency_mid_stroke_hz"]


def steady_speed(plant, current, t_end=0.5):
    y0 = plant.initial_state()
    sol = solve_ivp(rhs_of(plant, lambda t: current), (0.0, t_end), y0, method="Radau",
                    rtol=1e-10, atol=1e-12 * np.maximum(np.abs(y0), 1.0))  # fmt: skip
    assert sol.success
    return sol.y[1, -1], sol.y[:, -1]


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_steady_speeds_follow_the_orifice_equations(sign):
    plant = bare(tank_pressure=2e5, initial_position=0.05 if sign > 0 else 1.95)
    v, _ = steady_speed(plant, sign * plant.valve.rated_current, t_end=1.2)
    ch = plant.characteristics()
    key = "extend_speed_no_load_m_per_s" if sign > 0 else "retract_speed_no_load_m_per_s"
    assert abs(v - sign * ch[key]) < 1e-6 * ch[key]


def test_steady_speed_with_viscous_friction_and_half_current():
    plant = bare(friction=Friction(viscous=2e4), initial_position=0.05)
    c, kv = plant.cylinder, plant.valve.land_coefficient * 0.5  # half the rated current
    aa, ab, ps, pt = c.area_a, c.area_b, plant.supply_pressure, plant.tank_pressure

    def residual(v):  # force balance with both orifice drops set by the flows
        pa = ps - (aa * v / kv) ** 2
        pb = pt + (ab * v / kv) ** 2
        return aa * pa - ab * pb - 2e4 * v

    v_expected = brentq(residual, 1e-6, 2.0)
    v, _ = steady_speed(plant, 0.5 * plant.valve.rated_current, t_end=1.2)
    assert abs(v / v_expected - 1) < 1e-6


def test_force_balance_at_rest():
    load = Load(mass=200.0, spring=2e5, spring_position=0.2, external_force=-3e3)
    plant = bare(load=load, friction=Friction(viscous=5e3), initial_position=0.9)
    # a state that is not at rest: it rings, then settles with the valve closed
    y0 = plant.initial_state()
    y0[2] += 20e5
    sol = solve_ivp(rhs_of(plant, lambda t: 0.0), (0.0, 3.0), y0, method="Radau",
                    rtol=1e-10, atol=1e-12 * np.maximum(np.abs(y0), 1.0))  # fmt: skip
    x, v, pa, pb = sol.y[:4, -1]
    c = plant.cylinder
    f_load = load.spring * (x - load.spring_position) - load.external_force
    assert abs(v) < 1e-9
    assert abs(pa * c.area_a - pb * c.area_b - f_load) < 1e-6 * abs(pa * c.area_a)
    # the rest state the model starts from is an equilibrium
    out = rhs_of(plant, lambda t: 0.0)(0.0, plant.initial_state())
    assert np.all(np.abs(out[:4]) < 1e-9 * np.array([1.0, 1.0, 1e7, 1e7]))


@pytest.mark.parametrize("spool", ["first-order", "second-order"])
def test_spool_gain_and_phase_at_its_stated_frequency(spool):
    plant = bare(valve=Valve(spool=spool, bandwidth_hz=80.0, damping=0.6))
    y = plant.initial_state()
    fun = rhs_of(plant, lambda t: 0.0)
    J = jacobian(fun, y)
    ns = 1 if spool == "first-order" else 2
    A = J[4 : 4 + ns, 4 : 4 + ns]
    # the input column: rate per unit command (current / rated current)
    du = 1e-3 * plant.valve.rated_current
    Bc = (rhs_of(plant, lambda t: du)(0.0, y) - fun(0.0, y))[4 : 4 + ns] / 1e-3
    w = 2 * math.pi * 80.0
    H = np.linalg.solve(1j * w * np.eye(ns) - A, Bc)[0]
    if spool == "first-order":
        assert abs(abs(H) - 1 / math.sqrt(2)) < 1e-6
        assert abs(math.degrees(np.angle(H)) + 45.0) < 1e-4
    else:
        assert abs(abs(H) - 1 / (2 * 0.6)) < 1e-6
        assert abs(math.degrees(np.angle(H)) + 90.0) < 1e-4


def test_step_time_conversion_is_its_inverse():
    f = Valve.from_step_time(0.0065, "second-order", 0.7)
    plant = bare(valve=Valve(spool="second-order", bandwidth_hz=f, damping=0.7))
    y0 = plant.initial_state()
    sol = solve_ivp(rhs_of(plant, lambda t: plant.valve.rated_current * 0.01), (0, 0.02), y0,
                    method="Radau", rtol=1e-10, atol=1e-14, dense_output=True)  # fmt: skip
    t90 = brentq(lambda t: sol.sol(t)[4] - 0.9 * 0.01, 1e-5, 0.0065 * 1.5)
    assert abs(t90 - 0.0065) < 1e-6


def test_energy_balance_along_a_run():
    """Hydraulic power in = losses + friction + kinetic + spring/stop/external + compression.

    Integrated along a run that uses every part (leakage, air, Stribeck friction, a spring,
    an external force, the second-order spool, an end stop hit)."""
    plant = ValveCylinder(
        cylinder=Cylinder(stroke=0.3, cross_port_leakage=1e-13, external_leakage_a=1e-14,
                          external_leakage_b=1e-14),  # fmt: skip
        valve=Valve(spool="second-order", bandwidth_hz=100.0, leakage_flow=1e-5, overlap=-0.01),
        fluid=Fluid(air_fraction=0.01),
        friction=Friction(viscous=1500.0, coulomb=200.0, stribeck_force=300.0),
        load=Load(mass=150.0, spring=1e4, external_force=-500.0),
        initial_position=0.1,
    )
    p = plant.to_vector()
    f = np.empty(16)
    pw = np.empty(6)
    u = lambda t: plant.valve.rated_current * (0.6 if t < 0.35 else -0.3)  # noqa: E731
    n = plant.n_states

    def rhs(t, y):
        out = np.empty(n + 5)
        vc_rhs(t, y[:n], u(t), p, f, out[:n])
        vc_power(y[:n], u(t), p, f, pw)
        out[n:] = pw[[0, 1, 2, 4, 5]]
        return out

    y0 = np.concatenate([plant.initial_state(), np.zeros(5)])
    scale = np.concatenate([np.maximum(np.abs(y0[:n]), [1e-3, 1e-3, 1e5, 1e5, 1e-3, 1.0]),
                            np.full(5, 1e-3)])  # fmt: skip
    sol = solve_ivp(rhs, (0.0, 0.7), y0, method="Radau", rtol=1e-11, atol=1e-11 * scale,
                    max_step=1e-3)  # fmt: skip
    assert sol.success
    x = sol.y[0]
    assert x.max() > plant.cylinder.stroke  # the run reached the end stop
    e_in, e_loss, e_fric, e_spring, e_comp = sol.y[n:, -1]
    m = plant.load.mass
    e_kin = 0.5 * m * (sol.y[1, -1] ** 2 - sol.y[1, 0] ** 2)
    closure = e_in - (e_loss + e_fric + e_kin + e_spring + e_comp)
    assert e_in > 0 and e_loss > 0 and e_fric > 0
    assert abs(closure) < 1e-6 * e_in


def test_end_stops_hold_the_piston_inside_the_stroke():
    plant = bare(cylinder=Cylinder(stroke=0.2), end_stops=EndStops(stiffness=1e8, damping=1e5))
    y0 = plant.initial_state()
    for sign in (1.0, -1.0):
        sol = solve_ivp(rhs_of(plant, lambda t, s=sign: s * plant.valve.rated_current),
                        (0.0, 1.5), y0, method="Radau", rtol=1e-8, atol=1e-9)  # fmt: skip
        assert sol.success
        stall = plant.characteristics()["stall_force_extend_n"]
        margin = 1.5 * stall / plant.end_stops.stiffness
        assert sol.y[0].max() <= plant.cylinder.stroke + margin
        assert sol.y[0].min() >= -margin
        assert abs(sol.y[1, -1]) < 1e-6  # at rest against the stop


def test_pressures_stay_physical_under_an_overrunning_load():
    """A pulling load with the valve nearly closed: chamber B is pumped towards the relief
    pressure, chamber A towards the cavitation floor; neither crosses its limit."""
    load = Load(mass=500.0, external_force=8e4)  # pulls harder than the annulus can hold
    plant = bare(load=load, friction=Friction(viscous=1e3))
    y0 = plant.initial_state()
    sol = solve_ivp(rhs_of(plant, lambda t: 0.05 * plant.valve.rated_current), (0.0, 0.5), y0,
                    method="LSODA", rtol=1e-8, atol=1e-6)  # fmt: skip
    assert sol.success
    pv = plant.to_vector()
    relief = plant.supply_pressure
    assert sol.y[3].max() > relief  # the relief valve was reached ...
    assert sol.y[3].max() < 1.06 * relief  # ... and holds within its 5 % pressure override
    floor = plant.fluid.cavitation_pressure - 101_325.0
    assert sol.y[2].min() >= floor - 1.0
    assert pv is not None


def test_reduction_to_the_paper_model():
    """The paper plant written as a valve-cylinder (examples/plants/paper.toml, without
    leakage and laminar transition, which the two models write differently) follows the
    paper model's trajectory under the same current."""
    vc = load_plant_file(PLANTS / "paper.toml")
    vc = dataclasses.replace(
        vc,
        cylinder=dataclasses.replace(vc.cylinder, cross_port_leakage=0.0),
        valve=dataclasses.replace(vc.valve, laminar_pressure=0.0),
    )
    params = EHSSParams(leakage=0.0, laminar_pressure=0.0)
    paper = Plant(params=params, load=nominal_load(params))
    pp = paper.to_vector()
    u = lambda t: 2e-3 * math.sin(2 * math.pi * 2.0 * t) + 5e-4  # noqa: E731

    def paper_rhs(t, y):
        out = np.empty(3)
        plant_rhs(t, y, u(t), pp, out)
        return out

    t_eval = np.linspace(0.0, 1.0, 201)
    kw = dict(method="Radau", rtol=1e-11, t_eval=t_eval)
    a = solve_ivp(paper_rhs, (0, 1), np.zeros(3), atol=[1e-13, 1e-12, 1e-3], **kw)
    y0 = vc.initial_state()
    b = solve_ivp(rhs_of(vc, u), (0, 1), y0, atol=[1e-13, 1e-12, 1e-3, 1e-3], **kw)
    assert a.success and b.success
    assert np.max(np.abs(b.y[0] - a.y[0])) < 1e-8 * np.max(np.abs(a.y[0]))
    assert np.max(np.abs(b.y[1] - a.y[1])) < 1e-7 * np.max(np.abs(a.y[1]))
    p_load = b.y[2] - b.y[3]
    assert np.max(np.abs(p_load - a.y[2])) < 1e-7 * np.max(np.abs(a.y[2]))


def test_design_model_of_the_paper_plant_is_table_1():
    d = load_plant_file(PLANTS / "paper.toml").design_model()
    t1 = EHSSParams()
    for name in ("bulk_modulus", "total_volume", "piston_area", "mass", "damping", "valve_gain",
                 "leakage", "supply_pressure", "return_pressure"):  # fmt: skip
        assert getattr(d, name) == pytest.approx(getattr(t1, name), rel=1e-12), name


def test_rated_flow_conventions():
    per_land = Valve(rated_flow=6e-4, rated_pressure_drop=35e5, rating="per-land")
    whole = Valve(rated_flow=6e-4, rated_pressure_drop=70e5, rating="valve")
    assert per_land.land_coefficient == pytest.approx(whole.land_coefficient, rel=1e-15)
    assert per_land.flow(35e5) == pytest.approx(6e-4, rel=1e-15)


def test_flows_balance_between_supply_tank_and_chambers():
    plant = load_plant_file(PLANTS / "industrial_axis.toml")
    p = plant.to_vector()
    f = np.empty(16)
    rng = np.random.default_rng(3)
    for _ in range(50):
        y = plant.initial_state()
        y[1] = rng.uniform(-0.3, 0.3)
        y[2:4] = rng.uniform(0.0, plant.supply_pressure, 2)
        y[4] = rng.uniform(-1, 1)
        vc_flows(y, rng.uniform(-0.01, 0.01), p, f)
        assert f[2] - f[3] == pytest.approx(f[0] + f[1], abs=1e-18)


def test_entrained_air_lowers_the_bulk_modulus_at_low_pressure():
    fl = Fluid(bulk_modulus=1.6e9, air_fraction=0.01, polytropic_index=1.0)
    assert float(fl.effective_bulk_modulus(0.0)) < 0.05 * 1.6e9
    hi = float(fl.effective_bulk_modulus(300e5))
    assert 0.9 * 1.6e9 < hi < 1.6e9
    # isothermal air, no oil compliance: beta_e -> p_abs at the air-only limit
    assert float(Fluid(bulk_modulus=1e30, air_fraction=0.999999, polytropic_index=1.0)
                 .effective_bulk_modulus(0.0)) == pytest.approx(101_325.0, rel=1e-4)  # fmt: skip


@pytest.mark.parametrize(
    "table, match",
    [
        ({"cylinder": {"bore": 0.05, "rod": 0.05}}, "plant.cylinder.rod must be smaller"),
        ({"cylinder": {"stroke": 0.0}}, r"plant.cylinder.stroke must be in \(0"),
        ({"valve": {"rated_pressure_drop": -1.0}}, "plant.valve.rated_pressure_drop"),
        ({"cylinder": {"dead_volume_a": -1e-5}}, "plant.cylinder.dead_volume_a"),
        ({"fluid": {"air_fraction": 1.0}}, r"plant.fluid.air_fraction must be in \[0, 1\)"),
        ({"fluid": {"air_fraction": -0.1}}, "plant.fluid.air_fraction"),
        ({"valve": {"spool": "third-order"}}, "plant.valve.spool must be one of"),
        ({"cylinder": {"bore_mm": 63}}, "unknown key"),
    ],
)
def test_bad_parameters_are_named(table, match):
    with pytest.raises(ValueError, match=match):
        ValveCylinder.from_dict(table)


def test_cli_refuses_a_bad_plant_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[plant]\nmodel = "valve-cylinder"\n[plant.cylinder]\nbore = 0.05\nrod = 0.06\n')
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "ehss", "plant", str(bad), "--out",
                           str(out)], capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 2
    assert "plant.cylinder.rod must be smaller than the bore" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_cli_json_has_the_documented_keys(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ehss", "plant",
                           str(PLANTS / "industrial_axis.toml"), "--json", "--out",
                           str(tmp_path / "o")], capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout, parse_constant=lambda c: pytest.fail(f"non-strict {c}"))
    for key in ("natural_frequency_mid_stroke_hz", "natural_frequency_min_hz",
                "natural_frequency_min_position_m", "extend_speed_no_load_m_per_s",
                "retract_speed_no_load_m_per_s", "stall_force_extend_n"):  # fmt: skip
        assert isinstance(data[key], float), key
    saved = json.loads((tmp_path / "o" / "plant.json").read_text())
    assert saved == data
    import matplotlib.image as mpimg

    img = mpimg.imread(tmp_path / "o" / "natural_frequency.png")
    assert img.shape[0] > 200 and img.std() > 0.01
