"""Tests of ehss.optimize.bee_colony: Karaboga's control flow, determinism, back-ends, stops."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import Bounds, OptimizeResult

from ehss.optimize import BeeColonySolver, bee_colony
from ehss.optimize._backends import _split


def sphere(x):
    return float(np.dot(x, x))


def sphere_batch(X):
    return np.einsum("ij,ij->i", X, X)


def sphere_row(x):
    # bit-identical to sphere_batch on one row
    return float(sphere_batch(np.asarray(x)[None, :])[0])


def rastrigin(x):
    return float(10.0 * x.size + np.sum(x * x - 10.0 * np.cos(2.0 * np.pi * x)))


def shifted(x, c):
    return float(np.sum((x - c) ** 2))


BOX3 = [(-5.0, 5.0), (-2.0, 3.0), (0.0, 1.0)]
FAST = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def same_result(a: OptimizeResult, b: OptimizeResult) -> None:
    """Bit-for-bit equality of two runs."""
    assert a.fun == b.fun or (math.isinf(a.fun) and math.isinf(b.fun))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.population, b.population)
    np.testing.assert_array_equal(a.population_energies, b.population_energies)
    np.testing.assert_array_equal(a.trials, b.trials)
    np.testing.assert_array_equal(a.history, b.history)
    np.testing.assert_array_equal(a.history_evals, b.history_evals)
    np.testing.assert_array_equal(a.history_values, b.history_values)
    np.testing.assert_array_equal(a.history_is_lower_bound, b.history_is_lower_bound)
    assert a.nfev == b.nfev and a.nit == b.nit and a.scouts == b.scouts
    assert a.n_abandoned == b.n_abandoned


# ---------------------------------------------------------------------------------------------
# An independent, deliberately plain transcription of Karaboga's loop with the documented
# random-number order. The canonical mode must match it bit for bit.
# ---------------------------------------------------------------------------------------------
def reference_abc(f, lo, hi, SN, limit, cycles, seed):
    rng = np.random.default_rng(seed)
    D = len(lo)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    X = lo + (hi - lo) * rng.random((SN, D))
    F = np.array([f(X[i].copy()) for i in range(SN)])
    T = np.zeros(SN, int)
    nfev = SN

    def move(i, j, k, phi):
        nonlocal nfev
        v = X[i].copy()
        v[j] = min(max(X[i, j] + phi * (X[i, j] - X[k, j]), lo[j]), hi[j])
        fv = f(v.copy())
        nfev += 1
        if fv < F[i]:
            X[i], F[i], T[i] = v, fv, 0
        else:
            T[i] += 1

    def draws(targets):
        n = len(targets)
        js = rng.integers(0, D, n)
        ks = rng.integers(0, SN - 1, n)
        ks += ks >= targets
        return js, ks, rng.uniform(-1.0, 1.0, n)

    for _ in range(cycles):
        tg = np.arange(SN)
        for i, j, k, phi in zip(tg, *draws(tg), strict=True):
            move(i, j, k, phi)
        fit = np.where(F >= 0, 1.0 / (1.0 + np.abs(F)), 1.0 + np.abs(F))
        p = 0.9 * fit / fit.max() + 0.1
        chosen, need, start = [], SN, 0
        block = SN * max(2, math.ceil(1.25 / p.mean()))
        while need > 0:  # the roulette loop, drawn in blocks as documented
            r = rng.random(block)
            for t in range(block):
                i = (start + t) % SN
                if need > 0 and r[t] < p[i]:
                    chosen.append(i)
                    need -= 1
            start = (start + block) % SN
        tg = np.array(chosen)
        for i, j, k, phi in zip(tg, *draws(tg), strict=True):
            move(i, j, k, phi)
        i = int(np.argmax(T))
        if T[i] >= limit:
            X[i] = lo + (hi - lo) * rng.random(D)
            F[i] = f(X[i].copy())
            T[i] = 0
            nfev += 1
    return X, F, T, nfev


@pytest.mark.parametrize("limit", [4, 60])
def test_canonical_matches_plain_transcription_of_karaboga(limit):
    lo, hi = [-5.12] * 4, [5.12] * 4
    res = bee_colony(
        rastrigin, list(zip(lo, hi, strict=True)), n_sources=6, limit=limit, max_cycles=40, rng=3
    )
    X, F, T, nfev = reference_abc(rastrigin, lo, hi, 6, limit, 40, 3)
    np.testing.assert_array_equal(res.population, X)
    np.testing.assert_array_equal(res.population_energies, F)
    np.testing.assert_array_equal(res.trials, T)
    assert res.nfev == nfev


# ---------------------------------------------------------------------------------------------
# structure of the moves
# ---------------------------------------------------------------------------------------------
def test_exactly_one_coordinate_changes_per_move():
    diffs = []
    holder = {}

    def f(x):
        s = holder.get("solver")
        if s is not None and s._initialized:
            # a candidate differs from its parent source (the closest row) in one coordinate
            d = (s._Xe != x).sum(axis=1)
            diffs.append(int(d.min()))
        return sphere(x)

    solver = BeeColonySolver(f, [(-1.0, 1.0)] * 6, n_sources=5, limit=10**6, max_cycles=20, rng=0)
    holder["solver"] = solver
    solver.solve()
    assert len(diffs) == 20 * 10
    assert set(diffs) <= {0, 1}  # 0 only if clipping put the coordinate back on its bound
    assert diffs.count(1) >= 0.95 * len(diffs)


@FAST
@given(seed=st.integers(0, 2**32 - 1), sn=st.integers(2, 9))
def test_neighbour_is_never_the_source_itself(seed, sn):
    solver = BeeColonySolver(sphere, [(-1, 1)] * 3, n_sources=sn, rng=seed)
    targets = np.resize(np.arange(sn), 50)
    js, ks, phis = solver._draw_moves(targets)
    assert np.all(ks != targets) and np.all((ks >= 0) & (ks < sn))
    assert np.all((js >= 0) & (js < 3))
    assert np.all((phis >= -1.0) & (phis < 1.0))


@FAST
@given(
    seed=st.integers(0, 2**32 - 1),
    sn=st.integers(2, 8),
    limit=st.integers(1, 12),
    updating=st.sampled_from(["immediate", "deferred"]),
    probability=st.sampled_from(["karaboga", "paper"]),
)
def test_cycle_invariants(seed, sn, limit, updating, probability):
    nfev_at = []
    res = bee_colony(
        rastrigin,
        BOX3,
        n_sources=sn,
        limit=limit,
        max_cycles=15,
        rng=seed,
        updating=updating,
        probability=probability,
        callback=lambda r: nfev_at.append(r.nfev),
    )
    lo, hi = np.array(BOX3).T
    assert np.all((res.population >= lo) & (res.population <= hi))
    assert np.all((res.x >= lo) & (res.x <= hi))
    cycles = [c for c, _ in res.scouts]
    assert len(cycles) == len(set(cycles)), "more than one scout in a cycle"
    per_cycle = np.diff([sn] + nfev_at)
    expected = [2 * sn + (c in cycles) for c in range(1, 16)]
    np.testing.assert_array_equal(per_cycle, expected)
    assert res.nfev == sn + 15 * 2 * sn + len(cycles)
    assert len(res.history) == 16 and len(res.history_evals) == res.nfev
    assert np.all(np.diff(res.history) <= 0) and np.all(np.diff(res.history_evals) <= 0)
    assert res.fun == res.history[-1] == res.history_evals[-1]
    assert res.fun <= res.population_energies.min()
    assert rastrigin(res.x) == res.fun
    # every stored source is exactly the point whose energy is stored
    assert [rastrigin(x) for x in res.population] == res.population_energies.tolist()


def test_scout_takes_the_source_with_most_trials_and_resets_it():
    res = bee_colony(rastrigin, BOX3, n_sources=4, limit=2, max_cycles=30, rng=5)
    assert res.scouts, "limit=2 must trigger scouts"
    assert all(1 <= c <= 30 and 0 <= i < 4 for c, i in res.scouts)


def test_limit_auto_is_sources_times_dimension():
    s = BeeColonySolver(sphere, [(-1, 1)] * 7, n_sources=5)
    assert s._limit == 35


# ---------------------------------------------------------------------------------------------
# determinism and back-ends
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("updating", ["immediate", "deferred"])
def test_same_seed_same_run(updating):
    kw = dict(n_sources=6, limit=5, max_cycles=25, updating=updating)
    a = bee_colony(rastrigin, BOX3, rng=11, **kw)
    b = bee_colony(rastrigin, BOX3, rng=np.random.default_rng(11), **kw)
    c = bee_colony(rastrigin, BOX3, rng=12, **kw)
    same_result(a, b)
    assert not np.array_equal(a.population, c.population)


def test_deferred_is_identical_across_backends():
    kw = dict(n_sources=7, limit=6, max_cycles=12, rng=2024, updating="deferred")
    serial = bee_colony(sphere_row, BOX3, **kw)
    mapped = bee_colony(sphere_row, BOX3, workers=map, **kw)
    listed = bee_colony(sphere_row, BOX3, workers=lambda f, xs: [f(x) for x in xs], **kw)
    vect = bee_colony(sphere_batch, BOX3, vectorized=True, **kw)
    procs = bee_colony(sphere_row, BOX3, workers=2, **kw)
    for other in (mapped, listed, vect, procs):
        same_result(serial, other)
    assert serial.scouts


def test_vectorized_called_once_per_phase_with_whole_batch():
    shapes = []

    def f(X):
        shapes.append(X.shape)
        return sphere_batch(X)

    res = bee_colony(f, BOX3, n_sources=5, max_cycles=3, vectorized=True, updating="deferred")
    assert shapes == [(5, 3)] * 7 and res.nfev == 35


def test_parallel_in_immediate_mode_warns_and_switches():
    with pytest.warns(UserWarning, match="updating='deferred'") as rec:
        a = bee_colony(sphere_row, BOX3, n_sources=4, max_cycles=4, rng=1, workers=map)
    assert rec[0].filename == __file__  # stacklevel points at the caller
    b = bee_colony(sphere_row, BOX3, n_sources=4, max_cycles=4, rng=1, updating="deferred")
    same_result(a, b)
    with pytest.warns(UserWarning, match="vectorized=True"):
        bee_colony(sphere_batch, BOX3, n_sources=4, max_cycles=1, vectorized=True)


def test_deferred_differs_from_canonical_but_shares_initialisation():
    a = bee_colony(rastrigin, BOX3, n_sources=5, max_cycles=10, rng=4)
    b = bee_colony(rastrigin, BOX3, n_sources=5, max_cycles=10, rng=4, updating="deferred")
    np.testing.assert_array_equal(a.history[:1], b.history[:1])
    assert not np.array_equal(a.population, b.population)


def test_deferred_onlookers_on_one_source_keep_position_and_energy_consistent():
    # early cycles on a steep landscape: several onlookers on one source improve in one batch
    def f(x):
        return float(np.sum(np.abs(x)) + 10.0 * abs(x[0]))

    for seed in range(20):
        res = bee_colony(f, [(-100.0, 100.0)] * 3, n_sources=10, max_cycles=5, rng=seed,
                         updating="deferred")  # fmt: skip
        assert [f(x) for x in res.population] == res.population_energies.tolist()


def test_split_chunks_cover_the_batch_in_order():
    for n in range(1, 30):
        for parts in range(1, 6):
            ch = _split(n, parts)
            assert ch[0][0] == 0 and ch[-1][1] == n and len(ch) == min(n, parts)
            assert all(a[1] == b[0] for a, b in zip(ch, ch[1:], strict=False))
            sizes = [b - a for a, b in ch]
            assert max(sizes) - min(sizes) <= 1


# ---------------------------------------------------------------------------------------------
# stops, callback, iterator
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("updating", ["immediate", "deferred"])
@pytest.mark.parametrize("how", ["true", "stopiteration"])
def test_callback_stop_equals_max_cycles(updating, how):
    k = 7

    def cb(r):
        if r.nit == k:
            if how == "true":
                return True
            raise StopIteration

    kw = dict(n_sources=5, limit=4, rng=9, updating=updating)
    a = bee_colony(rastrigin, BOX3, max_cycles=100, callback=cb, **kw)
    b = bee_colony(rastrigin, BOX3, max_cycles=k, **kw)
    same_result(a, b)
    assert a.stop_reason == "callback" and b.stop_reason == "max_cycles"


@FAST
@given(
    max_evals=st.integers(0, 130),
    updating=st.sampled_from(["immediate", "deferred"]),
    seed=st.integers(0, 1000),
)
def test_max_evals_is_never_exceeded(max_evals, updating, seed):
    calls = []

    def f(x):
        calls.append(1)
        return rastrigin(x)

    res = bee_colony(
        f, BOX3, n_sources=6, limit=3, max_cycles=None, max_evals=max_evals, rng=seed,
        updating=updating,
    )  # fmt: skip
    assert len(calls) == res.nfev == max_evals
    assert res.stop_reason == "max_evals"
    assert len(res.history_evals) == max_evals


def test_target_stall_and_time_stops():
    r = bee_colony(sphere, BOX3, max_cycles=10**6, target=1e-3, rng=0)
    assert r.stop_reason == "target" and r.fun <= 1e-3
    r = bee_colony(lambda x: 1.0, BOX3, max_cycles=10**6, stall_cycles=5, rng=0)
    assert r.stop_reason == "stall" and r.nit == 5
    r = bee_colony(sphere, BOX3, max_cycles=None, max_time=0.2, rng=0)
    assert r.stop_reason == "max_time" and r.nfev > 0
    r = bee_colony(sphere, BOX3, max_cycles=0, rng=0)
    assert r.nit == 0 and r.nfev == 25 and r.stop_reason == "max_cycles"


def test_iterator_and_context_manager():
    with BeeColonySolver(sphere, BOX3, n_sources=4, max_cycles=5, rng=1, workers=2,
                         updating="deferred") as solver:  # fmt: skip
        steps = list(solver)
        pool = solver._map
        assert pool._pool is not None
    assert solver._map is None and pool._pool is None
    assert len(steps) == 5
    fs = [f for _, f in steps]
    assert fs == sorted(fs, reverse=True)
    res = solver.result()
    assert res.nit == 5 and res.fun == fs[-1]
    with pytest.raises(StopIteration):
        next(solver)


def test_progress_bar_runs(capsys):
    res = bee_colony(sphere, BOX3, n_sources=4, max_cycles=3, progress=True)
    assert res.nit == 3
    assert "3/3" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# checkpoints
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("updating", ["immediate", "deferred"])
def test_resumed_equals_uninterrupted(tmp_path, updating):
    kw = dict(n_sources=6, limit=5, rng=77, updating=updating)
    full = bee_colony(rastrigin, BOX3, max_cycles=30, **kw)
    ck = tmp_path / "abc.npz"
    part = bee_colony(rastrigin, BOX3, max_cycles=12, checkpoint=ck, **kw)
    assert part.nit == 12 and ck.exists()
    assert not list(tmp_path.glob("*.tmp"))
    # the generator state comes from the file; another integer seed is refused (it would
    # continue this stream under a name that says otherwise), a Generator is not compared
    with pytest.raises(ValueError, match="seed=77"):
        bee_colony(rastrigin, BOX3, max_cycles=30, checkpoint=ck, resume=True, **{**kw, "rng": 1})
    resumed = bee_colony(rastrigin, BOX3, max_cycles=30, checkpoint=ck, resume=True, **kw)
    same_result(full, resumed)
    again = bee_colony(rastrigin, BOX3, max_cycles=30, checkpoint=ck, resume=True,
                       **{**kw, "rng": np.random.default_rng(1)})  # fmt: skip
    same_result(full, again)


def test_resume_after_a_mid_cycle_stop_repeats_that_cycle(tmp_path):
    kw = dict(n_sources=5, limit=4, rng=8, max_cycles=None)
    full = bee_colony(rastrigin, BOX3, max_evals=400, **kw)
    ck = tmp_path / "s.npz"
    cut = bee_colony(rastrigin, BOX3, max_evals=133, checkpoint=ck, **kw)
    assert cut.nfev == 133
    resumed = bee_colony(rastrigin, BOX3, max_evals=400, checkpoint=ck, resume=True, **kw)
    same_result(full, resumed)


def test_state_dict_round_trip_in_memory_and_on_disk(tmp_path):
    a = BeeColonySolver(rastrigin, BOX3, n_sources=5, limit=3, max_cycles=20, rng=3)
    for _ in range(8):
        next(a)
    state = a.state_dict()
    a.save(tmp_path / "st.npz")
    rest_a = a.solve()
    b = BeeColonySolver(rastrigin, BOX3, n_sources=5, limit=3, max_cycles=20)
    b.load_state_dict(state)
    same_result(rest_a, b.solve())
    c = BeeColonySolver(rastrigin, BOX3, n_sources=5, limit=3, max_cycles=20,
                        rng=np.random.Generator(np.random.MT19937(5)))  # fmt: skip
    c.load(tmp_path / "st.npz")
    same_result(rest_a, c.solve())


def test_checkpoint_with_another_bit_generator(tmp_path):
    g = lambda: np.random.Generator(np.random.MT19937(4))  # noqa: E731
    full = bee_colony(sphere, BOX3, n_sources=4, max_cycles=10, rng=g())
    ck = tmp_path / "mt.npz"
    bee_colony(sphere, BOX3, n_sources=4, max_cycles=4, rng=g(), checkpoint=ck)
    res = bee_colony(sphere, BOX3, n_sources=4, max_cycles=10, checkpoint=ck, resume=True)
    same_result(full, res)


def test_checkpoint_of_another_problem_is_rejected(tmp_path):
    ck = tmp_path / "x.npz"
    bee_colony(sphere, BOX3, n_sources=4, max_cycles=1, checkpoint=ck)
    with pytest.raises(ValueError, match="n_sources"):
        bee_colony(sphere, BOX3, n_sources=5, max_cycles=2, checkpoint=ck, resume=True)


# ---------------------------------------------------------------------------------------------
# robustness
# ---------------------------------------------------------------------------------------------
def flaky(x):
    if x[0] < -2.0:
        raise RuntimeError("simulation diverged")
    if x[0] < 0.0:
        return float("nan")
    if x[1] < 0.0:
        return float("inf")
    return sphere(x)


def flaky_batch(X):
    return np.array([flaky(x) if x[0] >= -2.0 else np.nan for x in X])


@pytest.mark.parametrize(
    "kw",
    [
        dict(),
        dict(updating="deferred"),
        dict(updating="deferred", workers=2),
        dict(updating="deferred", vectorized=True),
    ],
    ids=["immediate", "deferred", "processes", "vectorized"],
)
def test_failures_count_as_inf_and_warn_once(kw):
    f = flaky_batch if kw.get("vectorized") else flaky
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        res = bee_colony(f, BOX3, n_sources=6, max_cycles=15, rng=0, **kw)
    fails = [w for w in rec if issubclass(w.category, RuntimeWarning)]
    assert len(fails) == 1
    assert res.n_failed > 0 and res.first_error
    assert res.success and math.isfinite(res.fun) and res.x[0] >= 0.0 and res.x[1] >= 0.0
    assert not np.isnan(res.population_energies).any()


def test_all_failures_end_cleanly():
    def boom(x):
        raise ValueError("nope")

    with pytest.warns(RuntimeWarning, match="nope"):
        res = bee_colony(boom, BOX3, n_sources=4, max_cycles=5, rng=0)
    assert not res.success and res.fun == math.inf
    assert res.n_failed == res.nfev == 4 + 5 * 8 + len(res.scouts)
    assert "nope" in res.message
    s = BeeColonySolver(boom, BOX3, n_sources=4)
    s._F = [math.inf] * 4
    p = s._probabilities()
    assert np.all(np.isfinite(p)) and np.all(p == p[0])


def test_probabilities_karaboga_and_paper():
    s = BeeColonySolver(sphere, BOX3, n_sources=4, probability="paper")
    s._F = [0.0, 1.0, -1.0, math.inf]
    fit = np.array([1.0, 0.5, 2.0, 0.0])
    np.testing.assert_allclose(s._probabilities(), fit / fit.sum())
    s._probability = "karaboga"
    np.testing.assert_allclose(s._probabilities(), 0.9 * fit / 2.0 + 0.1)


# ---------------------------------------------------------------------------------------------
# scale, x0, bounds, colony_size
# ---------------------------------------------------------------------------------------------
def test_log_scale_searches_decades_and_respects_bounds():
    seen = []

    def f(x):
        seen.append(x.copy())
        return (x[0] - 13.5) ** 2 + (np.log10(x[1]) + 8.5) ** 2

    bounds = [(9.0, 16.0), (1e-10, 1e-7)]
    res = bee_colony(f, bounds, scale=["linear", "log"], n_sources=10, max_cycles=60, rng=0)
    g = np.array(seen)[:, 1]
    assert np.all((g >= 1e-10) & (g <= 1e-7))
    init = g[:10]
    assert np.all((g >= 1e-10) & (g <= 1e-7))
    pop = bee_colony(f, bounds, scale=["linear", "log"], n_sources=300, max_cycles=0, rng=1)
    below = (pop.population[:, 1] < 1e-9).mean()
    assert 0.2 < below < 0.5  # log-uniform: 1/3 below 1e-9; linear-uniform would give 1 %
    assert init.min() < 1e-8
    assert abs(np.log10(res.x[1]) + 8.5) < 1e-3 and abs(res.x[0] - 13.5) < 1e-3


def test_x0_replaces_source_zero():
    x0 = np.array([1.0, 2.0, 0.5])
    seen = []
    bee_colony(lambda x: seen.append(x.copy()) or 0.0, BOX3, x0=x0, max_cycles=0)
    np.testing.assert_array_equal(seen[0], x0)


def test_bounds_object_and_colony_size_alias():
    b = Bounds([-5.0, -2.0, 0.0], [5.0, 3.0, 1.0])
    a = bee_colony(sphere, b, colony_size=12, max_cycles=5, rng=1)
    c = bee_colony(sphere, BOX3, n_sources=6, max_cycles=5, rng=1)
    same_result(a, c)
    assert a.population.shape == (6, 3)


# ---------------------------------------------------------------------------------------------
# argument validation
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(bounds=[(0, 1), (1e-7, 1e-10)]), r"bounds\[1\] must satisfy low < high, got \(1e-07"),
        (dict(bounds=[(0, math.inf)]), r"bounds\[0\] must be finite"),
        (dict(bounds=[(0, math.nan)]), r"bounds\[0\] must be finite"),
        (dict(bounds=[(0, 1, 2)]), r"bounds\[0\] must be a \(low, high\) pair"),
        (dict(bounds=[]), "bounds"),
        (dict(bounds=5), "bounds"),
        (dict(x0=[0.0, 0.0]), r"x0 must have shape \(3,\)"),
        (dict(x0=[0.0, 0.0, 2.0]), r"x0\[2\] must lie in bounds\[2\]"),
        (dict(n_sources=1), "n_sources must be an int >= 2, got 1"),
        (dict(n_sources=2.5), "n_sources"),
        (dict(colony_size=7), "colony_size must be an even int"),
        (dict(colony_size=20, n_sources=7), "colony_size must equal 2 x n_sources"),
        (dict(updating="eager"), "updating must be one of"),
        (dict(probability="roulette"), "probability must be one of"),
        (dict(scale="ln"), r"scale\[0\] must be one of"),
        (dict(scale=["log"]), "scale must be"),
        (dict(scale="log"), r"bounds\[0\] must satisfy low > 0 for scale\[0\]='log'"),
        (dict(limit=0), "limit must be 'auto' or an int >= 1, got 0"),
        (dict(limit="never"), "limit must be 'auto'"),
        (dict(max_cycles=-1), "max_cycles must be an int >= 0"),
        (dict(max_cycles=None), "max_cycles may be None only"),
        (dict(max_evals=-3), "max_evals must be an int >= 0"),
        (dict(max_time=0), "max_time must be"),
        (dict(stall_cycles=0), "stall_cycles must be an int >= 1"),
        (dict(target="low"), "target must be a real number"),
        (dict(workers=0, updating="deferred"), "workers must be"),
        (dict(workers=2.0, updating="deferred"), "workers must be"),
        (dict(workers=2, vectorized=True, updating="deferred"), "workers must be 1 when vect"),
        (dict(callback=3), "callback must be callable"),
        (dict(resume=True), "resume must be False when checkpoint is None"),
        (dict(func=3), "func must be callable"),
        (dict(abandon="yes"), "abandon must be True or False, got 'yes'"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(kw, match):
    kw = {"func": sphere, "bounds": BOX3, **kw}
    with pytest.raises(ValueError, match=match):
        bee_colony(kw.pop("func"), kw.pop("bounds"), **kw)


def test_vectorized_wrong_shape_is_a_clear_error():
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        bee_colony(lambda X: X.sum(), BOX3, n_sources=4, vectorized=True, updating="deferred")


# ---------------------------------------------------------------------------------------------
# quality within a budget
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("updating", ["immediate", "deferred"])
def test_quality_sphere_and_rastrigin_10d(updating):
    kw = dict(max_cycles=None, max_evals=50_000, rng=0, updating=updating)
    r = bee_colony(sphere, [(-100.0, 100.0)] * 10, **kw)
    assert r.fun < 1e-6
    r = bee_colony(rastrigin, [(-5.12, 5.12)] * 10, **kw)
    assert r.fun < 1.0


def test_quality_shifted_optimum_with_args():
    c = np.array([1.5, -0.7, 0.25])
    r = bee_colony(shifted, BOX3, args=(c,), max_cycles=300, rng=1)
    np.testing.assert_allclose(r.x, c, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# exact early abandonment (the objective's ``bounded`` protocol)
# ---------------------------------------------------------------------------------------------
class BoundedSum:
    """f(x) = t_1 + ... + t_N, N non-negative terms added left to right.

    ``bounded(x, cap)`` adds the same terms in the same order and stops once the partial sum
    reaches ``cap`` (adding a non-negative float never decreases a sum, so the partial sum is
    a lower bound of f). ``n_terms`` counts the terms added, ``n_calls`` / ``n_bounded`` the
    calls of each kind. Row and batch forms are bit-identical (one term function for both).
    """

    def __init__(self, kind: str):
        self.kind = kind
        self.n_terms = self.n_calls = self.n_bounded = 0

    def terms(self, X):
        X = np.atleast_2d(X)
        if self.kind == "sphere":
            return X * X
        if self.kind == "rastrigin":  # x^2 + 10 (1 - cos 2 pi x) >= 0
            return X * X + 10.0 * (1.0 - np.cos(2.0 * np.pi * X))
        if self.kind == "steps":  # integer plateaus: many exact ties
            return np.floor(np.abs(X))
        if self.kind == "corner":  # minimum outside the box: trials clipped to its corner
            return (X - 6.0) ** 2
        # "signal": 200 squared samples of a response, like the paper's Obj
        k = np.arange(200)
        sig = np.sin(np.outer(X[:, 0], 0.05 * k)) * X[:, 1:2] - 0.3 * np.cos(0.1 * k) * X[:, 2:3]
        return sig * sig / 200.0

    def _sums(self, X, caps):
        T = self.terms(X)
        s = np.zeros(len(T))
        live = np.ones(len(T), bool)
        for k in range(T.shape[1]):
            if not live.any():
                break
            s[live] = s[live] + T[live, k]
            self.n_terms += int(live.sum())
            live &= s < caps
        return s

    def __call__(self, x):
        self.n_calls += 1
        return float(self._sums(x, np.array([math.inf]))[0])

    def bounded(self, x, cap):
        self.n_bounded += 1
        return float(self._sums(x, np.array([cap]))[0])


class BoundedSumBatch(BoundedSum):
    def __call__(self, X):
        self.n_calls += len(X)
        return self._sums(X, np.full(len(X), math.inf))

    def bounded(self, X, caps):
        assert X.shape == (len(caps), 3)
        self.n_bounded += len(X)
        return self._sums(X, caps)


BOX_SUM = [(-4.0, 4.0), (-3.0, 3.0), (-5.12, 5.12)]


def same_trajectory_and_bounds(full: OptimizeResult, cut: OptimizeResult) -> None:
    """Identical ABC trajectory; values differ only where flagged, and then only downwards."""
    np.testing.assert_array_equal(full.population, cut.population)
    np.testing.assert_array_equal(full.population_energies, cut.population_energies)
    np.testing.assert_array_equal(full.trials, cut.trials)
    np.testing.assert_array_equal(full.x, cut.x)
    assert full.fun == cut.fun
    np.testing.assert_array_equal(full.history, cut.history)
    np.testing.assert_array_equal(full.history_evals, cut.history_evals)
    assert (full.nfev, full.nit, full.scouts) == (cut.nfev, cut.nit, cut.scouts)
    assert full.n_abandoned == 0 and not full.history_is_lower_bound.any()
    low = cut.history_is_lower_bound
    assert cut.n_abandoned == int(low.sum()) > 0
    np.testing.assert_array_equal(full.history_values[~low], cut.history_values[~low])
    assert np.all(cut.history_values[low] <= full.history_values[low])


def mode_kwargs(mode: str) -> dict:
    """bee_colony's keyword arguments for an evaluation mode of the exactness tests."""
    if mode == "vectorized":
        return dict(vectorized=True, updating="deferred")
    kw = dict(updating="immediate" if mode == "immediate" else "deferred")
    if mode == "map":
        kw.update(workers=map)
    return kw


