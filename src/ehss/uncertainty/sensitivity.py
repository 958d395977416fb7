"""Which uncertain parameter matters most: Sobol' indices or rank correlations.

- A ``saltelli`` scenario set gets Sobol' first-order (S1) and total-order (ST) indices with
  their bootstrap 95 % confidence half-widths (``SALib.analyze.sobol``, first and total
  order only), ranked by ST.
- Any other set gets Spearman rank correlations (``scipy.stats.spearmanr``) of each
  parameter with the metric, ranked by |rho|; a rank correlation measures a monotone
  influence and misses a non-monotone one, which the Sobol' design does not.

Failed runs (+inf or NaN) cannot enter a variance decomposition as numbers. Both methods then
work on the ranks of the metric with the failures tied at the top (worst) rank, and the
result says so (``transform = "rank"``). Spearman's rho is unchanged by this (it is a rank
statistic already); Sobol' indices become those of the rank, a monotone transform.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["SensitivityResult", "sensitivity", "sobol_indices", "rank_correlations"]


@dataclass(frozen=True)
class SensitivityResult:
    """Per-parameter sensitivity of one metric.

    ``method`` is ``"sobol"`` (``first``, ``total`` and their ``*_conf`` filled) or
    ``"spearman"`` (``rho`` and ``pvalue`` filled); ``ranking`` lists the parameter names,
    most influential first; ``score`` is the value ranked (ST or |rho|).
    """

    method: str
    names: tuple[str, ...]
    score: np.ndarray
    ranking: tuple[str, ...]
    transform: str = "none"
    n_failed: int = 0
    first: np.ndarray | None = None
    total: np.ndarray | None = None
    first_conf: np.ndarray | None = None
    total_conf: np.ndarray | None = None
    rho: np.ndarray | None = None
    pvalue: np.ndarray | None = None
    message: str = ""

    def to_dict(self) -> dict:
        def arr(a):
            if a is None:
                return None
            return [float(v) if math.isfinite(v) else None for v in np.asarray(a, dtype=float)]

        return {
            "method": self.method,
            "names": list(self.names),
            "ranking": list(self.ranking),
            "score": arr(self.score),
            "transform": self.transform,
            "n_failed": self.n_failed,
            "first": arr(self.first),
            "total": arr(self.total),
            "first_conf": arr(self.first_conf),
            "total_conf": arr(self.total_conf),
            "rho": arr(self.rho),
            "pvalue": arr(self.pvalue),
            "message": self.message,
        }


def _prepare(y, n_rows: int) -> tuple[np.ndarray, str, int]:
    from scipy.stats import rankdata

    y = np.array(y, dtype=float).ravel()
    if y.size != n_rows:
        raise ValueError(f"the metric must have one value per scenario ({n_rows}), got {y.size}")
    bad = ~np.isfinite(y)
    if not bad.any():
        return y, "none", 0
    y = y.copy()
    y[bad] = np.inf
    return rankdata(y), "rank", int(bad.sum())


def _ranking(names, score) -> tuple[str, ...]:
    key = np.where(np.isfinite(score), score, -np.inf)
    order = sorted(range(len(names)), key=lambda j: (-key[j], j))
    return tuple(names[j] for j in order)


def sobol_indices(scenario_set, y, seed: int = 0, num_resamples: int = 200) -> SensitivityResult:
    """Sobol' S1 and ST (SALib) of ``y`` over a ``saltelli`` scenario set."""
    from SALib.analyze import sobol as salib_sobol

    if scenario_set.sampler != "saltelli":
        raise ValueError(
            f"Sobol' indices need a scenario set drawn with sampler 'saltelli', got "
            f"{scenario_set.sampler!r}"
        )
    k = scenario_set.n_parameters
    y, transform, n_failed = _prepare(y, len(scenario_set))
    names = scenario_set.names
    if np.ptp(y) == 0:
        nan = np.full(k, np.nan)
        return SensitivityResult(
            "sobol", names, nan, names, transform, n_failed, nan, nan, nan, nan,
            message="the metric does not vary over the scenarios: no indices",
        )  # fmt: skip
    problem = {"num_vars": k, "names": list(names), "bounds": [[0.0, 1.0]] * k}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        si = salib_sobol.analyze(
            problem, y, calc_second_order=False, num_resamples=num_resamples,
            print_to_console=False, seed=seed,
        )  # fmt: skip
    first, total = np.asarray(si["S1"]), np.asarray(si["ST"])
    msg = "" if transform == "none" else f"{n_failed} failed run(s): indices of the metric's rank"
    return SensitivityResult(
        "sobol", names, total, _ranking(names, total), transform, n_failed, first, total,
        np.asarray(si["S1_conf"]), np.asarray(si["ST_conf"]), message=msg,
    )  # fmt: skip


def rank_correlations(scenario_set, y) -> SensitivityResult:
    """Spearman's rho of each parameter with ``y`` (any sampler)."""
    from scipy.stats import spearmanr

    y, transform, n_failed = _prepare(y, len(scenario_set))
    k = scenario_set.n_parameters
    rho, p = np.full(k, np.nan), np.full(k, np.nan)
    notes = []
    for j in range(k):
        x = scenario_set.values[:, j]
        if np.ptp(x) == 0 or np.ptp(y) == 0:
            notes.append(scenario_set.names[j])
            continue
        res = spearmanr(x, y)
        rho[j], p[j] = float(res.statistic), float(res.pvalue)
    msg = f"constant, no correlation: {', '.join(notes)}" if notes else ""
    if transform == "rank":
        msg = (msg + "; " if msg else "") + f"{n_failed} failed run(s) ranked worst"
    score = np.abs(rho)
    return SensitivityResult(
        "spearman", scenario_set.names, score, _ranking(scenario_set.names, score), transform,
        n_failed, rho=rho, pvalue=p, message=msg,
    )  # fmt: skip


def sensitivity(scenario_set, y, seed: int = 0) -> SensitivityResult:
    """Sobol' indices for a ``saltelli`` set, Spearman rank correlations otherwise."""
    if scenario_set.sampler == "saltelli":
        return sobol_indices(scenario_set, y, seed=seed)
    return rank_correlations(scenario_set, y)
