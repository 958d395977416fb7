"""The digital loop's one sample, written once for the exported C (docs/export.md).

:func:`digital_step` is the order of operations of the zero-order-hold kernel
(:func:`ehss.kernels.fixed.zoh_lanes` with :func:`ehss.kernels.common.sampled_control`) at
one sample, once the measured signals are given: the law's u and controller-state rates,
the valve current limit, one Euler step of the controller states and their projection.
It calls ``law`` and ``project``, names the translator binds to one controller's functions
(:class:`ehss.export.translate.Translator`, ``bind``). tests/test_export.py checks the
exported step against the kernel along a recorded closed-loop run, so a change of the
kernel's order shows up there.
"""

from __future__ import annotations

from ..plant import saturate_current

__all__ = ["digital_step", "no_projection"]


def digital_step(t, y1, y2, y3, acc, z, cp, dp, r, r1, r2, r3, zdot, dt, n):
    """u [A] applied over [t, t + dt) from the measured (y1 [m], y2 [m/s], y3 [Pa],
    acc [m/s^2]) and the reference (r [m], r1 [m/s], r2 [m/s^2], r3 [m/s^3]); advances the
    n controller states ``z`` to t + dt. ``dp[P_UMAX]`` holds the current limit [A]."""
    u = saturate_current(law(t, y1, y2, y3, acc, z, cp, dp, r, r1, r2, r3, zdot), dp)  # noqa: F821
    for i in range(n):
        z[i] += dt * zdot[i]
    project(z, cp)  # noqa: F821
    return u


def no_projection(z, cp):
    """The projection of a controller whose states have no admissible box."""
    return