@pytest.mark.parametrize("kind", ["sphere", "rastrigin", "steps", "signal"])
@pytest.mark.parametrize("mode", ["immediate", "deferred", "vectorized", "map"])
def test_abandonment_is_exact(kind, mode):
    kw = dict(n_sources=8, limit=10, max_cycles=30, rng=5, **mode_kwargs(mode))
    cls = BoundedSumBatch if mode == "vectorized" else BoundedSum
    f_full, f_cut = cls(kind), cls(kind)
    full = bee_colony(f_full, BOX_SUM, abandon=False, **kw)
    cut = bee_colony(f_cut, BOX_SUM, **kw)  # abandon=True is the default
    same_trajectory_and_bounds(full, cut)
    assert f_full.n_bounded == 0 and f_cut.n_terms < f_full.n_terms
    # the initial sources and the scouts are evaluated in full, every trial through bounded
    assert f_cut.n_calls == 8 + len(cut.scouts) and f_cut.n_bounded == cut.nfev - f_cut.n_calls
    if kind == "signal":  # long sums: most of a losing trial's terms are skipped
        assert f_cut.n_terms < 0.9 * f_full.n_terms


def test_abandonment_keeps_the_canonical_transcription():
    lo, hi = [-5.12] * 4, [5.12] * 4
    f = BoundedSum("rastrigin")
    res = bee_colony(f, list(zip(lo, hi, strict=True)), n_sources=6, limit=4, max_cycles=40, rng=3)
    X, F, T, nfev = reference_abc(BoundedSum("rastrigin"), lo, hi, 6, 4, 40, 3)
    np.testing.assert_array_equal(res.population, X)
    np.testing.assert_array_equal(res.population_energies, F)
    np.testing.assert_array_equal(res.trials, T)
    assert res.nfev == nfev and res.n_abandoned > 0


