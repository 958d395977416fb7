"""RobustObjective.bounded: exact early abandonment over scenarios (docs/tuning.md, section
"Exact early abandonment over scenarios"). Values below the cap are bit for bit those of the
full evaluation, values at or above it are lower bounds, and ABC follows the same trajectory
with and without it for every aggregate, serial, one candidate at a time and on a pool."""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from ehss.kernels.status import Status
from ehss.optimize import bee_colony
from ehss.optimize._backends import pool_context
from ehss.simulate import simulate_batch
from ehss.tuning import RobustObjective, problem_from_dict, solve
from ehss.tuning.robust import _CappedEvaluation
from ehss.tuning.run import _rng, _scenarios
from ehss.uncertainty.stats import Aggregate

AGGREGATES = [
    {"kind": "mean"}, {"kind": "worst"}, {"kind": "cvar", "alpha": 0.5},
    {"kind": "cvar", "alpha": 0.9}, {"kind": "mean+kstd", "k": 2.0}, {"kind": "nominal"},
]  # fmt: skip
GAINS = np.column_stack([np.linspace(9.0, 16.0, 10), np.geomspace(1e-10, 1e-7, 10)[::-1]])


def problem(agg: dict, n: int = 6, general: bool = False):
    """A fast problem (certainty-equivalence backstepping over 1 s) on ``n`` LHS scenarios;
    ``general``: two references, extra terms, a penalty and a hard constraint."""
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
        "optimizer": {"colony": 8, "max_cycles": 4, "seed": 5},
        "uncertainty": {
            "sampler": "lhs", "n": n, "seed": 11, "aggregate": agg,
            "out_of_sample": {"seed": 12, "n": 4},
            "parameter": [{"name": "params.mass", "relative": 0.3},
                          {"name": "params.supply_pressure", "relative": 0.3}],
        },
    }  # fmt: skip
    if general:
        d["references"].append({"r": "step:0.1", "weight": 0.5})
        d["objective"]["terms"] = {"obj": 1.0, "iae": 3.0, "itae": 2.0}
        d["objective"]["constraint"] = [
            {"metric": "max_abs_u", "max": 1e-3, "mode": "penalty", "weight": 5.0},
            {"metric": "overshoot", "max": 0.5, "mode": "reject"},
        ]
    p = problem_from_dict(d)
    plants = _scenarios(p)[1]
    if agg["kind"] == "nominal":  # the nominal plant first, then scenarios it ignores
        plants = plants + _scenarios(problem_from_dict({**d, "uncertainty": {
            **d["uncertainty"], "aggregate": {"kind": "mean"}}}))[1]  # fmt: skip
    return p, plants


@pytest.mark.parametrize("general", [False, True])
@pytest.mark.parametrize("agg", AGGREGATES, ids=lambda a: "-".join(map(str, a.values())))
def test_bounded_is_exact_below_the_cap_and_a_lower_bound_above(agg, general):
    p, plants = problem(agg, general=general)
    full = RobustObjective(p, plants)(GAINS)
    assert np.isfinite(full).all()
    for scale in (0.0, 0.5, 0.99, 1.0, 1.0 + 1e-12, 1.01, 3.0, math.inf):
        for parents in (False, True):
            f = RobustObjective(p, plants, chunk=2)
            if parents:  # the candidates' own costs give the order: their worst first
                f(GAINS)
            caps = full * scale
            v = f.bounded(GAINS, caps)
            below = full < caps
            np.testing.assert_array_equal(v[below], full[below])  # bit for bit
            assert np.all((v[~below] >= caps[~below]) & (v[~below] <= full[~below]))
            assert f.n_calls == (2 if parents else 1) * len(GAINS)
            if scale <= 0.5 and not (general and agg["kind"] == "nominal"):
                assert f.n_abandoned == len(GAINS)  # (the nominal run without a run cap: whole)
    assert RobustObjective(p, plants).bounded(GAINS[3], math.inf) == full[3]  # a float


def test_a_candidate_like_its_parent_stops_after_its_parents_worst_scenarios():
    p, plants = problem({"kind": "worst"}, n=8)
    f = RobustObjective(p, plants, chunk=1)
    parent = f(GAINS[:1])
    runs, sim = f.n_runs, f.simulated_time
    assert f.bounded(GAINS[0], parent[0]) == parent[0]  # the worst scenario alone decides
    assert (f.n_runs - runs, f.n_abandoned) == (1, 1)
    assert f.simulated_time - sim <= p.objective.t_final
    # a cap below the value: the run itself stops at it
    assert f.bounded(GAINS[0], 0.5 * parent[0]) >= 0.5 * parent[0]
    assert f.n_abandoned_runs == 1 and f.simulated_time - sim < 2 * p.objective.t_final


@pytest.mark.parametrize("alpha", [0.0, 0.3, 0.5, 0.75, 0.9, 0.97])
def test_cvar_run_cap_is_the_least_cost_that_reaches_the_cap(alpha):
    # the allowance v of an open candidate: with v in one unknown slot (the other unknown
    # ones at 0) the bound reaches the cap, and with a slightly smaller v it does not
    p, plants = problem({"kind": "cvar", "alpha": alpha}, n=8)
    f = RobustObjective(p, plants)
    rng = np.random.default_rng(3)
    ev = _CappedEvaluation(f, np.zeros((200, len(f._base))), np.zeros(200))
    for i in range(200):
        k = rng.integers(0, 8)
        ev.known[i, rng.permutation(8)[:k]] = rng.exponential(1.0, k)
    ev.caps = Aggregate("cvar", alpha=alpha)(ev.known) + rng.exponential(0.5, 200)
    v = ev.allowance(np.arange(200))
    for i in range(200):
        j = int(np.flatnonzero(ev.known[i] == 0)[0])
        for x, reaches in ((v[i] * (1 + 1e-9), True), (v[i] * (1 - 1e-9), False)):
            row = ev.known[i].copy()
            row[j] = x
            assert (Aggregate("cvar", alpha=alpha)(row) >= ev.caps[i]) == reaches


