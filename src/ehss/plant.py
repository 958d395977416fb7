"""The electro-hydraulic servo system: parameters, load models, disturbance, right-hand side.

Source: Ayinde & El-Ferik, Eq. MyEq4 (the re-indexed strict-feedback form of MyEq1),
Table 1, and the vibrator-ground load of MyEq85, as resolved by PAPER-SPEC section 1.

States, input and output
------------------------
===== ========================================== ======
name  meaning                                    unit
===== ========================================== ======
xi1   rod position                               m
xi2   rod velocity                               m/s
xi3   load pressure (chamber difference)         Pa
u     servo-valve current (input)                A
y     rod position xi1 (output)                  m
===== ========================================== ======

Equations (MyEq4)::

    xi1' = xi2 + d(t)
    xi2' = (S xi3 - b(xi) xi2 - beta(xi) xi1) / m_t
    xi3' = (4 B / V_t) (k u sqrt(P_d - sign(u) xi3) - alpha xi3 / (1 + gamma |u|) - S xi2)

with ``beta(xi) = theta^T phi(xi)``, ``phi = [1, xi1^2, xi2^2, xi3^2]`` and
``b(xi) = b0 + Delta f(xi)``, ``Delta f = c + a tanh(xi2 / v)``.

Assumptions: the spool dynamics are fast enough to be ignored (paper, Assumption 3); the
square-root argument is clamped at 0 when a candidate drives |xi3| past P_d, and the run is
flagged as failed by the simulator (PAPER-SPEC 1).

History: 0.1.0 first version.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

__all__ = [
    "Disturbance",
    "EHSSParams",
    "LoadModel",
    "Plant",
    "PAPER",
    "plant_from_name",
    "LOAD_MODELS",
]

# Layout of the flat parameter vector the compiled kernels read (see Plant.to_vector).
P_B, P_VT, P_S, P_M, P_B0, P_K, P_ALPHA, P_GAMMA, P_PD = range(9)
P_THETA = 9  # 4 entries: true beta = theta^T phi
P_FC, P_FA, P_FV = 13, 14, 15  # friction perturbation Delta f = c + a tanh(xi2 / v)
P_D0, P_DAMP, P_DW, P_DPH = 16, 17, 18, 19  # d(t) = d0 + amp sin(w t + ph)
P_PLAM = 20  # laminar-transition pressure of the orifice law [Pa]; 0 = pure sqrt
N_PLANT = 21


def _real(obj, name: str):
    """The field as a float if it is a real number (Python or numpy, not bool), else None.

    A numpy scalar is stored back as a Python float, so every parameter has one type.
    """
    value = getattr(obj, name)
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer
                                                               | np.floating):  # fmt: skip
        return None
    value = float(value)
    if math.isfinite(value) and type(getattr(obj, name)) is not float:
        object.__setattr__(obj, name, value)
    return value


def _check_positive(obj, names: dict[str, str]) -> None:
    for name, unit in names.items():
        value = _real(obj, name)
        if not (value is not None and math.isfinite(value) and value > 0):
            raise ValueError(
                f"{type(obj).__name__}.{name} must be a finite positive number [{unit}], "
                f"got {getattr(obj, name)!r}"
            )


def _check_finite(obj, names: dict[str, str]) -> None:
    for name, unit in names.items():
        value = _real(obj, name)
        if not (value is not None and math.isfinite(value)):
            raise ValueError(
                f"{type(obj).__name__}.{name} must be a finite number [{unit}], "
                f"got {getattr(obj, name)!r}"
            )


@dataclass(frozen=True)
class EHSSParams:
    """Physical constants of the valve, chambers and piston (paper Table 1).

    All SI. ``P_d = P_s - P_r`` is derived, never stored.
    """

    bulk_modulus: float = 2.2e9  # B [Pa]
    total_volume: float = 1e-3  # V_t [m^3], both chambers
    piston_area: float = 1.5e-3  # S [m^2], net area of one side
    mass: float = 70.0  # m_t [kg], load + piston
    damping: float = 590.0  # b0 [kg/s], nominal viscous friction
    valve_gain: float = 5.12e-5  # k [m^3 s^-1 A^-1 Pa^-1/2]
    leakage: float = 4.1816e-12  # alpha [m^3 s^-1 Pa^-1]
    leakage_gain: float = 8571.0  # gamma [1/A] (Table 1 prints s^-1; gamma|u| is dimensionless)
    spring: float = 12500.0  # k_l [N/m], nominal spring stiffness known to the controller
    spring_uncertainty: float = 2500.0  # Delta k_l [N/m], unknown to the controller
    supply_pressure: float = 300e5  # P_s [Pa]
    return_pressure: float = 1e5  # P_r [Pa]
    # Below this valve pressure drop the orifice flow is regularised (laminar transition):
    # sqrt(dp) is replaced by a C1 quadratic that is Lipschitz at dp = 0. Not in the paper;
    # see docs/numerics.md. 0 gives the paper's pure square root.
    laminar_pressure: float = 1e3  # [Pa]

    _UNITS = {
        "bulk_modulus": "Pa",
        "total_volume": "m^3",
        "piston_area": "m^2",
        "mass": "kg",
        "damping": "kg/s",
        "valve_gain": "m^3 s^-1 A^-1 Pa^-1/2",
        "leakage_gain": "1/A",
        "supply_pressure": "Pa",
    }

    def __post_init__(self):
        _check_positive(self, self._UNITS)
        _check_finite(self, {"spring": "N/m", "spring_uncertainty": "N/m"})
        for name in ("leakage", "return_pressure", "laminar_pressure"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"EHSSParams.{name} must be a finite number >= 0, got {value!r}")
        if self.pressure_difference <= 0:
            raise ValueError(
                "EHSSParams.supply_pressure must exceed return_pressure [Pa], got "
                f"P_s={self.supply_pressure!r}, P_r={self.return_pressure!r}"
            )

    @property
    def pressure_difference(self) -> float:
        """P_d = P_s - P_r [Pa], the paper's supply and return pressure difference."""
        return self.supply_pressure - self.return_pressure

    @property
    def true_stiffness(self) -> float:
        """beta = k_l + Delta k_l [N/m] of the nominal load model."""
        return self.spring + self.spring_uncertainty


