"""A robustness study: controllers x scenarios x references, written to one folder.

:func:`robustness_study` runs :func:`~ehss.uncertainty.run.run_scenarios` (one compiled
``simulate_batch(..., plants=..., grid=True)`` call per controller and reference, the *same*
scenario set for every controller: common random numbers), and writes

===========================  =================================================================
file                         content
===========================  =================================================================
``scenarios.json``           the scenario set (strict JSON, reloadable with
                             :func:`ehss.uncertainty.read_json`) with every per-scenario
                             metric and status as columns ``"controller|reference|metric"``
``metrics.csv``              the same table as CSV with a header (units in the column names
                             of the parameters; a failed run's cost is an empty cell)
``envelopes.json``           t [s] and, per controller and reference, the envelopes of
                             e1 = xi1 - r [m] and u [A]: median, 5 %, 95 %, worst scenario
``summary.json``             per controller x reference x metric: n, mean, std, q05/q50/q95,
                             worst, failure rate and reasons; the sensitivity ranking; the
                             controllers' gains and settings; wall time and peak memory
``figures/*.png``            ECDF of Obj and of late max|e1| (one figure per reference, one
                             curve per controller); envelopes of e1 and u per controller and
                             reference; the sensitivity ranking of Obj per controller and
                             reference
``report.md``, ``.html``     a short report (:func:`ehss.report.write_report`)
===========================  =================================================================

Nothing per step and nothing per scenario over time is kept: the position and current of
every run come back on the objective grid and are reduced at once to envelopes.

All files go to a staging folder inside ``out`` first and are renamed into place only once
every one is complete, ``summary.json`` last, so a folder with a summary holds one complete
study (a crash, Ctrl-C or a full disk leave the previous study as it was).
"""

from __future__ import annotations

import os
import re
import resource
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .run import COST_METRICS, ScenarioResults, run_scenarios
from .scenarios import ScenarioSet
from .sensitivity import SensitivityResult, sensitivity

__all__ = ["RobustnessResult", "robustness_study", "peak_rss_mib", "SENSITIVITY_METRICS"]

FORMAT = "ehss.robustness/1"
#: Metrics whose sensitivity to the parameters is ranked (Obj and the late tracking error).
SENSITIVITY_METRICS = ("objective", "late_max_abs_e1")
_ECDF_METRICS = (("objective", "Obj [m^2 + A^2]", True), ("late_max_abs_e1", "late max|e1| [m]",
                                                              True))  # fmt: skip
_TABLE_METRICS = ("objective", "late_max_abs_e1", "max_abs_u", "total_variation_u")


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far [MiB] (``getrusage(...).ru_maxrss``)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    # Linux reports kibibytes, macOS bytes.
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0


@dataclass
class RobustnessResult:
    """What :func:`robustness_study` computed and wrote.

    ``results`` holds every per-scenario metric (:class:`ScenarioResults`, with envelopes);
    ``summary`` is the content of summary.json; ``sensitivity`` maps
    (controller, reference, metric) to its :class:`SensitivityResult`; ``files`` maps a
    short name to the written path (empty when ``out`` is None).
    """

    results: ScenarioResults
    summary: dict
    sensitivity: dict
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def peak_rss_mib(self) -> float:
        return self.summary["peak_rss_MiB"]


def _slug(text: str) -> str:
    s = re.sub(r"[^A-Za-z0-9.+-]+", "_", str(text)).strip("_")
    return s or "x"


def _controller_info(ctrl) -> dict:
    info = {"name": getattr(ctrl, "name", type(ctrl).__name__)}
    gains = getattr(ctrl, "gains", None)
    if gains is not None and hasattr(gains, "as_dict"):
        info["gains"] = gains.as_dict()
    if hasattr(ctrl, "settings"):
        info["settings"] = ctrl.settings()
    return info


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if not np.isfinite(v):
            return "inf" if v > 0 else "-"
        return f"{v:.{digits}g}"
    return str(v)


