"""Artificial Bee Colony (Karaboga 2005/2009) with a scipy-like interface.

Used by the paper (Ayinde & El-Ferik, Section 4) to tune lambda and gamma_a; see
``shared/spec/PAPER-SPEC.md`` section 6 and ``docs/optimizer.md``.

Two control flows share every random number:

``updating="immediate"`` (canonical, Karaboga 2009)
    Each bee's candidate is built from the population *as it is at that moment* and the greedy
    selection is applied before the next bee flies, exactly as in Karaboga's reference code.
``updating="deferred"`` (batched)
    Each phase (employed, onlooker) builds all its candidates from the population as it stood at
    the phase start, evaluates them as one batch (serial, processes, Dask, or one vectorized
    call), then applies the greedy selections in bee order. This is what makes parallel
    evaluation possible.

Random-number order per cycle (both modes; all draws in the driver)
    employed phase: ``j = integers(0, D, SN)``, ``k' = integers(0, SN - 1, SN)``,
    ``phi = uniform(-1, 1, SN)``; onlooker phase: blocks of ``random()`` for Karaboga's roulette
    loop until SN onlookers are placed, then ``j``, ``k'``, ``phi`` for them as above; scout
    phase (only when a source is abandoned): ``random(D)``. The neighbour is ``k = k' + (k' >= i)``
    (uniform over ``k != i``). Leftover roulette draws of a block are discarded, so the generator
    state at each cycle boundary is a function of the seed and the history only.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import sys
import tempfile
import time
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.optimize import Bounds, OptimizeResult

from ._backends import SafeObjective, _is_dask_client, make_map

__all__ = ["bee_colony", "BeeColonySolver"]

_UPDATING = ("immediate", "deferred")
_PROBABILITY = ("karaboga", "paper")
_SCALES = ("linear", "log")
_STATE_VERSION = 2  # 2: per-evaluation values, lower-bound flags, n_abandoned
_PKG_DIR = os.path.dirname(os.path.abspath(__file__))
_INF = math.inf
_MEMO_SIZE = 1_000_000  # points the memo keeps (about 200 MB at most; the oldest go first)


def _user_stacklevel() -> int:
    """Stack level of the first frame outside this package (so warnings point at the caller)."""
    level, frame = 1, sys._getframe(1)
    while frame is not None and os.path.dirname(os.path.abspath(frame.f_code.co_filename)) == (
        _PKG_DIR
    ):
        frame = frame.f_back
        level += 1
    return level


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _parse_bounds(bounds) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(bounds, Bounds):
        lb = np.broadcast_to(np.asarray(bounds.lb, dtype=float), np.shape(bounds.ub))
        pairs = list(
            zip(np.atleast_1d(lb), np.atleast_1d(np.asarray(bounds.ub, float)), strict=True)
        )
    else:
        try:
            pairs = [tuple(b) for b in bounds]
        except TypeError:
            raise ValueError(
                f"bounds must be a sequence of (low, high) pairs or scipy.optimize.Bounds, "
                f"got {bounds!r}"
            ) from None
    if len(pairs) == 0:
        raise ValueError("bounds must contain at least one (low, high) pair, got []")
    lo, hi = [], []
    for d, pair in enumerate(pairs):
        if len(pair) != 2:
            raise ValueError(f"bounds[{d}] must be a (low, high) pair, got {pair!r}")
        try:
            low, high = float(pair[0]), float(pair[1])
        except (TypeError, ValueError):
            raise ValueError(f"bounds[{d}] must hold two real numbers, got {pair!r}") from None
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ValueError(f"bounds[{d}] must be finite, got ({low!r}, {high!r})")
        if not low < high:
            raise ValueError(f"bounds[{d}] must satisfy low < high, got ({low!r}, {high!r})")
        lo.append(low)
        hi.append(high)
    return np.array(lo), np.array(hi)


class BeeColonySolver:
    """Artificial Bee Colony solver: an iterator (one cycle per ``next()``) and context manager.

    The arguments are those of :func:`bee_colony`. Use it as::

        with BeeColonySolver(f, bounds, rng=1) as solver:
            for best_x, best_f in solver:  # one cycle per step
                ...
        result = solver.result()

    or simply ``solver.solve()``. ``state_dict()`` / ``load_state_dict()`` and ``save(path)`` /
    ``load(path)`` capture and restore the whole state at a cycle boundary.
    """

    def __init__(
        self,
        func: Callable,
        bounds,
        *,
        args: tuple = (),
        n_sources: int | None = 25,
        colony_size: int | None = None,
        limit: int | str = "auto",
        max_cycles: int | None = 100,
        max_evals: int | None = None,
        max_time: float | None = None,
        target: float | None = None,
        stall_cycles: int | None = None,
        rng=None,
        workers=1,
        vectorized: bool = False,
        updating: str = "immediate",
        probability: str = "karaboga",
        callback: Callable | None = None,
        x0=None,
        scale=None,
        checkpoint: str | os.PathLike | None = None,
        resume: bool = False,
        progress: bool = False,
        abandon: bool = True,
        memoize: bool = True,
    ):
        if not callable(func):
            raise ValueError(f"func must be callable, got {func!r}")
        self._func = func
        self._args = tuple(args) if isinstance(args, (tuple, list)) else (args,)
        if not isinstance(abandon, (bool, np.bool_)):
            raise ValueError(f"abandon must be True or False, got {abandon!r}")
        # Early abandonment through the objective's own bounded evaluation (exact; see
        # docs/optimizer.md): only where func offers it.
        bounded = getattr(func, "bounded", None) if abandon else None
        self._bounded = bounded if callable(bounded) else None
        if not isinstance(memoize, (bool, np.bool_)):
            raise ValueError(f"memoize must be True or False, got {memoize!r}")
        # Repeated points answered from a memo (exact; docs/optimizer.md): only where func
        # declares itself deterministic.
        self._memoize = bool(memoize) and getattr(func, "deterministic", False) is True

        # --- problem geometry: external (user) bounds, internal (search) bounds -------------
        ext_lo, ext_hi = _parse_bounds(bounds)
        D = ext_lo.size
        if scale is None:
            scales = ["linear"] * D
        elif isinstance(scale, str):
            scales = [scale] * D
        else:
            scales = list(scale)
            if len(scales) != D:
                raise ValueError(
                    f"scale must be 'linear', 'log' or one of them per dimension ({D}), "
                    f"got {len(scales)} entries: {scale!r}"
                )
        for d, s in enumerate(scales):
            if s not in _SCALES:
                raise ValueError(f"scale[{d}] must be one of {_SCALES}, got {s!r}")
            if s == "log" and ext_lo[d] <= 0.0:
                raise ValueError(
                    f"bounds[{d}] must satisfy low > 0 for scale[{d}]='log', "
                    f"got ({ext_lo[d]!r}, {ext_hi[d]!r})"
                )
        is_log = np.array([s == "log" for s in scales])
        lo = np.where(is_log, np.log10(np.where(is_log, ext_lo, 1.0)), ext_lo)
        hi = np.where(is_log, np.log10(np.where(is_log, ext_hi, 1.0)), ext_hi)
        self._D = D
        self._ext_lo, self._ext_hi = ext_lo, ext_hi
        self._lo, self._hi, self._is_log = lo, hi, is_log
        self._scales = scales
        self._any_log = bool(is_log.any())

        # --- colony --------------------------------------------------------------------------
        if colony_size is not None:
            if not _is_int(colony_size) or colony_size < 4 or colony_size % 2:
                raise ValueError(
                    f"colony_size must be an even int >= 4 (2 x n_sources), got {colony_size!r}"
                )
            if n_sources is not None and n_sources != 25 and n_sources != colony_size // 2:
                raise ValueError(
                    f"colony_size must equal 2 x n_sources, got colony_size={colony_size!r} "
                    f"and n_sources={n_sources!r}"
                )
            n_sources = colony_size // 2
        if n_sources is None:
            n_sources = 25
        if not _is_int(n_sources) or n_sources < 2:
            raise ValueError(f"n_sources must be an int >= 2, got {n_sources!r}")
        self._SN = SN = int(n_sources)
        if isinstance(limit, str):
            if limit != "auto":
                raise ValueError(f"limit must be 'auto' or an int >= 1, got {limit!r}")
            limit = SN * D
        elif not _is_int(limit) or limit < 1:
            raise ValueError(f"limit must be 'auto' or an int >= 1, got {limit!r}")
        self._limit = int(limit)

        # --- stops -----------------------------------------------------------------------------
        if max_cycles is not None and (not _is_int(max_cycles) or max_cycles < 0):
            raise ValueError(f"max_cycles must be an int >= 0 or None, got {max_cycles!r}")
        if max_evals is not None and (not _is_int(max_evals) or max_evals < 0):
            raise ValueError(f"max_evals must be an int >= 0 or None, got {max_evals!r}")
        if max_time is not None and not (
            isinstance(max_time, (int, float, np.floating)) and max_time > 0
        ):
            raise ValueError(f"max_time must be a number of seconds > 0 or None, got {max_time!r}")
        if target is not None:
            try:
                target = float(target)
            except (TypeError, ValueError):
                raise ValueError(f"target must be a real number or None, got {target!r}") from None
            if math.isnan(target):
                raise ValueError(f"target must be a real number or None, got {target!r}")
        if stall_cycles is not None and (not _is_int(stall_cycles) or stall_cycles < 1):
            raise ValueError(f"stall_cycles must be an int >= 1 or None, got {stall_cycles!r}")
        if (
            max_cycles is None
            and max_evals is None
            and max_time is None
            and target is None
            and (stall_cycles is None)
        ):
            raise ValueError(
                "max_cycles may be None only when another stop (max_evals, max_time, target, "
                "stall_cycles) is given, got max_cycles=None and no other stop"
            )
        self._max_cycles = max_cycles
        self._max_evals = max_evals
        self._max_time = None if max_time is None else float(max_time)
        self._target = target
        self._stall_cycles = stall_cycles

        # --- modes -----------------------------------------------------------------------------
        if updating not in _UPDATING:
            raise ValueError(f"updating must be one of {_UPDATING}, got {updating!r}")
        if probability not in _PROBABILITY:
            raise ValueError(f"probability must be one of {_PROBABILITY}, got {probability!r}")
        self._vectorized = bool(vectorized)
        parallel = not (_is_int(workers) and workers == 1)
        if updating == "immediate" and (parallel or self._vectorized):
            why = "vectorized=True" if self._vectorized else f"workers={workers!r}"
            warnings.warn(
                f"{why} needs batched evaluation; switching from updating='immediate' to "
                "updating='deferred' (see docs/optimizer.md for how they differ). Pass "
                "updating='deferred' to silence this warning.",
                UserWarning,
                stacklevel=_user_stacklevel(),
            )
            updating = "deferred"
        self._updating = updating
        self._probability = probability
        if self._vectorized and parallel:
            raise ValueError(
                f"workers must be 1 when vectorized=True (the vectorized func receives the whole "
                f"batch), got workers={workers!r}"
            )
        if not (
            _is_int(workers)
            or isinstance(workers, str)
            or callable(workers)
            or _is_dask_client(workers)
        ) or (_is_int(workers) and workers != -1 and workers < 1):
            raise ValueError(
                "workers must be an int >= 1, -1, a map-like callable, a distributed.Client or "
                f"a scheduler address string, got {workers!r}"
            )
        if _is_int(workers) and workers != 1:
            # A process pool pickles func: fail here, not in a hung pool (Dask uses
            # cloudpickle, which takes lambdas).
            try:
                pickle.dumps(SafeObjective(func, self._args))
            except Exception as exc:
                raise ValueError(
                    f"func (and args) must be picklable for workers={workers!r}, a process "
                    f"pool; got {func!r} ({type(exc).__name__}: "
                    f"{exc}). Define the function at module level (not a lambda or a nested "
                    "function) or use workers=1"
                ) from None
        self._workers = workers
        self._map = None
        self._map_owned = False

        if callback is not None and not callable(callback):
            raise ValueError(f"callback must be callable or None, got {callback!r}")
        self._callback = callback

        # --- x0 ----------------------------------------------------------------------------------
        if x0 is not None:
            x0 = np.array(x0, dtype=float)
            if x0.shape != (D,):
                raise ValueError(f"x0 must have shape ({D},) to match bounds, got {x0.shape}")
            bad = np.flatnonzero(~((x0 >= ext_lo) & (x0 <= ext_hi)))
            if bad.size:
                d = int(bad[0])
                raise ValueError(
                    f"x0[{d}] must lie in bounds[{d}] = ({ext_lo[d]!r}, {ext_hi[d]!r}), "
                    f"got {x0[d]!r}"
                )
        self._x0 = x0

        # --- checkpoint ---------------------------------------------------------------------------
        if resume and checkpoint is None:
            raise ValueError("resume must be False when checkpoint is None, got resume=True")
        self._checkpoint = None if checkpoint is None else Path(checkpoint)
        if self._checkpoint is not None:
            folder = self._checkpoint.parent
            if not folder.is_dir():
                raise ValueError(
                    f"checkpoint must be a file in an existing folder, got {str(checkpoint)!r}: "
                    f"folder {str(folder)!r} does not exist"
                )
            if self._checkpoint.is_dir():
                raise ValueError(f"checkpoint must be a file path, got folder {str(checkpoint)!r}")
        self._progress = bool(progress)
        self._bar = None

        self._rng = np.random.default_rng(rng)
        self._reset_state()
        if resume and self._checkpoint.exists():
            self.load(self._checkpoint)

    # ------------------------------------------------------------------------------------------
    # state
    # ------------------------------------------------------------------------------------------
    def _reset_state(self) -> None:
        SN, D = self._SN, self._D
        self._initialized = False
        self._P: list[list[float]] = [[0.0] * D for _ in range(SN)]  # internal coordinates
        self._Xe = np.zeros((SN, D))  # external coordinates, what func sees
        self._rows = list(self._Xe)  # row views, cheaper to copy than Xe[i]
        self._F: list[float] = [_INF] * SN
        self._T: list[int] = [0] * SN
        self._best_x: np.ndarray | None = None
        self._best_f = _INF
        self._nfev = 0
        self._nit = 0
        self._n_failed = 0
        self._first_error: str | None = None
        self._history: list[float] = []
        self._values: list[float] = []  # value of every evaluation, in order ...
        self._lower: list[bool] = []  # ... and whether it is only a lower bound
        self._n_abandoned = 0
        # memo of evaluated points: row bytes -> (value, failure message, exact); not part
        # of the saved state (a resumed run only recomputes what it forgot)
        self._memo: dict[bytes, tuple[float, str | None, bool]] = {}
        self._n_cached = 0
        self._imp_evals: list[int] = []  # nfev at which best improved ...
        self._imp_values: list[float] = []  # ... and its new value
        self._scouts: list[tuple[int, int]] = []
        self._last_improve_cycle = 0
        self._stop_reason: str | None = None
        self._boundary: dict | None = None
        self._deadline = _INF

    def _capture(self) -> dict:
        """Cheap snapshot of everything a cycle changes (taken at each cycle boundary)."""
        return {
            "initialized": self._initialized,
            "P": [r.copy() for r in self._P],
            "Xe": self._Xe.copy(),
            "F": self._F.copy(),
            "T": self._T.copy(),
            "best_x": None if self._best_x is None else self._best_x.copy(),
            "best_f": self._best_f,
            "nfev": self._nfev,
            "nit": self._nit,
            "n_failed": self._n_failed,
            "first_error": self._first_error,
            "n_history": len(self._history),
            "n_abandoned": self._n_abandoned,
            "n_imp": len(self._imp_evals),
            "n_scouts": len(self._scouts),
            "last_improve_cycle": self._last_improve_cycle,
            "rng": self._rng.bit_generator.state,
        }

    def _config(self) -> dict:
        return {
            "n_sources": self._SN,
            "dim": self._D,
            "bounds": [
                [float(a), float(b)] for a, b in zip(self._ext_lo, self._ext_hi, strict=True)
            ],
            "scale": list(self._scales),
            "limit": self._limit,
            "updating": self._updating,
            "probability": self._probability,
        }

    def state_dict(self) -> dict:
        """The whole optimizer state at the last cycle boundary, as plain arrays and JSON types.

        If the run stopped inside a cycle (``max_evals`` or ``max_time``), the state is that
        of the start of the interrupted cycle: resuming repeats that cycle exactly.
        """
        s = self._boundary if self._boundary is not None else self._capture()
        return {
            "version": _STATE_VERSION,
            "config": self._config(),
            "initialized": bool(s["initialized"]),
            "population_internal": np.array(s["P"], dtype=float).reshape(self._SN, self._D),
            "population": s["Xe"].copy(),
            "energies": np.array(s["F"], dtype=float),
            "trials": np.array(s["T"], dtype=np.int64),
            "best_x": (np.full(self._D, np.nan) if s["best_x"] is None else s["best_x"].copy()),
            "has_best": s["best_x"] is not None,
            "best_f": float(s["best_f"]),
            "nfev": int(s["nfev"]),
            "nit": int(s["nit"]),
            "n_failed": int(s["n_failed"]),
            "first_error": s["first_error"],
            "n_abandoned": int(s["n_abandoned"]),
            "history": np.array(self._history[: s["n_history"]], dtype=float),
            "evaluation_values": np.array(self._values[: s["nfev"]], dtype=float),
            "evaluation_is_lower_bound": np.array(self._lower[: s["nfev"]], dtype=bool),
            "improve_evals": np.array(self._imp_evals[: s["n_imp"]], dtype=np.int64),
            "improve_values": np.array(self._imp_values[: s["n_imp"]], dtype=float),
            "scouts": np.array(self._scouts[: s["n_scouts"]], dtype=np.int64).reshape(-1, 2),
            "last_improve_cycle": int(s["last_improve_cycle"]),
            "rng_state": _copy_rng_state(s["rng"]),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore a state produced by :meth:`state_dict` (same problem and control flow)."""
        if state.get("version") not in (1, _STATE_VERSION):
            raise ValueError(
                f"state version must be 1 or {_STATE_VERSION}, got {state.get('version')!r}"
            )
        mine, theirs = self._config(), state["config"]
        for key, value in mine.items():
            if theirs.get(key) != value:
                raise ValueError(
                    f"state was written for {key}={theirs.get(key)!r}, but this solver has "
                    f"{key}={value!r}"
                )
        self._reset_state()
        self._initialized = bool(state["initialized"])
        self._P = [list(map(float, r)) for r in np.asarray(state["population_internal"])]
        self._Xe[...] = state["population"]
        self._F = [float(f) for f in state["energies"]]
        self._T = [int(t) for t in state["trials"]]
        self._best_x = np.array(state["best_x"], dtype=float) if state["has_best"] else None
        self._best_f = float(state["best_f"])
        self._nfev = int(state["nfev"])
        self._nit = int(state["nit"])
        self._n_failed = int(state["n_failed"])
        self._first_error = state["first_error"]
        self._history = [float(h) for h in state["history"]]
        if state["version"] == 1:  # written before values were kept: unknown (NaN), exact
            self._values = [math.nan] * self._nfev
            self._lower = [False] * self._nfev
            self._n_abandoned = 0
        else:
            self._values = [float(v) for v in state["evaluation_values"]]
            self._lower = [bool(b) for b in state["evaluation_is_lower_bound"]]
            self._n_abandoned = int(state["n_abandoned"])
        self._imp_evals = [int(e) for e in state["improve_evals"]]
        self._imp_values = [float(v) for v in state["improve_values"]]
        self._scouts = [(int(c), int(i)) for c, i in np.asarray(state["scouts"]).reshape(-1, 2)]
        self._last_improve_cycle = int(state["last_improve_cycle"])
        rng_state = state["rng_state"]
        name = rng_state["bit_generator"]
        if type(self._rng.bit_generator).__name__ != name:
            self._rng = np.random.Generator(getattr(np.random, name)())
        self._rng.bit_generator.state = _copy_rng_state(rng_state)

    def save(self, path: str | os.PathLike) -> None:
        """Write :meth:`state_dict` to ``path`` (``.npz`` + JSON, no pickle) atomically."""
        state = self.state_dict()
        arrays = {k: v for k, v in state.items() if isinstance(v, np.ndarray)}
        meta = {k: v for k, v in state.items() if not isinstance(v, np.ndarray)}
        meta["best_f"] = repr(meta["best_f"])  # keeps inf exact and JSON strict
        meta["rng_state"] = _encode(meta["rng_state"])
        arrays["meta"] = np.array(json.dumps(meta))
        path = Path(path)
        fd, tmp = tempfile.mkstemp(dir=path.parent or ".", prefix=path.name + ".", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **arrays)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    def load(self, path: str | os.PathLike) -> None:
        """Restore a state written by :meth:`save`."""
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                state = {k: data[k] for k in data.files if k != "meta"}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise ValueError(
                f"checkpoint {str(path)!r} is unreadable ({type(exc).__name__}: {exc}); "
                "delete it to start afresh or pass resume=False"
            ) from None
        meta["best_f"] = float(meta["best_f"])
        meta["rng_state"] = _decode(meta["rng_state"])
        state.update(meta)
        self.load_state_dict(state)

    # ------------------------------------------------------------------------------------------
    # context manager / iterator
    # ------------------------------------------------------------------------------------------
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self) -> None:
        """Release the evaluation back-end (process pool, owned Dask client) and progress bar."""
        if self._map is not None and self._map_owned:
            self._map.close()
        self._map = None
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __iter__(self):
        return self

    def __next__(self) -> tuple[np.ndarray, float]:
        """Run one cycle (the first call also evaluates the initial sources)."""
        if self._stop_reason is not None or self._check_stop_before():
            raise StopIteration
        if self._deadline == _INF and self._max_time is not None:
            self._deadline = time.perf_counter() + self._max_time
        if not self._initialized:
            self._initialize()
            if self._stop_reason is not None:
                return self._best()
            if self._check_stop_before():
                return self._best()
        self._cycle()
        return self._best()

    def _best(self) -> tuple[np.ndarray, float]:
        x = self._best_x if self._best_x is not None else self._Xe[0]
        return x.copy(), self._best_f

    def _check_stop_before(self) -> bool:
        """Stops that are known before a cycle starts; sets the stop reason."""
        if not self._initialized:
            return False
        if self._target is not None and self._best_f <= self._target:
            self._stop_reason = "target"
        elif self._max_cycles is not None and self._nit >= self._max_cycles:
            self._stop_reason = "max_cycles"
        elif self._max_evals is not None and self._nfev >= self._max_evals:
            self._stop_reason = "max_evals"
        elif (
            self._stall_cycles is not None
            and self._nit - self._last_improve_cycle >= self._stall_cycles
        ):
            self._stop_reason = "stall"
        elif time.perf_counter() >= self._deadline:
            self._stop_reason = "max_time"
        return self._stop_reason is not None

    def solve(self) -> OptimizeResult:
        """Run until a stop condition holds and return the :class:`OptimizeResult`."""
        if self._progress and self._bar is None:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=self._max_cycles, initial=self._nit, unit="cycle")
        for _ in self:
            pass
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        return self.result()

    def result(self) -> OptimizeResult:
        """The result so far (also valid in the middle of an iteration)."""
        x, fun = self._best()
        reason = self._stop_reason
        messages = {
            None: "not finished",
            "max_cycles": f"maximum number of cycles ({self._max_cycles}) reached",
            "max_evals": f"maximum number of evaluations ({self._max_evals}) reached",
            "max_time": f"maximum wall time ({self._max_time} s) reached",
            "target": f"target {self._target!r} reached",
            "stall": f"no improvement for {self._stall_cycles} cycles",
            "callback": "stopped by the callback",
        }
        message = messages[reason]
        success = math.isfinite(fun)
        if not success:
            message += "; no evaluation succeeded"
            if self._first_error:
                message += f" (first failure: {self._first_error})"
        return OptimizeResult(
            x=x,
            fun=fun,
            nfev=self._nfev,
            nit=self._nit,
            success=success,
            message=message,
            stop_reason=reason,
            population=self._Xe.copy(),
            population_energies=np.array(self._F, dtype=float),
            trials=np.array(self._T, dtype=np.int64),
            history=np.array(self._history, dtype=float),
            history_evals=self._history_evals(),
            history_values=np.array(self._values, dtype=float),
            history_is_lower_bound=np.array(self._lower, dtype=bool),
            n_abandoned=self._n_abandoned,
            n_cached=self._n_cached,
            scouts=list(self._scouts),
            n_failed=self._n_failed,
            first_error=self._first_error,
        )

    def _history_evals(self) -> np.ndarray:
        out = np.full(self._nfev, _INF)
        ev = self._imp_evals
        for a in range(len(ev)):
            stop = ev[a + 1] - 1 if a + 1 < len(ev) else self._nfev
            out[ev[a] - 1 : stop] = self._imp_values[a]
        return out

    # ------------------------------------------------------------------------------------------
    # evaluation
    # ------------------------------------------------------------------------------------------
    def _ensure_map(self):
        if self._map is None:
            self._map, self._map_owned = make_map(self._workers)
        return self._map

    def _record_failure(self, message: str) -> None:
        self._n_failed += 1
        if self._first_error is None:
            self._first_error = message
            warnings.warn(
                f"objective evaluation failed ({message}); counted as +inf. Further failures "
                "are counted in result.n_failed without warning.",
                RuntimeWarning,
                stacklevel=_user_stacklevel(),
            )

    def _eval_batch(self, V: np.ndarray, caps: np.ndarray | None = None) -> list[float]:
        """Energies of the rows of ``V`` (external coordinates), failures as +inf.

        With ``caps``, through ``func.bounded``: a value ``>= caps[m]`` may be a lower bound.
        With the memo, a row already evaluated is answered from it where that answer is
        exact or already loses (a lower bound ``>= caps[m]``), and equal rows of one batch
        are evaluated once (with the largest of their caps).
        """
        n = len(V)
        if n == 0:
            return []
        if not self._memoize:
            pairs = self._call_batch(V, caps)
        else:
            pairs = [None] * n
            groups: dict[bytes, list[int]] = {}
            for m in range(n):
                key = V[m].tobytes()
                hit = self._recall(key, _INF if caps is None else float(caps[m]))
                if hit is not None:
                    pairs[m] = hit
                else:
                    groups.setdefault(key, []).append(m)
            if groups:
                rows = [ms[0] for ms in groups.values()]
                ucaps = None
                if caps is not None:
                    ucaps = np.array([max(float(caps[m]) for m in ms) for ms in groups.values()])
                got = self._call_batch(V[rows], ucaps)
                for u, (key, ms) in enumerate(groups.items()):
                    f, msg = got[u]
                    self._remember(key, f, msg, _INF if ucaps is None else float(ucaps[u]))
                    for m in ms:
                        pairs[m] = (f, msg)
                    self._n_cached += len(ms) - 1
        values = []
        for f, msg in pairs:
            if msg is not None:
                self._record_failure(msg)
            values.append(f)
        return values

    def _recall(self, key: bytes, cap: float):
        """(value, message) of a memorised point if it decides a comparison with ``cap``."""
        hit = self._memo.get(key)
        if hit is None or not (hit[2] or hit[0] >= cap):
            return None
        self._n_cached += 1
        return hit[0], hit[1]

    def _remember(self, key: bytes, f: float, msg: str | None, cap: float) -> None:
        """Memorise an evaluation made with ``cap`` (inf: none). A value below its cap (or a
        run without one) is exact, and so is a failure the objective returned; a value at or
        above its cap is a lower bound; an exception is not memorised (it may be transient).
        """
        if msg is not None and not msg.startswith("objective returned"):
            return
        if key not in self._memo and len(self._memo) >= _MEMO_SIZE:
            del self._memo[next(iter(self._memo))]  # the oldest entry
        self._memo[key] = (f, msg, f < cap or f == _INF or cap == _INF)

    def _call_batch(self, V: np.ndarray, caps: np.ndarray | None) -> list[tuple]:
        """(value, failure message or None) of each row of ``V``, through the back-end."""
        n = len(V)
        if self._vectorized:
            try:
                if caps is None:
                    out = np.asarray(self._func(V.copy(), *self._args))
                else:
                    out = np.asarray(self._bounded(V.copy(), caps.copy(), *self._args))
                if out.dtype.kind in "USO":  # strings ("1.0") are not values
                    out = np.array(
                        [math.nan if isinstance(v, str | bytes) else v for v in out.ravel()],
                        dtype=float,
                    ).reshape(out.shape)
                else:
                    out = out.astype(float)
            except Exception as exc:
                msg = f"{type(exc).__name__}: {exc}"
                return [(_INF, msg)] * n
            if out.shape != (n,):
                raise ValueError(
                    f"vectorized func must return an array of shape ({n},) for an input of "
                    f"shape {V.shape}, got shape {out.shape}"
                )
            return [
                (f, None) if math.isfinite(f) else (_INF, f"objective returned {f!r}")
                for f in out.tolist()
            ]
        # copies: the objective may modify its argument, V must stay as evaluated
        if caps is None:
            safe, items = SafeObjective(self._func, self._args), list(V.copy())
        else:  # the cap travels as a last column, so every back-end sees plain rows
            safe = SafeObjective(self._bounded, self._args, capped=True)
            items = list(np.column_stack([V, caps]))
        pairs = list(self._ensure_map()(safe, items))
        if len(pairs) != n:
            raise ValueError(
                f"workers map-like must return one value per candidate ({n}), got {len(pairs)}"
            )
        return [(f, msg) for f, msg in pairs]

    def _budget(self) -> int:
        """Evaluations still allowed."""
        if self._max_evals is None:
            return sys.maxsize
        return max(0, self._max_evals - self._nfev)

    def _note_best(self, f: float, x: np.ndarray) -> None:
        if f < self._best_f:
            self._best_f = f
            self._best_x = x.copy()
            self._imp_evals.append(self._nfev)
            self._imp_values.append(f)

    def _to_external(self, u: np.ndarray) -> np.ndarray:
        if not self._any_log:
            return u.copy()
        x = u.copy()
        m = self._is_log
        x[..., m] = np.clip(10.0 ** u[..., m], self._ext_lo[m], self._ext_hi[m])
        return x

    def _initialize(self) -> None:
        self._boundary = self._capture()
        SN, D = self._SN, self._D
        U = self._lo + (self._hi - self._lo) * self._rng.random((SN, D))
        X = self._to_external(U)
        if self._x0 is not None:
            X[0] = self._x0
            U[0] = np.where(self._is_log, np.log10(np.where(self._is_log, self._x0, 1.0)), self._x0)
        self._P = U.tolist()
        self._Xe[...] = X
        n = min(SN, self._budget())
        if self._updating == "deferred":
            values = self._eval_batch(X[:n])
        else:
            safe = SafeObjective(self._func, self._args)
            values = []
            for i in range(n):
                if time.perf_counter() >= self._deadline:
                    break
                f, msg = safe(X[i].copy())
                if msg is not None:
                    self._record_failure(msg)
                if self._memoize:
                    self._remember(X[i].tobytes(), f, msg, _INF)
                values.append(f)
        for i, f in enumerate(values):
            self._nfev += 1
            self._values.append(f)
            self._lower.append(False)
            self._F[i] = f
            self._note_best(f, X[i])
        self._initialized = True
        if len(values) < SN:
            self._stop_reason = "max_evals" if n < SN else "max_time"
            self._history.append(self._best_f)
            return
        self._history.append(self._best_f)
        self._boundary = None
        self._after_cycle(initial=True)

    # ------------------------------------------------------------------------------------------
    # one cycle
    # ------------------------------------------------------------------------------------------
    def _draw_moves(self, targets: np.ndarray):
        rng, n = self._rng, len(targets)
        js = rng.integers(0, self._D, n)
        ks = rng.integers(0, self._SN - 1, n)
        ks += ks >= targets
        phis = rng.uniform(-1.0, 1.0, n)
        return js, ks, phis

    def _probabilities(self) -> np.ndarray:
        F = np.array(self._F)
        # fitness 1/(1+f) for f >= 0 (0 for +inf), 1+|f| for f < 0 (Karaboga's CalculateFitness)
        fit = np.where(F >= 0.0, 1.0 / (1.0 + np.where(F >= 0.0, F, 0.0)), 1.0 + np.abs(F))
        if not fit.max() > 0.0:  # all failed: every source equally likely
            fit = np.ones_like(fit)
        if self._probability == "karaboga":
            return 0.9 * fit / fit.max() + 0.1
        return fit / fit.sum()

    def _select_onlookers(self, p: np.ndarray) -> np.ndarray:
        """Karaboga's onlooker loop: visit i = 0, 1, ... cyclically, place a bee if rand < p_i."""
        SN, rng = self._SN, self._rng
        chosen: list[np.ndarray] = []
        need, start = SN, 0
        block = SN * max(2, math.ceil(1.25 / p.mean()))
        while need > 0:
            r = rng.random(block)
            visits = (start + np.arange(block)) % SN
            hit = visits[r < p[visits]]
            chosen.append(hit[:need])
            need -= min(need, hit.size)
            start = (start + block) % SN
        return np.concatenate(chosen)

    def _cycle(self) -> None:
        self._boundary = self._capture()
        cycle = self._nit + 1
        targets = np.arange(self._SN)
        moves = self._moves_immediate if self._updating == "immediate" else self._moves_deferred
        # employed bees
        if not moves(targets, *self._draw_moves(targets)):
            return self._interrupted(cycle)
        # onlooker bees (probabilities fixed at the phase start, as in Karaboga's code)
        targets = self._select_onlookers(self._probabilities())
        if not moves(targets, *self._draw_moves(targets)):
            return self._interrupted(cycle)
        # scout bee: at most one per cycle
        i = max(range(self._SN), key=self._T.__getitem__)  # first index among ties
        if self._T[i] >= self._limit:
            u = self._lo + (self._hi - self._lo) * self._rng.random(self._D)
            if self._budget() <= 0:
                self._stop_reason = "max_evals"
                return self._interrupted(cycle)
            if time.perf_counter() >= self._deadline:
                self._stop_reason = "max_time"
                return self._interrupted(cycle)
            x = self._to_external(u)
            if self._updating == "deferred":
                (f,) = self._eval_batch(x[None, :])
            else:
                f, msg = SafeObjective(self._func, self._args)(x.copy())
                if msg is not None:
                    self._record_failure(msg)
                if self._memoize:
                    self._remember(x.tobytes(), f, msg, _INF)
            self._nfev += 1
            self._values.append(f)
            self._lower.append(False)
            self._P[i] = u.tolist()
            self._Xe[i] = x
            self._F[i] = f
            self._T[i] = 0
            self._scouts.append((cycle, i))
            self._note_best(f, x)
        self._nit = cycle
        self._history.append(self._best_f)
        self._boundary = None
        self._after_cycle()

    def _interrupted(self, cycle: int) -> None:
        # A partial cycle: report it (nit, history) but keep the boundary state for resuming.
        self._nit = cycle
        self._history.append(self._best_f)
        if self._bar is not None:
            self._bar.update(1)

    def _after_cycle(self, initial: bool = False) -> None:
        if self._history and (len(self._history) < 2 or self._history[-1] < self._history[-2]):
            self._last_improve_cycle = self._nit
        if initial:
            if self._checkpoint is not None:
                self.save(self._checkpoint)
            return
        if self._bar is not None:
            self._bar.update(1)
            self._bar.set_postfix(best=f"{self._best_f:.6g}", refresh=False)
        stop = False
        if self._callback is not None:
            x, fun = self._best()
            try:
                stop = bool(
                    self._callback(OptimizeResult(x=x, fun=fun, nit=self._nit, nfev=self._nfev))
                )
            except StopIteration:
                stop = True
        if self._checkpoint is not None:
            self.save(self._checkpoint)
        if stop:
            self._stop_reason = "callback"

    def _moves_immediate(self, targets, js, ks, phis) -> bool:
        """Canonical moves: each candidate sees every earlier update. False if interrupted."""
        func, args, bounded = self._func, self._args, self._bounded
        memoize = self._memoize
        P, rows, F, T = self._P, self._rows, self._F, self._T
        values, lower = self._values, self._lower
        n_abandoned = self._n_abandoned
        lo, hi = self._lo.tolist(), self._hi.tolist()
        any_log, is_log = self._any_log, self._is_log.tolist()
        elo, ehi = self._ext_lo.tolist(), self._ext_hi.tolist()
        budget = self._budget()
        deadline = self._deadline
        timed = deadline < _INF
        clock = time.perf_counter
        nfev0 = nfev = self._nfev
        best_f = self._best_f
        done = True
        for i, j, k, phi in zip(
            targets.tolist(), js.tolist(), ks.tolist(), phis.tolist(), strict=True
        ):
            if nfev - nfev0 >= budget:
                self._stop_reason = "max_evals"
                done = False
                break
            if timed and clock() >= deadline:
                self._stop_reason = "max_time"
                done = False
                break
            xi = P[i]
            xij = xi[j]
            vj = xij + phi * (xij - P[k][j])  # Karaboga's neighbour move, one coordinate
            if vj < lo[j]:
                vj = lo[j]
            elif vj > hi[j]:
                vj = hi[j]
            ve = vj
            if any_log and is_log[j]:
                ve = min(max(10.0**vj, elo[j]), ehi[j])
            v = rows[i].copy()
            v[j] = ve
            cap = F[i]  # the trial matters only if it beats its source
            hit = None
            if memoize:
                key = v.tobytes()
                hit = self._recall(key, cap)
            if hit is not None:
                f, msg = hit
            else:
                msg = None
                try:
                    f = func(v, *args) if bounded is None else bounded(v, cap, *args)
                    if isinstance(f, str | bytes):
                        raise TypeError(f"objective returned a {type(f).__name__}: {f!r}")
                    f = float(f)
                except Exception as exc:
                    f = _INF
                    msg = f"{type(exc).__name__}: {exc}"
                else:
                    if f - f != 0.0:  # NaN or +-inf
                        msg = f"objective returned {f!r}"
                        f = _INF
                if memoize:
                    self._remember(key, f, msg, _INF if bounded is None else cap)
            if msg is not None:
                self._record_failure(msg)
            nfev += 1
            values.append(f)
            if f < cap:  # strict, as in Karaboga's greedy selection; f is exact here
                lower.append(False)
                F[i] = f
                T[i] = 0
                xi[j] = vj
                rows[i][j] = ve
                if f < best_f:
                    best_f = f
                    self._best_x = rows[i].copy()
                    self._imp_evals.append(nfev)
                    self._imp_values.append(f)
            else:
                T[i] += 1
                # f >= cap: with a bounded evaluation only a lower bound (never used again)
                low = bounded is not None and f < _INF
                lower.append(low)
                n_abandoned += low
        self._nfev = nfev
        self._best_f = best_f
        self._n_abandoned = n_abandoned
        return done

    def _moves_deferred(self, targets, js, ks, phis) -> bool:
        """Batched moves: all candidates from the phase-start population. False if interrupted."""
        if time.perf_counter() >= self._deadline:
            self._stop_reason = "max_time"
            return False
        U = np.array(self._P)
        n_all = len(targets)
        n = min(n_all, self._budget())
        targets, js, ks, phis = targets[:n], js[:n], ks[:n], phis[:n]
        xij = U[targets, js]
        vj = np.minimum(np.maximum(xij + phis * (xij - U[ks, js]), self._lo[js]), self._hi[js])
        ve = vj.copy()
        if self._any_log:
            m = self._is_log[js]
            ve[m] = np.clip(10.0 ** vj[m], self._ext_lo[js[m]], self._ext_hi[js[m]])
        V = self._Xe[targets]
        V[np.arange(n), js] = ve
        Uc = U[targets]
        Uc[np.arange(n), js] = vj
        P, rows, F, T = self._P, self._rows, self._F, self._T
        # Caps are the phase-start values of the sources. A source only improves during the
        # phase, so when a trial is compared its source's value is <= its cap: a value >= cap
        # (perhaps only a lower bound) loses, a value < cap is exact. See docs/optimizer.md.
        caps = None if self._bounded is None else np.array(F)[targets]
        values = self._eval_batch(V, caps)
        for m, (i, f) in enumerate(zip(targets.tolist(), values, strict=True)):
            self._nfev += 1
            self._values.append(f)
            low = caps is not None and bool(caps[m] <= f < _INF)
            self._lower.append(low)
            self._n_abandoned += low
            # Applied in bee order; a later onlooker on the same source is compared with the
            # current value, and if it wins the source becomes that candidate as evaluated
            # (built from the phase-start source), so position and energy always match.
            if f < F[i]:
                F[i] = f
                T[i] = 0
                P[i] = Uc[m].tolist()
                rows[i][:] = V[m]
                if f < self._best_f:
                    self._best_f = f
                    self._best_x = V[m].copy()
                    self._imp_evals.append(self._nfev)
                    self._imp_values.append(f)
            else:
                T[i] += 1
        if n < n_all:
            self._stop_reason = "max_evals"
            return False
        return True