PAPER = EHSSParams()


@dataclass(frozen=True)
class LoadModel:
    """Load stiffness beta(xi) = theta^T phi(xi) and friction b(xi) = b0 + Delta f(xi).

    Parameters
    ----------
    theta : tuple of 4 floats
        True coefficients of ``phi = [1, xi1^2, xi2^2, xi3^2]``, units
        [N/m, N/m^3, N s^2/m^3, N/(m Pa^2)].
    friction_offset, friction_amplitude : float
        ``Delta f = friction_offset + friction_amplitude tanh(xi2 / friction_velocity)``
        [kg/s]. |Delta f| must stay below the controller's F_max (MyEq85a).
    friction_velocity : float
        Velocity scale of the tanh [m/s].
    """

    name: str = "vibrator-ground"
    theta: tuple[float, float, float, float] = (12500.0, 52500.0, 100.0, 1e-10)
    friction_offset: float = 5.0  # [kg/s]
    friction_amplitude: float = 4.0  # [kg/s]
    friction_velocity: float = 0.05  # [m/s]

    def __post_init__(self):
        theta = tuple(float(v) for v in self.theta)
        if len(theta) != 4 or not all(math.isfinite(v) for v in theta):
            raise ValueError(f"LoadModel.theta must be 4 finite numbers, got {self.theta!r}")
        object.__setattr__(self, "theta", theta)
        _check_finite(self, {"friction_offset": "kg/s", "friction_amplitude": "kg/s"})
        _check_positive(self, {"friction_velocity": "m/s"})

    @property
    def max_friction_perturbation(self) -> float:
        """sup |Delta f| [kg/s]."""
        return abs(self.friction_offset) + abs(self.friction_amplitude)


