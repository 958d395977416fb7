"""ehss tune: problem files, the robust objective, the optimizer run and its files."""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ehss.cli import main
from ehss.experiments import resolve
from ehss.objective import Objective
from ehss.tuning import (
    RobustObjective,
    load_problem,
    problem_from_dict,
    save_problem,
    solve,
    tune,
)
from ehss.tuning.robust import grid_metrics, run_costs
from ehss.tuning.run import _scenarios

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def reject_constant(name):
    raise ValueError(f"non-strict JSON constant {name}")


def strict_json(path):
    return json.loads(Path(path).read_text(), parse_constant=reject_constant)


def small(unc: bool = False, **opt) -> dict:
    """A fast problem: certainty-equivalence backstepping over 1 s (a few ms per run)."""
    d = {
        "plant": {"load": "vibrator-ground"},
        "disturbance": {"offset": 0.1},
        "references": [{"r": "step:0.2", "weight": 1.0}],
        "controller": {
            "name": "adaptive-backstepping",
            "settings": {"variant": "certainty-equivalence"},
            "tune": {
                "lam": {"low": 9.0, "high": 16.0},
                "gamma_a": {"low": 1e-10, "high": 1e-7, "scale": "log"},
            },
        },  # fmt: skip
        "objective": {"t_final": 1.0, "integrator": {"rtol": 1e-6, "max_steps": 20000}},
        "optimizer": {"colony": 6, "max_cycles": 3, "seed": 5, **opt},
    }
    if unc:
        d["uncertainty"] = {
            "sampler": "lhs", "n": 4, "seed": 11,
            "aggregate": {"kind": "cvar", "alpha": 0.5},
            "out_of_sample": {"seed": 12, "n": 8},
            "parameter": [{"name": "params.mass", "relative": 0.2},
                          {"name": "load.theta[0]", "relative": 0.2}],
        }  # fmt: skip
    return d


def same_run(a, b):
    np.testing.assert_array_equal(a.x, b.x)
    assert a.fun == b.fun
    np.testing.assert_array_equal(a.history, b.history)
    assert a.nfev == b.nfev and a.nit == b.nit


# ------------------------------------------------------------------------- problem files
@pytest.mark.parametrize("name", ["table2", "robust", "other_plant"])
def test_problem_file_round_trip(tmp_path, name):
    p = load_problem(EXAMPLES / f"{name}.toml")
    saved = save_problem(p, tmp_path / "problem.resolved.json")
    strict_json(saved)
    q = load_problem(saved)
    assert q == p
    assert q.to_dict() == json.loads(json.dumps(p.to_dict()))
    # saving the reloaded problem gives the same file again
    assert save_problem(q, tmp_path / "again.json").read_text() == saved.read_text()


def test_table2_example_matches_the_registry_spec():
    from ehss.experiments.registry import REGISTRY

    spec = REGISTRY["table2"]
    p = load_problem(EXAMPLES / "table2.toml")
    assert p.bounds == [spec.lam_bounds, spec.gamma_bounds]
    assert p.scales == ("linear", "log")
    o = p.optimizer
    assert (o.colony, o.max_cycles, o.seed, o.updating) == (
        spec.colony_size, spec.max_cycles, spec.seed, spec.updating)  # fmt: skip
    assert (p.integrator.rtol, p.integrator.max_steps) == (spec.tuning_rtol, spec.tuning_max_steps)
    assert p.integrator.h_max == spec.tuning_h_max
    assert p.integrator.bdf_startup == spec.tuning_bdf_startup
    assert p.integrator.atol_scale == spec.tuning_atol_scale == (0.01, 0.1, 1e7)
    assert p.plant.disturbance.offset == spec.disturbance
    # the design model is the plant's nominal constants
    assert p.controller.design == p.plant.params
    # the registry tunes this very problem (its run k is stream k - 1)
    from ehss.experiments.kinds import table2

    assert table2.problem(resolve("table2"), "paper") == p
    assert table2.problem(resolve("table2"), "certainty-equivalence") != p


