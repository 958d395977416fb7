"""Optimizers used to tune the controllers (Karaboga's Artificial Bee Colony).

See ``docs/optimizer.md`` for the algorithm, the canonical and deferred control flows, the
evaluation back-ends and checkpoints.
"""

from ._backends import DaskMap, ProcessPoolMap, SafeObjective, SerialMap, make_map
from .bee_colony import BeeColonySolver, bee_colony

__all__ = [
    "bee_colony",
    "BeeColonySolver",
    "SerialMap",
    "ProcessPoolMap",
    "DaskMap",
    "SafeObjective",
    "make_map",
]
