"""Validated arguments of :class:`ehss.optimize.BeeColonySolver`.

:meth:`SolverOptions.from_arguments` checks every argument of :func:`ehss.optimize.bee_colony`
(one small helper per group: geometry, colony, stops, modes, back-end, start point,
checkpoint) and returns a frozen :class:`SolverOptions`. A bad argument raises a
``ValueError`` that names it; the checks run in the order of the signature, so of several bad
arguments the first one is reported.
"""

from __future__ import annotations

import math
import os
import pickle
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import Bounds

from ._backends import SafeObjective, _is_dask_client

UPDATING = ("immediate", "deferred")
PROBABILITY = ("karaboga", "paper")
SCALES = ("linear", "log")
# The largest colony checked up front: its population, energies and per-evaluation records
# are held in memory (about 100 bytes per source and dimension and cycle).
MAX_SOURCES = 1_000_000
_PKG_DIR = os.path.dirname(os.path.abspath(__file__))


def user_stacklevel() -> int:
    """Stack level of the first frame outside this package (so warnings point at the caller)."""
    level, frame = 1, sys._getframe(1)
    while frame is not None and os.path.dirname(os.path.abspath(frame.f_code.co_filename)) == (
        _PKG_DIR
    ):
        frame = frame.f_back
        level += 1
    return level


def is_int(value) -> bool:
    """An integer that is not a bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def parse_bounds(bounds) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` arrays of a finite box given as pairs or as ``scipy.optimize.Bounds``."""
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
        if not math.isfinite(high - low):  # the search steps in multiples of the width
            raise ValueError(f"bounds[{d}] must have a finite width high - low, got "
                             f"({low!r}, {high!r})")  # fmt: skip
        lo.append(low)
        hi.append(high)
    return np.array(lo), np.array(hi)


def _check_flag(name: str, value) -> None:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")


def _parse_scales(scale, ext_lo: np.ndarray, ext_hi: np.ndarray) -> list[str]:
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
        if s not in SCALES:
            raise ValueError(f"scale[{d}] must be one of {SCALES}, got {s!r}")
        if s == "log" and ext_lo[d] <= 0.0:
            raise ValueError(
                f"bounds[{d}] must satisfy low > 0 for scale[{d}]='log', "
                f"got ({ext_lo[d]!r}, {ext_hi[d]!r})"
            )
    return scales


def _parse_colony(n_sources, colony_size) -> int:
    """The number of food sources SN (``colony_size`` is Karaboga's NP = 2 SN)."""
    if colony_size is not None:
        if not is_int(colony_size) or colony_size < 4 or colony_size % 2:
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
    if not is_int(n_sources) or n_sources < 2:
        raise ValueError(f"n_sources must be an int >= 2, got {n_sources!r}")
    if n_sources > MAX_SOURCES:
        raise ValueError(f"n_sources must be <= {MAX_SOURCES} (colony_size <= {2 * MAX_SOURCES}"
                         f"; the state grows with it), got {n_sources!r}")  # fmt: skip
    return int(n_sources)


def _parse_limit(limit, SN: int, D: int) -> int:
    if isinstance(limit, str):
        if limit != "auto":
            raise ValueError(f"limit must be 'auto' or an int >= 1, got {limit!r}")
        return SN * D
    if not is_int(limit) or limit < 1:
        raise ValueError(f"limit must be 'auto' or an int >= 1, got {limit!r}")
    return int(limit)


def _parse_stops(max_cycles, max_evals, max_time, target, stall_cycles) -> tuple:
    """``(max_cycles, max_evals, max_time [s] or None, target or None, stall_cycles)``."""
    if max_cycles is not None and (not is_int(max_cycles) or max_cycles < 0):
        raise ValueError(f"max_cycles must be an int >= 0 or None, got {max_cycles!r}")
    if max_evals is not None and (not is_int(max_evals) or max_evals < 0):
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
    if stall_cycles is not None and (not is_int(stall_cycles) or stall_cycles < 1):
        raise ValueError(f"stall_cycles must be an int >= 1 or None, got {stall_cycles!r}")
    if max_cycles is None and all(s is None for s in (max_evals, max_time, target, stall_cycles)):
        raise ValueError(
            "max_cycles may be None only when another stop (max_evals, max_time, target, "
            "stall_cycles) is given, got max_cycles=None and no other stop"
        )
    max_time = None if max_time is None else float(max_time)
    return max_cycles, max_evals, max_time, target, stall_cycles


