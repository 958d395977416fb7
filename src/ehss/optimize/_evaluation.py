"""Evaluation of candidate points for :class:`ehss.optimize.BeeColonySolver`.

Where a batch of candidates is evaluated (in process, a process pool, Dask, or one vectorized
call: :mod:`ehss.optimize._backends`), how a failed evaluation counts (``+inf``, one warning;
docs/optimizer.md, section "Failed evaluations") and the memo of repeated points (exact;
docs/optimizer.md, section "Repeated points: the memo").
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ._backends import SafeObjective, make_map
from ._options import user_stacklevel as _user_stacklevel

_INF = math.inf
_MEMO_SIZE = 1_000_000  # points the memo keeps (about 200 MB at most; the oldest go first)


class EvaluationMixin:
    """Batch evaluation, failures and the memo of :class:`~ehss.optimize.BeeColonySolver`.

    The solver provides ``_func``, ``_args``, ``_bounded``, ``_vectorized``, ``_workers``,
    ``_memoize``, the back-end ``_map`` / ``_map_owned``, the memo ``_memo`` and the counters
    ``_n_cached``, ``_n_failed`` and ``_first_error``.
    """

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
