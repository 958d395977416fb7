"""Fit plant parameters to a measured record: ABC over a box, then least squares.

Record
------
A CSV file with a header and the columns ``t_s`` (time [s], strictly increasing), ``u_A``
(valve current [A]), ``x_m`` (rod position [m]) and optionally ``p_Pa`` (load pressure
[Pa]). :func:`load_record` rejects a bad record with one ValueError naming the column or
row (missing columns, non-numbers, NaN, time not increasing, values in obviously wrong
units: |x| > 10 m, |u| > 1e3 A, |p| > 1e9 Pa).

Model run
---------
The plant (MyEq4, :func:`ehss.plant.plant_rhs`) is run open loop under the recorded
current, held constant between samples (zero-order hold). The integrator is a compiled
classical RK4 with a fixed number of substeps per sample interval, chosen once per fit so
that ``h omega_h <= 0.1`` at the base parameters (omega_h Merritt's hydraulic frequency,
the fastest mode of the open-loop plant). Why not scipy Radau: the fit calls the model a
few hundred to a few thousand times; Radau on a Python-called right-hand side with a
restart at every held-current step took 10 s for the 600-sample example record on the
development machine, the compiled RK4 about 1 ms (h omega_h <= 0.1: position within
3e-9 m and pressure within 35 Pa of Radau at rtol 1e-10 there).
The open-loop plant is not stiff (its modes are |lambda| <= 1.1 omega_h), the current is
constant inside each interval (so RK4 keeps its order), and a fixed step makes the
residual a smooth function of the parameters, which the finite-difference Jacobian of the
least-squares stage needs. ``method="radau"`` (per-interval scipy Radau) is kept as the
reference the tests and the example record use.

The initial state: xi2(0) = 0 (the record must start at rest); xi1(0) and xi3(0) are the
means over the leading rows where u = 0 (at least 3 rows), else the first sample.

Fit
---
Parameters are searched in normalised coordinates z in [-1, 1]^n (value = centre +
half-width z over the bounds; default bounds base +- 50 %). Residuals are the measured
minus simulated channels, each divided by a channel scale: first its standard deviation,
then (feasible weighted least squares) the residual RMS of that channel at the first
optimum, and least squares is rerun from there. ABC (:func:`ehss.optimize.bee_colony`)
minimises the sum of squares over the box, ``scipy.optimize.least_squares`` (trf, inside
the box) refines the best source.

Confidence intervals: linearised, from the Jacobian J at the optimum,
``cov = s^2 (J^T J)^-1`` with ``s^2 = SSR / (N - n)`` the residual variance (Bates & Watts,
*Nonlinear Regression Analysis*, 1988, ch. 2; what ``scipy.optimize.curve_fit`` does with
``absolute_sigma=False``), and 95 % intervals ``+- t_{0.975, N-n} sqrt(diag cov)``. They
assume independent Gaussian noise and a model that is right; a parameter at a bound gets
a warning in the result.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numba as nb
import numpy as np

from ..plant import Plant, plant_rhs, saturate_current
from ..plants.registry import plant_only_rates

__all__ = [
    "Record",
    "load_record",
    "check_record",
    "FITTABLE",
    "apply_parameters",
    "simulate_open_loop",
    "IdentificationResult",
    "identify",
    "write_identification",
    "parse_bounds",
]

REQUIRED = ("t_s", "u_A", "x_m")
OPTIONAL = ("p_Pa",)
LIMITS = {"x_m": (10.0, "m"), "u_A": (1e3, "A"), "p_Pa": (1e9, "Pa")}
# Units that are obviously off (docs/analysis.md, section 3): a servo valve's
# current stays far below U_PLAUSIBLE [A]; a servo loop sampled slower than PERIOD_PLAUSIBLE
# [s] says nothing of its hydraulics; a gap of GAP_FACTOR sample periods would make every
# RK4 interval as fine as the longest one.
U_PLAUSIBLE = 10.0
PERIOD_PLAUSIBLE = 0.05
GAP_FACTOR = 20.0

FILES = ("fit.json", "fit.csv", "fit.png")

# name -> (owner, unit); owner "params" is EHSSParams, "load" a LoadModel field,
# "theta" an entry of LoadModel.theta
FITTABLE = {
    "bulk_modulus": ("params", "Pa"),
    "total_volume": ("params", "m^3"),
    "piston_area": ("params", "m^2"),
    "mass": ("params", "kg"),
    "damping": ("params", "kg/s"),
    "valve_gain": ("params", "m^3 s^-1 A^-1 Pa^-1/2"),
    "leakage": ("params", "m^3 s^-1 Pa^-1"),
    "leakage_gain": ("params", "1/A"),
    "supply_pressure": ("params", "Pa"),
    "return_pressure": ("params", "Pa"),
    "theta0": ("theta", "N/m"),
    "theta1": ("theta", "N/m^3"),
    "theta2": ("theta", "N s^2/m^3"),
    "theta3": ("theta", "N/(m Pa^2)"),
    "friction_offset": ("load", "kg/s"),
    "friction_amplitude": ("load", "kg/s"),
    "friction_velocity": ("load", "m/s"),
}


# ----------------------------------------------------------------------------- record
@dataclass(frozen=True)
class Record:
    """A measured open-loop record: t [s], u [A], x [m] and optionally p [Pa]."""

    t: np.ndarray
    u: np.ndarray
    x: np.ndarray
    p: np.ndarray | None = None
    source: str = ""

    @property
    def channels(self) -> dict:
        """Measured output channels by column name."""
        out = {"x_m": self.x}
        if self.p is not None:
            out["p_Pa"] = self.p
        return out


def check_record(columns: dict, source: str = "record", *, first_line: int = 2) -> Record:
    """Validate column arrays (name -> 1-D float array) and build a :class:`Record`.

    ``first_line`` is the file line of data row 1 (for messages). Raises one ValueError
    naming the column or row at fault.
    """
    missing = [c for c in REQUIRED if c not in columns]
    if missing:
        raise ValueError(
            f"{source}: missing column(s) {missing}; a record needs {list(REQUIRED)} and "
            f"optionally {list(OPTIONAL)}, found {list(columns)}"
        )
    names = [c for c in (*REQUIRED, *OPTIONAL) if c in columns]
    data = {c: np.asarray(columns[c], dtype=float) for c in names}
    n = data["t_s"].size
    if n < 10:
        raise ValueError(f"{source}: a record needs at least 10 rows, got {n}")
    for c in names:
        bad = np.nonzero(~np.isfinite(data[c]))[0]
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"{source}, row {i + 1} (line {i + first_line}): column {c} is not a finite "
                f"number (got {float(data[c][i])!r})"
            )
    dt = np.diff(data["t_s"])
    bad = np.nonzero(dt <= 0)[0]
    if bad.size:
        i = int(bad[0]) + 1
        raise ValueError(
            f"{source}, row {i + 1} (line {i + first_line}): column t_s must increase "
            f"strictly, got {float(data['t_s'][i])!r} s after {float(data['t_s'][i - 1])!r} s"
        )
    for c in names:
        if c not in LIMITS:
            continue
        limit, unit = LIMITS[c]
        over = np.nonzero(np.abs(data[c]) > limit)[0]
        if over.size:
            i = int(over[0])
            raise ValueError(
                f"{source}, row {i + 1} (line {i + first_line}): column {c} = "
                f"{float(data[c][i])!r} exceeds {limit:g} {unit} in magnitude; is it in {unit}?"
            )
    _check_units(data, dt, source, first_line)
    return Record(t=data["t_s"], u=data["u_A"], x=data["x_m"], p=data.get("p_Pa"),
                  source=source)  # fmt: skip


def _check_units(data: dict, dt: np.ndarray, source: str, first_line: int) -> None:
    """Name a current in mA, a time in ms and a gap in the sampling before any fit."""
    u_peak = float(np.max(np.abs(data["u_A"])))
    if u_peak > U_PLAUSIBLE:
        raise ValueError(
            f"{source}: column u_A reaches {u_peak:g} A, far beyond a servo valve's current "
            f"(below {U_PLAUSIBLE:g} A); is it in mA? the column is in amperes"
        )
    period = float(np.median(dt))
    if period > PERIOD_PLAUSIBLE:
        raise ValueError(
            f"{source}: column t_s has a sample period of {period:g} s (median), too slow for "
            f"a servo loop (at most {PERIOD_PLAUSIBLE:g} s); is it in ms? the column is in "
            "seconds"
        )
    i = int(np.argmax(dt))
    if dt[i] > GAP_FACTOR * period:
        raise ValueError(
            f"{source}, row {i + 2} (line {i + 1 + first_line}): a gap of {float(dt[i]):g} s in "
            f"t_s, {float(dt[i]) / period:.0f} x the sample period {period:g} s; identify "
            "needs an evenly sampled record: split it at the gap"
        )


def load_record(path) -> Record:
    """Read and check a record CSV (see the module docstring for the columns)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"record file not found: {str(path)!r}")
    try:  # utf-8-sig: the byte-order mark spreadsheets write is not part of the header
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except UnicodeDecodeError as exc:
        raise ValueError(f"record {str(path)!r} is not a UTF-8 text CSV ({exc.reason} at byte "
                         f"{exc.start})") from None  # fmt: skip
    except OSError as exc:
        raise ValueError(f"record {str(path)!r} cannot be read: {exc.strerror}") from None
    if not rows:
        raise ValueError(f"record {str(path)!r} is empty; expected a header {list(REQUIRED)}")
    header = [h.strip() for h in rows[0]]
    body = [r for r in rows[1:] if any(cell.strip() for cell in r)]
    columns = {h: [] for h in header}
    for i, row in enumerate(body):
        if len(row) != len(header):
            raise ValueError(
                f"record {str(path)!r}, row {i + 1} (line {i + 2}): expected {len(header)} "
                f"fields {header}, got {len(row)}"
            )
        for h, cell in zip(header, row, strict=True):
            try:
                columns[h].append(float(cell))
            except ValueError:
                if h in (*REQUIRED, *OPTIONAL):
                    raise ValueError(
                        f"record {str(path)!r}, row {i + 1} (line {i + 2}): column {h} is not "
                        f"a number (got {cell!r})"
                    ) from None
                columns[h].append(math.nan)
    return check_record(columns, f"record {str(path)!r}")