def _parse_updating(updating, probability, vectorized: bool, workers) -> str:
    """The control flow; parallel or vectorized evaluation switches to "deferred" (warns)."""
    if updating not in UPDATING:
        raise ValueError(f"updating must be one of {UPDATING}, got {updating!r}")
    if probability not in PROBABILITY:
        raise ValueError(f"probability must be one of {PROBABILITY}, got {probability!r}")
    parallel = not (is_int(workers) and workers == 1)
    if updating == "immediate" and (parallel or vectorized):
        why = "vectorized=True" if vectorized else f"workers={workers!r}"
        warnings.warn(
            f"{why} needs batched evaluation; switching from updating='immediate' to "
            "updating='deferred' (see docs/optimizer.md for how they differ). Pass "
            "updating='deferred' to silence this warning.",
            UserWarning,
            stacklevel=user_stacklevel(),
        )
        updating = "deferred"
    return updating


def _check_workers(workers, vectorized: bool, func: Callable, args: tuple) -> None:
    parallel = not (is_int(workers) and workers == 1)
    if vectorized and parallel:
        raise ValueError(
            f"workers must be 1 when vectorized=True (the vectorized func receives the whole "
            f"batch), got workers={workers!r}"
        )
    if not (
        is_int(workers) or isinstance(workers, str) or callable(workers) or _is_dask_client(workers)
    ) or (is_int(workers) and workers != -1 and workers < 1):
        raise ValueError(
            "workers must be an int >= 1, -1, a map-like callable, a distributed.Client or "
            f"a scheduler address string, got {workers!r}"
        )
    if is_int(workers) and workers != 1:
        # A process pool pickles func: fail here, not in a hung pool (Dask uses
        # cloudpickle, which takes lambdas).
        try:
            pickle.dumps(SafeObjective(func, args))
        except Exception as exc:
            raise ValueError(
                f"func (and args) must be picklable for workers={workers!r}, a process "
                f"pool; got {func!r} ({type(exc).__name__}: "
                f"{exc}). Define the function at module level (not a lambda or a nested "
                "function) or use workers=1"
            ) from None
        _check_rebuildable(func, workers)


def _check_rebuildable(func: Callable, workers) -> None:
    """A pool worker (forkserver or spawn, see ``pool_context``) imports ``func`` by name: a
    function of a ``__main__`` without a file (a script on standard input, ``python -c``,
    an interactive session) cannot be found there."""
    target = getattr(func, "func", func)  # functools.partial
    if getattr(target, "__module__", None) != "__main__":
        return
    path = getattr(sys.modules.get("__main__"), "__file__", None)
    if path is None or not os.path.isfile(path):  # python - sets __file__ = "<stdin>"
        raise ValueError(
            f"func {getattr(target, '__qualname__', target)!r} is defined in a __main__ "
            f"without a file (standard input, python -c or an interactive session): the "
            f"worker processes of workers={workers!r} cannot import it. Put it in a module or "
            "a script file, or use workers=1"
        )


def _parse_x0(x0, ext_lo: np.ndarray, ext_hi: np.ndarray) -> np.ndarray | None:
    if x0 is None:
        return None
    D = ext_lo.size
    x0 = np.array(x0, dtype=float)
    if x0.shape != (D,):
        raise ValueError(f"x0 must have shape ({D},) to match bounds, got {x0.shape}")
    bad = np.flatnonzero(~((x0 >= ext_lo) & (x0 <= ext_hi)))
    if bad.size:
        d = int(bad[0])
        raise ValueError(
            f"x0[{d}] must lie in bounds[{d}] = ({ext_lo[d]!r}, {ext_hi[d]!r}), got {x0[d]!r}"
        )
    return x0


