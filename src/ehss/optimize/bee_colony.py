"""Artificial Bee Colony (Karaboga 2005/2009) with a scipy-like interface.

Tunes the controller gains (lambda and gamma_a); see docs/interpretations.md, section 6 (ABC)
and ``docs/optimizer.md``. The arguments are checked in :mod:`ehss.optimize._options`, the
checkpoints are written and read by :mod:`ehss.optimize.checkpoint`, the candidates are
evaluated by :mod:`ehss.optimize._evaluation`.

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

import math
import os
import sys
import time
from collections.abc import Callable

import numpy as np
from scipy.optimize import OptimizeResult

from ._backends import SafeObjective
from ._evaluation import EvaluationMixin
from ._options import SolverOptions
from .checkpoint import CheckpointMixin

__all__ = ["bee_colony", "BeeColonySolver"]

_INF = math.inf


class BeeColonySolver(CheckpointMixin, EvaluationMixin):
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
        opts = SolverOptions.from_arguments(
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
        )
        self._options = opts
        self._func, self._args = opts.func, opts.args
        self._bounded, self._memoize = opts.bounded, opts.memoize
        # problem geometry: external (user) bounds, internal (search) bounds
        self._D = opts.dim
        self._ext_lo, self._ext_hi = opts.ext_lo, opts.ext_hi
        self._lo, self._hi, self._is_log = opts.lo, opts.hi, opts.is_log
        self._scales = opts.scales
        self._any_log = bool(opts.is_log.any())
        # colony, stops, modes
        self._SN = opts.n_sources
        self._limit = opts.limit
        self._max_cycles, self._max_evals = opts.max_cycles, opts.max_evals
        self._max_time, self._target = opts.max_time, opts.target
        self._stall_cycles = opts.stall_cycles
        self._updating, self._probability = opts.updating, opts.probability
        self._vectorized = opts.vectorized
        self._workers = opts.workers
        self._map = None
        self._map_owned = False
        self._callback = opts.callback
        self._x0 = opts.x0
        self._checkpoint = opts.checkpoint
        self._progress = opts.progress
        self._bar = None

        self._rng = np.random.default_rng(rng)
        # an integer seed is part of a checkpoint's identity: resuming under another seed
        # would continue the old random stream (checkpoint.CheckpointMixin._config)
        self._seed = int(rng) if isinstance(rng, int | np.integer) else None
        self._reset_state()
        if opts.resume and self._checkpoint.exists():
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
