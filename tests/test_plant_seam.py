"""The plant seam: the registry, the kernels' state layout, the valve-cylinder and the
paper plant with a spool in the closed loop (docs/plants.md, "The plant seam")."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from ehss.controllers import SlidingMode, controller_from_name
from ehss.controllers.adaptive_robust import AdaptiveRobust
from ehss.controllers.pid import PID
from ehss.objective import Objective
from ehss.plant import (
    P_MODEL,
    Disturbance,
    EHSSParams,
    Plant,
    Spool,
    nominal_load,
    plant_from_name,
)
from ehss.plants import load_plant_file
from ehss.plants.registry import REGISTRY, is_plant, plant_rates, plant_signals
from ehss.plants.valve_cylinder import ValveCylinder, vc_rhs
from ehss.simulate import Integrator, simulate, simulate_batch

ROOT = Path(__file__).resolve().parents[1]
AXIS = ROOT / "examples" / "plants" / "industrial_axis.toml"
PAPER_VC = ROOT / "examples" / "plants" / "paper.toml"
SHORT = Objective(t_final=1.0)


def axis(**changes) -> ValveCylinder:
    return dataclasses.replace(load_plant_file(AXIS), **changes)


def test_the_registry_names_every_model_once_with_its_code():
    assert list(REGISTRY) == ["paper", "valve-cylinder"]
    for code, cls in enumerate(REGISTRY.values()):
        assert cls.MODEL_CODE == code
    assert is_plant(plant_from_name("vibrator-ground")) and is_plant(axis())
    assert not is_plant(EHSSParams())
    with pytest.raises(ValueError, match="registered plant model .*paper, valve-cylinder"):
        simulate(EHSSParams(), PID(), "step:0.1")


def test_an_unknown_model_code_gives_nan_never_another_model():
    pp = plant_from_name("nominal").to_vector()
    pp[P_MODEL] = 7.0
    x = np.array([0.01, 0.02, 1e5])
    assert all(math.isnan(v) for v in plant_signals(0.0, x, pp))
    out = np.zeros(3)
    plant_rates(0.0, x, 0.0, 0.0, pp, out)
    assert np.isnan(out).all()


@pytest.mark.parametrize("spool", ["none", "first-order", "second-order"])
@pytest.mark.parametrize("friction", ["stribeck", "lugre"])
def test_the_kernel_layout_gives_the_models_own_rates(spool, friction):
    """At random states, the kernels' rates (measured block, controller states, then the
    tail) equal the standalone model's rates under the change of variables xi1 = x - x_start,
    xi3 = p_A - (A_B / A_A) p_B."""
    vc = axis(valve=dataclasses.replace(axis().valve, spool=spool),
              friction=dataclasses.replace(axis().friction, model=friction))  # fmt: skip
    rng = np.random.default_rng(3)
    p, pp = vc.to_vector(), vc.kernel_vector()
    alpha = vc.cylinder.area_b / vc.cylinder.area_a
    n, nz = vc.n_states, 2  # two controller states between the block and the tail
    for _ in range(20):
        y = np.array([rng.uniform(0.05, 0.45), rng.normal(0, 0.2), rng.uniform(2e6, 2e7),
                      rng.uniform(2e6, 2e7), *rng.uniform(-1, 1, n - 4) * [1.0, 50.0, 1e-5][
                          : n - 4]])  # fmt: skip
        if friction == "lugre":
            y[-1] = rng.uniform(-1e-5, 1e-5)
        u = rng.uniform(-0.01, 0.01)
        want = np.empty(n)
        vc_rhs(0.0, y, u, p, np.empty(16), want)
        x = np.concatenate([[y[0] - vc.x0, y[1], y[2] - alpha * y[3]], [7.0, 8.0], y[3:]])
        got = np.full(x.size, np.nan)
        acc = plant_signals(0.0, x, pp)[3]
        plant_rates(0.0, x, u, acc, pp, got)
        scale = np.abs(want) + 1e-300
        assert got[3] == 7.0 or np.isnan(got[3])  # controller slots untouched
        np.testing.assert_allclose(got[:2], want[:2], rtol=1e-12, atol=1e-12 * scale[:2].max())
        np.testing.assert_allclose(got[2], want[2] - alpha * want[3], rtol=1e-9,
                                   atol=1e-9 * scale[2:4].max())  # fmt: skip
        np.testing.assert_allclose(got[3 + nz :], want[3:], rtol=1e-12, atol=1e-12 * scale.max())


def test_signals_are_position_from_start_velocity_load_pressure_and_acceleration():
    vc = axis()
    x = np.concatenate([vc.initial_signals(), [0.0, vc.x0], vc.initial_tail()])
    y1, y2, y3, acc = plant_signals(0.0, x, vc.kernel_vector())
    assert (y1, y2) == (0.0, 0.0)
    pa, pb = vc.rest_pressures()
    assert y3 == pytest.approx(pa - vc.cylinder.area_b / vc.cylinder.area_a * pb, rel=1e-15)
    assert abs(acc) < 1e-9  # at rest: the chamber forces balance the (zero) load


def test_the_valve_cylinder_closed_loop_agrees_with_a_tight_reference():
    """PID on the industrial axis (single rod, spool, friction, air): SDIRK and BDF at the
    default tolerance against scipy's Radau at rtol 1e-10 on the same closed loop."""
    pid = PID(design=axis().design_params)
    ref = simulate(axis(), pid, "step:0.05", objective=SHORT,
                   integrator=Integrator(method="radau", rtol=1e-10))  # fmt: skip
    assert ref.success and ref.x.shape[1] == 3 + 2 + 3
    assert ref.state_labels[-3:] == ("p_b", "s", "s_dot")
    for method in ("sdirk", "bdf"):
        res = simulate(axis(), pid, "step:0.05", objective=SHORT,
                       integrator=Integrator(method=method, rtol=1e-8))  # fmt: skip
        assert res.success
        assert np.max(np.abs(res.x[:, 0] - ref.x[:, 0])) < 1e-6 * 0.05
        assert res.objective == pytest.approx(ref.objective, rel=1e-5)
    # the estimates are the controller's states only, not the plant's tail
    assert ref.estimates.shape[1] == 2


