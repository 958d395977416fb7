"""Evaluation back-ends for :mod:`ehss.optimize.bee_colony`.

Every back-end has the shape of the builtin ``map``: ``backend(func, iterable) -> list``. The
optimizer hands it a picklable, exception-safe wrapper (:class:`SafeObjective`) and a list of
candidate vectors, and gets back ``(value, error_message)`` pairs in input order. Random numbers
never leave the driver, so a back-end only changes *where* the candidates are evaluated, never
*which* candidates are evaluated: the same seed gives the same run on any back-end.

Back-ends
---------
``SerialMap``
    Evaluate in the calling process (the default for ``workers=1``).
``ProcessPoolMap``
    A :class:`concurrent.futures.ProcessPoolExecutor` created once per solve, fed in contiguous
    chunks (one chunk per worker per batch). ``workers=N`` (``-1``: all usable cores).
``DaskMap``
    A ``distributed.Client`` (or a scheduler address such as ``"tcp://10.0.0.5:8786"``). Each
    batch is cut into one contiguous chunk per worker; chunk ``c`` is submitted to worker ``c``
    (other workers may take it over if that one dies), results are gathered in order. Dask is
    imported only here and only when asked for.
any callable
    ``workers=pool.map`` or any ``f(func, iterable)`` returning values in order.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
import uuid
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np

__all__ = ["SafeObjective", "SerialMap", "ProcessPoolMap", "DaskMap", "make_map",
           "connect_scheduler"]  # fmt: skip

_DASK_HINT = "install with pip install 'ehss[dask]'"


class SafeObjective:
    """Picklable wrapper ``x -> (float value, error message or None)``.

    An exception, a NaN, an infinity or a value that is not a real scalar becomes
    ``(inf, message)``: a failed evaluation is data for the optimizer, never a crash.
    With ``capped=True`` the item is a row ``[x..., cap]`` and ``func`` is a bounded
    evaluation ``func(x, cap, *args)`` (the objective protocol of docs/optimizer.md).
    """

    __slots__ = ("func", "args", "capped")

    def __init__(self, func: Callable, args: tuple = (), capped: bool = False):
        self.func = func
        self.args = tuple(args)
        self.capped = bool(capped)

    def __call__(self, x) -> tuple[float, str | None]:
        try:
            if self.capped:
                value = self.func(np.array(x[:-1], dtype=float), float(x[-1]), *self.args)
            else:
                value = self.func(x, *self.args)
            if isinstance(value, str | bytes | bool | np.bool_):  # float() would take them
                return math.inf, f"objective returned a {type(value).__name__}: {value!r}"
            f = float(value)
        except Exception as exc:  # the objective's own failure is recorded, not raised
            return math.inf, f"{type(exc).__name__}: {exc}"
        if f - f != 0.0:  # NaN or +-inf
            return math.inf, f"objective returned {f!r}"
        return f, None

    def __getstate__(self):
        return (self.func, self.args, self.capped)

    def __setstate__(self, state):
        self.func, self.args, self.capped = state


def _map_chunk(func: Callable, chunk: np.ndarray) -> list:
    """Evaluate the rows of one chunk (runs on a worker)."""
    return [func(row) for row in chunk]


def _split(n: int, parts: int) -> list[tuple[int, int]]:
    """Contiguous ``[start, stop)`` ranges of nearly equal size, none empty."""
    parts = max(1, min(parts, n))
    q, r = divmod(n, parts)
    out, start = [], 0
    for c in range(parts):
        stop = start + q + (1 if c < r else 0)
        out.append((start, stop))
        start = stop
    return out


class SerialMap:
    """In-process evaluation, one candidate after the other."""

    n_workers = 1

    def __call__(self, func: Callable, iterable: Iterable) -> list:
        return [func(x) for x in iterable]

    def close(self) -> None:
        """Nothing to release."""


def pool_context():
    """The start method of the package's process pools: forkserver (else spawn), not fork:
    a parent that already ran numba's OpenMP-parallel kernels cannot fork safely (GNU OpenMP
    terminates the child)."""
    return multiprocessing.get_context(
        "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    )


def _cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def _ignore_sigint() -> None:
    """In a pool worker: Ctrl-C reaches the whole process group; the parent handles it (one
    line, the pool shut down), so a worker does not print a traceback of its own."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pool_worker(n_threads: int) -> None:
    """A pool worker: Ctrl-C left to the parent, and its share of the cores as numba threads
    (the pool is the parallelism: N processes each with every core's threads oversubscribe
    the machine; each row's result is the same with any thread count)."""
    import numba

    _ignore_sigint()
    numba.set_num_threads(max(1, min(n_threads, numba.config.NUMBA_NUM_THREADS)))


