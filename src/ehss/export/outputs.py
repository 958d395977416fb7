"""What a plant FMU measures for the digital loop, written once for the translator.

The loop reads four signals (docs/export.md, "FMUs"): position [m], velocity [m/s], load
pressure [Pa] and acceleration [m/s^2], the ``y1..y3, acc`` of every control law. For the
paper's plant they are its states and :func:`ehss.plant.acceleration_at`; for the
valve-cylinder axis (:mod:`ehss.plants.valve_cylinder`) the position from the start
position, the velocity, the hydraulic force per cap area (the design model's S = A_A,
docs/plants.md, "Design model") and the acceleration of :func:`vc_rhs`.
"""

from __future__ import annotations

from ..plant import acceleration_at, plant_rhs, saturate_current
from ..plants.valve_cylinder import N_VC, V_AA, vc_rhs

__all__ = ["ehss_outputs", "ehss_rhs", "vc_outputs", "VC_X_START", "VC_SCRATCH"]

# The valve-cylinder FMU's parameter vector is vc_rhs's with one slot more: the start
# position [m] the position output is measured from.
VC_X_START = N_VC
VC_SCRATCH = 16  # the flows and forces vc_rhs writes (vc_flows)


def ehss_outputs(t, x, u, p, y):
    """The measured signals of the paper's plant into y[0:4] (u [A] is not read)."""
    y[0] = x[0]
    y[1] = x[1]
    y[2] = x[2]
    y[3] = acceleration_at(t, x[0], x[1], x[2], p)


def ehss_rhs(t, x, u, p, out):
    """The paper's plant's rates under the valve current u [A], limited as the loop does."""
    plant_rhs(t, x, saturate_current(u, p), p, out)


def vc_outputs(t, x, u, p, f, dx, y):
    """The measured signals of the valve-cylinder axis into y[0:4]; ``f`` (16) and ``dx``
    (the states' count) are scratch."""
    vc_rhs(t, x, u, p, f, dx)
    y[0] = x[0] - p[VC_X_START]
    y[1] = x[1]
    y[2] = f[15] / p[V_AA]
    y[3] = dx[1]
