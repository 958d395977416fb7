"""Pareto fronts: dominance, non-dominated sorting, crowding, hypervolume and the knee point.

Every function minimises: a row ``F[i]`` of objective values dominates ``F[j]`` when it is
no worse in every objective and better in at least one. Rows holding a NaN or +inf are
failures: they are dominated by every finite row (see docs/pareto.md, section "Failures").

- :func:`nondominated_sort`: the fast non-dominated sort of Deb et al. (2002), ranks 0, 1, ...
- :func:`crowding_distance`: NSGA-II's crowding distance within one front.
- :func:`truncate_by_crowding`: keep ``n`` rows of a front, dropping the most crowded one at
  a time (the crowding recomputed after each removal).
- :func:`hypervolume`: exact, for 2 objectives (a sweep) and 3 (slices along the third
  objective, each a 2-objective sweep).
- :func:`knee_point`: the point of a front farthest below the hyperplane through its
  normalised extremes.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "ReferencePointError",
    "dominates",
    "nondominated_mask",
    "nondominated_sort",
    "crowding_distance",
    "truncate_by_crowding",
    "hypervolume",
    "knee_point",
]


class ReferencePointError(ValueError):
    """The hypervolume's reference point is dominated by no point of the front."""


def _clean(F) -> np.ndarray:
    """``F`` as a float (n, M) array with every non-finite row replaced by +inf."""
    F = np.atleast_2d(np.asarray(F, dtype=float))
    bad = ~np.isfinite(F).all(axis=1)
    if bad.any():
        F = F.copy()
        F[bad] = np.inf
    return F


def dominates(a, b) -> bool:
    """True when objective vector ``a`` dominates ``b`` (minimisation)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return bool(np.all(a <= b) and np.any(a < b))


def _dominance(F: np.ndarray) -> np.ndarray:
    """(n, n) boolean matrix, ``D[i, j]``: row i dominates row j."""
    le = (F[:, None, :] <= F[None, :, :]).all(axis=2)
    lt = (F[:, None, :] < F[None, :, :]).any(axis=2)
    return le & lt


def nondominated_mask(F) -> np.ndarray:
    """Boolean mask of the rows no other row dominates (failures are never in it, unless
    every row failed: then none is)."""
    F = _clean(F)
    if F.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    finite = np.isfinite(F).all(axis=1)
    return finite & ~_dominance(F).any(axis=0)


def nondominated_sort(F) -> np.ndarray:
    """Rank of every row: 0 for the non-dominated front, 1 for the next, ... (Deb et al. 2002,
    "A fast and elitist multiobjective genetic algorithm: NSGA-II"). Failed rows share the
    last rank, one beyond every finite row's."""
    F = _clean(F)
    n = F.shape[0]
    rank = np.full(n, -1, dtype=np.int64)
    finite = np.isfinite(F).all(axis=1)
    idx = np.flatnonzero(finite)
    if idx.size:
        D = _dominance(F[idx])
        count = D.sum(axis=0)  # how many rows dominate each row
        front = np.flatnonzero(count == 0)
        r = 0
        while front.size:
            rank[idx[front]] = r
            count = count - D[front].sum(axis=0)
            count[front] = -1  # placed
            front = np.flatnonzero(count == 0)
            r += 1
    rank[~finite] = (rank.max() + 1) if idx.size else 0
    return rank


def crowding_distance(F) -> np.ndarray:
    """NSGA-II's crowding distance of each row of one front: the sum over objectives of the
    gap between its two neighbours, divided by the objective's range; the extremes of each
    objective get +inf. Rows with equal values get the same gap order as their index order
    (a stable sort), so the result is a function of ``F`` alone."""
    F = _clean(F)
    n, M = F.shape
    d = np.zeros(n)
    if n <= 2:
        d[:] = np.inf
        return d
    for m in range(M):
        order = np.argsort(F[:, m], kind="stable")
        v = F[order, m]
        span = v[-1] - v[0]
        d[order[0]] = d[order[-1]] = np.inf
        if span > 0 and np.isfinite(span):
            d[order[1:-1]] += (v[2:] - v[:-2]) / span
    return d