class ProcessPoolMap:
    """A process pool created once and fed one contiguous chunk per worker per batch.

    Parameters
    ----------
    n_workers : int
        Number of processes; ``-1`` uses every core this process may run on.
    """

    def __init__(self, n_workers: int):
        if n_workers == -1:
            n_workers = _cores()
        self.n_workers = int(n_workers)
        self._pool: ProcessPoolExecutor | None = None

    def _ensure(self) -> ProcessPoolExecutor:
        if self._pool is None:
            share = max(1, _cores() // self.n_workers)
            self._pool = ProcessPoolExecutor(max_workers=self.n_workers, mp_context=pool_context(),
                                             initializer=_pool_worker,
                                             initargs=(share,))  # fmt: skip
        return self._pool

    def __call__(self, func: Callable, iterable: Iterable) -> list:
        items = list(iterable)
        if not items:
            return []
        chunksize = max(1, math.ceil(len(items) / self.n_workers))
        try:
            return list(self._ensure().map(func, items, chunksize=chunksize))
        except BrokenProcessPool as exc:
            # A worker died (segfault, OOM kill): the batch counts as failed, the pool is rebuilt.
            self.close()
            msg = f"worker process died: {exc}"
            return [(math.inf, msg)] * len(items)

    def close(self) -> None:
        """Shut the pool down (idempotent)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskMap:
    """Evaluate on a Dask distributed cluster, one contiguous chunk per worker per batch.

    Parameters
    ----------
    client : distributed.Client or str
        A connected client (left open on :meth:`close`) or a scheduler address such as
        ``"tcp://127.0.0.1:8786"`` (a client is opened here and closed on :meth:`close`).
    """

    refresh_s = 5.0  # seconds between refreshes of the worker list
    connect_timeout_s = 10.0  # seconds to wait for a scheduler given as an address

    def __init__(self, client):
        try:
            import distributed
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError(
                f"workers={client!r} asks for a Dask cluster but dask.distributed is not "
                f"installed; {_DASK_HINT}"
            ) from exc
        self._worker_list: list[str] = []
        self._worker_time = -math.inf
        if isinstance(client, str):
            try:
                self._client = distributed.Client(client, timeout=self.connect_timeout_s)
            except (OSError, TimeoutError) as exc:
                raise ValueError(
                    f"workers={client!r}: no Dask scheduler answered within "
                    f"{self.connect_timeout_s:g} s ({type(exc).__name__}); check the address"
                ) from None
            self._owned = True
        else:
            self._client = client
            self._owned = False

    @property
    def client(self):
        """The ``distributed.Client`` in use."""
        return self._client

    def _workers(self) -> list[str]:
        # The worker list costs a scheduler round trip; refresh it at most every few seconds.
        # A worker that left meanwhile is harmless: its chunk may run on another worker.
        now = time.monotonic()
        if self._worker_list and now - self._worker_time < self.refresh_s:
            return self._worker_list
        workers = sorted(self._client.scheduler_info()["workers"])
        if not workers:
            # Waiting is legitimate (batch jobs queued on a cluster), silence is not: say so.
            import sys

            print(f"[ehss] waiting for a Dask worker to join the scheduler at "
                  f"{self._client.scheduler.address} ...", file=sys.stderr, flush=True)
            self._client.wait_for_workers(1)
            workers = sorted(self._client.scheduler_info()["workers"])
        self._worker_list, self._worker_time = workers, now
        return workers

    @property
    def n_workers(self) -> int:
        """Number of workers currently known to the scheduler."""
        return len(self._workers())

    def __call__(self, func: Callable, iterable: Iterable) -> list:
        items = list(iterable)
        if not items:
            return []
        workers = self._workers()
        batch = np.asarray(items)
        tag = uuid.uuid4().hex
        futures = []
        for c, (start, stop) in enumerate(_split(len(items), len(workers))):
            futures.append(
                self._client.submit(
                    _map_chunk,
                    func,
                    batch[start:stop],
                    key=f"ehss-bee-colony-{tag}-{c}",
                    workers=[workers[c]],
                    allow_other_workers=True,
                    pure=False,
                )
            )
        out: list = []
        for part in self._client.gather(futures):
            out.extend(part)
        return out

    def close(self) -> None:
        """Close the client if this object opened it."""
        if self._owned and self._client is not None:
            self._client.close()
            self._client = None


def connect_scheduler(address: str, timeout_s: float = 10.0):
    """A ``distributed.Client`` on ``address``, or a one-line ValueError that names
    ``--scheduler`` and the address after ``timeout_s`` seconds (the command line's
    ``--scheduler``/``--scheduler-timeout`` of ``ehss tune`` and ``ehss reproduce``)."""
    if not (isinstance(timeout_s, int | float) and not isinstance(timeout_s, bool)
            and math.isfinite(timeout_s) and timeout_s > 0):  # fmt: skip
        raise ValueError(f"--scheduler-timeout must be a number of seconds > 0, got {timeout_s!r}")
    try:
        import distributed
    except ImportError:
        raise ValueError(f"--scheduler {address!r} needs dask.distributed; {_DASK_HINT}") from None
    try:
        return distributed.Client(address, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(
            f"--scheduler {address!r}: no Dask scheduler answered within {timeout_s:g} s "
            f"({first}); check the address or raise --scheduler-timeout"
        ) from None


def _is_dask_client(obj) -> bool:
    mod = type(obj).__module__ or ""
    return mod.split(".")[0] == "distributed" and hasattr(obj, "submit") and hasattr(obj, "gather")


def make_map(workers) -> tuple[Callable[[Callable, Sequence], list], bool]:
    """Turn a ``workers`` argument into ``(map_like, owned)``.

    ``owned`` is True when the back-end was created here and must be closed by the caller
    (``map_like.close()``).

    Parameters
    ----------
    workers : int, str, distributed.Client or callable
        ``1``: serial; ``N > 1`` or ``-1``: process pool; a ``distributed.Client`` or a
        scheduler address string: Dask; any other callable ``f(func, iterable)``: used as is.
    """
    if isinstance(workers, str) or _is_dask_client(workers):
        return DaskMap(workers), True
    if isinstance(workers, (bool, np.bool_)):
        raise ValueError(f"workers must be an int >= 1, -1 or a map-like callable, got {workers!r}")
    if isinstance(workers, (int, np.integer)):
        workers = int(workers)
        if workers == 1:
            return SerialMap(), True
        if workers == -1 or workers > 1:
            return ProcessPoolMap(workers), True
        raise ValueError(f"workers must be an int >= 1, -1 or a map-like callable, got {workers!r}")
    if callable(workers):
        return workers, False
    raise ValueError(
        "workers must be an int >= 1, -1, a map-like callable, a distributed.Client or a "
        f"scheduler address string, got {workers!r}"
    )