def test_the_paper_plant_as_a_valve_cylinder_follows_the_paper_model_in_closed_loop():
    """examples/plants/paper.toml without leakage (the two models write it differently)
    under PID: the same trajectory as the paper model with the nominal load, d = 0."""
    vc = load_plant_file(PAPER_VC)
    vc = dataclasses.replace(vc, cylinder=dataclasses.replace(vc.cylinder, cross_port_leakage=0.0))
    params = EHSSParams(leakage=0.0)
    paper = Plant(params=params, load=nominal_load(params), disturbance=Disturbance(offset=0.0))
    pid = PID(design=params)
    integ = Integrator(method="radau", rtol=1e-10)
    # a step small enough that the current stays below the valve's rated current (the
    # valve-cylinder's spool opening saturates there; the paper's valve does not)
    a = simulate(paper, pid, "step:0.02", objective=SHORT, integrator=integ)
    b = simulate(vc, pid, "step:0.02", objective=SHORT, integrator=integ)
    assert a.success and b.success and np.max(np.abs(a.u)) < vc.valve.rated_current
    assert np.max(np.abs(b.x[:, 0] - a.x[:, 0])) < 1e-7 * 0.02
    assert np.max(np.abs(b.x[:, 2] - a.x[:, 2])) < 1e-6 * np.max(np.abs(a.x[:, 2]))
    assert b.objective == pytest.approx(a.objective, rel=1e-7)


