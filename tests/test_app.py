"""``ehss app``: the engine (state -> problem -> run), typed-value checks, saving, tuning in
a process of its own, the sub-command, and the page in a real headless Chromium."""

from __future__ import annotations

import dataclasses
import json
import math
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ehss.app.engine import Engine, PageState, to_toml
from ehss.io import dumps_strict
from ehss.simulate import simulate, simulate_batch
from ehss.tuning import load_problem, problem_from_dict, read_gains
from ehss.tuning.run import controller_with, solve

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TABLE2 = EXAMPLES / "table2.toml"


@pytest.fixture(scope="module")
def engine():
    return Engine(load_problem(TABLE2))


def _direct(problem, state: PageState, refine: int = 1):
    """What ehss.simulate gives for the page's gains, built without the engine."""
    ctrl = problem.controller.with_tunables([v for _, v in state.tunables])
    if state.sample_period is not None:
        ctrl = ctrl.replace(sample_period=state.sample_period)
    params = dataclasses.replace(problem.plant.params, **dict(state.plant))
    plant = dataclasses.replace(problem.plant, params=params)
    return simulate(plant, ctrl, state.reference, objective=problem.objective,
                    integrator=problem.integrator, refine=refine)  # fmt: skip


@pytest.mark.slow
def test_evaluate_is_ehss_simulate(engine):
    state = engine.initial_state().with_value("lam", 12.5).with_value("gamma_a", 3e-9)
    out = engine.evaluate(state)
    ref = _direct(engine.problem, state)
    assert out["error"] is None and out["success"]
    assert out["metrics"]["Obj"] == ref.objective
    assert out["metrics"]["ISE"] == ref.metrics["ise"]
    assert out["metrics"]["peak current"] == ref.metrics["max_abs_u"]
    assert out["metrics"]["pressure margin"] == 1 - ref.metrics["peak_pressure_ratio"]
    np.testing.assert_array_equal(out["x1"], ref.x[:, 0])
    np.testing.assert_array_equal(out["u"], ref.u)
    assert out["gains"]["lam"] == 12.5 and out["gains"]["gamma_a"] == 3e-9


def test_plant_slider_and_reference_change_the_run(engine):
    state = dataclasses.replace(engine.initial_state().with_value("mass", 90.0),
                                reference="sine:0.05")  # fmt: skip
    out = engine.evaluate(state)
    ref = _direct(engine.problem, state)
    assert out["metrics"]["Obj"] == ref.objective
    np.testing.assert_array_equal(out["r"], ref.r)


@pytest.mark.parametrize("text, reason", [
    ("nan", "finite"), ("inf", "finite"), ("-inf", "finite"), ("abc", "not a number"),
    ("", "empty"), ("99", "outside its box"), ("8.99", "outside its box"),
])  # fmt: skip
def test_bad_typed_values_are_refused_with_the_reason(engine, text, reason):
    with pytest.raises(ValueError, match=reason):
        engine.check_value(engine.initial_state(), "lam", text)


def test_bad_periods_scenarios_references_are_refused(engine):
    s = engine.initial_state()
    with pytest.raises(ValueError, match="divide"):
        engine.check_sample_period(s, "0.003")
    with pytest.raises(ValueError, match="> 0"):
        engine.check_sample_period(s, "-1e-3")
    with pytest.raises(ValueError, match="finite"):
        engine.check_sample_period(s, "nan")
    assert engine.check_sample_period(s, "continuous") is None
    assert engine.check_sample_period(s, "1e-3") == 1e-3
    for bad, reason in (("0", "integer"), ("1.5", "integer"), ("nan", "finite"),
                        ("100000", "integer")):  # fmt: skip
        with pytest.raises(ValueError, match=reason):
            engine.check_scenarios(bad)
    with pytest.raises(ValueError):
        engine.check_reference("ramp:0.2")
    assert engine.check_value(s, "lam", " 12.5 ") == 12.5
    # a refused state is an error result, never an exception
    bad = s.with_value("gamma_a", -1.0)
    assert "gamma_a" in engine.evaluate(bad)["error"]


