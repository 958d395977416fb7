"""Conventional sliding-mode position control (the paper gives none; docs/interpretations.md,
section 4).

On the error coordinates of MyEq5 (e1 = xi1 - r, e2 = xi2 - r', e3 = a - r''):

    s = e3 + 2 omega e2 + omega^2 e1
    u = [ -F0(xi) + r''' - 2 omega e3 - omega^2 e2 - K(xi) sgn(s) ] / G(xi)

``F0`` is the nominal-model part of a' (beta0 = k_l, b0, leakage at |u| = 0, d = 0),
``G = 4 B S k sqrt(P_d - sign(numerator) xi3) / (m_t V_t)`` the valve gain of the commanded
direction, and ``K = eta + omega^2 d_max + (F_max |a| + dbeta |xi2| + beta_hi d_max
+ 4 B S alpha |xi3| / V_t) / m_t`` bounds the model error of s' (disturbance, spring and
friction uncertainty, leakage change; the slow terms beta' xi1 and b' xi2 are not bounded).
``sgn`` is sign(s) by default (it chatters, as the paper reports) or sat(s / phi) with a
boundary layer phi > 0.

=============== ============================================ =========
parameter       meaning                                      unit
=============== ============================================ =========
omega           bandwidth of the sliding surface             rad/s
eta             reaching gain                                m/s^3
boundary_layer  phi of sat(s/phi); 0 = pure sign             m/s^2
=============== ============================================ =========
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numba as nb
import numpy as np

from .._jit import LEAF
from ..plant import P_ALPHA, P_B, P_B0, P_K, P_M, P_PD, P_S, P_VT, PAPER, EHSSParams, regressor
from .base import Controller, Gains, check_design, check_sample_period

__all__ = ["SlidingModeGains", "SlidingMode"]

S_CODE, S_OMEGA, S_ETA, S_PHI, S_DMAX, S_FMAX, S_BETA0, S_PDFLOOR = range(8)
S_THMIN, S_THMAX = 8, 12
N_SMC = 16


@dataclass(frozen=True)
class SlidingModeGains(Gains):
    """omega [rad/s] and eta [m/s^3]."""

    omega: float = 40.0
    eta: float = 50.0

    NAMES: ClassVar[tuple[str, ...]] = ("omega", "eta")
    BOUNDS: ClassVar[tuple[tuple[float, float], ...]] = ((5.0, 200.0), (1.0, 1e3))
    SCALES: ClassVar[tuple[str, ...]] = ("linear", "log")
    UNITS: ClassVar[tuple[str, ...]] = ("rad/s", "m/s^3")

    def __post_init__(self):
        self._check_positive()


@dataclass(frozen=True)
class SlidingMode(Controller):
    """Sliding-mode controller with optional boundary layer and zero-order hold.

    ``design`` is the EHSSParams its nominal model F0, G assumes (Table 1 by default).
    """

    gains: SlidingModeGains = field(default_factory=SlidingModeGains)
    boundary_layer: float = 0.0  # phi [m/s^2]; 0 = sign(s)
    d_max: float = 0.1  # [m/s]
    F_max: float = 10.0  # [kg/s]
    beta0: float = 12500.0  # nominal stiffness [N/m]
    theta_min: tuple[float, float, float, float] = (10000.0, 0.0, 0.0, 0.0)
    theta_max: tuple[float, float, float, float] = (20000.0, 2e5, 1e3, 1e-9)
    pressure_floor: float = 0.01
    sample_period: float | None = None
    design: EHSSParams = PAPER
    label: str = "SMC"

    name: ClassVar[str] = "sliding-mode"
    title: ClassVar[str] = "conventional sliding-mode control (the figures' SMC)"
    gain_slots: ClassVar[tuple[int, ...]] = (S_OMEGA, S_ETA)
    SETTING_SLOTS: ClassVar[dict] = {"boundary_layer": (S_PHI, (1e-2, 1e3), "log", "m/s^2")}
    gains_type: ClassVar[type] = SlidingModeGains

    def __post_init__(self):
        if not isinstance(self.gains, SlidingModeGains):
            raise ValueError(f"gains must be SlidingModeGains, got {type(self.gains).__name__}")
        for fname in ("boundary_layer", "d_max", "F_max", "beta0"):
            v = getattr(self, fname)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{fname} must be a finite number >= 0, got {v!r}")
        if not (0 < self.pressure_floor < 1):
            raise ValueError(f"pressure_floor must be in (0, 1), got {self.pressure_floor!r}")
        check_sample_period(self.sample_period)
        check_design(self.design)

    @property
    def discontinuous(self) -> bool:
        """Pure sign switching (no boundary layer)."""
        return self.boundary_layer == 0.0

    def _vector(self) -> np.ndarray:
        v = np.zeros(N_SMC)
        v[S_OMEGA], v[S_ETA] = self.gains.omega, self.gains.eta
        v[S_PHI], v[S_DMAX], v[S_FMAX] = self.boundary_layer, self.d_max, self.F_max
        v[S_BETA0], v[S_PDFLOOR] = self.beta0, self.pressure_floor
        v[S_THMIN : S_THMIN + 4] = self.theta_min
        v[S_THMAX : S_THMAX + 4] = self.theta_max
        return v


@nb.njit(**LEAF, error_model="numpy")
def law(t, y1, y2, y3, acc, z, cp, dp, r, r1, r2, r3, zdot):
    """Valve current u [A] of the sliding-mode law (measured y, acc; design model dp)."""
    xi1, xi2, xi3 = y1, y2, y3
    m, b0, S, B, Vt, alpha = dp[P_M], dp[P_B0], dp[P_S], dp[P_B], dp[P_VT], dp[P_ALPHA]
    om = cp[S_OMEGA]
    a = acc
    e1 = xi1 - r
    e2 = xi2 - r1
    e3 = a - r2
    s = e3 + 2.0 * om * e2 + om * om * e1
    # Nominal a' = F0 + G u: pressure rate without valve flow, nominal friction and spring.
    F0 = (S * 4.0 * B / Vt * (-alpha * xi3 - S * xi2) - b0 * a - cp[S_BETA0] * xi2) / m
    f0, f1, f2, f3 = regressor(xi1, xi2, xi3)
    beta_hi = 0.0
    dbeta = 0.0
    ff = (f0, f1, f2, f3)
    for i in range(4):
        beta_hi += cp[S_THMAX + i] * ff[i]
        dbeta += (cp[S_THMAX + i] - cp[S_THMIN + i]) * ff[i]
    dmax = cp[S_DMAX]
    K = (
        cp[S_ETA]
        + om * om * dmax
        + (
            cp[S_FMAX] * abs(a)
            + dbeta * abs(xi2)
            + beta_hi * dmax
            + 4.0 * B * S * alpha * abs(xi3) / Vt
        )
        / m
    )
    phi = cp[S_PHI]
    if phi > 0.0:
        sw = min(1.0, max(-1.0, s / phi))
    else:
        sw = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
    num = -F0 + r3 - 2.0 * om * e3 - om * om * e2 - K * sw
    sn = 1.0 if num > 0.0 else (-1.0 if num < 0.0 else 0.0)
    pd = dp[P_PD]
    G = 4.0 * B * S * dp[P_K] * math.sqrt(max(pd - sn * xi3, cp[S_PDFLOOR] * pd)) / (m * Vt)
    return num / G
