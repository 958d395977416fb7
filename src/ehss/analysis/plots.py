"""Figures of the analysis tools (Bode plot, identification fit); matplotlib only here.

Drawn on a bare ``matplotlib.figure.Figure`` (Agg canvas), never through pyplot, like
:mod:`ehss.report`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

DPI = 150


def _figure(nrows, figsize):
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, 1, squeeze=False, sharex=True)[:, 0]
    return fig, axes


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, format="png")
    return path


def plot_bode(resp, path, *, linear=None, title: str = "") -> Path:
    """Magnitude [dB] and phase [deg] of the stepped-sine points, the linear loop as a line."""
    fig, (ax_m, ax_p) = _figure(2, (6.4, 5.6))
    ok = resp.success
    w = resp.omega
    if linear is not None:
        ax_m.semilogx(w, 20 * np.log10(np.abs(linear)), "-", color="0.4",
                      label="linearised loop (PID)")  # fmt: skip
        ax_p.semilogx(w, np.degrees(np.unwrap(np.angle(linear))), "-", color="0.4")
    ax_m.semilogx(w[ok], resp.magnitude_db[ok], "o-", color="C0", ms=4,
                  label="nonlinear loop, stepped sines")  # fmt: skip
    ax_p.semilogx(w[ok], resp.phase_deg[ok], "o-", color="C0", ms=4)
    if (~ok).any():
        ax_m.plot(w[~ok], np.zeros((~ok).sum()), "x", color="C3", label="failed run")
    ax_m.axhline(20 * math.log10(1 / math.sqrt(2)), ls=":", color="k", lw=0.8, label="-3 dB")
    bw = resp.bandwidth()
    if bw is not None:
        ax_m.axvline(bw, ls="--", color="C1", lw=0.8, label=f"bandwidth {bw:.3g} rad/s")
    ax_m.set_ylabel("|xi1 / r| [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("omega [rad/s]")
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    ax_m.legend(fontsize=8)
    if title:
        ax_m.set_title(title, fontsize=10)
    return _save(fig, path)


def plot_fit(t, measured: dict, simulated: dict, path, *, title: str = "") -> Path:
    """Measured vs simulated channels (position [m], optionally pressure [Pa]) and residuals."""
    names = list(measured)
    fig, axes = _figure(2 * len(names), (7.0, 2.4 * 2 * len(names)))
    units = {"x_m": "position [m]", "p_Pa": "load pressure [Pa]"}
    for k, name in enumerate(names):
        ax, axr = axes[2 * k], axes[2 * k + 1]
        ax.plot(t, measured[name], ".", ms=2, color="0.5", label="measured")
        ax.plot(t, simulated[name], "-", color="C0", lw=1.0, label="simulated (fit)")
        ax.set_ylabel(units.get(name, name))
        axr.plot(t, measured[name] - simulated[name], "-", color="C3", lw=0.6)
        axr.set_ylabel("residual")
        ax.legend(fontsize=8)
        for a in (ax, axr):
            a.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    if title:
        axes[0].set_title(title, fontsize=10)
    return _save(fig, path)