def test_digital_loop(engine):
    state = dataclasses.replace(engine.initial_state(), sample_period=1e-4)
    out = engine.evaluate(state)
    ref = _direct(engine.problem, state)
    assert out["success"] == ref.success and out["metrics"]["Obj"] == ref.objective
    assert out["error"] is None


def test_unstable_candidate_shows_the_failure_and_its_time(engine):
    state = engine.initial_state("pid").with_value("kp", 1.0)
    out = engine.evaluate(state)
    assert out["error"] is None and not out["success"]
    assert 0 < out["failure_time"] < 1.0
    assert "pressure" in out["message"]
    assert math.isinf(out["metrics"]["Obj"])


@pytest.mark.slow
def test_band_is_the_batch_of_the_uncertainty_set():
    problem = load_problem(EXAMPLES / "robust.toml")
    e = Engine(problem)
    state = dataclasses.replace(e.initial_state(), band=True)
    band = e.evaluate(state)["band"]
    assert band["n"] == 32 and band["sampler"] == "lhs"
    plants = problem.uncertainty.sample().plants(problem.plant)
    res = simulate_batch(problem.plant, problem.controller, "step:0.2",
                         problem.controller.tunable_vector()[None, :], plants=plants,
                         objective=problem.objective, integrator=problem.integrator, grid=True,
                         columns=problem.controller.tunable_names())  # fmt: skip
    assert band["n_failed"] == int((~res.success).sum())
    np.testing.assert_array_equal(band["x_hi"], np.nanmax(res.x_grid, axis=0))
    assert (band["x_lo"] <= band["x_hi"]).all()
    # no [uncertainty] table: the documented default set, n from the page
    e2 = Engine(load_problem(TABLE2))
    b2 = e2.evaluate(dataclasses.replace(e2.initial_state(), band=True, n_scenarios=8))["band"]
    assert b2["n"] == 8


def test_bode_plant_and_pid_closed_loop():
    e = Engine(load_problem(EXAMPLES / "other_plant.toml"))
    out = e.evaluate(e.initial_state())
    bode = out["bode"]
    assert np.isfinite(bode["plant_db"]).all() and bode["closed_loop"] is not None
    assert bode["closed_loop"]["db"][0] == pytest.approx(0.0, abs=0.5)  # integral action
    assert [c["met"] for c in out["constraints"]] == [False, True]  # overshoot, max |u|
    e2 = Engine(load_problem(TABLE2))
    assert e2.evaluate(e2.initial_state())["bode"]["closed_loop"] is None  # nonlinear law


@pytest.mark.parametrize("name", ["table2.toml", "robust.toml", "other_plant.toml"])
def test_toml_round_trip(name):
    problem = load_problem(EXAMPLES / name)
    e = Engine(problem)
    d = e.problem_dict(e.initial_state())
    again = problem_from_dict(tomllib.loads(to_toml(d)))
    assert dumps_strict(again.to_dict()) == dumps_strict(problem.to_dict())


def test_save_reload_same_gains_and_obj(engine, tmp_path):
    state = (engine.initial_state().with_value("lam", 10.5).with_value("gamma_a", 2e-9)
             .with_value("supply_pressure", 2.8e7))  # fmt: skip
    state = dataclasses.replace(state, reference="step:0.1")
    page = engine.evaluate(state)
    best = engine.save(state, tmp_path / "saved")
    problem = load_problem(tmp_path / "saved" / "problem.toml")
    ctrl = read_gains(problem, tmp_path / "saved" / "best.json")
    assert ctrl.gains.lam == 10.5 and ctrl.gains.gamma_a == 2e-9
    assert problem.plant.params.supply_pressure == 2.8e7
    assert problem.references[0].r == "step:0.1"
    res = simulate(problem.plant, ctrl, problem.references[0].signal,
                   objective=problem.objective, integrator=problem.integrator)  # fmt: skip
    assert res.objective == page["metrics"]["Obj"] == best["obj"]
    data = json.loads((tmp_path / "saved" / "best.json").read_text())
    assert data["controller"] == "adaptive-backstepping" and data["gains"]["lam"] == 10.5
    # and `ehss simulate --problem --gains` says the same
    from ehss.cli import main

    out = tmp_path / "sim"
    assert main(["simulate", "--problem", str(tmp_path / "saved" / "problem.toml"), "--gains",
                 str(tmp_path / "saved" / "best.json"), "--refine", "1", "--out",
                 str(out)]) == 0  # fmt: skip
    summary = json.loads((out / "summary.json").read_text())
    assert summary["references"][0]["objective"] == page["metrics"]["Obj"]
    assert summary["cost_nominal"] == best["objective"]