# ----------------------------------------------------------------------------- model run
def apply_parameters(plant: Plant, values: dict) -> Plant:
    """``plant`` with the named parameters replaced (SI units): :data:`FITTABLE` names for
    the paper model without a spool, dotted field paths (``load.mass``,
    ``fluid.bulk_modulus``, docs/uncertainty.md) for every other registered model."""
    if _by_path(plant):
        from ..uncertainty.space import apply

        return apply(plant, {k: float(v) for k, v in values.items()})
    params, load = {}, {}
    theta = list(plant.load.theta)
    for name, value in values.items():
        if name not in FITTABLE:
            raise ValueError(f"unknown parameter {name!r}; fittable: {list(FITTABLE)}")
        owner = FITTABLE[name][0]
        if owner == "params":
            params[name] = float(value)
        elif owner == "load":
            load[name] = float(value)
        else:
            theta[int(name[-1])] = float(value)
    new_params = dataclasses.replace(plant.params, **params) if params else plant.params
    new_load = dataclasses.replace(plant.load, theta=tuple(theta), **load)
    return dataclasses.replace(plant, params=new_params, load=new_load)


def base_value(plant: Plant, name: str) -> float:
    """Current value of a parameter of ``plant`` (see :func:`apply_parameters`)."""
    if _by_path(plant):
        from ..uncertainty.space import get_value

        return float(get_value(plant, name))
    if name not in FITTABLE:
        raise ValueError(f"unknown parameter {name!r}; fittable: {list(FITTABLE)}")
    owner = FITTABLE[name][0]
    if owner == "params":
        return float(getattr(plant.params, name))
    if owner == "load":
        return float(getattr(plant.load, name))
    return float(plant.load.theta[int(name[-1])])


