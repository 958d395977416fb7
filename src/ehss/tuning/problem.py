"""A tuning problem as a file: schema, validation, resolution and saving (``ehss tune``).

A problem file is TOML (or the resolved JSON this module writes) with these sections; every
quantity is SI and the unit is given beside each key. Only ``[controller]`` with at least one
``[controller.tune.NAME]`` is required; every other key has the default shown.

``[plant]``
    ``load`` ("vibrator-ground" | "nominal": the load model), ``current_limit`` [A]
    (absent = none), ``x0`` [m, m/s, Pa];
    ``[plant.params]`` any :class:`~ehss.plant.EHSSParams` field: ``bulk_modulus`` [Pa],
    ``total_volume`` [m^3], ``piston_area`` [m^2], ``mass`` [kg], ``damping`` [kg/s],
    ``valve_gain`` [m^3 s^-1 A^-1 Pa^-1/2], ``leakage`` [m^3 s^-1 Pa^-1], ``leakage_gain``
    [1/A], ``spring`` [N/m], ``spring_uncertainty`` [N/m], ``supply_pressure`` [Pa],
    ``return_pressure`` [Pa], ``laminar_pressure`` [Pa]; ``[plant.load_coefficients]``
    (defaults: those of the ``load`` model) ``theta`` (4
    coefficients of beta = theta^T [1, xi1^2, xi2^2, xi3^2]: N/m, N/m^3, N s^2/m^3, N/(m Pa^2)),
    ``friction_offset`` [kg/s], ``friction_amplitude`` [kg/s], ``friction_velocity`` [m/s];
    ``[plant.variation]`` and ``[plant.sensors]``: the fields of
    :class:`~ehss.plant.Variation` and :class:`~ehss.plant.Sensors`.
``[disturbance]``
    The fields of :class:`~ehss.plant.Disturbance`: ``offset`` [m/s] (0.1), ``amplitude``
    [m/s], ``omega`` [rad/s], ``phase`` [rad], ``step`` [m/s], ``step_time`` [s],
    ``noise_amplitude`` [m/s], ``noise_hold`` [s], ``noise_seed``.
``[[references]]``
    ``r`` (the CLI spelling: "step:0.2", "sine:0.05", "sum-of-sines:0.05", amplitude in m),
    ``weight`` [1] (>= 0, default 1). Default: one ``step:0.2`` of weight 1.
``[controller]``
    ``name`` (a registered controller), ``[controller.settings]`` (fixed gains and fields),
    ``[controller.design]`` (EHSSParams fields the law assumes; default: ``[plant.params]``,
    the plant's *nominal* constants, never a sampled scenario), ``[controller.tune.NAME]``
    for each tuned gain: ``low``, ``high`` (in the gain's unit; default the gain's documented
    box) and ``scale`` ("linear" | "log"; default the gain's documented scale).
``[objective]``
    ``t_final`` [s] (20), ``sample_dt`` [s] (0.01), ``weight_error`` G1 [1/m^2] (1),
    ``weight_control`` G2 [1/A^2] (1), ``t_late`` [s] (10); ``[objective.terms]`` weights of
    the cost of one run, each >= 0: ``obj`` (the paper's Obj, default 1), ``ise`` [1/(m^2 s)],
    ``iae`` [1/(m s)], ``itae`` [1/(m s^2)], ``late_max_abs_e1`` [1/m], ``total_variation_u``
    [1/A] (default 0); ``[[objective.constraint]]`` ``metric`` (one of
    :data:`CONSTRAINT_METRICS`), ``max`` (in the metric's unit), ``mode`` ("penalty" |
    "reject"), ``weight`` (penalty per unit of excess, default 1); ``[objective.integrator]``
    ``method``, ``rtol``, ``max_steps``, ``max_step_rate``, ``bdf_startup`` [s], ``h_max``
    [s], ``atol_scale`` (3 magnitudes: xi1 [m], xi2 [m/s], xi3 [Pa]), ``zoh_substeps``
    (RK4 substeps of the plant per sample period of a digital controller) of
    :class:`~ehss.simulate.Integrator`.
``[uncertainty]``
    The table of :mod:`ehss.uncertainty.spec` (sampler, n, seed, parameters, ``aggregate``:
    nominal | mean | worst | cvar with alpha | mean+kstd with k) plus
    ``[uncertainty.out_of_sample]`` ``seed`` (default seed + 1) and ``n`` (default 4 n).
``[optimizer]``
    ``method`` ("abc" | "differential_evolution"), ``colony`` (ABC colony = 2 x food
    sources, 50), ``limit`` ("auto" or an integer), ``max_cycles`` (100), ``max_evals``,
    ``max_time`` [s], ``seed`` (20160524), ``stream`` (0: the ABC draws from child ``stream``
    of ``SeedSequence(seed)``, as the registry's Table 2 run k uses child k - 1),
    ``updating`` ("deferred" | "immediate").
``[execution]``
    ``workers`` (1, -1 = all cores), ``scheduler`` (Dask address, absent = none).

:func:`load_problem` raises one ValueError naming the file and the key path, what was
expected and what was found (with the closest valid key for a misspelt one).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io import loads_strict
from ..objective import Objective
from ..plant import (
    Disturbance,
    EHSSParams,
    LoadModel,
    Plant,
    Sensors,
    Spool,
    Variation,
    nominal_load,
)
from .settings import SettingTypeError, parse_setting

__all__ = [
    "TuningProblem",
    "TunedGain",
    "Constraint",
    "OptimizerSettings",
    "load_problem",
    "problem_from_dict",
    "save_problem",
    "EXAMPLE",
    "TERMS",
    "CONSTRAINT_METRICS",
]

SECTIONS = (
    "plant", "disturbance", "references", "controller", "objective", "uncertainty",
    "optimizer", "execution",
)  # fmt: skip
PLANT_KEYS = ("model", "load", "current_limit", "x0", "params", "load_coefficients",
              "variation", "sensors", "spool")  # fmt: skip
#: Terms of the cost of one run: name -> unit of the metric.
TERMS = {
    "obj": "m^2 + A^2",
    "ise": "m^2 s",
    "iae": "m s",
    "itae": "m s^2",
    "late_max_abs_e1": "m",
    "total_variation_u": "A",
}
#: Metrics a constraint may bound: name -> (unit, needs the sampled grid).
CONSTRAINT_METRICS = {
    "max_abs_u": ("A", False),
    "peak_pressure_ratio": ("1", False),
    "late_max_abs_e1": ("m", False),
    "total_variation_u": ("A", False),
    "ise": ("m^2 s", False),
    "iae": ("m s", False),
    "itae": ("m s^2", True),
    "overshoot": ("1", True),
    "settling_time": ("s", True),
}
GRID_METRICS = ("itae", "overshoot", "settling_time")
SETTLING_BAND = 0.02  # settling band, fraction of the final reference value [1]
OPTIMIZERS = ("abc", "differential_evolution")


class _Ctx:
    """Where a value came from, for messages: ``file: key.path: ...``."""

    def __init__(self, source: str):
        self.source = source

    def error(self, key: str, msg: str) -> ValueError:
        return ValueError(f"{self.source}: {key}: {msg}")

    def keys(self, key: str, table, valid) -> None:
        if not isinstance(table, Mapping):
            raise self.error(key, f"expected a table, got {type(table).__name__} {table!r}")
        for k in table:
            if k not in valid:
                close = difflib.get_close_matches(k, list(valid), n=1, cutoff=0.5)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                where = f"{key}.{k}" if key else k
                raise self.error(where, f"unknown key{hint} (valid: {', '.join(valid)})")

    def number(self, key: str, value, *, low=None, strict=False, unit="") -> float:
        u = f" [{unit}]" if unit else ""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"expected a number{u}, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise self.error(key, f"expected a finite number{u}, got {value!r}")
        if low is not None and (value <= low if strict else value < low):
            raise self.error(key, f"expected a number {'>' if strict else '>='} {low}{u}, "
                             f"got {value!r}")  # fmt: skip
        return float(value)

    def integer(self, key: str, value, low: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise self.error(key, f"expected an integer >= {low}, got {value!r}")
        return int(value)

    def choice(self, key: str, value, valid) -> str:
        if value not in valid:
            close = difflib.get_close_matches(str(value), list(valid), n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise self.error(key, f"expected one of {list(valid)}, got {value!r}{hint}")
        return value

    def build(self, key: str, cls, values: Mapping):
        """``cls(**values)`` with its own ValueError re-labelled with the key path."""
        try:
            return cls(**values)
        except (ValueError, TypeError) as exc:
            raise self.error(key, str(exc)) from None


@dataclass(frozen=True)
class TunedGain:
    """One tuned gain: its name, search box [gain's unit] and search scale."""

    name: str
    low: float
    high: float
    scale: str = "linear"


@dataclass(frozen=True)
class Constraint:
    """A bound ``metric <= max`` on every run; ``penalty`` adds ``weight * excess``,
    ``reject`` scores the candidate +inf (a recorded failure)."""

    metric: str
    max: float
    mode: str = "penalty"
    weight: float = 1.0


@dataclass(frozen=True)
class OptimizerSettings:
    """The search: ABC (``ehss.optimize.bee_colony``) or scipy's differential evolution."""

    method: str = "abc"
    colony: int = 50
    limit: int | str = "auto"
    max_cycles: int | None = 100
    max_evals: int | None = None
    max_time: float | None = None
    seed: int = 20160524
    stream: int = 0
    updating: str = "deferred"

    @property
    def n_sources(self) -> int:
        return self.colony // 2


@dataclass(frozen=True)
class Reference:
    """One reference of the problem: its CLI spelling and its weight in the total cost."""

    r: str
    weight: float = 1.0

    @property
    def signal(self):
        from ..references import parse_reference

        return parse_reference(self.r)

    @property
    def is_step(self) -> bool:
        return self.r.partition(":")[0] == "step"


@dataclass(frozen=True)
class TuningProblem:
    """A validated, resolved tuning problem (see the module docstring for the schema)."""

    plant: Plant
    load_name: str
    references: tuple[Reference, ...]
    controller_name: str
    controller: object  # the registered controller with its fixed settings and design
    tuned: tuple[TunedGain, ...]
    objective: Objective = field(default_factory=Objective)
    terms: tuple[tuple[str, float], ...] = (("obj", 1.0),)
    constraints: tuple[Constraint, ...] = ()
    integrator: object = None
    uncertainty: object = None  # ehss.uncertainty.spec.UncertaintySpec or None
    oos_seed: int | None = None
    oos_n: int | None = None
    optimizer: OptimizerSettings = field(default_factory=OptimizerSettings)
    workers: int = 1
    scheduler: str | None = None
    source: str = field(default="<dict>", compare=False)

    # -- derived ---------------------------------------------------------------------------
    @property
    def bounds(self) -> list[tuple[float, float]]:
        return [(g.low, g.high) for g in self.tuned]

    @property
    def scales(self) -> tuple[str, ...]:
        return tuple(g.scale for g in self.tuned)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(g.name for g in self.tuned)

    @property
    def aggregate(self):
        from ..uncertainty.stats import Aggregate

        if self.uncertainty is None:
            return Aggregate("nominal")
        return self.uncertainty.aggregate or Aggregate("mean")

    @property
    def needs_grid(self) -> bool:
        used = {n for n, w in self.terms if w > 0} | {c.metric for c in self.constraints}
        return bool(used & set(GRID_METRICS))

    def with_optimizer(self, **changes) -> TuningProblem:
        """A copy with optimizer settings changed (``colony``, ``max_cycles``, ``seed``...)."""
        return dataclasses.replace(self, optimizer=dataclasses.replace(self.optimizer, **changes))

    def to_dict(self) -> dict:
        """The resolved problem (every default filled in), readable by :func:`problem_from_dict`."""
        p = self.plant
        if p.model != "paper":
            return self._to_dict(p.to_dict(), None)
        plant = {
            "load": self.load_name,
            "x0": list(p.x0),
            "params": dataclasses.asdict(p.params),
            "load_coefficients": {
                "theta": list(p.load.theta),
                "friction_offset": p.load.friction_offset,
                "friction_amplitude": p.load.friction_amplitude,
                "friction_velocity": p.load.friction_velocity,
            },
            "variation": dataclasses.asdict(p.variation),
            "sensors": dataclasses.asdict(p.sensors),
        }
        if p.current_limit is not None:
            plant["current_limit"] = p.current_limit
        if p.spool is not None:
            plant["spool"] = dataclasses.asdict(p.spool)
        return self._to_dict(plant, dataclasses.asdict(p.disturbance))

    def _to_dict(self, plant: dict, disturbance: dict | None) -> dict:
        settings = self.controller.settings()
        design = settings.pop("design")
        settings.update(self.controller.gains.as_dict())
        settings = {k: (list(v) if isinstance(v, tuple) else v) for k, v in settings.items()
                    if v is not None}  # fmt: skip
        d = {
            "plant": plant,
            **({} if disturbance is None else {"disturbance": disturbance}),
            "references": [{"r": r.r, "weight": r.weight} for r in self.references],
            "controller": {
                "name": self.controller_name,
                "settings": settings,
                "design": design,
                "tune": {
                    g.name: {"low": g.low, "high": g.high, "scale": g.scale} for g in self.tuned
                },  # fmt: skip
            },
            "objective": {
                **dataclasses.asdict(self.objective),
                "terms": dict(self.terms),
                "constraint": [dataclasses.asdict(c) for c in self.constraints],
                "integrator": {
                    "method": self.integrator.method,
                    "rtol": self.integrator.rtol,
                    "max_steps": self.integrator.max_steps,
                    "bdf_startup": self.integrator.bdf_startup,
                    "h_max": self.integrator.h_max,
                    "atol_scale": list(self.integrator.atol_scale),
                    "zoh_substeps": self.integrator.zoh_substeps,
                    **(
                        {"max_step_rate": self.integrator.max_step_rate}
                        if math.isfinite(self.integrator.max_step_rate)
                        else {}
                    ),
                },
            },
            "optimizer": {
                k: v for k, v in dataclasses.asdict(self.optimizer).items() if v is not None
            },  # fmt: skip
            "execution": {"workers": self.workers},
        }
        if self.scheduler is not None:
            d["execution"]["scheduler"] = self.scheduler
        if self.uncertainty is not None:
            u = self.uncertainty.to_dict()
            u["out_of_sample"] = {"seed": self.oos_seed, "n": self.oos_n}
            d["uncertainty"] = u
        return d


# ------------------------------------------------------------------------------------------
def _plant(ctx: _Ctx, data: Mapping, dist: Mapping) -> tuple[Plant, str]:
    from ..plants.registry import REGISTRY as PLANTS

    model = ctx.choice("plant.model", data.get("model", "paper"), tuple(PLANTS))
    if model != "paper":
        return _other_model(ctx, PLANTS[model], data, dist), model
    ctx.keys("plant", data, PLANT_KEYS)
    load_name = ctx.choice("plant.load", data.get("load", "vibrator-ground"),
                           ("vibrator-ground", "nominal"))  # fmt: skip
    pfields = [f.name for f in dataclasses.fields(EHSSParams)]
    raw = data.get("params", {})
    ctx.keys("plant.params", raw, pfields)
    vals = {k: ctx.number(f"plant.params.{k}", v) for k, v in raw.items()}
    params = ctx.build("plant.params", EHSSParams, vals)
    base = LoadModel() if load_name == "vibrator-ground" else nominal_load(params)
    lfields = ("theta", "friction_offset", "friction_amplitude", "friction_velocity")
    raw = data.get("load_coefficients", {})
    ctx.keys("plant.load_coefficients", raw, lfields)
    lvals = {}
    for k, v in raw.items():
        key = f"plant.load_coefficients.{k}"
        if k == "theta":
            if not isinstance(v, list) or len(v) != 4:
                raise ctx.error(key, f"expected a list of 4 numbers (N/m, N/m^3, N s^2/m^3, "
                                f"N/(m Pa^2)), got {v!r}")  # fmt: skip
            lvals[k] = tuple(ctx.number(f"{key}[{i}]", x) for i, x in enumerate(v))
        else:
            lvals[k] = ctx.number(key, v)
    load = ctx.build("plant.load_coefficients", lambda **kw: dataclasses.replace(base, **kw), lvals)
    sub = {}
    for name, cls in (("variation", Variation), ("sensors", Sensors), ("spool", Spool)):
        if name == "spool" and name not in data:
            continue  # no spool: the paper's Assumption 3
        raw = data.get(name, {})
        names = [f.name for f in dataclasses.fields(cls)]
        ctx.keys(f"plant.{name}", raw, names)
        sub[name] = ctx.build(f"plant.{name}", cls, dict(raw))
    dnames = [f.name for f in dataclasses.fields(Disturbance)]
    ctx.keys("disturbance", dist, dnames)
    disturbance = ctx.build("disturbance", Disturbance, dict(dist))
    kw = {}
    if "x0" in data:
        x0 = data["x0"]
        if not isinstance(x0, list) or len(x0) != 3:
            raise ctx.error("plant.x0", f"expected 3 numbers (xi1 [m], xi2 [m/s], xi3 [Pa]), "
                            f"got {x0!r}")  # fmt: skip
        kw["x0"] = tuple(ctx.number(f"plant.x0[{i}]", v) for i, v in enumerate(x0))
    if "current_limit" in data:
        kw["current_limit"] = ctx.number("plant.current_limit", data["current_limit"], low=0,
                                         strict=True, unit="A")  # fmt: skip
    plant = ctx.build("plant", Plant, {"params": params, "load": load,
                                       "disturbance": disturbance, **sub, **kw})  # fmt: skip
    return plant, load_name


def _other_model(ctx: _Ctx, cls, data: Mapping, dist: Mapping):
    """A registered model other than the paper's from its ``[plant]`` table (its class's
    ``from_dict``; docs/plants.md, "File form"). Only the paper model has the velocity
    disturbance d(t) of ``[disturbance]``."""
    if dist:
        raise ctx.error("disturbance", f"the {cls.model} model has no velocity disturbance "
                        "d(t); give its load an external force (plant.load.external_force "
                        f"[N]) instead, got {dict(dist)!r}")  # fmt: skip
    try:
        return cls.from_dict(dict(data))
    except (TypeError, ValueError) as exc:
        raise ctx.error("plant", str(exc)) from None


def _references(ctx: _Ctx, items) -> tuple[Reference, ...]:
    from ..references import parse_reference

    if items is None:
        return (Reference("step:0.2", 1.0),)
    if not isinstance(items, list) or not items:
        raise ctx.error("references", f"expected at least one [[references]] table, got {items!r}")
    out = []
    for i, item in enumerate(items):
        key = f"references[{i}]"
        ctx.keys(key, item, ("r", "weight"))
        if not isinstance(item.get("r"), str):
            raise ctx.error(f"{key}.r", f"expected a string such as 'step:0.2', got "
                            f"{item.get('r')!r}")  # fmt: skip
        try:
            parse_reference(item["r"])
        except ValueError as exc:
            raise ctx.error(f"{key}.r", str(exc)) from None
        w = ctx.number(f"{key}.weight", item.get("weight", 1.0), low=0)
        out.append(Reference(item["r"], w))
    if all(r.weight == 0 for r in out):
        raise ctx.error("references", "every weight is 0: nothing to minimise")
    return tuple(out)


def _setting(ctx: _Ctx, key: str, cls, name: str, value):
    """A controller setting from TOML/JSON, typed by its field (:mod:`.settings`)."""
    try:
        return parse_setting(cls, name, value)
    except SettingTypeError as exc:
        raise ctx.error(key, str(exc)) from None


def _controller(ctx: _Ctx, data, plant: Plant):
    from ..controllers import REGISTRY

    if data is None:
        raise ctx.error("controller", "missing the required [controller] section (name = one of "
                        f"{sorted(REGISTRY)}, and [controller.tune.GAIN] tables)")  # fmt: skip
    ctx.keys("controller", data, ("name", "settings", "design", "tune"))
    if "name" not in data:
        raise ctx.error("controller.name", f"missing; expected one of {sorted(REGISTRY)}")
    name = ctx.choice("controller.name", data["name"], sorted(REGISTRY))
    cls = REGISTRY[name]
    raw = data.get("settings", {})
    valid = cls.setting_names()
    ctx.keys("controller.settings", raw, valid)
    settings = {k: _setting(ctx, f"controller.settings.{k}", cls, k, v) for k, v in raw.items()}
    pfields = [f.name for f in dataclasses.fields(EHSSParams)]
    raw = data.get("design", {})
    ctx.keys("controller.design", raw, pfields)
    # The design model defaults to the plant's nominal constants (never a sampled scenario):
    # the paper plant's params, a valve-cylinder's reduction (docs/plants.md, "Design model").
    design = dataclasses.asdict(plant.design_params)
    design.update({k: ctx.number(f"controller.design.{k}", v) for k, v in raw.items()})
    design = ctx.build("controller.design", EHSSParams, design)
    try:
        controller = cls.from_settings(**settings, design=design)
    except (ValueError, TypeError) as exc:
        raise ctx.error("controller.settings", str(exc)) from None
    gt = cls.gains_type
    tune = data.get("tune")
    if not isinstance(tune, Mapping) or not tune:
        raise ctx.error("controller.tune", f"expected at least one [controller.tune.GAIN] table; "
                        f"{name} has gains {list(gt.NAMES)}")  # fmt: skip
    tuned = []
    tunable = controller.tunable_names()
    for g, spec in tune.items():
        key = f"controller.tune.{g}"
        if g not in tunable:
            close = difflib.get_close_matches(g, list(tunable), n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ctx.error(key, f"controller {name!r} has no gain {g!r}{hint} (gains and "
                            f"tunable settings: {', '.join(tunable)})")  # fmt: skip
        ctx.keys(key, spec, ("low", "high", "scale"))
        (blo, bhi), bscale, unit = type(controller).tunable_info(g)
        low = ctx.number(f"{key}.low", spec.get("low", blo), unit=unit)
        high = ctx.number(f"{key}.high", spec.get("high", bhi), unit=unit)
        if not low < high:
            raise ctx.error(
                key,
                f"expected low < high [{unit}], got low = {low!r}, "
                f"high = {high!r}" + (" (reversed)" if low > high else " (empty)"),
            )
        scale = ctx.choice(f"{key}.scale", spec.get("scale", bscale), ("linear", "log"))
        if scale == "log" and low <= 0:
            raise ctx.error(f"{key}.low", f"a log scale needs low > 0, got {low!r}")
        try:  # each end of the box must be a valid value for this controller
            j = tunable.index(g)
            for v in (low, high):
                vec = controller.tunable_vector()
                vec[j] = v
                controller.with_tunables(vec)
        except ValueError as exc:
            raise ctx.error(key, str(exc)) from None
        tuned.append(TunedGain(g, low, high, scale))
    return name, controller, tuple(tuned)


def _objective(ctx: _Ctx, data, references):
    from ..simulate import Integrator

    data = {} if data is None else data
    ofields = [f.name for f in dataclasses.fields(Objective)]
    ctx.keys("objective", data, (*ofields, "terms", "constraint", "integrator"))
    vals = {k: ctx.number(f"objective.{k}", data[k]) for k in ofields if k in data}
    objective = ctx.build("objective", Objective, vals)
    n = objective.t_final / objective.sample_dt
    if abs(n - round(n)) > 1e-9 * n:
        raise ctx.error("objective.sample_dt", f"must divide t_final = {objective.t_final} s, "
                        f"got {objective.sample_dt} s")  # fmt: skip
    raw = data.get("terms", {})
    ctx.keys("objective.terms", raw, tuple(TERMS))
    terms = {"obj": 1.0}
    terms.update({k: ctx.number(f"objective.terms.{k}", v, low=0) for k, v in raw.items()})
    terms = tuple((k, terms[k]) for k in TERMS if terms.get(k, 0.0) > 0)
    if not terms:
        raise ctx.error("objective.terms", "every weight is 0: nothing to minimise")
    cons = []
    items = data.get("constraint", [])
    if not isinstance(items, list):
        raise ctx.error("objective.constraint", "expected [[objective.constraint]] tables")
    for i, c in enumerate(items):
        key = f"objective.constraint[{i}]"
        ctx.keys(key, c, ("metric", "max", "mode", "weight"))
        if "metric" not in c or "max" not in c:
            raise ctx.error(key, "expected a metric and its max")
        metric = ctx.choice(f"{key}.metric", c["metric"], tuple(CONSTRAINT_METRICS))
        unit = CONSTRAINT_METRICS[metric][0]
        cons.append(Constraint(
            metric, ctx.number(f"{key}.max", c["max"], low=0, unit=unit),
            ctx.choice(f"{key}.mode", c.get("mode", "penalty"), ("penalty", "reject")),
            ctx.number(f"{key}.weight", c.get("weight", 1.0), low=0),
        ))  # fmt: skip
    used = {k for k, _ in terms} | {c.metric for c in cons}
    for m in ("overshoot", "settling_time"):
        if m in used:
            bad = [
                r.r
                for r in references
                if not r.is_step or float(r.signal(np.array([1.0]))[0][0]) == 0
            ]
            if bad:
                raise ctx.error("objective.constraint", f"{m} needs step references with a "
                                f"non-zero amplitude, got {bad}")  # fmt: skip
    raw = data.get("integrator", {})
    ctx.keys(
        "objective.integrator",
        raw,
        ("method", "rtol", "max_steps", "max_step_rate", "bdf_startup", "h_max", "atol_scale",
         "zoh_substeps"),
    )
    ivals = {}
    if "method" in raw:
        ivals["method"] = raw["method"]
    if "rtol" in raw:
        ivals["rtol"] = ctx.number("objective.integrator.rtol", raw["rtol"], low=0, strict=True)
    if "max_steps" in raw:
        ivals["max_steps"] = ctx.integer("objective.integrator.max_steps", raw["max_steps"], 1)
    if "max_step_rate" in raw:
        ivals["max_step_rate"] = ctx.number(
            "objective.integrator.max_step_rate", raw["max_step_rate"], low=0, strict=True
        )
    if "bdf_startup" in raw:
        ivals["bdf_startup"] = ctx.number(
            "objective.integrator.bdf_startup", raw["bdf_startup"], low=0, unit="s"
        )
    if "h_max" in raw:
        ivals["h_max"] = ctx.number(
            "objective.integrator.h_max", raw["h_max"], low=0, strict=True, unit="s"
        )
    if "zoh_substeps" in raw:
        ivals["zoh_substeps"] = ctx.integer("objective.integrator.zoh_substeps",
                                            raw["zoh_substeps"], 1)  # fmt: skip
    if "atol_scale" in raw:
        key = "objective.integrator.atol_scale"
        sc = raw["atol_scale"]
        if not isinstance(sc, list | tuple) or len(sc) != 3:
            raise ctx.error(key, f"expected a list of 3 magnitudes (xi1 [m], xi2 [m/s], xi3 "
                            f"[Pa]), e.g. [0.01, 0.1, 1e6], got {sc!r}")  # fmt: skip
        ivals["atol_scale"] = tuple(
            ctx.number(f"{key}[{i}]", v, low=0, strict=True, unit=unit)
            for i, (v, unit) in enumerate(zip(sc, ("m", "m/s", "Pa"), strict=True))
        )
    integrator = ctx.build("objective.integrator", Integrator, ivals)
    if integrator.method == "radau":
        raise ctx.error("objective.integrator.method", "radau cannot run batches; use sdirk, "
                        "bdf, rodas, rk4 or auto")  # fmt: skip
    return objective, terms, tuple(cons), integrator


def _optimizer(ctx: _Ctx, data) -> OptimizerSettings:
    data = {} if data is None else data
    names = [f.name for f in dataclasses.fields(OptimizerSettings)]
    ctx.keys("optimizer", data, names)
    d = OptimizerSettings()
    method = ctx.choice("optimizer.method", data.get("method", d.method), OPTIMIZERS)
    colony = ctx.integer("optimizer.colony", data.get("colony", d.colony), 4)
    if colony % 2:
        raise ctx.error("optimizer.colony", f"expected an even colony (2 x food sources), "
                        f"got {colony}")  # fmt: skip
    limit = data.get("limit", d.limit)
    if limit != "auto":
        limit = ctx.integer("optimizer.limit", limit, 1)
    opt = {}
    for k in ("max_cycles", "max_evals"):
        if k in data:
            opt[k] = ctx.integer(f"optimizer.{k}", data[k], 1 if k == "max_evals" else 0)
    max_cycles = opt.get("max_cycles", d.max_cycles if "max_evals" not in data
                         and "max_time" not in data else None)  # fmt: skip
    max_time = None
    if "max_time" in data:
        max_time = ctx.number("optimizer.max_time", data["max_time"], low=0, strict=True, unit="s")
    if method == "differential_evolution" and max_cycles is None and "max_evals" not in opt:
        raise ctx.error("optimizer", "differential_evolution needs max_cycles or max_evals "
                        "(its budget in evaluations)")  # fmt: skip
    seed = ctx.integer("optimizer.seed", data.get("seed", d.seed), 0)
    stream = ctx.integer("optimizer.stream", data.get("stream", d.stream), 0)
    updating = ctx.choice("optimizer.updating", data.get("updating", d.updating),
                          ("deferred", "immediate"))  # fmt: skip
    return OptimizerSettings(method, colony, limit, max_cycles, opt.get("max_evals"), max_time,
                             seed, stream, updating)  # fmt: skip


def problem_from_dict(data: Mapping, source: str = "<dict>") -> TuningProblem:
    """Validate a problem (the parsed TOML or resolved JSON) into a :class:`TuningProblem`.

    Raises
    ------
    ValueError
        One message ``source: key.path: expected ..., got ...``.
    """
    ctx = _Ctx(source)
    ctx.keys("", data, SECTIONS)
    plant, load_name = _plant(ctx, data.get("plant", {}), data.get("disturbance", {}))
    references = _references(ctx, data.get("references"))
    name, controller, tuned = _controller(ctx, data.get("controller"), plant)
    objective, terms, cons, integrator = _objective(ctx, data.get("objective"), references)
    uncertainty, oos_seed, oos_n = None, None, None
    if "uncertainty" in data:
        from ..uncertainty.spec import uncertainty_from_dict

        table = dict(data["uncertainty"]) if isinstance(data["uncertainty"], Mapping) else None
        if table is None:
            raise ctx.error("uncertainty", f"expected a table, got {data['uncertainty']!r}")
        oos = table.pop("out_of_sample", {})
        ctx.keys("uncertainty.out_of_sample", oos, ("seed", "n"))
        uncertainty = uncertainty_from_dict(table, plant, source=source)
        if uncertainty.sampler == "corners":
            oos_seed = oos_n = None
        else:
            oos_seed = ctx.integer("uncertainty.out_of_sample.seed",
                                   oos.get("seed", uncertainty.seed + 1), 0)  # fmt: skip
            if oos_seed == uncertainty.seed:
                raise ctx.error(
                    "uncertainty.out_of_sample.seed",
                    f"must differ from uncertainty.seed = {uncertainty.seed}, got {oos_seed}",
                )
            oos_n = ctx.integer("uncertainty.out_of_sample.n", oos.get("n", 4 * uncertainty.n), 1)
    optimizer = _optimizer(ctx, data.get("optimizer"))
    ex = data.get("execution", {})
    ctx.keys("execution", ex, ("workers", "scheduler"))
    workers = ex.get("workers", 1)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers == 0 or workers < -1:
        raise ctx.error("execution.workers", f"expected an integer >= 1 or -1 (all cores), "
                        f"got {workers!r}")  # fmt: skip
    scheduler = ex.get("scheduler")
    if scheduler is not None and not isinstance(scheduler, str):
        raise ctx.error("execution.scheduler", f"expected an address string such as "
                        f"'tcp://host:8786', got {scheduler!r}")  # fmt: skip
    if (workers != 1 or scheduler) and optimizer.updating != "deferred":
        raise ctx.error("optimizer.updating", "parallel evaluation (workers != 1 or a scheduler) "
                        "needs updating = 'deferred'")  # fmt: skip
    return TuningProblem(
        plant=plant, load_name=load_name, references=references, controller_name=name,
        controller=controller, tuned=tuned, objective=objective, terms=terms,
        constraints=cons, integrator=integrator, uncertainty=uncertainty, oos_seed=oos_seed,
        oos_n=oos_n, optimizer=optimizer, workers=workers, scheduler=scheduler, source=source,
    )  # fmt: skip


def read_problem_file(path) -> dict:
    """The raw table of a problem file (TOML, or strict JSON for ``.json``), or a ValueError
    naming the file: the one reader of problem files (scalar and Pareto problems)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the problem file: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text: {exc}") from None
    kind = "JSON" if path.suffix == ".json" else "TOML"
    try:
        return loads_strict(text) if kind == "JSON" else tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError and JSONDecodeError are ValueErrors
        raise ValueError(f"{path}: not valid {kind}: {exc}") from None


def load_problem(path) -> TuningProblem:
    """Read and validate a problem file: TOML, or the resolved ``.json`` of :func:`save_problem`."""
    return problem_from_dict(read_problem_file(path), source=str(Path(path)))


def save_problem(problem: TuningProblem, path) -> Path:
    """Write the resolved problem as strict JSON (atomic); :func:`load_problem` reads it back."""
    from ..io import write_json_atomic

    return write_json_atomic(Path(path), problem.to_dict())


EXAMPLE = """\
# A tuning problem for `ehss tune problem.toml --out DIR` (schema: docs/tuning.md).
# Every quantity is SI; the unit is beside each key. Only [controller] is required.

[plant]
# model = "paper"               # or "valve-cylinder": a real axis (docs/plants.md,
#                               # examples/industrial_axis_pid.toml)
load = "vibrator-ground"        # load model: "vibrator-ground" (MyEq85) or "nominal" spring
# current_limit = 10.0          # valve current limit [A]; absent = none

# [plant.spool]                 # the valve's spool (the paper neglects it, Assumption 3)
# bandwidth_hz = 100.0          # -90 deg frequency [Hz]
# damping = 0.7                 # [1]

[plant.params]                  # EHSSParams (Table 1); absent keys keep Table 1's values
mass = 70.0                     # m_t [kg]
bulk_modulus = 2.2e9            # B [Pa]
supply_pressure = 300e5         # P_s [Pa]

# [plant.load_coefficients]     # beta = theta^T [1, xi1^2, xi2^2, xi3^2], Delta f
# theta = [12500.0, 52500.0, 100.0, 1e-10]

[disturbance]
offset = 0.1                    # d [m/s]

[[references]]
r = "step:0.2"                  # step:A, sine:A, sum-of-sines:A [m]
weight = 1.0

[controller]
name = "adaptive-backstepping"  # any registered controller (ehss simulate --help)

[controller.settings]           # fixed settings and the gains not tuned
variant = "paper"

# [controller.design]           # the constants the law assumes; default: [plant.params]

[controller.tune.lam]           # one table per tuned gain
low = 9.0                       # [1]
high = 16.0
scale = "linear"

[controller.tune.gamma_a]
low = 1e-10
high = 1e-7
scale = "log"

[objective]
t_final = 20.0                  # [s]
sample_dt = 0.01                # sample period of Obj [s]
weight_error = 1.0              # Gamma1 [1/m^2]
weight_control = 1.0            # Gamma2 [1/A^2]

[objective.terms]               # cost of one run = sum weight * metric (defaults obj = 1)
obj = 1.0
# itae = 0.0                    # [1/(m s^2)]; also ise, iae, late_max_abs_e1, total_variation_u

# [[objective.constraint]]      # max_abs_u, peak_pressure_ratio, overshoot, settling_time...
# metric = "max_abs_u"
# max = 10.0                    # [A]
# mode = "reject"               # "penalty" adds weight * excess; "reject" scores +inf

[objective.integrator]
rtol = 1e-7
max_steps = 20000               # a candidate past this step budget is a recorded failure
max_step_rate = 20000.0         # [steps/s] after the start-up; above it: chattering, failed
# bdf_startup = 0.01            # [s] SDIRK's first 10 ms run by BDF (0: SDIRK from t = 0)
# h_max = 0.2                   # [s] the largest step (the experiments tune at 1.0 s on
                                # a step reference; keep 0.2 s where the plant varies in time)
# atol_scale = [0.01, 0.1, 1e6] # absolute tolerances / rtol: xi1 [m], xi2 [m/s], xi3 [Pa]
                                # (Table 2 tunes with 1e7 Pa for the pressure)

# [uncertainty]                 # robust tuning: scenarios of the true plant
# sampler = "lhs"
# n = 32
# seed = 1
# [uncertainty.aggregate]
# kind = "cvar"                 # nominal | mean | worst | cvar | mean+kstd
# alpha = 0.9
# [[uncertainty.parameter]]
# name = "params.mass"
# relative = 0.2

[optimizer]
method = "abc"                  # abc | differential_evolution (same evaluation budget)
colony = 50                     # 2 x food sources
max_cycles = 100
seed = 20160524
updating = "deferred"

[execution]
workers = 1                     # processes (-1 = all cores)
# scheduler = "tcp://host:8786" # Dask scheduler
"""
