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

import dataclasses
import hashlib
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from ..controllers import AdaptiveBackstepping, BacksteppingGains, SlidingMode
from ..controllers.backstepping import coefficients
from ..io import atomic_path, dumps_strict, write_json_atomic
from ..objective import Objective
from ..optimize import bee_colony
from ..plant import Disturbance, plant_from_name
from ..references import parse_reference
from ..simulate import Integrator, SimulationResult, simulate, simulate_batch
from ..tuning import ClosedLoopObjective
from .registry import REGISTRY, ExperimentSpec, resolve

__all__ = ["Reproduction", "reproduce", "ultimate_bound", "PAPER_OPTIMUM"]

PAPER_OPTIMUM = (13.5585, 1e-10)


def _log(msg: str) -> None:
    print(f"[ehss {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def git_revision() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
            cwd=Path(__file__).resolve().parent,
        )  # fmt: skip
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def make_plant(spec: ExperimentSpec):
    return plant_from_name(spec.plant, disturbance=Disturbance(offset=spec.disturbance))


def ultimate_bound(lam: float, d_max: float) -> float:
    """The Theorem's ||e||^2 <= d_max^2 / (lambda sigma_min(Phi Phi^T)) [PAPER-SPEC 3].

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
    "tuning_max_steps", "tuning_rtol",
)  # fmt: skip
_GRID_FIELDS = _SIM_FIELDS + (
    "lam_bounds", "gamma_bounds", "grid_lam", "grid_gamma", "tuning_max_steps", "tuning_rtol",
)  # fmt: skip


def fingerprint(spec: ExperimentSpec, fields: tuple[str, ...], **extra) -> str:
    """Short hash of the spec fields (and extras) that determine one saved result."""
    data = {name: getattr(spec, name) for name in fields}
    data.update(extra)
    text = dumps_strict(dict(sorted(data.items())), indent=None)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _read_json(path: Path):
    """The JSON in ``path``, or (None, why) when it is missing, truncated or not JSON."""
    try:
        return json.loads(path.read_text()), None
    except (OSError, ValueError) as exc:
        return None, f"{type(exc).__name__}: {exc}"


class OutputLock:
    """``<out>/.ehss-reproduce.lock`` holding the pid: one reproduction per folder at a time."""

    NAME = ".ehss-reproduce.lock"

    def __init__(self, out: Path):
        self.path = Path(out) / self.NAME
        self._held = False

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                pid = self._owner()
                if pid is not None and not _pid_alive(pid):
                    _log(f"removing stale lock {self.path} (pid {pid} is not running)")
                    self.path.unlink(missing_ok=True)
                    continue
                raise ValueError(
                    f"--out {str(self.path.parent)!r} is in use by another ehss reproduce "
                    f"(pid {pid if pid is not None else 'unknown'}, lock file "
                    f"{str(self.path)!r}); wait for it, use another --out, or delete the lock "
                    "file if that process is gone"
                ) from None
            with os.fdopen(fd, "w") as fh:
                fh.write(f"{os.getpid()}\n")
            self._held = True
            return self
        raise ValueError(f"could not take the lock file {str(self.path)!r}")  # pragma: no cover

    def _owner(self) -> int | None:
        try:
            return int(self.path.read_text().strip())
        except (OSError, ValueError):
            return None

    def __exit__(self, *exc):
        if self._held:
            self.path.unlink(missing_ok=True)
            self._held = False
        return False


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def connect_scheduler(address: str, timeout_s: float):
    """A ``distributed.Client`` on ``address``, or a one-line ValueError after ``timeout_s``."""
    if not (isinstance(timeout_s, int | float) and math.isfinite(timeout_s) and timeout_s > 0):
        raise ValueError(f"--scheduler-timeout must be a number of seconds > 0, got {timeout_s!r}")
    try:
        import distributed
    except ImportError:
        raise ValueError(
            f"--scheduler {address!r} needs dask.distributed; install with pip install 'ehss[dask]'"
        ) from None
    try:
        return distributed.Client(address, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(
            f"--scheduler {address!r}: no Dask scheduler answered within {timeout_s:g} s "
            f"({first}); check the address or raise --scheduler-timeout"
        ) from None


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
    client: object = None  # a connected distributed.Client for scheduler, if any
    timings: dict = field(default_factory=dict)
    specs: dict = field(default_factory=dict)
    _sims: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        self.out = Path(self.out)
        self.out.mkdir(parents=True, exist_ok=True)

    def spec(self, key: str) -> ExperimentSpec:
        if key not in self.specs:
            self.specs[key] = resolve(key, quick=self.quick, config=self.config)
        return self.specs[key]

    def objective(self, spec: ExperimentSpec) -> Objective:
        return Objective(t_final=spec.t_final)

    # ------------------------------------------------------------------ Table 2
    def table2(self) -> dict:
        spec = self.spec("table2")
        summaries = {}
        for variant in spec.variants:
            summaries[variant] = self._tune_variant(spec, variant)
        return summaries

    def _tune_variant(self, spec: ExperimentSpec, variant: str) -> dict:
        folder = self.out / "table2" / variant
        folder.mkdir(parents=True, exist_ok=True)
        plant = make_plant(spec)
        controller = AdaptiveBackstepping(variant=variant)
        func = ClosedLoopObjective(
            plant, controller, parse_reference(spec.reference),
            objective=self.objective(spec),
            integrator=Integrator(rtol=spec.tuning_rtol, max_steps=spec.tuning_max_steps),
        )  # fmt: skip
        seeds = np.random.SeedSequence(spec.seed).spawn(spec.n_runs)
        runs = []
        t0 = time.perf_counter()
        for k, seed in enumerate(seeds, start=1):
            done = folder / f"run{k}.json"
            name = f"table2[{variant}] run {k}/{spec.n_runs}"
            fp = fingerprint(spec, _TUNING_FIELDS, variant=variant, run=k)
            if self.resume and done.exists():
                saved, why = _read_json(done)
                if saved is not None and saved.get("fingerprint") == fp:
                    runs.append(saved)
                    _log(f"{name}: reloaded")
                    continue
                why = why or "saved with another configuration (fingerprint differs)"
                _log(f"{name}: {done} is not reusable ({why}); redoing this run")
            ckpt = self._checkpoint_for(folder / f"run{k}.ckpt.npz", fp, name)
            tr = time.perf_counter()
            if self.scheduler or self.workers != 1:
                eval_kw = {"workers": self.client or self.scheduler or self.workers,
                           "vectorized": False}  # fmt: skip
            else:
                eval_kw = {"vectorized": True}
            res = bee_colony(
                func, [spec.lam_bounds, spec.gamma_bounds],
                colony_size=spec.colony_size, max_cycles=spec.max_cycles,
                rng=np.random.default_rng(seed), updating=spec.updating,
                scale=("linear", "log"), checkpoint=ckpt,
                resume=self.resume and ckpt.exists(), progress=self.progress, **eval_kw,
            )  # fmt: skip
            run = {
                "run": k,
                "fingerprint": fp,
                "seed_entropy": str(seed.entropy),
                "seed_spawn_key": list(seed.spawn_key),
                "objective": float(res.fun),
                "lam": float(res.x[0]),
                "gamma_a": float(res.x[1]),
                "nfev": int(res.nfev),
                "nit": int(res.nit),
                "n_failed": int(res.n_failed),
                "n_abandoned": int(res.n_abandoned),  # trials stopped early (exact)
                "stop_reason": str(res.stop_reason),
                "history": [float(v) for v in res.history],
                "wall_time_s": time.perf_counter() - tr,
            }
            _write_json(done, run)
            runs.append(run)
            _log(
                f"table2[{variant}] run {k}/{spec.n_runs}: Obj {run['objective']:.6f} at "
                f"lambda {run['lam']:.4f}, gamma_a {run['gamma_a']:.3g} "
                f"({run['nfev']} evaluations, {run['n_failed']} failed, "
                f"{run['wall_time_s']:.1f} s)"
            )
        objs = np.array([r["objective"] for r in runs])
        best = runs[int(np.argmin(objs))]
        summary = {
            "variant": variant,
            "runs": [{k: v for k, v in r.items() if k != "history"} for r in runs],
            "objective_mean": float(objs.mean()),
            "objective_std": float(objs.std(ddof=1)) if objs.size > 1 else 0.0,
            "objective_spread_rel": float((objs.max() - objs.min()) / objs.min()),
            "lam_mean": float(np.mean([r["lam"] for r in runs])),
            "best": {
                "objective": best["objective"],
                "lam": best["lam"],
                "gamma_a": best["gamma_a"],
            },
            "paper": spec.paper_values,
            "wall_time_s": time.perf_counter() - t0,
        }
        with atomic_path(folder / "convergence.csv") as tmp:
            np.savetxt(
                tmp,
                np.column_stack([np.arange(len(runs[0]["history"]))]
                                + [r["history"] for r in runs]),
                delimiter=",", header="cycle," + ",".join(f"run{r['run']}" for r in runs),
                comments="",
            )  # fmt: skip
        _write_json(folder / "summary.json", summary)  # last: the variant is complete
        return summary

    def _checkpoint_for(self, ckpt: Path, fp: str, name: str) -> Path:
        """Keep ``ckpt`` only when resuming and it is readable and of this configuration.

        Its fingerprint lives beside it (``run<k>.ckpt.json``), written before the solver
        can write a new checkpoint, so a checkpoint never outlives a change of configuration.
        """
        side = ckpt.with_suffix(".json")
        if ckpt.exists():
            why = None
            if self.resume:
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
            if why is not None or not self.resume:
                ckpt.unlink()
        _write_json(side, {"fingerprint": fp})
        return ckpt

    def tuned_gains(self, variant: str) -> tuple[tuple[float, float], str]:
        """Best ABC gains of Table 2 for ``variant`` if run, else the paper's optimum."""
        path = self.out / "table2" / variant / "summary.json"
        if path.exists():
            best = json.loads(path.read_text())["best"]
            return (best["lam"], best["gamma_a"]), f"ABC, Table 2 ({variant})"
        return PAPER_OPTIMUM, "the paper's optimum (Table 2 not run here)"

    # ------------------------------------------------------------------ responses
    def controllers(self, spec: ExperimentSpec) -> list:
        """(label, controller) pairs of the figures: ABC-BSC per variant, BSC, SMC."""
        items = []
        for variant in spec.variants:
            gains, _ = self.tuned_gains(variant)
            short = "paper" if variant == "paper" else "CE"
            items.append((
                f"ABC-BSC ({short})",
                AdaptiveBackstepping(
                    gains=BacksteppingGains(*gains), variant=variant, label=f"ABC-BSC ({short})"
                ),
            ))  # fmt: skip
        if "BSC" in spec.controllers:
            items.append((
                "BSC",
                AdaptiveBackstepping(
                    gains=BacksteppingGains(spec.bsc_lam, spec.bsc_gamma), variant="paper",
                    label="BSC",
                ),
            ))  # fmt: skip
        if "SMC" in spec.controllers:
            items.append(("SMC", SlidingMode(sample_period=spec.smc_sample_period)))
        return items

    def simulation(self, spec: ExperimentSpec, label: str, controller) -> SimulationResult:
        """Simulate (or, within one reproduction or with resume, reuse) one figure run."""
        name = f"{spec.reference}__{label}"
        for ch in ":() ":
            name = name.replace(ch, "_")
        path = self.out / "sims" / f"{name}.npz"
        gains = list(controller.gains.to_vector())
        fp = fingerprint(spec, _SIM_FIELDS, controller=repr(controller), refine=10)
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
        res = simulate(
            make_plant(spec), controller, parse_reference(spec.reference),
            objective=self.objective(spec), refine=10,
        )  # fmt: skip
        res.settings["gains"] = gains
        res.settings["controller"] = label
        res.settings["fingerprint"] = fp
        res.save(path)
        self._sims[path] = res
        return res

    def responses(self, key: str) -> dict:
        spec = self.spec(key)
        results = {}
        for label, ctrl in self.controllers(spec):
            t0 = time.perf_counter()
            res = self.simulation(spec, label, ctrl)
            results[label] = res
            _log(
                f"{key}: {label} on {spec.reference}: "
                + (f"Obj {res.objective:.6f}" if res.success else f"FAILED ({res.message})")
                + f" ({time.perf_counter() - t0:.1f} s)"
            )
        return results

    # ------------------------------------------------------------------ adaptation
    def adaptation(self) -> dict:
        """The tuned law with the paper's scalar gain vs the normalised regressor."""
        spec = self.spec("adaptation")
        out = {}
        for variant in spec.variants:
            gains, _ = self.tuned_gains(variant)
            for regressor in ("raw", "normalised"):
                for gamma in spec.gamma_bounds:
                    label = f"{variant}, {regressor}, gamma_a={gamma:.0e}"
                    ctrl = AdaptiveBackstepping(
                        gains=BacksteppingGains(gains[0], gamma), variant=variant,
                        regressor=regressor, label=label,
                    )  # fmt: skip
                    out[label] = self.simulation(spec, label, ctrl)
                    res = out[label]
                    _log(
                        f"adaptation: {label}: "
                        + (f"Obj {res.objective:.6f}" if res.success else f"FAILED ({res.message})")
                    )
        return out

    # ------------------------------------------------------------------ chattering
    def chattering(self) -> dict:
        """PAPER-SPEC 8's chattering cases with |g|, sqrt(g^2 + 1) and no g in M."""
        spec = self.spec("chattering")
        out = {}
        for ref, lam in spec.paper_values["cases"]:
            case = dataclasses.replace(spec, reference=ref)
            for g_bound in ("abs", "smooth", "none"):
                label = f"{ref} lambda={lam:g} M with {g_bound}"
                ctrl = AdaptiveBackstepping(
                    gains=BacksteppingGains(lam, 1e-10), g_bound=g_bound, label=label
                )
                t0 = time.perf_counter()
                res = self.simulation(case, label, ctrl)
                out[label] = (ref, lam, g_bound, res)
                _log(
                    f"chattering: {label}: TV(u) {res.metrics['total_variation_u']:.3g}, "
                    f"sum e1^2 {res.metrics['sum_e1_sq']:.6g} ({time.perf_counter() - t0:.1f} s)"
                )
        return out

    # ------------------------------------------------------------------ landscape
    def landscape(self) -> dict:
        spec = self.spec("landscape")
        lam = np.linspace(*spec.lam_bounds, spec.grid_lam)
        gam = np.geomspace(*spec.gamma_bounds, spec.grid_gamma)
        L, G = np.meshgrid(lam, gam)
        out = {}
        for variant in spec.variants:
            path = self.out / "landscape" / f"{variant}.csv"
            side = path.with_suffix(".json")
            fp = fingerprint(spec, _GRID_FIELDS, variant=variant)
            if self.resume and path.exists():
                saved, why = _read_json(side)
                if why is None and (not isinstance(saved, dict) or saved.get("fingerprint") != fp):
                    why = "computed for another configuration (fingerprint differs)"
                if why is None:
                    try:
                        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
                        out[variant] = (lam, gam, data[:, 2].reshape(G.shape))
                        continue
                    except ValueError as exc:
                        why = f"unreadable: {exc}"
                _log(f"landscape[{variant}]: {path} is not reusable ({why}); computing it again")
            res = simulate_batch(
                make_plant(spec), AdaptiveBackstepping(variant=variant),
                parse_reference(spec.reference), np.column_stack([L.ravel(), G.ravel()]),
                objective=self.objective(spec),
                integrator=Integrator(rtol=spec.tuning_rtol, max_steps=spec.tuning_max_steps),
            )  # fmt: skip
            obj = res.objective.reshape(G.shape)
            with atomic_path(path) as tmp:
                np.savetxt(
                    tmp, np.column_stack([L.ravel(), G.ravel(), res.objective, res.status]),
                    delimiter=",", header="lam,gamma_a,objective,status", comments="",
                )  # fmt: skip
            _write_json(side, {"fingerprint": fp, "csv": path.name})
            out[variant] = (lam, gam, obj)
            _log(
                f"landscape[{variant}]: {obj.size} cells in {res.wall_time:.1f} s, "
                f"{int((~np.isfinite(obj)).sum())} failed or over the step budget"
            )
        return out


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
) -> Path:
    """Run the named experiments (or ``all``) and write the report; returns report.html.

    One reproduction at a time writes into ``out`` (a lock file holds the pid); with
    ``scheduler``, a Dask scheduler that does not answer within ``scheduler_timeout``
    seconds is a ValueError. Saved results of another configuration are redone on resume.
    """
    keys = list(keys)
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
                              progress)  # fmt: skip
    finally:
        if client is not None:
            client.close()