def robustness_study(
    controllers,
    plant,
    scenario_set: ScenarioSet,
    references,
    *,
    objective=None,
    integrator=None,
    out=None,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    title: str = "Robustness to parameter uncertainty",
    captions: Mapping[str, str] | None = None,
    provenance: Mapping | None = None,
) -> RobustnessResult:
    """Run every controller on every scenario and reference; write metrics, summary, figures.

    Parameters
    ----------
    controllers : mapping label -> controller, or a sequence (labelled by ``.label``)
        Each with its gains already set; all see the same scenarios (common random numbers).
    plant : ehss.plant.Plant
        The nominal true plant; scenario i is ``scenario_set.plant(plant, i)``.
    scenario_set : ScenarioSet
        The scenarios (for example ``load_uncertainty(path, plant).sample()``).
    references : mapping label -> reference, or a sequence (SineSum or ``"step:0.2"``)
    objective : ehss.objective.Objective, optional
        Horizon [s], Obj sampling [s] and late window [s] (paper defaults).
    integrator : ehss.simulate.Integrator, optional
        Give it a step budget (``max_steps``): a chattering scenario otherwise costs
        millions of steps before it is recorded as failed.
    out : path-like or None
        Output folder (created); None computes without writing anything.
    progress : bool
        A tqdm bar over the (controller, reference) batches.
    log : callable(str), optional
        Called with one line per stage (for a log where there is no terminal).
    title : str
        Title of the report.
    captions : mapping, optional
        Extra caption text per figure kind (``"ecdf"``, ``"envelope"``, ``"sensitivity"``),
        for example the paper's sentence the figure tests.
    provenance : mapping, optional
        Extra key / value rows of the report's provenance table (version, git revision...).

    Returns
    -------
    RobustnessResult
        Failed scenarios are recorded (status, reasons, +inf costs), never raised.

    Notes
    -----
    Sensitivity (of Obj and of late max|e1|): Sobol' first- and total-order indices
    (SALib) when the set was drawn with the ``saltelli`` sampler, Spearman rank
    correlations otherwise (:func:`ehss.uncertainty.sensitivity`). ``peak_rss_MiB`` in the
    summary is the peak resident memory of the whole process at the end of the study.
    """
    say = log or (lambda msg: None)
    captions = dict(captions or {})
    if out is not None:
        out = Path(out)
        if out.exists() and not out.is_dir():
            raise ValueError(f"out must be a directory, got {str(out)!r}, which is a file")
    t0 = time.perf_counter()
    n_scen = len(scenario_set) if isinstance(scenario_set, ScenarioSet) else 0
    say(f"running {n_scen} scenarios ({getattr(scenario_set, 'sampler', '?')})")
    res = run_scenarios(
        controllers, plant, scenario_set, references, objective=objective,
        integrator=integrator, envelopes=True, progress=progress,
    )  # fmt: skip
    n_runs = res.metrics.shape[0] * res.metrics.shape[1] * res.metrics.shape[2]
    say(f"simulated {n_runs} runs in {res.wall_time:.1f} s; {int((~res.success).sum())} failed")

    sens: dict = {}
    for c in res.controllers:
        for r in res.references:
            for m in SENSITIVITY_METRICS:
                sens[(c, r, m)] = sensitivity(scenario_set, res.metric(m, c, r))
    say(f"sensitivity: {sens and next(iter(sens.values())).method} over "
        f"{scenario_set.n_parameters} parameters")  # fmt: skip

    ctrl_objs = _controller_objects(controllers, res.controllers)
    summary = {
        "format": FORMAT,
        "controllers": {c: _controller_info(ctrl_objs[c]) for c in res.controllers},
        "references": list(res.references),
        "scenario_set": {
            "sampler": scenario_set.sampler,
            "n": len(scenario_set),
            "seed": scenario_set.seed,
            "names": list(scenario_set.names),
            "units": list(scenario_set.units),
            "nominal": scenario_set.nominal_values.tolist(),
            "min": scenario_set.values.min(axis=0).tolist(),
            "max": scenario_set.values.max(axis=0).tolist(),
        },  # fmt: skip
        "objective": _dataclass_dict(objective),
        "integrator": _dataclass_dict(integrator),
        "summary": res.summary(COST_METRICS),
        "sensitivity": {
            c: {
                r: {m: sens[(c, r, m)].to_dict() for m in SENSITIVITY_METRICS}
                for r in res.references
            }
            for c in res.controllers
        },  # fmt: skip
        "n_runs": n_runs,
        "simulation_wall_time_s": res.wall_time,
        "simulation_time_per_run_s": res.wall_time / n_runs,
    }
    files: dict[str, Path] = {}
    if out is not None:
        files = _write(out, res, summary, sens, title, captions, provenance, say, t0)
    else:
        summary["wall_time_s"] = time.perf_counter() - t0
        summary["peak_rss_MiB"] = peak_rss_mib()
    return RobustnessResult(results=res, summary=summary, sensitivity=sens, files=files)


def _dataclass_dict(obj):
    import dataclasses

    if obj is None:
        return None
    return dataclasses.asdict(obj) if dataclasses.is_dataclass(obj) else str(obj)


def _controller_objects(controllers, labels) -> dict:
    if isinstance(controllers, Mapping):
        return {str(k): v for k, v in controllers.items()}
    return dict(zip(labels, list(controllers), strict=True))


