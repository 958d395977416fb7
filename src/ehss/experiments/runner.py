"""Run the registry's experiments, save every result, and resume after an interruption.

Layout of an output directory::

    table2/<variant>/run<k>.json      one ABC run (best gains, Obj, history); run<k>.ckpt.npz
    table2/<variant>/summary.json     the 8 runs, mean and spread, the paper's row
    sims/<reference>__<label>.npz     every closed-loop simulation behind the figures
    fig5/ ... fig10/                  figure PNG + the CSV behind it
    landscape/<variant>.csv|png       Obj over the box
    comparison.csv                    metrics of every controller on every reference
    config.json, provenance.json      resolved specs; version, git revision, seeds, timing
    report.md, report.html

Nothing already computed is recomputed with ``resume=True``: finished ABC runs are read
back, unfinished ones continue from their per-cycle checkpoint, saved simulations are
reloaded.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..io import OutputLock, read_json_strict
from ..objective import Objective
from ..optimize._backends import connect_scheduler
from ..provenance import git_revision, version
from ..references import parse_reference
from ..simulate import SimulationResult, simulate
from . import kinds  # noqa: F401  (registers every experiment kind)
from .common import (
    _SIM_FIELDS,
    PAPER_OPTIMUM,
    _log,
    _read_json,
    _write_json,
    call,
    fingerprint,
    in_processes,
    make_plant,
    ultimate_bound,
    usable_cores,
)
from .handlers import HANDLERS
from .registry import REGISTRY, ExperimentSpec, resolve

__all__ = ["Reproduction", "reproduce", "ultimate_bound", "PAPER_OPTIMUM", "fingerprint"]


def default_run_workers(quick: bool) -> int:
    """How many processes the independent tuning runs (Table 2, ``beyond``, ``robust-tuning``)
    get by default: the cores this process may use, or 1 with ``quick`` (a smoke test's runs
    take less than the processes' start).

    Processes, each with its share of the cores as numba threads, scale better than threads
    in one batch, with the same results (docs/numerics.md).
    """
    return 1 if quick else usable_cores()


@dataclass
class Reproduction:
    """Runs experiments into ``out`` and remembers what it produced for the report."""

    out: Path
    quick: bool = False
    workers: int = 1
    scheduler: str | None = None
    config: dict | None = None
    resume: bool = False
    progress: bool = False
    # independent tuning runs in this many processes (None: default_run_workers)
    run_workers: int | None = None
    client: object = None  # a connected distributed.Client for scheduler, if any
    timings: dict = field(default_factory=dict)
    # groups of entries whose independent runs shared one pool (their timings overlap)
    side_by_side: list = field(default_factory=list)
    specs: dict = field(default_factory=dict)
    _sims: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        self.out = Path(self.out)
        self.out.mkdir(parents=True, exist_ok=True)
        if self.run_workers is None:
            self.run_workers = default_run_workers(self.quick)

    def spec(self, key: str) -> ExperimentSpec:
        if key not in self.specs:
            spec = resolve(key, quick=self.quick, config=self.config)
            if spec.kind not in HANDLERS:
                raise ValueError(
                    f"{key}: ExperimentSpec.kind must be one of {sorted(HANDLERS)}, got "
                    f"{spec.kind!r}"
                )
            self.specs[key] = spec
        return self.specs[key]

    def objective(self, spec: ExperimentSpec) -> Objective:
        return Objective(t_final=spec.t_final)

    def eval_kwargs(self) -> dict:
        """How bee_colony evaluates candidates here: one compiled, thread-parallel batch per
        phase by default; a process pool or Dask with ``workers``/``scheduler``."""
        if self.scheduler or self.workers != 1:
            return {"workers": self.client or self.scheduler or self.workers, "vectorized": False}
        return {"vectorized": True}

    def _pooled(self, n_jobs: int, kw: dict) -> bool:
        """Do ``n_jobs`` independent runs go to processes (:func:`~.common.in_processes`)?
        Where there are several, ``run_workers`` > 1, and candidates go to the compiled batch
        (``kw``, :meth:`eval_kwargs`), not to a pool or cluster of their own."""
        return self.run_workers > 1 and n_jobs > 1 and kw.get("vectorized", False)

    def independent_runs(self, label: str, fn, jobs: dict):
        """Yield ``(key, fn(*args, progress, eval_kwargs))`` for each ``key: args`` of
        ``jobs`` (an experiment's independent tuning runs), as each finishes: in
        ``run_workers`` processes (:func:`~.common.in_processes`) where there are several
        runs and candidates go to the compiled batch, else one after the other here (with
        the progress bar). Each run is the same computation either way."""
        kw = self.eval_kwargs()
        if self._pooled(len(jobs), kw):
            n = min(self.run_workers, len(jobs))
            _log(f"{label}: {len(jobs)} runs in {n} processes")
            yield from in_processes(fn, {k: (*a, False, kw) for k, a in jobs.items()}, n)
        else:
            for key, args in jobs.items():
                yield key, fn(*args, self.progress, kw)

    def run_sets(self, sets: dict) -> dict:
        """Run the :class:`~.handlers.RunSet` of each entry ``key: set`` of ``sets``; returns
        ``{key: (what it produced, seconds)}``.

        Several sets whose runs would go to processes (:meth:`independent_runs`) share one
        pool, the sets with the longest runs (``cost_s``) first: each entry's seconds are
        then those from the pool's start until its last run ended, and the group is noted in
        ``side_by_side``. Otherwise one set after the other, each its own seconds. Each run
        is the same computation either way."""
        kw = self.eval_kwargs()
        total = sum(len(s.jobs) for s in sets.values())
        if len(sets) > 1 and self._pooled(total, kw):
            jobs = {}
            for key, rs in sorted(sets.items(), key=lambda item: -item[1].cost_s):
                for k, args in rs.jobs.items():
                    jobs[key, k] = (rs.fn, *args, False, kw)
            n = min(self.run_workers, total)
            _log(f"{' + '.join(sets)}: {total} runs side by side in {n} processes")
            left = {key: len(rs.jobs) for key, rs in sets.items()}
            ended = dict.fromkeys(sets, 0.0)
            t0 = time.perf_counter()
            for (key, k), res in in_processes(call, jobs, n):
                sets[key].finish(k, res)
                left[key] -= 1
                if left[key] == 0:
                    ended[key] = time.perf_counter() - t0
            self.side_by_side.append(list(sets))
            return {key: (rs.done(), ended[key]) for key, rs in sets.items()}
        out = {}
        for key, rs in sets.items():
            t0 = time.perf_counter()
            for k, res in self.independent_runs(rs.label, rs.fn, rs.jobs):
                rs.finish(k, res)
            out[key] = (rs.done(), time.perf_counter() - t0)
        return out

    def run(self, key: str):
        """Run registry entry ``key`` through its kind's handler (a kind of independent runs
        through :meth:`run_sets`); returns what it produced."""
        handler = HANDLERS[self.spec(key).kind]
        if handler.independent is not None:
            return self.run_sets({key: handler.independent(self, key)})[key][0]
        return handler.run(self, key)

    def tuned_gains(self, variant: str) -> tuple[tuple[float, float], str]:
        """Best ABC gains of Table 2 for ``variant`` if run, else the paper's optimum."""
        path = self.out / "table2" / variant / "summary.json"
        if path.exists():
            best = read_json_strict(path, what="Table 2's summary")["best"]
            return (best["lam"], best["gamma_a"]), f"ABC, Table 2 ({variant})"
        return PAPER_OPTIMUM, "the paper's optimum (Table 2 not run here)"

    def tuned_controller_gains(self, name: str) -> tuple[dict | None, str]:
        """Best ABC gains of the `beyond` experiment for registered controller ``name``."""
        path = self.out / "beyond" / name / "summary.json"
        saved, _ = _read_json(path) if path.exists() else (None, None)
        if isinstance(saved, dict) and "best" in saved:
            return saved["best"]["gains"], "ABC on the Table 2 problem (beyond)"
        return None, "its defaults (the beyond experiment not run here)"

    def controllers(self, spec: ExperimentSpec) -> list:
        """(label, controller, note) of the compared controllers (registry.COMPARED)."""
        from ..controllers import controller_from_name
        from .registry import COMPARED

        items = []
        for label in spec.controllers:
            name, settings, source = COMPARED[label]
            settings = {**settings, **spec.controller_settings.get(label, {})}
            if source == "table2":
                for variant in spec.variants:
                    gains, note = self.tuned_gains(variant)
                    short = "paper" if variant == "paper" else "CE"
                    lb = f"{label} ({short})"
                    ctrl = controller_from_name(
                        name, **{**settings, "variant": variant, "label": lb,
                                 "lam": gains[0], "gamma_a": gains[1]}
                    )  # fmt: skip
                    items.append((lb, ctrl, note))
                continue
            gains, note = (None, "its defaults")
            if source == "beyond":
                gains, note = self.tuned_controller_gains(name)
            ctrl = controller_from_name(name, **{**settings, "label": label, **(gains or {})})
            items.append((label, ctrl, note))
        return items

    def _sim_key(self, spec: ExperimentSpec, label: str, controller) -> tuple[Path, str]:
        """Where the figure run of ``controller`` (``label``) on ``spec`` is saved, and the
        fingerprint of its configuration."""
        name = f"{spec.reference}__{label}"
        for ch in ":() ":
            name = name.replace(ch, "_")
        fp = fingerprint(spec, _SIM_FIELDS, controller=repr(controller), refine=10)
        return self.out / "sims" / f"{name}.npz", fp

    def _reusable(self, path: Path, fp: str) -> SimulationResult | None:
        """The run saved at ``path`` if this reproduction has it, or on resume if its file
        is of configuration ``fp``; else None (saying why a file is not reused)."""
        if path in self._sims:
            return self._sims[path]
        if self.resume and path.exists():
            try:
                res = SimulationResult.load(path)
                why = None if res.settings.get("fingerprint") == fp else "another configuration"
            except Exception as exc:  # truncated or foreign file: simulate again
                why = f"unreadable: {type(exc).__name__}: {exc}"
            if why is None:
                self._sims[path] = res
                return res
            _log(f"{path} is not reusable ({why}); simulating it again")
        return None

    def _keep(self, path: Path, res: SimulationResult) -> SimulationResult:
        res.save(path)
        self._sims[path] = res
        return res

    def simulation(self, spec: ExperimentSpec, label: str, controller) -> SimulationResult:
        """Simulate (or, within one reproduction or with resume, reuse) one figure run."""
        path, fp = self._sim_key(spec, label, controller)
        res = self._reusable(path, fp)
        if res is None:
            res = self._keep(path, _figure_run(spec, label, controller, fp, self.objective(spec)))
        return res

    def prefetch(self, requests) -> None:
        """Simulate the figure runs ``requests`` (``(spec, label, controller)`` each) that this
        reproduction does not have yet, in ``run_workers`` processes side by side
        (:func:`~.common.in_processes`), each saved as it finishes; later
        :meth:`simulation` calls find them. One process, or fewer than two runs to do: nothing
        here (the kinds simulate them one after the other). Each run is the same
        computation either way (the single-run kernels do not use threads)."""
        if self.run_workers <= 1:
            return
        todo = {}
        for spec, label, controller in requests:
            path, fp = self._sim_key(spec, label, controller)
            if path not in todo and self._reusable(path, fp) is None:
                todo[path] = (spec, label, controller, fp, self.objective(spec))
        if len(todo) < 2:
            return
        n = min(self.run_workers, len(todo))
        _log(f"figures: {len(todo)} simulations in {n} processes")
        t0 = time.perf_counter()
        for path, res in in_processes(_figure_run, todo, n):
            self._keep(path, res)
        _log(f"figures: {len(todo)} simulations done in {time.perf_counter() - t0:.1f} s")


def _figure_run(spec: ExperimentSpec, label: str, controller, fp: str,
                objective: Objective) -> SimulationResult:  # fmt: skip
    """One figure run (``objective``'s grid refined 10x), labelled for its file."""
    res = simulate(
        make_plant(spec), controller, parse_reference(spec.reference),
        objective=objective, refine=10,
    )  # fmt: skip
    res.settings["gains"] = list(controller.gains.to_vector())
    res.settings["controller"] = label
    res.settings["fingerprint"] = fp
    return res


def reproduce(
    keys=("all",),
    *,
    out="results",
    quick: bool = False,
    workers: int = 1,
    scheduler: str | None = None,
    config: dict | None = None,
    resume: bool = False,
    progress: bool = False,
    scheduler_timeout: float = 10.0,
    run_workers: int | None = None,
) -> Path:
    """Run the named experiments (or ``all``) and write the report; returns report.html.

    One reproduction at a time writes into ``out`` (a lock file holds the pid); with
    ``scheduler``, a Dask scheduler that does not answer within ``scheduler_timeout``
    seconds is a ValueError. Saved results of another configuration are redone on resume.
    ``run_workers`` > 1 runs the independent tuning runs (Table 2, ``beyond``,
    ``robust-tuning``; Table 2's and ``beyond``'s in one pool) and the figures' simulations
    in that many processes, each with an equal share of the cores as threads (same results;
    on two cores with 2: Table 2 in 0.87x the wall time, ``beyond`` in 0.70x,
    ``robust-tuning`` in 0.84x, the figures in 0.56x, docs/numerics.md); default (None)
    :func:`default_run_workers`: the usable cores, 1 with ``quick``.
    """
    keys = list(keys)
    if run_workers is not None and not (isinstance(run_workers, int) and run_workers >= 1):
        raise ValueError(
            f"run_workers must be an integer >= 1 (or None: the cores), got {run_workers!r}"
        )
    unknown = [k for k in keys if k != "all" and k not in REGISTRY]
    if unknown:
        raise ValueError(
            f"experiment must be 'all' or one of {sorted(REGISTRY)}, got unknown {unknown}"
        )
    if "all" in keys:
        keys = list(REGISTRY)
    # Connect first: an unreachable scheduler leaves no trace in ``out``.
    client = connect_scheduler(scheduler, scheduler_timeout) if scheduler else None
    try:
        with OutputLock(Path(out)):
            return _reproduce(keys, out, quick, workers, scheduler, client, config, resume,
                              progress, run_workers)  # fmt: skip
    finally:
        if client is not None:
            client.close()


def _leading(keys: list, hook: str) -> list:
    """The leading entries of ``keys`` (in run order) whose kinds give ``hook`` (a
    :class:`~.handlers.Handler` field: ``plan`` or ``independent``)."""
    out = []
    for key in keys:
        if getattr(HANDLERS[REGISTRY[key].kind], hook) is None:
            break
        out.append(key)
    return out


def _prefetch_figure_runs(rep: Reproduction, keys: list) -> None:
    """At the first of consecutive kinds that plan their simulations (the figures, in run
    order), compute all those runs side by side (:meth:`Reproduction.prefetch`): they
    depend on what came before them (the tuned gains of Table 2 and ``beyond``), not on each
    other. The time goes to the first of those entries in the log and provenance."""
    rep.prefetch([item for key in _leading(keys, "plan")
                  for item in HANDLERS[REGISTRY[key].kind].plan(rep, key)])  # fmt: skip


def _reproduce(
    keys, out, quick, workers, scheduler, client, config, resume, progress, run_workers
) -> Path:
    from .report_builder import build_report

    rep = Reproduction(
        out=out, quick=quick, workers=workers, scheduler=scheduler, config=config,
        resume=resume, progress=progress, client=client, run_workers=run_workers,
    )  # fmt: skip
    t_all = time.perf_counter()
    produced: dict = {}
    # Kinds run in their handler's order (Table 2 first: the figures use its tuned gains).
    order = sorted(keys, key=lambda k: HANDLERS[REGISTRY[k].kind].order)
    i = 0
    while i < len(order):
        group = _leading(order[i:], "independent")
        group = group if len(group) > 1 else []
        for key in group or order[i : i + 1]:
            _log(f"{key} ({REGISTRY[key].paper_ref}): start")
        if group:  # consecutive entries of independent runs: one pool (Reproduction.run_sets)
            sets = {key: HANDLERS[REGISTRY[key].kind].independent(rep, key) for key in group}
            for key, (value, seconds) in rep.run_sets(sets).items():
                produced[key], rep.timings[key] = value, seconds
                _log(f"{key}: done in {seconds:.1f} s")
            i += len(group)
            continue
        key = order[i]
        t0 = time.perf_counter()
        if i == 0 or HANDLERS[REGISTRY[order[i - 1]].kind].plan is None:
            _prefetch_figure_runs(rep, order[i:])  # once, at the first of a planning block
        produced[key] = rep.run(key)
        rep.timings[key] = time.perf_counter() - t0
        _log(f"{key}: done in {rep.timings[key]:.1f} s")
        i += 1
    rep.timings["total"] = time.perf_counter() - t_all
    provenance = {
        "package": "ehss",
        "version": version(),
        "git_revision": git_revision(),
        "python": sys.version.split()[0],
        "quick": quick,
        "workers": scheduler or workers,
        "experiments": order,
        "wall_time_s": {k: round(v, 2) for k, v in rep.timings.items()},
        "side_by_side": rep.side_by_side,
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    _write_json(rep.out / "config.json", {k: s.to_dict() for k, s in rep.specs.items()})
    _write_json(rep.out / "provenance.json", provenance)
    html = build_report(rep, produced, provenance)
    _log(f"report: {html} (total {rep.timings['total']:.1f} s)")
    return html