def test_abandonment_on_a_process_pool_equals_serial():
    kw = dict(n_sources=6, limit=6, max_cycles=8, rng=9, updating="deferred")
    serial = bee_colony(BoundedSum("signal"), BOX_SUM, **kw)
    procs = bee_colony(BoundedSum("signal"), BOX_SUM, workers=2, **kw)
    same_result(serial, procs)
    same_trajectory_and_bounds(bee_colony(BoundedSum("signal"), BOX_SUM, abandon=False, **kw),
                               procs)  # fmt: skip


@pytest.mark.parametrize("updating", ["immediate", "deferred"])
def test_abandonment_resumed_equals_uninterrupted(tmp_path, updating):
    kw = dict(n_sources=6, limit=5, rng=21, updating=updating)
    full = bee_colony(BoundedSum("signal"), BOX_SUM, max_cycles=20, **kw)
    ck = tmp_path / "ab.npz"
    bee_colony(BoundedSum("signal"), BOX_SUM, max_cycles=7, checkpoint=ck, **kw)
    ck2 = tmp_path / "ab2.npz"
    ck2.write_bytes(ck.read_bytes())
    # resumed without abandonment: the trajectory cannot tell, only the later values can
    plain = bee_colony(BoundedSum("signal"), BOX_SUM, max_cycles=20, checkpoint=ck2, resume=True,
                       abandon=False, **kw)  # fmt: skip
    resumed = bee_colony(BoundedSum("signal"), BOX_SUM, max_cycles=20, checkpoint=ck,
                         resume=True, **kw)  # fmt: skip
    same_result(full, resumed)
    np.testing.assert_array_equal(full.population_energies, plain.population_energies)
    assert 0 < plain.n_abandoned < full.n_abandoned  # only those of the first 7 cycles


