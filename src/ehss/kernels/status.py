"""Run status codes, shared by the compiled kernels and Python (one enum, one message each)."""

from __future__ import annotations

from enum import IntEnum

__all__ = ["Status", "MESSAGES"]


class Status(IntEnum):
    """Why a closed-loop run ended. Only ``OK`` is a success."""

    OK = 0
    PRESSURE = 1
    NONFINITE = 2
    UNDERFLOW = 3
    MAX_STEPS = 4
    SOLVER = 5
    ABANDONED = 6
    CHATTER = 7
    INVALID = 8


MESSAGES = {
    Status.OK: "ok",
    Status.PRESSURE: "load pressure |xi3| reached the supply/return difference P_d",
    Status.NONFINITE: "state or valve current became non-finite (NaN or inf): the loop diverged",
    Status.UNDERFLOW: "step size underflow: the integrator could not proceed",
    Status.MAX_STEPS: "step budget (Integrator.max_steps) exhausted",
    Status.SOLVER: "scipy solver failed",
    Status.ABANDONED: "abandoned: the partial objective reached its cap (a lower bound)",
    Status.CHATTER: (
        "chattering: the step rate after the start-up exceeded Integrator.max_step_rate"
    ),
    Status.INVALID: "gains the controller refuses (e.g. a negative gain): not run",
}

# Plain ints for the compiled kernels.
ST_OK = int(Status.OK)
ST_PRESSURE = int(Status.PRESSURE)
ST_NONFINITE = int(Status.NONFINITE)
ST_UNDERFLOW = int(Status.UNDERFLOW)
ST_MAXSTEPS = int(Status.MAX_STEPS)
ST_SOLVER = int(Status.SOLVER)
ST_ABANDONED = int(Status.ABANDONED)
ST_CHATTER = int(Status.CHATTER)