def _spool_gap(plant, ctrl, bandwidths, integrator=None):
    """Relative Obj difference and max position difference [m] against no spool, per
    bandwidth [Hz] (a digital loop gets RK4 substeps of at most 0.5 / omega)."""
    integ = integrator or Integrator()
    a = simulate(plant, ctrl, "step:0.2", objective=SHORT, integrator=integ)
    assert a.success
    out = []
    for bw in bandwidths:
        sub = {}
        if ctrl.sample_period:
            sub["zoh_substeps"] = max(1, math.ceil(ctrl.sample_period * 2 * math.pi * bw / 0.5))
        b = simulate(plant.replace(spool=Spool(bandwidth_hz=bw)), ctrl, "step:0.2",
                     objective=SHORT, integrator=dataclasses.replace(integ, **sub))  # fmt: skip
        assert b.success and b.x.shape[1] == a.x.shape[1] + 2
        out.append((abs(b.objective / a.objective - 1), np.max(np.abs(b.x[:, 0] - a.x[:, 0])), b))
    return out


@pytest.mark.parametrize("ctrl", [PID(), AdaptiveRobust(), SlidingMode(sample_period=1e-4)],
                         ids=["pid", "arc", "smc-digital"])  # fmt: skip
def test_a_fast_spool_converges_to_no_spool(ctrl):
    """The spool's lag is 2 zeta / omega: from 10 kHz to 100 kHz the run converges to the run
    without a spool (Obj and position first order in the lag, within 1e-3 at 100 kHz, where
    the lag is 2 us); the spool position follows the applied current."""
    plant = plant_from_name("vibrator-ground")
    integ = Integrator(rtol=1e-9) if ctrl.sample_period is None else Integrator()
    (d1, x1, _), (d2, x2, _), (d3, x3, fast) = _spool_gap(plant, ctrl, (1e4, 3e4, 1e5), integ)
    assert d2 < d1 / 2 and d3 < d2 / 2 and d3 < 5e-3
    assert x2 < x1 / 2 and x3 < x2 / 2 and x3 < 2e-3
    assert np.max(np.abs(fast.x[1:, -2] - fast.u[1:])) < 0.02 * np.max(np.abs(fast.u))


def test_the_spool_rates_are_the_second_order_law():
    sp = Spool(bandwidth_hz=80.0, damping=0.6)
    plant = plant_from_name("nominal").replace(spool=sp)
    pp = plant.kernel_vector()
    x = np.array([0.01, 0.02, 1e6, 3e-3, 4.0])  # no controller states: block, then u_v, u_v'
    out = np.empty(5)
    acc = plant_signals(0.0, x, pp)[3]
    plant_rates(0.0, x, 5e-3, acc, pp, out)
    w = 2 * math.pi * 80.0
    assert out[3] == 4.0
    assert out[4] == pytest.approx(w * w * (5e-3 - 3e-3) - 2 * 0.6 * w * 4.0, rel=1e-14)
    # the flow follows u_v, not u: the same state with u = u_v has the same pressure rate
    again = np.empty(5)
    plant_rates(0.0, x, 3e-3, acc, pp, again)
    assert again[2] == out[2]
    with pytest.raises(ValueError, match="bandwidth_hz must be a finite positive"):
        Spool(bandwidth_hz=0.0)


def test_a_batch_over_valve_cylinder_scenarios_equals_single_runs():
    """simulate_batch over plants that differ in a nested field (the load mass) gives the
    single runs' objectives bit for bit (the batch and simulate share the kernels)."""
    from ehss.uncertainty.space import apply

    base = axis()
    plants = [apply(base, {"load.mass": m}) for m in (150.0, 200.0, 260.0)]
    pid = PID(design=base.design_params)
    b = simulate_batch(base, pid, "step:0.05", pid.gains.to_vector()[None, :], plants=plants,
                       objective=SHORT)  # fmt: skip
    for i, p in enumerate(plants):
        r = simulate(p, pid, "step:0.05", objective=SHORT)
        assert b.success[i] and r.objective == b.objective[i]
    assert len(set(b.objective)) == 3


