"""``ehss simulate``: one closed loop (or every reference of a tuning problem), scored."""

from __future__ import annotations

from .common import build_controller, check_out_dir, int_option, parse_sets

NAME = "simulate"


def add_parser(subparsers):
    from ..controllers import REGISTRY as CONTROLLERS
    from ..plant import LOAD_MODELS
    from ..simulate import METHODS

    s = subparsers.add_parser(
        NAME,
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
        "--max-steps",
        default=None,
        metavar="N",
        help="integrator step budget (default Integrator's 5 000 000; raise it for a long "
        "--t-final of a chattering loop)",
    )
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
        help="with --problem: the gains of an `ehss tune` best.json (or front.json)",
    )
    s.add_argument(
        "--point",
        type=int,
        default=None,
        metavar="K",
        help="with a pareto problem and --gains front.json: the front's point K "
        "(default the knee)",
    )
    return s


def _integrator(Integrator, args):
    """The Integrator of ``--method``, ``--rtol`` and ``--max-steps``."""
    extra = {}
    if getattr(args, "max_steps", None) is not None:
        extra["max_steps"] = int_option("--max-steps", args.max_steps, 1)
    return Integrator(method=args.method, rtol=args.rtol, **extra)


def run(args) -> int:
    if args.problem is not None:
        from ..tuning.pareto import is_pareto_file, simulate_front_point

        if is_pareto_file(args.problem):  # a point of a Pareto front (docs/pareto.md)
            if args.gains is None:
                raise ValueError("--problem with a pareto objective needs --gains front.json "
                                 "(or the pareto run's best.json)")  # fmt: skip
            return simulate_front_point(args.problem, args.gains, args.point,
                                        check_out_dir(args.out), refine=args.refine)  # fmt: skip
        if args.point is not None:
            raise ValueError("--point needs a problem with [objective] kind = \"pareto\"")
        return _run_problem(args)
    if args.point is not None:
        raise ValueError("--point needs --problem (a pareto problem) and --gains front.json")
    if args.gains is not None:
        raise ValueError("--gains needs --problem (the problem the gains were tuned on)")
    from ..io import OutputSet
    from ..objective import Objective
    from ..plant import Disturbance, plant_from_name
    from ..references import parse_reference
    from ..report import plot_response
    from ..simulate import Integrator, simulate

    out = check_out_dir(args.out)
    controller = build_controller(args.controller, parse_sets(args.controller, args.set))
    plant = plant_from_name(args.plant, disturbance=Disturbance(offset=args.disturbance))
    reference = parse_reference(args.reference)
    res = simulate(
        plant, controller, reference, objective=Objective(t_final=args.t_final),
        integrator=_integrator(Integrator, args), refine=args.refine,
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
        "peak_valve_current_A": summ["metrics"].get("max_abs_u"),
        "peak_pressure_ratio": res.metrics["peak_pressure_ratio"],
        "integrator": res.stats,
    }  # fmt: skip
    # Everything goes to temporaries first; the old folder content is replaced only once
    # every file is complete, summary.json last (Ctrl-C or a full disk leave the old run).
    with OutputSet(out, last="summary.json") as files:
        res.write_files(files)
        plot_response([res], [controller.label], files.path("response.png"),
                      title=f"{args.controller}, {args.reference}, {args.plant}")  # fmt: skip
        files.write_json("summary.json", summary)
    _print_result(args, res, summ, out)
    return 0 if res.success else 1


def _print_result(args, res, summ: dict, out) -> None:
    head = f"{args.controller} on {args.reference} ({args.plant}): "
    peak = summ["metrics"].get("max_abs_u")
    tail = (
        f"peak |u| = {'n/a' if peak is None else f'{peak:.4g} A'}; "
        f"{res.stats['steps']} steps "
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


def _run_problem(args) -> int:
    """``simulate --problem P [--gains best.json]``: every reference of P on its nominal
    plant (and, with an [uncertainty] table, the problem's aggregate over its scenarios)."""
    import numpy as np

    from ..io import OutputSet
    from ..report import plot_response
    from ..simulate import simulate
    from ..tuning import load_problem, read_gains
    from ..tuning.robust import RobustObjective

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
        files.write_json("summary.json", summary)
    agg = f"; {problem.aggregate.label()} over the scenarios = {robust:.6g}" if robust else ""
    ok = all(r.success for r in sims)
    print(
        f"{problem.controller_name} on {problem.source}: nominal cost = {nominal_cost:.6g}"
        f"{agg}; {sum(r.success for r in sims)}/{len(sims)} references ok -> {out}"
    )
    return 0 if ok and np.isfinite(nominal_cost) else 1
