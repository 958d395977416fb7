"""The kernels compiled with the state size a constant (kernels/linalg.py: ``size_tag``)
compute exactly what the generic kernels compute: the same operations in the same order,
only with the loop bounds known to the compiler."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ehss.controllers import AdaptiveBackstepping
from ehss.controllers.pid import PID
from ehss.experiments.registry import resolve
from ehss.kernels import linalg
from ehss.objective import Objective
from ehss.plant import plant_from_name
from ehss.references import step
from ehss.simulate import Integrator, simulate, simulate_batch

PLANT = plant_from_name("vibrator-ground")
OBJ = Objective(t_final=0.5)


def _generic(monkeypatch):
    monkeypatch.setattr(linalg, "SPECIALISED_SIZES", ())


def test_size_tag_makes_the_size_part_of_the_type():
    assert 7 in linalg.SPECIALISED_SIZES
    assert linalg.size_tag(7) == (None,) * 7
    assert linalg.size_tag(3) is None  # the sliding mode's: the generic code
    assert linalg.size_tag(3 + PID().n_states) is None  # the PID's, too (kernels/linalg.py)


@pytest.mark.parametrize(
    "integrator",
    [resolve("table2").integrator(), Integrator("bdf"), Integrator("sdirk", bdf_startup=0.0)],
    ids=["table2", "bdf", "sdirk"],
)
@pytest.mark.parametrize("variant", ["paper", "certainty-equivalence"])
def test_specialised_runs_are_the_generic_runs_bit_for_bit(monkeypatch, integrator, variant):
    ctrl = AdaptiveBackstepping(variant=variant).with_gains([16.0, 4.13e-8])
    assert ctrl.n_states + 3 in linalg.SPECIALISED_SIZES
    ref = step(0.2)
    fast = simulate(PLANT, ctrl, ref, objective=OBJ, integrator=integrator)
    _generic(monkeypatch)
    slow = simulate(PLANT, ctrl, ref, objective=OBJ, integrator=integrator)
    assert fast.success and slow.success
    assert fast.stats["rhs_evaluations"] == slow.stats["rhs_evaluations"] > 100
    assert json.dumps(fast.metrics) == json.dumps(slow.metrics)  # floats by their repr
    np.testing.assert_array_equal(fast.x, slow.x)
    np.testing.assert_array_equal(fast.u, slow.u)


def test_specialised_batch_is_the_generic_batch_bit_for_bit(monkeypatch):
    ctrl = AdaptiveBackstepping()
    gains = [[16.0, 4.13e-8], [11.0, 1e-9], [9.0, 1e-10]]
    integ = resolve("table2").integrator()
    kw = dict(objective=OBJ, integrator=integ, grid=True)
    fast = simulate_batch(PLANT, ctrl, step(0.2), gains, **kw)
    _generic(monkeypatch)
    slow = simulate_batch(PLANT, ctrl, step(0.2), gains, **kw)
    assert fast.success.sum() >= 2  # (11, 1e-9) chatters: its verdict must agree too
    np.testing.assert_array_equal(fast.metrics, slow.metrics)
    np.testing.assert_array_equal(fast.x_grid, slow.x_grid)
    np.testing.assert_array_equal(fast.u_grid, slow.u_grid)


def test_a_size_tag_that_is_not_the_state_size_is_refused():
    """The specialised kernels index by len(dim): a mismatch would read past the arrays."""
    from ehss.kernels import METHOD_SDIRK, bdf_run, run_settings, sdirk_run
    from ehss.simulate import _prepare

    ctrl = PID()  # 5 states, run with the 7-state tag
    integ = Integrator("sdirk")
    pp, rp, cp, dp, x0, atol = _prepare(PLANT, ctrl, step(0.2), OBJ, integ)
    n_out = int(round(OBJ.t_final / OBJ.sample_dt))
    X, U, m = np.empty((n_out + 1, x0.size)), np.empty(n_out + 1), np.zeros(16)
    s = run_settings(integ, OBJ, method=METHOD_SDIRK)
    args = (x0, pp, rp, cp, dp, atol, s, X, U, m)
    for kernel in (sdirk_run, bdf_run):
        with pytest.raises(ValueError, match="size_tag"):
            kernel(*args, (None,) * 7)