def _write(out: Path, res, summary, sens, title, captions, provenance, say, t0) -> dict:
    from ..io import clean_stale, write_json
    from . import plots

    out.mkdir(parents=True, exist_ok=True)
    clean_stale(out, (".robustness-*", "*/.*.tmp"))  # what a killed study left
    stage = Path(tempfile.mkdtemp(dir=out, prefix=f".robustness-{os.getpid()}-"))
    try:
        rel: dict[str, str] = {}
        saved = res.save(stage)  # scenarios.json, metrics.csv, summary.json, envelopes.json
        saved["summary"].unlink()  # replaced by the study's own summary below
        for key in ("scenarios", "metrics", "envelopes"):
            rel[key] = saved[key].name
        figs = stage / "figures"
        figs.mkdir()
        figure_list = []  # (kind, reference, relative path, caption)
        for r in res.references:
            for m, xlabel, log in _ECDF_METRICS:
                vals = {c: res.metric(m, c, r) for c in res.controllers}
                positive = all((v[np.isfinite(v)] > 0).all() for v in vals.values())
                name = f"figures/ecdf_{m}__{_slug(r)}.png"
                cap = (f"ECDF of {xlabel} over {len(res.scenario_set)} scenarios, reference "
                       f"{r}; a curve ends at 1 - failure rate")  # fmt: skip
                cap = _join(cap, captions.get("ecdf"))
                plots.plot_ecdf(vals, xlabel=xlabel, log=log and positive, path=stage / name)
                rel[f"ecdf:{m}:{r}"] = name
                figure_list.append(("ecdf", r, name, cap))
        for c in res.controllers:
            for r in res.references:
                env = res.envelopes[(c, r)]
                if env["e1"] is None:
                    continue  # every scenario failed: nothing to draw (the summary says so)
                name = f"figures/envelope__{_slug(c)}__{_slug(r)}.png"
                cap = (f"{c}, reference {r}: e1 = xi1 - r and u over the scenarios (median, "
                       f"5-95 % band, worst scenario by Obj: {env['e1'].worst_index})")  # fmt: skip
                cap = _join(cap, captions.get("envelope"))
                plots.plot_envelope_panels(
                    res.t_grid, {"e1 [m]": env["e1"], "u [A]": env["u"]},
                    title=f"{c}, {r}", path=stage / name,
                )  # fmt: skip
                rel[f"envelope:{c}:{r}"] = name
                figure_list.append(("envelope", r, name, cap))
        for c in res.controllers:
            for r in res.references:
                s = sens[(c, r, "objective")]
                if not np.isfinite(s.score).any():
                    continue
                name = f"figures/sensitivity__{_slug(c)}__{_slug(r)}.png"
                what = ("Sobol' first/total order" if s.method == "sobol"
                        else "Spearman rank correlation")  # fmt: skip
                cap = _join(f"{c}, reference {r}: {what} of Obj with each parameter, most "
                            "influential first", captions.get("sensitivity"))  # fmt: skip
                plots.plot_sensitivity(s, title=f"{c}, {r}: Obj", path=stage / name)
                rel[f"sensitivity:{c}:{r}"] = name
                figure_list.append(("sensitivity", r, name, cap))
        say(f"wrote {len(figure_list)} figures")

        summary["files"] = {k: v for k, v in rel.items()}
        summary["files"].update(summary="summary.json", report_md="report.md",
                                report_html="report.html")  # fmt: skip
        summary["wall_time_s"] = time.perf_counter() - t0
        summary["peak_rss_MiB"] = peak_rss_mib()
        _report(stage, res, summary, sens, title, figure_list, provenance)
        summary["wall_time_s"] = time.perf_counter() - t0
        summary["peak_rss_MiB"] = peak_rss_mib()
        write_json(stage / "summary.json", summary)
        # Into place: the old summary goes first, the new one comes last.
        old = out / "summary.json"
        if old.exists():
            old.unlink()
        moved = sorted(p for p in stage.rglob("*") if p.is_file() and p.name != "summary.json")
        for p in [*moved, stage / "summary.json"]:
            dest = out / p.relative_to(stage)
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(p, dest)
        say(f"wrote {out}")
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    paths = {k: out / v for k, v in summary["files"].items()}
    return paths


def _join(a: str, b: str | None) -> str:
    return f"{a}. {b}" if b else a


