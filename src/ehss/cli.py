"""Command line: ``ehss simulate``, ``ehss tune``, ``ehss reproduce``, ``ehss robustness``,
``ehss list``, ...

The CLI is a function of argv (``main(argv=None) -> int``) calling the library in-process.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from . import __version__


def _parse_value(cls, key: str, value: str):
    """A ``--set`` value as the type of the controller field (or gain) it sets."""
    import dataclasses

    kind = "float"
    if key not in cls.gains_type.NAMES:
        ftype = {f.name: str(f.type) for f in dataclasses.fields(cls)}[key]
        if ftype == "str":
            return value
        if ftype == "bool":
            if value.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"--set {key}: expected true or false, got {value!r}")
            return value.lower() in ("true", "1")
        if ftype.startswith("tuple"):
            raise ValueError(f"--set {key}: a tuple setting is set in a problem file, not --set")
        if "None" in ftype and value.lower() == "none":
            return None
        kind = "int" if ftype.startswith("int") else "float"
    try:
        number = int(value) if kind == "int" else float(value)
    except ValueError:
        raise ValueError(f"--set {key}: expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"--set {key}: expected a finite number, got {value!r}")
    return number


def _parse_sets(controller: str, items: list[str]) -> dict:
    """``KEY=VALUE`` items as settings of the registered controller ``controller``."""
    from .controllers import REGISTRY

    cls = REGISTRY[controller]
    valid = cls.setting_names()
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        if key not in valid:
            raise ValueError(
                f"--set: unknown key {key!r} for controller {controller!r}; valid: {list(valid)}"
            )
        out[key] = _parse_value(cls, key, value)
    return out


def _build_controller(name: str, sets: dict):
    from .controllers import controller_from_name

    return controller_from_name(name, **sets)


def check_out_dir(path, option: str = "--out") -> Path:
    """Refuse an output folder that is a file or cannot be written, before any work."""
    import os

    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{option} must be a directory, got {str(out)!r}, which is a file")
    probe = out
    while not probe.exists():  # the nearest existing ancestor must be writable
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{option} {str(out)!r} cannot be created: {str(probe)!r} is a file")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(
            f"{option} {str(out)!r} is not writable (no write access to {str(probe)!r})"
        )
    return out


def _cmd_simulate(args) -> int:
    if args.problem is not None:
        return _cmd_simulate_problem(args)
    if args.gains is not None:
        raise ValueError("--gains needs --problem (the problem the gains were tuned on)")
    from .io import OutputSet, dumps_strict
    from .plant import Disturbance, plant_from_name
    from .references import parse_reference
    from .simulate import Integrator, simulate

    out = check_out_dir(args.out)
    controller = _build_controller(args.controller, _parse_sets(args.controller, args.set))
    plant = plant_from_name(args.plant, disturbance=Disturbance(offset=args.disturbance))
    reference = parse_reference(args.reference)
    from .objective import Objective

    res = simulate(
        plant, controller, reference, objective=Objective(t_final=args.t_final),
        integrator=Integrator(method=args.method, rtol=args.rtol), refine=args.refine,
    )  # fmt: skip
    summ = res.summary()
    summary = {
        "controller": args.controller,
        "gains": controller.gains.as_dict(),
        "settings": {
            "plant": args.plant, "reference": args.reference, "disturbance": args.disturbance,
            "controller": controller.settings(),
            **res.settings,
        },
        "success": res.success,
        "message": res.message,
        "objective": res.objective if res.success else None,
        "metrics_partial": summ["metrics_partial"],
        "failure_time_s": summ["failure_time_s"],
        "metrics": summ["metrics"],
        "peak_valve_current_A": res.metrics["max_abs_u"],
        "peak_pressure_ratio": res.metrics["peak_pressure_ratio"],
        "integrator": res.stats,
    }  # fmt: skip
    from .report import plot_response

    # Everything goes to temporaries first; the old folder content is replaced only once
    # every file is complete, summary.json last (Ctrl-C or a full disk leave the old run).
    with OutputSet(out, last="summary.json") as files:
        res.write_files(files)
        plot_response([res], [controller.label], files.path("response.png"),
                      title=f"{args.controller}, {args.reference}, {args.plant}")  # fmt: skip
        files.path("summary.json").write_text(dumps_strict(summary) + "\n")
    head = f"{args.controller} on {args.reference} ({args.plant}): "
    tail = (
        f"peak |u| = {res.metrics['max_abs_u']:.4g} A; {res.stats['steps']} steps "
        f"({res.stats['method']}, {res.stats['wall_time_s']:.3f} s) -> {out}"
    )
    if res.success:
        print(
            f"{head}ok; Obj = {res.objective:.6g}; "
            f"steady-state e1 = {res.metrics['steady_state_e1']:.6g} m; {tail}"
        )
    else:
        t_fail = summ["failure_time_s"]
        when = f" at t = {t_fail:.6g} s" if t_fail is not None else ""
        print(f"{head}FAILED{when}: {res.message}; no Obj (metrics up to the failure); {tail}")
    return 0 if res.success else 1


def _cmd_simulate_problem(args) -> int:
    """``simulate --problem P [--gains best.json]``: every reference of P on its nominal
    plant (and, with an [uncertainty] table, the problem's aggregate over its scenarios)."""
    import numpy as np

    from .io import OutputSet, dumps_strict
    from .report import plot_response
    from .simulate import simulate
    from .tuning import load_problem, read_gains
    from .tuning.robust import RobustObjective

    if args.set:
        raise ValueError("--set does not combine with --problem: fixed settings come from the "
                         "problem's [controller.settings], gains from --gains")  # fmt: skip
    problem = load_problem(args.problem)
    controller = read_gains(problem, args.gains) if args.gains else problem.controller
    out = check_out_dir(args.out)
    G = controller.tunable_vector()[None, :]
    tuned_x = G[:, [controller.tunable_names().index(n) for n in problem.names]]
    nominal_cost = float(RobustObjective(problem, [problem.plant])(tuned_x)[0])
    robust = None
    if problem.uncertainty is not None:
        sset = problem.uncertainty.sample()
        plants = (
            [problem.plant] if problem.aggregate.kind == "nominal" else sset.plants(problem.plant)
        )
        robust = float(RobustObjective(problem, plants)(tuned_x)[0])
    sims, per_ref = [], []
    for ref in problem.references:
        res = simulate(problem.plant, controller, ref.signal, objective=problem.objective,
                       integrator=problem.integrator, refine=args.refine)  # fmt: skip
        sims.append(res)
        per_ref.append({"r": ref.r, "weight": ref.weight, **res.summary()})
    summary = {
        "controller": problem.controller_name, "gains": controller.gains.as_dict(),
        "settings": controller.settings(), "problem": str(args.problem),
        "gains_file": args.gains, "cost_nominal": nominal_cost,
        "cost_aggregate": robust, "aggregate": problem.aggregate.label(),
        "references": per_ref,
    }  # fmt: skip
    with OutputSet(out, last="summary.json") as files:
        for k, (ref, res) in enumerate(zip(problem.references, sims, strict=True)):
            plot_response([res], [controller.label], files.path(f"response_{k}.png"),
                          title=f"{problem.controller_name}, {ref.r}")  # fmt: skip
        files.path("summary.json").write_text(dumps_strict(summary) + "\n")
    agg = f"; {problem.aggregate.label()} over the scenarios = {robust:.6g}" if robust else ""
    ok = all(r.success for r in sims)
    print(
        f"{problem.controller_name} on {problem.source}: nominal cost = {nominal_cost:.6g}"
        f"{agg}; {sum(r.success for r in sims)}/{len(sims)} references ok -> {out}"
    )
    return 0 if ok and np.isfinite(nominal_cost) else 1


def _cmd_tune(args) -> int:
    from .tuning import EXAMPLE, load_problem, tune

    if args.example:
        print(EXAMPLE, end="")
        return 0
    if args.problem is None:
        raise ValueError("tune needs a problem file (ehss tune problem.toml --out DIR), or "
                         "--example to print one")  # fmt: skip
    problem = load_problem(args.problem)
    changes = {k: v for k, v in (("colony", args.colony), ("max_cycles", args.cycles),
                                 ("seed", args.seed)) if v is not None}  # fmt: skip
    if changes:
        for k, v in changes.items():
            if v < (4 if k == "colony" else 0) or (k == "colony" and v % 2):
                raise ValueError(f"--{k.replace('max_', '')}: expected "
                                 f"{'an even integer >= 4' if k == 'colony' else 'an integer >= 0'}"
                                 f", got {v}")  # fmt: skip
        problem = problem.with_optimizer(**changes)
    if args.workers is not None and args.workers != 1 and problem.optimizer.updating != "deferred":
        raise ValueError("--workers needs the problem's optimizer.updating = 'deferred'")
    out = check_out_dir(args.out)
    best = tune(problem, out, resume=args.resume, workers=args.workers,
                scheduler=args.scheduler, progress=sys.stderr.isatty(),
                log=lambda m: print(m, file=sys.stderr))  # fmt: skip
    gains = ", ".join(f"{k} = {v:.6g}" for k, v in best["gains"].items() if k in best["tuned"])
    print(
        f"best cost {best['objective']:.6g} at {gains} ({best['nfev']} evaluations, "
        f"{best['wall_time_s']:.1f} s) -> {out}"
    )
    return 0 if math.isfinite(best["objective"]) else 1


def _cmd_reproduce(args) -> int:
    from .experiments import load_config, reproduce

    check_out_dir(args.out)
    config = load_config(args.config) if args.config else None
    progress = sys.stderr.isatty()
    html = reproduce(
        args.experiments or ["all"], out=args.out, quick=args.quick, workers=args.workers,
        scheduler=args.scheduler, config=config, resume=args.resume, progress=progress,
        scheduler_timeout=args.scheduler_timeout, run_workers=args.run_workers,
    )  # fmt: skip
    print(f"report: {html}")
    return 0


def _cmd_compile(args) -> int:
    from .warmup import main as warm_up_main

    return warm_up_main(["--quiet"] if args.quiet else [])


def _cmd_list(args) -> int:
    from .experiments import REGISTRY

    print(f"{'key':<13} {'paper':<22} {'expected':>9}  title")
    for key, spec in REGISTRY.items():
        print(f"{key:<13} {spec.paper_ref:<22} {spec.expected_time_s:>8.0f}s  {spec.title}")
    return 0


def _cmd_frequency_response(args) -> int:
    import time

    import numpy as np

    from .analysis.frequency import (
        frequency_response,
        parse_frequencies,
        pid_gains_of,
        pid_loop_response,
        write_frequency_response,
    )
    from .plant import Disturbance, plant_from_name

    t0 = time.perf_counter()
    omegas = parse_frequencies(args.freqs)
    phase_at = parse_frequencies(args.phase_at) if args.phase_at else [
        w for w in (1.0, 10.0, 100.0, 1000.0) if omegas[0] <= w <= omegas[-1]
    ]  # fmt: skip
    controller = _build_controller(args.controller, _parse_sets(args.controller, args.set))
    plant = plant_from_name(args.plant, disturbance=Disturbance(offset=args.disturbance))
    resp = frequency_response(
        plant, controller, omegas, amplitude=args.amplitude, settle_periods=args.settle_periods,
        fit_periods=args.fit_periods, settle_time=args.settle_time,
    )  # fmt: skip
    gains = pid_gains_of(controller)
    linear = pid_loop_response(plant, gains, omegas) if gains is not None else None
    settings = {"controller": args.controller, "set": list(args.set), "plant": args.plant,
                "disturbance_m_s": args.disturbance, "freqs": args.freqs,
                "wall_time_s": time.perf_counter() - t0}  # fmt: skip
    summary = write_frequency_response(
        resp, args.out, linear=linear, phase_at=np.asarray(phase_at, dtype=float),
        settings=settings, title=f"{args.controller}, A = {args.amplitude:g} m, {args.plant}",
    )  # fmt: skip
    bw = summary["bandwidth_rad_s"]
    lags = ", ".join(f"{p['lag_deg']:.3g} deg at {p['omega_rad_s']:g} rad/s"
                     for p in summary["phase_lag_deg"])  # fmt: skip
    bw_text = f"{bw:.4g} rad/s" if bw is not None else "not crossed in band"
    print(
        f"{args.controller}: {len(omegas) - summary['n_failed']}/{len(omegas)} points ok; "
        f"bandwidth {bw_text}{'; phase lag ' + lags if lags else ''}; "
        f"{time.perf_counter() - t0:.1f} s -> {args.out}"
    )
    return 0


def _cmd_identify(args) -> int:
    import time

    from .analysis.identify import identify, load_record, parse_bounds, write_identification
    from .plant import Disturbance, plant_from_name

    t0 = time.perf_counter()
    names = [n.strip() for n in args.params.split(",") if n.strip()]
    bounds = parse_bounds(args.bounds, names)
    record = load_record(args.record)
    plant = plant_from_name(args.plant, disturbance=Disturbance(offset=args.disturbance))
    res = identify(record, names, plant=plant, bounds=bounds, rel_bounds=args.rel_bounds,
                   n_sources=args.sources, max_cycles=args.cycles, rng=args.seed)  # fmt: skip
    res.settings["plant"] = args.plant
    res.settings["disturbance_m_s"] = args.disturbance
    write_identification(res, args.out, title=f"identify {', '.join(names)} ({args.record})")
    for i, n in enumerate(names):
        print(f"{n} = {res.values[i]:.6g} {res.units[i]}  (95 % CI {res.ci_low[i]:.6g} .. "
              f"{res.ci_high[i]:.6g})")  # fmt: skip
    rms = ", ".join(f"{k} {v:.3g}" for k, v in res.residual_rms.items())
    print(f"residual RMS {rms}; {res.message}; {time.perf_counter() - t0:.1f} s -> {args.out}")
    return 0 if res.success else 1


# ------------------------------------------------------------------------ ehss robustness
EXAMPLE_UNCERTAINTY = Path(__file__).resolve().parents[2] / "examples" / "uncertainty.toml"
_GROUP_KEYS = ("set", "gains", "from_reproduce", "variant")
TABLE2_VARIANTS = ("paper", "certainty-equivalence")


class _ControllerGroup(argparse.Action):
    """``--controller`` opens a group; ``--set``/``--gains``/``--from-reproduce``/``--variant``
    after it (up to the next ``--controller``) belong to it. Options given before the first
    ``--controller`` belong to the first one."""

    def __call__(self, parser, namespace, values, option_string=None):
        groups = getattr(namespace, "groups", None)
        if groups is None:
            groups = []
            namespace.groups = groups
        if self.dest == "controller":
            if groups and groups[-1]["controller"] is None:
                groups[-1]["controller"] = values
            else:
                groups.append(_new_group(values))
            return
        if not groups:
            groups.append(_new_group(None))
        g = groups[-1]
        if self.dest == "set":
            g["set"].append(values)
        elif g[self.dest] is not None:
            g["errors"].append(f"{option_string} given twice for one --controller")
        else:
            g[self.dest] = values


def _new_group(name):
    return {"controller": name, "set": [], "gains": None, "from_reproduce": None,
            "variant": None, "errors": []}  # fmt: skip


def _reject_constant(name):
    raise ValueError(f"non-standard JSON constant {name!r} (strict JSON has no NaN/Infinity)")


def _tuples(v):
    if isinstance(v, list):
        return tuple(_tuples(x) for x in v)
    return v


def read_gains_file(path, controller: str) -> tuple[dict, dict]:
    """(gains, settings) of ``controller`` from a strict JSON gains file.

    Accepted forms: ``{"controller": name, "gains": {...}, "settings": {...}}`` (what
    ``ehss tune`` writes; ``settings`` may also be ``ehss simulate``'s summary settings with
    a nested ``"controller"`` table), and a ``"best"`` wrapper ``{"best": {"lam": ...,
    "gamma_a": ..., "objective": ...}, "variant": ...}`` (``ehss reproduce``'s
    table2/<variant>/summary.json; keys of ``best`` that are not gains are ignored, and a
    top-level ``variant`` becomes the controller's ``variant`` setting).
    """
    import json

    from .controllers import REGISTRY

    path = Path(path)
    where = f"--gains {str(path)!r}"
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"{where}: cannot read the gains file: {exc.strerror}") from None
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where}: not valid JSON: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
    cls = REGISTRY[controller]
    names = cls.gains_type.NAMES
    named = data.get("controller")
    if isinstance(named, str) and named != controller:
        raise ValueError(f"{where} holds gains of controller {named!r}, not {controller!r}")
    if isinstance(data.get("gains"), dict):
        raw = data["gains"]
        unknown = sorted(set(raw) - set(names))
        if unknown:
            raise ValueError(
                f"{where}: unknown gain(s) {unknown} for controller {controller!r}; "
                f"valid: {list(names)}"
            )
    elif isinstance(data.get("best"), dict):
        best = data["best"]
        best = best["gains"] if isinstance(best.get("gains"), dict) else best
        raw = {k: v for k, v in best.items() if k in names}
    else:
        raise ValueError(
            f'{where}: expected a \'gains\' object ({{"controller": ..., "gains": {{...}}}}) '
            "or a 'best' object (reproduce's table2 summary), found keys "
            f"{sorted(data)}"
        )
    if not raw:
        raise ValueError(f"{where}: no gain of controller {controller!r} ({list(names)}) found")
    gains = {}
    for k, v in raw.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"{where}: gain {k!r} must be a finite number, got {v!r}")
        gains[k] = float(v)
    settings = data.get("settings") or {}
    if not isinstance(settings, dict):
        raise ValueError(f"{where}: 'settings' must be an object, got {settings!r}")
    if isinstance(settings.get("controller"), dict):
        settings = settings["controller"]
    settings = {k: v if k == "design" else _tuples(v) for k, v in settings.items()}
    if isinstance(data.get("variant"), str) and "variant" in cls.setting_names():
        settings.setdefault("variant", data["variant"])
    return gains, settings


