"""Multi-objective tuning: Pareto utilities, the MOABC and ``kind = "pareto"`` problems.

pymoo is a test dependency here (the NSGA-II baseline and an independent hypervolume): these
tests fail, not skip, without it (``pip install 'ehss[pareto]'``).
"""

from __future__ import annotations

import json
import logging
import math

import numpy as np
import pytest

from ehss.optimize.mo_bee_colony import MOBeeColonySolver, mo_bee_colony
from ehss.optimize.pareto import (
    ReferencePointError,
    crowding_distance,
    hypervolume,
    knee_point,
    nondominated_mask,
    nondominated_sort,
    truncate_by_crowding,
)
from ehss.tuning.pareto import (
    ParetoObjective,
    ParetoProblemError,
    check_front,
    gains_from_front,
    is_pareto_file,
    load_pareto_problem,
    pareto_problem_from_dict,
    run_pareto_tuning,
    simulate_front_point,
    solve_pareto,
    tune_command,
)


# ------------------------------------------------------------------------------------------
# test functions (module level: picklable for process pools)
# ------------------------------------------------------------------------------------------
def zdt1(X):
    X = np.atleast_2d(X)
    f1 = X[:, 0]
    g = 1.0 + 9.0 * X[:, 1:].mean(axis=1)
    return np.column_stack([f1, g * (1.0 - np.sqrt(f1 / g))])


def zdt2(X):
    X = np.atleast_2d(X)
    f1 = X[:, 0]
    g = 1.0 + 9.0 * X[:, 1:].mean(axis=1)
    return np.column_stack([f1, g * (1.0 - (f1 / g) ** 2)])


def dtlz2(X):
    g = ((X[:, 2:] - 0.5) ** 2).sum(axis=1)
    a, b = X[:, 0] * np.pi / 2, X[:, 1] * np.pi / 2
    return np.column_stack([(1 + g) * np.cos(a) * np.cos(b), (1 + g) * np.cos(a) * np.sin(b),
                            (1 + g) * np.sin(a)])  # fmt: skip


def zdt1_row(x):
    return zdt1(x[None, :])[0]


def zdt1_row_failing(x):
    if x[1] > 0.9:
        raise RuntimeError("diverged")
    return zdt1_row(x)


def zdt1_mostly_failing(x):
    if x[0] < 0.9:
        raise RuntimeError("diverged")
    return zdt1_row(x)


ZDT_REF = [1.1, 1.1]


def nsga2_hv(f, n_var, evals, seed):
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    class P(Problem):
        def __init__(self):
            super().__init__(n_var=n_var, n_obj=2, xl=0.0, xu=1.0)

        def _evaluate(self, x, out, *args, **kwargs):
            out["F"] = f(x)

    res = minimize(P(), NSGA2(pop_size=100), ("n_eval", evals), seed=seed, verbose=False)
    return hypervolume(res.F, ZDT_REF)


# ------------------------------------------------------------------------------------------
# Pareto utilities
# ------------------------------------------------------------------------------------------
def test_sort_crowding_and_knee_on_a_known_set():
    F = np.array([[1, 5], [2, 3], [3, 2], [5, 1], [3, 4], [4, 4], [6, 6], [np.nan, 0]])
    rank = nondominated_sort(F)
    assert rank.tolist() == [0, 0, 0, 0, 1, 2, 3, 4]
    assert nondominated_mask(F).tolist() == [True] * 4 + [False] * 4
    cd = crowding_distance(F[:4])
    assert math.isinf(cd[0]) and math.isinf(cd[3])
    assert cd[1] == pytest.approx(2 / 4 + 3 / 4) and cd[2] == pytest.approx(3 / 4 + 2 / 4)
    # the front (0, 1), (0.2, 0.2), (1, 0): the knee is the bulge
    assert knee_point([[0, 1], [0.2, 0.2], [1, 0], [0.6, 0.1]]) == 1
    keep = truncate_by_crowding(np.array([[0, 1], [0.5, 0.5], [0.51, 0.49], [1, 0]]), 3)
    assert keep.tolist() in ([0, 1, 3], [0, 2, 3])


