"""One handler per experiment kind: how to run it and how to report it.

``run(rep, key)`` runs the registry entry ``key`` inside a
:class:`~ehss.experiments.runner.Reproduction` and returns what the report needs;
``section(rep, produced)`` turns everything produced (``{key: value}``) into report
sections (a dict or a list of them) for the entries of its kind. ``order`` sets when a kind
runs and where its section stands in the report (lower first: Table 2 before the figures
that use its gains). A kind whose runs are single simulations may also give
``plan(rep, key)``: the ``(spec, label, controller)`` of each simulation its ``run`` will ask
``rep.simulation`` for, so that the runner can compute those of consecutive such kinds
side by side in processes first (``Reproduction.prefetch``). Adding an experiment
kind is one module under ``experiments/kinds/`` plus one import line there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Handler", "HANDLERS", "register_kind"]


@dataclass(frozen=True)
class Handler:
    kind: str
    run: Callable
    section: Callable
    order: int = 50
    plan: Callable | None = None


HANDLERS: dict[str, Handler] = {}


def register_kind(
    kind: str, *, run: Callable, section: Callable, order: int = 50, plan: Callable | None = None
) -> Handler:
    """Register (or replace) the handler of an experiment kind."""
    HANDLERS[kind] = Handler(kind=kind, run=run, section=section, order=order, plan=plan)
    return HANDLERS[kind]
