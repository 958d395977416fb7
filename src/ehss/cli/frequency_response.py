"""``ehss frequency-response``: stepped-sine response xi1/r of the nonlinear closed loop
(:mod:`ehss.analysis.frequency`, docs/analysis.md)."""

from __future__ import annotations

import sys

from .common import build_controller, check_out_dir, parse_sets

NAME = "frequency-response"


def add_parser(subparsers):
    from ..controllers import REGISTRY as CONTROLLERS
    from ..plant import LOAD_MODELS

    fr = subparsers.add_parser(
        NAME,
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
    return fr


def run(args) -> int:
    import time

    import numpy as np

    from ..analysis.frequency import (
        FILES,
        frequency_response,
        parse_frequencies,
        pid_gains_of,
        pid_loop_response,
        write_frequency_response,
    )
    from ..io import refuse_symlinks
    from ..plant import Disturbance, plant_from_name

    t0 = time.perf_counter()
    refuse_symlinks(check_out_dir(args.out), FILES)  # before the work
    omegas = parse_frequencies(args.freqs)
    phase_at = parse_frequencies(args.phase_at) if args.phase_at else [
        w for w in (1.0, 10.0, 100.0, 1000.0) if omegas[0] <= w <= omegas[-1]
    ]  # fmt: skip
    outside = [w for w in phase_at if not omegas[0] <= w <= omegas[-1]]
    if outside:
        raise ValueError(f"--phase-at {outside[0]:g} rad/s lies outside --freqs "
                         f"[{omegas[0]:g}, {omegas[-1]:g}] rad/s")  # fmt: skip
    controller = build_controller(args.controller, parse_sets(args.controller, args.set))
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
    lags = ", ".join(f"{'n/a' if p['lag_deg'] is None else format(p['lag_deg'], '.3g')} deg "
                     f"at {p['omega_rad_s']:g} rad/s"
                     for p in summary["phase_lag_deg"])  # fmt: skip
    bw_text = f"{bw:.4g} rad/s" if bw is not None else "not crossed in band"
    if summary["n_failed"] == len(omegas):
        first = summary["points"][0]["message"]
        print(f"ehss: every one of the {len(omegas)} points failed (first: {first}); "
              f"nothing measured, see {args.out}/summary.json", file=sys.stderr)  # fmt: skip
        return 1
    print(
        f"{args.controller}: {len(omegas) - summary['n_failed']}/{len(omegas)} points ok; "
        f"bandwidth {bw_text}{'; phase lag ' + lags if lags else ''}; "
        f"{time.perf_counter() - t0:.1f} s -> {args.out}"
    )
    return 0