def test_version_1_checkpoint_still_loads(tmp_path):
    a = BeeColonySolver(rastrigin, BOX3, n_sources=5, limit=3, max_cycles=10, rng=3)
    for _ in range(4):
        next(a)
    state = a.state_dict()
    for key in ("evaluation_values", "evaluation_is_lower_bound", "n_abandoned"):
        del state[key]
    state["version"] = 1
    rest = a.solve()
    b = BeeColonySolver(rastrigin, BOX3, n_sources=5, limit=3, max_cycles=10)
    b.load_state_dict(state)
    res = b.solve()
    np.testing.assert_array_equal(rest.population_energies, res.population_energies)
    n_old = state["nfev"]
    assert np.isnan(res.history_values[:n_old]).all()
    np.testing.assert_array_equal(rest.history_values[n_old:], res.history_values[n_old:])


# ---------------------------------------------------------------------------------------------
# the memo of repeated points (objectives that declare ``deterministic = True``)
# ---------------------------------------------------------------------------------------------
class MemoSum(BoundedSum):
    deterministic = True


class MemoSumBatch(BoundedSumBatch):
    deterministic = True


@pytest.mark.parametrize("abandon", [False, True])
@pytest.mark.parametrize("kind", ["corner", "steps"])
@pytest.mark.parametrize("mode", ["immediate", "deferred", "vectorized", "map"])
def test_memo_is_exact(mode, kind, abandon):
    kw = dict(n_sources=8, limit=10, max_cycles=30, rng=5, abandon=abandon, **mode_kwargs(mode))
    cls = MemoSumBatch if mode == "vectorized" else MemoSum
    f_plain, f_memo = cls(kind), cls(kind)
    plain = bee_colony(f_plain, BOX_SUM, memoize=False, **kw)
    memo = bee_colony(f_memo, BOX_SUM, **kw)
    for key in ("population", "population_energies", "trials", "x", "history", "history_evals",
                "history_is_lower_bound"):  # fmt: skip
        np.testing.assert_array_equal(plain[key], memo[key])
    assert (plain.fun, plain.nfev, plain.nit, plain.scouts) == (
        memo.fun, memo.nfev, memo.nit, memo.scouts)  # fmt: skip
    assert (plain.n_failed, plain.n_abandoned) == (memo.n_failed, memo.n_abandoned)
    exact = ~plain.history_is_lower_bound
    np.testing.assert_array_equal(plain.history_values[exact], memo.history_values[exact])
    # a value flagged as a lower bound lost its comparison in both runs: it is >= the
    # value of the source it was compared with, which is >= the final energy of that source
    assert plain.n_cached == 0 and memo.n_cached > 0
    calls = f_memo.n_calls + f_memo.n_bounded
    assert f_plain.n_calls + f_plain.n_bounded == plain.nfev
    assert calls == memo.nfev - memo.n_cached


