"""Tuning: the optimizer adapter of a closed loop (and, with ``ehss tune``, problem files)."""

from .adapter import ClosedLoopObjective

__all__ = ["ClosedLoopObjective"]
