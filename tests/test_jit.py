"""The hot compiled functions run without numba's reference-counting runtime (ehss._jit)."""

from __future__ import annotations

import numba as nb
import numpy as np
import pytest

from ehss._jit import LEAF
from ehss.controllers import backstepping, registry
from ehss.kernels import bdf, common, linalg, rodas, sdirk
from ehss.plant import plant_rhs_acc, pressure_rate
from ehss.references import reference_eval

# What every RHS evaluation, Newton iteration and grid point of SDIRK and BDF calls.
HOT = (
    common.closed_loop, common.control_only, common.fd_jacobian, common._box_correction,
    common._check_state, common._rate_ok, common._track_u, registry.control_law,
    registry.project_states, backstepping.law, linalg._lu, linalg._solve, linalg._inverse,
    linalg._apply, linalg._norm, common._hermite, common._switch_time,
    bdf._change_d, common._dense, bdf._accept_d, bdf._restart_d, common._branch_after_step,
    common._hold_residual, common._zero_held, plant_rhs_acc, pressure_rate, reference_eval,
    common._record, common._u_coeffs, common._u_at, common._dense_x1, common.grid_size,
    sdirk._x1_coeffs, sdirk._x1_ok, sdirk._hermite_x1, sdirk._crossed_u,
    sdirk._record_crossed, sdirk._stages, sdirk._step_error, sdirk._attempt, bdf._predict,
    bdf._newton, bdf._step_error, bdf._locate, bdf._flip_branch, bdf._record_step,
    bdf._next_order, bdf._steps, sdirk._steps, rodas._stages, rodas._dense_to_grid,
)  # fmt: skip


def test_the_hot_path_is_compiled_without_reference_counting():
    """Each of these took about a dozen atomic reference-count updates per closed-loop
    evaluation with the runtime on (docs/numerics.md)."""
    on = [f.py_func.__qualname__ for f in HOT if f.targetoptions.get("_nrt", True)]
    assert on == []


def test_a_leaf_function_that_allocates_is_refused_at_compile_time():
    @nb.njit(**{**LEAF, "cache": False})
    def allocates(n):
        return np.empty(n).sum()

    @nb.njit(**{**LEAF, "cache": False})
    def indexes_a_view(x):  # views of an argument need no reference count of their own
        v = x[2:]
        return v[0] + v.shape[0]

    @nb.njit(cache=False)  # a law with a plain decorator, allocating nothing
    def plain(z, dz):
        dz[0] = -z[0]
        return z[0] * z[0] + z[1] * z[1]

    @nb.njit(cache=False)  # a law with a plain decorator that allocates a temporary
    def plain_allocating(z, dz):
        dz[0] = -z[0]
        return np.sum(z * z)

    @nb.njit(**{**LEAF, "cache": False})
    def dispatch(x, out):  # the registry's dispatch is LEAF: its callees compile as LEAF too
        return plain(x[1:], out[1:])

    @nb.njit(**{**LEAF, "cache": False})
    def dispatch_allocating(x, out):
        return plain_allocating(x[1:], out[1:])

    assert indexes_a_view(np.arange(5.0)) == 2.0 + 3
    out = np.zeros(3)
    assert dispatch(np.array([9.0, 2.0, 3.0]), out) == 13.0 and out[1] == -2.0
    with pytest.raises(nb.core.errors.NumbaError):
        dispatch_allocating(np.array([9.0, 2.0, 3.0]), out)
    with pytest.raises(nb.core.errors.NumbaError):
        allocates(3)