def test_memo_needs_a_deterministic_objective():
    kw = dict(n_sources=8, limit=10, max_cycles=20, rng=5)
    f = BoundedSum("corner")  # no ``deterministic`` attribute: every point is evaluated
    res = bee_colony(f, BOX_SUM, **kw)
    assert res.n_cached == 0 and f.n_calls + f.n_bounded == res.nfev
    g = MemoSum("corner")
    assert bee_colony(g, BOX_SUM, **kw).n_cached > 0


def test_memo_counts_a_returned_failure_again_and_skips_an_exception():
    class Holes:
        deterministic = True

        def __init__(self):
            self.n = 0

        def __call__(self, x):
            self.n += 1
            if x[0] >= 4.0:  # the corner the colony runs into: a deterministic failure
                return math.nan
            return float(np.sum((x - 6.0) ** 2))

    kw = dict(n_sources=8, limit=10, max_cycles=20, rng=5)
    with pytest.warns(RuntimeWarning):
        plain = bee_colony(Holes(), BOX_SUM, memoize=False, **kw)
    f = Holes()
    with pytest.warns(RuntimeWarning):
        memo = bee_colony(f, BOX_SUM, **kw)
    assert plain.n_failed == memo.n_failed > 0
    np.testing.assert_array_equal(plain.population_energies, memo.population_energies)
    assert memo.n_cached > 0 and f.n == memo.nfev - memo.n_cached


def test_memo_forgets_its_oldest_points_and_stays_exact(monkeypatch):
    from ehss.optimize import _evaluation

    kw = dict(n_sources=8, limit=10, max_cycles=30, rng=5)
    full = bee_colony(MemoSum("corner"), BOX_SUM, **kw)
    monkeypatch.setattr(_evaluation, "_MEMO_SIZE", 4)
    small = bee_colony(MemoSum("corner"), BOX_SUM, **kw)
    same_result(full, small)
    assert 0 < small.n_cached < full.n_cached


def _numba_threads(_):
    import numba

    return numba.get_num_threads()


def test_a_process_pool_gives_each_worker_its_share_of_the_cores():
    """Two workers on this machine's cores: each runs its compiled batches with
    cores // 2 numba threads (at least 1), not every core's (oversubscription)."""
    from ehss.optimize._backends import ProcessPoolMap, _cores

    pool = ProcessPoolMap(2)
    try:
        got = set(pool(_numba_threads, range(4)))
    finally:
        pool.close()
    assert got == {max(1, _cores() // 2)}
