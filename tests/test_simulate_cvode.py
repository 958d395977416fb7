"""The engine against an independent peer: SUNDIALS CVODE (BDF) on the same closed loop.

scipy Radau is the reference of tests/test_simulate.py; CVODE (variable-order BDF, another
family, another code base) checks the same numbers from outside scipy. Skipped where
scikit-sundae (the ``test`` / ``bench`` extra) is not installed.
"""

from __future__ import annotations

import numpy as np
import pytest

from ehss import references as R
from ehss.controllers import AdaptiveBackstepping
from ehss.kernels import closed_loop, control_only
from ehss.objective import Objective
from ehss.plant import plant_from_name
from ehss.simulate import Integrator, _prepare, simulate

sksundae = pytest.importorskip("sksundae")


def cvode_objective(plant, controller, reference, rtol):
    """Obj and e1 on the 0.01 s grid by CVODE at ``rtol`` (u = the law at the sampled state)."""
    objective, integrator = Objective(), Integrator()
    pp, rp, cp, dp, x0, atol = _prepare(plant, controller, reference, objective, integrator)

    def rhs(t, y, yp):
        closed_loop(t, y, pp, rp, cp, dp, yp)

    t = np.arange(2001) * 0.01
    sol = sksundae.cvode.CVODE(
        rhs, method="BDF", rtol=rtol, atol=atol * (rtol / integrator.rtol), max_num_steps=50_000
    ).solve(t, x0)
    assert sol.success, sol.message
    y = np.ascontiguousarray(sol.y)
    scratch = np.empty(x0.size)
    u = np.array([control_only(t[j], y[j], pp, rp, cp, dp, scratch) for j in range(t.size)])
    e1 = y[:, 0] - reference(t)[0]
    return float(np.sum(e1[1:] ** 2 + u[1:] ** 2)), e1


@pytest.mark.slow
@pytest.mark.parametrize(
    ("variant", "gains"),
    [("paper", (13.5585, 1e-10)), ("paper", (16.0, 1e-7)), ("certainty-equivalence", (9.0, 1e-9))],
)
def test_engine_matches_cvode(variant, gains):
    plant, ref = plant_from_name("vibrator-ground"), R.step(0.2)
    ctrl = AdaptiveBackstepping(variant=variant).with_gains(list(gains))
    obj_cv, e1_cv = cvode_objective(plant, ctrl, ref, 1e-9)
    res = simulate(plant, ctrl, ref)
    assert res.success
    assert abs(res.objective - obj_cv) <= 1e-6 * obj_cv
    np.testing.assert_allclose(res.e1, e1_cv, rtol=0, atol=1e-6)