def test_problem_files_describe_a_valve_cylinder_and_a_spool(tmp_path):
    from ehss.tuning import load_problem, problem_from_dict

    p = load_problem(ROOT / "examples" / "industrial_axis_pid.toml")
    assert p.plant.model == "valve-cylinder" and p.plant.valve.spool == "second-order"
    # the controller's design model is the axis's reduction (docs/plants.md)
    assert p.controller.design == p.plant.design_params
    again = problem_from_dict(p.to_dict(), source="round trip")
    assert again.plant == p.plant and again.to_dict() == p.to_dict()
    d = p.to_dict()
    d["disturbance"] = {"offset": 0.1}
    with pytest.raises(ValueError, match="valve-cylinder model has no velocity disturbance"):
        problem_from_dict(d, source="x")
    d = p.to_dict()
    d["plant"]["cylinder"]["rod"] = 0.07
    with pytest.raises(ValueError, match=r"plant: plant.cylinder.rod must be smaller than the "
                                         r"bore 0.063 m, got 0.07"):  # fmt: skip
        problem_from_dict(d, source="x")
    t2 = load_problem(ROOT / "examples" / "table2.toml").to_dict()
    t2["plant"]["spool"] = {"bandwidth_hz": 150.0}
    sp = problem_from_dict(t2, source="spool")
    assert sp.plant.spool == Spool(bandwidth_hz=150.0, damping=0.7)
    assert problem_from_dict(sp.to_dict(), source="again").plant == sp.plant
    t2["plant"]["spool"] = {"bandwidth_hz": -1.0}
    with pytest.raises(ValueError, match=r"plant.spool: Spool.bandwidth_hz must be a finite "
                                         r"positive number \[Hz\], got -1.0"):  # fmt: skip
        problem_from_dict(t2, source="spool")


@pytest.mark.parametrize("name, err", [("adaptive-backstepping", 1e-6), ("backstepping", 1e-5),
                                       ("pid", 5e-3), ("adaptive-robust", 1e-2)])
def test_controllers_designed_on_the_reduction_track_the_full_axis(name, err):
    """Each law on its design model (docs/plants.md, "Design model") runs on the full
    single-rod axis (air, friction, valve saturation; no spool) and ends a 20 mm step within
    ``err`` [m] after 1 s: the backstepping laws, which invert the model, to a micrometre."""
    vc = axis(valve=dataclasses.replace(axis().valve, spool="none"))
    c = dataclasses.replace(controller_from_name(name), design=vc.design_params)
    res = simulate(vc, c, "step:0.02", objective=SHORT)
    assert res.success and res.settings["plant"] == "valve-cylinder"
    assert abs(res.x[-1, 0] - 0.02) < err


def test_model_jacobians_through_the_seam_match_the_analytic_and_closed_forms():
    """Central differences through the compiled dispatch: the paper model's analytic
    Jacobians (ehss.analysis.jacobians), the spool's eigenvalues -zeta w +- j w sqrt(1 -
    zeta^2), and the axis's hydraulic natural frequency against the closed form
    omega^2 = (beta_A A_A^2 / V_A + beta_B A_B^2 / V_B) / m (docs/plants.md)."""
    from ehss.analysis import jacobians, model_jacobians

    paper = plant_from_name("vibrator-ground")
    for point in ((0.0, 0.0, 0.0, 0.0), (0.1, 0.05, 3e6, 2e-3), (-0.05, -0.2, -8e6, -4e-3)):
        A, B = model_jacobians(paper, point[:3], point[3])
        A0, B0 = jacobians(paper, point)
        # each column to 1e-7 of its largest entry (the entries span 20 decades)
        assert np.all(np.abs(A - A0) <= 1e-7 * np.abs(A0).max(axis=0)), (A, A0)
        np.testing.assert_allclose(B, B0, rtol=1e-7, atol=1e-12)
    sp = paper.replace(spool=Spool(bandwidth_hz=150.0, damping=0.4))
    A, _ = model_jacobians(sp, [0.0, 0.0, 0.0, 1e-3, 0.0], 1e-3)
    w = 2 * math.pi * 150.0
    eig = np.sort_complex(np.linalg.eigvals(A[3:, 3:]))
    wd = w * math.sqrt(1 - 0.16)
    np.testing.assert_allclose(eig, [-0.4 * w - 1j * wd, -0.4 * w + 1j * wd], rtol=1e-8)
    smooth = dataclasses.replace(axis().friction, coulomb=0.0, stribeck_force=0.0)
    vc = axis(valve=dataclasses.replace(axis().valve, spool="none"), friction=smooth)
    A, _ = model_jacobians(vc, np.concatenate([vc.initial_signals(), vc.initial_tail()]), 0.0)
    pair = max(np.linalg.eigvals(A), key=lambda z: z.imag)
    assert abs(pair) == pytest.approx(float(vc.natural_frequency(vc.x0)), rel=1e-3)
    with pytest.raises(ValueError, match="state must hold the model's 4 states"):
        model_jacobians(vc, [0.0, 0.0, 0.0], 0.0)


