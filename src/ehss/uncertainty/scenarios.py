"""A scenario set: the sampled parameter values, fixed once, saved with the results.

The *same* set is applied to every controller compared (common random numbers): the
differences between controllers are then differences of the controllers, not of the draws.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io import dumps_strict, loads_strict, read_json_strict, to_jsonable, write_json_atomic
from .samplers import draw
from .space import ParameterSpace, apply

__all__ = ["ScenarioSet", "sample", "read_json", "FORMAT"]

FORMAT = "ehss.scenario-set/1"


@dataclass(frozen=True, eq=False)
class ScenarioSet:
    """Sampled values of the uncertain parameters.

    Attributes
    ----------
    names, units : tuple of str
        Parameter paths (``params.mass``, ``load.theta[0]``) and their SI units.
    values : ndarray, shape (n, k)
        Row i is scenario i [SI units of each column].
    nominal_values : ndarray, shape (k,)
        The nominal plant's values (NaN where unknown).
    sampler : str
        ``mc``, ``lhs``, ``sobol``, ``saltelli``, ``corners`` or ``nominal``.
    seed : int or None
        Seed of the draw (None for corners and the nominal set).
    spec : dict
        Everything needed to draw the set again (the space with absolute distributions, the
        sampler, n, the seed); JSON-able.
    labels : tuple of str
        Scenario names (corners), empty otherwise.
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    values: np.ndarray
    nominal_values: np.ndarray
    sampler: str
    seed: int | None
    spec: dict = field(default_factory=dict)
    labels: tuple[str, ...] = ()

    def __post_init__(self):
        values = np.array(self.values, dtype=float, ndmin=2)
        names, units = tuple(self.names), tuple(self.units)
        if values.ndim != 2 or values.shape[1] != len(names) or len(units) != len(names):
            raise ValueError(
                f"ScenarioSet.values must have shape (n, {len(names)}) with one unit per name, "
                f"got {values.shape} and {len(units)} units"
            )
        if values.shape[0] < 1:
            raise ValueError("ScenarioSet needs at least one scenario")
        if not np.isfinite(values).all():
            i, j = np.argwhere(~np.isfinite(values))[0]
            raise ValueError(
                f"ScenarioSet.values[{i}] has a non-finite {names[j]} [{units[j]}]: {values[i, j]}"
            )
        nominal = np.array(self.nominal_values, dtype=float).reshape(len(names))
        labels = tuple(self.labels)
        if labels and len(labels) != values.shape[0]:
            raise ValueError(f"ScenarioSet.labels must be empty or {values.shape[0]} names")
        # Normalised through JSON once, so a saved and reloaded set compares equal.
        spec = loads_strict(dumps_strict(dict(self.spec), indent=None))
        object.__setattr__(self, "spec", spec)
        values.setflags(write=False)
        nominal.setflags(write=False)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "nominal_values", nominal)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "units", units)
        object.__setattr__(self, "labels", labels)

    # -- access --------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.values.shape[0]

    @property
    def n_parameters(self) -> int:
        return len(self.names)

    def scenario(self, i: int) -> dict[str, float]:
        """Scenario ``i`` as path -> value [SI]."""
        return {n: float(v) for n, v in zip(self.names, self.values[i], strict=True)}

    def plant(self, plant, i: int):
        """``plant`` with scenario ``i`` applied (see :func:`ehss.uncertainty.apply`)."""
        try:
            return apply(plant, self.scenario(i))
        except ValueError as exc:
            raise ValueError(f"scenario {i}: {exc}") from None

    def plants(self, plant) -> list:
        """One plant per scenario, in order; the controller is never touched."""
        return [self.plant(plant, i) for i in range(len(self))]

    # -- derived sets --------------------------------------------------------------------
    def nominal(self) -> ScenarioSet:
        """The zero-width set: one scenario at the nominal values."""
        if np.isnan(self.nominal_values).any():
            raise ValueError("this scenario set does not know its nominal values")
        return ScenarioSet(
            names=self.names, units=self.units, values=self.nominal_values[None, :],
            nominal_values=self.nominal_values, sampler="nominal", seed=None,
            spec={"parameters": self.spec.get("parameters", []), "sampler": "nominal"},
            labels=("nominal",),
        )  # fmt: skip

    def fresh(self, seed: int, n: int | None = None) -> ScenarioSet:
        """A new draw from the same space and sampler with another ``seed`` (out of sample).

        ``n`` defaults to this set's n (the base size for saltelli).
        """
        if self.sampler not in ("mc", "lhs", "sobol", "saltelli"):
            raise ValueError(
                f"fresh() needs a random sampler (mc, lhs, sobol, saltelli); this set is "
                f"{self.sampler!r}, which has no random draw"
            )
        if seed == self.seed:
            raise ValueError(f"fresh() needs a seed other than this set's ({seed!r})")
        space = ParameterSpace.from_dict(self.spec["parameters"])
        return sample(space, self.sampler, self.spec["n"] if n is None else n, seed)

    def is_disjoint(self, other: ScenarioSet) -> bool:
        """True when no scenario (row) of ``other`` equals one of this set exactly."""
        if other.names != self.names:
            raise ValueError(
                f"scenario sets over different parameters: {self.names} vs {other.names}"
            )
        mine = {row.tobytes() for row in self.values}
        return not any(row.tobytes() in mine for row in other.values)

    # -- comparison and files ------------------------------------------------------------
    def __eq__(self, other) -> bool:
        if not isinstance(other, ScenarioSet):
            return NotImplemented
        return (
            self.names == other.names
            and self.units == other.units
            and np.array_equal(self.values, other.values)
            and np.array_equal(self.nominal_values, other.nominal_values, equal_nan=True)
            and self.sampler == other.sampler
            and self.seed == other.seed
            and self.spec == other.spec
            and self.labels == other.labels
        )

    __hash__ = None

    def to_dict(self, results: Mapping | None = None) -> dict:
        """JSON-able dict; ``results`` maps a column name to one value per scenario."""
        d = {
            "format": FORMAT,
            "names": list(self.names),
            "units": list(self.units),
            "sampler": self.sampler,
            "seed": self.seed,
            "nominal": to_jsonable(self.nominal_values),
            "labels": list(self.labels),
            "spec": to_jsonable(self.spec),
            "values": self.values.tolist(),
        }
        if results is not None:
            d["results"] = self._results_columns(results, json_ready=True)
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> ScenarioSet:
        if d.get("format") != FORMAT:
            raise ValueError(
                f"not a scenario set: format must be {FORMAT!r}, got {d.get('format')!r}"
            )
        nominal = [math.nan if v is None else v for v in d["nominal"]]
        return cls(
            names=tuple(d["names"]), units=tuple(d["units"]), values=np.array(d["values"]),
            nominal_values=np.array(nominal, dtype=float), sampler=d["sampler"],
            seed=d["seed"], spec=d["spec"], labels=tuple(d.get("labels", ())),
        )  # fmt: skip

    def _results_columns(self, results: Mapping, json_ready: bool) -> dict:
        out = {}
        for name, col in results.items():
            col = list(np.asarray(col).tolist()) if isinstance(col, np.ndarray) else list(col)
            if len(col) != len(self):
                raise ValueError(
                    f"results[{name!r}] has {len(col)} entries, the set has {len(self)} scenarios"
                )
            out[str(name)] = to_jsonable(col) if json_ready else col
        return out

    def save(self, path, results: Mapping | None = None) -> Path:
        """Strict JSON (no NaN/Infinity: a non-finite result is null) with optional results."""
        return write_json_atomic(path, self.to_dict(results), indent=1)

    @classmethod
    def load(cls, path) -> ScenarioSet:
        return read_json(path)[0]

    def to_csv(self, path, results: Mapping | None = None) -> Path:
        """CSV, header ``scenario,label,<path [unit]>...,<result columns>``; failures empty."""
        path = Path(path)
        cols = self._results_columns(results or {}, json_ready=True)
        header = [
            "scenario",
            "label",
            *(f"{n} [{u}]" for n, u in zip(self.names, self.units, strict=True)),
            *cols,
        ]
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for i in range(len(self)):
                row = [i, self.labels[i] if self.labels else ""]
                row += [repr(float(v)) for v in self.values[i]]
                row += ["" if c[i] is None else (repr(c[i]) if isinstance(c[i], float) else c[i])
                        for c in cols.values()]  # fmt: skip
                w.writerow(row)
        return path