def nominal_load(params: EHSSParams = PAPER) -> LoadModel:
    """beta = k_l + Delta k_l constant, b = b0: the paper's MyEq4 as printed."""
    return LoadModel(
        name="nominal",
        theta=(params.true_stiffness, 0.0, 0.0, 0.0),
        friction_offset=0.0,
        friction_amplitude=0.0,
    )


LOAD_MODELS = ("nominal", "vibrator-ground")


@dataclass(frozen=True)
class Disturbance:
    """Bounded velocity disturbance d(t) = offset + amplitude sin(omega t + phase) [m/s].

    The paper's case is the constant ``d = 0.1`` m/s (the default).
    """

    offset: float = 0.1  # [m/s]
    amplitude: float = 0.0  # [m/s]
    omega: float = 0.0  # [rad/s]
    phase: float = 0.0  # [rad]

    def __post_init__(self):
        _check_finite(self, {"offset": "m/s", "amplitude": "m/s", "omega": "rad/s", "phase": "rad"})

    @property
    def bound(self) -> float:
        """sup |d(t)| [m/s]."""
        return abs(self.offset) + abs(self.amplitude)

    @classmethod
    def zero(cls) -> Disturbance:
        return cls(offset=0.0)

    @classmethod
    def sinusoidal(cls, amplitude: float = 0.1, omega: float = 1.0) -> Disturbance:
        return cls(offset=0.0, amplitude=amplitude, omega=omega)


