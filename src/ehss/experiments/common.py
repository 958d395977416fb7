"""What the experiment kinds share: logging, provenance, plants, fingerprints, formats."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..controllers.backstepping import coefficients
from ..io import dumps_strict, loads_strict, write_json_atomic
from ..plant import Disturbance, plant_from_name
from ..provenance import git_revision  # noqa: F401  (the command line's import)
from ..report import PAPER_OPTIMUM  # noqa: F401  (one copy: (lambda, gamma_a) of Table 2)
from .registry import ExperimentSpec

COMPARE = (
    ("ise", "ISE [m^2 s]"),
    ("iae", "IAE [m s]"),
    ("late_max_abs_e1", "max|e1|, t>10 s [m]"),
    ("steady_state_e1", "e1(t_f) [m]"),
    ("max_abs_u", "max|u| [A]"),
    ("total_variation_u", "TV(u) [A]"),
    ("objective", "Obj"),
)


def _log(msg: str) -> None:
    print(f"[ehss {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def make_plant(spec: ExperimentSpec):
    return plant_from_name(spec.plant, disturbance=Disturbance(offset=spec.disturbance))


def ultimate_bound(lam: float, d_max: float) -> float:
    """The Theorem's ||e||^2 <= d_max^2 / (lambda sigma_min(Phi Phi^T)) [m^2]
    (docs/interpretations.md, section 3).

    Phi is the matrix of MyEq phi2 with (alpha1, alpha2, alpha3) = (alpha4, alpha5, alpha6).
    """
    a4, a5, a6 = coefficients(lam)
    phi = np.array([[1.0, lam, a4 / lam**2], [0.0, 1.0, a5 / lam**2], [0.0, 0.0, a6 / lam**2]])
    smin = np.linalg.svd(phi @ phi.T, compute_uv=False).min()
    return d_max**2 / (lam * smin)


def _write_json(path: Path, data) -> None:
    write_json_atomic(path, data)


# Spec fields each saved result depends on: a saved result whose fingerprint differs was
# computed under another configuration and is redone on resume, never mixed in.
_SIM_FIELDS = ("plant", "reference", "disturbance", "t_final")
_TUNING_FIELDS = _SIM_FIELDS + (
    "colony_size", "max_cycles", "lam_bounds", "gamma_bounds", "seed", "updating",
    "tuning_max_steps", "tuning_rtol", "tuning_method", "tuning_max_step_rate", "tuning_h_max",
    "tuning_bdf_startup", "tuning_atol_scale",
)  # fmt: skip
_GRID_FIELDS = _SIM_FIELDS + (
    "lam_bounds", "gamma_bounds", "grid_lam", "grid_gamma", "tuning_max_steps", "tuning_rtol",
    "tuning_method", "tuning_max_step_rate", "tuning_h_max", "tuning_bdf_startup",
    "tuning_atol_scale",
)  # fmt: skip


def fingerprint(spec: ExperimentSpec, fields: tuple[str, ...], **extra) -> str:
    """Short hash of the spec fields (and extras) that determine one saved result; for a
    tuning or grid result also every setting of the Integrator it ran with (defaults
    included, so a changed default such as ``h_max`` or ``bdf_startup`` redoes the result)."""
    data = {name: getattr(spec, name) for name in fields}
    if "tuning_method" in fields:
        data["integrator"] = dataclasses.asdict(spec.integrator())
    data.update(extra)
    text = dumps_strict(dict(sorted(data.items())), indent=None)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def tuning_problem_dict(spec: ExperimentSpec, controller: str, tune: dict, *,
                        settings: dict | None = None) -> dict:  # fmt: skip
    """The tuning problem (the table of ``ehss tune``, docs/tuning.md) of ``spec``: its plant,
    disturbance [m/s], reference, Obj over ``t_final`` [s], the tuning Integrator and the ABC
    budget and seed, for registered ``controller`` with fixed ``settings`` and the tuned
    gains ``tune`` (``{gain: {"low", "high", "scale"}}``, in the order they are tuned).
    ``examples/table2.toml`` is this table for Table 2's paper variant."""
    integrator = {
        "method": spec.tuning_method, "rtol": spec.tuning_rtol,
        "max_steps": spec.tuning_max_steps, "h_max": spec.tuning_h_max,
        "bdf_startup": spec.tuning_bdf_startup, "atol_scale": list(spec.tuning_atol_scale),
    }  # fmt: skip
    if math.isfinite(spec.tuning_max_step_rate):  # absent: off (the Integrator's default)
        integrator["max_step_rate"] = spec.tuning_max_step_rate
    return {
        "plant": {"load": spec.plant},
        "disturbance": {"offset": spec.disturbance},
        "references": [{"r": spec.reference, "weight": 1.0}],
        "controller": {"name": controller, "settings": dict(settings or {}), "tune": tune},
        "objective": {"t_final": spec.t_final, "integrator": integrator},
        "optimizer": {"method": "abc", "colony": spec.colony_size,
                      "max_cycles": spec.max_cycles, "seed": spec.seed, "stream": 0,
                      "updating": spec.updating},
    }  # fmt: skip


