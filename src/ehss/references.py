"""Reference trajectories r(t) with derivatives r', r'', r''' (docs/interpretations.md, section 2).

Every reference of the paper is a constant plus a sum of sinusoids,

    r(t) = offset + sum_i a_i sin(w_i t + phi_i)          [m]

so one compiled formula serves them all: a step of height A is ``offset = A`` (constant
from t = 0, so e1(0) = -A), ``0.05 sin t`` is one term, and the sum of sines three terms.

Adding a reference
------------------
A new trajectory of this family is one call: ``SineSum(offset, ((a, w, phase), ...))``.
A new family (a ramp, a spline) needs a branch in :func:`reference_eval` and a kind code;
register a parser in :data:`REFERENCE_KINDS` so the CLI's ``--reference name:A`` knows it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ._jit import LEAF

__all__ = ["SineSum", "step", "sine", "sum_of_sines", "parse_reference", "REFERENCE_KINDS"]

MAX_TERMS = 8
N_REF = 2 + 3 * MAX_TERMS  # [offset, n_terms, (a, w, phase) * MAX_TERMS]


@dataclass(frozen=True)
class SineSum:
    """r(t) = offset + sum a sin(w t + phase); offset and a in m, w in rad/s, phase in rad."""

    offset: float = 0.0
    terms: tuple[tuple[float, float, float], ...] = ()
    label: str = ""

    def __post_init__(self):
        if not math.isfinite(self.offset):
            raise ValueError(f"SineSum.offset must be finite [m], got {self.offset!r}")
        terms = tuple(tuple(float(v) for v in term) for term in self.terms)
        if len(terms) > MAX_TERMS:
            raise ValueError(f"SineSum.terms has at most {MAX_TERMS} terms, got {len(terms)}")
        for i, term in enumerate(terms):
            if len(term) != 3 or not all(math.isfinite(v) for v in term):
                raise ValueError(
                    f"SineSum.terms[{i}] must be (amplitude [m], omega [rad/s], phase [rad]), "
                    f"got {term!r}"
                )
        object.__setattr__(self, "terms", terms)

    def to_vector(self) -> np.ndarray:
        v = np.zeros(N_REF)
        v[0] = self.offset
        v[1] = len(self.terms)
        for i, (a, w, ph) in enumerate(self.terms):
            v[2 + 3 * i : 5 + 3 * i] = a, w, ph
        return v

    def __call__(self, t):
        """(r, r', r'', r''') at time(s) t [s]; arrays broadcast."""
        t = np.asarray(t, dtype=float)
        r = np.full_like(t, self.offset)
        r1, r2, r3 = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
        for a, w, ph in self.terms:
            s, c = np.sin(w * t + ph), np.cos(w * t + ph)
            r = r + a * s
            r1 = r1 + a * w * c
            r2 = r2 - a * w * w * s
            r3 = r3 - a * w**3 * c
        return r, r1, r2, r3

    @property
    def peak(self) -> float:
        """An upper bound of |r(t)| [m]."""
        return abs(self.offset) + sum(abs(a) for a, _, _ in self.terms)


def step(amplitude: float = 0.2) -> SineSum:
    """r(t) = amplitude [m] for t >= 0."""
    return SineSum(offset=float(amplitude), label=f"step {amplitude:g} m")


def sine(amplitude: float = 0.05, omega: float = 1.0) -> SineSum:
    """r(t) = amplitude sin(omega t)."""
    return SineSum(terms=((amplitude, omega, 0.0),), label=f"{amplitude:g} sin({omega:g} t) m")


def sum_of_sines(amplitude: float = 0.05, omegas=(1.0, 2.0, 3.0)) -> SineSum:
    """r(t) = amplitude (sin t + sin 2t + sin 3t) by default (paper Fig. 9)."""
    w = ", ".join(f"{o:g}" for o in omegas)
    return SineSum(
        terms=tuple((amplitude, o, 0.0) for o in omegas),
        label=f"{amplitude:g} sum sin(w t), w = {w} rad/s",
    )


REFERENCE_KINDS = {"step": step, "sine": sine, "sum-of-sines": sum_of_sines}


def parse_reference(text: str) -> SineSum:
    """Parse ``kind:A`` (A in m), e.g. ``step:0.2``, ``sine:0.05``, ``sum-of-sines:0.05``."""
    kind, _, amp = text.partition(":")
    if kind not in REFERENCE_KINDS:
        raise ValueError(
            f"reference kind must be one of {sorted(REFERENCE_KINDS)}, got {kind!r} "
            f"(write it as kind:A, e.g. step:0.2)"
        )
    if amp == "":
        return REFERENCE_KINDS[kind]()
    try:
        value = float(amp)
    except ValueError:
        raise ValueError(f"reference amplitude must be a number in m, got {amp!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"reference amplitude must be finite [m], got {amp!r}")
    return REFERENCE_KINDS[kind](value)


@nb.njit(**LEAF, inline="always")
def reference_eval(t, rp):
    """(r, r', r'', r''') at t [s] from the flat vector of :meth:`SineSum.to_vector`."""
    r = rp[0]
    r1 = 0.0
    r2 = 0.0
    r3 = 0.0
    for i in range(int(rp[1])):
        a = rp[2 + 3 * i]
        w = rp[3 + 3 * i]
        arg = w * t + rp[4 + 3 * i]
        s = math.sin(arg)
        c = math.cos(arg)
        r += a * s
        r1 += a * w * c
        r2 -= a * w * w * s
        r3 -= a * w * w * w * c
    return r, r1, r2, r3
