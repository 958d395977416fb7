"""A multi-objective Artificial Bee Colony (MOABC) with an external archive.

The variant and its sources are described in docs/pareto.md, section "The MOABC". In short:
the colony of Karaboga (2005) with the phases of its multi-objective form by Akbari et al.
(2012, "A multi-objective artificial bee colony algorithm", Swarm and Evolutionary
Computation 2: 39-52): employed bees, onlookers, scouts and an external archive of
non-dominated sources whose members guide the moves. It differs from Akbari et al. in:

- the move: each coordinate changes with the modification rate MR of Akay & Karaboga (2012,
  "A modified Artificial Bee Colony algorithm for real-parameter optimization"), MR falling
  linearly over the budget, by ``phi (x_ij - x_kj) + psi (a_j - x_ij)``, the neighbour term of
  ABC plus the guide term of Zhu & Kwong's gbest-guided ABC (2010) with an archive member ``a``
  as the guide (a binary tournament on the archive's crowding distance picks it);
- the selection: a trial that dominates (or equals) its source replaces it, one that its
  source dominates is dropped, and a trial neither dominates joins the colony, which is then
  cut back to its size by non-dominated sorting and crowding distance (NSGA-II's
  environmental selection, Deb et al. 2002; the rule of GDE3, Kukkonen & Lampinen 2005);
- the onlookers pick sources by binary tournament on (rank, crowding) instead of a
  fitness-proportional roulette;
- the archive is cut to its size by crowding distance, one point at a time, not by a grid.

Control flow: batched ("deferred") phases only. Every random number is drawn in the calling
process in a fixed order per cycle, so a run is a function of its seed and budget alone, on
any back-end of :mod:`ehss.optimize._backends` (serial, processes, Dask, a map, one
vectorized call).

Random-number order per cycle: employed phase ``k' = integers(0, SN - 1, SN)``, guides
``integers(0, n_archive, (SN, 2))``, ``random((SN, D))`` for the coordinate mask,
``integers(0, D, SN)`` for the coordinate that always changes, ``uniform(-1, 1, (SN, D))``
for phi and ``uniform(0, 1, (SN, D))`` for psi (times ``guide_weight``); the onlooker phase
draws ``integers(0, SN, (SN, 2))`` for its tournaments, then the same as the employed phase;
a scout (only when a source is abandoned) draws ``random(D)``.
"""

from __future__ import annotations

import math
import os
import pickle
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.optimize import Bounds, OptimizeResult

from ._backends import _is_dask_client, make_map
from .checkpoint import _decode, _encode, read_npz, write_npz
from .pareto import (
    crowding_distance,
    hypervolume,
    nondominated_mask,
    nondominated_sort,
    truncate_by_crowding,
)

__all__ = ["MOBeeColonySolver", "mo_bee_colony", "SafeVectorObjective"]

_STATE_VERSION = 1
_SCALES = ("linear", "log")


class SafeVectorObjective:
    """Picklable wrapper ``x -> (tuple of M floats, error message or None)``.

    An exception, a value of the wrong size or a non-finite entry becomes
    ``((inf,) * M, message)``: a failed evaluation is data for the optimizer, never a crash.
    """

    __slots__ = ("func", "args", "n_objectives")

    def __init__(self, func: Callable, args: tuple, n_objectives: int):
        self.func = func
        self.args = tuple(args)
        self.n_objectives = int(n_objectives)

    def __call__(self, x):
        M = self.n_objectives
        try:
            f = np.asarray(self.func(np.asarray(x, dtype=float), *self.args), dtype=float)
        except Exception as exc:  # the objective's own failure is recorded, not raised
            return (math.inf,) * M, f"{type(exc).__name__}: {exc}"
        if f.shape != (M,):
            return (math.inf,) * M, f"objective returned shape {f.shape}, expected ({M},)"
        if not np.isfinite(f).all():
            return (math.inf,) * M, f"objective returned {f.tolist()!r}"
        return tuple(float(v) for v in f), None

    def __getstate__(self):
        return (self.func, self.args, self.n_objectives)

    def __setstate__(self, state):
        self.func, self.args, self.n_objectives = state