def _robust_controllers(groups) -> dict:
    """label -> controller, one per ``--controller`` group, validated before any work."""
    from .controllers import REGISTRY

    groups = groups or [_new_group(None)]
    out, labels = {}, []
    for g in groups:
        if g["errors"]:
            raise ValueError(g["errors"][0])
        name = g["controller"] or "adaptive-backstepping"
        if name not in REGISTRY:
            raise ValueError(f"--controller must be one of {sorted(REGISTRY)}, got {name!r}")
        if g["gains"] is not None and g["from_reproduce"] is not None:
            raise ValueError(f"--controller {name}: give --gains or --from-reproduce, not both")
        if g["variant"] is not None and g["from_reproduce"] is None:
            raise ValueError(
                f"--controller {name}: --variant is the Table 2 variant read by "
                "--from-reproduce; set the law's variant with --set variant=..."
            )
        settings: dict = {}
        suffix = ""
        if g["from_reproduce"] is not None:
            variant = g["variant"] or "paper"
            if variant not in TABLE2_VARIANTS:
                raise ValueError(f"--variant must be one of {TABLE2_VARIANTS}, got {variant!r}")
            path = Path(g["from_reproduce"]) / "table2" / variant / "summary.json"
            if not path.is_file():
                raise ValueError(
                    f"--from-reproduce: {str(path)!r} does not exist (run `ehss reproduce "
                    f"table2` into {g['from_reproduce']!r} first)"
                )
            gains, settings = read_gains_file(path, name)
            settings["variant"] = variant
            settings.update(gains)
            suffix = f" ({variant})"
        elif g["gains"] is not None:
            gains, settings = read_gains_file(g["gains"], name)
            settings.update(gains)
        sets = _parse_sets(name, g["set"])
        settings.update(sets)
        try:
            ctrl = REGISTRY[name].from_settings(**settings)
        except TypeError as exc:
            raise ValueError(f"--controller {name}: bad setting: {exc}") from None
        label = sets.get("label") or f"{name}{suffix}"
        base, k = label, 2
        while label in labels:
            label, k = f"{base} #{k}", k + 1
        labels.append(label)
        out[label] = ctrl
    return out