def _by_path(plant) -> bool:
    """Whether the plant's parameters are named by field path and run through the plant
    seam (every model but the paper's without a spool)."""
    return plant.model != "paper" or plant.spool is not None


def fastest_mode(plant) -> float:
    """The open-loop plant's fastest mode [rad/s]: Merritt's hydraulic frequency (the paper
    model; a valve-cylinder's highest over the stroke) or the spool's natural frequency."""
    from .linearize import hydraulic_natural_frequency

    if plant.model == "paper":
        w = hydraulic_natural_frequency(plant)
        return max(w, plant.spool.omega) if plant.spool is not None else w
    c = plant.cylinder
    w = float(np.max(plant.natural_frequency(np.linspace(0.0, c.stroke, 101))))
    if plant.valve.spool != "none":
        w = max(w, 2.0 * math.pi * plant.valve.bandwidth_hz)
    return w


def default_substeps(plant: Plant, t) -> int:
    """RK4 substeps per sample so that h omega <= 0.1 on the longest interval, omega the
    plant's fastest mode (:func:`fastest_mode`)."""
    h_max = 0.1 / fastest_mode(plant)
    return max(1, int(math.ceil(float(np.max(np.diff(t))) / h_max)))


@nb.njit(cache=True)
def _rk4_zoh(x0, t, u, pp, substeps, X):
    """RK4 with ``substeps`` steps per interval, u[i] held on [t[i], t[i+1]), over the
    states of any registered model (its measured block and tail; the rates from the
    compiled dispatch of ehss.plants.registry, for the paper model exactly MyEq4's); returns
    the number of rows filled (fewer if the state became non-finite)."""
    n, m = t.size, x0.size
    x = x0.copy()
    k1, k2, k3, k4, y = np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    X[0, :] = x
    for i in range(n - 1):
        h = (t[i + 1] - t[i]) / substeps
        ui = saturate_current(u[i], pp)
        tt = t[i]
        for _ in range(substeps):
            plant_only_rates(tt, x, ui, pp, k1)
            for j in range(m):
                y[j] = x[j] + 0.5 * h * k1[j]
            plant_only_rates(tt + 0.5 * h, y, ui, pp, k2)
            for j in range(m):
                y[j] = x[j] + 0.5 * h * k2[j]
            plant_only_rates(tt + 0.5 * h, y, ui, pp, k3)
            for j in range(m):
                y[j] = x[j] + h * k3[j]
            plant_only_rates(tt + h, y, ui, pp, k4)
            for j in range(m):
                x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            tt += h
        for j in range(m):
            if not math.isfinite(x[j]):
                return i + 1
            X[i + 1, j] = x[j]
    return n


