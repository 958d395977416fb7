"""Adaptive backstepping position control (paper Section 3, Theorem).

The controller is the paper's ``u`` (MyEq2ccc) with ``v`` (MyEq110) and the adaptation law
(MyEq99aaa), with every undefined symbol resolved as docs/interpretations.md, section 3,
says:

====================  ==========================================================  =========
symbol                meaning                                                     unit
====================  ==========================================================  =========
lam (lambda)          Young's-inequality design gain, tuned by ABC                 1
gamma_a               adaptation gain (the paper's gamma_1 / gamma_6), tuned        see note
k_o                   linear gain on h in v                                         1
epsilon               boundary layer of the smooth sign in v                        same as h
d_max                 bound of |d(t)|                                              m/s
F_max                 bound of |Delta f|                                            kg/s
theta_min, theta_max  parameter box of theta (beta = theta^T phi)                   see plant
====================  ==========================================================  =========

gamma_a multiplies ``h w phi``; its unit makes theta_hat' come out in the unit of theta per
second. Errors (MyEq5): ``e1 = xi1 - r``, ``e2 = xi2 - r'``, ``e3 = a - r''`` with ``a`` the
rod acceleration, measured (taken from the plant) by default or estimated from the nominal
model (``acceleration="model"``).

``FixedGainBackstepping`` (the figures' "BSC") is the same law with hand-picked gains,
lambda = 10, gamma_a = 1e-8 by default; gamma_a = 0 freezes the estimates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numba as nb
import numpy as np

from .._jit import LEAF
from ..plant import P_ALPHA, P_B, P_B0, P_K, P_M, P_PD, P_S, P_VT, PAPER, EHSSParams, regressor
from .base import Controller, Gains, check_design, check_sample_period, clip_to_box

__all__ = [
    "BacksteppingGains",
    "AdaptiveBackstepping",
    "FixedGainBackstepping",
    "fixed_gain_backstepping",
    "VARIANTS",
    "ADAPTATION_LAWS",
    "REGRESSORS",
    "ACCELERATIONS",
    "coefficients",
]

# Layout of the flat controller vector.
C_CODE, C_LAM, C_GAMMA, C_KO, C_EPS, C_DMAX, C_FMAX = range(7)
C_VARIANT, C_LAW, C_ACCEL, C_PDFLOOR, C_GAMMA7 = 7, 8, 9, 10, 11
C_THMIN, C_THMAX, C_WEIGHT = 12, 16, 20  # 4 entries each
C_PLAYER = 24  # projection boundary layer, fraction of the box range
C_GMODE, C_GDELTA = 25, 26  # how |g| enters M: 0 abs, 1 sqrt(g^2 + delta^2), 2 dropped
N_CTRL = 27

VARIANTS = ("paper", "certainty-equivalence")
ADAPTATION_LAWS = ("projection", "paper-literal")
REGRESSORS = ("raw", "normalised")
ACCELERATIONS = ("measured", "model")
G_BOUNDS = ("abs", "smooth", "none")


@dataclass(frozen=True)
class BacksteppingGains(Gains):
    """The two gains ABC tunes: lambda [1] and the adaptation gain gamma_a.

    Bounds are Table 2's search box (the paper prints the gamma bounds reversed).
    """

    lam: float = 13.5585
    gamma_a: float = 1e-10

    NAMES: ClassVar[tuple[str, ...]] = ("lam", "gamma_a")
    BOUNDS: ClassVar[tuple[tuple[float, float], ...]] = ((9.0, 16.0), (1e-10, 1e-7))
    SCALES: ClassVar[tuple[str, ...]] = ("linear", "log")
    UNITS: ClassVar[tuple[str, ...]] = ("1", "see AdaptiveBackstepping")

    def __post_init__(self):
        self._check_positive(allow_zero=("gamma_a",))


def coefficients(lam: float) -> tuple[float, float, float]:
    """(alpha4, alpha5, alpha6) of MyEq14 at lambda."""
    return 1.5 + lam, 1.0 + 1.0 / lam**3 + 1.0 / (2.0 * lam), 1.0 / lam**4


def _four(name, value):
    value = tuple(float(v) for v in value)
    if len(value) != 4 or not all(math.isfinite(v) for v in value):
        raise ValueError(f"{name} must be 4 finite numbers, got {value!r}")
    return value


@dataclass(frozen=True)
class AdaptiveBackstepping(Controller):
    """Adaptive backstepping controller with projection-based adaptation of theta.

    Parameters
    ----------
    gains : BacksteppingGains
        lambda and gamma_a.
    k_o : float
        Linear gain on h in v [1]; 1 is what MyEq111 needs.
    epsilon : float
        Boundary layer of the smooth domination term ``M^2 h / (M |h| + epsilon)``.
    d_max : float
        Disturbance bound known to the controller [m/s].
    F_max : float
        Friction perturbation bound [kg/s] (paper: 10).
    theta_min, theta_max : 4 floats
        Projection box for theta_hat, units of ``LoadModel.theta``.
    theta0 : 4 floats
        theta_hat(0): the nominal model k_l = 12500 N/m.
    variant : {"paper", "certainty-equivalence"}
        Reading of v (docs/interpretations.md, section 3): domination as printed, or
        cancel known terms.
    adaptation : {"projection", "paper-literal"}
        ``projection`` (default): theta_hat' = gamma_a Proj(h w phi). ``paper-literal``:
        MyEq99aaa as printed, with the extra ``alpha6 F_max |xi1| phi`` term and the theta_d
        law; both drift without bound (documented as divergent; kept for comparison).
    regressor : {"raw", "normalised"}
        ``normalised`` scales component i of the rate by ``(range_i / range_0)^2`` where
        range = theta_max - theta_min, i.e. the gain is isotropic in box-normalised
        coordinates; ``raw`` is the paper's scalar gain.
    acceleration : {"measured", "model"}
        Source of ``a`` in e3: the plant's acceleration or ``(S xi3 - b0 xi2 - beta_hat xi1)/m``.
    g_bound : {"abs", "smooth", "none"}
        How g enters the robust gain M. ``abs`` is the |g| of docs/interpretations.md,
        section 3. Because g contains
        a5 e3 = (a5/a6) h + ..., M then has a slope of about a5 lambda^4 in h, and the
        boundary layer has a Hopf bifurcation under the disturbance: the ~1-3 kHz chattering
        on sinusoids at lambda 11-15 and on the step at lambda 12 (docs/numerics.md).
        ``smooth`` uses sqrt(g^2 + g_delta^2) >= |g| (the domination argument still holds,
        M grows by at most g_delta) and removes it; ``none`` drops |g| from M (paper variant
        only; not covered by the printed proof).
    g_delta : float
        delta of the ``smooth`` bound [same unit as h'].
    projection_layer : float
        Width of the layer inside each box bound over which an outward adaptation rate fades
        linearly to zero, as a fraction of the box range [1]. 0 gives the hard switch of
        Proj, whose discontinuity stalls implicit integrators at the bound.
    pressure_floor : float
        The valve-gain square root's argument is floored at this fraction of P_d [1].
    gamma7 : float or None
        Gain of the paper-literal theta_d law; None means gamma_a.
    sample_period : float or None
        Zero-order-hold period [s]; None runs the law continuously.
    design : EHSSParams
        The plant constants the law assumes (m_t, b0, S, B, V_t, k, alpha, P_d); Table 1 by
        default. The simulated plant's true constants never reach the law.
    label : str
        Name in figures and tables.
    """

    gains: BacksteppingGains = field(default_factory=BacksteppingGains)
    k_o: float = 1.0
    epsilon: float = 1e-4
    d_max: float = 0.1  # [m/s]
    F_max: float = 10.0  # [kg/s]
    theta_min: tuple[float, float, float, float] = (10000.0, 0.0, 0.0, 0.0)
    theta_max: tuple[float, float, float, float] = (20000.0, 2e5, 1e3, 1e-9)
    theta0: tuple[float, float, float, float] = (12500.0, 0.0, 0.0, 0.0)
    variant: str = "paper"
    adaptation: str = "projection"
    regressor: str = "raw"
    acceleration: str = "measured"
    pressure_floor: float = 0.01
    gamma7: float | None = None
    projection_layer: float = 1e-6
    g_bound: str = "abs"
    g_delta: float = 1.0
    sample_period: float | None = None
    design: EHSSParams = PAPER
    label: str = "ABC-BSC"

    name: ClassVar[str] = "adaptive-backstepping"
    title: ClassVar[str] = "adaptive backstepping (the paper's ABC-BSC law)"

    def __post_init__(self):
        if not isinstance(self.gains, BacksteppingGains):
            raise ValueError(f"gains must be BacksteppingGains, got {type(self.gains).__name__}")
        for fname, allowed in (
            ("variant", VARIANTS),
            ("adaptation", ADAPTATION_LAWS),
            ("regressor", REGRESSORS),
            ("acceleration", ACCELERATIONS),
            ("g_bound", G_BOUNDS),
        ):
            if getattr(self, fname) not in allowed:
                raise ValueError(f"{fname} must be one of {allowed}, got {getattr(self, fname)!r}")
        if not (math.isfinite(self.projection_layer) and 0 <= self.projection_layer < 1):
            raise ValueError(f"projection_layer must be in [0, 1), got {self.projection_layer!r}")
        for fname in ("k_o", "epsilon", "pressure_floor", "g_delta"):
            v = getattr(self, fname)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{fname} must be a finite number > 0, got {v!r}")
        for fname, unit in (("d_max", "m/s"), ("F_max", "kg/s")):
            v = getattr(self, fname)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{fname} must be a finite number >= 0 [{unit}], got {v!r}")
        lo = _four("theta_min", self.theta_min)
        hi = _four("theta_max", self.theta_max)
        th0 = _four("theta0", self.theta0)
        for i in range(4):
            if not lo[i] < hi[i]:
                raise ValueError(
                    f"theta box [{i}] must satisfy theta_min < theta_max, got ({lo[i]}, {hi[i]})"
                )
            if not lo[i] <= th0[i] <= hi[i]:
                raise ValueError(f"theta0[{i}] must lie in [{lo[i]}, {hi[i]}], got {th0[i]}")
        object.__setattr__(self, "theta_min", lo)
        object.__setattr__(self, "theta_max", hi)
        object.__setattr__(self, "theta0", th0)
        if self.pressure_floor >= 1:
            raise ValueError(f"pressure_floor must be in (0, 1), got {self.pressure_floor!r}")
        check_sample_period(self.sample_period)
        check_design(self.design)

    @property
    def n_states(self) -> int:
        """theta_hat (4), plus theta_d_hat (4) for the paper-literal laws."""
        return 8 if self.adaptation == "paper-literal" else 4

    def initial_state(self, plant) -> np.ndarray:
        """theta_hat(0) (and theta_d_hat(0) = theta_hat(0) / m_t of the design model for the
        literal laws)."""
        th0 = np.array(self.theta0)
        if self.adaptation == "paper-literal":
            return np.concatenate([th0, th0 / self.design.mass])
        return th0

    @property
    def auto_method(self) -> str:
        """BDF for the certainty-equivalence reading with projection (measured on 203
        random points of the Table 2 box: Obj within 9.4e-8 of SDIRK at rtol 1e-9, a
        third of SDIRK's RHS evaluations); SDIRK for the paper variant, whose |g| in M makes
        the sliding point a Hopf pair that BDF damps into a smooth, wrong branch, and for
        the literal adaptation law (not measured)."""
        if self.variant == "certainty-equivalence" and self.adaptation == "projection":
            return "bdf"
        return "sdirk"

    def state_labels(self) -> tuple[str, ...]:
        base = tuple(f"theta_hat{i}" for i in range(4))
        if self.adaptation == "paper-literal":
            return base + tuple(f"theta_d_hat{i}" for i in range(4))
        return base

    def state_scale(self) -> np.ndarray:
        """The projection box range of each estimate (theta_d_hat: the same)."""
        rng = np.array(self.theta_max) - np.array(self.theta_min)
        return np.tile(rng, self.n_states // 4)

    def _vector(self) -> np.ndarray:
        v = np.zeros(N_CTRL)
        v[C_LAM] = self.gains.lam
        v[C_GAMMA] = self.gains.gamma_a
        v[C_KO], v[C_EPS], v[C_DMAX], v[C_FMAX] = self.k_o, self.epsilon, self.d_max, self.F_max
        v[C_VARIANT] = VARIANTS.index(self.variant)
        v[C_LAW] = ADAPTATION_LAWS.index(self.adaptation)
        v[C_ACCEL] = ACCELERATIONS.index(self.acceleration)
        v[C_PDFLOOR] = self.pressure_floor
        v[C_GAMMA7] = self.gains.gamma_a if self.gamma7 is None else self.gamma7
        v[C_PLAYER] = self.projection_layer
        v[C_GMODE] = G_BOUNDS.index(self.g_bound)
        v[C_GDELTA] = self.g_delta
        lo, hi = np.array(self.theta_min), np.array(self.theta_max)
        v[C_THMIN : C_THMIN + 4] = lo
        v[C_THMAX : C_THMAX + 4] = hi
        if self.regressor == "normalised":
            rng = hi - lo
            v[C_WEIGHT : C_WEIGHT + 4] = (rng / rng[0]) ** 2
        else:
            v[C_WEIGHT : C_WEIGHT + 4] = 1.0
        return v

    # Slots of the tunable gains in the flat vector, in BacksteppingGains.NAMES order.
    gain_slots: ClassVar[tuple[int, ...]] = (C_LAM, C_GAMMA)
    SETTING_SLOTS: ClassVar[dict] = {
        "k_o": (C_KO, (0.1, 100.0), "log", "1"),
        "epsilon": (C_EPS, (1e-6, 1e-1), "log", "unit of h"),
    }
    gains_type: ClassVar[type] = BacksteppingGains


def _bsc_gains() -> BacksteppingGains:
    return BacksteppingGains(lam=10.0, gamma_a=1e-8)


@dataclass(frozen=True)
class FixedGainBackstepping(AdaptiveBackstepping):
    """The figures' "BSC": the same law with hand-picked, untuned gains
    (docs/interpretations.md, section 3):
    lambda = 10, gamma_a = 1e-8 by default; gamma_a = 0 freezes the estimates."""

    gains: BacksteppingGains = field(default_factory=_bsc_gains)
    label: str = "BSC"

    name: ClassVar[str] = "backstepping"
    title: ClassVar[str] = "the same law with fixed hand-picked gains (the figures' BSC)"


def fixed_gain_backstepping(
    lam: float = 10.0, gamma_a: float = 1e-8, **kw
) -> FixedGainBackstepping:
    """The figures' "BSC" with gains (lam, gamma_a) and any other setting."""
    return FixedGainBackstepping(gains=BacksteppingGains(lam=lam, gamma_a=gamma_a), **kw)


@nb.njit(**LEAF, error_model="numpy")
def law(t, y1, y2, y3, acc, z, cp, dp, r, r1, r2, r3, zdot):
    """Valve current u [A] (MyEq2ccc) and estimate rates written to ``zdot``.

    (y1, y2, y3, acc) = measured (xi1, xi2, xi3, a); z = (theta_hat[4] [, theta_d_hat[4]]);
    every model constant comes from the design vector ``dp``.
    """
    xi1, xi2, xi3 = y1, y2, y3
    lam = cp[C_LAM]
    m, b0, S, B, Vt = dp[P_M], dp[P_B0], dp[P_S], dp[P_B], dp[P_VT]
    f0, f1, f2, f3 = regressor(xi1, xi2, xi3)
    beta_hat = z[0] * f0 + z[1] * f1 + z[2] * f2 + z[3] * f3

    if cp[C_ACCEL] == 0.0:
        a = acc
    else:
        a = (S * xi3 - b0 * xi2 - beta_hat * xi1) / m
    e1 = xi1 - r
    e2 = xi2 - r1
    e3 = a - r2

    a4 = 1.5 + lam  # MyEq14
    a5 = 1.0 + 1.0 / (lam * lam * lam) + 1.0 / (2.0 * lam)
    a6 = 1.0 / (lam * lam * lam * lam)
    h = a4 * e1 + a5 * e2 + a6 * e3  # MyEq99
    # alpha6 on every model term of e3' (docs/interpretations.md, section 3; the paper drops
    # it on xi3).
    g = (
        e2
        + lam * e1
        + a4 * e2
        + a5 * e3
        + a6
        * ((b0 * b0 / (m * m) - 4.0 * B * S * S / (m * Vt)) * xi2 - b0 * S / (m * m) * xi3 - r3)
    )
    A1 = a6 * b0 / (m * m)
    A2 = a6 / m
    A3 = 4.0 * B * S * dp[P_ALPHA] * a6 / (m * Vt)
    w = A1 * xi1 - A2 * xi2

    lo0, lo1, lo2, lo3 = cp[C_THMIN], cp[C_THMIN + 1], cp[C_THMIN + 2], cp[C_THMIN + 3]
    hi0, hi1, hi2, hi3 = cp[C_THMAX], cp[C_THMAX + 1], cp[C_THMAX + 2], cp[C_THMAX + 3]
    beta_hi = hi0 * f0 + hi1 * f1 + hi2 * f2 + hi3 * f3
    dbeta = (hi0 - lo0) * f0 + (hi1 - lo1) * f1 + (hi2 - lo2) * f2 + (hi3 - lo3) * f3

    Fmax = cp[C_FMAX]
    dmax = cp[C_DMAX]
    F1 = Fmax / (m * m)  # MyEq87, with the bounds that follow from the definitions
    F2 = (2.0 * b0 * Fmax + Fmax * Fmax) / (m * m)
    F3 = S * Fmax / (m * m)
    bw = beta_hat * w
    Phi = abs(bw) + A3 * abs(xi3) + a6 * F1 * abs(xi1) * beta_hi + A2 * dmax * dbeta
    literal = cp[C_LAW] == 1.0
    if literal:
        thd = z[4] * f0 + z[5] * f1 + z[6] * f2 + z[7] * f3
        dcoef = abs(a4 - a6 * thd)
    else:
        dcoef = abs(a4 - A2 * beta_hat)
    gmode = cp[C_GMODE]
    if gmode == 0.0:
        gabs = abs(g)
    elif gmode == 1.0:
        gabs = math.sqrt(g * g + cp[C_GDELTA] * cp[C_GDELTA])
    else:
        gabs = 0.0
    M = gabs + dcoef * dmax + Phi + a6 * F3 * abs(xi3) + a6 * F2 * abs(xi2)

    eps = cp[C_EPS]
    ko = cp[C_KO]
    pd = dp[P_PD]
    floor = cp[C_PDFLOOR] * pd
    if cp[C_VARIANT] == 0.0:
        # MyEq110 with sign(h) restored as a smooth boundary layer.
        v = -M * M * h / (M * abs(h) + eps) - ko * h
        arg = pd - abs(xi3)
    else:
        Mc = M - gabs - abs(bw)
        v = -(g + bw) - Mc * Mc * h / (Mc * abs(h) + eps) - ko * h
        sv = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
        arg = pd - sv * xi3
    # MyEq2ccc, divided by alpha6 (the coefficient of u in alpha6 e3'), not the undefined alpha3.
    u = m * Vt * v / (4.0 * a6 * S * B * dp[P_K] * math.sqrt(max(arg, floor)))

    gam = cp[C_GAMMA]
    hw = h * w
    if literal:
        extra = a6 * Fmax * abs(xi1)
        zdot[0] = gam * (hw + extra) * f0
        zdot[1] = gam * (hw + extra) * f1
        zdot[2] = gam * (hw + extra) * f2
        zdot[3] = gam * (hw + extra) * f3
        g7 = cp[C_GAMMA7]
        zdot[4] = -g7 * a6 * f0 * dmax
        zdot[5] = -g7 * a6 * f1 * dmax
        zdot[6] = -g7 * a6 * f2 * dmax
        zdot[7] = -g7 * a6 * f3 * dmax
    else:
        # MyEq99aaa without the drift terms. Proj stops a component at its box bound when
        # the rate points outward; it is made Lipschitz by a thin layer (a fraction
        # `projection_layer` of the range) over which the outward rate fades to 0, so the
        # implicit integrator's stage equations keep a solution at the bound.
        layer = cp[C_PLAYER]
        for i in range(4):
            fi = f0 if i == 0 else (f1 if i == 1 else (f2 if i == 2 else f3))
            rate = gam * cp[C_WEIGHT + i] * hw * fi
            th = z[i]
            lo = cp[C_THMIN + i]
            hi = cp[C_THMAX + i]
            if rate > 0.0:
                gap = hi - th
            else:
                gap = th - lo
            width = layer * (hi - lo)
            if gap <= 0.0:
                rate = 0.0
            elif gap < width:
                rate *= gap / width
            zdot[i] = rate
    return u


@nb.njit(**LEAF)
def project(z, cp):
    """Zero-order-hold analogue of Proj: keep theta_hat in its box (projection law only)."""
    if cp[C_LAW] == 0.0:
        clip_to_box(z, cp, C_THMIN, C_THMAX, 4)