def test_hypervolume_is_exact_against_pymoo_in_2_and_3_objectives():
    from pymoo.indicators.hv import HV

    rng = np.random.default_rng(5)
    for M in (2, 3):
        for _ in range(5):
            P = rng.random((40, M))
            ref = np.full(M, 1.2)
            assert hypervolume(P, ref) == pytest.approx(HV(ref_point=ref)(P), rel=1e-12)
    # a box by hand: one point (0.5, 0.5) with ref (1, 2): 0.5 x 1.5
    assert hypervolume([[0.5, 0.5]], [1.0, 2.0]) == pytest.approx(0.75, rel=1e-15)
    with pytest.raises(ReferencePointError, match="dominated by no point"):
        hypervolume([[2.0, 2.0]], [1.0, 1.0])
    assert hypervolume([[2.0, 2.0]], [1.0, 1.0], require_dominated=False) == 0.0


# ------------------------------------------------------------------------------------------
# the MOABC
# ------------------------------------------------------------------------------------------
def test_moabc_matches_nsga2_on_zdt_at_a_small_budget():
    # 30 variables, 6 000 evaluations, one seed: the MOABC's hypervolume (ref (1.1, 1.1)) is
    # at least 98 % of NSGA-II's (measured: above it on both; docs/pareto.md has the 25 000
    # evaluation comparison over 5 seeds)
    for f in (zdt1, zdt2):
        res = mo_bee_colony(f, [(0.0, 1.0)] * 30, 2, max_evals=6000, rng=1, vectorized=True)
        assert res.nfev == 6000
        ours = hypervolume(res.fun, ZDT_REF)
        theirs = nsga2_hv(f, 30, 6000, 1)
        assert ours >= 0.98 * theirs, (f.__name__, ours, theirs)


def test_moabc_on_three_objectives_against_nsga2():
    # DTLZ2, 12 variables, 4 000 evaluations, one seed, ref (1.1, 1.1, 1.1): at least 98 %
    # of NSGA-II's hypervolume (measured above it at 10 000 evaluations on seeds 0 and 1)
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    class P(Problem):
        def __init__(self):
            super().__init__(n_var=12, n_obj=3, xl=0.0, xu=1.0)

        def _evaluate(self, x, out, *args, **kwargs):
            out["F"] = dtlz2(x)

    res = mo_bee_colony(dtlz2, [(0.0, 1.0)] * 12, 3, max_evals=4000, rng=0, vectorized=True)
    theirs = minimize(P(), NSGA2(pop_size=100), ("n_eval", 4000), seed=0, verbose=False).F
    ref = [1.1] * 3
    assert hypervolume(res.fun, ref) >= 0.98 * hypervolume(theirs, ref)


@pytest.mark.slow
def test_moabc_within_2_percent_of_nsga2_on_zdt_at_25000_evaluations():
    for f in (zdt1, zdt2):
        ours = [
            hypervolume(
                mo_bee_colony(f, [(0.0, 1.0)] * 30, 2, max_evals=25000, rng=s, vectorized=True).fun,
                ZDT_REF,
            )
            for s in range(5)
        ]
        theirs = [nsga2_hv(f, 30, 25000, s) for s in range(5)]
        assert np.mean(ours) >= 0.98 * np.mean(theirs), (f.__name__, ours, theirs)


def _same(a, b):
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.fun, b.fun)
    np.testing.assert_array_equal(a.population_energies, b.population_energies)
    np.testing.assert_array_equal(a.trials, b.trials)
    assert a.nfev == b.nfev and a.nit == b.nit and a.scouts == b.scouts


KW = dict(n_sources=8, archive_size=12, max_cycles=12, limit=2, rng=7)
BOX = [(0.0, 1.0)] * 5


def test_moabc_determinism_and_back_ends():
    serial = mo_bee_colony(zdt1_row, BOX, 2, **KW)
    _same(serial, mo_bee_colony(zdt1_row, BOX, 2, **KW))
    _same(serial, mo_bee_colony(zdt1, BOX, 2, vectorized=True, **KW))
    _same(serial, mo_bee_colony(zdt1_row, BOX, 2, workers=2, **KW))
    assert serial.scouts  # limit 2: scouts fly, and the back-ends agree on them
    other = mo_bee_colony(zdt1_row, BOX, 2, **{**KW, "rng": 8})
    assert not np.array_equal(other.fun, serial.fun)


