"""Figures of a robustness study: ECDF per controller, envelopes over scenarios, sensitivity.

matplotlib is imported inside the functions, and only through ``matplotlib.figure.Figure``
(the Agg canvas, as in :mod:`ehss.report`), so importing :mod:`ehss.uncertainty` never needs
a display and a figure never touches pyplot's global state. Each figure can carry a
caption: the paper's sentence it tests, printed under the axes. Every function returns the
Figure and, given ``path``, also writes it (PNG, no network needed to open).
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .stats import ecdf

__all__ = [
    "Envelope",
    "envelope",
    "plot_ecdf",
    "plot_envelope",
    "plot_envelope_panels",
    "plot_sensitivity",
]


def _figure(figsize):
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots()


def _finish(fig, caption: str | None, path):
    fig.tight_layout()
    if caption:
        wrapped = textwrap.fill(caption, width=95)
        lines = wrapped.count("\n") + 1
        fig.subplots_adjust(bottom=0.12 + 0.035 * lines)
        fig.text(0.5, 0.015, wrapped, ha="center", va="bottom", fontsize=8, style="italic")
    if path is not None:
        from pathlib import Path

        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=120, format="png")
    return fig


@dataclass(frozen=True)
class Envelope:
    """Pointwise statistics of a signal over scenarios (unit of the signal).

    ``median``, ``low`` (5 %) and ``high`` (95 %) per sample; ``worst`` the scenario with the
    largest ``max |signal|`` (failed scenarios, with non-finite samples, are left out and
    counted in ``n_failed``).
    """

    median: np.ndarray
    low: np.ndarray
    high: np.ndarray
    worst: np.ndarray
    worst_index: int
    n_scenarios: int
    n_failed: int

    def to_dict(self) -> dict:
        return {
            "median": self.median.tolist(), "q05": self.low.tolist(), "q95": self.high.tolist(),
            "worst": self.worst.tolist(), "worst_index": self.worst_index,
            "n_scenarios": self.n_scenarios, "n_failed": self.n_failed,
        }  # fmt: skip


def envelope(
    series, quantiles: tuple[float, float] = (0.05, 0.95), worst_index: int | None = None
) -> Envelope:
    """Envelope of ``series`` (n_scenarios, n_samples) over its successful scenarios.

    ``worst_index`` picks the scenario shown as the worst (e.g. the largest Obj); by default
    the successful scenario with the largest max |signal|.
    """
    s = np.asarray(series, dtype=float)
    if s.ndim != 2 or s.shape[0] < 1:
        raise ValueError(f"series must have shape (n_scenarios, n_samples), got {s.shape}")
    ok = np.isfinite(s).all(axis=1)
    if not ok.any():
        raise ValueError("every scenario of the series is non-finite: no envelope")
    good = s[ok]
    lo, med, hi = np.quantile(good, [quantiles[0], 0.5, quantiles[1]], axis=0)
    idx_ok = np.where(ok)[0]
    if worst_index is None:
        w = int(idx_ok[np.argmax(np.abs(good).max(axis=1))])
    else:
        w = int(worst_index)
        if not 0 <= w < s.shape[0]:
            raise ValueError(f"worst_index must be in [0, {s.shape[0]}), got {worst_index!r}")
    return Envelope(med, lo, hi, s[w].copy(), w, s.shape[0], int((~ok).sum()))


def plot_ecdf(
    metric: Mapping[str, np.ndarray],
    *,
    xlabel: str,
    caption: str | None = None,
    log: bool = False,
    path=None,
):
    """ECDF of one metric per controller (same scenario set for all).

    Curves end at 1 - failure rate; the failure rate is in the legend.
    ``xlabel`` names the metric and its unit, e.g. ``"late max|e1| [m]"``.
    """
    fig, ax = _figure((6.4, 4.4))
    for name, values in metric.items():
        x, p, n_failed = ecdf(values)
        n = len(np.ravel(values))
        label = f"{name} (failed {n_failed}/{n})" if n_failed else name
        if x.size:
            ax.step(np.concatenate([[x[0]], x]), np.concatenate([[0.0], p]), where="post",
                    label=label)  # fmt: skip
        else:
            ax.plot([], [], label=label)
    if log:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of scenarios")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _finish(fig, caption, path)


def plot_envelope(
    t,
    series: Mapping[str, np.ndarray | Envelope],
    *,
    ylabel: str,
    caption: str | None = None,
    path=None,
):
    """Median, 5-95 % band and worst scenario of a signal per controller.

    ``t`` [s] has n_samples entries; each value of ``series`` is an (n_scenarios, n_samples)
    array or an :class:`Envelope` already reduced. ``ylabel`` names the signal and its unit.
    """
    t = np.asarray(t, dtype=float)
    fig, ax = _figure((7.0, 4.4))
    for i, (name, s) in enumerate(series.items()):
        env = s if isinstance(s, Envelope) else envelope(s)
        if env.median.shape != t.shape:
            raise ValueError(f"series[{name!r}] has {env.median.size} samples, t has {t.size}")
        color = f"C{i}"
        ax.fill_between(t, env.low, env.high, color=color, alpha=0.25, lw=0)
        ax.plot(t, env.median, color=color, lw=1.2, label=f"{name}: median, 5-95 %")
        ax.plot(t, env.worst, color=color, lw=0.8, ls="--",
                label=f"{name}: worst (scenario {env.worst_index})")  # fmt: skip
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _finish(fig, caption, path)


def plot_envelope_panels(
    t,
    panels: Mapping[str, Envelope],
    *,
    title: str = "",
    caption: str | None = None,
    path=None,
):
    """One controller's envelopes, one panel per signal (e.g. e1 [m] above u [A]).

    ``panels`` maps the axis label (signal and unit) to its :class:`Envelope`; each panel
    shows the median, the 5-95 % band and the worst scenario over ``t`` [s].
    """
    from matplotlib.figure import Figure

    t = np.asarray(t, dtype=float)
    fig = Figure(figsize=(7.0, 2.0 + 2.0 * len(panels)))
    axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True))
    for ax, (ylabel, env) in zip(axes, panels.items(), strict=True):
        if env.median.shape != t.shape:
            raise ValueError(f"panels[{ylabel!r}] has {env.median.size} samples, t has {t.size}")
        ax.fill_between(t, env.low, env.high, color="C0", alpha=0.3, lw=0, label="5-95 %")
        ax.plot(t, env.median, color="C0", lw=1.2, label="median")
        ax.plot(t, env.worst, color="C3", lw=0.8, ls="--",
                label=f"worst (scenario {env.worst_index})")  # fmt: skip
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    if title:
        axes[0].set_title(title, fontsize=10)
    return _finish(fig, caption, path)


def plot_sensitivity(result, *, title: str = "", caption: str | None = None, path=None):
    """Bar chart of a :class:`~ehss.uncertainty.sensitivity.SensitivityResult`, ranked."""
    order = [result.names.index(n) for n in result.ranking]
    labels = [result.names[j] for j in order]
    y = np.arange(len(order))
    fig, ax = _figure((6.4, 1.2 + 0.38 * len(order)))
    if result.method == "sobol":
        h = 0.4
        ax.barh(y - h / 2, result.first[order], h, xerr=result.first_conf[order],
                label="first order S1")  # fmt: skip
        ax.barh(y + h / 2, result.total[order], h, xerr=result.total_conf[order],
                label="total order ST")  # fmt: skip
        ax.set_xlabel("Sobol' index [1]")
        ax.legend(fontsize=8)
    else:
        ax.barh(y, np.nan_to_num(result.rho[order]), 0.6)
        ax.axvline(0, color="k", lw=0.6)
        ax.set_xlabel("Spearman rank correlation rho [1]")
    ax.set_yticks(y, labels, fontsize=8)
    ax.invert_yaxis()
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, axis="x")
    return _finish(fig, caption, path)
