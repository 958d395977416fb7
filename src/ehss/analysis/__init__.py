"""Engineer's tools around the model: linearisation, frequency response, identification.

- :mod:`.linearize`: analytic Jacobians of MyEq4, python-control ``StateSpace`` and transfer
  function, Merritt's hydraulic natural frequency and damping, the plant as a
  ``NonlinearIOSystem`` (python-control is the optional extra ``ehss[control]``).
- :mod:`.frequency`: stepped-sine frequency response of the nonlinear closed loop, -3 dB
  bandwidth, phase lag, and the linear PID loop beside it.
- :mod:`.identify`: fit plant parameters to a measured record (ABC, then least squares) with
  Jacobian confidence intervals.
"""

from .linearize import (
    Linearization,
    OperatingPoint,
    equilibrium,
    hydraulic_damping,
    hydraulic_natural_frequency,
    jacobians,
    linearize,
    plant_iosystem,
)

__all__ = [
    "Linearization",
    "OperatingPoint",
    "equilibrium",
    "hydraulic_damping",
    "hydraulic_natural_frequency",
    "jacobians",
    "linearize",
    "plant_iosystem",
]
