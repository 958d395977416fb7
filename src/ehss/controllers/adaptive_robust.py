"""Adaptive robust control (ARC) of the EHSS, after Yao, Bu, Reedy & Chiu (IEEE/ASME Trans.
Mechatronics 5(1), 2000): backstepping whose parameters that enter linearly are adapted
with a discontinuous projection, plus smooth robust feedback that dominates the rest.

The derivation for this plant (MyEq4 with the bounds of docs/interpretations.md, section 3:
|d| <= d_max, |Delta f| <= F_max, the vibrator-ground coefficients in their box) is written out in
docs/arc.md; tests/test_arc.py checks it with sympy and checks the Lyapunov identity
V' = -(k1 z1^2 + K2 z2^2 + K3 z3^2) along the closed loop. Estimated, in a box each:
theta = (d [m/s], beta0 [N/m], b [kg/s]), with the regressors (Krstic's tuning functions)

    z1 = xi1 - r,            alpha1 = r' - k1 z1 - d_hat,         z2 = xi2 - alpha1
    xi2' = S xi3 / m + theta . phi2 + Delta2,  phi2 = (0, -xi1 / m, -xi2 / m)
    alpha2 = -z1 - K2 z2 - theta_hat . w2 + d alpha1/dt terms - gamma_d tau2_d   [m/s^2]
    z3 = S xi3 / m - alpha2  (the force error per unit mass, so V has one unit)
    u = [(S/m) Q S xi2 - z2 - K3 z3 + (calculable part of alpha2') + gamma_d a2_x1 z2]
        / ((S/m) Q k sqrt(P_d - sgn(u) xi3)),   Q = 4 B / V_t
    theta_hat' = Proj(Gamma tau3)

with K2 = k2 + h2^2 / (4 eps2), K3 = k3 + h3^2 / (4 eps3): h2 bounds the unmodelled
Delta2 (the stiffness terms theta1 xi1^2 + theta2 xi2^2 + theta3 P_bound^2 and Delta f), h3
that term through alpha2 and the unmodelled leakage. Yao's projection is the hard switch
(a component stops at its bound when the rate points outward); here, as in the backstepping
law, the outward rate fades over a thin layer so implicit integrators keep a solution.

=========  =========================================  =========  ===============
gain       meaning                                    unit       default bounds
=========  =========================================  =========  ===============
k1         position-error gain                        1/s        [1, 200]
k2         velocity-error gain                        1/s        [1, 500]
k3         force-error gain                           1/s        [10, 1e4]
gamma      adaptation gain (Gamma = gamma diag(w))     1          [1e-4, 1e2]
=========  =========================================  =========  ===============

``w = ADAPTATION_WEIGHTS`` scales Gamma to the size of each estimate (d, beta0, b).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numba as nb
import numpy as np

from .._jit import LEAF
from ..plant import P_B, P_K, P_M, P_PD, P_S, P_VT, PAPER, EHSSParams
from .base import Controller, Gains, check_design, check_sample_period, clip_to_box

__all__ = ["ARCGains", "AdaptiveRobust"]

(A_CODE, A_K1, A_K2, A_K3, A_GAM, _UNUSED, A_EPS2, A_EPS3, A_DMAX, A_FMAX, A_PB, A_PDFLOOR,
 A_LAYER, A_LEAK) = range(14)  # fmt: skip
A_THMIN, A_THMAX, A_W, A_HI = 14, 17, 20, 23  # 3 entries each: (d, beta0, b); theta1..3 bounds
N_ARC = 26
# Gamma = gamma diag(w): w scales each component to its size (d [m/s], beta0 [N/m], b [kg/s])
ADAPTATION_WEIGHTS = (10.0, 1e8, 1e5)


@dataclass(frozen=True)
class ARCGains(Gains):
    """k1, k2, k3 [1/s] and the adaptation gain scale gamma [1]."""

    k1: float = 20.0
    k2: float = 50.0
    k3: float = 500.0
    gamma: float = 0.01

    NAMES: ClassVar[tuple[str, ...]] = ("k1", "k2", "k3", "gamma")
    BOUNDS: ClassVar[tuple[tuple[float, float], ...]] = (
        (1.0, 200.0), (1.0, 500.0), (10.0, 1e4), (1e-4, 1e2),
    )  # fmt: skip
    SCALES: ClassVar[tuple[str, ...]] = ("log", "log", "log", "log")
    UNITS: ClassVar[tuple[str, ...]] = ("1/s", "1/s", "1/s", "1")

    def __post_init__(self):
        self._check_positive(allow_zero=("gamma",))


@dataclass(frozen=True)
class AdaptiveRobust(Controller):
    """Adaptive robust controller (Yao): see the module docstring.

    Parameters
    ----------
    gains : ARCGains
    eps2, eps3 : float
        Robust-feedback accuracies [m^2/s^3, m^2/s^5] (smaller: tighter, higher gain).
    d_max : float
        |d| bound [m/s] (the box of d_hat); F_max : |Delta f| bound [kg/s]
        (docs/interpretations.md, section 3).
    beta_box, b_box : (float, float)
        Projection boxes of the estimated stiffness [N/m] and viscous friction [kg/s].
    theta_hi : 3 floats
        Upper bounds of the vibrator-ground coefficients theta1..3 (the box of
        docs/interpretations.md, section 3).
    pressure_bound : float
        |xi3| the designer expects [Pa]; bounds the theta3 xi3^2 stiffness term.
    leakage_max : float
        Bound of the unmodelled leakage coefficient [m^3/(s Pa)].
    pressure_floor : float
        sqrt argument floored at this fraction of P_d [1].
    projection_layer : float
        Lipschitz layer of the projection, fraction of the box range [1]. 1e-3: with 1e-6
        (the backstepping law's) d_hat crossed its bound by 1 % of the range on the sine
        reference (a step over the thin layer); with 1e-3 only integration error crosses
        it (measured <= 1.2e-5 of the range on the paper's four references).
    sample_period, design, label : as for every controller.
    """

    gains: ARCGains = field(default_factory=ARCGains)
    eps2: float = 100.0
    eps3: float = 1e4
    d_max: float = 0.1
    F_max: float = 10.0
    beta_box: tuple[float, float] = (10000.0, 20000.0)
    b_box: tuple[float, float] = (500.0, 700.0)
    theta_hi: tuple[float, float, float] = (2e5, 1e3, 1e-9)
    pressure_bound: float = 3e6
    leakage_max: float = 1e-11
    pressure_floor: float = 0.01
    projection_layer: float = 1e-3
    sample_period: float | None = None
    design: EHSSParams = PAPER
    label: str = "ARC"

    name: ClassVar[str] = "adaptive-robust"
    title: ClassVar[str] = "adaptive robust control (Yao): projection adaptation + smooth robust"
    gains_type: ClassVar[type] = ARCGains
    gain_slots: ClassVar[tuple[int, ...]] = (A_K1, A_K2, A_K3, A_GAM)
    SETTING_SLOTS: ClassVar[dict] = {
        "eps2": (A_EPS2, (1e-2, 1e4), "log", "m^2/s^3"),
        "eps3": (A_EPS3, (1.0, 1e8), "log", "m^2/s^5"),
    }

    def __post_init__(self):
        if not isinstance(self.gains, ARCGains):
            raise ValueError(f"gains must be ARCGains, got {type(self.gains).__name__}")
        for fname, unit in (("eps2", "m^2/s^3"), ("eps3", "m^2/s^5"), ("pressure_bound", "Pa")):
            v = getattr(self, fname)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{fname} must be a finite number > 0 [{unit}], got {v!r}")
        for fname, unit in (("d_max", "m/s"), ("F_max", "kg/s"), ("leakage_max", "m^3/(s Pa)")):
            v = getattr(self, fname)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{fname} must be a finite number >= 0 [{unit}], got {v!r}")
        for fname in ("beta_box", "b_box"):
            lo, hi = (float(v) for v in getattr(self, fname))
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"{fname} must satisfy low < high, got {getattr(self, fname)!r}")
            object.__setattr__(self, fname, (lo, hi))
        th = tuple(float(v) for v in self.theta_hi)
        if len(th) != 3 or not all(math.isfinite(v) and v >= 0 for v in th):
            raise ValueError(f"theta_hi must be 3 finite numbers >= 0, got {self.theta_hi!r}")
        object.__setattr__(self, "theta_hi", th)
        if not (0 < self.pressure_floor < 1):
            raise ValueError(f"pressure_floor must be in (0, 1), got {self.pressure_floor!r}")
        if not (0 <= self.projection_layer < 1):
            raise ValueError(f"projection_layer must be in [0, 1), got {self.projection_layer!r}")
        check_sample_period(self.sample_period)
        check_design(self.design)

    @property
    def n_states(self) -> int:
        return 3

    def initial_state(self, plant) -> np.ndarray:
        """theta_hat(0): d = 0 and the design model's k_l and b0, clipped to their boxes."""
        b0 = min(max(self.design.spring, self.beta_box[0]), self.beta_box[1])
        b1 = min(max(self.design.damping, self.b_box[0]), self.b_box[1])
        return np.array([0.0, b0, b1])

    def state_labels(self) -> tuple[str, ...]:
        return ("d_hat", "beta0_hat", "b_hat")

    def state_scale(self) -> np.ndarray:
        return np.array([max(2 * self.d_max, 1e-3), self.beta_box[1] - self.beta_box[0],
                         self.b_box[1] - self.b_box[0]])  # fmt: skip

    def _vector(self) -> np.ndarray:
        v = np.zeros(N_ARC)
        g = self.gains
        v[A_K1], v[A_K2], v[A_K3], v[A_GAM] = g.k1, g.k2, g.k3, g.gamma
        v[A_EPS2], v[A_EPS3] = self.eps2, self.eps3
        v[A_DMAX], v[A_FMAX], v[A_PB] = self.d_max, self.F_max, self.pressure_bound
        v[A_PDFLOOR], v[A_LAYER], v[A_LEAK] = (
            self.pressure_floor, self.projection_layer, self.leakage_max,
        )  # fmt: skip
        v[A_THMIN : A_THMIN + 3] = -self.d_max, self.beta_box[0], self.b_box[0]
        v[A_THMAX : A_THMAX + 3] = self.d_max, self.beta_box[1], self.b_box[1]
        v[A_W : A_W + 3] = ADAPTATION_WEIGHTS
        v[A_HI : A_HI + 3] = self.theta_hi
        return v


@nb.njit(**LEAF, inline="always")
def alpha2_parts(t, x1, x2, thd, thk, thb, cp, dp, r, r1, r2, r3):
    """alpha2 [m/s^2] (the desired S xi3 / m) and its partial derivatives (docs/arc.md)."""
    m = dp[P_M]
    c1 = cp[A_K1]
    gd = cp[A_GAM] * cp[A_W]
    F = cp[A_FMAX]
    T1, T2 = cp[A_HI], cp[A_HI + 1]
    B2 = T1 * x1 * x1 + T2 * x2 * x2 + cp[A_HI + 2] * cp[A_PB] * cp[A_PB]
    m2 = m * m
    # smooth bound of the unmodelled Delta2^2: 2 (F^2 x2^2 + B2^2 x1^2) / m^2
    d2sq = 2.0 * (F * F * x2 * x2 + B2 * B2 * x1 * x1) / m2
    d2_x1 = 4.0 * (2.0 * T1 * B2 * x1 * x1 * x1 + B2 * B2 * x1) / m2
    d2_x2 = 4.0 * (F * F * x2 + 2.0 * T2 * B2 * x2 * x1 * x1) / m2
    inv = 1.0 / (4.0 * cp[A_EPS2])
    K2 = cp[A_K2] + d2sq * inv
    z1 = x1 - r
    z2 = x2 - r1 + c1 * z1 + thd
    E = (
        -z1 - K2 * z2 - c1 * thd + (thk * x1 + thb * x2) / m - c1 * x2 + r2 + c1 * r1
        - gd * (z1 + c1 * z2)
    )  # fmt: skip
    E_x1 = -1.0 - d2_x1 * inv * z2 - K2 * c1 + thk / m - gd * (1.0 + c1 * c1)
    E_x2 = -d2_x2 * inv * z2 - K2 + thb / m - c1 - gd * c1
    E_t = r1 + K2 * (r2 + c1 * r1) + r3 + c1 * r2 + gd * (r1 + c1 * r2 + c1 * c1 * r1)
    E_thd = -K2 - c1 - gd * c1
    return E, E_x1, E_x2, E_t, E_thd, x1 / m, x2 / m, z1, z2, d2sq


@nb.njit(**LEAF, inline="always")
def _proj(rate, th, lo, hi, layer):
    """Discontinuous projection with a Lipschitz layer (width ``layer`` of the range)."""
    gap = hi - th if rate > 0.0 else th - lo
    width = layer * (hi - lo)
    if gap <= 0.0:
        return 0.0
    if gap < width:
        return rate * gap / width
    return rate


@nb.njit(**LEAF, error_model="numpy")
def law(t, y1, y2, y3, acc, z, cp, dp, r, r1, r2, r3, zdot):
    """Valve current u [A] of the ARC law; z = theta_hat = (d_hat, beta0_hat, b_hat)."""
    x1, x2, x3 = y1, y2, y3
    thd, thk, thb = z[0], z[1], z[2]
    m, S, B, Vt, k = dp[P_M], dp[P_S], dp[P_B], dp[P_VT], dp[P_K]
    a2, a2_x1, a2_x2, a2_t, a2_d, a2_k, a2_b, z1, z2, d2sq = alpha2_parts(
        t, x1, x2, thd, thk, thb, cp, dp, r, r1, r2, r3
    )
    sm = S / m  # z3 is the force error per unit mass [m/s^2]
    z3 = sm * x3 - a2
    c1 = cp[A_K1]
    g = cp[A_GAM]
    gd, gk, gb = g * cp[A_W], g * cp[A_W + 1], g * cp[A_W + 2]
    # tuning function tau3 = tau2 + w3 z3 (Krstic, Kanellakopoulos & Kokotovic 1995)
    tau_d = z1 + c1 * z2 - a2_x1 * z3
    tau_k = -x1 / m * z2 + a2_x2 * x1 / m * z3
    tau_b = -x2 / m * z2 + a2_x2 * x2 / m * z3
    lay = cp[A_LAYER]
    rd = _proj(gd * tau_d, thd, cp[A_THMIN], cp[A_THMAX], lay)
    rk = _proj(gk * tau_k, thk, cp[A_THMIN + 1], cp[A_THMAX + 1], lay)
    rb = _proj(gb * tau_b, thb, cp[A_THMIN + 2], cp[A_THMAX + 2], lay)
    zdot[0] = rd
    zdot[1] = rk
    zdot[2] = rb
    Q = 4.0 * B / Vt
    leak = sm * Q * cp[A_LEAK] * x3
    h3sq = 2.0 * (a2_x2 * a2_x2 * d2sq + leak * leak)
    K3 = cp[A_K3] + h3sq / (4.0 * cp[A_EPS3])
    # the model terms of alpha2' with the estimates; the adaptation enters as Gamma tau3
    calc = (
        a2_x1 * (x2 + thd) + a2_x2 * (S * x3 / m - (thk * x1 + thb * x2) / m) + a2_t
        + a2_d * gd * tau_d + a2_k * gk * tau_k + a2_b * gb * tau_b
    )  # fmt: skip
    num = sm * Q * S * x2 - z2 - K3 * z3 + calc + gd * a2_x1 * z2
    sn = 1.0 if num > 0.0 else (-1.0 if num < 0.0 else 0.0)
    pd = dp[P_PD]
    root = math.sqrt(max(pd - sn * x3, cp[A_PDFLOOR] * pd))
    return num / (sm * Q * k * root)


@nb.njit(**LEAF)
def project(z, cp):
    """Zero-order-hold analogue of Proj: keep theta_hat in its box."""
    clip_to_box(z, cp, A_THMIN, A_THMAX, 3)