def test_moabc_dask_equals_serial():
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                 dashboard_address=None, silence_logs=logging.ERROR) as cluster,
        distributed.Client(cluster) as client,
    ):  # fmt: skip
        _same(mo_bee_colony(zdt1_row, BOX, 2, **KW),
              mo_bee_colony(zdt1_row, BOX, 2, workers=client, **KW))  # fmt: skip


def test_moabc_resumed_equals_uninterrupted(tmp_path):
    full = mo_bee_colony(zdt1_row, BOX, 2, **KW)
    ckpt = tmp_path / "mo.ckpt.npz"
    stopped = mo_bee_colony(zdt1_row, BOX, 2, checkpoint=ckpt, callback=lambda r: r.nit >= 5,
                            **KW)  # fmt: skip
    assert stopped.stop_reason == "callback" and stopped.nit == 5
    resumed = mo_bee_colony(zdt1_row, BOX, 2, checkpoint=ckpt, resume=True, **KW)
    _same(full, resumed)
    # a budget cut inside a cycle leaves the boundary state: the resumed run repeats it
    kw = {**KW, "max_cycles": None, "max_evals": 150}
    full = mo_bee_colony(zdt1_row, BOX, 2, **kw)
    with MOBeeColonySolver(zdt1_row, BOX, 2, checkpoint=ckpt, **kw) as s:
        for _ in range(4):
            next(s)
    resumed = mo_bee_colony(zdt1_row, BOX, 2, checkpoint=ckpt, resume=True, **kw)
    _same(full, resumed)
    assert full.nfev == 150
    with pytest.raises(ValueError, match="budget"):
        MOBeeColonySolver(zdt1_row, BOX, 2, checkpoint=ckpt, resume=True, **KW)


def test_moabc_failures_and_bad_arguments():
    with pytest.warns(RuntimeWarning, match="diverged"):
        res = mo_bee_colony(zdt1_row_failing, BOX, 2, **KW)
    assert res.n_failed > 0 and np.isfinite(res.fun).all()
    # every initial source fails (no archive, no guide yet); the scouts find the feasible strip
    with (
        pytest.warns(RuntimeWarning, match="diverged"),
        MOBeeColonySolver(zdt1_mostly_failing, BOX, 2, **{**KW, "rng": 5, "max_cycles": 40}) as s,
    ):
        next(s)
        assert len(s.result().fun) == 0 and s.result().n_failed == 8
        res = s.solve()
    assert len(res.fun) > 0 and (res.x[:, 0] >= 0.9).all() and res.scouts
    for kw, match in (
        (dict(n_objectives=1), "n_objectives"),
        (dict(max_cycles=None), "max_cycles or max_evals"),
        (dict(modification_rate=(0.5, 2.0)), "modification_rate"),
        (dict(workers=2, vectorized=True), "workers must be 1"),
        (dict(bounds=[(1.0, 0.0)]), "low < high"),
    ):
        args = {"func": zdt1_row, "bounds": BOX, "n_objectives": 2, **KW, **kw}
        with pytest.raises(ValueError, match=match):
            MOBeeColonySolver(**args)


# ------------------------------------------------------------------------------------------
# Pareto problems on the servo loop
# ------------------------------------------------------------------------------------------
def _problem(**objective) -> dict:
    return {
        "controller": {"name": "adaptive-backstepping",
                       "settings": {"variant": "certainty-equivalence"},
                       "tune": {"lam": {}, "gamma_a": {}}},
        "objective": {"kind": "pareto", "t_final": 1.0,
                      "objectives": [{"metric": "obj_tracking"},
                                     {"metric": "total_variation_u"}], **objective},
        "optimizer": {"colony": 8, "max_cycles": 3, "seed": 3},
    }  # fmt: skip


def test_obj_terms_add_up_to_obj():
    d = _problem(objectives=[{"metric": "obj_tracking"}, {"metric": "obj_effort"},
                             {"metric": "obj"}])  # fmt: skip
    F = ParetoObjective(pareto_problem_from_dict(d))(np.array([[13.0, 1e-9], [10.0, 1e-8]]))
    np.testing.assert_allclose(F[:, 0] + F[:, 1], F[:, 2], rtol=1e-12)


