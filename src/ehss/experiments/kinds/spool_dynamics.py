"""The paper's Assumption 3 tested: every compared controller, with its gains from this
reproduction, on the paper's plant with second-order spool dynamics over a sweep of valve
bandwidths, and each re-tuned by ABC on the plant with a real valve's spool
(docs/plants.md, "Spool dynamics"; docs/interpretations.md, section 1).

The sweep reaches from far above any real valve (tens of kHz, where the spool is
indistinguishable from none) to below the plant's hydraulic natural frequency, with the
50-300 Hz of real servo valves inside. Each run records Obj, the late error, the peak
current and, in the last :data:`LC_WINDOW` seconds of the run, the amplitude and frequency
of the oscillation of the applied current and of the load pressure (a limit cycle). The
bandwidth at which a controller's Obj first exceeds :data:`LOSS_FACTOR` times its Obj
without a spool (or its run fails) is the claims ledger's evidence for "spool dynamics can
be neglected"; the sweep is repeated at a tenth of the tolerance (a digital loop: twice the
substeps), and a verdict that changes there is fragile.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ...plant import PAPER, Spool
from ..common import _fmt, _log, _write_json, call, fingerprint, in_processes, make_plant
from ..handlers import register_kind
from ..registry import COMPARED

# A controller has lost its nominal performance once its Obj exceeds this multiple of its
# Obj without a spool (or its run fails).
LOSS_FACTOR = 2.0
# The bandwidths of real servo valves [Hz] (catalogue -90 degree frequencies).
REAL_VALVES_HZ = (50.0, 300.0)
# The window at the end of a run over which an oscillation is measured [s].
LC_WINDOW = 5.0
# Stored samples per objective sample: 0.2 ms at Obj's 0.01 s, so that an oscillation up to
# 1 kHz is resolved with at least five samples a period.
REFINE = 50
# An oscillation counts as a limit cycle when its current amplitude exceeds this fraction of
# the run's peak current.
LC_FRACTION = 1e-3
# The zero-order hold's RK4 substeps are chosen so that substep x spool natural frequency
# stays below this (RK4 is stable to 2.8 on the imaginary axis; 0.5 keeps it accurate).
SUBSTEP_OMEGA_H = 0.5
# The second numerical setting of the sweep (the ledger's recheck): rtol times this, and
# for a digital loop (whose fixed step rtol does not touch) this many times the substeps.
RECHECK_RTOL_FACTOR = 0.1
RECHECK_SUBSTEP_FACTOR = 2

_FIELDS = ("plant", "reference", "disturbance", "t_final", "spool_bandwidths_hz",
           "spool_damping", "spool_retune_hz", "spool_max_steps", "tuning_rtol",
           "tuning_method", "colony_size", "max_cycles", "seed")  # fmt: skip


def hydraulic_natural_frequency_hz(params=PAPER) -> float:
    """The design model's hydraulic natural frequency sqrt(4 B S^2 / (V_t m)) / (2 pi) [Hz]."""
    p = params
    return math.sqrt(4.0 * p.bulk_modulus * p.piston_area**2 / (p.total_volume * p.mass)) / (
        2.0 * math.pi
    )


def limit_cycle(t, y, t_end: float) -> tuple[float, float]:
    """(amplitude, frequency [Hz]) of ``y`` over the last :data:`LC_WINDOW` s before
    ``t_end`` (the second half of a shorter run): half its peak-to-peak, and the peak of its
    Hann-windowed spectrum (0 for a constant signal)."""
    w = (t > t_end - min(LC_WINDOW, 0.5 * t_end)) & (t <= t_end) & np.isfinite(y)
    if w.sum() < 8:
        return math.nan, math.nan
    ts, ys = t[w], y[w] - np.mean(y[w])
    amp = 0.5 * float(np.ptp(ys))
    if amp == 0.0:
        return 0.0, 0.0
    spec = np.abs(np.fft.rfft(ys * np.hanning(ys.size)))
    freq = np.fft.rfftfreq(ys.size, d=float(np.median(np.diff(ts))))
    return amp, float(freq[1 + int(np.argmax(spec[1:]))])


