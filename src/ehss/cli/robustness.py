"""``ehss robustness``: controllers over one set of uncertain plants (docs/uncertainty.md,
section 'A robustness study').

Each ``--controller`` opens a group; the ``--set``/``--gains``/``--from-reproduce``/
``--variant`` options after it, up to the next ``--controller``, belong to it.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .common import check_out_dir, int_option, parse_sets, read_gains_file

NAME = "robustness"
EXAMPLE_UNCERTAINTY = Path(__file__).resolve().parents[3] / "examples" / "uncertainty.toml"


def _table2_variants() -> tuple[str, ...]:
    """The variants ``ehss reproduce table2`` writes as ``table2/<variant>/summary.json``;
    the first is ``--variant``'s default."""
    from ..experiments import REGISTRY

    return REGISTRY["table2"].variants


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


def add_parser(subparsers):
    from ..controllers import REGISTRY as CONTROLLERS
    from ..plant import LOAD_MODELS

    variants = _table2_variants()
    rb = subparsers.add_parser(
        NAME,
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
                    help=f"Table 2 variant for --from-reproduce: {variants[0]} (default) or "
                    f"{' or '.join(variants[1:])}")  # fmt: skip
    rb.add_argument("--problem", default=None, metavar="FILE.toml",
                    help="a problem whose [plant] fmu names an external plant FMU: its "
                    "controller with --gains over the FMU's parameters given by --vary "
                    "(docs/export.md, 'An FMU as the plant')")  # fmt: skip
    rb.add_argument("--vary", action="append", default=None, metavar="NAME=LOW:HIGH",
                    help="with --problem: an FMU parameter and its range, in its unit "
                    "(repeatable)")  # fmt: skip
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
    return rb


def _group_settings(g: dict, name: str) -> tuple[dict, str]:
    """The settings (gains included) of one group from its --from-reproduce or --gains, and
    the label suffix (the Table 2 variant read)."""
    if g["from_reproduce"] is not None:
        variants = _table2_variants()
        variant = g["variant"] or variants[0]
        if variant not in variants:
            raise ValueError(f"--variant must be one of {variants}, got {variant!r}")
        path = Path(g["from_reproduce"]) / "table2" / variant / "summary.json"
        if not path.is_file():
            raise ValueError(
                f"--from-reproduce: {str(path)!r} does not exist (run `ehss reproduce "
                f"table2` into {g['from_reproduce']!r} first)"
            )
        gains, settings = read_gains_file(path, name)
        settings["variant"] = variant
        settings.update(gains)
        return settings, f" ({variant})"
    if g["gains"] is not None:
        gains, settings = read_gains_file(g["gains"], name)
        settings.update(gains)
        return settings, ""
    return {}, ""


def _robust_controllers(groups) -> dict:
    """label -> controller, one per ``--controller`` group, validated before any work."""
    from ..controllers import REGISTRY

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
        settings, suffix = _group_settings(g, name)
        sets = parse_sets(name, g["set"])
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


def _scenarios(args, plant):
    """(uncertainty file, scenario set) from --uncertainty and its --sampler/--n/--seed."""
    import dataclasses

    from ..uncertainty import SAMPLERS, load_uncertainty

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
        changes["n"] = int_option("--n", args.n, 1)
    if args.seed is not None:
        changes["seed"] = int_option("--seed", args.seed, 0)
    if changes.get("sampler", spec.sampler) == "corners" and ("n" in changes or "seed" in changes):
        raise ValueError("--n and --seed are not used by the corners sampler")
    if "sampler" in changes and changes["sampler"] != "corners":
        changes["corners"] = None
    spec = dataclasses.replace(spec, **changes)
    return path, spec.sample()  # n, power-of-2 and corner checks, before any run


def _run_fmu(args) -> int:
    """``--problem`` with a plant FMU: the cost over Latin-hypercube scenarios of the FMU's
    parameters (the loop through FMPy, docs/export.md), written to ``--out``."""
    from ..export.command import run as export_run
    from ..export.fmu_plant import names_fmu

    if not names_fmu(args.problem):
        raise ValueError(f"--problem {args.problem!r} names no plant FMU ([plant] fmu = ...); "
                         "for the package's own plant use --controller and --uncertainty")
    groups = getattr(args, "groups", None) or []
    gains = [g["gains"] for g in groups if g["gains"] is not None]
    if len(gains) != 1 or any(g["controller"] for g in groups):
        raise ValueError("--problem takes exactly one --gains FILE.json (the problem's "
                         "controller) and no --controller")  # fmt: skip
    if not args.vary:
        raise ValueError("--problem needs at least one --vary NAME=LOW:HIGH (an FMU parameter)")
    n = 16 if args.n is None else int_option("--n", args.n, 1)
    seed = 0 if args.seed is None else int_option("--seed", args.seed, 0)
    ns = argparse.Namespace(export_what="robustness", problem=args.problem, gains=gains[0],
                            vary=args.vary, n=n, seed=seed, out=str(check_out_dir(args.out)))
    return export_run(ns)


def run(args) -> int:
    if args.problem is not None:
        return _run_fmu(args)
    if args.vary:
        raise ValueError("--vary needs --problem (a problem with a plant FMU)")
    from ..experiments.common import _log
    from ..objective import Objective
    from ..plant import Disturbance, plant_from_name
    from ..provenance import git_revision
    from ..references import parse_reference
    from ..simulate import Integrator
    from ..uncertainty import robustness_study

    out = check_out_dir(args.out)
    controllers = _robust_controllers(getattr(args, "groups", None))
    plant = plant_from_name(args.plant, disturbance=Disturbance(offset=args.disturbance))
    path, scenarios = _scenarios(args, plant)
    refs = {}
    for text in args.reference or ["step:0.2"]:
        refs[text] = parse_reference(text)
    if not (math.isfinite(args.t_final) and args.t_final > 0):
        raise ValueError(f"--t-final must be a finite number > 0 [s], got {args.t_final!r}")
    objective = Objective(t_final=args.t_final, t_late=min(10.0, args.t_final / 2))
    integrator = Integrator(max_steps=int_option("--max-steps", args.max_steps, 1))
    progress = sys.stderr.isatty()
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
