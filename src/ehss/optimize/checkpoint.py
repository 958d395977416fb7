"""Checkpoints of :class:`ehss.optimize.BeeColonySolver`: state, files, resuming.

See ``docs/optimizer.md``, section "Checkpoints and resuming". A state is taken at a cycle
boundary and holds plain arrays and JSON types only: the population (internal and external
coordinates), energies, trial counters, best point, counters, the histories, the scouts and
the generator's state. Its ``config`` (number of sources, dimension, bounds, scales, limit,
control flow, probabilities) identifies the problem: a state is refused by a solver whose
config differs, so a checkpoint of another problem cannot be resumed by mistake.

A file is an ``.npz`` archive (no pickle) of the state's arrays plus one JSON string
``meta`` for the scalars, written to a temporary file in the same folder and moved into
place, so a crash never leaves a half-written checkpoint.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

__all__ = ["STATE_VERSION", "CheckpointMixin", "read_state", "write_state"]

STATE_VERSION = 2  # 2: per-evaluation values, lower-bound flags, n_abandoned


def copy_rng_state(state):
    """Deep copy of a ``numpy.random.BitGenerator.state`` dict."""
    if isinstance(state, dict):
        return {k: copy_rng_state(v) for k, v in state.items()}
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


def write_npz(path: str | os.PathLike, state: dict) -> None:
    """Write ``state`` to ``path`` atomically: its arrays in an ``.npz``, everything else as
    one JSON entry ``meta`` (no pickle). Used by every checkpoint of the package's
    optimizers."""
    arrays = {k: v for k, v in state.items() if isinstance(v, np.ndarray)}
    meta = {k: v for k, v in state.items() if not isinstance(v, np.ndarray)}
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


def read_npz(path: str | os.PathLike) -> dict:
    """The state written by :func:`write_npz`; ``ValueError`` for an unreadable file."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            state = {k: data[k] for k in data.files if k != "meta"}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(
            f"checkpoint {str(path)!r} is unreadable ({type(exc).__name__}: {exc}); "
            "delete it to start afresh or pass resume=False"
        ) from None
    state.update(meta)
    return state


def write_state(path: str | os.PathLike, state: dict) -> None:
    """Write a bee colony's state dict to ``path`` (:func:`write_npz`)."""
    state = dict(state)
    state["best_f"] = repr(state["best_f"])  # keeps inf exact and JSON strict
    state["rng_state"] = _encode(state["rng_state"])
    write_npz(path, state)


def read_state(path: str | os.PathLike) -> dict:
    """The state dict written by :func:`write_state`; ``ValueError`` for an unreadable file."""
    state = read_npz(path)
    state["best_f"] = float(state["best_f"])
    state["rng_state"] = _decode(state["rng_state"])
    return state


class CheckpointMixin:
    """State capture and restore of :class:`~ehss.optimize.BeeColonySolver`.

    The solver provides the attributes read here (``_SN``, ``_D``, the population ``_P``,
    ``_Xe``, ``_F``, ``_T``, the counters and histories, ``_rng``, ``_boundary``) and
    ``_reset_state()``.
    """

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
        """What identifies the problem and the control flow of a state."""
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
            "seed": getattr(self, "_seed", None),
        }

    def state_dict(self) -> dict:
        """The whole optimizer state at the last cycle boundary, as plain arrays and JSON types.

        If the run stopped inside a cycle (``max_evals`` or ``max_time``), the state is that
        of the start of the interrupted cycle: resuming repeats that cycle exactly.
        """
        s = self._boundary if self._boundary is not None else self._capture()
        return {
            "version": STATE_VERSION,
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
            "rng_state": copy_rng_state(s["rng"]),
        }

    def _check_state(self, state: dict) -> None:
        if state.get("version") not in (1, STATE_VERSION):
            raise ValueError(
                f"state version must be 1 or {STATE_VERSION}, got {state.get('version')!r}"
            )
        mine, theirs = self._config(), state["config"]
        for key, value in mine.items():
            if key == "seed" and (value is None or theirs.get(key) is None):
                continue  # a Generator, not a seed, on one side: nothing to compare
            if theirs.get(key) != value:
                raise ValueError(
                    f"state was written for {key}={theirs.get(key)!r}, but this solver has "
                    f"{key}={value!r}"
                )

    def load_state_dict(self, state: dict) -> None:
        """Restore a state produced by :meth:`state_dict` (same problem and control flow)."""
        self._check_state(state)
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
        self._rng.bit_generator.state = copy_rng_state(rng_state)

    def save(self, path: str | os.PathLike) -> None:
        """Write :meth:`state_dict` to ``path`` (``.npz`` + JSON, no pickle) atomically."""
        write_state(path, self.state_dict())

    def load(self, path: str | os.PathLike) -> None:
        """Restore a state written by :meth:`save`."""
        self.load_state_dict(read_state(path))
