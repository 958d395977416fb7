"""Statistics of a metric over scenarios, and the aggregates a robust tuning minimises.

Conventions
-----------
- Every metric here is a cost: larger is worse (Obj, late max|e1|, TV(u), peak |u|).
- A failed run is +inf (the engine's convention for Obj) or NaN (a null read back from
  JSON); both count as failures. NaN is treated as +inf everywhere.
- :func:`summarize` describes the *successful* runs (mean, std, quantiles) and reports the
  failures beside them (count, rate, reasons); its ``worst`` is +inf as soon as one run
  failed, ``worst_successful`` is the largest finite value.
- The aggregates (:class:`Aggregate`) are functionals of the empirical distribution of all
  runs, failures included: one failure makes ``mean``, ``worst``, ``cvar`` and
  ``mean+kstd`` +inf (a failure is in every upper tail), and ``nominal`` +inf when the
  nominal run failed. An optimiser then simply avoids such candidates.
- std is the population standard deviation (ddof = 0): the scenario set is the
  distribution being described, as in CVaR.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["summarize", "ecdf", "cvar", "mean_plus_k_std", "Aggregate", "AGGREGATES", "failed"]

AGGREGATES = ("nominal", "mean", "worst", "cvar", "mean+kstd")
QUANTILES = (0.05, 0.5, 0.95)


def _costs(values) -> np.ndarray:
    """float array with NaN replaced by +inf (a failed run)."""
    x = np.array(values, dtype=float)
    x[np.isnan(x)] = np.inf
    if np.isneginf(x).any():
        raise ValueError("a cost of -inf is not a valid metric value (failures are +inf or NaN)")
    return x


def failed(values) -> np.ndarray:
    """Boolean mask of the failed runs (+inf or NaN)."""
    return ~np.isfinite(np.asarray(values, dtype=float))


def summarize(values, reasons: Sequence[str] | None = None) -> dict:
    """Summary of one metric over n scenarios.

    Parameters
    ----------
    values : array_like, shape (n,)
        The metric per scenario (failed runs +inf or NaN).
    reasons : sequence of str, optional
        The failure message of each scenario (read only where the run failed); without it
        failures are counted as "non-finite value".

    Returns
    -------
    dict
        ``n``, ``n_failed``, ``failure_rate``, ``failure_reasons`` (reason -> count);
        over the successful runs ``mean``, ``std`` (ddof 0), ``q05``, ``q50``, ``q95``
        (``numpy.quantile``, linear), ``best``, ``worst_successful`` and its index; ``worst``
        over all runs (+inf if any failed) and ``worst_index``. Statistics of an empty set of
        successes are NaN.
    """
    x = _costs(values).ravel()
    n = x.size
    if n < 1:
        raise ValueError("summarize needs at least one value")
    if reasons is not None and len(reasons) != n:
        raise ValueError(f"reasons must have one entry per value ({n}), got {len(reasons)}")
    bad = ~np.isfinite(x)
    ok = x[~bad]
    counts = Counter(
        (reasons[i] if reasons is not None else "non-finite value") for i in np.where(bad)[0]
    )
    nan = math.nan
    out = {
        "n": int(n),
        "n_failed": int(bad.sum()),
        "failure_rate": float(bad.mean()),
        "failure_reasons": dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))),
        "mean": float(ok.mean()) if ok.size else nan,
        "std": float(ok.std()) if ok.size else nan,
    }
    for q in QUANTILES:
        out[f"q{round(100 * q):02d}"] = float(np.quantile(ok, q)) if ok.size else nan
    out["best"] = float(ok.min()) if ok.size else nan
    out["worst_successful"] = float(ok.max()) if ok.size else nan
    idx_ok = np.where(~bad)[0]
    out["worst_successful_index"] = int(idx_ok[np.argmax(ok)]) if ok.size else None
    out["worst"] = float(x.max())
    out["worst_index"] = int(np.argmax(x))
    return out


def ecdf(values) -> tuple[np.ndarray, np.ndarray, int]:
    """Empirical CDF of the successful runs, normalised by *all* runs.

    Returns ``(x, p, n_failed)``: ``x`` the sorted finite values, ``p[i] = (i + 1) / n`` with n
    the number of runs, so the curve ends at 1 - failure rate (the failures sit at +inf).
    """
    c = _costs(values).ravel()
    x = np.sort(c[np.isfinite(c)])
    p = np.arange(1, x.size + 1) / c.size
    return x, p, int(c.size - x.size)


def cvar(values, alpha: float, axis: int = -1) -> np.ndarray | float:
    """Conditional value at risk: the mean of the worst (1 - alpha) fraction of the runs.

    Exactly ``1/(1 - alpha) * integral_alpha^1 q(p) dp`` of the empirical quantile function
    q (the boundary run gets a fractional weight when (1 - alpha) n is not an integer).
    alpha = 0 is the mean; alpha -> 1 tends to the worst case. +inf where any run failed.
    """
    if not (isinstance(alpha, int | float) and 0 <= alpha < 1):
        raise ValueError(f"CVaR alpha must be a number in [0, 1), got {alpha!r}")
    x = np.moveaxis(_costs(values), axis, -1)
    n = x.shape[-1]
    if n < 1:
        raise ValueError("cvar needs at least one value along the scenario axis")
    m = (1.0 - alpha) * n  # tail mass in units of one run
    desc = -np.sort(-x, axis=-1)  # worst first
    w = np.clip(m - np.arange(n), 0.0, 1.0)
    with np.errstate(invalid="ignore"):
        finite = np.where(np.isfinite(desc), desc, 0.0)
        out = (finite * w).sum(axis=-1) / m
    out = np.where(np.isinf(x).any(axis=-1), np.inf, out)
    return float(out) if out.ndim == 0 else out


def mean_plus_k_std(values, k: float, axis: int = -1) -> np.ndarray | float:
    """mean + k std (ddof 0) along ``axis``; +inf where any run failed. k >= 0."""
    if not (isinstance(k, int | float) and math.isfinite(k) and k >= 0):
        raise ValueError(f"mean+kstd needs k a finite number >= 0, got {k!r}")
    x = np.moveaxis(_costs(values), axis, -1)
    bad = np.isinf(x).any(axis=-1)
    safe = np.where(np.isfinite(x), x, 0.0)
    out = np.where(bad, np.inf, safe.mean(axis=-1) + k * safe.std(axis=-1))
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class Aggregate:
    """How a robust objective reduces a cost over scenarios to one number.

    Parameters
    ----------
    kind : {"nominal", "mean", "worst", "cvar", "mean+kstd"}
    alpha : float
        CVaR level in [0, 1) (``cvar`` only; 0.9 = mean of the worst 10 %).
    k : float
        Multiplier of std (``mean+kstd`` only), >= 0.

    ``nominal`` scores the nominal scenario only: evaluate it on
    ``scenario_set.nominal()`` (see :meth:`scenarios_for`).
    """

    kind: str = "mean"
    alpha: float = 0.9
    k: float = 1.0

    def __post_init__(self):
        if self.kind not in AGGREGATES:
            raise ValueError(f"aggregate kind must be one of {AGGREGATES}, got {self.kind!r}")
        if not (isinstance(self.alpha, int | float) and 0 <= self.alpha < 1):
            raise ValueError(f"aggregate alpha must be a number in [0, 1), got {self.alpha!r}")
        if not (isinstance(self.k, int | float) and math.isfinite(self.k) and self.k >= 0):
            raise ValueError(f"aggregate k must be a finite number >= 0, got {self.k!r}")

    def scenarios_for(self, scenario_set):
        """The set to simulate: the nominal one-scenario set for ``nominal``, else the set."""
        return scenario_set.nominal() if self.kind == "nominal" else scenario_set

    def __call__(self, values, axis: int = -1, nominal_index: int | None = None):
        """Aggregate ``values`` (e.g. (n_candidates, n_scenarios)) along ``axis``."""
        x = np.moveaxis(_costs(values), axis, -1)
        if self.kind == "nominal":
            if nominal_index is None:
                if x.shape[-1] != 1:
                    raise ValueError(
                        "the 'nominal' aggregate needs the nominal run only (one scenario, "
                        f"from scenario_set.nominal()) or a nominal_index, got {x.shape[-1]} "
                        "scenarios"
                    )
                nominal_index = 0
            out = x[..., nominal_index]
        elif self.kind == "mean":
            out = x.mean(axis=-1)  # inf propagates: inf + finite = inf
        elif self.kind == "worst":
            out = x.max(axis=-1)
        elif self.kind == "cvar":
            out = cvar(x, self.alpha)
        else:
            out = mean_plus_k_std(x, self.k)
        out = np.asarray(out, dtype=float)
        return float(out) if out.ndim == 0 else out

    def label(self) -> str:
        if self.kind == "cvar":
            return f"CVaR_{self.alpha:g}"
        if self.kind == "mean+kstd":
            return f"mean + {self.k:g} std"
        return self.kind

    def to_dict(self) -> dict:
        d = {"kind": self.kind}
        if self.kind == "cvar":
            d["alpha"] = self.alpha
        if self.kind == "mean+kstd":
            d["k"] = self.k
        return d