def test_robust_tuning_over_valve_cylinder_fields_by_path(tmp_path):
    """`ehss tune` with an [uncertainty] table over nested fields of the axis (load.mass,
    fluid.air_fraction): every scenario is a valid axis, the units come from the model's
    dataclasses, and the best cost is the mean over the scenarios' costs."""
    import json

    from ehss.cli import main
    from ehss.tuning import load_problem
    from ehss.uncertainty.space import unit_of

    text = (ROOT / "examples" / "industrial_axis_pid.toml").read_text()
    text = text.replace("colony = 20", "colony = 4").replace("max_cycles = 20", "max_cycles = 1")
    text = text.replace("t_final = 2.0", "t_final = 0.5")
    text += ('\n[uncertainty]\nsampler = "lhs"\nn = 4\nseed = 1\n'
             '[uncertainty.aggregate]\nkind = "mean"\n'
             '[[uncertainty.parameter]]\nname = "load.mass"\ndistribution = "uniform"\n'
             'relative = 0.3\n'
             '[[uncertainty.parameter]]\nname = "fluid.air_fraction"\ndistribution = "uniform"\n'
             'low = 0.0\nhigh = 0.02\n'
             '[uncertainty.out_of_sample]\nseed = 2\nn = 4\n')  # fmt: skip
    path = tmp_path / "axis_robust.toml"
    path.write_text(text)
    p = load_problem(path)
    assert [unit_of(p.plant, q) for q in ("load.mass", "fluid.air_fraction")] == ["kg", "1"]
    plants = p.uncertainty.sample().plants(p.plant)
    masses = sorted(q.load.mass for q in plants)
    assert len(plants) == 4 and 140.0 <= masses[0] < masses[-1] <= 260.0
    assert main(["tune", str(path), "--out", str(tmp_path / "out")]) == 0
    best = json.loads((tmp_path / "out" / "best.json").read_text())
    from ehss.tuning.robust import RobustObjective

    x = [best["gains"][n] for n in p.names]
    costs = RobustObjective(p, plants).scenario_costs(np.array([x]))[0]
    assert best["objective"] == pytest.approx(float(np.mean(costs)), rel=1e-12)
    assert best["out_of_sample"]["tuned"]


