"""Figures: every plot function writes one 150 dpi PNG and returns its path.

Figures are styled like a control paper: the reference dashed black, units on every axis, a
legend and a grid. matplotlib is imported only inside the plot functions, and only through
``matplotlib.figure.Figure`` (the Agg canvas), so making a figure never touches pyplot's
global state or a GUI backend.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from ..io import atomic_path

__all__ = [
    "PAPER_OPTIMUM",
    "plot_bound",
    "plot_control_zoom",
    "plot_convergence",
    "plot_estimates",
    "plot_landscape",
    "plot_response",
]

PAPER_OPTIMUM = (13.5585, 1e-10)  # (lambda, gamma_a) reported by the paper
DPI = 150
_PANELS = {
    # name: (axis label, value getter)
    "output": (r"output $\xi_1$ [m]", lambda res: res.x[:, 0]),
    "error": (r"tracking error $e_1$ [m]", lambda res: res.e1),
    "control": (r"control input $u$ [A]", lambda res: res.u),
}
_STYLE = {
    "font.family": "serif",
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "legend.framealpha": 0.9,
    "axes.grid": True,
    "grid.linestyle": ":",
    "grid.linewidth": 0.6,
    "grid.alpha": 0.8,
    "lines.linewidth": 1.2,
    "xtick.direction": "in",
    "ytick.direction": "in",
    "xtick.top": True,
    "ytick.right": True,
    "savefig.dpi": DPI,
}
# Colour-blind safe (Okabe-Ito) line colours; black is kept for the reference.
_COLORS = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442"]


# --------------------------------------------------------------------------- figure helpers
@contextlib.contextmanager
def _style():
    import matplotlib as mpl
    from cycler import cycler

    rc = dict(_STYLE, **{"axes.prop_cycle": cycler(color=_COLORS)})
    with mpl.rc_context(rc):
        yield


def _figure(figsize, nrows=1, ncols=1, **subplot_kw):
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **subplot_kw)
    return fig, axes


def _save(fig, path) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format="png")
    return path


def _check_labels(results, labels, name="results"):
    results = list(results)
    labels = [str(s) for s in labels]
    if not results:
        raise ValueError(f"{name} must hold at least one SimulationResult, got none")
    if len(labels) != len(results):
        raise ValueError(
            f"labels must have one entry per result: got {len(labels)} labels "
            f"for {len(results)} results"
        )
    return results, labels


def _shared_legend(axes):
    """One legend above all panels (entries de-duplicated), so no panel's data is hidden."""
    entries = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            entries.setdefault(lab, h)
    # Anchored to the top panel, not the figure, so constrained layout stacks it under
    # the suptitle instead of drawing it on top.
    axes[0].legend(
        list(entries.values()), list(entries), loc="lower center", bbox_to_anchor=(0.5, 1.0),
        ncols=min(len(entries), 4), frameon=False,
    )  # fmt: skip


def _markers(n_points: int) -> dict:
    """Show the samples themselves where a window holds only a few of them."""
    return {"marker": "o", "ms": 3} if n_points <= 60 else {}


def _crop(t, t_max):
    if t_max is None:
        return np.ones(t.shape, dtype=bool)
    return t <= t_max