def _integrator(spec, controller, bandwidth_hz, rtol_factor: float):
    integ = spec.integrator(spec.spool_max_steps, math.inf)
    changes = {"rtol": integ.rtol * rtol_factor}
    if controller.sample_period is not None:
        sub = integ.zoh_substeps
        if bandwidth_hz is not None:
            omega = 2.0 * math.pi * bandwidth_hz
            sub = max(sub, math.ceil(controller.sample_period * omega / SUBSTEP_OMEGA_H))
        changes["zoh_substeps"] = sub * (1 if rtol_factor == 1.0 else RECHECK_SUBSTEP_FACTOR)
    return dataclasses.replace(integ, **changes)


def sweep_run(spec, controller, bandwidth_hz, rtol_factor, objective) -> dict:
    """One run of ``controller`` on the paper plant with a spool of ``bandwidth_hz`` [Hz]
    (None: no spool): its scores and the oscillation of u [A] and xi3 [Pa] at its end."""
    from ...simulate import simulate

    plant = make_plant(spec)
    if bandwidth_hz is not None:
        plant = plant.replace(spool=Spool(bandwidth_hz=bandwidth_hz, damping=spec.spool_damping))
    integ = _integrator(spec, controller, bandwidth_hz, rtol_factor)
    t0 = time.perf_counter()
    res = simulate(plant, controller, spec.reference, objective=objective, integrator=integ,
                   refine=REFINE)  # fmt: skip
    t_end = res.stats["failure_time_s"] or objective.t_final
    ua, uf = limit_cycle(res.t, res.u, t_end)
    pa, pf = limit_cycle(res.t, res.x[:, 2], t_end)
    m = res.metrics
    umax = float(np.nanmax(np.abs(res.u))) if np.isfinite(res.u).any() else math.nan
    return {
        "bandwidth_hz": bandwidth_hz,
        "success": bool(res.success),
        "message": res.message,
        "failure_time_s": res.stats["failure_time_s"],
        "objective": float(res.objective),
        "late_max_abs_e1": float(m["late_max_abs_e1"]) if res.success else math.inf,
        "max_abs_u": umax,
        "u_amplitude": ua, "u_frequency_hz": uf,
        "xi3_amplitude": pa, "xi3_frequency_hz": pf,
        # a failed run's end is its blow-up, not a limit cycle
        "limit_cycle": bool(res.success and ua > LC_FRACTION * umax),
        "steps": int(res.stats["steps"]),
        "zoh_substeps": integ.zoh_substeps if controller.sample_period else None,
        "wall_time_s": time.perf_counter() - t0,
    }  # fmt: skip


def threshold(nominal: float, rows: list) -> dict:
    """Where a controller loses its nominal performance: scanning the sweep from the
    highest bandwidth down, ``loses_at_hz`` is the first bandwidth whose run fails or whose
    Obj exceeds LOSS_FACTOR x ``nominal``, ``keeps_down_to_hz`` the lowest bandwidth above
    it (None where it loses already at the highest, or never)."""
    keeps = None
    for r in sorted(rows, key=lambda r: -r["bandwidth_hz"]):
        if not r["success"] or not r["objective"] <= LOSS_FACTOR * nominal:
            return {"loses_at_hz": r["bandwidth_hz"], "keeps_down_to_hz": keeps}
        keeps = r["bandwidth_hz"]
    return {"loses_at_hz": None, "keeps_down_to_hz": keeps}


def _compared(rep, spec) -> list:
    """(label, controller, registered name, settings) of every compared controller with
    its gains from this reproduction (``Reproduction.controllers``)."""
    out = []
    for label, ctrl, _ in rep.controllers(spec):
        base = label.split(" (")[0]
        name, settings, _ = COMPARED[base]
        settings = {**settings, **spec.controller_settings.get(base, {})}
        if name == "adaptive-backstepping":
            settings["variant"] = ctrl.variant
        out.append((label, ctrl, name, settings))
    return out