def _report(stage, res, summary, sens, title, figure_list, provenance) -> None:
    from ..provenance import version
    from ..report import write_report

    s = res.scenario_set
    setup_rows = [
        [c, info["name"], ", ".join(f"{k} = {_fmt(v)}" for k, v in info.get("gains", {}).items())]
        for c, info in summary["controllers"].items()
    ]
    par_rows = [
        [n, u, _fmt(nom), _fmt(lo), _fmt(hi)]
        for n, u, nom, lo, hi in zip(
            s.names, s.units, s.nominal_values.tolist(), summary["scenario_set"]["min"],
            summary["scenario_set"]["max"], strict=True,
        )
    ]  # fmt: skip
    obj = summary["objective"] or {}
    integ = summary["integrator"] or {}
    setup = (
        f"{len(s)} scenarios drawn with the `{s.sampler}` sampler (seed {s.seed}), the same "
        f"set for every controller (common random numbers). Only the true plant is "
        f"perturbed; each controller keeps its design model. Horizon "
        f"{_fmt(obj.get('t_final', 20.0))} s, step budget "
        f"{_fmt(integ.get('max_steps', 'default'))} per run."
    )
    sections = [{
        "title": "Setup",
        "body": setup,
        "tables": [
            {"caption": "Controllers and gains", "header": ["label", "controller", "gains"],
             "rows": setup_rows},
            {"caption": "Uncertain parameters (range over the scenario set)",
             "header": ["parameter", "unit", "nominal", "min", "max"], "rows": par_rows},
        ],
    }]  # fmt: skip
    for r in res.references:
        rows = []
        lines = []
        for c in res.controllers:
            for m in _TABLE_METRICS:
                st = summary["summary"][c][r][m]
                rows.append([c, m, _fmt(st["mean"]), _fmt(st["std"]), _fmt(st["q05"]),
                             _fmt(st["q50"]), _fmt(st["q95"]), _fmt(st["worst"]),
                             f"{100 * st['failure_rate']:.1f} %"])  # fmt: skip
            st = summary["summary"][c][r]["objective"]
            if st["n_failed"]:
                why = "; ".join(f"{k} ({v})" for k, v in st["failure_reasons"].items())
                lines.append(f"- {c}: {st['n_failed']} of {st['n']} runs failed: {why}.")
            else:
                lines.append(f"- {c}: no failed run; Obj from {_fmt(st['best'])} to "
                             f"{_fmt(st['worst'])} (median {_fmt(st['q50'])}).")  # fmt: skip
        figs = [(stage / name, cap) for kind, ref, name, cap in figure_list
                if kind in ("ecdf", "envelope") and ref == r]  # fmt: skip
        sections.append({
            "title": f"Reference {r}",
            "body": "\n".join(lines),
            "tables": [{"caption": f"Statistics over the scenarios, reference {r} (failed "
                        "runs excluded from mean, std and quantiles; worst is inf if any failed)",
                        "header": ["controller", "metric", "mean", "std", "q05", "q50", "q95",
                                   "worst", "failed"], "rows": rows}],
            "figures": figs,
        })  # fmt: skip
    sens_rows, sens_lines = [], []
    for (c, r, m), sr in sens.items():
        top = _top(sr)
        sens_rows.append([c, r, m, sr.method, ", ".join(top) if top else "-", sr.message or ""])
        if m == "objective" and top:
            sens_lines.append(f"- {c}, {r}: Obj depends most on {top[0]}.")
    sections.append({
        "title": "Sensitivity",
        "body": "Sobol' indices (SALib) for a `saltelli` set, Spearman rank correlations "
                "otherwise; failed runs enter as the worst rank.\n\n" + "\n".join(sens_lines),
        "tables": [{"caption": "Parameters ranked by influence (total-order index or |rho|)",
                    "header": ["controller", "reference", "metric", "method", "ranking",
                               "note"], "rows": sens_rows}],
        "figures": [(stage / name, cap) for kind, _, name, cap in figure_list
                    if kind == "sensitivity"],
    })  # fmt: skip
    sections.append({
        "title": "Cost",
        "body": (f"{summary['n_runs']} runs simulated in "
                 f"{summary['simulation_wall_time_s']:.2f} s "
                 f"({1e3 * summary['simulation_time_per_run_s']:.2f} ms per run); peak "
                 f"resident memory of the process {summary['peak_rss_MiB']:.0f} MiB. No "
                 "per-step state is kept: only the metrics and the envelopes on the Obj "
                 "grid."),
    })  # fmt: skip
    prov = {"ehss version": version(), "sampler": s.sampler, "seed": s.seed, "n": len(s)}
    prov.update(dict(provenance or {}))
    write_report(stage, title, sections, prov)


def _top(sr: SensitivityResult, k: int = 3) -> list[str]:
    """The first k parameters of the ranking that have a finite score."""
    score = dict(zip(sr.names, np.asarray(sr.score, dtype=float), strict=True))
    return [n for n in sr.ranking if np.isfinite(score[n])][:k]