@pytest.mark.slow
def test_save_another_controller_and_digital(engine, tmp_path):
    state = dataclasses.replace(engine.initial_state("pid").with_value("kp", 0.05),
                                sample_period=1e-3)  # fmt: skip
    page = engine.evaluate(state)
    engine.save(state, tmp_path)
    problem = load_problem(tmp_path / "problem.toml")
    ctrl = read_gains(problem, tmp_path / "best.json")
    assert problem.controller_name == "pid" and ctrl.sample_period == 1e-3
    assert ctrl.gains.kp == 0.05
    res = simulate(problem.plant, ctrl, problem.references[0].signal,
                   objective=problem.objective, integrator=problem.integrator)  # fmt: skip
    assert res.objective == page["metrics"]["Obj"]


@pytest.mark.slow
def test_tuning_job_is_the_problems_optimizer():
    from ehss.app.worker import TuningJob

    problem = load_problem(TABLE2).with_optimizer(colony=6, max_cycles=2)
    job = TuningJob(problem)
    t0 = time.monotonic()
    while not (st := job.poll())["done"]:
        assert time.monotonic() - t0 < 180
        time.sleep(0.2)
    res = st["result"]
    assert res["ok"], res
    direct = solve(problem, [problem.plant])
    assert res["x"] == [float(v) for v in direct.x] and res["fun"] == float(direct.fun)
    assert res["tunables"]["lam"] == float(controller_with(problem, direct.x).gains.lam)
    assert len(res["history"]) == 3


def test_command_parser_and_bad_options(tmp_path):
    import argparse

    from ehss.app import command

    parser = argparse.ArgumentParser()
    command.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["app", "--problem", str(TABLE2), "--port", "70000"])
    assert args.func is command.run and args.host == "127.0.0.1" and args.port == 70000
    with pytest.raises(ValueError, match="--port"):
        command.run(args)
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nname = 'nope'\n")
    args = parser.parse_args(["app", "--problem", str(bad)])
    with pytest.raises(ValueError, match="controller.name"):
        command.run(args)


# -- the page in a real browser ----------------------------------------------------------------
@pytest.fixture(scope="module")
def page(tmp_path_factory):
    """The page of examples/table2.toml in headless Chromium (fails if Chromium or
    Playwright is missing: see ehss.app.browser)."""
    from ehss.app.browser import app_server, chromium_page, wait_ready

    out = tmp_path_factory.mktemp("app-out")
    with app_server(TABLE2, out_dir=out) as (url, proc), chromium_page(url) as pg:
        wait_ready(pg)
        pg.ehss_proc = proc
        pg.ehss_out = out
        yield pg


def _page_state(pg, engine) -> PageState:
    """The page's state as its fields show it (full precision)."""
    from ehss.app.browser import model_value

    state = engine.initial_state()
    for name, _ in state.tunables + state.plant:
        state = state.with_value(name, float(model_value(pg, f"field_{name}")))
    return dataclasses.replace(state, reference=model_value(pg, "reference"))


