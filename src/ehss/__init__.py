"""ehss: simulate, control and tune electro-hydraulic servo systems.

Implements the system of Ayinde & El-Ferik, "Artificial Bee Colony-based Adaptive
Position Control of Electrohydraulic Servo Systems with Parameter Uncertainty", as
resolved in ``docs/interpretations.md``. All quantities are SI.
"""

__version__ = "0.1.0"

from ._numba_cache import ensure_consistent as _ensure_cache

_ensure_cache()
