"""Controllers: one protocol (:mod:`.base`), one registry (:mod:`.registry`).

Registered kinds (``ehss simulate --controller NAME``): see :data:`REGISTRY`.
"""

from __future__ import annotations

from .backstepping import (
    AdaptiveBackstepping,
    BacksteppingGains,
    FixedGainBackstepping,
    fixed_gain_backstepping,
)
from .base import Controller, Gains
from .registry import REGISTRY, control_law, controller_from_name, register
from .sliding_mode import SlidingMode, SlidingModeGains

__all__ = [
    "AdaptiveBackstepping",
    "BacksteppingGains",
    "FixedGainBackstepping",
    "fixed_gain_backstepping",
    "SlidingMode",
    "SlidingModeGains",
    "Controller",
    "Gains",
    "REGISTRY",
    "CONTROLLERS",
    "control_law",
    "controller_from_name",
    "register",
]


def __getattr__(name):
    # The names of the registered kinds, read at call time (a run-time register() shows up).
    if name == "CONTROLLERS":
        return tuple(REGISTRY)
    raise AttributeError(name)
