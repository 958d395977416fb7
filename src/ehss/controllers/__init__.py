"""Controllers: adaptive and fixed-gain backstepping, sliding mode (one protocol, see base)."""

from __future__ import annotations

import numba as nb

from ..references import reference_eval
from . import backstepping as _bs
from .backstepping import (
    AdaptiveBackstepping,
    BacksteppingGains,
    backstepping_law,
    fixed_gain_backstepping,
)
from .base import Gains
from .sliding_mode import SlidingMode, SlidingModeGains, sliding_mode_law

__all__ = [
    "AdaptiveBackstepping",
    "BacksteppingGains",
    "fixed_gain_backstepping",
    "SlidingMode",
    "SlidingModeGains",
    "Gains",
    "control_law",
    "CONTROLLERS",
    "controller_from_name",
]

CONTROLLERS = ("adaptive-backstepping", "backstepping", "sliding-mode")


def controller_from_name(name: str, **kw):
    """Build a controller from its CLI name with its documented defaults."""
    if name == "adaptive-backstepping":
        return AdaptiveBackstepping(**kw)
    if name == "backstepping":
        return fixed_gain_backstepping(**kw)
    if name == "sliding-mode":
        return SlidingMode(**kw)
    raise ValueError(f"controller must be one of {CONTROLLERS}, got {name!r}")


@nb.njit(cache=True)
def control_law(t, x, cp, pp, rp, zdot):
    """u [A] of the controller whose flat vector is ``cp``; internal rates into ``zdot``."""
    r, r1, r2, r3 = reference_eval(t, rp)
    code = int(cp[0])
    if code == _bs.CODE:
        return backstepping_law(t, x, cp, pp, r, r1, r2, r3, zdot)
    return sliding_mode_law(t, x, cp, pp, r, r1, r2, r3)
