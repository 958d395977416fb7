"""Uncertain parameters of a plant: dotted paths, distributions, a parameter space, ``apply``.

A parameter is addressed by a dotted path into :class:`ehss.plant.Plant`, with ``[i]`` for an
entry of a tuple field:

==================================  =====================================================
path                                meaning
==================================  =====================================================
``params.mass``                     m_t [kg] (any ``EHSSParams`` field)
``params.bulk_modulus``             B [Pa]
``params.supply_pressure``          P_s [Pa]
``load.theta[0]`` .. ``[3]``        true stiffness coefficients of beta = theta^T phi
``load.friction_offset``            c of Delta f = c + a tanh(xi2 / v) [kg/s]
``disturbance.offset``              d0 of d(t) [m/s]
``x0[0]``                           initial rod position [m]
==================================  =====================================================

The valid paths are found by walking the plant's dataclass fields (numbers, tuples of
numbers, nested dataclasses), so a field added to the plant later is addressable without an
edit here. :func:`apply` rebuilds the plant with :func:`dataclasses.replace`, one call per
dataclass touched, so each dataclass's ``__post_init__`` validates the perturbed values.

A scenario changes only the plant, the *true* system. The controller keeps its own design
model (the constants its law assumes), so applying a scenario never tells the controller the
perturbed values.

Distributions map a unit-cube coordinate ``u`` in [0, 1] to a value through their inverse
CDF (:meth:`Distribution.ppf`), so every sampler of :mod:`ehss.uncertainty.samplers` works
with every distribution.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy import special

__all__ = [
    "Distribution",
    "Uniform",
    "TruncatedNormal",
    "LogUniform",
    "Discrete",
    "DISTRIBUTIONS",
    "Parameter",
    "ParameterSpace",
    "apply",
    "valid_paths",
    "unit_of",
    "get_value",
    "check_path",
]

# Units of the plant's fields as the paths name them. A path missing here (a field added to
# the plant later) is shown with the unit its dataclass declares in ``_UNITS``, else "?".
UNITS = {
    "params.bulk_modulus": "Pa",
    "params.total_volume": "m^3",
    "params.piston_area": "m^2",
    "params.mass": "kg",
    "params.damping": "kg/s",
    "params.valve_gain": "m^3 s^-1 A^-1 Pa^-1/2",
    "params.leakage": "m^3 s^-1 Pa^-1",
    "params.leakage_gain": "1/A",
    "params.spring": "N/m",
    "params.spring_uncertainty": "N/m",
    "params.supply_pressure": "Pa",
    "params.return_pressure": "Pa",
    "params.laminar_pressure": "Pa",
    "load.theta[0]": "N/m",
    "load.theta[1]": "N/m^3",
    "load.theta[2]": "N s^2/m^3",
    "load.theta[3]": "N/(m Pa^2)",
    "load.friction_offset": "kg/s",
    "load.friction_amplitude": "kg/s",
    "load.friction_velocity": "m/s",
    "disturbance.offset": "m/s",
    "disturbance.amplitude": "m/s",
    "disturbance.omega": "rad/s",
    "disturbance.phase": "rad",
    "disturbance.step": "m/s",
    "disturbance.step_time": "s",
    "disturbance.noise_amplitude": "m/s",
    "disturbance.noise_hold": "s",
    "disturbance.noise_seed": "1",
    "variation.mass_amplitude": "1",
    "variation.mass_omega": "rad/s",
    "variation.mass_phase": "rad",
    "variation.supply_drop": "Pa",
    "variation.drop_start": "s",
    "variation.drop_duration": "s",
    "variation.supply_drift": "Pa/s",
    "sensors.position_noise": "m",
    "sensors.velocity_noise": "m/s",
    "sensors.pressure_noise": "Pa",
    "sensors.acceleration_noise": "m/s^2",
    "sensors.position_resolution": "m",
    "sensors.seed": "1",
    "x0[0]": "m",
    "x0[1]": "m/s",
    "x0[2]": "Pa",
}

# Quantities that are physical only when > 0 (a relative width of 100 % or more would reach
# or cross zero). Fields the plant itself rejects at <= 0 are caught by construction too.
POSITIVE = frozenset(
    {
        "params.bulk_modulus",
        "params.total_volume",
        "params.piston_area",
        "params.mass",
        "params.damping",
        "params.valve_gain",
        "params.leakage_gain",
        "params.supply_pressure",
        "load.friction_velocity",
    }
)
NONNEGATIVE = frozenset({"params.leakage", "params.return_pressure", "params.laminar_pressure"})

_SEGMENT = re.compile(r"^([A-Za-z_]\w*)(?:\[(\d+)\])?$")


# ----------------------------------------------------------------------------------------
# Paths


def _parse(path: str) -> list[tuple[str, int | None]]:
    if not isinstance(path, str) or not path:
        raise ValueError(f"a parameter path must be a non-empty string, got {path!r}")
    out = []
    for seg in path.split("."):
        m = _SEGMENT.match(seg)
        if m is None:
            raise ValueError(
                f"parameter path {path!r} is malformed at {seg!r}: expected dotted field "
                "names with an optional [index], e.g. 'params.mass' or 'load.theta[0]'"
            )
        out.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return out


def _is_number(v) -> bool:
    return isinstance(v, int | float | np.floating | np.integer) and not isinstance(v, bool)


def valid_paths(plant) -> tuple[str, ...]:
    """Every numeric field of ``plant`` (a Plant or any dataclass) as a dotted path."""
    out: list[str] = []

    def walk(obj, prefix):
        for f in dataclasses.fields(obj):
            if not f.init:
                continue
            value = getattr(obj, f.name)
            path = f"{prefix}{f.name}"
            if _is_number(value):
                out.append(path)
            elif isinstance(value, tuple):
                for i, item in enumerate(value):
                    if _is_number(item):
                        out.append(f"{path}[{i}]")
                    elif dataclasses.is_dataclass(item) and not isinstance(item, type):
                        walk(item, f"{path}[{i}].")
            elif dataclasses.is_dataclass(value) and not isinstance(value, type):
                walk(value, f"{path}.")

    walk(plant, "")
    return tuple(out)


def check_path(plant, path: str) -> None:
    """Raise ValueError naming ``path`` and the closest valid one if ``plant`` lacks it."""
    valid = valid_paths(plant)
    if path in valid:
        return
    _parse(path)  # a malformed path gets its own message
    close = difflib.get_close_matches(path, valid, n=1, cutoff=0.4)
    tail = [p for p in valid if p.rsplit(".", 1)[-1] == path]
    hint = tail[0] if tail else (close[0] if close else None)
    msg = f"unknown uncertain parameter {path!r}"
    if hint:
        msg += f"; did you mean {hint!r}?"
    msg += " (valid: " + ", ".join(valid) + ")"
    raise ValueError(msg)


def get_value(plant, path: str) -> float:
    """The value of ``path`` in ``plant`` (raises ValueError for an unknown path)."""
    check_path(plant, path)
    obj = plant
    for name, idx in _parse(path):
        obj = getattr(obj, name)
        if idx is not None:
            obj = obj[idx]
    return float(obj)


def unit_of(plant, path: str) -> str:
    """SI unit of ``path`` ("?" when neither this table nor the dataclass declares one)."""
    if path in UNITS:
        return UNITS[path]
    segs = _parse(path)
    obj = plant
    for name, idx in segs[:-1]:
        obj = getattr(obj, name)
        if idx is not None:
            obj = obj[idx]
    units = getattr(type(obj), "_UNITS", None)
    if isinstance(units, dict) and segs[-1][0] in units:
        return str(units[segs[-1][0]])
    return "?"


def _cast(old, value):
    if isinstance(old, int | np.integer) and not isinstance(old, bool):
        if float(value) != int(value):
            raise ValueError(f"an integer field cannot take the value {value!r}")
        return int(value)
    return float(value)


def _apply_tree(obj, tree: dict):
    changes = {}
    for name, sub in tree.items():
        old = getattr(obj, name)
        if isinstance(sub, _Indexed):
            items = list(old)
            for idx, val in sub.items():
                items[idx] = _apply_tree(items[idx], val) if isinstance(val, dict) else (
                    _cast(items[idx], val)
                )  # fmt: skip
            changes[name] = tuple(items)
        elif isinstance(sub, dict):
            changes[name] = _apply_tree(old, sub)
        else:
            changes[name] = _cast(old, sub)
    return dataclasses.replace(obj, **changes)


class _Indexed(dict):
    """Changes to entries of a tuple field, keyed by index."""


def apply(plant, changes: Mapping[str, float]):
    """The plant with the fields named by ``changes`` (path -> value, SI) replaced.

    Every dataclass on the way is rebuilt once with :func:`dataclasses.replace`, so its
    ``__post_init__`` validates the new values together (raising ``P_s`` and ``P_r`` at once
    is checked against each other, not in some order). The controller is never touched.

    Raises
    ------
    ValueError
        Naming the path, its unit and the value, for an unknown path or a value the plant
        rejects.
    """
    tree: dict = {}
    valid = set(valid_paths(plant))
    for path, value in changes.items():
        if path not in valid:
            check_path(plant, path)
        if not (_is_number(value) and math.isfinite(float(value))):
            raise ValueError(
                f"{path} must be a finite number [{unit_of(plant, path)}], got {value!r}"
            )
        node = tree
        segs = _parse(path)
        for i, (name, idx) in enumerate(segs):
            last = i == len(segs) - 1
            if idx is None:
                if last:
                    node[name] = value
                else:
                    node = node.setdefault(name, {})
            else:
                lst = node.setdefault(name, _Indexed())
                if last:
                    lst[idx] = value
                else:
                    node = lst.setdefault(idx, {})
    try:
        return _apply_tree(plant, tree)
    except ValueError as exc:
        shown = ", ".join(f"{p} = {v!r} [{unit_of(plant, p)}]" for p, v in changes.items())
        raise ValueError(f"the plant rejects {shown}: {exc}") from None


# ----------------------------------------------------------------------------------------
# Distributions


def _finite(name: str, value) -> float:
    if not (_is_number(value) and math.isfinite(float(value))):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _unit_array(u) -> np.ndarray:
    u = np.asarray(u, dtype=float)
    if np.any((u < 0) | (u > 1)) or not np.all(np.isfinite(u)):
        raise ValueError("unit-cube coordinates must lie in [0, 1]")
    return u


@dataclass(frozen=True)
class Distribution:
    """Base: ``ppf(u)`` maps u in [0, 1] to a value (inverse CDF); ``support`` is its range."""

    KIND = ""

    def ppf(self, u) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def support(self) -> tuple[float, float]:
        lo, hi = self.ppf(np.array([0.0, 1.0]))
        return float(lo), float(hi)

    @property
    def width(self) -> float:
        lo, hi = self.support
        return hi - lo

    def to_dict(self) -> dict:
        d = {"distribution": self.KIND}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            d[f.name] = list(v) if isinstance(v, tuple) else v
        return d


@dataclass(frozen=True)
class Uniform(Distribution):
    """Uniform on [low, high] (same unit as the parameter); low == high is allowed (no width)."""

    low: float
    high: float
    KIND = "uniform"

    def __post_init__(self):
        lo, hi = _finite("Uniform.low", self.low), _finite("Uniform.high", self.high)
        if hi < lo:
            raise ValueError(f"Uniform bounds must satisfy low <= high, got ({lo!r}, {hi!r})")
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    @classmethod
    def relative(cls, nominal: float, width: float) -> Uniform:
        """nominal (1 -+ width): ``width`` = 0.2 is +-20 % of |nominal|."""
        nominal, width = _finite("nominal", nominal), _finite("relative width", width)
        if width < 0:
            raise ValueError(f"relative width must be >= 0, got {width!r}")
        return cls(nominal - width * abs(nominal), nominal + width * abs(nominal))

    def ppf(self, u) -> np.ndarray:
        u = _unit_array(u)
        return self.low + u * (self.high - self.low)


@dataclass(frozen=True)
class LogUniform(Distribution):
    """log(x) uniform on [log low, log high]; 0 < low <= high."""

    low: float
    high: float
    KIND = "log-uniform"

    def __post_init__(self):
        lo, hi = _finite("LogUniform.low", self.low), _finite("LogUniform.high", self.high)
        if not 0 < lo:
            raise ValueError(f"LogUniform.low must be > 0, got {lo!r}")
        if hi < lo:
            raise ValueError(f"LogUniform bounds must satisfy low <= high, got ({lo!r}, {hi!r})")
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    def ppf(self, u) -> np.ndarray:
        u = _unit_array(u)
        if self.low == self.high:
            return np.full(u.shape, self.low)
        out = np.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        # Land the end points exactly (exp(log x) is x only to rounding).
        return np.where(u == 0, self.low, np.where(u == 1, self.high, out))


# Below this tail mass of the box, Phi's differences lose every digit (see TruncatedNormal.ppf).
_TAIL_FLOOR = 1e-250


@dataclass(frozen=True)
class TruncatedNormal(Distribution):
    """Normal(mean, std) restricted to [low, high]; std = 0 is the point mass at ``mean``.

    ``mean`` may lie outside [low, high] (a one-sided tail); a zero std needs it inside.
    """

    mean: float
    std: float
    low: float
    high: float
    KIND = "truncated-normal"

    def __post_init__(self):
        for name in ("mean", "std", "low", "high"):
            object.__setattr__(self, name, _finite(f"TruncatedNormal.{name}", getattr(self, name)))
        if self.std < 0:
            raise ValueError(f"TruncatedNormal.std must be >= 0, got {self.std!r}")
        if self.std == 0 and not self.low <= self.mean <= self.high:
            raise ValueError(
                f"TruncatedNormal with std 0 needs low <= mean <= high, got mean {self.mean!r} "
                f"outside [{self.low!r}, {self.high!r}]"
            )
        if self.high < self.low:
            raise ValueError(
                "TruncatedNormal bounds must satisfy low <= high, got "
                f"({self.low!r}, {self.high!r})"
            )

    def ppf(self, u) -> np.ndarray:
        u = _unit_array(u)
        if self.std == 0 or self.low == self.high:
            return np.full(u.shape, self.mean if self.std == 0 else self.low)
        a = (self.low - self.mean) / self.std
        b = (self.high - self.mean) / self.std
        # Work in the tail with the smaller mass: Phi and its inverse lose digits near 1.
        if a > 0:
            sa, sb = special.ndtr(-a), special.ndtr(-b)
            z = -special.ndtri(sa - u * (sa - sb))
            far = sa < _TAIL_FLOOR
        else:
            pa, pb = special.ndtr(a), special.ndtr(b)
            z = special.ndtri(pa + u * (pb - pa))
            far = pb < _TAIL_FLOOR
        if far:  # the box lies beyond ~34 std: the tail masses underflow, scipy's log-space
            from scipy.stats import truncnorm  # inverse keeps the truncated density

            z = truncnorm.ppf(u, a, b)
        x = np.clip(self.mean + self.std * z, self.low, self.high)
        return np.where(u == 0, self.low, np.where(u == 1, self.high, x))


@dataclass(frozen=True)
class Discrete(Distribution):
    """A finite list of values with optional weights (equal by default).

    Values are sorted ascending (weights along), so ``ppf`` is monotone and the corners
    ``low``/``high`` are the smallest and largest value.
    """

    values: tuple[float, ...]
    weights: tuple[float, ...] = ()
    KIND = "discrete"

    def __post_init__(self):
        vals = tuple(_finite(f"Discrete.values[{i}]", v) for i, v in enumerate(self.values))
        if not vals:
            raise ValueError("Discrete.values must hold at least one value")
        w = tuple(self.weights) or (1.0,) * len(vals)
        if len(w) != len(vals):
            raise ValueError(
                f"Discrete.weights must have one weight per value ({len(vals)}), got {len(w)}"
            )
        w = tuple(_finite(f"Discrete.weights[{i}]", x) for i, x in enumerate(w))
        if any(x < 0 for x in w) or sum(w) <= 0:
            raise ValueError(f"Discrete.weights must be >= 0 with a positive sum, got {w!r}")
        order = sorted(range(len(vals)), key=lambda i: vals[i])
        total = math.fsum(w)
        object.__setattr__(self, "values", tuple(vals[i] for i in order))
        object.__setattr__(self, "weights", tuple(w[i] / total for i in order))

    def ppf(self, u) -> np.ndarray:
        u = _unit_array(u)
        cdf = np.cumsum(self.weights)
        idx = np.searchsorted(cdf, u, side="right")
        return np.asarray(self.values)[np.minimum(idx, len(self.values) - 1)]

    @property
    def support(self) -> tuple[float, float]:
        nz = [v for v, w in zip(self.values, self.weights, strict=True) if w > 0]
        return nz[0], nz[-1]


DISTRIBUTIONS = {cls.KIND: cls for cls in (Uniform, LogUniform, TruncatedNormal, Discrete)}


def distribution_from_dict(d: Mapping) -> Distribution:
    """Inverse of :meth:`Distribution.to_dict` (absolute parameters only)."""
    d = dict(d)
    kind = d.pop("distribution", None)
    if kind not in DISTRIBUTIONS:
        raise ValueError(f"distribution must be one of {tuple(DISTRIBUTIONS)}, got {kind!r}")
    cls = DISTRIBUTIONS[kind]
    names = {f.name for f in dataclasses.fields(cls)}
    extra = set(d) - names
    if extra:
        raise ValueError(f"{kind} distribution has no field(s) {sorted(extra)}")
    for k in ("values", "weights"):
        if k in d:
            d[k] = tuple(d[k])
    return cls(**d)


# ----------------------------------------------------------------------------------------
# Parameters and the space


@dataclass(frozen=True)
class Parameter:
    """One uncertain parameter: its path, distribution, unit and nominal value (SI)."""

    path: str
    distribution: Distribution
    unit: str = "?"
    nominal: float = math.nan

    def label(self) -> str:
        return f"{self.path} [{self.unit}]"

    def to_dict(self) -> dict:
        return {"name": self.path, "unit": self.unit, "nominal": self.nominal,
                **self.distribution.to_dict()}  # fmt: skip


def _check_range(plant, p: Parameter) -> None:
    """Named errors for supports that leave the physical range of the field."""
    lo, hi = p.distribution.support
    if p.path in POSITIVE and lo <= 0:
        raise ValueError(
            f"{p.path} [{p.unit}] must stay > 0, but its {p.distribution.KIND} support "
            f"reaches {lo!r} (nominal {p.nominal!r})"
        )
    if p.path in NONNEGATIVE and lo < 0:
        raise ValueError(
            f"{p.path} [{p.unit}] must stay >= 0, but its {p.distribution.KIND} support "
            f"reaches {lo!r} (nominal {p.nominal!r})"
        )
    ends = []
    for end, value in (("low", lo), ("high", hi)):
        try:
            ends.append(apply(plant, {p.path: value}))
        except ValueError as exc:
            raise ValueError(
                f"{p.path} = {value!r} [{p.unit}] (the {end} end of its range) is outside the "
                f"physical range: {exc}"
            ) from None
    to_vector = getattr(plant, "to_vector", None)
    if lo != hi and callable(to_vector):
        v0 = to_vector()
        if all(np.array_equal(v0, q.to_vector()) for q in ends):
            warnings.warn(
                f"{p.path} does not reach the plant's dynamics (Plant.to_vector is unchanged "
                f"over its range {lo!r} .. {hi!r} [{p.unit}]); perturbing it changes nothing "
                "(the true load stiffness is load.theta)",
                UserWarning,
                stacklevel=3,
            )


@dataclass(frozen=True)
class ParameterSpace:
    """An ordered set of uncertain parameters, validated against a nominal plant.

    Build it with :meth:`for_plant` (validates paths and physical ranges) or
    :meth:`relative` (uniform +-width on each path); :meth:`from_dict` reloads a saved one.
    """

    parameters: tuple[Parameter, ...]

    def __post_init__(self):
        params = tuple(self.parameters)
        if not params:
            raise ValueError("an uncertainty space needs at least one parameter")
        names = [p.path for p in params]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"uncertain parameter(s) {dup} given more than once")
        object.__setattr__(self, "parameters", params)

    @classmethod
    def for_plant(cls, plant, parameters: Mapping[str, Distribution]) -> ParameterSpace:
        """Validate ``parameters`` (path -> distribution) against ``plant`` (the nominal)."""
        out = []
        for path, dist in parameters.items():
            check_path(plant, path)
            if not isinstance(dist, Distribution):
                raise ValueError(
                    f"{path}: expected an ehss.uncertainty distribution, got {type(dist).__name__}"
                )
            p = Parameter(path, dist, unit_of(plant, path), get_value(plant, path))
            _check_range(plant, p)
            out.append(p)
        space = cls(tuple(out))
        space._check_joint(plant)
        return space

    @classmethod
    def relative(cls, plant, widths: Mapping[str, float]) -> ParameterSpace:
        """Uniform nominal (1 -+ w) on each path; ``w`` = 0.2 is +-20 %."""
        dists = {}
        for path, w in widths.items():
            check_path(plant, path)
            dists[path] = relative_uniform(plant, path, w)
        return cls.for_plant(plant, dists)

    def _check_joint(self, plant) -> None:
        # The one coupling between two fields of the current plant: P_s > P_r everywhere.
        by = {p.path: p for p in self.parameters}
        ps, pr = by.get("params.supply_pressure"), by.get("params.return_pressure")
        if ps is not None or pr is not None:
            ps_lo = ps.distribution.support[0] if ps else plant.params.supply_pressure
            pr_hi = pr.distribution.support[1] if pr else plant.params.return_pressure
            if ps_lo <= pr_hi:
                raise ValueError(
                    f"params.supply_pressure [Pa] must stay above params.return_pressure [Pa], "
                    f"but the ranges allow P_s = {ps_lo!r} with P_r = {pr_hi!r}"
                )

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.path for p in self.parameters)

    @property
    def units(self) -> tuple[str, ...]:
        return tuple(p.unit for p in self.parameters)

    @property
    def nominal(self) -> np.ndarray:
        return np.array([p.nominal for p in self.parameters])

    def __len__(self) -> int:
        return len(self.parameters)

    def ppf(self, u) -> np.ndarray:
        """Values (n, k) [SI] of unit-cube points ``u`` (n, k)."""
        u = np.atleast_2d(np.asarray(u, dtype=float))
        if u.ndim != 2 or u.shape[1] != len(self):
            raise ValueError(f"unit points must have shape (n, {len(self)}), got {u.shape}")
        return np.column_stack([p.distribution.ppf(u[:, j]) for j, p in enumerate(self.parameters)])

    def to_dict(self) -> list[dict]:
        return [p.to_dict() for p in self.parameters]

    @classmethod
    def from_dict(cls, items) -> ParameterSpace:
        out = []
        for d in items:
            d = dict(d)
            path, unit, nominal = d.pop("name"), d.pop("unit", "?"), d.pop("nominal", math.nan)
            nominal = math.nan if nominal is None else float(nominal)
            out.append(Parameter(path, distribution_from_dict(d), unit, nominal))
        return cls(tuple(out))


def relative_uniform(plant, path: str, width: float) -> Uniform:
    """Uniform nominal (1 -+ width) for ``path`` of ``plant``, with named errors."""
    nominal, unit = get_value(plant, path), unit_of(plant, path)
    if not (_is_number(width) and math.isfinite(float(width)) and width >= 0):
        raise ValueError(
            f"{path}: relative width must be a finite fraction >= 0 (0.2 = +-20 %), got {width!r}"
        )
    if nominal == 0 and width > 0:
        raise ValueError(
            f"{path} [{unit}] has nominal 0, so a relative width gives no range; "
            "give absolute low/high bounds"
        )
    if path in POSITIVE and width >= 1:
        raise ValueError(
            f"{path} [{unit}] is a positive quantity: a relative width of {100 * width:g} % "
            f"(>= 100 %) of the nominal {nominal!r} reaches or crosses 0"
        )
    return Uniform.relative(nominal, width)