def test_pareto_tuning_writes_a_front_that_re_simulates(tmp_path):
    toml = tmp_path / "p.toml"
    toml.write_text(
        '[controller]\nname = "adaptive-backstepping"\n[controller.settings]\n'
        'variant = "certainty-equivalence"\n[controller.tune.lam]\n[controller.tune.gamma_a]\n'
        '[objective]\nkind = "pareto"\nt_final = 1.0\n[[objective.objectives]]\n'
        'metric = "obj_tracking"\n[[objective.objectives]]\nmetric = "max_abs_u"\n'
        "[optimizer]\ncolony = 8\nmax_cycles = 3\nseed = 3\n"
    )
    assert is_pareto_file(toml)
    problem = load_pareto_problem(toml)
    out = tmp_path / "out"
    rec = run_pareto_tuning(problem, out, log=lambda m: None)
    for name in ("front.csv", "front.json", "front.png", "best.json", "problem.resolved.json",
                 "report.md", "optimizer.ckpt.npz"):  # fmt: skip
        assert (out / name).exists(), name

    def strict(name):
        raise ValueError(name)

    front = json.loads((out / "front.json").read_text(), parse_constant=strict)
    assert front["hypervolume"] > 0 and len(front["points"]) == len(rec["points"]) >= 2
    assert front["nfev"] == problem.budget() == 4 * (1 + 2 * 3)
    assert np.all(check_front(problem, out / "front.json") == 0.0)  # bit for bit
    best = json.loads((out / "best.json").read_text())
    assert best["point"] == front["knee"]
    ctrl = gains_from_front(problem, out / "front.json", front["knee"])
    assert ctrl.gains.as_dict()["lam"] == best["gains"]["lam"]
    # the resolved problem reads back to the same problem, and the run resumes to itself
    again = load_pareto_problem(out / "problem.resolved.json")
    assert again.to_dict() == problem.to_dict()
    assert (
        run_pareto_tuning(problem, out, resume=True, log=lambda m: None)["points"]
        == (front["points"])
    )
    assert simulate_front_point(toml, out / "front.json", 0, tmp_path / "sim",
                                log=lambda m: None) == 0  # fmt: skip
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert summary["objectives"] == summary["objectives_stored"]
    with pytest.raises(ValueError, match="--point"):
        gains_from_front(problem, out / "front.json", len(front["points"]))


def test_pareto_nsga2_baseline_runs_through_the_same_problem():
    problem = pareto_problem_from_dict(_problem())
    res = solve_pareto(problem, method="nsga2")
    assert res.nfev == problem.budget() and res.fun.shape[1] == 2 and len(res.fun) >= 1


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (dict(objectives=[{"metric": "ise"}]), "needs 2 or 3 objectives"),
        (dict(objectives=[{"metric": "ise"}] * 4), "needs 2 or 3 objectives"),
        (
            dict(objectives=[{"metric": "ise"}, {"metric": "peak_curent"}]),
            "unknown metric 'peak_curent'",
        ),
        (
            dict(objectives=[{"metric": "ise"}, {"metric": "iae", "aggregate": "mean"}]),
            "no \\[uncertainty\\] table",
        ),
        (dict(reference_point=[1.0]), "objective.reference_point"),
        (dict(kind="paretto"), "did you mean 'pareto'"),
        (dict(terms={"obj": 1.0}), "objective.terms"),
    ],
)
def test_bad_pareto_problems_name_the_key(change, match):
    with pytest.raises(ParetoProblemError, match=match):
        pareto_problem_from_dict(_problem(**change), source="p.toml")
    assert issubclass(ParetoProblemError, ValueError)  # the CLI's exit 2


def test_a_reference_point_no_point_dominates_is_an_error_after_the_front(tmp_path):
    problem = pareto_problem_from_dict(_problem(reference_point=[1e-12, 1e-12]), "p.toml")
    with pytest.raises(ReferencePointError, match="objective.reference_point"):
        run_pareto_tuning(problem, tmp_path, log=lambda m: None)
    front = json.loads((tmp_path / "front.json").read_text())
    assert front["hypervolume"] is None and front["points"]
    assert issubclass(ReferencePointError, ValueError)


def test_the_example_is_a_pareto_problem_and_table2_is_not():
    from pathlib import Path

    examples = Path(__file__).resolve().parents[1] / "examples"
    p = load_pareto_problem(examples / "pareto.toml")
    assert p.labels == ["obj_tracking", "total_variation_u"] and p.budget() == 25 * 81
    assert not is_pareto_file(examples / "table2.toml")