def truncate_by_crowding(F, n: int) -> np.ndarray:
    """Indices (ascending) of ``n`` rows of a front kept by removing, one at a time, the row
    of least crowding distance (the first such row on ties), recomputing the distances after
    each removal."""
    F = _clean(F)
    keep = np.arange(F.shape[0])
    while keep.size > n:
        d = crowding_distance(F[keep])
        keep = np.delete(keep, int(np.argmin(d)))
    return keep


def _hv2(P: np.ndarray, ref: np.ndarray) -> float:
    """Exact area dominated by the rows of ``P`` (all strictly below ``ref``), 2 objectives."""
    P = P[np.lexsort((P[:, 1], P[:, 0]))]
    area, y_prev = 0.0, ref[1]
    for x, y in P:
        if y < y_prev:
            area += (ref[0] - x) * (y_prev - y)
            y_prev = y
    return area


def _hv3(P: np.ndarray, ref: np.ndarray) -> float:
    """Exact volume, 3 objectives: slices between consecutive third-objective values, each
    the 2-objective area of the points at or below it."""
    P = P[np.argsort(P[:, 2], kind="stable")]
    vol = 0.0
    for i in range(P.shape[0]):
        z_next = P[i + 1, 2] if i + 1 < P.shape[0] else ref[2]
        if z_next > P[i, 2]:
            vol += _hv2(P[: i + 1, :2], ref[:2]) * (z_next - P[i, 2])
    return vol


def hypervolume(F, ref, *, require_dominated: bool = True) -> float:
    """Exact hypervolume of the rows of ``F`` with respect to the reference point ``ref``.

    Parameters
    ----------
    F : array (n, M), M = 2 or 3
        Objective values (minimised); failed rows are ignored.
    ref : array (M,)
        Reference point, in the objectives' units.
    require_dominated : bool
        Raise :class:`ReferencePointError` when no row strictly dominates ``ref`` (the
        hypervolume would be 0 and say nothing); False returns 0.0 instead.

    Returns
    -------
    float
        The Lebesgue measure of the region dominated by the front and bounded by ``ref``
        (units: the product of the objectives' units).
    """
    F = _clean(F)
    ref = np.asarray(ref, dtype=float).ravel()
    M = F.shape[1]
    if M not in (2, 3):
        raise ValueError(f"hypervolume is exact for 2 or 3 objectives, got {M}")
    if ref.shape != (M,) or not np.isfinite(ref).all():
        raise ValueError(f"reference point must hold {M} finite numbers, got {ref.tolist()}")
    inside = np.isfinite(F).all(axis=1) & (F < ref).all(axis=1)
    if not inside.any():
        if require_dominated:
            raise ReferencePointError(
                f"reference point {ref.tolist()} is dominated by no point of the front "
                f"({int(np.isfinite(F).all(axis=1).sum())} finite points; the ideal point is "
                f"{np.min(F, axis=0).tolist() if F.size else []}): choose a larger one"
            )
        return 0.0
    P = F[inside]
    P = P[nondominated_mask(P)]
    return float(_hv2(P, ref) if M == 2 else _hv3(P, ref))


def knee_point(F) -> int:
    """Index of the knee of a front: the row farthest below the hyperplane ``sum f = 1`` of
    the objectives normalised by the front's ideal and nadir points (``(f - ideal) /
    (nadir - ideal)``); for 2 objectives this is the row farthest from the line through the
    two extremes (Das 1999, "On characterizing the 'knee' of the Pareto curve"; Deb & Gupta
    2011, "Understanding knee points in bicriteria problems"). Ties go to the lowest index;
    an objective that is constant over the front does not count. Failed rows are never the
    knee."""
    F = _clean(F)
    ok = np.isfinite(F).all(axis=1)
    if not ok.any():
        raise ValueError("knee point: the front has no finite point")
    G = F[ok]
    lo, hi = G.min(axis=0), G.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    Z = np.where(hi > lo, (G - lo) / span, 0.0)
    return int(np.flatnonzero(ok)[int(np.argmin(Z.sum(axis=1)))])