def sample(space: ParameterSpace, sampler: str = "lhs", n: int = 256,
           seed: int | None = None, *, corners=None) -> ScenarioSet:  # fmt: skip
    """Draw a scenario set from ``space`` (:func:`ehss.uncertainty.samplers.draw`: the
    samplers, ``n`` and ``seed``, and the ``corners`` of ``sampler="corners"``)."""
    values, labels, spec, seed = draw(space, sampler, n, seed, corners=corners)
    return ScenarioSet(
        names=space.names, units=space.units, values=values, nominal_values=space.nominal,
        sampler=sampler, seed=seed, spec=spec, labels=labels,
    )  # fmt: skip


def read_json(path) -> tuple[ScenarioSet, dict]:
    """(scenario set, results) from a file written by :meth:`ScenarioSet.save`.

    A null result (a failed run's metric) is read back as NaN, which the statistics of
    :mod:`ehss.uncertainty.stats` count as a failure, as they do +inf.
    """
    d = read_json_strict(path, what="a scenario set")
    s = ScenarioSet.from_dict(d)
    results = {}
    for name, col in d.get("results", {}).items():
        if all(v is None or isinstance(v, int | float) and not isinstance(v, bool) for v in col):
            results[name] = np.array([math.nan if v is None else v for v in col], dtype=float)
        else:
            results[name] = list(col)
    return s, results