def retune_problem(spec, name: str, settings: dict):
    """The Table 2 problem of ``name`` (its gains in their documented boxes; ABC-BSC and BSC
    in Table 2's) on the paper plant with the spool of a real valve (``spool_retune_hz``)."""
    from ...controllers import REGISTRY as CONTROLLERS
    from ...tuning import problem_from_dict
    from ..common import tuning_problem_dict

    gt = CONTROLLERS[name].gains_type
    bounds = list(gt.bounds())
    if name in ("adaptive-backstepping", "backstepping"):
        bounds = [spec.lam_bounds, spec.gamma_bounds]
    tune = {g: {"low": lo, "high": hi, "scale": sc}
            for g, (lo, hi), sc in zip(gt.NAMES, bounds, gt.SCALES, strict=True)}  # fmt: skip
    d = tuning_problem_dict(spec, name, tune, settings=settings)
    d["plant"]["spool"] = {"bandwidth_hz": spec.spool_retune_hz, "damping": spec.spool_damping}
    d["objective"]["integrator"]["max_steps"] = spec.spool_max_steps
    d["objective"]["integrator"].pop("max_step_rate", None)
    if settings.get("sample_period"):
        omega = 2.0 * math.pi * spec.spool_retune_hz
        d["objective"]["integrator"]["zoh_substeps"] = max(
            1, math.ceil(settings["sample_period"] * omega / SUBSTEP_OMEGA_H))
    return problem_from_dict(d, source=f"registry[{spec.key}] re-tuning of {name}")


def _retune(problem) -> dict:
    from ...tuning import solve

    t0 = time.perf_counter()
    res = solve(problem, [problem.plant], workers=1)
    names = problem.names
    return {"objective": float(res.fun), "gains": dict(zip(names, map(float, res.x), strict=True)),
            "nfev": int(res.nfev), "wall_time_s": time.perf_counter() - t0}  # fmt: skip


def _jobs(rep, spec, items, objective) -> dict:
    jobs = {}
    for label, ctrl, _, _ in items:
        for factor in (1.0, RECHECK_RTOL_FACTOR):
            for bw in (None, *spec.spool_bandwidths_hz):
                jobs[("sweep", label, factor, bw)] = (spec, ctrl, bw, factor, objective)
    return jobs


def _compute(rep, spec, items, objective) -> dict:
    """Every sweep run and re-tuning, in ``rep.run_workers`` processes."""
    jobs = {k: (sweep_run, *a) for k, a in _jobs(rep, spec, items, objective).items()}
    for label, _, name, settings in items:
        jobs[("retune", label)] = (_retune, retune_problem(spec, name, settings))
    if rep.run_workers > 1:
        return dict(in_processes(call, jobs, rep.run_workers))
    return {k: call(*a) for k, a in jobs.items()}


def _summarize(spec, items, done, objective) -> dict:
    per = {}
    for label, ctrl, name, _ in items:
        entry = {"controller": name, "gains": ctrl.gains.as_dict()}
        for factor, key in ((1.0, "sweep"), (RECHECK_RTOL_FACTOR, "recheck")):
            nominal = done[("sweep", label, factor, None)]
            rows = [done[("sweep", label, factor, bw)] for bw in spec.spool_bandwidths_hz]
            entry[key] = {"rtol": spec.tuning_rtol * factor, "nominal": nominal, "rows": rows,
                          **threshold(nominal["objective"], rows)}  # fmt: skip
        tuned = done[("retune", label)]
        entry["retuned"] = tuned
        per[label] = entry
    return per


