"""ClosedLoopObjective.bounded: the engine's cap gives exact values below it and lower
bounds at or above it, and ABC on the closed loop follows the same trajectory with it."""

from __future__ import annotations

import numpy as np

from ehss import references as R
from ehss.controllers import AdaptiveBackstepping
from ehss.objective import Objective
from ehss.optimize import bee_colony
from ehss.plant import plant_from_name
from ehss.simulate import Integrator
from ehss.tuning import ClosedLoopObjective

SHORT = Objective(t_final=2.0)  # 200 samples: enough for the start-up and the settling
GAINS = np.array([[9.0, 1e-10], [13.5585, 1e-10], [16.0, 1e-7], [11.0, 3e-9]])


def make(variant="paper"):
    return ClosedLoopObjective(
        plant_from_name("vibrator-ground"), AdaptiveBackstepping(variant=variant),
        R.step(0.2), objective=SHORT, integrator=Integrator(max_steps=20_000),
    )  # fmt: skip


def test_bounded_is_exact_below_the_cap_and_a_lower_bound_above():
    f = make()
    full = f(GAINS)
    assert np.isfinite(full).all() and f.n_abandoned == 0
    assert f.simulated_time == 4 * SHORT.t_final
    for scale in (0.3, 1.0, 1.0 + 1e-12, 3.0, np.inf):
        caps = full * scale
        f.n_abandoned, f.simulated_time = 0, 0.0
        v = f.bounded(GAINS, caps)
        below = full < caps
        np.testing.assert_array_equal(v[below], full[below])  # bit for bit
        assert np.all((v[~below] >= caps[~below]) & (v[~below] <= full[~below]))
        assert f.n_abandoned == int((~below).sum())
        # a run abandoned before its last sample integrates less closed-loop time
        assert (f.simulated_time < 4 * SHORT.t_final) == (scale < 1.0)
    assert f.bounded(GAINS[1], full[1] * 0.5) >= full[1] * 0.5  # a single row gives a float
    assert f.bounded(GAINS[1], np.inf) == full[1]


def test_abc_on_the_closed_loop_is_the_same_with_and_without_abandonment():
    # the memo off: each abandoned trial is then one run the objective stopped at its cap
    kw = dict(n_sources=5, max_cycles=3, rng=7, updating="deferred", vectorized=True,
              scale=("linear", "log"), memoize=False)  # fmt: skip
    bounds = [(9.0, 16.0), (1e-10, 1e-7)]
    fa, fb = make(), make()
    a = bee_colony(fa, bounds, abandon=False, **kw)
    b = bee_colony(fb, bounds, **kw)
    for key in ("population", "population_energies", "trials", "x", "history", "history_evals"):
        np.testing.assert_array_equal(a[key], b[key])
    assert (a.fun, a.nfev, a.scouts) == (b.fun, b.nfev, b.scouts)
    assert b.n_abandoned == fb.n_abandoned > 0 and fa.n_abandoned == 0
    assert fb.simulated_time < fa.simulated_time


def test_abc_on_the_closed_loop_is_the_same_with_and_without_the_memo():
    # Table 2's setting in small: the optimum sits on the lambda bound, so clipped trials
    # repeat their sources, and the memo answers them without a simulation.
    kw = dict(n_sources=6, max_cycles=8, rng=11, vectorized=True, updating="deferred",
              scale=("linear", "log"))  # fmt: skip
    bounds = [(9.0, 16.0), (1e-10, 1e-7)]
    fa, fb = make(), make()
    assert ClosedLoopObjective.deterministic is True
    a = bee_colony(fa, bounds, memoize=False, **kw)
    b = bee_colony(fb, bounds, **kw)
    for key in ("population", "population_energies", "trials", "x", "history", "history_evals",
                "history_is_lower_bound"):  # fmt: skip
        np.testing.assert_array_equal(a[key], b[key])
    exact = ~a.history_is_lower_bound
    np.testing.assert_array_equal(a.history_values[exact], b.history_values[exact])
    assert (a.fun, a.nfev, a.scouts, a.n_failed, a.n_abandoned) == (
        b.fun, b.nfev, b.scouts, b.n_failed, b.n_abandoned)  # fmt: skip
    assert a.n_cached == 0 and b.n_cached > 0
    # every answer from the memo is one closed-loop run less
    assert fa.n_calls == a.nfev and fb.n_calls == b.nfev - b.n_cached