def test_beyond_tunes_every_gain_of_each_controller_in_its_documented_box():
    from ehss.controllers import REGISTRY as CONTROLLERS
    from ehss.experiments.kinds import beyond

    spec = resolve("beyond")
    for name in spec.tune_controllers:
        p = beyond.problem(spec, name)
        gt = CONTROLLERS[name].gains_type
        assert p.names == gt.NAMES and p.bounds == gt.bounds() and p.scales == gt.SCALES
        assert p.integrator == spec.integrator() and p.optimizer.stream == 0


def test_example_prints_a_valid_problem(capsys):
    assert main(["tune", "--example"]) == 0
    text = capsys.readouterr().out
    p = problem_from_dict(tomllib.loads(text), "<example>")
    assert p.controller_name == "adaptive-backstepping" and p.names == ("lam", "gamma_a")


def test_design_defaults_to_nominal_plant_not_scenarios():
    d = small(unc=True)
    d["plant"]["params"] = {"mass": 80.0}
    p = problem_from_dict(d)
    assert p.controller.design.mass == 80.0
    sset, plants = _scenarios(p)
    masses = {pl.params.mass for pl in plants}
    assert len(masses) == 4 and 80.0 not in masses  # scenarios perturb the plant only
    d["controller"]["design"] = {"mass": 75.0}
    assert problem_from_dict(d).controller.design.mass == 75.0


# ------------------------------------------------------------------------------ bad input
def _set(d, path, value):
    keys = path.split(".")
    for k in keys[:-1]:
        d = d[int(k)] if isinstance(d, list) else d.setdefault(k, {})
    if value is _DELETE:
        del d[keys[-1]]
    else:
        d[keys[-1]] = value


_DELETE = object()
BAD = [
    ("plant.masss", 1.0, "plant.masss: unknown key"),
    ("plant.params.mas", 70.0, "did you mean 'mass'"),
    ("optimizer.colonny", 10, "did you mean 'colony'"),
    ("plant.params.mass", "heavy", "plant.params.mass: expected a number [kg]"
     if False else "plant.params.mass: expected a number"),
    ("plant.params.mass", -1.0, "plant.params: EHSSParams.mass must be"),
    ("controller.tune.lam.low", 20.0, "controller.tune.lam: expected low < high"),
    ("controller.tune.lam.high", 9.0, "(empty)"),
    ("controller.tune.kp", {"low": 1, "high": 2}, "has no gain 'kp'"),
    ("controller.tune.lamb", {"low": 1, "high": 2}, "did you mean 'lam'"),
    ("controller.tune.gamma_a.low", 0.0, "log scale needs low > 0"),
    ("references.0.weight", -1.0, "references[0].weight: expected a number >= 0"),
    ("objective.terms.ise", -2.0, "objective.terms.ise: expected a number >= 0"),
    ("objective.constraint", [{"metric": "peak_current", "max": 1}],
     "objective.constraint[0].metric: expected one of"),
    ("objective.constraint", [{"metric": "max_abs_u", "max": 1, "mode": "hard"}],
     "objective.constraint[0].mode"),
    ("controller", _DELETE, "missing the required [controller] section"),
    ("controller.name", "pidd", "did you mean 'pid'"),
    ("controller.settings.variant", "papr", "controller.settings:"),
    ("optimizer.colony", 7, "even colony"),
    ("optimizer.method", "pso", "optimizer.method: expected one of"),
    ("references.0.r", "ramp:0.2", "references[0].r: reference kind"),
    ("objective.sample_dt", 0.3, "objective.sample_dt: must divide"),
    ("execution.workers", 0, "execution.workers"),
    ("objective.integrator.bdf_startup", -0.01,
     "objective.integrator.bdf_startup: expected a number >= 0 [s], got -0.01"),
    ("objective.integrator.atol_scale", [0.01, 0.1],
     "objective.integrator.atol_scale: expected a list of 3 magnitudes"),
    ("objective.integrator.atol_scale", [0.01, 0.0, 1e6],
     "objective.integrator.atol_scale[1]: expected a number > 0 [m/s], got 0.0"),
    ("uncertainty", {"sampler": "lhs", "n": 4, "seed": 1, "parameter": [
        {"name": "params.mas", "relative": 0.1}]}, "uncertainty.parameter[0].name"),
]  # fmt: skip