def test_identify_recovers_valve_cylinder_fields_from_a_record(tmp_path):
    """A noise-free record of the axis (load mass 250 kg, oil bulk modulus 1.3 GPa) under a
    stepped current; fitting load.mass and fluid.bulk_modulus from a base of 200 kg and
    1.6 GPa recovers both to 1e-4, and the CLI takes the plant from its file."""
    from ehss.analysis.identify import Record, identify, simulate_open_loop
    from ehss.uncertainty.space import apply

    base = axis(friction=dataclasses.replace(axis().friction, coulomb=0.0, stribeck_force=0.0),
                initial_position=0.2)  # fmt: skip
    truth = apply(base, {"load.mass": 250.0, "fluid.bulk_modulus": 1.3e9})
    t = np.arange(0.0, 0.6, 1e-3)
    u = np.where(t < 0.05, 0.0, np.where(t < 0.3, 2e-3, -1.5e-3))
    x0 = np.concatenate([truth.initial_signals(), truth.initial_tail()])
    X = simulate_open_loop(truth, t, u, x0)
    assert np.isfinite(X).all() and 0.01 < np.ptp(X[:, 0]) < 0.2  # it moved, inside the stroke
    rec = Record(t=t, u=u, x=X[:, 0] + 0.2, p=X[:, 2], source="synthetic")
    res = identify(rec, ["load.mass", "fluid.bulk_modulus"], plant=base, n_sources=6,
                   max_cycles=4, rng=1)  # fmt: skip
    assert res.values == pytest.approx([250.0, 1.3e9], rel=1e-4)
    assert res.units == ["kg", "Pa"]
    # the CLI: the same fit from the plant file (a problem file's [plant] table)
    import csv

    from ehss.cli import main

    path = tmp_path / "rec.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "u_A", "x_m", "p_Pa"])
        for row in zip(t, u, X[:, 0] + 0.2, X[:, 2], strict=True):
            w.writerow([f"{v:.17g}" for v in row])
    plant_file = tmp_path / "axis.toml"
    # the axis with the record's oil: only the mass is left to fit
    text = (AXIS.read_text().replace("coulomb = 200.0", "coulomb = 0.0")
            .replace("stribeck_force = 300.0", "stribeck_force = 0.0")
            .replace("bulk_modulus = 1.6e9", "bulk_modulus = 1.3e9"))  # fmt: skip
    plant_file.write_text(text)
    code = main(["identify", str(path), "--params", "load.mass", "--plant-file",
                 str(plant_file), "--sources", "4", "--cycles", "3", "--out",
                 str(tmp_path / "fit")])  # fmt: skip
    fit = __import__("json").loads((tmp_path / "fit" / "fit.json").read_text())
    assert code == 0 and fit["success"]
    assert fit["parameters"]["load.mass"]["value"] == pytest.approx(250.0, rel=1e-4)
    assert fit["parameters"]["load.mass"]["unit"] == "kg"
    with pytest.raises(ValueError, match="unknown uncertain parameter 'load.mas'"):
        identify(rec, ["load.mas"], plant=base)


def test_every_shipped_example_loads():
    """Each problem file under examples/ is a valid problem, each plant file a valid plant."""
    from ehss.tuning import load_problem
    from ehss.tuning.pareto import is_pareto_file, load_pareto_problem
    from ehss.uncertainty import load_uncertainty

    files = sorted((ROOT / "examples").glob("*.toml"))
    plants = sorted((ROOT / "examples" / "plants").glob("*.toml"))
    assert len(files) >= 7 and len(plants) >= 2
    for path in files:
        if path.name == "uncertainty.toml":  # an [uncertainty] table for ehss robustness
            assert load_uncertainty(path, plant_from_name("vibrator-ground")).n > 0
            continue
        if path.name == "robust_tuning_paper_budget.toml":  # overrides for ehss reproduce
            from ehss.experiments.registry import load_config, resolve

            assert resolve("robust-tuning", config=load_config(path)).max_cycles == 100
            continue
        p = load_pareto_problem(path).base if is_pareto_file(path) else load_problem(path)
        assert is_plant(p.plant), path
    digital = load_problem(ROOT / "examples" / "robust_digital.toml")
    assert digital.controller.sample_period == 1e-4 and not digital.plant.sensors.ideal
    for path in plants:
        assert load_plant_file(path).model == "valve-cylinder"


def test_a_batch_refuses_plants_of_different_state_sizes():
    plant = plant_from_name("vibrator-ground")
    pid = PID()
    with pytest.raises(ValueError, match="plants of one batch must be one model"):
        simulate_batch(plant, pid, "step:0.1", pid.gains.to_vector()[None, :],
                       plants=[plant, plant.replace(spool=Spool(200.0))],
                       objective=SHORT)  # fmt: skip