def _is_int(value) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def _parse_bounds(bounds) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) arrays of a sequence of pairs or a scipy ``Bounds``; finite, low < high."""
    if isinstance(bounds, Bounds):
        lo = np.broadcast_to(np.asarray(bounds.lb, dtype=float), np.shape(bounds.ub))
        pairs = list(zip(np.atleast_1d(lo), np.atleast_1d(np.asarray(bounds.ub, float)),
                         strict=True))  # fmt: skip
    else:
        try:
            pairs = [tuple(b) for b in bounds]
        except TypeError:
            raise ValueError(f"bounds must be a sequence of (low, high) pairs, got "
                             f"{bounds!r}") from None  # fmt: skip
    if not pairs or any(len(p) != 2 for p in pairs):
        raise ValueError(f"bounds must be a non-empty sequence of (low, high) pairs, got "
                         f"{bounds!r}")  # fmt: skip
    lo = np.array([float(p[0]) for p in pairs])
    hi = np.array([float(p[1]) for p in pairs])
    bad = np.flatnonzero(~(np.isfinite(lo) & np.isfinite(hi) & (lo < hi)))
    if bad.size:
        d = int(bad[0])
        raise ValueError(f"bounds[{d}] must be finite with low < high, got ({lo[d]!r}, "
                         f"{hi[d]!r})")  # fmt: skip
    return lo, hi


class MOBeeColonySolver:
    """The MOABC as an iterator (one cycle per ``next()``) and context manager.

    The arguments are those of :func:`mo_bee_colony`. ``state_dict()`` / ``load_state_dict()``
    and ``save(path)`` / ``load(path)`` capture and restore the state at a cycle boundary.
    """

    def __init__(
        self,
        func: Callable,
        bounds,
        n_objectives: int,
        *,
        args: tuple = (),
        n_sources: int = 50,
        archive_size: int = 100,
        limit: int | str = "auto",
        max_cycles: int | None = None,
        max_evals: int | None = None,
        modification_rate: tuple[float, float] = (0.5, 0.05),
        guide_weight: float = 1.5,
        rng=None,
        workers=1,
        vectorized: bool = False,
        scale=None,
        callback: Callable | None = None,
        checkpoint: str | os.PathLike | None = None,
        resume: bool = False,
        progress: bool = False,
    ):
        if not callable(func):
            raise ValueError(f"func must be callable, got {func!r}")
        self._func = func
        self._args = tuple(args) if isinstance(args, tuple | list) else (args,)
        if not _is_int(n_objectives) or n_objectives < 2:
            raise ValueError(f"n_objectives must be an int >= 2, got {n_objectives!r}")
        self._M = int(n_objectives)
        lo, hi = _parse_bounds(bounds)
        D = lo.size
        scales = ["linear"] * D if scale is None else (
            [scale] * D if isinstance(scale, str) else list(scale))  # fmt: skip
        if len(scales) != D or any(s not in _SCALES for s in scales):
            raise ValueError(f"scale must be 'linear', 'log' or one of them per dimension ({D}), "
                             f"got {scale!r}")  # fmt: skip
        self._is_log = np.array([s == "log" for s in scales])
        if (lo[self._is_log] <= 0).any():
            raise ValueError("a log scale needs bounds with low > 0")
        self._scales = scales
        self._ext_lo, self._ext_hi = lo, hi
        self._lo = np.where(self._is_log, np.log10(np.where(self._is_log, lo, 1.0)), lo)
        self._hi = np.where(self._is_log, np.log10(np.where(self._is_log, hi, 1.0)), hi)
        self._D = D
        if not _is_int(n_sources) or n_sources < 2:
            raise ValueError(f"n_sources must be an int >= 2, got {n_sources!r}")
        self._SN = int(n_sources)
        if not _is_int(archive_size) or archive_size < 2:
            raise ValueError(f"archive_size must be an int >= 2, got {archive_size!r}")
        self._A = int(archive_size)
        if limit == "auto":
            limit = self._SN * D
        if not _is_int(limit) or limit < 1:
            raise ValueError(f"limit must be 'auto' or an int >= 1, got {limit!r}")
        self._limit = int(limit)
        for name, v in (("max_cycles", max_cycles), ("max_evals", max_evals)):
            if v is not None and (not _is_int(v) or v < 0):
                raise ValueError(f"{name} must be an int >= 0 or None, got {v!r}")
        if max_cycles is None and max_evals is None:
            raise ValueError("give max_cycles or max_evals (the MR schedule runs over the budget)")
        self._max_cycles, self._max_evals = max_cycles, max_evals
        mr = tuple(float(v) for v in modification_rate)
        if len(mr) != 2 or not all(0.0 <= v <= 1.0 for v in mr):
            raise ValueError(f"modification_rate must be (start, end) in [0, 1], got "
                             f"{modification_rate!r}")  # fmt: skip
        self._mr = mr
        if not (isinstance(guide_weight, int | float) and guide_weight >= 0):
            raise ValueError(f"guide_weight must be a number >= 0, got {guide_weight!r}")
        self._C = float(guide_weight)
        self._vectorized = bool(vectorized)
        parallel = not (_is_int(workers) and workers == 1)
        if self._vectorized and parallel:
            raise ValueError(f"workers must be 1 when vectorized=True, got {workers!r}")
        if not (_is_int(workers) or isinstance(workers, str) or callable(workers)
                or _is_dask_client(workers)) or (_is_int(workers) and workers not in (-1,)
                                                 and workers < 1):  # fmt: skip
            raise ValueError(
                "workers must be an int >= 1, -1, a map-like callable, a "
                f"distributed.Client or a scheduler address, got {workers!r}"
            )
        if _is_int(workers) and workers != 1:
            try:
                pickle.dumps(SafeVectorObjective(func, self._args, self._M))
            except Exception as exc:
                raise ValueError(f"func (and args) must be picklable for workers={workers!r}: "
                                 f"{type(exc).__name__}: {exc}") from None  # fmt: skip
        self._workers = workers
        self._map = None
        self._map_owned = False
        if callback is not None and not callable(callback):
            raise ValueError(f"callback must be callable or None, got {callback!r}")
        self._callback = callback
        if resume and checkpoint is None:
            raise ValueError("resume must be False when checkpoint is None, got resume=True")
        self._checkpoint = None if checkpoint is None else Path(checkpoint)
        if self._checkpoint is not None and not self._checkpoint.parent.is_dir():
            raise ValueError(f"checkpoint must be a file in an existing folder, got "
                             f"{str(checkpoint)!r}")  # fmt: skip
        self._progress = bool(progress)
        self._rng = np.random.default_rng(rng)
        self._reset()
        if resume and self._checkpoint.exists():
            self.load(self._checkpoint)

    # ------------------------------------------------------------------------------------------
    # state
    # ------------------------------------------------------------------------------------------
    def _reset(self) -> None:
        SN, D, M = self._SN, self._D, self._M
        self._initialized = False
        self._U = np.zeros((SN, D))  # sources, internal (search) coordinates
        self._F = np.full((SN, M), np.inf)
        self._T = np.zeros(SN, dtype=np.int64)
        self._AU = np.zeros((0, D))  # archive, internal coordinates
        self._AF = np.zeros((0, M))
        self._nfev = 0
        self._nit = 0
        self._n_failed = 0
        self._first_error: str | None = None
        self._scouts: list[tuple[int, int]] = []
        self._stop_reason: str | None = None
        self._boundary: dict | None = None

    def _config(self) -> dict:
        return {
            "n_objectives": self._M, "n_sources": self._SN, "archive_size": self._A,
            "dim": self._D, "limit": self._limit, "scale": list(self._scales),
            "bounds": [[float(a), float(b)] for a, b in zip(self._ext_lo, self._ext_hi,
                                                             strict=True)],
            "modification_rate": list(self._mr), "guide_weight": self._C,
            "max_cycles": self._max_cycles, "max_evals": self._max_evals,
        }  # fmt: skip

    def _capture(self) -> dict:
        return {
            "initialized": self._initialized, "U": self._U.copy(), "F": self._F.copy(),
            "T": self._T.copy(), "AU": self._AU.copy(), "AF": self._AF.copy(),
            "nfev": self._nfev, "nit": self._nit, "n_failed": self._n_failed,
            "first_error": self._first_error, "scouts": list(self._scouts),
            "rng": self._rng.bit_generator.state,
        }  # fmt: skip

    def state_dict(self) -> dict:
        """The state at the last cycle boundary (that of the start of an interrupted cycle)."""
        s = self._boundary if self._boundary is not None else self._capture()
        return {
            "version": _STATE_VERSION, "config": self._config(),
            "initialized": bool(s["initialized"]), "sources": s["U"].copy(),
            "energies": s["F"].copy(), "trials": s["T"].copy(),
            "archive": s["AU"].copy(), "archive_energies": s["AF"].copy(),
            "nfev": int(s["nfev"]), "nit": int(s["nit"]), "n_failed": int(s["n_failed"]),
            "first_error": s["first_error"],
            "scouts": np.array(s["scouts"], dtype=np.int64).reshape(-1, 2),
            "rng_state": _encode(s["rng"]),
        }  # fmt: skip

    def load_state_dict(self, state: dict) -> None:
        """Restore a state of :meth:`state_dict` (same problem and settings; the budget,
        ``max_cycles`` and ``max_evals``, may differ)."""
        if state.get("version") != _STATE_VERSION:
            raise ValueError(f"state version must be {_STATE_VERSION}, got "
                             f"{state.get('version')!r}")  # fmt: skip
        mine, theirs = self._config(), dict(state["config"])
        for key, value in mine.items():
            if key in ("max_cycles", "max_evals"):
                continue
            if theirs.get(key) != value:
                raise ValueError(f"state was written for {key}={theirs.get(key)!r}, but this "
                                 f"solver has {key}={value!r}")  # fmt: skip
        if (
            theirs.get("max_cycles") != mine["max_cycles"]
            or theirs.get("max_evals") != mine["max_evals"]
        ):
            # the MR schedule runs over the budget: another budget is another run
            raise ValueError(
                f"state was written for the budget max_cycles={theirs.get('max_cycles')!r}, "
                f"max_evals={theirs.get('max_evals')!r}, but this solver has "
                f"max_cycles={mine['max_cycles']!r}, max_evals={mine['max_evals']!r}"
            )
        self._reset()
        self._initialized = bool(state["initialized"])
        self._U = np.array(state["sources"], dtype=float).reshape(self._SN, self._D)
        self._F = np.array(state["energies"], dtype=float).reshape(self._SN, self._M)
        self._T = np.array(state["trials"], dtype=np.int64)
        self._AU = np.array(state["archive"], dtype=float).reshape(-1, self._D)
        self._AF = np.array(state["archive_energies"], dtype=float).reshape(-1, self._M)
        self._nfev, self._nit = int(state["nfev"]), int(state["nit"])
        self._n_failed = int(state["n_failed"])
        self._first_error = state["first_error"]
        self._scouts = [(int(c), int(i)) for c, i in np.asarray(state["scouts"]).reshape(-1, 2)]
        rs = _decode(state["rng_state"])
        if type(self._rng.bit_generator).__name__ != rs["bit_generator"]:
            self._rng = np.random.Generator(getattr(np.random, rs["bit_generator"])())
        self._rng.bit_generator.state = rs

    def save(self, path) -> None:
        """Write :meth:`state_dict` to ``path`` (``.npz`` + JSON, no pickle) atomically."""
        write_npz(path, self.state_dict())

    def load(self, path) -> None:
        """Restore a state written by :meth:`save`."""
        self.load_state_dict(read_npz(path))

    # ------------------------------------------------------------------------------------------
    # iteration
    # ------------------------------------------------------------------------------------------
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self) -> None:
        """Release the evaluation back-end (process pool, owned Dask client)."""
        if self._map is not None and self._map_owned:
            self._map.close()
        self._map = None

    def __iter__(self):
        return self

    def __next__(self):
        """Run one cycle (the first call evaluates the initial sources); returns the archive
        ``(X, F)`` in user coordinates."""
        if self._stop_reason is not None or self._stop_before():
            raise StopIteration
        if not self._initialized:
            self._initialize()
        else:
            self._cycle()
        return self._to_external(self._AU), self._AF.copy()

    def _stop_before(self) -> bool:
        if not self._initialized:
            return False
        if self._max_cycles is not None and self._nit >= self._max_cycles:
            self._stop_reason = "max_cycles"
        elif self._max_evals is not None and self._nfev >= self._max_evals:
            self._stop_reason = "max_evals"
        return self._stop_reason is not None

    def solve(self) -> OptimizeResult:
        """Run until a stop holds; the :class:`OptimizeResult` of :func:`mo_bee_colony`."""
        bar = None
        if self._progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=self._max_cycles, initial=self._nit, unit="cycle")
        try:
            for _ in self:
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        return self.result()

    def result(self) -> OptimizeResult:
        """The archive (the front found), the colony and the counters so far."""
        return OptimizeResult(
            x=self._to_external(self._AU), fun=self._AF.copy(), nfev=self._nfev, nit=self._nit,
            success=bool(np.isfinite(self._AF).all(axis=1).any()),
            message=self._stop_reason or "not finished", stop_reason=self._stop_reason,
            population=self._to_external(self._U), population_energies=self._F.copy(),
            trials=self._T.copy(), scouts=list(self._scouts), n_failed=self._n_failed,
            first_error=self._first_error,
        )  # fmt: skip

    def hypervolume(self, ref) -> float:
        """Hypervolume of the current archive with respect to ``ref`` (0 if none dominates)."""
        return hypervolume(self._AF, ref, require_dominated=False)

    # ------------------------------------------------------------------------------------------
    # evaluation
    # ------------------------------------------------------------------------------------------
    def _to_external(self, U: np.ndarray) -> np.ndarray:
        X = np.array(U, dtype=float, copy=True)
        if self._is_log.any():
            X[:, self._is_log] = np.clip(10.0 ** X[:, self._is_log], self._ext_lo[self._is_log],
                                         self._ext_hi[self._is_log])  # fmt: skip
        return X

    def _budget(self) -> int:
        return math.inf if self._max_evals is None else max(0, self._max_evals - self._nfev)

    def _record_failure(self, message: str) -> None:
        self._n_failed += 1
        if self._first_error is None:
            self._first_error = message
            warnings.warn(f"objective evaluation failed ({message}); counted as +inf in every "
                          "objective. Further failures are counted in result.n_failed.",
                          RuntimeWarning, stacklevel=3)  # fmt: skip

    def _evaluate(self, U: np.ndarray) -> np.ndarray:
        """(n, M) objective values of the rows of ``U`` (internal coordinates)."""
        n, M = len(U), self._M
        if n == 0:
            return np.zeros((0, M))
        X = self._to_external(U)
        if self._vectorized:
            msg = None
            try:
                F = np.asarray(self._func(X, *self._args), dtype=float)
                if F.shape != (n, M):
                    raise ValueError(f"vectorized func returned shape {F.shape}, expected "
                                     f"({n}, {M})")  # fmt: skip
            except Exception as exc:
                F, msg = np.full((n, M), np.inf), f"{type(exc).__name__}: {exc}"
            bad = ~np.isfinite(F).all(axis=1)
            F = np.where(bad[:, None], np.inf, F)
            for _ in range(int(bad.sum())):
                self._record_failure(msg or "objective returned a non-finite value")
        else:
            if self._map is None:
                self._map, self._map_owned = make_map(self._workers)
            pairs = self._map(SafeVectorObjective(self._func, self._args, M), list(X))
            F = np.array([p[0] for p in pairs], dtype=float).reshape(n, M)
            for _, msg in pairs:
                if msg is not None:
                    self._record_failure(msg)
        self._nfev += n
        return F

    # ------------------------------------------------------------------------------------------
    # the algorithm
    # ------------------------------------------------------------------------------------------
    def _update_archive(self, U: np.ndarray, F: np.ndarray) -> None:
        AU = np.vstack([self._AU, U])
        AF = np.vstack([self._AF, F])
        keep = nondominated_mask(AF)
        AU, AF = AU[keep], AF[keep]
        _, first = np.unique(AF, axis=0, return_index=True)  # one point per objective vector
        first = np.sort(first)
        AU, AF = AU[first], AF[first]
        if len(AF) > self._A:
            idx = truncate_by_crowding(AF, self._A)
            AU, AF = AU[idx], AF[idx]
        self._AU, self._AF = AU, AF

    def _initialize(self) -> None:
        self._boundary = self._capture()
        SN, D = self._SN, self._D
        U = self._lo + (self._hi - self._lo) * self._rng.random((SN, D))
        n = int(min(SN, self._budget()))
        F = self._evaluate(U[:n])
        self._U[:n], self._F[:n] = U[:n], F
        self._U[n:] = U[n:]
        self._update_archive(U[:n], F)
        self._initialized = True
        if n < SN:
            self._stop_reason = "max_evals"
            return
        self._boundary = None
        self._after_cycle()

    def _rate(self) -> float:
        """MR now: from ``modification_rate[0]`` to ``[1]``, linear in the budget used."""
        parts = []
        if self._max_evals:
            parts.append(self._nfev / self._max_evals)
        if self._max_cycles:
            parts.append(self._nit / self._max_cycles)
        t = min(1.0, max(parts)) if parts else 0.0
        return self._mr[0] + (self._mr[1] - self._mr[0]) * t

    def _moves(self, targets: np.ndarray) -> np.ndarray:
        """Trial positions (internal coordinates) for the sources ``targets``."""
        rng, SN, D = self._rng, self._SN, self._D
        n = len(targets)
        ks = rng.integers(0, SN - 1, n)
        ks += ks >= targets
        nA = len(self._AF)
        pair = rng.integers(0, max(nA, 1), (n, 2))
        cd = crowding_distance(self._AF) if nA > 2 else np.full(max(nA, 1), np.inf)
        guide = np.where(cd[pair[:, 1]] > cd[pair[:, 0]], pair[:, 1], pair[:, 0])
        mask = rng.random((n, D)) < self._rate()
        mask[np.arange(n), rng.integers(0, D, n)] = True
        phi = rng.uniform(-1.0, 1.0, (n, D))
        psi = rng.uniform(0.0, 1.0, (n, D)) * self._C
        X = self._U[targets]
        G = self._AU[guide] if nA else X  # no archive yet (every evaluation failed): no guide
        step = phi * (X - self._U[ks]) + psi * (G - X)
        return np.clip(X + np.where(mask, step, 0.0), self._lo, self._hi)

    def _phase(self, targets: np.ndarray) -> bool:
        """Evaluate the moves of ``targets`` and select; False if the budget ran out."""
        V = self._moves(targets)
        n = int(min(len(targets), self._budget()))
        FV = self._evaluate(V[:n])
        extra_U, extra_F = [], []
        for m in range(n):
            i, fv = int(targets[m]), FV[m]
            fi = self._F[i]
            if np.isfinite(fv).all() and np.all(fv <= fi):  # dominates or equals its source
                self._U[i], self._F[i], self._T[i] = V[m], fv, 0
            elif np.all(fi <= fv) or not np.isfinite(fv).all():
                self._T[i] += 1
            else:  # neither dominates: both stay until the cut below
                self._T[i] += 1
                extra_U.append(V[m])
                extra_F.append(fv)
        if extra_U:
            self._cut(np.array(extra_U), np.array(extra_F))
        self._update_archive(V[:n], FV)
        return n == len(targets)

    def _cut(self, EU: np.ndarray, EF: np.ndarray) -> None:
        """Colony + extra trials back to SN by rank, then crowding in the last front."""
        U = np.vstack([self._U, EU])
        F = np.vstack([self._F, EF])
        T = np.concatenate([self._T, np.zeros(len(EU), dtype=np.int64)])
        rank = nondominated_sort(F)
        keep: list[int] = []
        for r in np.unique(rank):
            front = np.flatnonzero(rank == r)
            if len(keep) + front.size <= self._SN:
                keep.extend(front.tolist())
                continue
            sub = truncate_by_crowding(F[front], self._SN - len(keep))
            keep.extend(front[sub].tolist())
            break
        keep = np.sort(np.array(keep))
        self._U, self._F, self._T = U[keep], F[keep], T[keep]

    def _tournament(self) -> np.ndarray:
        """Onlooker sources by binary tournament on (rank, crowding distance)."""
        pair = self._rng.integers(0, self._SN, (self._SN, 2))
        rank = nondominated_sort(self._F)
        cd = np.zeros(self._SN)
        for r in np.unique(rank):
            front = np.flatnonzero(rank == r)
            cd[front] = crowding_distance(self._F[front])
        a, b = pair[:, 0], pair[:, 1]
        b_wins = (rank[b] < rank[a]) | ((rank[b] == rank[a]) & (cd[b] > cd[a]))
        return np.where(b_wins, b, a)

    def _cycle(self) -> None:
        self._boundary = self._capture()
        cycle = self._nit + 1
        if not self._phase(np.arange(self._SN)) or not self._phase(self._tournament()):
            self._nit = cycle
            self._stop_reason = "max_evals"
            return
        i = int(np.argmax(self._T))
        if self._T[i] >= self._limit and self._budget() >= 1:
            u = self._lo + (self._hi - self._lo) * self._rng.random(self._D)
            f = self._evaluate(u[None, :])[0]
            self._U[i], self._F[i], self._T[i] = u, f, 0
            self._scouts.append((cycle, i))
            self._update_archive(u[None, :], f[None, :])
        self._nit = cycle
        self._boundary = None
        self._after_cycle()

    def _after_cycle(self) -> None:
        stop = False
        if self._callback is not None:
            info = OptimizeResult(x=self._to_external(self._AU), fun=self._AF.copy(),
                                  nit=self._nit, nfev=self._nfev)  # fmt: skip
            try:
                stop = bool(self._callback(info))
            except StopIteration:
                stop = True
        if self._checkpoint is not None:
            self.save(self._checkpoint)
        if stop:
            self._stop_reason = "callback"


def mo_bee_colony(func: Callable, bounds, n_objectives: int, **kwargs) -> OptimizeResult:
    """Minimise ``M = n_objectives`` objectives over a box with the MOABC (docs/pareto.md).

    Parameters
    ----------
    func : callable
        ``func(x, *args) -> (M,)`` with ``x`` of shape ``(D,)`` in user coordinates; with
        ``vectorized=True``, ``func(X, *args) -> (n, M)``. A NaN, an infinity, a wrong shape
        or an exception counts as +inf in every objective and as a failed evaluation.
    bounds : sequence of (low, high) or scipy.optimize.Bounds
        Finite box, ``low < high`` per dimension.
    n_objectives : int
        M >= 2.
    args : tuple
        Extra positional arguments for ``func``.
    n_sources : int
        Food sources SN (= employed bees = onlookers), >= 2; default 50. One cycle costs
        2 SN evaluations (plus one per scout).
    archive_size : int
        Size of the external archive (the front returned), default 100.
    limit : int or "auto"
        A source whose trial counter reaches it is abandoned (one scout per cycle at most);
        "auto" is ``n_sources * D``.
    max_cycles, max_evals : int
        Stops (at least one); ``max_evals`` is never exceeded (the last phase is cut short).
        The modification rate falls over this budget.
    modification_rate : (float, float)
        MR at the start and at the end of the budget (default (0.5, 0.05)): the probability
        that a move changes each coordinate (one coordinate always changes).
    guide_weight : float
        Upper end C of psi ~ U(0, C), the pull towards the archive guide (default 1.5).
    rng : None, int or numpy.random.Generator
        Seed or generator; every draw happens in the calling process.
    workers, vectorized
        As :func:`ehss.optimize.bee_colony`: ``1`` serial, ``N``/``-1`` processes, a map, a
        Dask client or address; ``vectorized=True`` calls ``func`` once per phase.
    scale : "linear", "log" or one per dimension
        Search scale ("log": uniform in log10, needs ``low > 0``).
    callback : callable
        ``callback(info)`` after each cycle with ``x, fun`` (the archive), ``nit``, ``nfev``;
        True or StopIteration stops the run.
    checkpoint, resume
        Write the state after every cycle (atomic, ``.npz`` + JSON); continue from it. A
        resumed run is the uninterrupted run, bit for bit (same settings and budget).
    progress : bool
        A tqdm bar over cycles.

    Returns
    -------
    scipy.optimize.OptimizeResult
        ``x`` (n, D) and ``fun`` (n, M): the archive, the non-dominated points found;
        ``nfev``, ``nit``, ``success``, ``stop_reason``, ``population``,
        ``population_energies``, ``trials``, ``scouts``, ``n_failed``, ``first_error``.
    """
    with MOBeeColonySolver(func, bounds, n_objectives, **kwargs) as solver:
        return solver.solve()