def simulate_open_loop(
    plant: Plant,
    t,
    u,
    x0,
    *,
    method: str = "rk4",
    substeps: int | None = None,
    rtol: float = 1e-10,
) -> np.ndarray:
    """States (n, 3) of the plant under the current u held between the samples t.

    Parameters
    ----------
    plant : Plant
    t : array_like
        Sample times [s], strictly increasing.
    u : array_like
        Valve current [A] at t; u[i] acts on [t[i], t[i+1]).
    x0 : 3 floats
        (xi1 [m], xi2 [m/s], xi3 [Pa]) at t[0].
    method : {"rk4", "radau"}
        Compiled fixed-step RK4 (default, fast) or scipy Radau per interval (reference).
    substeps : int, optional
        RK4 steps per interval (default :func:`default_substeps`).
    rtol : float
        Relative tolerance of "radau".

    Returns
    -------
    ndarray (n, 3)
        NaN after the state became non-finite.
    """
    t = np.ascontiguousarray(t, dtype=float)
    u = np.ascontiguousarray(u, dtype=float)
    x0 = np.array(x0, dtype=float)
    if method == "rk4":
        X = np.full((t.size, x0.size), np.nan)
        substeps = default_substeps(plant, t) if substeps is None else int(substeps)
        if substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        _rk4_zoh(x0, t, u, plant.kernel_vector(), substeps, X)
        return X
    if method != "radau":
        raise ValueError(f"method must be 'rk4' or 'radau', got {method!r}")
    if _by_path(plant):
        raise ValueError(f"method 'radau' runs the paper model without a spool only, got the "
                         f"{plant.model!r} model with {x0.size} states")  # fmt: skip
    X = np.full((t.size, 3), np.nan)
    pp = plant.to_vector()
    from scipy.integrate import solve_ivp

    atol = rtol * np.array([0.01, 0.1, 1e6])
    X[0] = x0
    x = x0
    for i in range(t.size - 1):
        ui = float(saturate_current(float(u[i]), pp))

        def rhs(tt, xx, ui=ui):
            out = np.empty(3)
            plant_rhs(tt, xx, ui, pp, out)
            return out

        sol = solve_ivp(rhs, (t[i], t[i + 1]), x, method="Radau", rtol=rtol, atol=atol)
        if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
            break
        x = sol.y[:, -1]
        X[i + 1] = x
    return X