def _check_against_simulate(pg, engine):
    from ehss.app.browser import model_value

    state = _page_state(pg, engine)
    ref = _direct(engine.problem, state)
    metrics = model_value(pg, "metrics", "data")
    got = dict(zip(metrics["metric"], metrics["value"], strict=True))
    assert got["Obj"] == pytest.approx(ref.objective, rel=1e-9, abs=0)
    assert got["ISE"] == pytest.approx(ref.metrics["ise"], rel=1e-9)
    assert got["TV(u)"] == pytest.approx(ref.metrics["total_variation_u"], rel=1e-9)
    ts = model_value(pg, "ts", "data")
    np.testing.assert_allclose(ts["x1"], ref.x[:, 0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(ts["u"], ref.u, rtol=1e-12, atol=1e-300)
    return got


def _wait_run(pg, before: int, timeout: float = 60.0) -> None:
    from ehss.app.browser import run_count

    t0 = time.monotonic()
    while run_count(pg) <= before:
        assert time.monotonic() - t0 < timeout, "the page did not update"
        time.sleep(0.05)


@pytest.mark.slow
def test_browser_slider_moves_change_plot_and_metrics(page, engine):
    from ehss.app.browser import model_value, move_and_time, run_count

    first = _check_against_simulate(page, engine)
    n = run_count(page)
    ms = move_and_time(page, "slider_lam", 10.0)  # a drag ends with the model's value set
    _wait_run(page, n)
    assert 0 < ms < 30_000
    assert model_value(page, "field_lam") == "10.0"
    moved = _check_against_simulate(page, engine)
    assert moved["Obj"] != first["Obj"]
    n = run_count(page)
    move_and_time(page, "slider_gamma_a", math.log10(4e-9))  # a log slider holds log10
    _wait_run(page, n)
    _check_against_simulate(page, engine)
    # a log slider's end is the box's end exactly (10**log10(4.4e9) rounds past it)
    n = run_count(page)
    move_and_time(page, "slider_bulk_modulus", model_value(page, "slider_bulk_modulus", "end"))
    _wait_run(page, n)
    assert model_value(page, "field_bulk_modulus") == repr(4.4e9)
    assert "refused" not in model_value(page, "message", "text")
    _check_against_simulate(page, engine)
    # typing a value into a field runs exactly that value
    n = run_count(page)
    page.evaluate("() => { Bokeh.documents[0].get_model_by_name('field_lam').value = '12.5' }")
    _wait_run(page, n)
    assert model_value(page, "field_lam") == "12.5"
    gamma_a = float(model_value(page, "field_gamma_a"))
    assert gamma_a == pytest.approx(4e-9, rel=1e-12)
    assert _check_against_simulate(page, engine)["Obj"] == engine.evaluate(
        engine.initial_state().with_value("lam", 12.5).with_value("gamma_a", gamma_a)
        .with_value("bulk_modulus", 4.4e9)
    )["metrics"]["Obj"]


@pytest.mark.slow
def test_browser_bad_values_are_refused_on_the_page(page, engine):
    from ehss.app.browser import model_value, move_and_time, run_count

    for text, reason in (("nan", "finite"), ("1e9", "outside its box"), ("x", "not a number")):
        page.evaluate("(t) => { Bokeh.documents[0].get_model_by_name('field_lam').value = t }",
                      text)  # fmt: skip
        page.wait_for_function(
            "(r) => Bokeh.documents[0].get_model_by_name('message').text.includes(r)", arg=reason,
            timeout=30_000,
        )  # fmt: skip
        assert "refused" in model_value(page, "message", "text")
    page.evaluate("() => { Bokeh.documents[0].get_model_by_name('sample_period').value = "
                  "'0.003' }")  # fmt: skip
    page.wait_for_function(
        "() => Bokeh.documents[0].get_model_by_name('message').text.includes('divide')",
        timeout=30_000)  # fmt: skip
    assert page.ehss_proc.poll() is None  # the server is alive and still answers
    n = run_count(page)
    move_and_time(page, "slider_lam", 13.0)
    _wait_run(page, n)
    _check_against_simulate(page, engine)


@pytest.mark.slow
def test_browser_unstable_candidate_band_and_controller_switch(page, engine):
    from ehss.app.browser import model_value, run_count, status_text

    n = run_count(page)
    page.evaluate("() => { Bokeh.documents[0].get_model_by_name('controller').value = 'pid' }")
    _wait_run(page, n)
    page.wait_for_function("() => Bokeh.documents[0].get_model_by_name('field_kp') !== null",
                           timeout=30_000)  # fmt: skip
    n = run_count(page)
    page.evaluate("() => { Bokeh.documents[0].get_model_by_name('field_kp').value = '1.0' }")
    _wait_run(page, n)
    status = status_text(page)
    assert "FAILED at t = 0.0" in status and "pressure" in status
    bode = model_value(page, "bode_cl", "data")
    assert len(bode["w"]) > 0  # the linear law has its closed-loop Bode plot
    n = run_count(page)
    page.evaluate("() => { Bokeh.documents[0].get_model_by_name('controller').value = "
                  "'adaptive-backstepping' }")  # fmt: skip
    _wait_run(page, n)
    n = run_count(page)
    page.evaluate("() => { Bokeh.documents[0].get_model_by_name('band_toggle').active = true }")
    _wait_run(page, n)
    page.wait_for_function(
        "() => Bokeh.documents[0].get_model_by_name('status')"
        ".data.text[0].includes('of 32 scenarios failed')", timeout=60_000,
    )  # fmt: skip
    band = model_value(page, "band", "data")
    assert len(band["t"]) == 2001
    page.evaluate("() => { Bokeh.documents[0].get_model_by_name('band_toggle').active = false }")


@pytest.mark.slow
def test_browser_tune_stays_responsive_and_moves_sliders(page, engine):
    from ehss.app.browser import model_value, move_and_time, run_count

    page.evaluate("() => { Bokeh.documents[0].get_model_by_name('cycles').value = '3' }")
    page.get_by_role("button", name="tune").click()
    page.wait_for_function("() => Bokeh.documents[0].get_model_by_name('stop').disabled === "
                           "false", timeout=30_000)  # fmt: skip
    state = _page_state(page, engine)  # what the tuning starts from
    # while it runs, a slider move still gets its plot
    n = run_count(page)
    ms = move_and_time(page, "slider_lam", 14.0)
    _wait_run(page, n)
    assert ms < 10_000
    page.wait_for_function("() => Bokeh.documents[0].get_model_by_name('progress')"
                           ".data.text[0].includes('done')", timeout=240_000)  # fmt: skip
    conv = model_value(page, "convergence", "data")
    assert len(conv["cycle"]) == 4
    problem = engine.problem_for(state).with_optimizer(max_cycles=3)
    direct = solve(problem, [problem.plant])
    page.wait_for_function(
        "(v) => Bokeh.documents[0].get_model_by_name('field_lam').value === v",
        arg=repr(float(direct.x[0])), timeout=30_000,
    )  # fmt: skip
    assert float(model_value(page, "field_gamma_a")) == float(direct.x[1])
    assert conv["best"][-1] == pytest.approx(direct.fun, rel=1e-12)
    time.sleep(1.0)
    _check_against_simulate(page, engine)


@pytest.mark.slow
def test_browser_save_reload(page, engine):
    from ehss.app.browser import model_value

    page.get_by_role("button", name="save").click()
    page.wait_for_function("() => Bokeh.documents[0].get_model_by_name('message').text"
                           ".includes('saved')", timeout=60_000)  # fmt: skip
    out = Path(page.ehss_out)
    problem = load_problem(out / "problem.toml")
    ctrl = read_gains(problem, out / "best.json")
    state = _page_state(page, engine)
    assert ctrl.gains.lam == dict(state.tunables)["lam"]
    res = simulate(problem.plant, ctrl, problem.references[0].signal,
                   objective=problem.objective, integrator=problem.integrator)  # fmt: skip
    metrics = model_value(page, "metrics", "data")
    assert res.objective == dict(zip(metrics["metric"], metrics["value"], strict=True))["Obj"]
