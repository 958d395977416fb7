"""The paper's objective (MyEq888) and the other metrics (docs/interpretations.md, section 5).

    Obj = sum_{k=1..N} Gamma1 e1(t_k)^2 + Gamma2 u(t_k)^2,   t_k = k * sample_dt

with N = t_final / sample_dt = 2000 samples at 0.01 s over 20 s and Gamma1 = Gamma2 = 1.
A failed run scores +inf. The compiled kernels accumulate every metric on the fly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Objective", "METRICS", "METRIC_INDEX"]

# (name, unit, description), in the order of the kernels' metric vector.
METRICS = (
    ("objective", "m^2 + A^2", "Obj = sum Gamma1 e1^2 + Gamma2 u^2 on the sample grid"),
    ("sum_e1_sq", "m^2", "sum of e1^2 on the sample grid"),
    ("sum_u_sq", "A^2", "sum of u^2 on the sample grid"),
    ("ise", "m^2 s", "integral of e1^2 (rectangle rule on the grid)"),
    ("iae", "m s", "integral of |e1| (rectangle rule on the grid)"),
    ("late_max_abs_e1", "m", "max |e1| over t > t_late on the grid"),
    ("steady_state_e1", "m", "e1 at t_final"),
    ("max_abs_u", "A", "peak |u| over every accepted step (sees the first-ms spike)"),
    ("total_variation_u", "A", "sum |u(t_i+1) - u(t_i)| over accepted steps (chattering)"),
    ("peak_pressure_ratio", "1", "max |xi3| / P_d over accepted steps"),
    ("steps", "1", "accepted integrator steps"),
    ("rejected_steps", "1", "rejected integrator steps"),
    ("rhs_evaluations", "1", "right-hand-side evaluations"),
    (
        "status",
        "1",
        "ehss.kernels.Status: 0 ok, 1 pressure limit, 2 non-finite, 3 underflow, "
        "4 step budget, 5 scipy solver failed, 6 abandoned at its cap, 7 chattering (step "
        "rate above Integrator.max_step_rate), 8 gains the controller refuses (not run)",
    ),
    ("failure_time", "s", "time of failure (NaN if none)"),
    ("last_u", "A", "u at the last accepted step"),
)
METRIC_INDEX = {name: i for i, (name, _, _) in enumerate(METRICS)}


@dataclass(frozen=True)
class Objective:
    """Horizon, sampling and weights of the paper's Obj.

    Parameters
    ----------
    t_final : float
        Simulated horizon [s] (paper: 20).
    sample_dt : float
        Sample period of Obj [s] (paper: 0.01).
    weight_error, weight_control : float
        Gamma1 [1/m^2] and Gamma2 [1/A^2] (paper: 1, 1).
    t_late : float
        Start of the window of ``late_max_abs_e1`` [s].
    """

    t_final: float = 20.0
    sample_dt: float = 0.01
    weight_error: float = 1.0
    weight_control: float = 1.0
    t_late: float = 10.0

    def __post_init__(self):
        for name, unit in (("t_final", "s"), ("sample_dt", "s")):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(
                    f"Objective.{name} must be a finite number > 0 [{unit}], got {v!r}"
                )
        for name in ("weight_error", "weight_control", "t_late"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"Objective.{name} must be a finite number >= 0, got {v!r}")
        if self.sample_dt > self.t_final:
            raise ValueError(
                f"Objective.sample_dt ({self.sample_dt} s) must not exceed t_final "
                f"({self.t_final} s)"
            )

    @property
    def n_samples(self) -> int:
        return int(round(self.t_final / self.sample_dt))