def initial_state(record: Record, plant=None) -> np.ndarray:
    """xi(0): (mean x over the leading rest rows u = 0, 0, mean p there) or the first row.

    For a model whose parameters go by path (:func:`apply_parameters`), the state is its
    own at rest: the measured block (0, 0, the load pressure of the rest pressures) and its
    tail; the record's rest position becomes the model's start position
    (:func:`record_plant`)."""
    if plant is not None and _by_path(plant):
        return np.concatenate([plant.initial_signals(), plant.initial_tail()])
    k = _rest_rows(record)
    p0 = float(np.mean(record.p[:k])) if record.p is not None else 0.0
    return np.array([float(np.mean(record.x[:k])), 0.0, p0])


def record_plant(record: Record, plant):
    """The base plant placed where the record starts: a valve-cylinder's start position is
    the record's mean position over its leading rest rows (the record's x_m counts from the
    fully retracted end); other models are returned as they are."""
    if plant.model != "valve-cylinder":
        return plant
    k = _rest_rows(record)
    return dataclasses.replace(plant, initial_position=float(np.mean(record.x[:k])))


def _rest_rows(record: Record) -> int:
    """How many leading rows the initial state averages: those before the current first
    leaves 0 when there are at least 3, else the first row alone."""
    moving = np.nonzero(record.u != 0.0)[0]
    n_rest = int(moving[0]) if moving.size else record.u.size
    return n_rest if n_rest >= 3 else 1


def _position_offset(plant) -> float:
    """What the model's xi1 is counted from [m]: a valve-cylinder's start position."""
    return plant.x0 if plant.model == "valve-cylinder" else 0.0


# ----------------------------------------------------------------------------- fit
def parse_bounds(items, names) -> dict:
    """``["name=lo:hi", ...]`` -> {name: (lo, hi)}; every name must be one being fitted."""
    out = {}
    for item in items:
        name, sep, rng = item.partition("=")
        lo, sep2, hi = rng.partition(":")
        if not sep or not sep2:
            raise ValueError(f"--bounds expects NAME=LO:HI, got {item!r}")
        if name not in names:
            raise ValueError(f"--bounds names {name!r}, which is not among --params {names}")
        try:
            pair = (float(lo), float(hi))
        except ValueError:
            raise ValueError(f"--bounds {name}: LO and HI must be numbers, got {rng!r}") from None
        if not (math.isfinite(pair[0]) and math.isfinite(pair[1]) and pair[0] < pair[1]):
            raise ValueError(f"--bounds {name}: expected finite LO < HI, got {rng!r}")
        if pair[0] < 0 and _nonnegative(name):
            raise ValueError(f"--bounds {name}: a {FITTABLE[name][1]} value cannot be negative, "
                             f"got LO = {pair[0]:g}")  # fmt: skip
        out[name] = pair
    return out


def _nonnegative(name: str) -> bool:
    """EHSSParams and the friction fields are magnitudes; theta entries may take a sign."""
    return name in FITTABLE and FITTABLE[name][0] != "theta"


def _unit(plant, name: str) -> str:
    if _by_path(plant):
        from ..uncertainty.space import unit_of

        return unit_of(plant, name)
    return FITTABLE[name][1]


