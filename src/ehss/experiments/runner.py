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
import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from ..controllers import AdaptiveBackstepping, BacksteppingGains, SlidingMode
from ..controllers.backstepping import coefficients
from ..objective import ClosedLoopObjective, Objective
from ..optimize import bee_colony
from ..plant import Disturbance, plant_from_name
from ..references import parse_reference
from ..simulate import Integrator, SimulationResult, simulate, simulate_batch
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
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_json_default))
    tmp.replace(path)


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.floating | np.integer):
        return obj.item()
    return str(obj)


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
            if self.resume and done.exists():
                runs.append(json.loads(done.read_text()))
                _log(f"table2[{variant}] run {k}/{spec.n_runs}: reloaded")
                continue
            tr = time.perf_counter()
            if self.scheduler or self.workers != 1:
                eval_kw = {"workers": self.scheduler or self.workers, "vectorized": False}
            else:
                eval_kw = {"vectorized": True}
            res = bee_colony(
                func, [spec.lam_bounds, spec.gamma_bounds],
                colony_size=spec.colony_size, max_cycles=spec.max_cycles,
                rng=np.random.default_rng(seed), updating=spec.updating,
                scale=("linear", "log"), checkpoint=folder / f"run{k}.ckpt.npz",
                resume=self.resume, progress=self.progress, **eval_kw,
            )  # fmt: skip
            run = {
                "run": k,
                "seed_entropy": str(seed.entropy),
                "seed_spawn_key": list(seed.spawn_key),
                "objective": float(res.fun),
                "lam": float(res.x[0]),
                "gamma_a": float(res.x[1]),
                "nfev": int(res.nfev),
                "nit": int(res.nit),
                "n_failed": int(res.n_failed),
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
        _write_json(folder / "summary.json", summary)
        np.savetxt(
            folder / "convergence.csv",
            np.column_stack([np.arange(len(runs[0]["history"]))] + [r["history"] for r in runs]),
            delimiter=",", header="cycle," + ",".join(f"run{r['run']}" for r in runs),
            comments="",
        )  # fmt: skip
        return summary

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
        if path in self._sims:
            return self._sims[path]
        if self.resume and path.exists():
            res = SimulationResult.load(path)
            if res.settings.get("gains") == gains and res.t[-1] == spec.t_final:
                self._sims[path] = res
                return res
        res = simulate(
            make_plant(spec), controller, parse_reference(spec.reference),
            objective=self.objective(spec), refine=10,
        )  # fmt: skip
        res.settings["gains"] = gains
        res.settings["controller"] = label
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
            if self.resume and path.exists():
                data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
                out[variant] = (lam, gam, data[:, 2].reshape(G.shape))
                continue
            res = simulate_batch(
                make_plant(spec), AdaptiveBackstepping(variant=variant),
                parse_reference(spec.reference), np.column_stack([L.ravel(), G.ravel()]),
                objective=self.objective(spec),
                integrator=Integrator(rtol=spec.tuning_rtol, max_steps=spec.tuning_max_steps),
            )  # fmt: skip
            obj = res.objective.reshape(G.shape)
            path.parent.mkdir(parents=True, exist_ok=True)
            np.savetxt(
                path, np.column_stack([L.ravel(), G.ravel(), res.objective, res.status]),
                delimiter=",", header="lam,gamma_a,objective,status", comments="",
            )  # fmt: skip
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
) -> Path:
    """Run the named experiments (or ``all``) and write the report; returns report.html."""
    from .report_builder import build_report

    keys = list(keys)
    if "all" in keys:
        keys = list(REGISTRY)
    for key in keys:
        if key not in REGISTRY:
            raise ValueError(f"experiment must be 'all' or one of {sorted(REGISTRY)}, got {key!r}")
    rep = Reproduction(
        out=out, quick=quick, workers=workers, scheduler=scheduler, config=config,
        resume=resume, progress=progress,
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