def _zero3() -> tuple[float, float, float]:
    return (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Plant:
    """An EHSS: physical constants, load model, disturbance and initial state.

    ``x0`` is (xi1 [m], xi2 [m/s], xi3 [Pa]) at t = 0; |xi3| must be below P_d.
    """

    params: EHSSParams = PAPER
    load: LoadModel = field(default_factory=LoadModel)
    disturbance: Disturbance = field(default_factory=Disturbance)
    x0: tuple[float, float, float] = field(default_factory=_zero3)

    def __post_init__(self):
        x0 = tuple(float(v) for v in self.x0)
        if len(x0) != 3 or not all(math.isfinite(v) for v in x0):
            raise ValueError(
                f"Plant.x0 must be 3 finite numbers (xi1 [m], xi2 [m/s], xi3 [Pa]), got {self.x0!r}"
            )
        pd = self.params.pressure_difference
        if abs(x0[2]) >= pd:
            raise ValueError(
                f"Plant.x0[2] (load pressure xi3 [Pa]) must satisfy |xi3| < P_d = {pd:g} Pa, "
                f"got {x0[2]!r}"
            )
        object.__setattr__(self, "x0", x0)

    def replace(self, **changes) -> Plant:
        return dataclasses.replace(self, **changes)

    def to_vector(self) -> np.ndarray:
        """Flat float64 vector read by the compiled kernels (layout: ``P_*`` constants)."""
        p, ld, d = self.params, self.load, self.disturbance
        v = np.zeros(N_PLANT)
        v[P_B], v[P_VT], v[P_S], v[P_M] = (
            p.bulk_modulus,
            p.total_volume,
            p.piston_area,
            p.mass,
        )
        v[P_B0], v[P_K], v[P_ALPHA], v[P_GAMMA] = (
            p.damping,
            p.valve_gain,
            p.leakage,
            p.leakage_gain,
        )
        v[P_PD] = p.pressure_difference
        v[P_THETA : P_THETA + 4] = ld.theta
        v[P_FC], v[P_FA], v[P_FV] = ld.friction_offset, ld.friction_amplitude, ld.friction_velocity
        v[P_D0], v[P_DAMP], v[P_DW], v[P_DPH] = d.offset, d.amplitude, d.omega, d.phase
        v[P_PLAM] = p.laminar_pressure
        return v

    def rhs(self, t: float, x, u: float) -> np.ndarray:
        """xi' at time t [s], state x, valve current u [A] (MyEq4)."""
        out = np.empty(3)
        plant_rhs(float(t), np.asarray(x, dtype=float), float(u), self.to_vector(), out)
        return out


def plant_from_name(name: str, params: EHSSParams = PAPER, **kw) -> Plant:
    """``"nominal"`` or ``"vibrator-ground"`` (the paper's results use the latter)."""
    if name == "nominal":
        return Plant(params=params, load=nominal_load(params), **kw)
    if name == "vibrator-ground":
        return Plant(params=params, load=LoadModel(), **kw)
    raise ValueError(f"plant must be one of {LOAD_MODELS}, got {name!r}")


# ----------------------------------------------------------------------------------------
# Compiled kernels. Argument order follows python-control: (t, x, u, params).


@nb.njit(cache=True, inline="always")
def regressor(xi1, xi2, xi3):
    """phi(xi) = [1, xi1^2, xi2^2, xi3^2] (PAPER-SPEC 1, MyEq85)."""
    return 1.0, xi1 * xi1, xi2 * xi2, xi3 * xi3


@nb.njit(cache=True, inline="always")
def stiffness(xi1, xi2, xi3, p):
    """True beta(xi) = theta^T phi(xi) [N/m]."""
    f0, f1, f2, f3 = regressor(xi1, xi2, xi3)
    return p[P_THETA] * f0 + p[P_THETA + 1] * f1 + p[P_THETA + 2] * f2 + p[P_THETA + 3] * f3


@nb.njit(cache=True, inline="always")
def friction(xi2, p):
    """True b(xi) = b0 + Delta f(xi) [kg/s]."""
    return p[P_B0] + p[P_FC] + p[P_FA] * math.tanh(xi2 / p[P_FV])


@nb.njit(cache=True, inline="always")
def disturbance(t, p):
    """d(t) [m/s]."""
    return p[P_D0] + p[P_DAMP] * math.sin(p[P_DW] * t + p[P_DPH])


@nb.njit(cache=True, inline="always")
def acceleration(xi1, xi2, xi3, p):
    """Rod acceleration xi2' [m/s^2] (MyEq4, second line); the paper's f(xi)."""
    return (p[P_S] * xi3 - friction(xi2, p) * xi2 - stiffness(xi1, xi2, xi3, p) * xi1) / p[P_M]


@nb.njit(cache=True, inline="always")
def orifice_root(dp, p_lam):
    """sqrt(dp) [Pa^1/2] for dp >= p_lam; C1 quadratic below (laminar transition); 0 at dp <= 0."""
    if dp <= 0.0:
        return 0.0
    if dp >= p_lam:
        return math.sqrt(dp)
    return dp * (3.0 - dp / p_lam) / (2.0 * math.sqrt(p_lam))


@nb.njit(cache=True, inline="always")
def pressure_rate(xi2, xi3, u, p):
    """Load-pressure rate xi3' [Pa/s] (MyEq4, third line), sqrt argument clamped at 0."""
    s = 1.0 if u > 0.0 else (-1.0 if u < 0.0 else 0.0)
    flow = p[P_K] * u * orifice_root(p[P_PD] - s * xi3, p[P_PLAM])
    leak = p[P_ALPHA] * xi3 / (1.0 + p[P_GAMMA] * abs(u))
    return 4.0 * p[P_B] / p[P_VT] * (flow - leak - p[P_S] * xi2)


@nb.njit(cache=True)
def plant_rhs(t, x, u, p, out):
    """Write xi' (MyEq4) into ``out[0:3]``; x[0:3] = (xi1 [m], xi2 [m/s], xi3 [Pa])."""
    xi1, xi2, xi3 = x[0], x[1], x[2]
    out[0] = xi2 + disturbance(t, p)
    out[1] = acceleration(xi1, xi2, xi3, p)
    out[2] = pressure_rate(xi2, xi3, u, p)