def run(rep, key) -> dict:
    spec = rep.spec(key)
    folder = rep.out / "spool_dynamics"
    objective = rep.objective(spec)
    items = _compared(rep, spec)
    gains = {label: ctrl.gains.as_dict() for label, ctrl, _, _ in items}
    fp = fingerprint(spec, _FIELDS, gains=gains)
    path = folder / "summary.json"
    if rep.resume and path.exists():
        from ...io import read_json_strict

        saved = read_json_strict(path, what="the spool-dynamics summary")
        if saved.get("fingerprint") == fp:
            _log(f"spool-dynamics: reusing {path}")
            return saved
    t0 = time.perf_counter()
    n = len(items) * 2 * (1 + len(spec.spool_bandwidths_hz))
    _log(f"spool-dynamics: {n} runs and {len(items)} re-tunings at {spec.spool_retune_hz:g} Hz")
    done = _compute(rep, spec, items, objective)
    out = {
        "fingerprint": fp,
        "bandwidths_hz": list(spec.spool_bandwidths_hz),
        "damping": spec.spool_damping,
        "retune_hz": spec.spool_retune_hz,
        "hydraulic_natural_frequency_hz": hydraulic_natural_frequency_hz(),
        "loss_factor": LOSS_FACTOR,
        "real_valves_hz": list(REAL_VALVES_HZ),
        "controllers": _summarize(spec, items, done, objective),
        "wall_time_s": time.perf_counter() - t0,
    }
    _write_json(path, out)
    _write_csv(folder / "sweep.csv", out)
    _log(f"spool-dynamics: done in {out['wall_time_s']:.1f} s")
    return out


def _write_csv(path, out) -> None:
    import csv

    from ...io import atomic_path

    cols = ("success", "objective", "late_max_abs_e1", "max_abs_u", "u_amplitude",
            "u_frequency_hz", "xi3_amplitude", "xi3_frequency_hz", "limit_cycle",
            "steps")  # fmt: skip
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["controller", "rtol", "bandwidth_hz", *cols])
        for label, e in out["controllers"].items():
            for key in ("sweep", "recheck"):
                s = e[key]
                for r in (s["nominal"], *s["rows"]):
                    bw = "none" if r["bandwidth_hz"] is None else f"{r['bandwidth_hz']:g}"
                    w.writerow([label, f"{s['rtol']:g}", bw, *(r[c] for c in cols)])


def evidence(value: dict, key: str = "sweep") -> dict:
    """The ledger's evidence of the sweep (``key``: "sweep" or "recheck"): per label, the
    nominal Obj, the threshold, and Obj / success per bandwidth."""
    out = {}
    for label, e in value["controllers"].items():
        s = e[key]
        out[label] = {
            "nominal_objective": s["nominal"]["objective"],
            "loses_at_hz": s["loses_at_hz"], "keeps_down_to_hz": s["keeps_down_to_hz"],
            "rows": [(r["bandwidth_hz"], r["success"], r["objective"]) for r in s["rows"]],
        }  # fmt: skip
    return out


def _figure(rep, value) -> tuple:
    from ...report.figures import _figure as new_figure
    from ...report.figures import _save

    fig, axes = new_figure((7.0, 4.2))
    ax = axes[0, 0]
    for label, e in value["controllers"].items():
        s = e["sweep"]
        nom = s["nominal"]["objective"]
        bw = [r["bandwidth_hz"] for r in s["rows"]]
        ratio = [r["objective"] / nom if r["success"] else np.nan for r in s["rows"]]
        ax.plot(bw, ratio, marker="o", label=label)
        failed = [b for b, r in zip(bw, s["rows"], strict=True) if not r["success"]]
        if failed:
            ax.plot(failed, [LOSS_FACTOR * 4] * len(failed), "x", color=ax.lines[-1].get_color())
    ax.axvspan(*REAL_VALVES_HZ, color="0.85", label="real servo valves")
    ax.axhline(LOSS_FACTOR, color="k", ls="--", lw=0.8,
               label=f"{LOSS_FACTOR:g} x Obj without spool")  # fmt: skip
    ax.axvline(value["hydraulic_natural_frequency_hz"], color="k", ls=":", lw=0.8,
               label="hydraulic natural frequency")  # fmt: skip
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("spool bandwidth (-90 deg frequency) [Hz]")
    ax.set_ylabel("Obj / Obj without spool [1]")
    ax.set_title("Obj against the valve's bandwidth (x: run failed)")
    ax.legend(fontsize=7, ncol=2)
    png = _save(fig, rep.out / "spool_dynamics" / "obj_vs_bandwidth.png")
    return png, "Obj over the spool bandwidth, each controller with its reproduced gains"