def _int_option(option: str, text, low: int):
    try:
        v = int(text)
    except (TypeError, ValueError):
        v = None
    if v is None or v < low:
        raise ValueError(f"{option} must be an integer >= {low}, got {text!r}")
    return v


def _cmd_robustness(args) -> int:
    import dataclasses

    from .objective import Objective
    from .plant import Disturbance, plant_from_name
    from .references import parse_reference
    from .simulate import Integrator
    from .uncertainty import SAMPLERS, load_uncertainty, robustness_study

    out = check_out_dir(args.out)
    controllers = _robust_controllers(getattr(args, "groups", None))
    plant = plant_from_name(args.plant, disturbance=Disturbance(offset=args.disturbance))
    path = args.uncertainty
    if path is None:
        if not EXAMPLE_UNCERTAINTY.is_file():
            raise ValueError("--uncertainty FILE.toml is required (no shipped "
                             "examples/uncertainty.toml found)")  # fmt: skip
        path = EXAMPLE_UNCERTAINTY
    spec = load_uncertainty(path, plant)
    changes = {}
    if args.sampler is not None:
        if args.sampler not in SAMPLERS:
            raise ValueError(f"--sampler must be one of {SAMPLERS}, got {args.sampler!r}")
        changes["sampler"] = args.sampler
    if args.n is not None:
        changes["n"] = _int_option("--n", args.n, 1)
    if args.seed is not None:
        changes["seed"] = _int_option("--seed", args.seed, 0)
    if changes.get("sampler", spec.sampler) == "corners" and ("n" in changes or "seed" in changes):
        raise ValueError("--n and --seed are not used by the corners sampler")
    if "sampler" in changes and changes["sampler"] != "corners":
        changes["corners"] = None
    spec = dataclasses.replace(spec, **changes)
    scenarios = spec.sample()  # n, power-of-2 and corner checks, before any run
    refs = {}
    for text in args.reference or ["step:0.2"]:
        refs[text] = parse_reference(text)
    if not (math.isfinite(args.t_final) and args.t_final > 0):
        raise ValueError(f"--t-final must be a finite number > 0 [s], got {args.t_final!r}")
    objective = Objective(t_final=args.t_final, t_late=min(10.0, args.t_final / 2))
    integrator = Integrator(max_steps=_int_option("--max-steps", args.max_steps, 1))
    progress = sys.stderr.isatty()
    from .experiments.common import _log, git_revision

    res = robustness_study(
        controllers, plant, scenarios, refs, objective=objective, integrator=integrator,
        out=out, progress=progress, log=None if progress else _log,
        title=f"Robustness: {', '.join(controllers)} over {len(scenarios)} scenarios",
        provenance={"uncertainty": str(path), "plant": args.plant,
                    "disturbance_m_s": args.disturbance, "git_revision": git_revision()},
    )  # fmt: skip
    s = res.summary
    for c in res.results.controllers:
        for r in res.results.references:
            st = s["summary"][c][r]["objective"]
            print(f"{c} on {r}: Obj median {st['q50']:.5g}, q95 {st['q95']:.5g}, worst "
                  f"{st['worst']:.5g}; failed {st['n_failed']}/{st['n']}")  # fmt: skip
    print(f"{s['n_runs']} runs in {s['wall_time_s']:.1f} s, peak RSS {s['peak_rss_MiB']:.0f} "
          f"MiB -> {out}")  # fmt: skip
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .controllers import REGISTRY as CONTROLLERS
    from .experiments import REGISTRY
    from .plant import LOAD_MODELS
    from .simulate import METHODS

    p = argparse.ArgumentParser(
        prog="ehss",
        description="Electro-hydraulic servo position control: simulate the EHSS under "
        "adaptive backstepping (ABC-BSC), fixed-gain backstepping (BSC) or sliding-mode "
        "control (SMC), and reproduce Ayinde & El-Ferik's ABC tuning (Table 2, Figs. 5-10).",
    )
    p.add_argument("--version", action="version", version=f"ehss {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser(
        "simulate",
        help="simulate one closed loop for 20 s and score it with the paper's Obj",
        description="Simulate the EHSS (MyEq4) under one controller and reference; write "
        "summary.json (gains, settings, Obj and every metric), timeseries.csv and a PNG.",
    )
    s.add_argument(
        "--controller",
        choices=list(CONTROLLERS),
        default="adaptive-backstepping",
        help="; ".join(f"{n}: {c.title}" for n, c in CONTROLLERS.items()),
    )
    s.add_argument(
        "--reference",
        default="step:0.2",
        help="r(t): step:A, sine:A or sum-of-sines:A with A in m (default step:0.2)",
    )
    s.add_argument(
        "--plant",
        choices=LOAD_MODELS,
        default="vibrator-ground",
        help="load model: nominal spring k_l + Delta k_l, or the nonlinear "
        "vibrator-ground load of MyEq85 (default)",
    )
    s.add_argument(
        "--disturbance",
        type=float,
        default=0.1,
        help="constant velocity disturbance d [m/s] (default 0.1)",
    )
    s.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="controller setting (repeatable), e.g. lam=13.5585, variant=certainty-equivalence, "
        "sample_period=1e-4; keys per controller: "
        + "; ".join(f"{n}: {', '.join(c.setting_names())}" for n, c in CONTROLLERS.items()),
    )
    s.add_argument("--method", choices=METHODS, default="auto", help="integrator")
    s.add_argument("--rtol", type=float, default=1e-7, help="relative tolerance")
    s.add_argument("--t-final", type=float, default=20.0, help="horizon [s] (default 20)")
    s.add_argument(
        "--refine",
        type=int,
        default=10,
        help="stored samples per 0.01 s objective sample (default 10)",
    )
    s.add_argument(
        "--out",
        default="out",
        help="output directory; its files are replaced only once the new run is complete. "
        "Ctrl-C acts when the compiled integrator returns (up to the run's own duration)",
    )
    s.add_argument(
        "--problem",
        default=None,
        metavar="FILE",
        help="simulate and score a tuning problem (its plant, references, "
        "controller and cost) instead of --controller/--plant/--reference",
    )
    s.add_argument(
        "--gains",
        default=None,
        metavar="FILE",
        help="with --problem: the gains of an `ehss tune` best.json",
    )
    s.set_defaults(func=_cmd_simulate)

    tu = sub.add_parser(
        "tune",
        help="tune a controller's gains for a problem file (nominally or robustly)",
        description="Tune the gains of any registered controller for the plant, references, "
        "cost, constraints and scenarios of a TOML problem file (docs/tuning.md); write "
        "best.json, the resolved problem, convergence, responses, an out-of-sample check "
        "and report.md/html to --out.",
    )
    tu.add_argument("problem", nargs="?", default=None, help="problem file (.toml or .json)")
    tu.add_argument("--example", action="store_true", help="print a commented problem file")
    tu.add_argument("--out", default="out-tune", help="output directory (default out-tune)")
    tu.add_argument("--resume", action="store_true", help="continue from the checkpoints")
    tu.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes (-1 all cores); default the problem's [execution]",
    )
    tu.add_argument("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler")
    tu.add_argument("--colony", type=int, default=None, help="override optimizer.colony")
    tu.add_argument("--cycles", type=int, default=None, help="override optimizer.max_cycles")
    tu.add_argument("--seed", type=int, default=None, help="override optimizer.seed")
    tu.set_defaults(func=_cmd_tune)

    r = sub.add_parser(
        "reproduce",
        help="reproduce the paper's experiments and write report.md/html",
        description="Run Table 2 (8 ABC tuning runs per controller variant), Figs. 5-10 and "
        "the objective landscape; write figures, CSVs, report.md and report.html.",
    )
    r.add_argument(
        "experiments",
        nargs="*",
        default=["all"],
        metavar="EXPERIMENT",
        help=f"all (default) or any of {', '.join(REGISTRY)}",
    )
    r.add_argument("--quick", action="store_true", help="small budget (smoke test)")
    r.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes for candidate evaluation (default 1: one compiled, "
        "thread-parallel batch per ABC phase)",
    )
    r.add_argument(
        "--run-workers",
        type=int,
        default=None,
        metavar="N",
        help="run the independent tuning runs (Table 2, beyond, robust-tuning) and the "
        "figures' simulations in N processes, each with an equal share of the cores "
        "(default: the usable cores, 1 with --quick; same results; on two cores Table 2 "
        "took 0.87x, beyond 0.70x, robust-tuning 0.84x and the figures 0.56x the wall time "
        "with 2)",
    )
    r.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Dask scheduler address, e.g. tcp://host:8786 (needs ehss[dask])",
    )
    r.add_argument(
        "--scheduler-timeout",
        type=float,
        default=10.0,
        metavar="SECONDS",
        help="give up connecting to --scheduler after this many seconds (default 10)",
    )
    r.add_argument("--config", default=None, metavar="FILE", help="TOML overrides per experiment")
    r.add_argument("--out", default="results", help="output directory (default results/)")
    r.add_argument("--resume", action="store_true", help="continue from saved checkpoints")
    r.set_defaults(func=_cmd_reproduce)

    rb = sub.add_parser(
        "robustness",
        help="run controllers over a set of uncertain plants (Monte Carlo / LHS / Sobol')",
        description="Run each controller (with its gains) on the same scenario set drawn "
        "from an uncertainty spec (common random numbers) and references; write "
        "metrics.csv, scenarios.json, summary.json (statistics, failures, sensitivity, peak "
        "memory), envelopes.json, figures/ and report.md/html. Each --controller takes the "
        "--set/--gains/--from-reproduce/--variant that follow it, up to the next "
        "--controller.",
    )
    rb.set_defaults(groups=None)
    rb.add_argument("--controller", action=_ControllerGroup, metavar="NAME",
                    help="registered controller, repeatable (default adaptive-backstepping): "
                    + ", ".join(CONTROLLERS))  # fmt: skip
    rb.add_argument("--set", action=_ControllerGroup, metavar="KEY=VALUE",
                    help="setting of the preceding --controller (repeatable), as for "
                    "simulate")  # fmt: skip
    rb.add_argument("--gains", action=_ControllerGroup, metavar="FILE.json",
                    help="gains of the preceding --controller: {\"controller\": ..., \"gains\": "
                    "{...}, \"settings\": {...}} or a {\"best\": {...}} wrapper")  # fmt: skip
    rb.add_argument("--from-reproduce", action=_ControllerGroup, metavar="RESULTS_DIR",
                    help="take the preceding --controller's gains from RESULTS_DIR/table2/"
                    "VARIANT/summary.json (ehss reproduce)")  # fmt: skip
    rb.add_argument("--variant", action=_ControllerGroup, metavar="VARIANT",
                    help="Table 2 variant for --from-reproduce: paper (default) or "
                    "certainty-equivalence")  # fmt: skip
    rb.add_argument("--uncertainty", default=None, metavar="FILE.toml",
                    help="uncertainty spec (docs/uncertainty.md; default: the shipped "
                    "examples/uncertainty.toml)")  # fmt: skip
    rb.add_argument("--n", default=None, help="number of scenarios (overrides the file)")
    rb.add_argument("--sampler", default=None, metavar="SAMPLER",
                    help="lhs, mc, sobol, saltelli or corners (overrides the file)")  # fmt: skip
    rb.add_argument("--seed", default=None, help="seed of the draw (overrides the file)")
    rb.add_argument("--reference", action="append", default=None, metavar="KIND:A",
                    help="r(t), repeatable: step:A, sine:A, sum-of-sines:A [m] "
                    "(default step:0.2)")  # fmt: skip
    rb.add_argument("--plant", choices=LOAD_MODELS, default="vibrator-ground",
                    help="nominal load model (default vibrator-ground)")  # fmt: skip
    rb.add_argument("--disturbance", type=float, default=0.1, help="d [m/s] (default 0.1)")
    rb.add_argument("--t-final", type=float, default=20.0,
                    help="horizon [s] (default 20); late max|e1| over t > min(10, "
                    "t_final/2)")  # fmt: skip
    rb.add_argument("--max-steps", default="20000",
                    help="integrator step budget per run (default 20000)")  # fmt: skip
    rb.add_argument("--out", default="out-robustness", help="output directory")
    rb.set_defaults(func=_cmd_robustness)

    co = sub.add_parser(
        "compile",
        help="compile every numba kernel now (else the first run pays, about 130 s here)",
        description="Compile every kernel into numba's on-disk cache (or load it from there); "
        "prints the seconds each took. For an image build or right after pip install.",
    )
    co.add_argument("--quiet", action="store_true", help="print nothing")
    co.set_defaults(func=_cmd_compile)

    ls = sub.add_parser("list", help="list the experiments with paper reference and run time")
    ls.set_defaults(func=_cmd_list)

    fr = sub.add_parser(
        "frequency-response",
        help="stepped-sine frequency response xi1/r of the nonlinear closed loop",
        description="Track r = A sin(w t) at each frequency, fit the fundamental of xi1 and r "
        "after the transient; write frequency_response.csv, bode.png and summary.json "
        "(-3 dB bandwidth, phase lags; the linearised PID loop beside it for a PID).",
    )
    fr.add_argument("--controller", choices=CONTROLLERS, default="adaptive-backstepping")
    fr.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="controller setting (repeatable), as for simulate")  # fmt: skip
    fr.add_argument("--plant", choices=LOAD_MODELS, default="vibrator-ground")
    fr.add_argument("--disturbance", type=float, default=0.1, help="d [m/s] (default 0.1)")
    fr.add_argument("--freqs", default="log:2:400:10",
                    help="rad/s: a list 1,2,5 or log:LO:HI:N (default log:2:400:10)")  # fmt: skip
    fr.add_argument("--amplitude", type=float, default=0.01, help="A [m] (default 0.01)")
    fr.add_argument("--phase-at", default=None, metavar="FREQS",
                    help="rad/s of the reported phase lags (default: decades in band)")  # fmt: skip
    fr.add_argument("--settle-periods", type=float, default=2.0, help="transient periods")
    fr.add_argument("--fit-periods", type=float, default=3.0, help="periods fitted")
    fr.add_argument("--settle-time", type=float, default=0.5, help="minimum transient [s]")
    fr.add_argument("--out", default="out-frequency", help="output directory")
    fr.set_defaults(func=_cmd_frequency_response)

    idn = sub.add_parser(
        "identify",
        help="fit plant parameters to a measured record (ABC, then least squares)",
        description="Fit EHSSParams / load fields to a CSV record (t_s, u_A, x_m, optional "
        "p_Pa) by open-loop simulation under the recorded current; write fit.json (values, "
        "95 %% Jacobian intervals, residuals), fit.csv and fit.png.",
    )
    idn.add_argument("record", help="CSV with columns t_s, u_A, x_m and optionally p_Pa")
    idn.add_argument("--params", required=True, metavar="NAMES",
                     help="comma list, e.g. bulk_modulus,leakage,damping")  # fmt: skip
    idn.add_argument("--bounds", action="append", default=[], metavar="NAME=LO:HI",
                     help="search box of one parameter in SI units (repeatable)")  # fmt: skip
    idn.add_argument("--rel-bounds", type=float, default=0.5,
                     help="default box: base value +- this fraction (default 0.5)")  # fmt: skip
    idn.add_argument("--plant", choices=LOAD_MODELS, default="vibrator-ground",
                     help="base plant (values not fitted)")  # fmt: skip
    idn.add_argument("--disturbance", type=float, default=0.0,
                     help="d [m/s] in the model (default 0: a rig record)")  # fmt: skip
    idn.add_argument("--sources", type=int, default=10, help="ABC food sources")
    idn.add_argument("--cycles", type=int, default=20, help="ABC cycles")
    idn.add_argument("--seed", type=int, default=0, help="ABC seed")
    idn.add_argument("--out", default="out-identify", help="output directory")
    idn.set_defaults(func=_cmd_identify)
    return p


def main(argv=None) -> int:
    from ._warnings import one_line

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with one_line():
            return args.func(args)
    except ValueError as exc:
        print(f"ehss: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full disk, a folder that vanished: one line, nothing half-done
        what = f" ({exc.filename})" if exc.filename else ""
        print(
            f"ehss: error: {exc.strerror or exc}{what}; outputs already in place were kept",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        if args.command == "reproduce":
            msg = "interrupted; rerun with --resume to continue from the saved runs"
        elif not hasattr(args, "out"):
            msg = "interrupted; what was compiled stays in the cache"
        else:
            msg = f"interrupted; nothing was written, {args.out!r} holds what it held before"
        print(f"ehss: {msg}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