def same_trajectory_and_bounds(full, cut) -> None:
    """bee_colony's abandonment contract (docs/optimizer.md): the same trajectory, values
    that differ only where flagged as lower bounds, and then only downwards."""
    for key in ("population", "population_energies", "trials", "x", "history",
                "history_evals"):  # fmt: skip
        np.testing.assert_array_equal(full[key], cut[key])
    assert (full.fun, full.nfev, full.nit, full.scouts) == (cut.fun, cut.nfev, cut.nit, cut.scouts)
    assert full.stop_reason == cut.stop_reason
    assert cut.n_failed <= full.n_failed  # a trial stopped before it would fail is a loss
    assert full.n_abandoned == 0 and not full.history_is_lower_bound.any()
    low = cut.history_is_lower_bound
    assert cut.n_abandoned == int(low.sum()) > 0
    np.testing.assert_array_equal(full.history_values[~low], cut.history_values[~low])
    assert np.all(cut.history_values[low] <= full.history_values[low])


@pytest.fixture(scope="module")
def pool():
    with ProcessPoolExecutor(max_workers=2, mp_context=pool_context()) as ex:
        yield ex


def run_abc(p, plants, mode: str, abandon: bool, pool=None):
    """ABC on the problem: "vectorized" (what ``solve`` does with one worker), "immediate"
    (one candidate at a time, Karaboga's updating) or "pool" (2 processes)."""
    if mode == "vectorized":
        return solve(p, plants, abandon=abandon)
    f = RobustObjective(p, plants)
    o = p.optimizer
    kw = dict(colony_size=o.colony, max_cycles=o.max_cycles, rng=_rng(p), scale=p.scales,
              abandon=abandon)  # fmt: skip
    if mode == "pool":
        kw.update(workers=pool.map, updating="deferred")
    else:
        kw.update(updating="immediate")
    return bee_colony(f, p.bounds, **kw)


@pytest.mark.parametrize("mode", ["vectorized", "immediate", "pool"])
@pytest.mark.parametrize("agg", AGGREGATES, ids=lambda a: "-".join(map(str, a.values())))
def test_abc_is_the_same_with_and_without_abandonment(agg, mode, pool):
    p, plants = problem(agg)
    full = run_abc(p, plants, mode, abandon=False, pool=pool)
    cut = run_abc(p, plants, mode, abandon=True, pool=pool)
    same_trajectory_and_bounds(full, cut)
    if mode == "pool":  # and the same as serial evaluation
        same_trajectory_and_bounds(run_abc(p, plants, "vectorized", abandon=False), cut)


def test_abc_on_the_general_cost_is_the_same_with_and_without_abandonment():
    p, plants = problem({"kind": "cvar", "alpha": 0.75}, general=True)
    same_trajectory_and_bounds(solve(p, plants, abandon=False), solve(p, plants))


def test_abandonment_saves_runs_and_simulated_time():
    p, plants = problem({"kind": "cvar", "alpha": 0.75}, n=8)
    o = p.optimizer
    kw = dict(colony_size=o.colony, max_cycles=o.max_cycles, scale=p.scales,
              updating="deferred", vectorized=True, memoize=False)  # fmt: skip
    fa, fb = RobustObjective(p, plants), RobustObjective(p, plants)
    a = bee_colony(fa, p.bounds, abandon=False, rng=_rng(p), **kw)
    b = bee_colony(fb, p.bounds, rng=_rng(p), **kw)
    same_trajectory_and_bounds(a, b)
    assert fa.n_runs == a.nfev * len(plants) and fa.n_abandoned == fa.n_abandoned_runs == 0
    assert fb.n_runs < fa.n_runs and fb.simulated_time < fa.simulated_time
    assert 0 < fb.n_abandoned <= b.n_abandoned


def test_batch_rows_are_those_of_the_whole_product_bit_for_bit():
    p, plants = problem({"kind": "mean"}, n=3)
    G = GAINS[:4].copy()  # (lam, gamma_a): the controller's gains
    G[1, 0] = np.nan  # a non-finite row and a refused one keep their status
    G[2, 0] = 0.0
    kw = dict(plants=plants, objective=p.objective, integrator=p.integrator, grid=True)
    ref = p.references[0].signal
    whole = simulate_batch(p.plant, p.controller, ref, G, **kw)
    rows = np.array([11, 0, 4, 7, 5, 9])
    part = simulate_batch(p.plant, p.controller, ref, G, rows=rows, caps=np.full(6, 1e3), **kw)
    for key in ("objective", "metrics", "status", "x_grid", "u_grid"):
        np.testing.assert_array_equal(getattr(part, key), getattr(whole, key)[rows])
    assert set(part.status.tolist()) >= {int(Status.NONFINITE), int(Status.INVALID), 0}
    with pytest.raises(ValueError, match=r"rows must be indices in \[0, 12\)"):
        simulate_batch(p.plant, p.controller, ref, G, rows=[12], **kw)


def test_chunk_must_be_a_positive_integer():
    p, plants = problem({"kind": "mean"})
    for bad in (0, -1, 2.5, "4"):
        with pytest.raises(ValueError, match="chunk must be an integer >= 1"):
            RobustObjective(p, plants, chunk=bad)