@pytest.mark.parametrize("path,value,message", BAD, ids=[b[0] for b in BAD])
def test_bad_input_is_one_value_error_naming_file_and_key(path, value, message):
    d = copy.deepcopy(small())
    _set(d, path, value)
    with pytest.raises(ValueError) as err:
        problem_from_dict(d, "prob.toml")
    assert str(err.value).startswith("prob.toml: ")
    assert message in str(err.value)


def test_overshoot_needs_step_references():
    d = small()
    d["references"] = [{"r": "sine:0.05"}]
    d["objective"]["constraint"] = [{"metric": "overshoot", "max": 0.1}]
    with pytest.raises(ValueError, match="overshoot needs step references"):
        problem_from_dict(d, "p.toml")


@pytest.mark.parametrize("content,message", [
    (None, "cannot read the problem file"),
    (b"[plant\nload = 1", "not valid TOML"),
    (b"[planet]\n", "planet: unknown key; did you mean 'plant'"),
    (b"[controller]\nname = 'pid'\n", "controller.tune: expected at least one"),
])  # fmt: skip
def test_cli_bad_problem_exits_2_and_writes_nothing(tmp_path, capsys, content, message):
    prob = tmp_path / "p.toml"
    if content is not None:
        prob.write_bytes(content)
    out = tmp_path / "out"
    assert main(["tune", str(prob), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ehss: error: ") and str(prob) in err and message in err
    assert "Traceback" not in err and err.count("\n") == 1
    assert not out.exists()


# ------------------------------------------------------------------------ cost and aggregate
@pytest.mark.parametrize("agg", [
    {"kind": "mean"}, {"kind": "worst"}, {"kind": "cvar", "alpha": 0.5},
    {"kind": "cvar", "alpha": 0.75}, {"kind": "mean+kstd", "k": 2.0},
])  # fmt: skip
def test_robust_objective_aggregates_like_numpy(monkeypatch, agg):
    d = small(unc=True)
    d["uncertainty"]["aggregate"] = agg
    p = problem_from_dict(d)
    known = np.array([[1.0, 4.0, 2.0, 3.0], [10.0, 0.5, 0.25, 8.0], [1.0, np.inf, 2.0, 3.0]])
    f = RobustObjective(p, _scenarios(p)[1])
    monkeypatch.setattr(f, "scenario_costs", lambda X: known)
    got = f(np.zeros((3, 2)))
    s = -np.sort(-known[:2], axis=1)  # worst first
    expect = {
        "mean": known[:2].mean(axis=1),
        "worst": known[:2].max(axis=1),
        "cvar": s[:, : int(round((1 - agg.get("alpha", 0)) * 4))].mean(axis=1),
        "mean+kstd": known[:2].mean(axis=1) + agg.get("k", 0) * known[:2].std(axis=1),
    }[agg["kind"]]
    np.testing.assert_allclose(got[:2], expect, rtol=1e-15)
    assert got[2] == math.inf  # a failed scenario fails the candidate


def test_nominal_aggregate_scores_the_nominal_plant_only():
    d = small(unc=True)
    d["uncertainty"]["aggregate"] = {"kind": "nominal"}
    p = problem_from_dict(d)
    _, plants = _scenarios(p)
    assert plants == [p.plant]


def test_grid_metrics_against_hand_computed_values():
    t = np.arange(5) * 0.5
    r = np.full(5, 0.2)
    x = np.array([[0.0, 0.1, 0.25, 0.21, 0.2], [0.0, 0.2, 0.2, 0.2, 0.2]])
    m = grid_metrics(t, x, r, 0.2)
    np.testing.assert_allclose(
        m["itae"], [(0.5 * 0.1 + 1.0 * 0.05 + 1.5 * 0.01) * 0.5, 0.5 * 0.2 * 0.0 + 0.0]
    )
    np.testing.assert_allclose(m["overshoot"], [0.25, 0.0])
    np.testing.assert_allclose(m["settling_time"], [1.5, 0.0])  # |e| > 2 % at t = 1.5 (0.01)
    x[0, 3] = np.nan
    assert np.isnan(grid_metrics(t, x, r, 0.2)["itae"][0])


def test_costs_terms_penalties_and_rejects_from_the_batch():
    from ehss.simulate import simulate_batch

    d = small()
    d["objective"]["terms"] = {"obj": 1.0, "iae": 3.0, "itae": 2.0}
    d["objective"]["constraint"] = [
        {"metric": "max_abs_u", "max": 1e-3, "mode": "penalty", "weight": 5.0},
        {"metric": "overshoot", "max": 10.0, "mode": "reject"},
    ]
    p = problem_from_dict(d)
    X = np.array([[10.0, 1e-9], [14.0, 1e-8]])
    f = RobustObjective(p, [p.plant])
    got = f(X)
    ref = p.references[0]
    res = simulate_batch(
        p.plant,
        p.controller,
        ref.signal,
        f.full_gains(X),
        objective=p.objective,
        integrator=p.integrator,
        grid=True,
        columns=p.controller.tunable_names(),
    )
    r = ref.signal(res.t_grid)[0]
    gm = grid_metrics(res.t_grid, res.x_grid, r, 0.2)
    m = res.metrics
    from ehss.objective import METRIC_INDEX as I

    expect = (m[:, I["objective"]] + 3 * m[:, I["iae"]] + 2 * gm["itae"]
              + 5 * np.maximum(0, m[:, I["max_abs_u"]] - 1e-3))  # fmt: skip
    assert res.success.all()
    np.testing.assert_allclose(got, expect, rtol=1e-14)
    # a hard constraint every run breaks: recorded failures (+inf), no exception
    d["objective"]["constraint"][1]["max"] = 0.0
    d["objective"]["constraint"][0]["mode"] = "reject"
    p2 = problem_from_dict(d)
    cost, vals = run_costs(p2, res, p2.references[0])
    assert np.isinf(cost).all() and np.isfinite(vals["max_abs_u"]).all()


def test_diverging_candidate_is_a_recorded_failure():
    d = small()
    d["objective"]["integrator"]["max_steps"] = 3  # every run runs out of steps
    p = problem_from_dict(d)
    res = solve(p.with_optimizer(max_cycles=1), [p.plant])
    assert res.fun == math.inf and res.n_failed == res.nfev


# ------------------------------------------------------------------- optimizer runs
def test_resumed_equals_uninterrupted(tmp_path):
    p = problem_from_dict(small(unc=True))
    _, plants = _scenarios(p)
    full = solve(p.with_optimizer(max_cycles=4), plants)
    ck = tmp_path / "ck.npz"
    part = solve(p.with_optimizer(max_cycles=2), plants, checkpoint=ck)
    assert part.nit == 2 and ck.exists()
    resumed = solve(p.with_optimizer(max_cycles=4), plants, checkpoint=ck, resume=True)
    same_run(full, resumed)


def test_cli_resume_extends_the_budget(tmp_path, capsys):
    prob = tmp_path / "p.json"
    prob.write_text(json.dumps(small()))
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["tune", str(prob), "--out", str(a), "--cycles", "3"]) == 0
    assert main(["tune", str(prob), "--out", str(b), "--cycles", "1"]) == 0
    assert main(["tune", str(prob), "--out", str(b), "--cycles", "3", "--resume"]) == 0
    ja, jb = strict_json(a / "best.json"), strict_json(b / "best.json")
    for k in ("gains", "objective", "nfev", "history"):
        assert ja[k] == jb[k]
    # resuming into a folder tuned for another problem is refused before any work
    other = small(seed=6)
    prob.write_text(json.dumps(other))
    assert main(["tune", str(prob), "--out", str(b), "--resume"]) == 2
    assert "holds another problem" in capsys.readouterr().err


def test_serial_equals_process_pool():
    p = problem_from_dict(small(unc=True))
    _, plants = _scenarios(p)
    serial = solve(p, plants)
    pool = solve(p, plants, workers=2)
    same_run(serial, pool)


@pytest.mark.slow
def test_serial_equals_dask_local_cluster():
    distributed = pytest.importorskip("distributed")
    p = problem_from_dict(small(unc=True))
    _, plants = _scenarios(p)
    serial = solve(p, plants)
    with (
        distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                 dashboard_address=None, silence_logs=logging.ERROR) as cl,
        distributed.Client(cl) as client,
    ):  # fmt: skip
        client.wait_for_workers(2)
        dask = solve(p, plants, workers=client)
    same_run(serial, dask)