@dataclass
class IdentificationResult:
    """Estimates with linearised 95 % confidence intervals and the fit's residuals."""

    names: list
    units: list
    values: np.ndarray
    std: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    base: np.ndarray
    bounds: list
    correlation: np.ndarray
    residual_rms: dict  # per channel, in its unit
    residual_variance: float  # s^2 of the weighted residuals [1]
    dof: int
    at_bound: list
    abc_nfev: int
    ls_nfev: int
    abc_value: float
    cost: float  # 0.5 * sum of squared weighted residuals at the optimum [1]
    success: bool
    message: str
    wall_time: float
    t: np.ndarray = field(repr=False)
    simulated: dict = field(repr=False)
    measured: dict = field(repr=False)
    settings: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """A strict-JSON-ready dict (non-finite numbers as None)."""

        def f(v):
            v = float(v)
            return v if math.isfinite(v) else None

        return {
            "parameters": {
                n: {
                    "value": f(v),
                    "unit": u,
                    "std": f(s),
                    "ci95": [f(lo), f(hi)],
                    "base": f(b),
                    "bounds": [f(bb[0]), f(bb[1])],
                    "at_bound": n in self.at_bound,
                }
                for n, u, v, s, lo, hi, b, bb in zip(
                    self.names,
                    self.units,
                    self.values,
                    self.std,
                    self.ci_low,
                    self.ci_high,
                    self.base,
                    self.bounds,
                    strict=True,
                )
            },  # fmt: skip
            "correlation": [[f(c) for c in row] for row in self.correlation],
            "residual_rms": {k: f(v) for k, v in self.residual_rms.items()},
            "residual_variance": f(self.residual_variance),
            "degrees_of_freedom": self.dof,
            "confidence": "95 % linearised: cov = s^2 (J^T J)^-1 at the optimum, "
            "s^2 = SSR/(N - n), t quantile",
            "abc": {"nfev": self.abc_nfev, "best_sum_of_squares": f(self.abc_value)},
            "least_squares": {"nfev": self.ls_nfev, "cost": f(self.cost)},
            "success": self.success,
            "message": self.message,
            "wall_time_s": self.wall_time,
            "settings": self.settings,
        }


class _Problem:
    """Residuals of one record in normalised coordinates (picklable, no closures)."""

    def __init__(self, plant, record, names, lo, hi, substeps, x0):
        self.plant, self.record, self.names = plant, record, list(names)
        self.centre, self.half = (lo + hi) / 2.0, (hi - lo) / 2.0
        self.substeps, self.x0 = substeps, x0
        self.channels = record.channels
        self.scale = {k: float(np.std(v)) or 1.0 for k, v in self.channels.items()}

    def values(self, z):
        return self.centre + self.half * np.asarray(z, dtype=float)

    def simulate(self, z):
        try:
            plant = apply_parameters(self.plant, dict(zip(self.names, self.values(z),
                                                          strict=True)))  # fmt: skip
        except ValueError:  # e.g. a box corner with P_s <= P_r
            return None
        X = simulate_open_loop(plant, self.record.t, self.record.u, self.x0,
                               substeps=self.substeps)  # fmt: skip
        return {"x_m": X[:, 0] + _position_offset(plant), "p_Pa": X[:, 2]}

    def residuals(self, z):
        sim = self.simulate(z)
        parts = []
        for k, meas in self.channels.items():
            if sim is None:
                parts.append(np.full(meas.size - 1, 1e3))
                continue
            r = (meas[1:] - sim[k][1:]) / self.scale[k]
            parts.append(np.where(np.isfinite(r), r, 1e3))
        return np.concatenate(parts)

    def sum_of_squares(self, z):
        r = self.residuals(z)
        return float(r @ r)


