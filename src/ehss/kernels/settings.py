"""The numerical settings of a run as one float64 vector with named slots, and the table of
integration methods.

Every run kernel takes its scalar settings (horizon, objective grid and weights, tolerance,
step limits, fixed step, method) as one vector ``s`` built by :func:`run_settings`; the
kernels read a slot by its name (``s[S_RTOL]``). Counts and flags are stored as floats and
read back with ``int(...)`` or ``!= 0.0`` (exact: every count is far below 2^53).
"""

from __future__ import annotations

import math

import numpy as np

# Horizon [s], objective grid step [s], stored samples per objective sample, start of the
# late-error window [s], weights of e1^2 and u^2 in Obj, objective cap (inf: none), whether
# the states and u are stored on the grid (1) or only scored (0).
S_T_FINAL, S_DT_OBJ, S_REFINE, S_T_LATE, S_G1, S_G2, S_CAP, S_STORE = range(8)
# Error-controlled methods: rtol [1], first and largest step [s], step budget, chattering
# recogniser [steps/s] (inf: off), SDIRK's BDF start-up [s] (0: none).
S_RTOL, S_H_INIT, S_H_MAX, S_MAX_STEPS, S_MAX_RATE, S_STARTUP = range(8, 14)
# Fixed-step kernel: step [s], zero-order hold (1) or RK4 with the law in every stage (0),
# RK4 substeps of the plant per hold period; the method's code (``METHOD_CODES``).
S_DT, S_HOLD, S_NSUB, S_METHOD = range(14, 18)
# The zero-order hold's shared sensor-noise table: the seed its draws were made with (-1:
# none, every draw computed in the run; kernels/fixed.py).
S_NSEED = 18
N_SETTINGS = 19

# Codes of the compiled kernels (kernels/batch.py dispatches on them).
METHOD_SDIRK, METHOD_FIXED, METHOD_RODAS, METHOD_BDF = 0, 1, 2, 3
# Every ``Integrator.method``, in the order the documentation lists them, and the code of
# the compiled kernel that runs it: None for ``auto`` (the controller's choice) and for
# ``radau`` (scipy, not compiled). ``rk4`` and the zero-order hold share the fixed-step kernel.
METHOD_CODES = {
    "auto": None,
    "sdirk": METHOD_SDIRK,
    "bdf": METHOD_BDF,
    "rodas": METHOD_RODAS,
    "rk4": METHOD_FIXED,
    "radau": None,
}
# The error-controlled methods and their codes.
ADAPTIVE_METHODS = {
    name: code for name, code in METHOD_CODES.items() if code not in (None, METHOD_FIXED)
}


def run_settings(
    integrator, objective, *, method: int | None, refine: int = 1, store: bool = True,
    cap: float = math.inf, dt: float = 1.0, hold: bool = False,
) -> np.ndarray:  # fmt: skip
    """The settings vector of a run from an ``Integrator`` and an ``Objective``.

    ``method``: a code of ``METHOD_CODES`` (None: no compiled kernel); ``refine``: stored
    samples per objective sample; ``store``: keep the states and u on the grid; ``cap``:
    objective cap (inf: none); ``dt`` [s] and ``hold``: the fixed-step kernel's step and
    zero-order hold.
    """
    s = np.empty(N_SETTINGS)
    s[S_T_FINAL] = objective.t_final
    s[S_DT_OBJ] = objective.sample_dt
    s[S_REFINE] = int(refine)
    s[S_T_LATE] = objective.t_late
    s[S_G1] = objective.weight_error
    s[S_G2] = objective.weight_control
    s[S_CAP] = cap
    s[S_STORE] = 1.0 if store else 0.0
    s[S_RTOL] = integrator.rtol
    s[S_H_INIT] = integrator.h_init
    s[S_H_MAX] = integrator.h_max
    s[S_MAX_STEPS] = int(integrator.max_steps)
    s[S_MAX_RATE] = float(integrator.max_step_rate)
    s[S_STARTUP] = float(integrator.bdf_startup)
    s[S_DT] = dt
    s[S_HOLD] = 1.0 if hold else 0.0
    s[S_NSUB] = int(integrator.zoh_substeps)
    s[S_METHOD] = -1 if method is None else method
    s[S_NSEED] = -1.0
    return s
