"""``valve-cylinder``: the model of a real axis (docs/plants.md).

A four-way servo or proportional valve parametrised as datasheets are (rated flow at a rated
pressure drop, rated current, overlap, internal leakage, spool dynamics), a single- or
double-rod cylinder with two chamber pressures (dead and hose volumes, cross-port and
external leakage, a relief valve on each chamber), oil with entrained air, seal friction
(viscous + Coulomb + Stribeck, or LuGre), end stops, and a mass-spring load with an external
force. Every part can be switched off; the equations and their sources are in
docs/plants.md.

States (SI), in this order; the spool and LuGre states exist only where switched on:

===== ================================================ ======
name  meaning                                          unit
===== ================================================ ======
x     piston position from the fully retracted end     m
v     piston velocity (positive: extending)             m/s
p_a   pressure of the cap-side chamber A (gauge)        Pa
p_b   pressure of the rod-side chamber B (gauge)        Pa
s     spool position, fraction of rated opening         1
s_dot spool velocity (second-order spool only)          1/s
z     LuGre bristle deflection (LuGre friction only)    m
===== ================================================ ======

Input: the valve current u [A]. Pressures are gauge; the air model and the cavitation floor
use absolute pressure p + ``ATMOSPHERE``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import ClassVar

import numba as nb
import numpy as np

from .._jit import LEAF
from ..plant import (
    N_PLANT,
    P_MODEL,
    P_NTAIL,
    P_PD,
    P_SDELAY,
    P_SNA,
    P_SNP,
    P_SNV,
    P_SNX,
    P_SQX,
    P_SSEED,
    P_UMAX,
    Sensors,
    orifice_root,
)

__all__ = [
    "ATMOSPHERE",
    "Cylinder",
    "Valve",
    "Fluid",
    "Friction",
    "EndStops",
    "Load",
    "ValveCylinder",
    "SPOOL_MODELS",
    "FRICTION_MODELS",
    "RATINGS",
    "vc_rhs",
    "vc_power",
]

ATMOSPHERE = 101_325.0  # [Pa] absolute pressure of the atmosphere (the air model's reference)
SPOOL_MODELS = ("none", "first-order", "second-order")
FRICTION_MODELS = ("stribeck", "lugre")
RATINGS = ("per-land", "valve")
VOLUME_MODELS = ("position-dependent", "mid-stroke")
DESIGN_DAMPING_FLOOR = 1e-6  # [kg/s] smallest viscous friction of a design model
# A closed-loop run fails once its load pressure exceeds this multiple of the relief
# pressure: the model keeps its pressures physical, so only a diverging run gets there.
PRESSURE_LIMIT = 2.0

# Layout of the flat parameter vector the compiled right-hand side reads (named once).
_SLOTS = (
    "ps", "pt", "aa", "ab", "stroke", "v0a", "v0b", "vol_mode", "c_ip", "c_epa", "c_epb",
    "kv", "i_rated", "overlap", "k_leak", "p_lam", "spool", "tau", "omega", "zeta",
    "beta", "air", "poly", "p_floor", "p_relief", "k_relief",
    "fric", "f_visc", "f_coul", "f_stri", "v_stri", "v_smooth", "sigma0", "sigma1",
    "k_stop", "c_stop", "mass", "k_spring", "x_spring", "f_ext",
)  # fmt: skip
V = {name: i for i, name in enumerate(_SLOTS)}
N_VC = len(_SLOTS)
(V_PS, V_PT, V_AA, V_AB, V_STROKE, V_V0A, V_V0B, V_VOLMODE, V_CIP, V_CEPA, V_CEPB, V_KV,
 V_IRATED, V_OVERLAP, V_KLEAK, V_PLAM, V_SPOOL, V_TAU, V_OMEGA, V_ZETA, V_BETA, V_AIR,
 V_POLY, V_PFLOOR, V_PRELIEF, V_KRELIEF, V_FRIC, V_FVISC, V_FCOUL, V_FSTRI, V_VSTRI,
 V_VSMOOTH, V_SIGMA0, V_SIGMA1, V_KSTOP, V_CSTOP, V_MASS, V_KSPRING, V_XSPRING,
 V_FEXT) = range(N_VC)  # fmt: skip


def _number(owner: str, name: str, value, *, low=None, low_open=False, high=None,
            high_open=False, unit: str = "") -> float:  # fmt: skip
    """``value`` as a finite float inside its range, or a ValueError naming all three."""
    where = f"{owner}.{name}"
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ValueError(f"{where} must be a number [{unit}], got {value!r}")
    x = float(value)
    lo = "" if low is None else ("(" if low_open else "[") + f"{low:g}"
    hi = "" if high is None else f"{high:g}" + (")" if high_open else "]")
    rng = f"{lo or '(-inf'}, {hi or 'inf)'}"
    bad = not math.isfinite(x)
    if low is not None:
        bad |= x <= low if low_open else x < low
    if high is not None:
        bad |= x >= high if high_open else x > high
    if bad:
        raise ValueError(f"{where} must be in {rng} [{unit}], got {value!r}")
    return x


def _field(obj, owner: str, name: str, **bounds) -> float:
    """:func:`_number` on the field ``name`` of ``obj``, in the unit its class's ``_UNITS``
    declares (one table of units per part)."""
    return _number(owner, name, getattr(obj, name), unit=type(obj)._UNITS[name], **bounds)


def _choice(owner: str, name: str, value, options) -> str:
    if value not in options:
        raise ValueError(f"{owner}.{name} must be one of {list(options)}, got {value!r}")
    return value


@dataclass(frozen=True)
class Cylinder:
    """Single- or double-rod cylinder.

    Parameters
    ----------
    bore : float
        Piston diameter [m].
    rod : float
        Rod diameter on side B [m]; 0 for none.
    rod_a : float
        Rod diameter on side A [m]: 0 (default) is a single-rod (differential) cylinder,
        ``rod_a = rod`` a symmetric double-rod cylinder.
    stroke : float
        Stroke [m]; position 0 is the fully retracted end.
    dead_volume_a, dead_volume_b : float
        Volume of each side at its end of stroke: the valve-to-cylinder passages and end
        volumes [m^3].
    hose_volume_a, hose_volume_b : float
        Hose or pipe volume between valve and cylinder on each side [m^3].
    cross_port_leakage : float
        Internal (piston seal) leakage coefficient, flow A -> B per pressure difference
        [m^3/(s Pa)].
    external_leakage_a, external_leakage_b : float
        External (rod seal) leakage coefficients to the drain at tank pressure [m^3/(s Pa)].
    volumes : {"position-dependent", "mid-stroke"}
        ``mid-stroke`` freezes both chamber volumes at their mid-stroke values (Merritt's
        linearisation assumption, and the paper's model).
    """

    # SI unit of each numeric field: what its range check and the uncertainty paths show
    _UNITS: ClassVar[dict] = {
        "bore": "m", "rod": "m", "rod_a": "m", "stroke": "m", "dead_volume_a": "m^3",
        "dead_volume_b": "m^3", "hose_volume_a": "m^3", "hose_volume_b": "m^3",
        "cross_port_leakage": "m^3/(s Pa)", "external_leakage_a": "m^3/(s Pa)",
        "external_leakage_b": "m^3/(s Pa)",
    }

    bore: float = 0.063
    rod: float = 0.036
    rod_a: float = 0.0
    stroke: float = 0.5
    dead_volume_a: float = 5e-5
    dead_volume_b: float = 5e-5
    hose_volume_a: float = 0.0
    hose_volume_b: float = 0.0
    cross_port_leakage: float = 0.0
    external_leakage_a: float = 0.0
    external_leakage_b: float = 0.0
    volumes: str = "position-dependent"

    def __post_init__(self):
        o = "plant.cylinder"
        _field(self, o, "bore", low=0.0, low_open=True)
        for name in ("rod", "rod_a"):
            d = _field(self, o, name, low=0.0)
            if d >= self.bore:
                raise ValueError(
                    f"{o}.{name} must be smaller than the bore {self.bore:g} m, got {d!r}"
                )
        _field(self, o, "stroke", low=0.0, low_open=True)
        for name in ("dead_volume_a", "dead_volume_b", "hose_volume_a", "hose_volume_b"):
            _field(self, o, name, low=0.0)
        for name in ("cross_port_leakage", "external_leakage_a", "external_leakage_b"):
            _field(self, o, name, low=0.0)
        _choice(o, "volumes", self.volumes, VOLUME_MODELS)
        if self.volume_a(0.0) <= 0.0 or self.volume_b(self.stroke) <= 0.0:
            raise ValueError(
                f"{o}: the chamber volume at its end of stroke must be > 0 m^3 (dead + hose "
                f"volume), got A {self.volume_a(0.0):g}, B {self.volume_b(self.stroke):g}"
            )

    @property
    def area_a(self) -> float:
        """Piston area on side A [m^2]."""
        return math.pi / 4.0 * (self.bore**2 - self.rod_a**2)

    @property
    def area_b(self) -> float:
        """Annulus area on side B [m^2]."""
        return math.pi / 4.0 * (self.bore**2 - self.rod**2)

    @property
    def area_ratio(self) -> float:
        """A_A / A_B [1]."""
        return self.area_a / self.area_b

    def volume_a(self, x: float) -> float:
        """Volume of chamber A at position x [m^3]."""
        if self.volumes == "mid-stroke":
            x = 0.5 * self.stroke
        return self.dead_volume_a + self.hose_volume_a + self.area_a * x

    def volume_b(self, x: float) -> float:
        """Volume of chamber B at position x [m^3]."""
        if self.volumes == "mid-stroke":
            x = 0.5 * self.stroke
        return self.dead_volume_b + self.hose_volume_b + self.area_b * (self.stroke - x)


@dataclass(frozen=True)
class Valve:
    """Four-way servo or proportional valve as a datasheet gives it.

    Parameters
    ----------
    rated_flow : float
        Q_N [m^3/s] at the rated current and ``rated_pressure_drop``.
    rated_pressure_drop : float
        Delta p_N [Pa]: across one land (``rating = "per-land"``) or across both lands of the
        flow path, P -> A plus B -> T (``rating = "valve"``; catalogues of servo valves often
        give 70 bar over the valve, i.e. 35 bar per land).
    rating : {"per-land", "valve"}
    rated_current : float
        Current that opens the valve fully [A]; the command is clipped at +-1 of it.
    overlap : float
        Spool overlap as a fraction of the rated opening [1], in (-1, 1): positive is an
        overlapped (closed-centre, dead band) spool, negative an underlapped one.
    leakage_flow : float
        Internal leakage at the centre [m^3/s] at ``leakage_pressure`` from P to T.
    leakage_pressure : float
        Pressure difference P -> T at which ``leakage_flow`` is given [Pa].
    spool : {"none", "first-order", "second-order"}
        Spool dynamics from the command to the spool position.
    bandwidth_hz : float
        Second order: the -90 degree phase frequency [Hz] (equal to the natural frequency);
        first order: the -45 degree (corner) frequency [Hz]. See :meth:`from_step_time`.
    damping : float
        Damping ratio of the second-order spool [1].
    laminar_pressure : float
        Pressure drop below which each orifice's root law turns laminar (C1, the paper
        model's regularisation) [Pa]; 0 is the pure root.
    """

    # SI unit of each numeric field: what its range check and the uncertainty paths show
    _UNITS: ClassVar[dict] = {
        "rated_flow": "m^3/s", "rated_pressure_drop": "Pa", "rated_current": "A",
        "overlap": "1", "leakage_flow": "m^3/s", "leakage_pressure": "Pa", "bandwidth_hz": "Hz",
        "damping": "1", "laminar_pressure": "Pa",
    }

    rated_flow: float = 6.667e-4
    rated_pressure_drop: float = 35e5
    rating: str = "per-land"
    rated_current: float = 0.01
    overlap: float = 0.0
    leakage_flow: float = 0.0
    leakage_pressure: float = 70e5
    spool: str = "none"
    bandwidth_hz: float = 80.0
    damping: float = 0.7
    laminar_pressure: float = 1e3

    def __post_init__(self):
        o = "plant.valve"
        _field(self, o, "rated_flow", low=0.0, low_open=True)
        _field(self, o, "rated_pressure_drop", low=0.0, low_open=True)
        _choice(o, "rating", self.rating, RATINGS)
        _field(self, o, "rated_current", low=0.0, low_open=True)
        _number(o, "overlap", self.overlap, low=-1.0, low_open=True, high=1.0, high_open=True)
        _field(self, o, "leakage_flow", low=0.0)
        _field(self, o, "leakage_pressure", low=0.0, low_open=True)
        _choice(o, "spool", self.spool, SPOOL_MODELS)
        _field(self, o, "bandwidth_hz", low=0.0, low_open=True)
        _field(self, o, "damping", low=0.0, low_open=True)
        _field(self, o, "laminar_pressure", low=0.0)

    @property
    def land_coefficient(self) -> float:
        """K_v [m^3/(s Pa^1/2)]: the flow of one fully open land is K_v sqrt(Delta p_land)."""
        drop = self.rated_pressure_drop
        if self.rating == "valve":
            drop = 0.5 * drop
        return self.rated_flow / math.sqrt(drop)

    @property
    def leak_coefficient(self) -> float:
        """Coefficient of each of the four leakage paths [m^3/(s Pa^1/2)]: at the centre,
        P -> A -> T and P -> B -> T each pass half of ``leakage_flow`` across two equal
        drops of ``leakage_pressure / 2``."""
        return 0.5 * self.leakage_flow / math.sqrt(0.5 * self.leakage_pressure)

    def flow(self, drop: float, current: float | None = None) -> float:
        """Flow of one land [m^3/s] at ``drop`` [Pa] across it and ``current`` [A] (default
        the rated current)."""
        i = self.rated_current if current is None else current
        s = min(max(i / self.rated_current, -1.0), 1.0)
        a = max(s - self.overlap, 0.0) / (1.0 - self.overlap)
        return self.land_coefficient * a * math.sqrt(max(drop, 0.0))

    @property
    def phase90_hz(self) -> float:
        """The -90 degree phase frequency [Hz] (inf without spool dynamics; a first-order
        spool never reaches -90 degrees, so its 'bandwidth' is its corner frequency)."""
        if self.spool == "none":
            return math.inf
        return self.bandwidth_hz

    @staticmethod
    def from_step_time(step_time: float, spool: str = "second-order", damping: float = 0.7):
        """The ``bandwidth_hz`` [Hz] that gives a 0-90 % step response time ``step_time``
        [s] (datasheets give the 0-100 % time of a step, which a linear model never
        reaches; the 90 % point is the convention used here, docs/plants.md)."""
        _number("plant.valve", "step_time", step_time, low=0.0, low_open=True, unit="s")
        if spool == "first-order":
            return math.log(10.0) / step_time / (2.0 * math.pi)
        t90 = _second_order_t90(damping)  # in units of 1/omega_n
        return t90 / step_time / (2.0 * math.pi)


def _second_order_t90(zeta: float) -> float:
    """0-90 % rise time of omega_n^2 / (s^2 + 2 zeta omega_n s + omega_n^2), times omega_n."""
    from scipy.optimize import brentq
    from scipy.signal import lti, step

    t = np.linspace(0.0, 40.0 / max(zeta, 0.05), 40_001)
    _, y = step(lti([1.0], [1.0, 2.0 * zeta, 1.0]), T=t)
    k = int(np.argmax(y >= 0.9))
    f = lambda tt: np.interp(tt, t, y) - 0.9  # noqa: E731
    return brentq(f, t[k - 1], t[k])


@dataclass(frozen=True)
class Fluid:
    """Oil, possibly with entrained air.

    Parameters
    ----------
    bulk_modulus : float
        Bulk modulus of the pure oil [Pa].
    air_fraction : float
        Volume fraction of entrained air at atmospheric pressure [1], in [0, 1).
    polytropic_index : float
        Polytropic exponent of the air [1] (1 isothermal, 1.4 adiabatic).
    cavitation_pressure : float
        Absolute pressure below which no chamber pressure falls [Pa] (vapour pressure).
    """

    # SI unit of each numeric field: what its range check and the uncertainty paths show
    _UNITS: ClassVar[dict] = {
        "bulk_modulus": "Pa", "air_fraction": "1", "polytropic_index": "1",
        "cavitation_pressure": "Pa",
    }

    bulk_modulus: float = 1.6e9
    air_fraction: float = 0.0
    polytropic_index: float = 1.4
    cavitation_pressure: float = 2e3

    def __post_init__(self):
        o = "plant.fluid"
        _field(self, o, "bulk_modulus", low=0.0, low_open=True)
        _field(self, o, "air_fraction", low=0.0, high=1.0, high_open=True)
        _field(self, o, "polytropic_index", low=1.0, high=1.4)
        _field(self, o, "cavitation_pressure", low=0.0, high=ATMOSPHERE, high_open=True)

    def effective_bulk_modulus(self, p):
        """beta_e(p) [Pa] at gauge pressure p [Pa] (docs/plants.md, "Equations")."""
        return _beta_eff(np.asarray(p, dtype=float), self.bulk_modulus, self.air_fraction,
                         self.polytropic_index, self.cavitation_pressure)  # fmt: skip


@dataclass(frozen=True)
class Friction:
    """Seal friction: viscous + Coulomb + Stribeck (smooth), or LuGre.

    Parameters
    ----------
    model : {"stribeck", "lugre"}
    viscous : float
        Viscous coefficient [N s/m].
    coulomb : float
        Coulomb (sliding) friction force [N].
    stribeck_force : float
        Breakaway (static) force [N], at least ``coulomb``.
    stribeck_velocity : float
        Stribeck velocity [m/s].
    smoothing_velocity : float
        Velocity over which the smooth sign tanh(v / v_s) of the Stribeck model turns
        [m/s].
    bristle_stiffness, bristle_damping : float
        LuGre sigma0 [N/m] and sigma1 [N s/m].
    """

    # SI unit of each numeric field: what its range check and the uncertainty paths show
    _UNITS: ClassVar[dict] = {
        "viscous": "N s/m", "coulomb": "N", "stribeck_force": "N", "stribeck_velocity": "m/s",
        "smoothing_velocity": "m/s", "bristle_stiffness": "N/m", "bristle_damping": "N s/m",
    }

    model: str = "stribeck"
    viscous: float = 0.0
    coulomb: float = 0.0
    stribeck_force: float = 0.0
    stribeck_velocity: float = 0.01
    smoothing_velocity: float = 1e-4
    bristle_stiffness: float = 1e7
    bristle_damping: float = 3e3

    def __post_init__(self):
        o = "plant.friction"
        _choice(o, "model", self.model, FRICTION_MODELS)
        _field(self, o, "viscous", low=0.0)
        _field(self, o, "coulomb", low=0.0)
        _field(self, o, "stribeck_force", low=0.0)
        if self.stribeck_force and self.stribeck_force < self.coulomb:
            raise ValueError(
                f"{o}.stribeck_force must be >= coulomb ({self.coulomb:g} N) or 0, "
                f"got {self.stribeck_force!r}"
            )
        for name in ("stribeck_velocity", "smoothing_velocity"):
            _field(self, o, name, low=0.0, low_open=True)
        _field(self, o, "bristle_stiffness", low=0.0, low_open=True)
        _field(self, o, "bristle_damping", low=0.0)


@dataclass(frozen=True)
class EndStops:
    """End stops: a stiff spring-damper acting beyond each end of the stroke.

    Parameters
    ----------
    enabled : bool
    stiffness : float
        [N/m].
    damping : float
        [N s/m], acting only while the piston is beyond an end.
    """

    # SI unit of each numeric field: what its range check and the uncertainty paths show
    _UNITS: ClassVar[dict] = {
        "stiffness": "N/m", "damping": "N s/m",
    }

    enabled: bool = True
    stiffness: float = 1e8
    damping: float = 1e5

    def __post_init__(self):
        if not isinstance(self.enabled, bool):
            raise ValueError(f"plant.end_stops.enabled must be true or false, got {self.enabled!r}")
        _field(self, "plant.end_stops", "stiffness", low=0.0)
        _field(self, "plant.end_stops", "damping", low=0.0)


@dataclass(frozen=True)
class Load:
    """Moving mass, a spring and a constant external force.

    Parameters
    ----------
    mass : float
        Piston, rod and load [kg].
    spring : float
        Spring rate [N/m], acting on ``x - spring_position``.
    spring_position : float
        Position of the spring's free length [m].
    external_force : float
        Constant external force on the rod [N], positive in the extending direction.
    """

    # SI unit of each numeric field: what its range check and the uncertainty paths show
    _UNITS: ClassVar[dict] = {
        "mass": "kg", "spring": "N/m", "spring_position": "m", "external_force": "N",
    }

    mass: float = 200.0
    spring: float = 0.0
    spring_position: float = 0.0
    external_force: float = 0.0

    def __post_init__(self):
        _field(self, "plant.load", "mass", low=0.0, low_open=True)
        _field(self, "plant.load", "spring", low=0.0)
        _field(self, "plant.load", "spring_position")
        _field(self, "plant.load", "external_force")


_PARTS = {
    "cylinder": Cylinder,
    "valve": Valve,
    "fluid": Fluid,
    "friction": Friction,
    "end_stops": EndStops,
    "load": Load,
}


@dataclass(frozen=True)
class ValveCylinder:
    """The ``valve-cylinder`` plant: supply, valve, cylinder, fluid, friction, stops, load.

    Parameters
    ----------
    supply_pressure : float
        Gauge supply pressure [Pa].
    tank_pressure : float
        Gauge tank (return) pressure [Pa], below the supply pressure.
    relief_pressure : float
        Cracking pressure of the relief valve on each chamber [Pa]; default the supply
        pressure (a chamber pumped above supply relieves to tank).
    relief_gain : float
        Relief flow per pressure above cracking [m^3/(s Pa)]; 0 (default) sizes it so that
        the valve's rated flow passes at 5 % above cracking.
    initial_position : float
        Piston position at t = 0 [m].
    current_limit : float
        Limit of the valve current the controller commands [A]; None (default): none.
    sensors : ehss.plant.Sensors
        What a digital controller measures of the block (xi1, v, xi3, v') of the closed
        loop (docs/plants.md, "The plant seam").
    """

    # SI unit of each numeric field: what its range check and the uncertainty paths show
    _UNITS: ClassVar[dict] = {
        "supply_pressure": "Pa", "tank_pressure": "Pa", "relief_pressure": "Pa",
        "relief_gain": "m^3/(s Pa)", "initial_position": "m", "current_limit": "A",
    }

    supply_pressure: float = 210e5
    tank_pressure: float = 0.0
    relief_pressure: float | None = None
    relief_gain: float = 0.0
    initial_position: float | None = None
    cylinder: Cylinder = field(default_factory=Cylinder)
    valve: Valve = field(default_factory=Valve)
    fluid: Fluid = field(default_factory=Fluid)
    friction: Friction = field(default_factory=Friction)
    end_stops: EndStops = field(default_factory=EndStops)
    load: Load = field(default_factory=Load)
    current_limit: float | None = None
    sensors: Sensors = field(default_factory=Sensors)

    # The plant seam (ehss.plants.registry): the registry name and code of this model.
    model: ClassVar[str] = "valve-cylinder"
    MODEL_CODE: ClassVar[int] = 1

    def __post_init__(self):
        o = "plant"
        if self.current_limit is not None:
            _field(self, o, "current_limit", low=0.0, low_open=True)
        ps = _field(self, o, "supply_pressure", low=0.0, low_open=True)
        _field(self, o, "tank_pressure", low=-ATMOSPHERE, high=ps, high_open=True)
        if self.relief_pressure is not None:
            _field(self, o, "relief_pressure", low=self.tank_pressure, low_open=True)
        _field(self, o, "relief_gain", low=0.0)
        if self.initial_position is not None:
            _field(self, o, "initial_position", low=0.0, high=self.cylinder.stroke)
        for name, cls in {**_PARTS, "sensors": Sensors}.items():
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"plant.{name} must be a {cls.__name__}")

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_dict(cls, data: dict) -> ValveCylinder:
        """From the ``[plant]`` table of a problem or plant file (docs/plants.md)."""
        if not isinstance(data, dict):
            raise ValueError(f"plant must be a table, got {type(data).__name__}")
        data = dict(data)
        data.pop("model", None)
        top = {f.name for f in fields(cls)} - set(_PARTS)
        kw = {}
        for key, value in data.items():
            if key in _PARTS or key == "sensors":
                sub = _PARTS.get(key, Sensors)
                if not isinstance(value, dict):
                    raise ValueError(f"plant.{key} must be a table, got {value!r}")
                known = {f.name for f in fields(sub)}
                unknown = sorted(set(value) - known)
                if unknown:
                    raise ValueError(
                        f"plant.{key}: unknown key(s) {unknown}; known: {sorted(known)}"
                    )
                kw[key] = sub(**value)
            elif key in top:
                kw[key] = value
            else:
                raise ValueError(
                    f"plant: unknown key {key!r}; known: {sorted(top | set(_PARTS) | {'sensors'})}"
                )
        return cls(**kw)

    def to_dict(self) -> dict:
        """The ``[plant]`` table of this plant (every field; :meth:`from_dict` reads it back)."""
        d = {"model": self.model}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue  # TOML has no null: an absent key is the default
            d[f.name] = dataclasses.asdict(value) if dataclasses.is_dataclass(value) else value
        return d

    @property
    def n_states(self) -> int:
        """Number of states [1]: 4, plus 1 or 2 for the spool, plus 1 for LuGre."""
        return 4 + SPOOL_MODELS.index(self.valve.spool) + (self.friction.model == "lugre")

    @property
    def state_labels(self) -> tuple[str, ...]:
        labels = ["x", "v", "p_a", "p_b"]
        labels += ["s", "s_dot"][: SPOOL_MODELS.index(self.valve.spool)]
        if self.friction.model == "lugre":
            labels.append("z")
        return tuple(labels)

    @property
    def x0(self) -> float:
        """Initial position [m] (default mid-stroke)."""
        c = self.cylinder
        return 0.5 * c.stroke if self.initial_position is None else self.initial_position

    def rest_pressures(self, x: float | None = None) -> tuple[float, float]:
        """Chamber pressures [Pa] at rest with the valve centred: B at mid-pressure
        (p_s + p_t) / 2 and A balancing the load's static force (spring, external force)."""
        x = self.x0 if x is None else x
        c, ld = self.cylinder, self.load
        pb = 0.5 * (self.supply_pressure + self.tank_pressure)
        force = ld.spring * (x - ld.spring_position) - ld.external_force
        return (pb * c.area_b + force) / c.area_a, pb

    def initial_state(self) -> np.ndarray:
        """The state at t = 0: at rest at ``x0``, pressures of :meth:`rest_pressures` [SI]."""
        y = np.zeros(self.n_states)
        y[0] = self.x0
        y[2], y[3] = self.rest_pressures()
        return y

    def to_vector(self) -> np.ndarray:
        """The flat parameter vector of :func:`vc_rhs` (slots ``V_*``)."""
        c, va, fl, fr, es, ld = (self.cylinder, self.valve, self.fluid, self.friction,
                                 self.end_stops, self.load)  # fmt: skip
        p = np.zeros(N_VC)
        p[V_PS], p[V_PT] = self.supply_pressure, self.tank_pressure
        p[V_AA], p[V_AB], p[V_STROKE] = c.area_a, c.area_b, c.stroke
        p[V_V0A] = c.dead_volume_a + c.hose_volume_a
        p[V_V0B] = c.dead_volume_b + c.hose_volume_b
        p[V_VOLMODE] = VOLUME_MODELS.index(c.volumes)
        p[V_CIP], p[V_CEPA], p[V_CEPB] = (c.cross_port_leakage, c.external_leakage_a,
                                          c.external_leakage_b)  # fmt: skip
        p[V_KV], p[V_IRATED], p[V_OVERLAP] = va.land_coefficient, va.rated_current, va.overlap
        p[V_KLEAK], p[V_PLAM] = va.leak_coefficient, va.laminar_pressure
        p[V_SPOOL] = SPOOL_MODELS.index(va.spool)
        w = 2.0 * math.pi * va.bandwidth_hz
        p[V_TAU], p[V_OMEGA], p[V_ZETA] = 1.0 / w, w, va.damping
        p[V_BETA], p[V_AIR], p[V_POLY] = fl.bulk_modulus, fl.air_fraction, fl.polytropic_index
        p[V_PFLOOR] = fl.cavitation_pressure - ATMOSPHERE
        relief = self.supply_pressure if self.relief_pressure is None else self.relief_pressure
        p[V_PRELIEF] = relief
        p[V_KRELIEF] = self.relief_gain or va.rated_flow / (0.05 * relief)
        p[V_FRIC] = FRICTION_MODELS.index(fr.model)
        p[V_FVISC], p[V_FCOUL] = fr.viscous, fr.coulomb
        p[V_FSTRI] = fr.stribeck_force if fr.stribeck_force else fr.coulomb
        p[V_VSTRI], p[V_VSMOOTH] = fr.stribeck_velocity, fr.smoothing_velocity
        p[V_SIGMA0], p[V_SIGMA1] = fr.bristle_stiffness, fr.bristle_damping
        p[V_KSTOP] = es.stiffness if es.enabled else 0.0
        p[V_CSTOP] = es.damping if es.enabled else 0.0
        p[V_MASS], p[V_KSPRING], p[V_XSPRING] = ld.mass, ld.spring, ld.spring_position
        p[V_FEXT] = ld.external_force
        return p

    # ------------------------------------------------------------ the plant seam
    def kernel_vector(self) -> np.ndarray:
        """The vector the compiled kernels read: ehss.plant's header (this model's code,
        the tail size, the current limit, the sensors, the pressure limit), this model's
        vector (:meth:`to_vector`) and the start position [m] (docs/plants.md, "The plant
        seam")."""
        v = np.zeros(N_KERNEL)
        v[P_MODEL] = self.MODEL_CODE
        v[P_NTAIL] = self.n_states - 3
        v[P_UMAX] = math.inf if self.current_limit is None else float(self.current_limit)
        v[P_PD] = PRESSURE_LIMIT * self.to_vector()[V_PRELIEF]
        se = self.sensors
        v[P_SNX], v[P_SNV] = se.position_noise, se.velocity_noise
        v[P_SNP], v[P_SNA] = se.pressure_noise, se.acceleration_noise
        v[P_SQX], v[P_SDELAY], v[P_SSEED] = se.position_resolution, float(se.delay), se.seed
        v[K_BASE:K_XSTART] = self.to_vector()
        v[K_XSTART] = self.x0
        return v

    def initial_signals(self) -> tuple[float, float, float]:
        """The measured block at t = 0: (xi1 = 0 [m], v = 0 [m/s], xi3 [Pa]) at the rest
        pressures."""
        pa, pb = self.rest_pressures()
        return 0.0, 0.0, pa - self.cylinder.area_b / self.cylinder.area_a * pb

    def initial_tail(self) -> np.ndarray:
        """The states after the controller's at t = 0: p_B [Pa] at rest, then the spool and
        LuGre states at 0."""
        y = np.zeros(self.n_states - 3)
        y[0] = self.rest_pressures()[1]
        return y

    @property
    def tail_labels(self) -> tuple[str, ...]:
        return self.state_labels[3:]

    def tail_scale(self) -> np.ndarray:
        """Typical magnitudes of the tail states (the absolute tolerance is rtol times
        these): 1e6 Pa for p_B, 1 for the spool position, the spool's natural frequency
        [1/s] for its velocity, 1e-5 m for the LuGre deflection."""
        scale = {"p_b": 1e6, "s": 1.0, "s_dot": 2.0 * math.pi * self.valve.bandwidth_hz,
                 "z": 1e-5}  # fmt: skip
        return np.array([scale[name] for name in self.tail_labels])

    @property
    def design_params(self):
        """The constants a controller's design model takes by default: :meth:`design_model`
        at the start position."""
        return self.design_model()

    # ------------------------------------------------------------ derived quantities
    def natural_frequency(self, x) -> np.ndarray:
        """Hydraulic natural frequency [rad/s] at position(s) x [m], valve closed:
        omega^2 = (beta_e / m) (A_A^2 / V_A + A_B^2 / V_B) (Merritt, sec. 6.4), beta_e at
        the rest pressures."""
        c = self.cylinder
        x = np.asarray(x, dtype=float)
        pa, pb = self.rest_pressures()
        ba = self.fluid.effective_bulk_modulus(pa)
        bb = self.fluid.effective_bulk_modulus(pb)
        va = np.vectorize(c.volume_a)(x)
        vb = np.vectorize(c.volume_b)(x)
        return np.sqrt((ba * c.area_a**2 / va + bb * c.area_b**2 / vb) / self.load.mass)

    def characteristics(self) -> dict:
        """The derived quantities an engineer checks before tuning (``ehss plant``), SI."""
        from scipy.optimize import minimize_scalar

        c, va = self.cylinder, self.valve
        ps, pt = self.supply_pressure, self.tank_pressure
        aa, ab = c.area_a, c.area_b
        wn = lambda x: float(self.natural_frequency(x))  # noqa: E731
        res = minimize_scalar(wn, bounds=(0.0, c.stroke), method="bounded",
                              options={"xatol": 1e-9 * c.stroke})  # fmt: skip
        grid = np.linspace(0.0, c.stroke, 201)
        k = int(np.argmin(self.natural_frequency(grid)))
        x_min = res.x if wn(res.x) <= wn(grid[k]) else grid[k]
        kv = va.land_coefficient
        f_min = wn(x_min) / (2 * math.pi)
        f_valve = va.phase90_hz
        return {
            "model": "valve-cylinder",
            "area_a_m2": aa,
            "area_b_m2": ab,
            "area_ratio": aa / ab,
            "volume_a_at_mid_stroke_m3": c.volume_a(0.5 * c.stroke),
            "volume_b_at_mid_stroke_m3": c.volume_b(0.5 * c.stroke),
            "land_coefficient_m3_per_s_sqrt_pa": kv,
            "natural_frequency_mid_stroke_hz": wn(0.5 * c.stroke) / (2 * math.pi),
            "natural_frequency_min_hz": f_min,
            "natural_frequency_min_position_m": float(x_min),
            "valve_flow_at_rated_drop_m3_per_s": va.flow(va.rated_pressure_drop),
            "valve_flow_at_supply_over_2_per_land_m3_per_s": va.flow(0.5 * (ps - pt)),
            "extend_speed_no_load_m_per_s": kv * math.sqrt((aa * ps - ab * pt) / (aa**3 + ab**3)),
            "retract_speed_no_load_m_per_s": kv * math.sqrt((ab * ps - aa * pt) / (aa**3 + ab**3)),
            "stall_force_extend_n": aa * ps - ab * pt,
            "stall_force_retract_n": ab * ps - aa * pt,
            "valve_phase90_hz": f_valve,
            "valve_to_load_frequency_ratio": f_valve / f_min,
            "valve_fast_enough_3x_rule": bool(f_valve >= 3.0 * f_min),
        }


    def design_model(self, position: float | None = None):
        """The paper's design model (:class:`ehss.plant.EHSSParams`) of this axis at
        ``position`` [m] (default the initial position), for the registered controllers
        (docs/plants.md, "Design model"): S = A_A; V_t such that the design model's
        natural frequency 4 B S^2 / (V_t m) equals this axis's at ``position``; the valve
        gain k = K_v / (sqrt(2) i_N) of a symmetric load-pressure model (exact for a
        symmetric cylinder); B = beta_e at the rest pressures; the load's mass, spring and
        viscous friction (at least ``DESIGN_DAMPING_FLOOR``: the design model needs b0 > 0)."""
        from ..plant import EHSSParams

        c, va = self.cylinder, self.valve
        x = self.x0 if position is None else position
        aa, ab = c.area_a, c.area_b
        pa, pb = self.rest_pressures(x)
        beta = float(self.fluid.effective_bulk_modulus(0.5 * (pa + pb)))
        vt = 4.0 * aa**2 / (aa**2 / c.volume_a(x) + ab**2 / c.volume_b(x))
        return EHSSParams(
            bulk_modulus=beta,
            total_volume=vt,
            piston_area=aa,
            mass=self.load.mass,
            damping=max(self.friction.viscous, DESIGN_DAMPING_FLOOR),
            valve_gain=va.land_coefficient / (math.sqrt(2.0) * va.rated_current),
            leakage=c.cross_port_leakage,
            leakage_gain=1.0,
            spring=self.load.spring,
            spring_uncertainty=0.0,
            supply_pressure=self.supply_pressure,
            return_pressure=self.tank_pressure,
            laminar_pressure=va.laminar_pressure,
        )


# ------------------------------------------------------------------ compiled model
@nb.njit(**LEAF, inline="always")
def _beta_eff_scalar(p, beta, air, poly, p_cav):
    """Effective bulk modulus [Pa] at gauge pressure p [Pa] of oil with entrained air
    (docs/plants.md, "Equations"): the air's volume fraction at p follows the
    polytropic law; the mixture's compliance is the volume-weighted sum of the oil's and
    the air's (1 / (n p_abs))."""
    if air == 0.0:
        return beta
    pabs = max(p + ATMOSPHERE, p_cav)
    ra = air * (ATMOSPHERE / pabs) ** (1.0 / poly)
    xg = ra / (1.0 - air + ra)  # air's share of the volume at p
    return 1.0 / ((1.0 - xg) / beta + xg / (poly * pabs))


@nb.njit(cache=True)
def _beta_eff_array(p, beta, air, poly, p_cav):
    out = np.empty(p.size)
    flat = p.ravel()
    for i in range(p.size):
        out[i] = _beta_eff_scalar(flat[i], beta, air, poly, p_cav)
    return out.reshape(p.shape)


def _beta_eff(p, beta, air, poly, p_cav):
    return _beta_eff_array(np.atleast_1d(p).astype(float), beta, air, poly, p_cav).reshape(
        np.shape(p)
    )


@nb.njit(**LEAF, inline="always")
def _opening(s, overlap):
    """Opening of a land, fraction of rated [1], at spool position s (clipped to +-1)."""
    s = min(max(s, -1.0), 1.0)
    return max(s - overlap, 0.0) / (1.0 - overlap)


@nb.njit(**LEAF, inline="always")
def _root(dp, p_lam):
    """sign(dp) sqrt(|dp|) with the laminar transition of :func:`ehss.plant.orifice_root`."""
    if dp >= 0.0:
        return orifice_root(dp, p_lam)
    return -orifice_root(-dp, p_lam)


@nb.njit(**LEAF, inline="always")
def _flows(pa, pb, s, p):
    """(net flow into A, net flow into B [m^3/s], supply flow, tank flow [m^3/s], orifice
    losses, leakage and relief losses [W]) at chamber pressures ``pa``, ``pb`` [Pa] and
    spool position ``s`` [1]."""
    ps, pt, plam = p[V_PS], p[V_PT], p[V_PLAM]
    kv, kl, ov = p[V_KV], p[V_KLEAK], p[V_OVERLAP]
    a_pa = kv * _opening(s, ov) + kl  # P -> A and B -> T open together
    a_at = kv * _opening(-s, ov) + kl
    q_pa = a_pa * _root(ps - pa, plam)
    q_at = a_at * _root(pa - pt, plam)
    q_pb = a_at * _root(ps - pb, plam)
    q_bt = a_pa * _root(pb - pt, plam)
    # cylinder leakage and relief, each to the drain at tank pressure (or A -> B)
    q_ip = p[V_CIP] * (pa - pb)
    q_ea = p[V_CEPA] * (pa - pt)
    q_eb = p[V_CEPB] * (pb - pt)
    q_ra = p[V_KRELIEF] * max(pa - p[V_PRELIEF], 0.0)
    q_rb = p[V_KRELIEF] * max(pb - p[V_PRELIEF], 0.0)
    loss = q_pa * (ps - pa) + q_at * (pa - pt) + q_pb * (ps - pb) + q_bt * (pb - pt)
    leak = (q_ip * (pa - pb) + q_ea * (pa - pt) + q_eb * (pb - pt) + q_ra * (pa - pt)
            + q_rb * (pb - pt))  # fmt: skip
    return (q_pa - q_at - q_ip - q_ea - q_ra, q_pb - q_bt + q_ip - q_eb - q_rb, q_pa + q_pb,
            q_at + q_bt + q_ea + q_eb + q_ra + q_rb, loss, leak)  # fmt: skip


@nb.njit(**LEAF, inline="always")
def _friction(vel, z, p):
    """(friction force [N], LuGre z' [m/s]; 0 for the Stribeck model) at velocity ``vel``
    [m/s] and bristle deflection ``z`` [m]."""
    vs = p[V_VSTRI]
    g = p[V_FCOUL] + (p[V_FSTRI] - p[V_FCOUL]) * math.exp(-(vel / vs) * (vel / vs))
    if int(p[V_FRIC]) == 0:
        return p[V_FVISC] * vel + g * math.tanh(vel / p[V_VSMOOTH]), 0.0
    zdot = vel - p[V_SIGMA0] * abs(vel) * z / max(g, 1e-300) if g > 0.0 else 0.0
    return p[V_SIGMA0] * z + p[V_SIGMA1] * zdot + p[V_FVISC] * vel, zdot


@nb.njit(**LEAF, inline="always")
def _stop_force(pos, vel, p):
    """End-stop force [N]: a spring-damper beyond each end, the damper only while
    penetrating."""
    if pos < 0.0:
        return p[V_KSTOP] * pos + p[V_CSTOP] * vel
    if pos > p[V_STROKE]:
        return p[V_KSTOP] * (pos - p[V_STROKE]) + p[V_CSTOP] * vel
    return 0.0


@nb.njit(**LEAF, inline="always")
def _volumes(pos, p):
    """Chamber volumes (V_A, V_B) [m^3] at position ``pos`` [m]."""
    xm = 0.5 * p[V_STROKE] if p[V_VOLMODE] == 1.0 else pos
    return p[V_V0A] + p[V_AA] * xm, p[V_V0B] + p[V_AB] * (p[V_STROKE] - xm)


@nb.njit(**LEAF, inline="always")
def _moduli(pa, pb, p):
    """Effective bulk moduli (beta_e(p_A), beta_e(p_B)) [Pa]."""
    pcav = p[V_PFLOOR] + ATMOSPHERE
    return (_beta_eff_scalar(pa, p[V_BETA], p[V_AIR], p[V_POLY], pcav),
            _beta_eff_scalar(pb, p[V_BETA], p[V_AIR], p[V_POLY], pcav))  # fmt: skip


@nb.njit(**LEAF)
def vc_flows(x, u, p, f):
    """Flows and forces of the model at state ``x`` and current ``u`` [A] into ``f`` (16):
    0 Q into A [m^3/s], 1 Q into B, 2 supply flow, 3 tank flow, 4 orifice losses [W],
    5 friction force [N], 6 end-stop force [N], 7 load force [N] (spring + external),
    8 V_A [m^3], 9 V_B, 10 beta_e(p_A) [Pa], 11 beta_e(p_B), 12 spool position [1],
    13 LuGre z rate [m/s], 14 leakage and relief losses [W], 15 hydraulic force [N]."""
    pos, vel, pa, pb = x[0], x[1], x[2], x[3]
    ns = int(p[V_SPOOL])
    s = u / p[V_IRATED] if ns == 0 else x[4]
    z = x[4 + ns] if int(p[V_FRIC]) == 1 else 0.0
    q_a, q_b, q_s, q_t, loss, leak = _flows(pa, pb, s, p)
    f[0] = q_a
    f[1] = q_b
    f[2] = q_s
    f[3] = q_t
    f[4] = loss
    f[14] = leak
    ff, zdot = _friction(vel, z, p)
    f[5] = ff
    f[13] = zdot
    f[6] = _stop_force(pos, vel, p)
    f[7] = _load_force(pos, p)
    va, vb = _volumes(pos, p)
    f[8] = va
    f[9] = vb
    ba, bb = _moduli(pa, pb, p)
    f[10] = ba
    f[11] = bb
    f[12] = s
    f[15] = p[V_AA] * pa - p[V_AB] * pb


CAVITATION_BAND = 1e5  # [Pa] width above the cavitation floor over which a falling pressure stops


@nb.njit(**LEAF, inline="always")
def _floored(rate, pressure, floor):
    """A falling pressure's rate [Pa/s] scaled down linearly to 0 over ``CAVITATION_BAND``
    above the cavitation floor (continuous, so implicit integrators keep converging; a
    rising rate is unchanged): the pressure never crosses the floor (docs/plants.md)."""
    if rate >= 0.0:
        return rate
    w = (pressure - floor) / CAVITATION_BAND
    if w >= 1.0:
        return rate
    return rate * max(w, 0.0)


@nb.njit(**LEAF, inline="always")
def _load_force(pos, p):
    """Force of the load's spring and the external force on the rod [N] at ``pos`` [m]."""
    return p[V_KSPRING] * (pos - p[V_XSPRING]) - p[V_FEXT]


@nb.njit(**LEAF, inline="always")
def _acceleration(f_hyd, f_fric, f_stop, f_load, p):
    """Piston acceleration [m/s^2] from the hydraulic, friction, end-stop and load forces [N]."""
    return (f_hyd - f_fric - f_stop - f_load) / p[V_MASS]


@nb.njit(**LEAF, inline="always")
def _chamber_rates(vel, q_a, q_b, v_a, v_b, b_a, b_b, p):
    """(p_A', p_B') [Pa/s] before the cavitation floor, from the net flows [m^3/s], the
    volumes [m^3] and the effective bulk moduli [Pa] at velocity ``vel`` [m/s]."""
    return b_a / v_a * (q_a - p[V_AA] * vel), b_b / v_b * (q_b + p[V_AB] * vel)


@nb.njit(**LEAF, inline="always")
def _spool_rates(cmd, s, s_dot, p):
    """(s', s_dot') of the spool at position ``s`` [1] and velocity ``s_dot`` [1/s] under
    the command ``cmd`` [1]: first order (s_dot' = 0) or second order."""
    if int(p[V_SPOOL]) == 1:
        return (cmd - s) / p[V_TAU], 0.0
    w = p[V_OMEGA]
    return s_dot, w * w * (cmd - s) - 2.0 * p[V_ZETA] * w * s_dot


@nb.njit(**LEAF, inline="always")
def _motion(vel, p, f):
    """(piston acceleration [m/s^2], p_A' [Pa/s], p_B' [Pa/s]) from the flows and forces of
    :func:`vc_flows` in ``f``, before the cavitation floor."""
    acc = _acceleration(f[15], f[5], f[6], f[7], p)
    dpa, dpb = _chamber_rates(vel, f[0], f[1], f[8], f[9], f[10], f[11], p)
    return acc, dpa, dpb


@nb.njit(**LEAF)
def vc_rhs(t, x, u, p, f, out):
    """Write the state rates of ``x`` under the valve current ``u`` [A] into ``out``
    (``f``: 16 scratch values, see :func:`vc_flows`). A falling chamber pressure slows to a
    stop at the cavitation floor (:func:`_floored`); the spool command is u / rated current,
    clipped to +-1."""
    vc_flows(x, u, p, f)
    vel = x[1]
    out[0] = vel
    acc, dpa, dpb = _motion(vel, p, f)
    out[1] = acc
    out[2] = _floored(dpa, x[2], p[V_PFLOOR])
    out[3] = _floored(dpb, x[3], p[V_PFLOOR])
    ns = int(p[V_SPOOL])
    if ns > 0:
        cmd = min(max(u / p[V_IRATED], -1.0), 1.0)
        rate, accel = _spool_rates(cmd, x[4], x[5] if ns == 2 else 0.0, p)
        out[4] = rate
        if ns == 2:
            out[5] = accel
    if int(p[V_FRIC]) == 1:
        out[4 + ns] = f[13]


@nb.njit(**LEAF)
def vc_power(x, u, p, f, out):
    """Power balance terms [W] at state ``x`` and current ``u`` into ``out`` (6):
    0 hydraulic power in (p_s Q_s - p_t Q_t), 1 orifice, leakage and relief losses,
    2 friction power F_f v, 3 rate of kinetic energy m v v', 4 rate of spring and
    end-stop stored energy and work against the external force, 5 rate of fluid
    compression energy, sum_i p_i V_i / beta_i p_i'. Exactly: 0 = 1 + 2 + 3 + 4 + 5,
    except where the cavitation floor holds a pressure (which this model does not meter)."""
    vc_flows(x, u, p, f)
    vel, pa, pb = x[1], x[2], x[3]
    acc, dpa, dpb = _motion(vel, p, f)
    out[0] = p[V_PS] * f[2] - p[V_PT] * f[3]
    out[1] = f[4] + f[14]
    out[2] = f[5] * vel
    out[3] = p[V_MASS] * vel * acc
    out[4] = (f[6] + f[7]) * vel
    out[5] = pa * f[8] / f[10] * dpa + pb * f[9] / f[11] * dpb


# ------------------------------------------------------------------ the plant seam
# In the kernels' state vector (docs/plants.md, "The plant seam") this model's first three
# states are the measured block: xi1 = x - x_start [m] (the position from the start
# position, so that references start at 0), the velocity [m/s] and the load pressure
# xi3 = p_A - (A_B / A_A) p_B [Pa] (the hydraulic force per cap area, the design model's
# S = A_A); p_B [Pa] and the spool and LuGre states follow the controller's states. The
# kernel vector is ehss.plant's header (model code, tail size, current limit, sensors,
# pressure limit) followed by this model's vector (``V_*``) and the start position [m].
K_BASE = N_PLANT
K_XSTART = N_PLANT + N_VC
N_KERNEL = K_XSTART + 1


@nb.njit(**LEAF, inline="always")
def _kernel_state(x, pp):
    """(model vector view, index of p_B, position [m], p_A [Pa], p_B [Pa]) of a kernel
    state ``x``."""
    p = pp[K_BASE:]
    k = x.shape[0] - int(pp[P_NTAIL])
    pb = x[k]
    return p, k, x[0] + pp[K_XSTART], x[2] + p[V_AB] / p[V_AA] * pb, pb


@nb.njit(**LEAF, inline="always")
def signals(t, x, pp):
    """The measured block (xi1 [m], v [m/s], xi3 [Pa], v' [m/s^2]) of a kernel state."""
    p, k, pos, pa, pb = _kernel_state(x, pp)
    ns = int(p[V_SPOOL])
    z = x[k + 1 + ns] if int(p[V_FRIC]) == 1 else 0.0
    ff, _ = _friction(x[1], z, p)
    acc = _acceleration(p[V_AA] * pa - p[V_AB] * pb, ff, _stop_force(pos, x[1], p),
                        _load_force(pos, p), p)  # fmt: skip
    return x[0], x[1], x[2], acc


@nb.njit(**LEAF, inline="always")
def rates(t, x, u, acc, pp, out):
    """The rates of a kernel state under the valve current ``u`` [A], given the
    acceleration ``acc`` [m/s^2] of :func:`signals`: the same equations as
    :func:`vc_rhs`, in the kernels' order."""
    p, k, pos, pa, pb = _kernel_state(x, pp)
    vel = x[1]
    ns = int(p[V_SPOOL])
    s = u / p[V_IRATED] if ns == 0 else x[k + 1]
    q_a, q_b, _, _, _, _ = _flows(pa, pb, s, p)
    va, vb = _volumes(pos, p)
    ba, bb = _moduli(pa, pb, p)
    dpa, dpb = _chamber_rates(vel, q_a, q_b, va, vb, ba, bb, p)
    dpa = _floored(dpa, pa, p[V_PFLOOR])
    dpb = _floored(dpb, pb, p[V_PFLOOR])
    out[0] = vel
    out[1] = acc
    out[2] = dpa - p[V_AB] / p[V_AA] * dpb
    out[k] = dpb
    if ns > 0:
        cmd = min(max(u / p[V_IRATED], -1.0), 1.0)
        rate, accel = _spool_rates(cmd, x[k + 1], x[k + 2] if ns == 2 else 0.0, p)
        out[k + 1] = rate
        if ns == 2:
            out[k + 2] = accel
    if int(p[V_FRIC]) == 1:
        _, zdot = _friction(vel, x[k + 1 + ns], p)
        out[k + 1 + ns] = zdot
