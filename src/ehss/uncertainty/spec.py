"""The ``[uncertainty]`` table of a TOML file: parameters, distributions, sampler, aggregate.

The schema (units SI, see docs/uncertainty.md)::

    [uncertainty]
    sampler = "lhs"        # mc | lhs | sobol | saltelli | corners
    n = 256                # scenarios (saltelli: base size, n (k + 2) rows; corners: unused)
    seed = 20160524        # integer >= 0, required for the random samplers
    corners = "all"        # corners only: "all", or a list of "all-low" / "all-high" /
                           # "nominal" / inline tables {"params.mass" = "high", ...}

    [uncertainty.aggregate]  # optional: how a robust tuning reduces the scenarios
    kind = "cvar"            # nominal | mean | worst | cvar | mean+kstd
    alpha = 0.9              # cvar only, in [0, 1)
    k = 1.0                  # mean+kstd only, >= 0

    [[uncertainty.parameter]]
    name = "params.mass"     # a dotted path into the plant (see ehss.uncertainty.space)
    distribution = "uniform" # uniform (default) | truncated-normal | log-uniform | discrete
    relative = 0.2           # +-20 % of the nominal, or absolute low = ..., high = ...
    unit = "kg"              # optional; checked against the field's unit

The same table, embedded in a tuning problem file, is read by :func:`uncertainty_from_dict`.
Relative widths are resolved against the *nominal plant* passed in (the true plant's nominal,
never a controller's design model); :meth:`UncertaintySpec.to_dict` writes the resolved
(absolute) form, which reads back to the same spec.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from .samplers import NAMED_CORNERS, SAMPLERS
from .scenarios import ScenarioSet, sample
from .space import (
    DISTRIBUTIONS,
    Discrete,
    Distribution,
    LogUniform,
    ParameterSpace,
    TruncatedNormal,
    Uniform,
    check_path,
    get_value,
    relative_uniform,
    unit_of,
)
from .stats import AGGREGATES, Aggregate

__all__ = ["UncertaintySpec", "load_uncertainty", "uncertainty_from_dict", "TOP_KEYS"]

TOP_KEYS = ("sampler", "n", "seed", "corners", "aggregate", "parameter")
AGGREGATE_KEYS = ("kind", "alpha", "k")
PARAMETER_KEYS = {
    "uniform": ("name", "distribution", "unit", "relative", "low", "high"),
    "log-uniform": ("name", "distribution", "unit", "relative", "factor", "low", "high"),
    "truncated-normal": (
        "name",
        "distribution",
        "unit",
        "mean",
        "std",
        "relative_std",
        "relative",
        "low",
        "high",
    ),  # fmt: skip
    "discrete": ("name", "distribution", "unit", "values", "weights"),
}
RANDOM_SAMPLERS = ("mc", "lhs", "sobol", "saltelli")


class _Ctx:
    """Where a value came from, for messages: ``file: key.path``."""

    def __init__(self, source: str):
        self.source = source

    def error(self, key: str, msg: str) -> ValueError:
        return ValueError(f"{self.source}: {key}: {msg}")

    def unknown(self, key: str, name: str, valid) -> ValueError:
        close = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        return self.error(
            f"{key}.{name}" if key else name,
            f"unknown key{hint} (valid: {', '.join(valid)})",
        )

    def number(self, key: str, value, what: str = "a number") -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"expected {what}, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise self.error(key, f"expected a finite number, got {value!r}")
        return float(value)

    def integer(self, key: str, value, low: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise self.error(key, f"expected an integer >= {low}, got {value!r}")
        return int(value)


@dataclass(frozen=True)
class UncertaintySpec:
    """A resolved uncertainty spec: a validated space and how to sample it.

    ``n`` and ``seed`` can be overridden with :func:`dataclasses.replace` (for a CLI's
    ``--n``/``--seed``); the fields are validated again there.
    """

    space: ParameterSpace
    sampler: str = "lhs"
    n: int = 256
    seed: int | None = None
    corners: object = None
    aggregate: Aggregate | None = None
    source: str = field(default="<dict>", compare=False)

    def __post_init__(self):
        ctx = _Ctx(self.source)
        if self.sampler not in SAMPLERS:
            raise ctx.error(
                "uncertainty.sampler", f"expected one of {SAMPLERS}, got {self.sampler!r}"
            )
        if self.sampler != "corners":
            ctx.integer("uncertainty.n", self.n, 1)
            if self.seed is None:
                raise ctx.error(
                    "uncertainty.seed",
                    f"required for the {self.sampler} sampler (an integer >= 0), so the same "
                    "scenarios can be drawn again",
                )
            ctx.integer("uncertainty.seed", self.seed, 0)
            if self.corners is not None:
                raise ctx.error("uncertainty.corners", "only used with sampler = 'corners'")

    def sample(self) -> ScenarioSet:
        """The scenario set this spec describes (same spec, same set)."""
        try:
            return sample(self.space, self.sampler, self.n, self.seed, corners=self.corners)
        except ValueError as exc:
            raise ValueError(f"{self.source}: uncertainty: {exc}") from None

    def to_dict(self) -> dict:
        """The resolved table (absolute distributions), readable by uncertainty_from_dict."""
        d: dict = {"sampler": self.sampler}
        if self.sampler == "corners":
            d["corners"] = "all" if self.corners is None else self.corners
        else:
            d["n"], d["seed"] = self.n, self.seed
        if self.aggregate is not None:
            d["aggregate"] = self.aggregate.to_dict()
        params = []
        for p in self.space.parameters:
            pd = p.to_dict()
            pd.pop("nominal")
            params.append(pd)
        d["parameter"] = params
        return d


def _distribution(ctx: _Ctx, key: str, item: Mapping, plant) -> Distribution:
    name = item["name"]
    kind = item.get("distribution", "uniform")
    if kind not in DISTRIBUTIONS:
        raise ctx.error(
            f"{key}.distribution", f"expected one of {tuple(DISTRIBUTIONS)}, got {kind!r}"
        )
    for k in item:
        if k not in PARAMETER_KEYS[kind]:
            raise ctx.unknown(key, k, PARAMETER_KEYS[kind])
    nominal, unit = get_value(plant, name), unit_of(plant, name)
    if "unit" in item and item["unit"] != unit:
        raise ctx.error(
            f"{key}.unit", f"{name} is in {unit!r} (SI), the file says {item['unit']!r}"
        )
    num = {k: ctx.number(f"{key}.{k}", v) for k, v in item.items() if k in (
        "relative", "low", "high", "mean", "std", "relative_std", "factor")}  # fmt: skip
    has_abs = "low" in num or "high" in num
    if has_abs and not ("low" in num and "high" in num):
        raise ctx.error(key, f"{name} [{unit}]: give both low and high, or neither")
    if has_abs and num["low"] > num["high"]:
        raise ctx.error(
            key, f"{name} [{unit}]: bounds reversed, low = {num['low']!r} > high = {num['high']!r}"
        )
    try:
        if kind == "discrete":
            if "values" not in item or not isinstance(item["values"], list):
                raise ctx.error(f"{key}.values", f"{name}: expected a list of numbers")
            values = [ctx.number(f"{key}.values[{i}]", v) for i, v in enumerate(item["values"])]
            weights = [ctx.number(f"{key}.weights[{i}]", v)
                       for i, v in enumerate(item.get("weights", []))]  # fmt: skip
            return Discrete(tuple(values), tuple(weights))
        if kind == "uniform":
            if ("relative" in num) == has_abs:
                raise ctx.error(key, f"{name} [{unit}]: give either relative or low/high")
            if has_abs:
                return Uniform(num["low"], num["high"])
            return relative_uniform(plant, name, num["relative"])
        if kind == "log-uniform":
            given = [k for k in ("relative", "factor") if k in num] + (
                ["low/high"] if has_abs else []
            )
            if len(given) != 1:
                raise ctx.error(key, f"{name} [{unit}]: give one of relative, factor or low/high")
            if "factor" in num:
                f = num["factor"]
                if f < 1:
                    raise ctx.error(f"{key}.factor", f"{name}: expected a factor >= 1, got {f!r}")
                lo, hi = (nominal / f, nominal * f) if nominal > 0 else (None, None)
            elif "relative" in num:
                u = relative_uniform(plant, name, num["relative"])
                lo, hi = u.low, u.high
            else:
                lo, hi = num["low"], num["high"]
            if lo is None or lo <= 0:
                raise ctx.error(
                    key, f"{name} [{unit}]: a log-uniform range must stay > 0, got low = {lo!r} "
                    f"(nominal {nominal!r})"
                )  # fmt: skip
            return LogUniform(lo, hi)
        # truncated-normal
        mean = num.get("mean", nominal)
        if ("std" in num) == ("relative_std" in num):
            raise ctx.error(key, f"{name} [{unit}]: give either std or relative_std")
        std = num["std"] if "std" in num else num["relative_std"] * abs(mean)
        if std < 0:
            raise ctx.error(key, f"{name} [{unit}]: std must be >= 0, got {std!r}")
        if "relative" in num and has_abs:
            raise ctx.error(key, f"{name} [{unit}]: give relative or low/high, not both")
        if "relative" in num:
            u = relative_uniform(plant, name, num["relative"])
            lo, hi = u.low, u.high
        elif has_abs:
            lo, hi = num["low"], num["high"]
        else:
            lo, hi = mean - 3 * std, mean + 3 * std
        return TruncatedNormal(mean, std, lo, hi)
    except ValueError as exc:
        if str(exc).startswith(ctx.source):
            raise
        if str(exc).startswith(name):
            raise ctx.error(key, str(exc)) from None
        raise ctx.error(key, f"{name} [{unit}]: {exc}") from None


def uncertainty_from_dict(
    table: Mapping, plant, source: str = "<dict>", prefix: str = "uncertainty"
) -> UncertaintySpec:
    """Validate an ``[uncertainty]`` table against the nominal ``plant``.

    Parameters
    ----------
    table : mapping
        The table's contents (what ``tomllib`` gives for ``[uncertainty]``).
    plant : ehss.plant.Plant
        The nominal true plant: relative widths are resolved against it, paths and physical
        ranges are checked on it.
    source, prefix : str
        File name and key path used in error messages.

    Raises
    ------
    ValueError
        One message naming the file, the key path, what was expected and what was found.
    """
    ctx = _Ctx(source)
    if not isinstance(table, Mapping):
        raise ctx.error(prefix, f"expected a table, got {type(table).__name__}")
    for k in table:
        if k not in TOP_KEYS:
            raise ctx.unknown(prefix, k, TOP_KEYS)
    sampler = table.get("sampler", "lhs")
    if sampler not in SAMPLERS:
        raise ctx.error(f"{prefix}.sampler", f"expected one of {SAMPLERS}, got {sampler!r}")
    items = table.get("parameter")
    if not isinstance(items, list) or not items:
        raise ctx.error(
            f"{prefix}.parameter",
            "expected at least one [[uncertainty.parameter]] table with a name",
        )
    dists: dict[str, Distribution] = {}
    for i, item in enumerate(items):
        key = f"{prefix}.parameter[{i}]"
        if not isinstance(item, Mapping) or not isinstance(item.get("name"), str):
            raise ctx.error(key, "expected a table with a string 'name' (e.g. 'params.mass')")
        name = item["name"]
        try:
            check_path(plant, name)
        except ValueError as exc:
            raise ctx.error(f"{key}.name", str(exc)) from None
        if name in dists:
            raise ctx.error(f"{key}.name", f"{name!r} is given twice")
        dists[name] = _distribution(ctx, key, item, plant)
        try:  # the physical range of this one parameter, named by its index
            ParameterSpace.for_plant(plant, {name: dists[name]})
        except ValueError as exc:
            raise ctx.error(key, str(exc)) from None
    try:
        space = ParameterSpace.for_plant(plant, dists)
    except ValueError as exc:
        raise ctx.error(f"{prefix}.parameter", str(exc)) from None
    aggregate = None
    if "aggregate" in table:
        agg = table["aggregate"]
        if not isinstance(agg, Mapping):
            raise ctx.error(f"{prefix}.aggregate", f"expected a table, got {agg!r}")
        for k in agg:
            if k not in AGGREGATE_KEYS:
                raise ctx.unknown(f"{prefix}.aggregate", k, AGGREGATE_KEYS)
        kind = agg.get("kind", "mean")
        if kind not in AGGREGATES:
            raise ctx.error(
                f"{prefix}.aggregate.kind", f"expected one of {AGGREGATES}, got {kind!r}"
            )
        alpha = ctx.number(f"{prefix}.aggregate.alpha", agg.get("alpha", 0.9))
        k = ctx.number(f"{prefix}.aggregate.k", agg.get("k", 1.0))
        if not 0 <= alpha < 1:
            raise ctx.error(
                f"{prefix}.aggregate.alpha", f"expected a number in [0, 1), got {alpha!r}"
            )
        if k < 0:
            raise ctx.error(f"{prefix}.aggregate.k", f"expected a number >= 0, got {k!r}")
        aggregate = Aggregate(kind, alpha, k)
    corners = table.get("corners")
    if sampler == "corners" and corners is not None:
        ok = corners == "all" or (
            isinstance(corners, list)
            and corners
            and all(c in NAMED_CORNERS or isinstance(c, Mapping) for c in corners)
        )
        if not ok:
            raise ctx.error(
                f"{prefix}.corners",
                f"expected 'all' or a list of {NAMED_CORNERS} and tables, got {corners!r}",
            )
    n = table.get("n", 256)
    seed = table.get("seed")
    if sampler in RANDOM_SAMPLERS:
        n = ctx.integer(f"{prefix}.n", n, 1)
    elif "n" in table or "seed" in table:
        raise ctx.error(prefix, "n and seed are not used by the corners sampler; remove them")
    spec = UncertaintySpec(space, sampler, n, seed, corners, aggregate, source)
    if sampler != "corners":
        try:  # power-of-2 and similar sampler checks, before anything runs
            from .samplers import _check_n

            _check_n(n, sampler)
        except ValueError as exc:
            raise ctx.error(f"{prefix}.n", str(exc)) from None
    else:
        spec.sample()  # named corner errors now, not later
    return spec


def load_uncertainty(path, plant) -> UncertaintySpec:
    """Read a TOML file whose ``[uncertainty]`` table follows the schema above."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the uncertainty spec: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:  # a binary file: name it, not only the codec
        raise ValueError(f"{path}: cannot read the uncertainty spec: not UTF-8 text "
                         f"({exc.reason} at byte {exc.start})") from None  # fmt: skip
    for k in data:
        if k != "uncertainty":
            close = difflib.get_close_matches(k, ["uncertainty"], n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"{path}: {k}: unknown top-level table{hint} (valid: uncertainty)")
    if "uncertainty" not in data:
        raise ValueError(f"{path}: missing the [uncertainty] table")
    return uncertainty_from_dict(data["uncertainty"], plant, source=str(path))
