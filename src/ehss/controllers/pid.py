"""Position PID: the industrial baseline every servo-hydraulic axis runs.

::

    e   = r - xi1                                    position error [m]
    w'  = (xi1 - w) / tau_d                          first-order filter of the position
    u_c = kp e + ki I - kd (xi1 - w) / tau_d + u_ff  commanded current [A]
    u   = sat(u_c, current_limit)
    u_ff = feedforward * S r' / (k sqrt(P_d / 2))    valve current for the reference speed

The derivative acts on the filtered measurement, not on the error (no derivative kick at a
step of r); ``kd (xi1 - w) / tau_d`` is the output of kd s / (tau_d s + 1) on xi1.
The feedforward uses the design model (S, k, P_d at half load pressure): ``feedforward =
1`` commands the flow that moves the piston at r' with no load.

Anti-windup against the valve current limit ``current_limit`` (the controller's knowledge
of the plant's ``Plant.current_limit``; None = no limit):

- ``clamping``: I' = 0 while the output saturates and e would drive it further;
- ``back-calculation``: I' = e + (u - u_c) / (ki T_t), T_t = ``tracking_time``;
- ``none``: I' = e (winds up; kept to show the effect).

=========  ==========================================  ============  ==============
gain       meaning                                     unit          default bounds
=========  ==========================================  ============  ==============
kp         proportional gain                           A/m           [0.005, 1]
ki         integral gain                               A/(m s)       [1e-3, 30]
kd         derivative gain                             A s/m         [1e-7, 1e-3]
tau_d      derivative filter time constant             s             [1e-4, 0.1]
=========  ==========================================  ============  ==============

States: I (integral of e) [m s] and w (filtered position) [m]; I(0) = 0, w(0) = xi1(0).
Bounds: the valve's velocity gain k sqrt(P_d/2)/S is about 132 m/s per A for Table 1, so
kp = 0.1 A/m puts the position loop near 13 rad/s. On the vibrator-ground plant with
d = 0.1 m/s (measured on the 0.2 m step and the sum of sines): kp = 0.03-0.2 A/m with
kd <= 1e-4 A s/m is stable; kp >= 0.1 A/m with kd = 1e-3 A s/m, or ki = 3 A/(m s) with
kd = 1e-3, drives the load pressure to P_d. The box spans those regions (unstable
candidates are recorded failures); the defaults are a stable hand tuning. With integral
action the constant disturbance leaves no steady-state error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numba as nb
import numpy as np

from .._jit import LEAF
from ..plant import P_K, P_PD, P_S, PAPER, EHSSParams
from .base import Controller, Gains, check_design, check_sample_period

__all__ = ["PIDGains", "PID"]

I_CODE, I_KP, I_KI, I_KD, I_TAU, I_FF, I_UMAX, I_AW, I_TT = range(9)
N_PID = 9
ANTI_WINDUP = ("clamping", "back-calculation", "none")


@dataclass(frozen=True)
class PIDGains(Gains):
    """kp [A/m], ki [A/(m s)], kd [A s/m] and the derivative filter tau_d [s]."""

    kp: float = 0.1
    ki: float = 0.3
    kd: float = 1e-5
    tau_d: float = 1e-3

    NAMES: ClassVar[tuple[str, ...]] = ("kp", "ki", "kd", "tau_d")
    BOUNDS: ClassVar[tuple[tuple[float, float], ...]] = (
        (0.005, 1.0), (1e-3, 30.0), (1e-7, 1e-3), (1e-4, 0.1),
    )  # fmt: skip
    SCALES: ClassVar[tuple[str, ...]] = ("log", "log", "log", "log")
    UNITS: ClassVar[tuple[str, ...]] = ("A/m", "A/(m s)", "A s/m", "s")

    def __post_init__(self):
        self._check_positive(allow_zero=("ki", "kd"))


@dataclass(frozen=True)
class PID(Controller):
    """Position PID with a filtered derivative, anti-windup and optional feedforward.

    Parameters
    ----------
    gains : PIDGains
    feedforward : float
        Weight [1] of the reference-velocity feedforward (0 = none, 1 = full).
    current_limit : float or None
        The valve current limit the anti-windup acts against [A]; None = no limit.
    anti_windup : {"clamping", "back-calculation", "none"}
    tracking_time : float
        T_t of back-calculation [s].
    sample_period : float or None
        Zero-order-hold period [s]; None runs the law continuously.
    design : EHSSParams
        Model constants of the feedforward (S, k, P_d); Table 1 by default.
    label : str
    """

    gains: PIDGains = field(default_factory=PIDGains)
    feedforward: float = 0.0
    current_limit: float | None = None
    anti_windup: str = "clamping"
    tracking_time: float = 0.05
    sample_period: float | None = None
    design: EHSSParams = PAPER
    label: str = "PID"

    name: ClassVar[str] = "pid"
    title: ClassVar[str] = "position PID with filtered derivative and anti-windup"
    gains_type: ClassVar[type] = PIDGains
    gain_slots: ClassVar[tuple[int, ...]] = (I_KP, I_KI, I_KD, I_TAU)

    def __post_init__(self):
        if not isinstance(self.gains, PIDGains):
            raise ValueError(f"gains must be PIDGains, got {type(self.gains).__name__}")
        if self.anti_windup not in ANTI_WINDUP:
            raise ValueError(f"anti_windup must be one of {ANTI_WINDUP}, got {self.anti_windup!r}")
        if not (math.isfinite(self.feedforward) and 0 <= self.feedforward <= 2):
            raise ValueError(
                f"feedforward must be a weight in [0, 2] [1], got {self.feedforward!r}"
            )
        lim = self.current_limit
        if lim is not None and not (math.isfinite(lim) and lim > 0):
            raise ValueError(f"current_limit must be None or a number > 0 [A], got {lim!r}")
        if not (math.isfinite(self.tracking_time) and self.tracking_time > 0):
            raise ValueError(f"tracking_time must be > 0 [s], got {self.tracking_time!r}")
        check_sample_period(self.sample_period)
        check_design(self.design)

    @property
    def n_states(self) -> int:
        return 2

    def initial_state(self, plant) -> np.ndarray:
        return np.array([0.0, plant.initial_signals()[0]])

    def state_labels(self) -> tuple[str, ...]:
        return ("pid_integral", "pid_filtered_position")

    def state_scale(self) -> np.ndarray:
        return np.array([0.01, 0.01])  # [m s], [m]

    def _vector(self) -> np.ndarray:
        v = np.zeros(N_PID)
        g = self.gains
        v[I_KP], v[I_KI], v[I_KD], v[I_TAU] = g.kp, g.ki, g.kd, g.tau_d
        v[I_FF] = self.feedforward
        v[I_UMAX] = math.inf if self.current_limit is None else self.current_limit
        v[I_AW] = ANTI_WINDUP.index(self.anti_windup)
        v[I_TT] = self.tracking_time
        return v


@nb.njit(**LEAF, error_model="numpy")
def law(t, y1, y2, y3, acc, z, cp, dp, r, r1, r2, r3, zdot):
    """Valve current u [A] of the PID; z = (I, w), rates into zdot."""
    kp, ki, kd, tau = cp[I_KP], cp[I_KI], cp[I_KD], cp[I_TAU]
    e = r - y1
    integral, w = z[0], z[1]
    dw = (y1 - w) / tau
    u_ff = 0.0
    if cp[I_FF] != 0.0:
        u_ff = cp[I_FF] * dp[P_S] * r1 / (dp[P_K] * math.sqrt(0.5 * dp[P_PD]))
    u_c = kp * e + ki * integral - kd * dw + u_ff
    umax = cp[I_UMAX]
    u = min(max(u_c, -umax), umax)
    mode = cp[I_AW]
    rate = e
    if mode == 0.0:
        if u != u_c and e * u_c > 0.0:
            rate = 0.0
    elif mode == 1.0:
        if ki > 0.0:
            rate = e + (u - u_c) / (ki * cp[I_TT])
    zdot[0] = rate
    zdot[1] = dw
    return u