# --------------------------------------------------------------------------- time responses
def plot_response(
    results,
    labels,
    path,
    *,
    title: str = "",
    panels: Sequence[str] = ("output", "error", "control"),
    t_max: float | None = None,
) -> Path:
    """Stacked time responses of several closed-loop runs sharing one reference.

    Parameters
    ----------
    results : sequence of SimulationResult
        Runs to compare; the reference is taken from ``results[0]``.
    labels : sequence of str
        Legend name of each run.
    path : path-like
        Output PNG.
    title : str
        Figure title.
    panels : sequence of {"output", "error", "control"}
        Panels from top to bottom: output xi1 [m] with the reference r dashed, tracking
        error e1 = xi1 - r [m], valve current u [A].
    t_max : float, optional
        Crop the time axis at ``t_max`` [s].
    """
    results, labels = _check_labels(results, labels)
    panels = tuple(panels)
    bad = [p for p in panels if p not in _PANELS]
    if not panels or bad:
        raise ValueError(f"panels must be a non-empty subset of {tuple(_PANELS)}, got {panels}")
    with _style():
        fig, axes = _figure((6.4, 1.9 * len(panels) + 0.5), len(panels), 1, sharex=True)
        for ax, panel in zip(axes[:, 0], panels, strict=True):
            ylabel, get = _PANELS[panel]
            for k, (res, label) in enumerate(zip(results, labels, strict=True)):
                keep = _crop(res.t, t_max)
                ax.plot(res.t[keep], get(res)[keep], color=_COLORS[k % len(_COLORS)], label=label)
            if panel == "output":
                ref = results[0]
                keep = _crop(ref.t, t_max)
                ax.plot(ref.t[keep], ref.r[keep], "k--", lw=1.0, label="reference $r$")
            elif panel == "error":
                ax.axhline(0.0, color="k", lw=0.6)
            for k, (res, label) in enumerate(zip(results, labels, strict=True)):
                t_fail = _failure_time(res)
                if t_fail is not None and (t_max is None or t_fail <= t_max):
                    # The series ends here: mark it, so the end is not read as the rod's motion.
                    ax.axvline(t_fail, color=_COLORS[k % len(_COLORS)], ls=":", lw=1.2,
                               label=f"{label} failed at {t_fail:.4g} s")  # fmt: skip
            ax.set_ylabel(ylabel)
        _shared_legend(axes.ravel())
        axes[-1, 0].set_xlabel("time $t$ [s]")
        if t_max is not None:
            axes[-1, 0].set_xlim(left=min(float(r.t[0]) for r in results), right=t_max)
        if title:
            fig.suptitle(title)
        return _save(fig, path)


def _failure_time(res):
    """Failure time [s] of a failed run, None for a successful one."""
    if res.success:
        return None
    t_fail = (res.stats or {}).get("failure_time_s")
    return float(t_fail) if t_fail is not None else (float(res.t[-1]) if res.t.size else 0.0)


def plot_control_zoom(
    results,
    labels,
    path,
    *,
    windows: Sequence[tuple[float, float]] = ((0, 0.02), (0, 20)),
    title: str = "",
) -> Path:
    """Control input u [A] in several time windows side by side (by default the first 20 ms,
    where the paper's controller spikes to a few amperes, and the whole run).
    Windows shorter than 1 s are drawn in milliseconds."""
    results, labels = _check_labels(results, labels)
    windows = [tuple(map(float, w)) for w in windows]
    for i, (a, b) in enumerate(windows):
        if not a < b:
            raise ValueError(f"windows[{i}] must satisfy start < end, got ({a:g}, {b:g})")
    with _style():
        fig, axes = _figure((3.3 * len(windows) + 0.4, 2.8), 1, len(windows))
        for ax, (a, b) in zip(axes[0], windows, strict=True):
            ms = b - a < 1.0
            scale = 1e3 if ms else 1.0
            for k, (res, label) in enumerate(zip(results, labels, strict=True)):
                keep = (res.t >= a) & (res.t <= b)
                ax.plot(res.t[keep] * scale, res.u[keep], color=_COLORS[k % len(_COLORS)],
                        label=label, **_markers(int(keep.sum())))  # fmt: skip
            ax.set_xlim(a * scale, min(b, max(float(r.t[-1]) for r in results)) * scale)
            ax.set_xlabel("time $t$ [ms]" if ms else "time $t$ [s]")
            ax.set_title(f"{a * scale:g} to {b * scale:g} {'ms' if ms else 's'}")
            ax.set_ylabel("control input $u$ [A]")
        # Below the panels: above them it would collide with the window titles.
        handles, names = axes[0, 0].get_legend_handles_labels()
        fig.legend(handles, names, loc="outside lower center", ncols=min(len(names), 4),
                   frameon=False)  # fmt: skip
        if title:
            fig.suptitle(title)
        return _save(fig, path)