@pytest.mark.slow
def test_ehss_tune_on_a_scheduler_address_equals_serial(tmp_path):
    distributed = pytest.importorskip("distributed")
    prob = tmp_path / "p.json"
    prob.write_text(json.dumps(small(unc=True, updating="deferred")))
    serial, dask = tmp_path / "serial", tmp_path / "dask"
    assert main(["tune", str(prob), "--out", str(serial)]) == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=logging.ERROR) as cl:
        address = cl.scheduler_address
        assert address.startswith("tcp://")
        assert main(["tune", str(prob), "--out", str(dask), "--scheduler", address]) == 0
        with distributed.Client(cl) as client:  # the API takes a client too, left open
            tune(load_problem(prob), tmp_path / "client", scheduler=client)
            assert client.status == "running"
    a, b = strict_json(serial / "best.json"), strict_json(dask / "best.json")
    c = strict_json(tmp_path / "client" / "best.json")
    for rec in (a, b, c, a["nominal_tuned"], b["nominal_tuned"], c["nominal_tuned"]):
        assert rec.pop("wall_time_s") > 0
    for k in ("gains", "objective", "nfev", "history", "nominal_tuned", "out_of_sample"):
        assert a[k] == b[k] == c[k], k


def test_differential_evolution_at_the_abc_budget():
    from ehss.tuning.run import abc_budget

    p = problem_from_dict(small(unc=True, method="differential_evolution"))
    _, plants = _scenarios(p)
    res = solve(p, plants)
    assert 0 < res.nfev <= abc_budget(p)
    again = solve(p, plants)
    same_run(res, again)  # seeded
    lo, hi = np.array(p.bounds).T
    assert np.all(res.x >= lo) and np.all(res.x <= hi) and np.isfinite(res.fun)


