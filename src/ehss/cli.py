"""Command line: ``ehss simulate``, ``ehss reproduce``, ``ehss list``.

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


def _cmd_reproduce(args) -> int:
    from .experiments import load_config, reproduce

    check_out_dir(args.out)
    config = load_config(args.config) if args.config else None
    progress = sys.stderr.isatty()
    html = reproduce(
        args.experiments or ["all"], out=args.out, quick=args.quick, workers=args.workers,
        scheduler=args.scheduler, config=config, resume=args.resume, progress=progress,
        scheduler_timeout=args.scheduler_timeout,
    )  # fmt: skip
    print(f"report: {html}")
    return 0


def _cmd_list(args) -> int:
    from .experiments import REGISTRY

    print(f"{'key':<10} {'paper':<20} {'expected':>9}  title")
    for key, spec in REGISTRY.items():
        print(f"{key:<10} {spec.paper_ref:<20} {spec.expected_time_s:>8.0f}s  {spec.title}")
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
    s.set_defaults(func=_cmd_simulate)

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
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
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
        else:
            msg = f"interrupted; nothing was written, {args.out!r} holds what it held before"
        print(f"ehss: {msg}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