# --------------------------------------------------------------------------- optimizer plots
def plot_convergence(
    histories: Sequence[Sequence[float]],
    path,
    *,
    labels: Sequence[str] | None = None,
    paper_value: float | None = None,
    title: str = "",
) -> Path:
    """Best-so-far objective against cycle for several runs.

    ``histories`` holds one 1-D array per run (the objective of each cycle, or already the
    best so far; the running minimum is taken either way, non-finite values count as +inf).
    The y axis is logarithmic when the finite values span more than a factor of 10. With
    many unlabelled runs (more than 10) the lines are drawn thin and share one legend entry.
    """
    hists = [np.asarray(h, dtype=float).ravel() for h in histories]
    if not hists or any(h.size == 0 for h in hists):
        raise ValueError("histories must be a non-empty list of non-empty 1-D arrays")
    if labels is not None and len(labels) != len(hists):
        raise ValueError(
            f"labels must have one entry per history: got {len(labels)} for {len(hists)}"
        )
    best = [np.minimum.accumulate(np.where(np.isfinite(h), h, np.inf)) for h in hists]
    finite = np.concatenate([b[np.isfinite(b)] for b in best])
    if paper_value is not None:
        finite = np.append(finite, paper_value)
    pos = finite[finite > 0]
    log = pos.size > 0 and pos.size == finite.size and pos.max() > 10 * pos.min()
    crowd = labels is None and len(hists) > 10
    with _style():
        fig, axes = _figure((6.0, 3.6))
        ax = axes[0, 0]
        for k, b in enumerate(best):
            cycles = np.arange(1, b.size + 1)
            if crowd:
                ax.plot(
                    cycles,
                    b,
                    color=_COLORS[0],
                    lw=0.7,
                    alpha=0.5,
                    label=f"runs (n = {len(hists)})" if k == 0 else None,
                )
            else:
                label = labels[k] if labels is not None else f"run {k + 1}"
                ax.plot(cycles, b, color=_COLORS[k % len(_COLORS)], label=label)
        if crowd:
            stacked = np.full((len(best), max(b.size for b in best)), np.nan)
            for k, b in enumerate(best):
                stacked[k, : b.size] = b
            with np.errstate(invalid="ignore"):
                med = np.nanmedian(stacked, axis=0)
            ax.plot(np.arange(1, med.size + 1), med, color="k", lw=1.6, label="median")
        if paper_value is not None:
            ax.axhline(paper_value, color="k", ls="--", lw=1.0, label="paper")
        if log:
            ax.set_yscale("log")
        ax.set_xlabel("cycle")
        ax.set_ylabel("best-so-far objective Obj")
        ax.legend(loc="best")
        if title:
            ax.set_title(title)
        return _save(fig, path)


def _edges(c: np.ndarray, log: bool) -> np.ndarray:
    """Cell edges around sorted centres: midpoints (geometric ones on a log axis)."""
    v = np.log10(c) if log else c
    if v.size == 1:
        e = np.array([v[0] - 0.5, v[0] + 0.5])
    else:
        mid = 0.5 * (v[1:] + v[:-1])
        e = np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])
    return 10.0**e if log else e