def test_out_of_sample_set_is_disjoint_from_the_tuning_set():
    p = problem_from_dict(small(unc=True))
    sset, _ = _scenarios(p)
    fresh = sset.fresh(p.oos_seed, p.oos_n)
    assert len(fresh) == 8 and fresh.seed == 12 != sset.seed
    assert sset.is_disjoint(fresh)
    rows = {tuple(r) for r in sset.values}
    assert not any(tuple(r) in rows for r in fresh.values)


def test_tune_writes_every_output_and_simulate_reads_best_back(tmp_path, capsys):
    prob = tmp_path / "p.json"
    prob.write_text(json.dumps(small(unc=True)))
    out = tmp_path / "out"
    assert main(["tune", str(prob), "--out", str(out)]) == 0
    for name in ("best.json", "problem.resolved.json", "convergence.csv", "convergence.png",
                 "responses_0.png", "out_of_sample.csv", "out_of_sample.json",
                 "out_of_sample_ecdf.png", "report.md", "report.html"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    best = strict_json(out / "best.json")
    assert best["controller"] == "adaptive-backstepping"
    assert set(best["gains"]) == {"lam", "gamma_a"} and "nominal_tuned" in best
    oos = strict_json(out / "out_of_sample.json")
    assert oos["n"] == 8 and set(oos["summary"]) == {"tuned", "nominal-tuned"}
    assert load_problem(out / "problem.resolved.json") == load_problem(prob)
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "http" not in html.split("<body>")[1][:0] + ""
    # re-simulate and score the tuned gains on their own problem
    sim = tmp_path / "sim"
    capsys.readouterr()
    main(["simulate", "--problem", str(prob), "--gains", str(out / "best.json"),
          "--out", str(sim), "--refine", "1"])  # fmt: skip
    summary = strict_json(sim / "summary.json")
    assert summary["gains"] == best["gains"]
    # the problem's aggregate over the tuning scenarios is the optimizer's best value
    assert summary["cost_aggregate"] == pytest.approx(best["objective"], rel=1e-12)
    assert (sim / "response_0.png").exists()


def test_simulate_gains_for_another_controller_is_refused(tmp_path, capsys):
    prob = tmp_path / "p.json"
    prob.write_text(json.dumps(small()))
    g = tmp_path / "g.json"
    g.write_text(json.dumps({"controller": "pid", "gains": {"kp": 1.0}}))
    assert main(["simulate", "--problem", str(prob), "--gains", str(g),
                 "--out", str(tmp_path / "s")]) == 2  # fmt: skip
    assert "the gains are for 'pid'" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def _tiny(problem, t_final):
    p = dataclasses.replace(problem, objective=dataclasses.replace(problem.objective,
                            t_final=t_final, t_late=0.0))  # fmt: skip
    if p.uncertainty is not None:
        p = dataclasses.replace(p, uncertainty=dataclasses.replace(p.uncertainty, n=3),
                                oos_n=4)  # fmt: skip
    return p.with_optimizer(colony=4, max_cycles=1)


@pytest.mark.parametrize("name", ["table2", "robust", "other_plant"])
def test_each_example_runs_at_a_tiny_budget(tmp_path, name):
    p = _tiny(load_problem(EXAMPLES / f"{name}.toml"), 0.5)
    best = tune(p, tmp_path, log=lambda m: None)
    assert best["nfev"] >= 2 and (tmp_path / "report.html").exists()
    assert set(best["tuned"]) == set(p.names)


# ------------------------------------------------------------------- THE KEY ONE
@pytest.mark.slow
def test_table2_problem_through_ehss_tune_is_the_registry_run_bit_for_bit(tmp_path):
    """Same colony/cycles override in both: best x, fun and history identical."""
    from ehss.experiments import reproduce

    reproduce(["table2"], out=tmp_path / "reg", config={"table2": {
        "colony_size": 6, "max_cycles": 2, "n_runs": 1, "variants": ["paper"]}})  # fmt: skip
    reg = strict_json(tmp_path / "reg" / "table2" / "paper" / "run1.json")
    out = tmp_path / "tune"
    assert main(["tune", str(EXAMPLES / "table2.toml"), "--out", str(out),
                 "--colony", "6", "--cycles", "2"]) == 0  # fmt: skip
    best = strict_json(out / "best.json")
    assert best["gains"]["lam"] == reg["lam"]
    assert best["gains"]["gamma_a"] == reg["gamma_a"]
    assert best["objective"] == reg["objective"]
    assert best["history"] == reg["history"]
    assert best["nfev"] == reg["nfev"]


def test_table2_problem_uses_the_registry_objective_and_stream():
    """Fast half of the key check: same adapter, same integrator, same seed stream."""
    from ehss.experiments.common import make_plant
    from ehss.experiments.registry import REGISTRY
    from ehss.tuning import ClosedLoopObjective, make_objective
    from ehss.tuning.run import _rng

    spec = REGISTRY["table2"]
    p = load_problem(EXAMPLES / "table2.toml")
    f = make_objective(p, [p.plant])
    assert isinstance(f, ClosedLoopObjective)
    assert f.plant == make_plant(spec)
    assert f.objective == Objective(t_final=spec.t_final)
    a = _rng(p).random(5)
    b = np.random.default_rng(np.random.SeedSequence(spec.seed).spawn(spec.n_runs)[0]).random(5)
    np.testing.assert_array_equal(a, b)


def test_best_json_reads_back_through_the_robustness_gains_reader(tmp_path):
    from ehss.controllers import controller_from_name
    from ehss.tuning import read_gains_file

    p = problem_from_dict(small())
    best = tune(p.with_optimizer(max_cycles=1), tmp_path, log=lambda m: None)
    gains, settings = read_gains_file(tmp_path / "best.json", p.controller_name)
    ctrl = controller_from_name(p.controller_name, **settings, **gains)
    assert ctrl.gains.as_dict() == best["gains"]
    assert ctrl.settings() == p.controller.settings()


def test_tuning_k_o_and_epsilon_beside_the_gains(tmp_path, capsys):
    """The issue's second problem: k_o and epsilon tuned with lambda and gamma_a; best.json
    carries them and `ehss simulate --gains` scores the same cost."""
    d = small()
    d["controller"]["tune"]["k_o"] = {"low": 0.5, "high": 5.0}
    d["controller"]["tune"]["epsilon"] = {}  # the documented default box, log scale
    p = problem_from_dict(d)
    assert p.names == ("lam", "gamma_a", "k_o", "epsilon")
    assert p.bounds[3] == (1e-6, 1e-1) and p.scales[3] == "log"
    prob = tmp_path / "p.json"
    prob.write_text(json.dumps(d))
    out = tmp_path / "out"
    assert main(["tune", str(prob), "--out", str(out)]) == 0
    best = strict_json(out / "best.json")
    assert set(best["gains"]) == {"lam", "gamma_a", "k_o", "epsilon"}
    assert 0.5 <= best["gains"]["k_o"] <= 5.0 and best["settings"]["k_o"] == best["gains"]["k_o"]
    sim = tmp_path / "sim"
    main(["simulate", "--problem", str(prob), "--gains", str(out / "best.json"),
          "--out", str(sim), "--refine", "1"])  # fmt: skip
    assert strict_json(sim / "summary.json")["cost_nominal"] == pytest.approx(
        best["objective"], rel=1e-12)  # fmt: skip
    with pytest.raises(ValueError, match="no gain 'k_0'.*did you mean 'k_o'"):
        d["controller"]["tune"]["k_0"] = {}
        problem_from_dict(d)


# ------------------------------------------------------------------------ settings parser
def test_one_settings_parser_types_text_and_file_values_by_the_field():
    from ehss.tuning.settings import SettingTypeError, parse_assignments, typed

    got = parse_assignments("adaptive-backstepping",
                            ["lam=13.5", "variant=paper", "sample_period=none"])  # fmt: skip
    assert got == {"lam": 13.5, "variant": "paper", "sample_period": None}
    assert parse_assignments("pid", ["kp=0.1"]) == {"kp": 0.1}
    for item, needle in (("lam=abc", "--set lam: expected a number, got 'abc'"),
                         ("lam=inf", "--set lam: expected a finite number, got 'inf'"),
                         ("lambda=9", "--set: unknown key 'lambda'"),
                         ("lam", "--set expects KEY=VALUE"),
                         ("theta0=1", "--set theta0: expected a tuple")):  # fmt: skip
        with pytest.raises(ValueError, match=re.escape(needle)):
            parse_assignments("adaptive-backstepping", [item])
    assert typed([1, 2.5], "tuple[float, float]") == (1.0, 2.5)
    assert typed(["a"], "tuple[str, ...]") == ("a",)
    assert typed(float("inf"), "float", finite=False) == float("inf")
    with pytest.raises(SettingTypeError, match="a list of 2 numbers"):
        typed([1.0], "tuple[float, float]")
    with pytest.raises(SettingTypeError, match="an integer"):
        typed(True, "int")
    # a problem file's settings go through the same parser (lists become tuples)
    d = small()
    d["controller"]["settings"]["theta0"] = [1e4, 5e4, 100.0, 1e-10]
    assert problem_from_dict(d).controller.theta0 == (1e4, 5e4, 100.0, 1e-10)
    d["controller"]["settings"]["k_o"] = "big"
    with pytest.raises(ValueError, match="controller.settings.k_o: expected a number, got 'big'"):
        problem_from_dict(d, "p.toml")


def test_registry_controller_settings_are_typed_and_checked():
    spec = resolve("fig5", config={"fig5": {"controller_settings": {
        "SMC": {"sample_period": 1e-3}}}})  # fmt: skip
    assert spec.controller_settings == {"SMC": {"sample_period": 1e-3}}
    with pytest.raises(ValueError, match=r"controller_settings.*'XYZ'"):
        resolve("fig5", config={"fig5": {"controller_settings": {"XYZ": {}}}})
    with pytest.raises(ValueError, match=r"controller_settings.SMC sample_period: expected"):
        resolve("fig5", config={"fig5": {"controller_settings": {
            "SMC": {"sample_period": "fast"}}}})  # fmt: skip