def identify(
    record: Record,
    names,
    *,
    plant: Plant,
    bounds: dict | None = None,
    rel_bounds: float = 0.5,
    n_sources: int = 10,
    max_cycles: int = 20,
    rng=0,
    substeps: int | None = None,
    log=None,
) -> IdentificationResult:
    """Fit the named :data:`FITTABLE` parameters of ``plant`` to ``record``.

    Parameters
    ----------
    record : Record
    names : sequence of str
        Parameters to fit (see :data:`FITTABLE`).
    plant : Plant
        Base plant: the values not fitted, and the centre of the default bounds. Its
        disturbance acts in the model too (use ``Disturbance.zero()`` for a rig record).
    bounds : dict, optional
        name -> (low, high) in SI units; the others default to base * (1 -+ rel_bounds).
    rel_bounds : float
        Relative half-width of the default bounds (0.5: +-50 %).
    n_sources, max_cycles, rng
        ABC settings (:func:`ehss.optimize.bee_colony`), rng a seed.
    substeps : int, optional
        RK4 substeps per sample (default from the base plant, h omega_h <= 0.1).
    """
    from scipy import stats
    from scipy.optimize import least_squares

    from ..optimize import bee_colony

    names = list(names)
    if not names:
        raise ValueError("names must list at least one parameter to fit")
    if len(set(names)) != len(names):
        raise ValueError(f"names must not repeat a parameter, got {names}")
    if not (isinstance(rel_bounds, int | float) and 0 < rel_bounds < 1):
        raise ValueError(f"--rel-bounds must be a fraction in (0, 1), got {rel_bounds!r}")
    bounds = dict(bounds or {})
    for n, (b_lo, _b_hi) in bounds.items():
        if b_lo < 0 and _nonnegative(n):
            raise ValueError(f"bounds of {n!r}: a {FITTABLE[n][1]} value cannot be negative, "
                             f"got low = {b_lo:g}")  # fmt: skip
    base = np.array([base_value(plant, n) for n in names])
    lo, hi = np.empty(len(names)), np.empty(len(names))
    for i, n in enumerate(names):
        if n in bounds:
            lo[i], hi[i] = bounds[n]
        elif base[i] == 0.0:
            raise ValueError(
                f"parameter {n!r} is 0 in the base plant, so +-{rel_bounds:.0%} is empty; "
                f"give --bounds {n}=LO:HI"
            )
        else:
            lo[i], hi[i] = sorted((base[i] * (1 - rel_bounds), base[i] * (1 + rel_bounds)))
        if not (math.isfinite(lo[i]) and math.isfinite(hi[i]) and lo[i] < hi[i]):
            raise ValueError(f"bounds of {n!r} must satisfy low < high, got ({lo[i]}, {hi[i]})")
    plant = record_plant(record, plant)
    substeps = default_substeps(plant, record.t) if substeps is None else int(substeps)
    x0 = initial_state(record, plant)
    prob = _Problem(plant, record, names, lo, hi, substeps, x0)
    t0 = time.perf_counter()
    z_base = np.clip((base - prob.centre) / prob.half, -1.0, 1.0)
    say = log or (lambda message: None)
    last = [time.perf_counter()]

    def progress(intermediate_result):  # a line every 10 s: a long record is not a hang
        now = time.perf_counter()
        if now - last[0] >= 10.0:
            last[0] = now
            say(f"identify: ABC cycle {intermediate_result.nit}, best sum of squares "
                f"{intermediate_result.fun:.6g} ({now - t0:.0f} s)")  # fmt: skip

    say(f"identify: {record.t.size} samples over {record.t[-1] - record.t[0]:.6g} s; "
        f"ABC ({n_sources} sources x {max_cycles} cycles), then least squares")
    abc = bee_colony(prob.sum_of_squares, [(-1.0, 1.0)] * len(names), n_sources=n_sources,
                     max_cycles=max_cycles, rng=rng, x0=z_base, callback=progress)  # fmt: skip
    say(f"identify: ABC done ({time.perf_counter() - t0:.0f} s); least squares")
    # stage 1: channel scales = signal std; stage 2: scales = residual RMS per channel
    ls = least_squares(prob.residuals, abc.x, bounds=(-1.0, 1.0), method="trf", x_scale=1.0)
    nfev = ls.nfev
    if len(prob.channels) > 1:
        sim = prob.simulate(ls.x)
        for k, meas in prob.channels.items():
            rms = float(np.sqrt(np.mean((meas[1:] - sim[k][1:]) ** 2)))
            prob.scale[k] = rms if rms > 0 else prob.scale[k]
        ls = least_squares(prob.residuals, ls.x, bounds=(-1.0, 1.0), method="trf")
        nfev += ls.nfev
    wall = time.perf_counter() - t0
    J, r = ls.jac, ls.fun
    N, n = r.size, len(names)
    dof = max(N - n, 1)
    s2 = float(r @ r) / dof
    try:
        cov_z = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov_z = np.full((n, n), np.nan)
    std = prob.half * np.sqrt(np.clip(np.diag(cov_z), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        sd_z = np.sqrt(np.diag(cov_z))
        corr = cov_z / np.outer(sd_z, sd_z)
    q = float(stats.t.ppf(0.975, dof))
    values = prob.values(ls.x)
    at_bound = [nm for nm, z in zip(names, ls.x, strict=True) if abs(z) > 1 - 1e-6]
    sim = prob.simulate(ls.x)
    rms = {k: float(np.sqrt(np.mean((m[1:] - sim[k][1:]) ** 2))) for k, m in prob.channels.items()}
    message = ls.message
    if at_bound:
        message += f"; at a bound (interval not valid): {at_bound}"
    failed = _meaningless(rms, s2, std)
    if failed:
        message = f"{failed}; {message}"
    message += _identifiability(names, values, values - q * std, values + q * std, corr)
    settings = {
        "record": record.source, "rows": int(record.t.size), "names": names,
        "rel_bounds": rel_bounds, "n_sources": n_sources, "max_cycles": max_cycles,
        "rng": rng if isinstance(rng, int | None) else str(rng), "integrator": "rk4 (ZOH)",
        "substeps": substeps, "initial_state": x0.tolist(),
        "channel_scales": dict(prob.scale),
    }  # fmt: skip
    return IdentificationResult(
        names=names, units=[_unit(plant, nm) for nm in names], values=values, std=std,
        ci_low=values - q * std, ci_high=values + q * std, base=base,
        bounds=list(zip(lo.tolist(), hi.tolist(), strict=True)), correlation=corr,
        residual_rms=rms, residual_variance=s2, dof=dof, at_bound=at_bound,
        abc_nfev=int(abc.nfev), ls_nfev=int(nfev), abc_value=float(abc.fun),
        cost=float(ls.cost), success=bool(ls.success) and not at_bound and not failed,
        message=message,
        wall_time=wall, t=record.t, simulated=sim, measured=prob.channels, settings=settings,
    )  # fmt: skip


def _meaningless(rms: dict, s2: float, std: np.ndarray) -> str:
    """Why a fit is no fit (the model diverged, no interval), or ''."""
    if not (all(math.isfinite(v) for v in rms.values()) and math.isfinite(s2)):
        return ("failed: the model diverged on the record (residuals not finite); check "
                "the record's units (t_s in s, u_A in A, x_m in m, p_Pa in Pa) and the "
                "bounds")  # fmt: skip
    if not np.isfinite(std).all():
        return "failed: the Jacobian is singular at the fit (no interval)"
    return ""


def _identifiability(names, values, lo, hi, corr) -> str:
    """A warning for parameters the record does not pin down (or '')."""
    notes = []
    n = len(names)
    for i in range(n):
        for j in range(i + 1, n):
            if math.isfinite(corr[i, j]) and abs(corr[i, j]) > 0.999:
                notes.append(f"{names[i]} and {names[j]} correlate {corr[i, j]:+.4f}")
    through = [nm for nm, v, a, b in zip(names, values, lo, hi, strict=True)
               if v != 0 and a < 0 < b]  # fmt: skip
    if through:
        notes.append(f"the 95 % interval of {', '.join(through)} contains 0")
    return f"; not identifiable from this record: {'; '.join(notes)}" if notes else ""


def write_identification(result: IdentificationResult, out, *, title: str = "") -> dict:
    """Write ``fit.json`` (strict), ``fit.csv`` (measured vs simulated) and ``fit.png``
    together (temporaries renamed into place, fit.json last); a symbolic link among them
    is refused."""
    # An absolute import: ehss.io holds no compiled code, so it stays out of the kernel
    # sources whose edits clear numba's cache (ehss._numba_cache, relative imports only).
    from ehss.io import OutputSet, refuse_symlinks

    from .plots import plot_fit

    out = Path(out)
    refuse_symlinks(out, FILES)
    summary = result.summary()
    chans = list(result.measured)
    with OutputSet(out, last="fit.json") as files:
        with open(files.path("fit.csv"), "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t_s", *[f"{c}_measured" for c in chans],
                        *[f"{c}_simulated" for c in chans]])  # fmt: skip
            for i, ti in enumerate(result.t):
                w.writerow([f"{ti:.9g}", *(f"{result.measured[c][i]:.12g}" for c in chans),
                            *(f"{result.simulated[c][i]:.12g}" for c in chans)])  # fmt: skip
        plot_fit(result.t, result.measured, {c: result.simulated[c] for c in chans},
                 files.path("fit.png"), title=title)  # fmt: skip
        files.write_json("fit.json", summary)
    return summary