def _parse_checkpoint(checkpoint, resume) -> Path | None:
    if resume and checkpoint is None:
        raise ValueError("resume must be False when checkpoint is None, got resume=True")
    if checkpoint is None:
        return None
    path = Path(checkpoint)
    folder = path.parent
    if not folder.is_dir():
        raise ValueError(
            f"checkpoint must be a file in an existing folder, got {str(checkpoint)!r}: "
            f"folder {str(folder)!r} does not exist"
        )
    if path.is_dir():
        raise ValueError(f"checkpoint must be a file path, got folder {str(checkpoint)!r}")
    return path


@dataclass(frozen=True)
class SolverOptions:
    """The checked arguments of :func:`ehss.optimize.bee_colony`.

    The search box has external (user) coordinates ``ext_lo, ext_hi`` and internal (search)
    coordinates ``lo, hi``: log10 of the external ones where ``is_log``, the same elsewhere.
    """

    func: Callable
    args: tuple
    bounded: Callable | None  # func.bounded where abandonment is on and func offers it
    memoize: bool  # memoize=True and func declares itself deterministic
    ext_lo: np.ndarray
    ext_hi: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    is_log: np.ndarray
    scales: list[str]
    n_sources: int
    limit: int
    max_cycles: int | None
    max_evals: int | None
    max_time: float | None  # [s]
    target: float | None
    stall_cycles: int | None
    updating: str
    probability: str
    vectorized: bool
    workers: object
    callback: Callable | None
    x0: np.ndarray | None
    checkpoint: Path | None
    resume: bool
    progress: bool

    @property
    def dim(self) -> int:
        """Number of dimensions D."""
        return self.ext_lo.size

    @classmethod
    def from_arguments(
        cls,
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
    ) -> SolverOptions:
        """Check the arguments of :func:`ehss.optimize.bee_colony` (all but ``rng``)."""
        if not callable(func):
            raise ValueError(f"func must be callable, got {func!r}")
        args = tuple(args) if isinstance(args, (tuple, list)) else (args,)
        _check_flag("abandon", abandon)
        # Early abandonment through the objective's own bounded evaluation (exact; see
        # docs/optimizer.md): only where func offers it.
        bounded = getattr(func, "bounded", None) if abandon else None
        _check_flag("memoize", memoize)
        # Repeated points answered from a memo (exact; docs/optimizer.md): only where func
        # declares itself deterministic.
        memoize = bool(memoize) and getattr(func, "deterministic", False) is True
        ext_lo, ext_hi = parse_bounds(bounds)
        scales = _parse_scales(scale, ext_lo, ext_hi)
        is_log = np.array([s == "log" for s in scales])
        SN = _parse_colony(n_sources, colony_size)
        limit = _parse_limit(limit, SN, ext_lo.size)
        stops = _parse_stops(max_cycles, max_evals, max_time, target, stall_cycles)
        vectorized = bool(vectorized)
        updating = _parse_updating(updating, probability, vectorized, workers)
        _check_workers(workers, vectorized, func, args)
        if callback is not None and not callable(callback):
            raise ValueError(f"callback must be callable or None, got {callback!r}")
        x0 = _parse_x0(x0, ext_lo, ext_hi)
        checkpoint = _parse_checkpoint(checkpoint, resume)
        return cls(
            func=func,
            args=args,
            bounded=bounded if callable(bounded) else None,
            memoize=memoize,
            ext_lo=ext_lo,
            ext_hi=ext_hi,
            lo=np.where(is_log, np.log10(np.where(is_log, ext_lo, 1.0)), ext_lo),
            hi=np.where(is_log, np.log10(np.where(is_log, ext_hi, 1.0)), ext_hi),
            is_log=is_log,
            scales=scales,
            n_sources=SN,
            limit=limit,
            max_cycles=stops[0],
            max_evals=stops[1],
            max_time=stops[2],
            target=stops[3],
            stall_cycles=stops[4],
            updating=updating,
            probability=probability,
            vectorized=vectorized,
            workers=workers,
            callback=callback,
            x0=x0,
            checkpoint=checkpoint,
            resume=bool(resume),
            progress=bool(progress),
        )