def _reproduce(keys, out, quick, workers, scheduler, client, config, resume, progress) -> Path:
    from .report_builder import build_report

    rep = Reproduction(
        out=out, quick=quick, workers=workers, scheduler=scheduler, config=config,
        resume=resume, progress=progress, client=client,
    )  # fmt: skip
    t_all = time.perf_counter()
    produced: dict = {}
    # Table 2 first: the figures use its tuned gains.
    order = sorted(keys, key=lambda k: (k != "table2", k == "landscape"))
    for key in order:
        t0 = time.perf_counter()
        _log(f"{key} ({REGISTRY[key].paper_ref}): start")
        spec = rep.spec(key)
        if spec.kind == "table2":
            produced[key] = rep.table2()
        elif spec.kind == "response":
            produced[key] = rep.responses(key)
        elif spec.kind == "adaptation":
            produced[key] = rep.adaptation()
        elif spec.kind == "chattering":
            produced[key] = rep.chattering()
        else:
            produced[key] = rep.landscape()
        rep.timings[key] = time.perf_counter() - t0
        _log(f"{key}: done in {rep.timings[key]:.1f} s")
    rep.timings["total"] = time.perf_counter() - t_all
    provenance = {
        "package": "ehss",
        "version": __version__,
        "git_revision": git_revision(),
        "python": sys.version.split()[0],
        "quick": quick,
        "workers": scheduler or workers,
        "experiments": order,
        "wall_time_s": {k: round(v, 2) for k, v in rep.timings.items()},
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    _write_json(rep.out / "config.json", {k: s.to_dict() for k, s in rep.specs.items()})
    _write_json(rep.out / "provenance.json", provenance)
    html = build_report(rep, produced, provenance)
    _log(f"report: {html} (total {rep.timings['total']:.1f} s)")
    return html


def finite_or_none(v: float):
    return v if math.isfinite(v) else None
