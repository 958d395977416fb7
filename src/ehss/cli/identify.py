"""``ehss identify``: fit plant parameters to a measured record
(:mod:`ehss.analysis.identify`, docs/analysis.md)."""

from __future__ import annotations

from .common import check_out_dir, int_option

NAME = "identify"


def add_parser(subparsers):
    from ..plant import LOAD_MODELS

    idn = subparsers.add_parser(
        NAME,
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
    idn.add_argument("--plant-file", default=None, metavar="FILE.toml",
                     help="base plant from the [plant] table of a plant or problem file "
                          "(valve-cylinder; --params then names field paths such as "
                          "load.mass,fluid.bulk_modulus; docs/plants.md)")  # fmt: skip
    idn.add_argument("--disturbance", type=float, default=0.0,
                     help="d [m/s] in the model (default 0: a rig record)")  # fmt: skip
    idn.add_argument("--sources", type=int, default=10, help="ABC food sources")
    idn.add_argument("--cycles", type=int, default=20, help="ABC cycles")
    idn.add_argument("--seed", type=int, default=0, help="ABC seed")
    idn.add_argument("--out", default="out-identify", help="output directory")
    return idn


def run(args) -> int:
    import time

    from ..analysis.identify import FILES, identify, load_record, parse_bounds, write_identification
    from ..experiments.common import _log
    from ..io import refuse_symlinks
    from ..plant import Disturbance, plant_from_name

    t0 = time.perf_counter()
    refuse_symlinks(check_out_dir(args.out), FILES)  # before the work
    seed = int_option("--seed", args.seed, 0)
    n_sources = int_option("--sources", args.sources, 2)
    cycles = int_option("--cycles", args.cycles, 0)
    names = [n.strip() for n in args.params.split(",") if n.strip()]
    bounds = parse_bounds(args.bounds, names)
    record = load_record(args.record)
    if args.plant_file is not None:
        from ..plants import load_plant_file

        plant = load_plant_file(args.plant_file)
    else:
        plant = plant_from_name(args.plant, disturbance=Disturbance(offset=args.disturbance))
    res = identify(record, names, plant=plant, bounds=bounds, rel_bounds=args.rel_bounds,
                   n_sources=n_sources, max_cycles=cycles, rng=seed,
                   log=_log)  # fmt: skip
    res.settings["plant"] = args.plant if args.plant_file is None else args.plant_file
    res.settings["disturbance_m_s"] = args.disturbance
    write_identification(res, args.out, title=f"identify {', '.join(names)} ({args.record})")
    for i, n in enumerate(names):
        print(f"{n} = {res.values[i]:.6g} {res.units[i]}  (95 % CI {res.ci_low[i]:.6g} .. "
              f"{res.ci_high[i]:.6g})")  # fmt: skip
    rms = ", ".join(f"{k} {v:.3g}" for k, v in res.residual_rms.items())
    print(f"residual RMS {rms}; {res.message}; {time.perf_counter() - t0:.1f} s -> {args.out}")
    return 0 if res.success else 1
