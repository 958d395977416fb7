"""The electro-hydraulic servo system: parameters, load models, disturbance, right-hand side.

Source: Ayinde & El-Ferik, Eq. MyEq4 (the re-indexed strict-feedback form of MyEq1),
Table 1, and the vibrator-ground load of MyEq85, as resolved in docs/interpretations.md,
section 1.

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
flagged as failed by the simulator (docs/interpretations.md, section 1).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import ClassVar

import numba as nb
import numpy as np

from ._jit import LEAF

__all__ = [
    "Disturbance",
    "Spool",
    "EHSSParams",
    "LoadModel",
    "Plant",
    "PAPER",
    "plant_from_name",
    "LOAD_MODELS",
    "Variation",
    "Sensors",
    "STATE_LABELS",
    "N_PLANT_STATES",
]

# Layout of the flat parameter vector the compiled kernels read (see Plant.to_vector).
P_B, P_VT, P_S, P_M, P_B0, P_K, P_ALPHA, P_GAMMA, P_PD = range(9)
P_THETA = 9  # 4 entries: true beta = theta^T phi
P_FC, P_FA, P_FV = 13, 14, 15  # friction perturbation Delta f = c + a tanh(xi2 / v)
P_D0, P_DAMP, P_DW, P_DPH = 16, 17, 18, 19  # d(t) = d0 + amp sin(w t + ph)
P_PLAM = 20  # laminar-transition pressure of the orifice law [Pa]; 0 = pure sqrt
P_UMAX = 21  # valve current limit [A]; inf = none
P_MAMP, P_MW, P_MPH = 22, 23, 24  # m_t(t) = m_t (1 + amp sin(w t + ph))
P_PSDROP, P_PST0, P_PSDUR, P_PSDRIFT = 25, 26, 27, 28  # supply-pressure dip and drift
P_DSTEP, P_DSTEPT = 29, 30  # d(t) += step for t >= step_time
P_DNOISE, P_DNHOLD, P_DNSEED = 31, 32, 33  # d(t) += bounded piecewise-constant noise
P_SNX, P_SNV, P_SNP, P_SNA = 34, 35, 36, 37  # sensor noise std of xi1, xi2, xi3, acceleration
P_SQX, P_SDELAY, P_SSEED = 38, 39, 40  # position quantum [m], one-sample delay, noise seed
# Valve flow branch: 0 = the sign of u (the model); +1 / -1 = that branch's law extended across
# u = 0 (set only by an integrator that locates the switch, kernels/sdirk.py).
P_UMODE = 41
# The plant seam (ehss.plants.registry): the model's code, and how many of its states follow
# the controller's states in the kernels' state vector (docs/plants.md, "The plant seam").
P_MODEL, P_NTAIL = 42, 43
# Spool dynamics of the servo valve (Spool): natural frequency [rad/s] (0 = none, the
# paper's Assumption 3) and damping ratio [1].
P_SPW, P_SPZ = 44, 45
N_PLANT = 46

# The plant's states, named once: (xi1 [m], xi2 [m/s], xi3 [Pa]); controller states follow.
STATE_LABELS = ("xi1", "xi2", "xi3")
N_PLANT_STATES = len(STATE_LABELS)
X_POS, X_VEL, X_PRESS = range(N_PLANT_STATES)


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
    """Bounded velocity disturbance d(t) [m/s] (MyEq4, first line)::

        d(t) = offset + amplitude sin(omega t + phase)
               + step (t >= step_time) + noise_amplitude n_k,   k = floor(t / noise_hold)

    ``n_k`` is uniform in [-1, 1], drawn per hold interval from ``noise_seed`` by a
    counter-based generator (the same seed gives the same d(t) in every run and process).
    The paper's case is the constant ``d = 0.1`` m/s (the default); every other term is 0.
    """

    offset: float = 0.1  # [m/s]
    amplitude: float = 0.0  # [m/s]
    omega: float = 0.0  # [rad/s]
    phase: float = 0.0  # [rad]
    step: float = 0.0  # [m/s], added from step_time on
    step_time: float = 0.0  # [s]
    noise_amplitude: float = 0.0  # [m/s], bound of the piecewise-constant noise
    noise_hold: float = 0.1  # [s], interval over which one noise value is held
    noise_seed: int = 0

    def __post_init__(self):
        _check_finite(
            self,
            {"offset": "m/s", "amplitude": "m/s", "omega": "rad/s", "phase": "rad",
             "step": "m/s", "step_time": "s", "noise_amplitude": "m/s"},
        )  # fmt: skip
        _check_positive(self, {"noise_hold": "s"})
        _check_seed(self, "noise_seed")

    @property
    def bound(self) -> float:
        """sup |d(t)| [m/s]."""
        return abs(self.offset) + abs(self.amplitude) + abs(self.step) + abs(self.noise_amplitude)

    @classmethod
    def zero(cls) -> Disturbance:
        return cls(offset=0.0)

    @classmethod
    def sinusoidal(cls, amplitude: float = 0.1, omega: float = 1.0) -> Disturbance:
        return cls(offset=0.0, amplitude=amplitude, omega=omega)


def _check_seed(obj, name: str) -> None:
    value = getattr(obj, name)
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 0 <= value < 2**52:
        raise ValueError(
            f"{type(obj).__name__}.{name} must be an integer in [0, 2^52), got {value!r}"
        )


@dataclass(frozen=True)
class Variation:
    """Slowly time-varying plant parameters (the paper's Section V claim; all 0 = constant).

    ``m_t(t) = mass (1 + mass_amplitude sin(mass_omega t + mass_phase))`` and
    ``P_s(t) = supply_pressure - supply_drop sin^2(pi (t - drop_start) / drop_duration)`` on
    [drop_start, drop_start + drop_duration] (a smooth dip), ``- supply_drift t``.
    The controller's design model never sees these.
    """

    mass_amplitude: float = 0.0  # [1], relative
    mass_omega: float = 0.0  # [rad/s]
    mass_phase: float = 0.0  # [rad]
    supply_drop: float = 0.0  # [Pa], depth of the dip
    drop_start: float = 0.0  # [s]
    drop_duration: float = 1.0  # [s]
    supply_drift: float = 0.0  # [Pa/s]

    def __post_init__(self):
        _check_finite(
            self,
            {"mass_amplitude": "1", "mass_omega": "rad/s", "mass_phase": "rad",
             "supply_drop": "Pa", "drop_start": "s", "supply_drift": "Pa/s"},
        )  # fmt: skip
        _check_positive(self, {"drop_duration": "s"})
        if not abs(self.mass_amplitude) < 1:
            raise ValueError(
                f"Variation.mass_amplitude must be in (-1, 1) [1] (m_t stays > 0), "
                f"got {self.mass_amplitude!r}"
            )


@dataclass(frozen=True)
class Sensors:
    """What the digital controller measures: noise, quantisation, computation delay.

    Acts only under a sample period (the controller's ``sample_period``): at sample k the
    law sees ``xi_i + std_i n_ik`` (n_ik standard normal from ``seed``, counter-based, so
    reproducible in every process), the position rounded to ``position_resolution``, and
    with ``delay`` the current computed at sample k is applied from sample k + 1.
    All zero (the default) is the paper's perfect measurement.
    """

    position_noise: float = 0.0  # std [m]
    velocity_noise: float = 0.0  # std [m/s]
    pressure_noise: float = 0.0  # std [Pa]
    acceleration_noise: float = 0.0  # std [m/s^2]
    position_resolution: float = 0.0  # encoder quantum [m]; 0 = none
    delay: bool = False  # one-sample computation delay
    seed: int = 0

    def __post_init__(self):
        for name, unit in (
            ("position_noise", "m"), ("velocity_noise", "m/s"), ("pressure_noise", "Pa"),
            ("acceleration_noise", "m/s^2"), ("position_resolution", "m"),
        ):  # fmt: skip
            v = getattr(self, name)
            if isinstance(v, bool) or not (
                isinstance(v, int | float) and math.isfinite(v) and v >= 0
            ):
                raise ValueError(f"Sensors.{name} must be a finite number >= 0 [{unit}], got {v!r}")
        if not isinstance(self.delay, bool):
            raise ValueError(f"Sensors.delay must be true or false, got {self.delay!r}")
        _check_seed(self, "seed")

    @property
    def ideal(self) -> bool:
        """True when the controller sees the exact states at once."""
        return (
            self.position_noise == self.velocity_noise == self.pressure_noise == 0.0
            and self.acceleration_noise == self.position_resolution == 0.0
            and not self.delay
        )


@dataclass(frozen=True)
class Spool:
    """Second-order dynamics of the valve spool, which the paper neglects (Assumption 3).

    The flow of MyEq4 follows the spool's current-equivalent position u_v [A] instead of
    the commanded current u: ``u_v'' = w^2 (u - u_v) - 2 zeta w u_v'`` with w = 2 pi
    ``bandwidth_hz``, the frequency at which the valve's phase lag is 90 degrees (for a
    second-order spool its natural frequency; docs/plants.md, "Spool dynamics").

    Parameters
    ----------
    bandwidth_hz : float
        -90 degree frequency of the spool [Hz], > 0.
    damping : float
        Damping ratio zeta [1], > 0.
    """

    bandwidth_hz: float = 100.0
    damping: float = 0.7
    _UNITS: ClassVar[dict] = {"bandwidth_hz": "Hz", "damping": "1"}

    def __post_init__(self):
        _check_positive(self, self._UNITS)

    @property
    def omega(self) -> float:
        """Natural frequency [rad/s]."""
        return 2.0 * math.pi * self.bandwidth_hz


def _zero3() -> tuple[float, float, float]:
    return (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Plant:
    """An EHSS: physical constants, load model, disturbance and initial state.

    ``x0`` is (xi1 [m], xi2 [m/s], xi3 [Pa]) at t = 0; |xi3| must be below P_d.
    ``current_limit`` [A] saturates the valve current the controller commands (None: no
    limit, as in the paper); ``variation`` makes m_t and P_s vary in time; ``sensors`` is
    what a digital controller measures. These are the true plant: a controller's law reads
    only its own design model (``controller.design``) and the measured signals.
    """

    params: EHSSParams = PAPER
    load: LoadModel = field(default_factory=LoadModel)
    disturbance: Disturbance = field(default_factory=Disturbance)
    x0: tuple[float, float, float] = field(default_factory=_zero3)
    current_limit: float | None = None  # [A]
    variation: Variation = field(default_factory=Variation)
    sensors: Sensors = field(default_factory=Sensors)
    spool: Spool | None = None

    # The plant seam (ehss.plants.registry): the registry name and code of this model.
    model: ClassVar[str] = "paper"
    MODEL_CODE: ClassVar[int] = 0

    def __post_init__(self):
        if self.spool is not None and not isinstance(self.spool, Spool):
            raise ValueError(f"Plant.spool must be None or an ehss.plant.Spool, got {self.spool!r}")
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
        lim = self.current_limit
        if lim is not None and (
            isinstance(lim, bool) or not isinstance(lim, int | float) or not lim > 0
        ):
            raise ValueError(
                f"Plant.current_limit must be None (no limit) or a number > 0 [A], got {lim!r}"
            )
        if self.params.supply_pressure - self.variation.supply_drop <= self.params.return_pressure:
            raise ValueError(
                "Variation.supply_drop must keep P_s above P_r [Pa], got drop "
                f"{self.variation.supply_drop!r} with P_s={self.params.supply_pressure!r}"
            )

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
        v[P_UMAX] = math.inf if self.current_limit is None else float(self.current_limit)
        va = self.variation
        v[P_MAMP], v[P_MW], v[P_MPH] = va.mass_amplitude, va.mass_omega, va.mass_phase
        v[P_PSDROP], v[P_PST0] = va.supply_drop, va.drop_start
        v[P_PSDUR], v[P_PSDRIFT] = va.drop_duration, va.supply_drift
        v[P_DSTEP], v[P_DSTEPT] = d.step, d.step_time
        v[P_DNOISE], v[P_DNHOLD], v[P_DNSEED] = d.noise_amplitude, d.noise_hold, d.noise_seed
        se = self.sensors
        v[P_SNX], v[P_SNV] = se.position_noise, se.velocity_noise
        v[P_SNP], v[P_SNA] = se.pressure_noise, se.acceleration_noise
        v[P_SQX], v[P_SDELAY], v[P_SSEED] = se.position_resolution, float(se.delay), se.seed
        v[P_MODEL] = self.MODEL_CODE
        if self.spool is not None:
            v[P_NTAIL] = 2
            v[P_SPW], v[P_SPZ] = self.spool.omega, self.spool.damping
        return v

    # ------------------------------------------------------------ the plant seam
    def kernel_vector(self) -> np.ndarray:
        """The vector the compiled kernels read (:meth:`to_vector`)."""
        return self.to_vector()

    def initial_signals(self) -> tuple[float, float, float]:
        """The measured block at t = 0: (xi1 [m], xi2 [m/s], xi3 [Pa])."""
        return self.x0

    def initial_tail(self) -> np.ndarray:
        """The states after the controller's at t = 0: the spool's (u_v [A], u_v' [A/s]) at
        rest, or none."""
        return np.zeros(0 if self.spool is None else 2)

    @property
    def tail_labels(self) -> tuple[str, ...]:
        return () if self.spool is None else ("u_v", "u_v_dot")

    def tail_scale(self) -> np.ndarray:
        """Typical magnitudes of the tail states (the absolute tolerance is rtol times
        these): 0.01 A for u_v and 0.01 A times the spool's natural frequency for u_v'."""
        if self.spool is None:
            return np.zeros(0)
        return np.array([1e-2, 1e-2 * self.spool.omega])

    @property
    def design_params(self) -> EHSSParams:
        """The constants a controller's design model takes by default: Table 1 or ``params``."""
        return self.params

    def rhs(self, t: float, x, u: float) -> np.ndarray:
        """xi' at time t [s], state x, valve current u [A] (MyEq4)."""
        if self.spool is not None:
            raise ValueError("Plant.rhs gives MyEq4's three rates; a plant with a spool has "
                             "five states: use ehss.plants.registry.plant_rates")  # fmt: skip
        out = np.empty(N_PLANT_STATES)
        p = self.to_vector()
        plant_rhs(float(t), np.asarray(x, dtype=float), saturate_current(float(u), p), p, out)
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


@nb.njit(**LEAF, inline="always")
def regressor(xi1, xi2, xi3):
    """phi(xi) = [1, xi1^2, xi2^2, xi3^2] (docs/interpretations.md, section 1, MyEq85)."""
    return 1.0, xi1 * xi1, xi2 * xi2, xi3 * xi3


@nb.njit(**LEAF, inline="always")
def stiffness(xi1, xi2, xi3, p):
    """True beta(xi) = theta^T phi(xi) [N/m]."""
    f0, f1, f2, f3 = regressor(xi1, xi2, xi3)
    return p[P_THETA] * f0 + p[P_THETA + 1] * f1 + p[P_THETA + 2] * f2 + p[P_THETA + 3] * f3


# tanh by its Taylor series below this |x| (terms to x^11: truncation below 1.3e-17 relative).
TANH_SERIES = 0.0625
# tanh(x) rounds to +-1 in double precision from |x| = 19.06 on.
TANH_ONE = 19.5


@nb.njit(**LEAF, inline="always")
def fast_tanh(x):
    """tanh(x), within 1.5e-15 relative of ``math.tanh`` (measured: 9.9e-16, 4.5 ulp).

    One ``exp`` (or a polynomial near 0) where the C library's tanh goes through
    ``expm1``: 6.5-7 ns instead of 13-26 ns per call on the development machine, and the
    friction law's tanh is evaluated in every closed-loop evaluation (16 % of a
    certainty-equivalence run's compiled time went to it; docs/numerics.md).
    """
    ax = abs(x)
    if ax < TANH_SERIES:
        z = x * x
        q = -1382.0 / 155925.0  # Horner on the odd series x - x^3/3 + 2 x^5/15 - ...
        q = q * z + 62.0 / 2835.0
        q = q * z - 17.0 / 315.0
        q = q * z + 2.0 / 15.0
        q = q * z - 1.0 / 3.0
        return x + x * z * q
    if ax > TANH_ONE:
        return math.copysign(1.0, x)
    e = math.exp(2.0 * ax)  # in [1.13, 8.7e16]: (e - 1) / (e + 1) loses at most 3 bits
    return math.copysign((e - 1.0) / (e + 1.0), x)


@nb.njit(**LEAF, inline="always")
def friction(xi2, p):
    """True b(xi) = b0 + Delta f(xi) [kg/s]; Delta f = c + a tanh(xi2 / v)."""
    return p[P_B0] + p[P_FC] + p[P_FA] * fast_tanh(xi2 / p[P_FV])


@nb.njit(**LEAF)
def hash_uniform(seed, k, channel):
    """Counter-based uniform in [0, 1) from (seed, k, channel): splitmix64 finaliser."""
    z = np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15)
    z ^= np.uint64(k) * np.uint64(0xBF58476D1CE4E5B9)
    z ^= np.uint64(channel) * np.uint64(0x94D049BB133111EB)
    z ^= z >> np.uint64(30)
    z *= np.uint64(0xBF58476D1CE4E5B9)
    z ^= z >> np.uint64(27)
    z *= np.uint64(0x94D049BB133111EB)
    z ^= z >> np.uint64(31)
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@nb.njit(**LEAF)
def hash_normal(seed, k, channel):
    """Standard normal from (seed, k, channel) by Box-Muller on two counter-based uniforms."""
    u1 = hash_uniform(seed, k, 2 * channel)
    u2 = hash_uniform(seed, k, 2 * channel + 1)
    return math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(2.0 * math.pi * u2)


@nb.njit(**LEAF, inline="always")
def disturbance(t, p):
    """d(t) [m/s] (see :class:`Disturbance`); every extra term is exactly 0 by default."""
    d = p[P_D0]
    if p[P_DAMP] != 0.0:  # skipped when 0: the same value without the cost of the sine
        d += p[P_DAMP] * math.sin(p[P_DW] * t + p[P_DPH])
    if p[P_DSTEP] != 0.0 and t >= p[P_DSTEPT]:
        d += p[P_DSTEP]
    if p[P_DNOISE] != 0.0:
        k = int(math.floor(t / p[P_DNHOLD]))
        d += p[P_DNOISE] * (2.0 * hash_uniform(int(p[P_DNSEED]), k, 7) - 1.0)
    return d


@nb.njit(**LEAF, inline="always")
def mass_at(t, p):
    """m_t(t) [kg] (:class:`Variation`); exactly p[P_M] when the amplitude is 0."""
    if p[P_MAMP] == 0.0:
        return p[P_M]
    return p[P_M] * (1.0 + p[P_MAMP] * math.sin(p[P_MW] * t + p[P_MPH]))


@nb.njit(**LEAF, inline="always")
def pressure_difference_at(t, p):
    """P_d(t) = P_s(t) - P_r [Pa] (:class:`Variation`); exactly p[P_PD] when constant."""
    pd = p[P_PD]
    if p[P_PSDRIFT] != 0.0:
        pd -= p[P_PSDRIFT] * t
    if p[P_PSDROP] != 0.0:
        s = (t - p[P_PST0]) / p[P_PSDUR]
        if 0.0 <= s <= 1.0:
            w = math.sin(math.pi * s)
            pd -= p[P_PSDROP] * w * w
    return pd


@nb.njit(**LEAF, inline="always")
def acceleration(xi1, xi2, xi3, p):
    """Rod acceleration xi2' [m/s^2] at the constant mass p[P_M] (MyEq4); the paper's f(xi)."""
    return (p[P_S] * xi3 - friction(xi2, p) * xi2 - stiffness(xi1, xi2, xi3, p) * xi1) / p[P_M]


@nb.njit(**LEAF, inline="always")
def acceleration_at(t, xi1, xi2, xi3, p):
    """Rod acceleration xi2' [m/s^2] of the true plant at time t (mass m_t(t))."""
    force = p[P_S] * xi3 - friction(xi2, p) * xi2 - stiffness(xi1, xi2, xi3, p) * xi1
    return force / mass_at(t, p)


@nb.njit(**LEAF, inline="always")
def orifice_root(dp, p_lam):
    """sqrt(dp) [Pa^1/2] for dp >= p_lam; C1 quadratic below (laminar transition); 0 at dp <= 0."""
    if dp <= 0.0:
        return 0.0
    if dp >= p_lam:
        return math.sqrt(dp)
    return dp * (3.0 - dp / p_lam) / (2.0 * math.sqrt(p_lam))


@nb.njit(**LEAF, inline="always")
def pressure_rate(xi2, xi3, u, p, pd):
    """Load-pressure rate xi3' [Pa/s] (MyEq4, third line) at supply difference ``pd`` [Pa];
    the sqrt argument is clamped at 0.

    The law switches branch with the sign of u (which valve edges open): the flow's sqrt
    argument and the leakage's |u| change there, so xi3' is continuous at u = 0 (both terms
    meet at u = 0) but its slope in u jumps (by about half of it at Table 1's leakage gain).
    With ``p[P_UMODE]`` = +1 or -1 the branch is frozen: that branch's expressions continued
    across u = 0, smooth, for an integrator that ends its steps on the switch.
    """
    mode = p[P_UMODE]
    if mode != 0.0:
        s = mode
    else:
        s = 1.0 if u > 0.0 else (-1.0 if u < 0.0 else 0.0)
    return branch_pressure_rate(xi2, xi3, u, s, p, pd)


@nb.njit(**LEAF, inline="always")
def branch_pressure_rate(xi2, xi3, u, s, p, pd):
    """:func:`pressure_rate` on the branch ``s`` (+1, -1 or 0: the sign the valve opens
    with) at valve current ``u`` [A]."""
    flow = p[P_K] * u * orifice_root(pd - s * xi3, p[P_PLAM])
    leak = p[P_ALPHA] * xi3 / (1.0 + p[P_GAMMA] * (s * u))
    return 4.0 * p[P_B] / p[P_VT] * (flow - leak - p[P_S] * xi2)


@nb.njit(**LEAF, inline="always")
def saturate_current(u, p):
    """The valve current the plant receives [A]: u clipped to +-p[P_UMAX] (inf = none)."""
    umax = p[P_UMAX]
    if u > umax:
        return umax
    if u < -umax:
        return -umax
    return u


@nb.njit(**LEAF)
def plant_rhs(t, x, u, p, out):
    """Write xi' (MyEq4) into ``out[0:3]``; x[0:3] = (xi1 [m], xi2 [m/s], xi3 [Pa]).

    ``u`` [A] is the current reaching the valve (already limited by the caller).
    """
    plant_rhs_acc(t, x, u, acceleration_at(t, x[X_POS], x[X_VEL], x[X_PRESS], p), p, out)


@nb.njit(**LEAF, inline="always")
def plant_rhs_acc(t, x, u, acc, p, out):
    """:func:`plant_rhs` given the acceleration ``acc`` = ``acceleration_at(t, x, p)``
    [m/s^2] (the closed loop has it already: the law measures it)."""
    out[X_POS] = x[X_VEL] + disturbance(t, p)
    out[X_VEL] = acc
    out[X_PRESS] = pressure_rate(x[X_VEL], x[X_PRESS], u, p, pressure_difference_at(t, p))


# ----------------------------------------------------------------------------------------
# The plant seam (ehss.plants.registry): what the closed loop reads of this model.


@nb.njit(**LEAF, inline="always")
def signals(t, x, p):
    """The measured block (xi1 [m], xi2 [m/s], xi3 [Pa], xi2' [m/s^2]) at state ``x``."""
    return x[X_POS], x[X_VEL], x[X_PRESS], acceleration_at(t, x[X_POS], x[X_VEL], x[X_PRESS], p)


@nb.njit(**LEAF, inline="always")
def rates(t, x, u, acc, p, out):
    """The plant's rates into ``out``: xi' (MyEq4) in out[0:3] given the acceleration
    ``acc`` of :func:`signals`, and with a spool (:class:`Spool`) its two states, the last
    two of ``x``, whose position u_v [A] then drives the flow instead of ``u``.

    With a spool the flow's branch is the sign of u_v (the integrators' frozen branch,
    ``P_UMODE``, is that of u and does not apply)."""
    if p[P_SPW] == 0.0:
        plant_rhs_acc(t, x, u, acc, p, out)
        return
    k = x.shape[0] - 2
    uv = x[k]
    s = 1.0 if uv > 0.0 else (-1.0 if uv < 0.0 else 0.0)
    out[X_POS] = x[X_VEL] + disturbance(t, p)
    out[X_VEL] = acc
    out[X_PRESS] = branch_pressure_rate(x[X_VEL], x[X_PRESS], uv, s, p,
                                        pressure_difference_at(t, p))  # fmt: skip
    w = p[P_SPW]
    out[k] = x[k + 1]
    out[k + 1] = w * w * (u - uv) - 2.0 * p[P_SPZ] * w * x[k + 1]