def plot_landscape(
    lam,
    gamma,
    obj,
    path,
    *,
    abc_points: Iterable[tuple[float, float]] = (),
    paper_point: tuple[float, float] | None = None,
    title: str = "",
) -> Path:
    """Heat map of the objective over the gain grid.

    Parameters
    ----------
    lam : array_like, shape (n_lam,)
        Gain lambda (linear x axis), increasing.
    gamma : array_like, shape (n_gamma,)
        Adaptation gain gamma_a > 0 (log y axis), increasing.
    obj : array_like, shape (n_gamma, n_lam)
        Objective per cell; non-finite cells (failed or chattering runs) are drawn grey.
    abc_points : iterable of (lambda, gamma_a)
        Optimizer results, drawn as white circles.
    paper_point : (lambda, gamma_a), optional
        The paper's optimum (see :data:`PAPER_OPTIMUM`), drawn as a red star.
    """
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.patches import Patch

    lam = np.asarray(lam, dtype=float).ravel()
    gamma = np.asarray(gamma, dtype=float).ravel()
    obj = np.asarray(obj, dtype=float)
    if obj.shape != (gamma.size, lam.size):
        raise ValueError(
            f"obj must have shape (len(gamma), len(lam)) = ({gamma.size}, {lam.size}), "
            f"got {obj.shape}"
        )
    if np.any(gamma <= 0):
        raise ValueError(f"gamma must be > 0 for a log axis, got min {gamma.min():g}")
    if np.any(np.diff(lam) <= 0) or np.any(np.diff(gamma) <= 0):
        raise ValueError("lam and gamma must be strictly increasing")
    bad = ~np.isfinite(obj)
    data = np.ma.masked_array(obj, mask=bad)
    good = obj[~bad]
    if good.size and good.min() > 0 and good.max() > 10 * good.min():
        norm = LogNorm(vmin=good.min(), vmax=good.max())
    elif good.size:
        norm = Normalize(vmin=good.min(), vmax=good.max())
    else:
        norm = Normalize(0.0, 1.0)
    with _style():
        import matplotlib as mpl

        cmap = mpl.colormaps["viridis"].with_extremes(bad="0.6")
        fig, axes = _figure((6.4, 4.4))
        ax = axes[0, 0]
        mesh = ax.pcolormesh(_edges(lam, False), _edges(gamma, True), data, cmap=cmap, norm=norm)
        ax.set_yscale("log")
        ax.grid(False)
        fig.colorbar(mesh, ax=ax, label="Obj")
        handles = []
        if bad.any():
            handles.append(
                Patch(facecolor="0.6", edgecolor="k", lw=0.5, label="failed / chattering (inf)")
            )
        pts = np.asarray(list(abc_points), dtype=float).reshape(-1, 2)
        if pts.size:
            handles.append(
                ax.scatter(
                    pts[:, 0],
                    pts[:, 1],
                    s=28,
                    marker="o",
                    c="white",
                    edgecolors="k",
                    linewidths=0.7,
                    zorder=3,
                    clip_on=False,
                    label=f"ABC results (n = {len(pts)})",
                )
            )
        if good.size:
            i, j = np.unravel_index(np.argmin(np.where(bad, np.inf, obj)), obj.shape)
            handles.append(
                ax.scatter(
                    [lam[j]],
                    [gamma[i]],
                    s=70,
                    marker="x",
                    c="cyan",
                    linewidths=2.0,
                    zorder=4,
                    clip_on=False,
                    label=f"grid minimum ({lam[j]:.4g}, {gamma[i]:.3g})",
                )
            )
        if paper_point is not None:
            handles.append(
                ax.scatter(
                    [paper_point[0]],
                    [paper_point[1]],
                    s=160,
                    marker="*",
                    c="red",
                    edgecolors="k",
                    linewidths=0.6,
                    zorder=5,
                    clip_on=False,
                    label=f"paper ({paper_point[0]:.6g}, {paper_point[1]:.3g})",
                )
            )
        ax.set_xlabel(r"gain $\lambda$ [1]")
        ax.set_ylabel(r"adaptation gain $\gamma_a$ (log scale)")
        if handles:
            ax.legend(handles=handles, loc="best")
        if title:
            ax.set_title(title)
        return _save(fig, path)


def plot_estimates(t, series, truth, path, *, title: str = "", t_max=None) -> Path:
    """Estimated stiffness beta_hat(t) [N/m] of several runs against the true beta(t).

    ``series`` maps a label to an array over ``t``; ``truth`` is drawn dashed black.
    """
    t = np.asarray(t, dtype=float).ravel()
    with _style():
        fig, axes = _figure((6.4, 3.4))
        ax = axes[0, 0]
        keep = slice(None) if t_max is None else t <= t_max
        ax.plot(t[keep], np.asarray(truth)[keep], "k--", lw=1.0, label=r"true $\beta$")
        for i, (label, values) in enumerate(series.items()):
            ax.plot(t[keep], np.asarray(values)[keep], color=_COLORS[i % len(_COLORS)], label=label)
        ax.set_xlabel("time $t$ [s]")
        ax.set_ylabel(r"stiffness $\hat\beta = \hat\theta^T\phi$ [N/m]")
        ax.legend(loc="best", fontsize="small")
        if title:
            ax.set_title(title)
        return _save(fig, path)


def plot_bound(t, e_norm_sq, bound: float, path, *, title: str = "") -> Path:
    """||e(t)||^2 on a log axis with the theorem's bound as a dashed horizontal line.

    Non-positive samples (an exact zero error) cannot be drawn on a log axis and are left out.
    """
    t = np.asarray(t, dtype=float).ravel()
    e2 = np.asarray(e_norm_sq, dtype=float).ravel()
    if t.shape != e2.shape:
        raise ValueError(f"t and e_norm_sq must have the same length, got {t.size}, {e2.size}")
    with _style():
        fig, axes = _figure((6.0, 3.4))
        ax = axes[0, 0]
        ax.semilogy(t, np.where(e2 > 0, e2, np.nan), color=_COLORS[0], label=r"$\|e(t)\|^2$")
        ax.axhline(float(bound), color="k", ls="--", lw=1.0, label=f"theorem bound ({bound:.3g})")
        ax.set_xlabel("time $t$ [s]")
        ax.set_ylabel(r"$\|e(t)\|^2$")
        ax.legend(loc="best")
        if title:
            ax.set_title(title)
        return _save(fig, path)