def tuning_problem(spec: ExperimentSpec, controller: str, tune: dict, *,
                   settings: dict | None = None):  # fmt: skip
    """:func:`tuning_problem_dict` validated into a :class:`~ehss.tuning.TuningProblem`."""
    from ..tuning import problem_from_dict

    d = tuning_problem_dict(spec, controller, tune, settings=settings)
    return problem_from_dict(d, source=f"registry[{spec.key}]")


def plan_runs(rep, spec: ExperimentSpec, folder: Path, label: str, problem, **extra) -> dict:
    """The independent ABC runs of ``problem`` in ``folder``: run k draws from child k - 1
    of ``SeedSequence(spec.seed)`` (the problem's ``optimizer.stream``). Returns
    ``{"folder", "runs", "todo"}``: the runs saved before (reloaded on resume, keyed by k)
    and ``(k, seed, fingerprint, problem of run k, checkpoint, resume)`` of each run still
    to do. ``extra`` (the variant or controller) goes into each run's fingerprint."""
    folder.mkdir(parents=True, exist_ok=True)
    runs: dict[int, dict] = {}
    todo = []
    for k, seed in enumerate(np.random.SeedSequence(spec.seed).spawn(spec.n_runs), start=1):
        name = f"{label} run {k}/{spec.n_runs}"
        fp = fingerprint(spec, _TUNING_FIELDS, **extra, run=k)
        saved = reload_run(rep, folder / f"run{k}.json", fp, name)
        if saved is not None:
            runs[k] = saved
            continue
        ckpt = checkpoint_for(rep, folder / f"run{k}.ckpt.npz", fp, name)
        run_problem = problem.with_optimizer(stream=k - 1)
        todo.append((k, seed, fp, run_problem, ckpt, rep.resume and ckpt.exists()))
    return {"folder": folder, "runs": runs, "todo": todo}


def abc_run(problem, ckpt: Path, resume: bool, progress, kw) -> dict:
    """One ABC run of ``problem`` on its nominal plant through :func:`ehss.tuning.solve`
    (``Reproduction.independent_runs``; ``kw`` is :meth:`Reproduction.eval_kwargs`): the
    result as a dict of plain values, the gains under ``"x"``, with its wall time [s]."""
    from ..tuning import solve

    tr = time.perf_counter()
    res = solve(problem, [problem.plant], workers=kw.get("workers", 1), checkpoint=ckpt,
                resume=resume, progress=progress)  # fmt: skip
    return {
        "objective": float(res.fun),
        "x": [float(v) for v in res.x],
        "nfev": int(res.nfev),
        "nit": int(res.nit),
        "n_failed": int(res.n_failed),
        "n_abandoned": int(res.n_abandoned),  # trials stopped early (exact)
        "n_cached": int(res.n_cached),  # repeated points answered from the memo (exact)
        "stop_reason": str(res.stop_reason),
        "history": [float(v) for v in res.history],
        "wall_time_s": time.perf_counter() - tr,
    }


def checkpoint_for(rep, ckpt: Path, fp: str, name: str) -> Path:
    """Keep ``ckpt`` only when resuming and it is readable and of this configuration.

    Its fingerprint lives beside it (``run<k>.ckpt.json``), written before the solver
    can write a new checkpoint, so a checkpoint never outlives a change of configuration.
    """
    side = ckpt.with_suffix(".json")
    if ckpt.exists():
        why = None
        if rep.resume:
            saved, why = _read_json(side)
            if why is None and (not isinstance(saved, dict) or saved.get("fingerprint") != fp):
                why = "written for another configuration (fingerprint differs)"
            if why is None:
                try:
                    with np.load(ckpt, allow_pickle=False) as z:
                        json.loads(str(z["meta"]))
                        for key in z.files:
                            z[key]
                except Exception as exc:  # truncated zip, EOF, missing member: redo
                    why = f"unreadable: {type(exc).__name__}: {exc}"
            if why is not None:
                _log(f"{name}: checkpoint {ckpt} is not reusable ({why}); "
                     "redoing this run from the start")  # fmt: skip
        if why is not None or not rep.resume:
            ckpt.unlink()
    _write_json(side, {"fingerprint": fp})
    return ckpt