def _copy_rng_state(state):
    if isinstance(state, dict):
        return {k: _copy_rng_state(v) for k, v in state.items()}
    if isinstance(state, np.ndarray):
        return state.copy()
    return state


def _encode(obj):
    if isinstance(obj, dict):
        return {k: _encode(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": obj.tolist(), "dtype": str(obj.dtype)}
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _decode(obj):
    if isinstance(obj, dict):
        if "__ndarray__" in obj:
            return np.array(obj["__ndarray__"], dtype=obj["dtype"])
        return {k: _decode(v) for k, v in obj.items()}
    return obj


def bee_colony(
    func: Callable,
    bounds,
    *,
    args: tuple = (),
    n_sources: int | None = 25,
    colony_size: int | None = None,
    limit: int | str = "auto",
    max_cycles: int | None = 100,
    max_evals: int | None = None,
    max_time: float | None = None,
    target: float | None = None,
    stall_cycles: int | None = None,
    rng=None,
    workers=1,
    vectorized: bool = False,
    updating: str = "immediate",
    probability: str = "karaboga",
    callback: Callable | None = None,
    x0=None,
    scale=None,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    progress: bool = False,
    abandon: bool = True,
    memoize: bool = True,
) -> OptimizeResult:
    """Minimize ``func`` over a box with the Artificial Bee Colony algorithm (Karaboga 2009).

    Parameters
    ----------
    func : callable
        ``func(x, *args) -> float`` with ``x`` of shape ``(D,)`` in user coordinates; with
        ``vectorized=True``, ``func(X, *args) -> (n,)`` with ``X`` of shape ``(n, D)``. NaN,
        +-inf or an exception count as ``+inf`` and as a failed evaluation.
    bounds : sequence of (low, high) or scipy.optimize.Bounds
        Finite box, ``low < high`` per dimension.
    args : tuple
        Extra positional arguments for ``func``.
    n_sources : int
        Number of food sources SN (= employed bees = onlooker bees), >= 2. Default 25.
    colony_size : int, optional
        Alias: colony = 2 x n_sources (Karaboga's NP). Inconsistent values raise.
    limit : int or "auto"
        Abandonment limit; ``"auto"`` is ``n_sources * D``.
    max_cycles, max_evals, max_time, target, stall_cycles
        Stops: cycles; evaluations (checked before every evaluation, never exceeded);
        wall-clock seconds (checked between evaluations, or between batches in deferred mode);
        stop once the best value is ``<= target`` (checked after each cycle); stop after
        ``stall_cycles`` cycles without improvement of the best value.
    rng : None, int or numpy.random.Generator
        Seed or generator; every random draw happens in the calling process.
    workers : int, map-like, distributed.Client or str
        ``1`` serial; ``N > 1`` or ``-1`` process pool; ``f(func, iterable)``; a Dask client or a
        scheduler address. Anything but ``1`` needs ``updating="deferred"``.
    vectorized : bool
        Call ``func`` once per phase with the whole batch (``updating="deferred"``).
    updating : {"immediate", "deferred"}
        Canonical one-bee-at-a-time updating, or batched phases (see ``docs/optimizer.md``).
        With ``workers != 1`` or ``vectorized=True``, "immediate" warns and switches.
    probability : {"karaboga", "paper"}
        Onlooker probabilities ``0.9 fit/max(fit) + 0.1`` (Karaboga's code) or ``fit/sum(fit)``
        (as the paper prints), with ``fit = 1/(1+f)`` for f >= 0 and ``1+|f|`` for f < 0.
    callback : callable, optional
        ``callback(intermediate_result)`` after every cycle, with ``x, fun, nit, nfev``;
        returning True or raising StopIteration stops the run.
    x0 : array_like, optional
        Replaces initial source 0.
    scale : "linear", "log" or a sequence of them, optional
        Per-dimension search scale; "log" searches uniformly in log10 (needs ``low > 0``).
    checkpoint : path, optional
        Write the state after every cycle (atomic replace; ``.npz`` + JSON, no pickle).
    resume : bool
        Continue from ``checkpoint`` if it exists.
    progress : bool
        Show a tqdm progress bar over cycles.
    abandon : bool
        Exact early abandonment (default True): if ``func`` has a method
        ``bounded(x, cap, *args)`` (same shapes as ``func``; with ``vectorized=True`` a batch
        and an array of caps), the employed and onlooker trials are evaluated through it with
        the source's value as the cap. It returns the exact value where that is ``< cap``, else
        any lower bound ``>= cap`` (it may stop early). The run is the same, bit for bit, as
        with ``abandon=False`` (docs/optimizer.md says why); without ``bounded`` this does
        nothing.
    memoize : bool
        Answer repeated points from a memo (default True), if ``func`` has an attribute
        ``deterministic = True`` (the same x always gives the same value; ehss's closed-loop
        objectives declare it). ABC repeats points often: a trial whose neighbour shares the
        changed coordinate, or that is clipped to a bound its source already sits on, is its
        source again (about a third of Table 2's evaluations). A memorised exact value, or a
        memorised lower bound that already reaches the cap, answers without calling
        ``func``; equal rows of one batch are evaluated once. The run is the same as with
        ``memoize=False`` (sources, values, counters, best, every exact entry of the
        histories; an entry flagged as a lower bound may hold another valid lower bound);
        ``n_cached`` counts the evaluations answered this way. The memo is not saved in a
        checkpoint; a resumed run recomputes what it forgot.

    Returns
    -------
    scipy.optimize.OptimizeResult
        ``x, fun, nfev, nit, success, message, stop_reason, population,
        population_energies, trials, history`` (best after initialisation and after every
        cycle, ``nit + 1`` entries), ``history_evals`` (best after every evaluation, ``nfev``
        entries), ``history_values`` (the value of every evaluation, ``nfev`` entries),
        ``history_is_lower_bound`` (True where that value is only a lower bound, from a
        bounded evaluation that lost its greedy selection), ``n_abandoned`` (how many such),
        ``n_cached`` (evaluations answered from the memo, counted in ``nfev``), ``scouts``
        ((cycle, index) pairs), ``n_failed`` and ``first_error``.
    """
    with BeeColonySolver(
        func,
        bounds,
        args=args,
        n_sources=n_sources,
        colony_size=colony_size,
        limit=limit,
        max_cycles=max_cycles,
        max_evals=max_evals,
        max_time=max_time,
        target=target,
        stall_cycles=stall_cycles,
        rng=rng,
        workers=workers,
        vectorized=vectorized,
        updating=updating,
        probability=probability,
        callback=callback,
        x0=x0,
        scale=scale,
        checkpoint=checkpoint,
        resume=resume,
        progress=progress,
        abandon=abandon,
        memoize=memoize,
    ) as solver:
        return solver.solve()
