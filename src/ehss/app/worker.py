"""The page's computations in processes of their own, so the server never waits on them.

The compiled kernels hold the GIL for the whole of a run, so a thread would not keep the
page responsive while a slow or unstable candidate runs: every evaluation goes to one
spawned worker process (:class:`Evaluator`, requests coalesced by the page), and a tuning
run to another (:class:`TuningJob`), which the page polls and may stop at any time
(docs/app.md, section 'Responsiveness').
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ..io import write_json_atomic

__all__ = ["Evaluator", "TuningJob", "read_progress", "tuning_plants"]

_ENGINE = None  # the worker process's Engine (set by _init)


def _exit_with_parent(parent: int) -> None:
    """End this process once its parent is gone (killed, or stopped without closing it)."""
    import os
    import threading

    def watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watch, daemon=True, name="ehss-app-parent-watch").start()


def _init(engine, parent: int) -> None:
    global _ENGINE
    _ENGINE = engine
    _exit_with_parent(parent)


def _evaluate(state):
    return _ENGINE.evaluate(state)


def _save(state, folder):
    return _ENGINE.save(state, folder)


class Evaluator:
    """One spawned worker process holding the page's :class:`~ehss.app.engine.Engine`.

    :meth:`submit` returns a ``concurrent.futures.Future`` of ``Engine.evaluate(state)``; a
    worker that died (it never should) is replaced on the next call.
    """

    def __init__(self, engine):
        self.engine = engine
        self._pool = None
        self._start()

    def _start(self) -> None:
        self._pool = ProcessPoolExecutor(
            max_workers=1, mp_context=mp.get_context("spawn"), initializer=_init,
            initargs=(self.engine, os.getpid()),
        )  # fmt: skip

    def submit(self, state):
        from concurrent.futures.process import BrokenProcessPool

        try:
            return self._pool.submit(_evaluate, state)
        except BrokenProcessPool:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._start()
            return self._pool.submit(_evaluate, state)

    def submit_save(self, state, folder):
        """A Future of ``Engine.save(state, folder)`` (it simulates once, so off the page)."""
        return self._pool.submit(_save, state, folder)

    def close(self) -> None:
        """Stop the worker now (a run in flight is abandoned)."""
        procs = list(getattr(self._pool, "_processes", {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            p.terminate()


def tuning_plants(problem):
    """The plants a tuning runs on: the scenarios of the problem's uncertainty set where its
    aggregate is not nominal, else the nominal plant (what ``ehss tune`` does)."""
    if problem.uncertainty is None or problem.aggregate.kind == "nominal":
        return [problem.plant]
    return problem.uncertainty.sample().plants(problem.plant)


def _tune(problem, folder: str, parent: int) -> None:
    """Run the problem's optimizer (:func:`ehss.tuning.solve`, the run ``ehss tune`` makes)
    and write ``result.json`` into ``folder``; the ABC's checkpoint there is the progress."""
    from ..tuning.run import controller_with, solve

    _exit_with_parent(parent)
    folder = Path(folder)
    t0 = time.perf_counter()
    try:
        ckpt = folder / "optimizer.ckpt.npz"
        res = solve(problem, tuning_plants(problem), workers=1, checkpoint=ckpt)
        ctrl = controller_with(problem, res.x)
        out = {
            "ok": True,
            "x": [float(v) for v in res.x],
            "names": list(problem.names),
            "tunables": dict(zip(ctrl.tunable_names(), map(float, ctrl.tunable_vector()),
                                 strict=True)),  # fmt: skip
            "fun": float(res.fun),
            "nfev": int(res.nfev),
            "nit": int(res.nit),
            "history": [float(v) for v in np.asarray(res.history, dtype=float)],
            "wall_s": time.perf_counter() - t0,
        }
    except Exception as exc:  # the page shows it; the server process is not touched
        out = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    write_json_atomic(folder / "result.json", out)


def read_progress(folder) -> dict | None:
    """(cycle, evaluations, best-so-far history) from the ABC's checkpoint, None before the
    first cycle or for an optimizer that keeps none."""
    path = Path(folder) / "optimizer.ckpt.npz"
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            history = z["history"] if "history" in z.files else np.array(meta.get("history", []))
    except (OSError, ValueError, KeyError, EOFError):
        return None  # being replaced right now: the next poll reads it
    return {
        "nit": int(meta.get("nit", 0)),
        "nfev": int(meta.get("nfev", 0)),
        "history": [float(v) for v in np.asarray(history, dtype=float)],
    }


class TuningJob:
    """A tuning run in a spawned process; :meth:`poll` says how far it is."""

    def __init__(self, problem):
        self.problem = problem
        self.folder = Path(tempfile.mkdtemp(prefix="ehss-app-tune-"))
        self.started = time.monotonic()
        self._proc = mp.get_context("spawn").Process(
            target=_tune, args=(problem, str(self.folder), os.getpid()), daemon=True
        )
        self._proc.start()

    def fraction(self, progress: dict | None) -> float:
        """Share of the budget spent [1] (cycles, evaluations or seconds, what bounds it)."""
        o = self.problem.optimizer
        if progress is not None and o.max_cycles:
            return min(1.0, progress["nit"] / o.max_cycles)
        if progress is not None and o.max_evals:
            return min(1.0, progress["nfev"] / o.max_evals)
        if o.max_time:
            return min(1.0, (time.monotonic() - self.started) / o.max_time)
        return math.nan

    def poll(self) -> dict:
        """``{"done": bool, "result": dict | None, "progress": dict | None, "fraction"}``."""
        result_path = self.folder / "result.json"
        progress = read_progress(self.folder)
        if result_path.exists():
            result = json.loads(result_path.read_text(encoding="utf-8"))
            return {"done": True, "result": result, "progress": progress, "fraction": 1.0}
        if not self._proc.is_alive():
            code = self._proc.exitcode
            return {"done": True, "result": {"ok": False, "error": f"the tuning process "
                    f"ended with exit code {code} before it finished"},
                    "progress": progress, "fraction": self.fraction(progress)}  # fmt: skip
        return {"done": False, "result": None, "progress": progress,
                "fraction": self.fraction(progress)}  # fmt: skip

    def stop(self) -> None:
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(5)