def section(rep, produced):
    value = next(v for k, v in produced.items() if rep.spec(k).kind == "spool-dynamics")
    rows, lrows, trows = [], [], []
    for label, e in value["controllers"].items():
        s, r2 = e["sweep"], e["recheck"]
        rows.append([label, _fmt(s["nominal"]["objective"], 4),
                     _fmt(s["keeps_down_to_hz"], 4), _fmt(s["loses_at_hz"], 4),
                     _fmt(r2["keeps_down_to_hz"], 4), _fmt(r2["loses_at_hz"], 4)])  # fmt: skip
        for r in s["rows"]:
            if r["success"] and r["limit_cycle"]:
                lrows.append([label, _fmt(r["bandwidth_hz"], 4), "limit cycle",
                              _fmt(r["objective"], 4), _fmt(r["max_abs_u"], 3),
                              _fmt(r["u_amplitude"], 3), _fmt(r["u_frequency_hz"], 4),
                              _fmt(r["xi3_amplitude"], 3),
                              _fmt(r["xi3_frequency_hz"], 4)])  # fmt: skip
            elif not r["success"]:  # its end is a blow-up: no oscillation to measure
                lrows.append([label, _fmt(r["bandwidth_hz"], 4),
                              f"failed at t = {_fmt(r['failure_time_s'], 3)} s: {r['message']}",
                              "-", _fmt(r["max_abs_u"], 3), "-", "-", "-", "-"])  # fmt: skip
        t = e["retuned"]
        at = next((r for r in s["rows"] if r["bandwidth_hz"] == value["retune_hz"]), None)
        trows.append([label, _fmt(at["objective"], 4) if at else "-", _fmt(t["objective"], 4),
                      ", ".join(f"{k} = {_fmt(v, 4)}" for k, v in t["gains"].items()),
                      str(t["nfev"])])  # fmt: skip
    wn = value["hydraulic_natural_frequency_hz"]
    body = (
        f"The paper neglects the spool's dynamics (Assumption 3). Here the plant's valve has a "
        f"second-order spool (damping {value['damping']:g}) at -90 degree frequencies from "
        f"{max(value['bandwidths_hz']):g} Hz down to {min(value['bandwidths_hz']):g} Hz; the "
        f"plant's hydraulic natural frequency is {wn:.1f} Hz and real servo valves have "
        f"{REAL_VALVES_HZ[0]:g}-{REAL_VALVES_HZ[1]:g} Hz. A controller has lost its nominal "
        f"performance where Obj exceeds {LOSS_FACTOR:g}x its Obj without a spool or the run "
        f"fails. Sweep and re-tuning took {value['wall_time_s']:.1f} s; the per-run data is in "
        "spool_dynamics/sweep.csv."
    )
    return {
        "title": "Spool dynamics: the paper's Assumption 3 tested",
        "body": body,
        "figures": [_figure(rep, value)],
        "tables": [
            {"caption": f"Where each controller loses {LOSS_FACTOR:g}x its Obj (at rtol and "
                        f"at rtol x {RECHECK_RTOL_FACTOR:g})",
             "header": ["controller", "Obj without spool", "keeps it down to [Hz]",
                        "loses it at [Hz]", "keeps (rtol/10) [Hz]", "loses (rtol/10) [Hz]"],
             "rows": rows},
            {"caption": "Runs with a limit cycle or a failure (oscillation over the last "
                        f"{LC_WINDOW:g} s)",
             "header": ["controller", "bandwidth [Hz]", "end", "Obj", "max|u| [A]",
                        "u amplitude [A]", "u frequency [Hz]", "xi3 amplitude [Pa]",
                        "xi3 frequency [Hz]"], "rows": lrows},
            {"caption": f"Re-tuned by ABC on the plant with a {value['retune_hz']:g} Hz spool",
             "header": ["controller", "Obj, reproduced gains", "Obj, re-tuned", "gains",
                        "evaluations"], "rows": trows},
        ],
    }  # fmt: skip


register_kind("spool-dynamics", run=run, section=section, order=45)