def test_tune_command_and_simulate_from_best_json(tmp_path):
    toml = tmp_path / "p.toml"
    toml.write_text(
        '[controller]\nname = "adaptive-backstepping"\n[controller.settings]\n'
        'variant = "certainty-equivalence"\n[controller.tune.lam]\n[controller.tune.gamma_a]\n'
        '[objective]\nkind = "pareto"\nt_final = 1.0\n[[objective.objectives]]\n'
        'metric = "obj_tracking"\n[[objective.objectives]]\nmetric = "total_variation_u"\n'
        "[optimizer]\ncolony = 8\nmax_cycles = 2\n"
    )
    lines = []
    out = tmp_path / "out"
    code = tune_command(toml, out, colony=6, seed=4, log=lambda m: None, echo=lines.append)
    assert code == 0 and "knee point" in lines[0]
    front = json.loads((out / "front.json").read_text())
    assert front["nfev"] == 3 * (1 + 2 * 2) and front["seed"] == 4
    with pytest.raises(ValueError, match="--colony"):
        tune_command(toml, out, colony=5)
    # best.json leads to its front and its point (the knee)
    assert simulate_front_point(toml, out / "best.json", None, tmp_path / "s",
                                log=lambda m: None) == 0  # fmt: skip
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert summary["point"] == front["knee"]
    assert summary["objectives"] == summary["objectives_stored"]


def test_servo_front_is_the_same_on_every_back_end():
    problem = pareto_problem_from_dict(_problem())
    batch = solve_pareto(problem)  # one vectorized simulate_batch call per phase
    procs = solve_pareto(problem, workers=2)  # row by row in a process pool
    np.testing.assert_array_equal(batch.x, procs.x)
    np.testing.assert_array_equal(batch.fun, procs.fun)
    assert batch.nfev == procs.nfev == problem.budget()


def test_objectives_aggregate_over_the_scenarios_each_its_own_way():
    from ehss.uncertainty.stats import Aggregate

    d = _problem(objectives=[{"metric": "obj_tracking", "aggregate": "worst"},
                             {"metric": "max_abs_u", "aggregate": "cvar", "alpha": 0.5},
                             {"metric": "iae", "aggregate": "nominal"}])  # fmt: skip
    d["uncertainty"] = {"sampler": "lhs", "n": 4, "seed": 1,
                        "parameter": [{"name": "params.mass", "relative": 0.2}]}  # fmt: skip
    problem = pareto_problem_from_dict(d)
    f = ParetoObjective(problem)
    assert len(f.plants) == 5  # the nominal plant first (for the nominal objective), then 4
    X = np.array([[13.0, 1e-9], [10.0, 1e-8]])
    V = f.run_values(X)
    F = f(X)
    np.testing.assert_array_equal(F[:, 0], V[:, 1:, 0].max(axis=1))
    np.testing.assert_array_equal(F[:, 1], Aggregate("cvar", 0.5)(V[:, 1:, 1], axis=-1))
    np.testing.assert_array_equal(F[:, 2], V[:, 0, 2])
    # the default aggregate is the [uncertainty] table's (mean without one there)
    d["objective"]["objectives"] = [{"metric": "ise"}, {"metric": "iae"}]
    assert [s.label for s in pareto_problem_from_dict(d).objectives] == ["ise[mean]", "iae[mean]"]


def test_command_line_pareto_bad_input_exits_2_and_writes_nothing(tmp_path):
    """``ehss tune`` on a pareto problem with one objective, and ``ehss simulate --point``
    without a pareto problem: one named error each, exit 2, no output folder."""
    import subprocess
    import sys
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "examples" / "pareto.toml").read_text()
    one = text.replace('[[objective.objectives]]\nmetric = "total_variation_u"', "")
    assert one != text
    bad = tmp_path / "one.toml"
    bad.write_text(one)
    cases = [
        (["tune", str(bad), "--out", str(tmp_path / "o1")], "objective"),
        (["simulate", "--point", "2", "--out", str(tmp_path / "o2")], "--point"),
    ]
    for argv, needle in cases:
        proc = subprocess.run([sys.executable, "-m", "ehss", *argv], capture_output=True,
                              text=True)  # fmt: skip
        assert proc.returncode == 2, proc.stderr
        assert needle in proc.stderr and "Traceback" not in proc.stderr
        assert not (tmp_path / argv[-1]).exists()
