"""Engineer's tools around the model: linearisation, frequency response, identification.

- :mod:`.linearize`: analytic Jacobians of MyEq4, python-control ``StateSpace`` and transfer
  function, Merritt's hydraulic natural frequency and damping, the plant as a
  ``NonlinearIOSystem`` (python-control is the optional extra ``ehss[control]``).
- :mod:`.frequency`: stepped-sine frequency response of the nonlinear closed loop, -3 dB
  bandwidth, phase lag, and the linear PID loop beside it.
- :mod:`.identify`: fit plant parameters to a measured record (ABC, then least squares) with
  Jacobian confidence intervals.
"""

from .frequency import (
    FrequencyResponse,
    LinearPID,
    frequency_response,
    linear_stepped_sine,
    pid_closed_loop,
    pid_loop_response,
    stepped_sine,
)
from .identify import IdentificationResult, Record, identify, load_record, simulate_open_loop
from .linearize import (
    Linearization,
    OperatingPoint,
    equilibrium,
    hydraulic_damping,
    hydraulic_natural_frequency,
    jacobians,
    linearize,
    model_jacobians,
    plant_iosystem,
)

__all__ = [
    "FrequencyResponse",
    "IdentificationResult",
    "LinearPID",
    "Record",
    "frequency_response",
    "identify",
    "linear_stepped_sine",
    "load_record",
    "pid_closed_loop",
    "pid_loop_response",
    "simulate_open_loop",
    "stepped_sine",
    "Linearization",
    "OperatingPoint",
    "equilibrium",
    "hydraulic_damping",
    "hydraulic_natural_frequency",
    "jacobians",
    "linearize",
    "model_jacobians",
    "plant_iosystem",
]
