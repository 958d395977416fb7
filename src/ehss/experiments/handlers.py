"""One handler per experiment kind: how to run it and how to report it.

``run(rep, key)`` runs the registry entry ``key`` inside a
:class:`~ehss.experiments.runner.Reproduction` and returns what the report needs;
``section(rep, produced)`` turns everything produced (``{key: value}``) into report
sections (a dict or a list of them) for the entries of its kind. ``order`` sets when a kind
runs and where its section stands in the report (lower first: Table 2 before the figures
that use its gains). A kind whose runs are single simulations may also give
``plan(rep, key)``: the ``(spec, label, controller)`` of each simulation its ``run`` will ask
``rep.simulation`` for, so that the runner can compute those of consecutive such kinds
side by side in processes first (``Reproduction.prefetch``). A kind whose work is
independent tuning runs that read nothing another experiment writes (Table 2, ``beyond``)
gives ``independent(rep, key)`` instead of ``run``: a :class:`RunSet`; the runner puts
the runs of consecutive such kinds into one pool of processes (``Reproduction.run_sets``),
the longest first, so that no core idles while a short experiment waits for its last run.
Adding an experiment kind is one module under ``experiments/kinds/`` plus one import line
there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Handler", "HANDLERS", "RunSet", "register_kind"]


@dataclass
class RunSet:
    """An entry's independent runs: ``fn(*jobs[k], progress, eval_kwargs)`` for each key
    ``k`` of ``jobs`` (``Reproduction.independent_runs``); ``finish(k, result)`` saves
    each as it ends, ``done()`` returns what the entry produced once all have. ``cost_s``
    (expected seconds per run) orders a shared pool: the longest runs first."""

    label: str
    fn: Callable
    jobs: dict
    finish: Callable
    done: Callable
    cost_s: float = 0.0


@dataclass(frozen=True)
class Handler:
    kind: str
    run: Callable | None  # None for a kind of independent runs (Reproduction.run_sets)
    section: Callable
    order: int = 50
    plan: Callable | None = None
    independent: Callable | None = None


HANDLERS: dict[str, Handler] = {}


def register_kind(
    kind: str, *, run: Callable | None = None, section: Callable, order: int = 50,
    plan: Callable | None = None, independent: Callable | None = None,
) -> Handler:  # fmt: skip
    """Register (or replace) the handler of an experiment kind: ``run`` or, for a kind of
    independent runs, ``independent``."""
    if (run is None) == (independent is None):
        raise ValueError(f"kind {kind!r}: give exactly one of run and independent")
    HANDLERS[kind] = Handler(kind=kind, run=run, section=section, order=order, plan=plan,
                             independent=independent)  # fmt: skip
    return HANDLERS[kind]
