"""The protocol every controller follows, and the gain-vector type ABC sees.

A controller is a frozen dataclass deriving from :class:`Controller` with

- ``name`` (registered CLI name), ``label`` (figure legend), ``sample_period`` (None or a
  zero-order-hold period [s]) and ``design`` (the :class:`~ehss.plant.EHSSParams` its law
  assumes; Table 1 by default, never the simulated plant's true constants);
- ``gains`` (a :class:`Gains`), ``gains_type`` and ``gain_slots`` (where each gain sits in
  the flat vector), so an optimizer only ever sees a vector (:meth:`Controller.with_gains`);
- ``n_states``, ``initial_state(plant)``, ``state_labels()`` and ``state_scale()``: its
  internal states (estimates, integrators), integrated together with the plant;
- ``_vector()``: the flat float64 vector its compiled law reads; entry 0 (the kind code) is
  filled in by :meth:`Controller.to_vector` from the registry;
- a module-level compiled ``law`` with the one signature of every law::

      u = law(t, y1, y2, y3, acc, z, cp, dp, r, r1, r2, r3, zdot)

  ``y1..y3`` [m, m/s, Pa] and ``acc`` [m/s^2] are the *measured* position, velocity, load
  pressure and acceleration (the true plant's, with sensor noise under a sample period),
  ``z`` the controller states, ``cp`` its vector, ``dp`` its design-model vector (layout of
  :meth:`ehss.plant.Plant.to_vector`), ``r..r3`` the reference and its derivatives; the
  rates of ``z`` go into ``zdot``; and optionally ``project(z, cp)`` that keeps ``z`` in its
  admissible set after a zero-order-hold update.

  A law must not allocate arrays (``np.empty``, array expressions, slice assignment): the
  registry's dispatch is compiled without numba's reference-counting runtime
  (:data:`ehss._jit.LEAF`, for speed: docs/numerics.md, "Cost"), and numba compiles
  the functions it calls the same way, whatever their own decorator says; one that
  allocates is refused at compile time ("NRT required but not enabled"). Indexing and
  views of ``z``, ``cp``, ``dp`` and ``zdot`` are fine. The package's laws say so
  themselves: ``numba.njit(**LEAF, error_model="numpy")``.

Adding a controller is one new module plus one line in :mod:`ehss.controllers.registry`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import astuple, dataclass
from typing import ClassVar

import numba as nb
import numpy as np

from .._jit import LEAF

__all__ = ["Gains", "Controller", "check_sample_period", "check_design", "clip_to_box"]


@nb.njit(**LEAF)
def clip_to_box(z, cp, lo_slot, hi_slot, n):
    """Clip z[0:n] into [cp[lo_slot + i], cp[hi_slot + i]]: the zero-order-hold analogue of
    a projection (a sampled update may step over a bound that the continuous law would
    stop at)."""
    for i in range(n):
        lo = cp[lo_slot + i]
        hi = cp[hi_slot + i]
        if z[i] < lo:
            z[i] = lo
        elif z[i] > hi:
            z[i] = hi


@dataclass(frozen=True)
class Gains:
    """Base of the tunable-gain dataclasses: NAMES, BOUNDS, SCALES and vector conversion.

    ``BOUNDS`` are the documented default search box of each gain, ``SCALES`` "linear" or
    "log" (how an optimizer should search it), ``UNITS`` the SI unit of each gain.
    """

    NAMES: ClassVar[tuple[str, ...]] = ()
    BOUNDS: ClassVar[tuple[tuple[float, float], ...]] = ()
    SCALES: ClassVar[tuple[str, ...]] = ()
    UNITS: ClassVar[tuple[str, ...]] = ()

    def to_vector(self) -> np.ndarray:
        return np.array(astuple(self), dtype=float)

    @classmethod
    def from_vector(cls, vector):
        vector = np.asarray(vector, dtype=float).ravel()
        if vector.shape != (len(cls.NAMES),):
            raise ValueError(
                f"{cls.__name__} vector must have {len(cls.NAMES)} entries {cls.NAMES}, "
                f"got shape {vector.shape}"
            )
        return cls(*(float(v) for v in vector))

    @classmethod
    def bounds(cls) -> list[tuple[float, float]]:
        return [tuple(b) for b in cls.BOUNDS]

    def as_dict(self) -> dict:
        return dict(zip(self.NAMES, (float(v) for v in self.to_vector()), strict=True))

    def _check_positive(self, allow_zero: tuple[str, ...] = ()) -> None:
        for name, unit in zip(self.NAMES, self.UNITS or ("",) * len(self.NAMES), strict=True):
            v = getattr(self, name)
            ok = math.isfinite(v) and (v >= 0 if name in allow_zero else v > 0)
            if not ok:
                bound = ">= 0" if name in allow_zero else "> 0"
                raise ValueError(
                    f"gains.{name} must be a finite number {bound} [{unit}], got {v!r}"
                )


class Controller:
    """Methods shared by every controller dataclass (see the module docstring)."""

    name: ClassVar[str] = ""
    title: ClassVar[str] = ""  # one line for --help and the report
    gains_type: ClassVar[type] = Gains
    gain_slots: ClassVar[tuple[int, ...]] = ()
    #: True if the continuous law switches discontinuously (no error-controlled method can
    #: step across it; ``Integrator(method="auto")`` then uses fixed-step RK4).
    discontinuous: ClassVar[bool] = False
    #: The error-controlled method ``Integrator(method="auto")`` runs for this loop:
    #: "sdirk" (L-stable, the safe default) or "bdf" where the loop was measured to suit it
    #: (well damped, no Hopf chattering: docs/numerics.md, "Integrators").
    auto_method: ClassVar[str] = "sdirk"
    #: Settings an optimizer may tune beside the gains: name -> (slot in the vector,
    #: default search bounds, scale "linear" | "log", unit).
    SETTING_SLOTS: ClassVar[dict[str, tuple[int, tuple[float, float], str, str]]] = {}

    @classmethod
    def tunable_names(cls) -> tuple[str, ...]:
        """The gains, then the tunable settings (``SETTING_SLOTS``)."""
        return tuple(cls.gains_type.NAMES) + tuple(cls.SETTING_SLOTS)

    @classmethod
    def slots_of(cls, names) -> tuple[int, ...]:
        """Vector slots of gains or tunable settings ``names``."""
        out = []
        for n in names:
            if n in cls.gains_type.NAMES:
                out.append(cls.gain_slots[cls.gains_type.NAMES.index(n)])
            elif n in cls.SETTING_SLOTS:
                out.append(cls.SETTING_SLOTS[n][0])
            else:
                raise ValueError(
                    f"controller {cls.name!r} has no gain or tunable setting {n!r}; tunable: "
                    f"{list(cls.tunable_names())}"
                )
        return tuple(out)

    @classmethod
    def tunable_info(cls, name: str) -> tuple[tuple[float, float], str, str]:
        """(default bounds, scale, unit) of a gain or tunable setting."""
        gt = cls.gains_type
        if name in gt.NAMES:
            i = gt.NAMES.index(name)
            return tuple(gt.BOUNDS[i]), gt.SCALES[i], (gt.UNITS[i] if gt.UNITS else "")
        if name in cls.SETTING_SLOTS:
            _, bounds, scale, unit = cls.SETTING_SLOTS[name]
            return tuple(bounds), scale, unit
        cls.slots_of([name])  # raises with the list of tunable names
        raise AssertionError

    def tunable_vector(self) -> np.ndarray:
        """Current values of :meth:`tunable_names`."""
        extra = [float(getattr(self, n)) for n in self.SETTING_SLOTS]
        return np.concatenate([self.gains.to_vector(), extra])

    def with_tunables(self, vector):
        """A copy with gains and tunable settings from ``vector`` (tunable_names order)."""
        v = np.asarray(vector, dtype=float).ravel()
        names = self.tunable_names()
        if v.shape != (len(names),):
            raise ValueError(f"vector must have {len(names)} entries {names}, got {v.shape}")
        ng = len(self.gains_type.NAMES)
        changes = {n: float(x) for n, x in zip(names[ng:], v[ng:], strict=True)}
        return dataclasses.replace(self.with_gains(v[:ng]), **changes)

    @property
    def n_states(self) -> int:
        return 0

    def initial_state(self, plant) -> np.ndarray:
        return np.zeros(0)

    def state_labels(self) -> tuple[str, ...]:
        return ()

    def state_scale(self) -> np.ndarray:
        """Typical magnitude of each internal state (absolute tolerance = rtol * scale)."""
        return np.ones(self.n_states)

    def with_gains(self, gains):
        """A copy with new gains (a ``gains_type`` or a vector in ``gains_type.NAMES`` order)."""
        if not isinstance(gains, self.gains_type):
            gains = self.gains_type.from_vector(gains)
        return dataclasses.replace(self, gains=gains)

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_settings(cls, **settings):
        """Build from flat settings: gain names (``gains_type.NAMES``) go into the gains,
        every other key is a field; ``design`` may be a dict of EHSSParams fields."""
        from ..plant import EHSSParams

        fields = {f.name for f in dataclasses.fields(cls)} - {"gains"}
        gain_names = cls.gains_type.NAMES
        unknown = sorted(set(settings) - fields - set(gain_names))
        if unknown:
            raise ValueError(
                f"controller {cls.name!r}: unknown setting(s) {unknown}; valid: "
                f"{sorted(gain_names) + sorted(fields)}"
            )
        gains = {k: settings.pop(k) for k in list(settings) if k in gain_names}
        base = cls().gains
        settings = dict(settings)
        if isinstance(settings.get("design"), dict):
            settings["design"] = EHSSParams(**settings["design"])
        return cls(gains=dataclasses.replace(base, **gains), **settings)

    @classmethod
    def setting_names(cls) -> tuple[str, ...]:
        """Every key :meth:`from_settings` accepts: the gains, then the other fields."""
        fields = [f.name for f in dataclasses.fields(cls) if f.name not in ("gains", "design")]
        return tuple(cls.gains_type.NAMES) + tuple(fields)

    def _vector(self) -> np.ndarray:
        raise NotImplementedError

    def to_vector(self) -> np.ndarray:
        """The flat vector of the compiled law; entry 0 is the registry's kind code."""
        from .registry import code_of

        v = self._vector()
        v[0] = code_of(type(self))
        return v

    def design_vector(self) -> np.ndarray:
        """The design model as a plant vector (only the EHSSParams slots are read)."""
        return _design_vector(self.design).copy()

    def settings(self) -> dict:
        """Every field but the gains, as plain values (for summaries and problem files)."""
        out = {}
        for f in dataclasses.fields(self):
            if f.name == "gains":
                continue
            v = getattr(self, f.name)
            out[f.name] = dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v
        return out


@functools.lru_cache(maxsize=64)
def _design_vector(design) -> np.ndarray:
    """The plant vector of a design model (an ``EHSSParams``, frozen and hashable), built
    once per distinct model: building and validating the Plant took 80 us of a
    ``simulate`` call's ~400 us of Python."""
    from ..plant import Plant

    return Plant(params=design).to_vector()


def check_sample_period(value) -> None:
    if value is None:
        return
    if isinstance(value, bool) or not (
        isinstance(value, int | float) and math.isfinite(value) and value > 0
    ):
        raise ValueError(
            f"sample_period must be None (continuous) or a finite period > 0 [s], got {value!r}"
        )


def check_design(value) -> None:
    from ..plant import EHSSParams

    if not isinstance(value, EHSSParams):
        raise ValueError(
            f"design must be an ehss.plant.EHSSParams (the model the law assumes), "
            f"got {type(value).__name__}"
        )