def _read_json(path: Path):
    """The JSON in ``path``, or (None, why) when it is missing, truncated or not JSON."""
    try:
        return loads_strict(path.read_text(encoding="utf-8")), None
    except (OSError, ValueError) as exc:
        return None, f"{type(exc).__name__}: {exc}"


def _acceleration(plant, x):
    p, ld = plant.params, plant.load
    xi1, xi2, xi3 = x[:, 0], x[:, 1], x[:, 2]
    beta = ld.theta[0] + ld.theta[1] * xi1**2 + ld.theta[2] * xi2**2 + ld.theta[3] * xi3**2
    b = p.damping + ld.friction_offset + ld.friction_amplitude * np.tanh(xi2 / ld.friction_velocity)
    return (p.piston_area * xi3 - b * xi2 - beta * xi1) / p.mass


def _error_norm_sq(plant, res, reference):
    r, r1, r2, _ = reference(res.t)
    a = _acceleration(plant, res.x)
    return (res.x[:, 0] - r) ** 2 + (res.x[:, 1] - r1) ** 2 + (a - r2) ** 2


def _fmt(v, digits=6):
    if isinstance(v, float | np.floating):
        if not math.isfinite(v):
            return "inf" if v > 0 else str(v)
        return f"{v:.{digits}g}"
    return str(v)


def reload_run(rep, done: Path, fp: str, label: str):
    """A finished run saved at ``done`` if resuming and it is of this configuration
    (fingerprint ``fp``), else None; says which in the log."""
    if not (rep.resume and done.exists()):
        return None
    saved, why = _read_json(done)
    if saved is not None and saved.get("fingerprint") == fp:
        _log(f"{label}: reloaded")
        return saved
    why = why or "saved with another configuration (fingerprint differs)"
    _log(f"{label}: {done} is not reusable ({why}); redoing this run")
    return None


def _history(run: dict) -> np.ndarray:
    """Best-so-far Obj per cycle of a run; a reloaded run has null (None) where it was
    +inf (no candidate had finished yet: strict JSON has no infinity)."""
    return np.array([np.inf if v is None else v for v in run["history"]], dtype=float)


def write_convergence(path: Path, runs: list) -> None:
    """convergence.csv of ABC runs: one row per cycle, one column of best Obj per run."""
    from ..io import atomic_path

    with atomic_path(path) as tmp:
        np.savetxt(
            tmp, np.column_stack([np.arange(len(runs[0]["history"]))]
                                 + [_history(r) for r in runs]),
            delimiter=",", header="cycle," + ",".join(f"run{r['run']}" for r in runs),
            comments="",
        )  # fmt: skip


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS tells, else all)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


def _init_worker(n: int, one_line_warnings: bool = False):
    """Worker initializer: ``n`` numba threads per process (the pool is the parallelism);
    warnings as one log line where the parent shows them so (the command line)."""
    import numba

    numba.set_num_threads(n)
    if one_line_warnings:
        from .._warnings import install

        install()


def call(fn, *args):
    """``fn(*args)``: for :func:`in_processes` jobs that each bring their own function."""
    return fn(*args)


def in_processes(fn, jobs: dict, n_workers: int):
    """Yield ``(key, fn(*args))`` for each ``key: args`` of ``jobs`` as it finishes, computed
    in up to ``n_workers`` fresh processes (the package's start method,
    :func:`ehss.optimize._backends.pool_context`), each with an equal share of the usable
    cores as numba threads (one each when there are no more processes than cores).

    For an experiment's independent tuning runs (``Reproduction.run_workers``): two threads
    in one batch scale by about 1.6x on two cores, two processes by about 2x
    (docs/numerics.md); each run is the same computation either way (bit-identical results).
    """
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from .._warnings import active
    from ..optimize._backends import pool_context

    n = min(n_workers, len(jobs))
    with ProcessPoolExecutor(
        n, mp_context=pool_context(), initializer=_init_worker,
        initargs=(max(1, usable_cores() // n), active()),
    ) as ex:  # fmt: skip
        futures = {ex.submit(fn, *args): key for key, args in jobs.items()}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
