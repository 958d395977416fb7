"""Compiled integrators of the closed loop (private; the public entry is :mod:`ehss.simulate`).

One module per method, sharing :mod:`.common` (closed loop, measured signals, output grid,
objective and metrics on the fly, failure checks), :mod:`.linalg` and :mod:`.status`:

- :mod:`.sdirk` -- SDIRK4 with simplified Newton;
- :mod:`.bdf` -- variable-order BDF/NDF, box-constrained Newton for the estimates;
- :mod:`.rodas` -- Rosenbrock RODAS 4(3);
- :mod:`.fixed` -- RK4 at a fixed step, and the zero-order-hold digital controller;
- :mod:`.batch` -- many rows (gains x scenarios) in one thread-parallel call;
- :mod:`.settings` -- a run's numerical settings as one vector with named slots, and the
  table of integration methods.

Non-smooth terms (|h|, sign(u), the projection) are left to the step-size control: a step
that straddles a kink has a large error estimate and is rejected and shortened.
"""

from __future__ import annotations

from .batch import batch_run
from .bdf import bdf_run
from .common import (
    M_IAE,
    M_ISE,
    M_LATE,
    M_NREJ,
    M_NRHS,
    M_NSTEP,
    M_OBJ,
    M_PMAX,
    M_SE1,
    M_SS,
    M_STATUS,
    M_SU2,
    M_TFAIL,
    M_TV,
    M_UMAX,
    M_UPREV,
    N_METRICS,
    PRESSURE_MARGIN,
    _check_state,
    _init_metrics,
    _record,
    _track_u,
    closed_loop,
    control_only,
)
from .fixed import LANES, fixed_run, noise_table, zoh_lanes
from .linalg import SPECIALISED_SIZES, size_tag
from .rodas import rodas_run
from .sdirk import sdirk_run
from .settings import (
    ADAPTIVE_METHODS,
    METHOD_BDF,
    METHOD_CODES,
    METHOD_FIXED,
    METHOD_RODAS,
    METHOD_SDIRK,
    S_CAP,
    S_DT,
    S_HOLD,
    S_METHOD,
    S_NSEED,
    S_T_FINAL,
    run_settings,
)
from .status import MESSAGES, Status

# The compiled single-run kernel of each error-controlled method code.
ADAPTIVE_KERNELS = {METHOD_SDIRK: sdirk_run, METHOD_BDF: bdf_run, METHOD_RODAS: rodas_run}

__all__ = [
    "batch_run", "sdirk_run", "bdf_run", "rodas_run", "fixed_run", "closed_loop", "control_only",
    "Status", "MESSAGES", "N_METRICS", "PRESSURE_MARGIN", "SPECIALISED_SIZES", "size_tag",
    "METHOD_SDIRK", "METHOD_FIXED", "METHOD_RODAS", "METHOD_BDF", "ADAPTIVE_METHODS",
    "METHOD_CODES", "ADAPTIVE_KERNELS", "run_settings", "S_CAP", "S_DT", "S_HOLD", "S_METHOD",
    "S_NSEED", "S_T_FINAL", "LANES", "noise_table", "zoh_lanes",
    "M_OBJ", "M_SE1", "M_SU2", "M_ISE", "M_IAE", "M_LATE", "M_SS", "M_UMAX", "M_TV", "M_PMAX",
    "M_NSTEP", "M_NREJ", "M_NRHS", "M_STATUS", "M_TFAIL", "M_UPREV",
    "_check_state", "_init_metrics", "_record", "_track_u",
]  # fmt: skip
