"""The small protocol every controller follows, and the gain-vector type ABC sees.

A controller is a frozen dataclass with

- ``name`` (CLI name), ``label`` (figure legend), ``sample_period`` (None or a ZOH period [s]);
- ``n_states`` and ``initial_state(plant)``: its internal states (adaptive estimates), which
  the simulator integrates together with the plant;
- ``to_vector()``: the flat float64 vector its compiled law reads (first entry: kind code);
- ``gains`` (a :class:`Gains`), ``gain_slots`` (where each gain sits in that vector) and
  ``with_gains(vector)``, so an optimizer only ever sees a vector.

The compiled law of every kind is reached through :func:`ehss.controllers.control_law`.
"""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass
from typing import ClassVar

import numpy as np

__all__ = ["Gains", "check_sample_period"]


@dataclass(frozen=True)
class Gains:
    """Base of the tunable-gain dataclasses: NAMES, BOUNDS, SCALES and vector conversion."""

    NAMES: ClassVar[tuple[str, ...]] = ()
    BOUNDS: ClassVar[tuple[tuple[float, float], ...]] = ()
    SCALES: ClassVar[tuple[str, ...]] = ()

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


def check_sample_period(value) -> None:
    if value is None:
        return
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(
            f"sample_period must be None (continuous) or a finite period > 0 [s], got {value!r}"
        )
