"""``ehss export``: a controller's digital loop as C99 (and a co-simulation FMU), the plant
models as model-exchange FMUs (docs/export.md).

::

    ehss export controller --gains best.json [--problem FILE] [--controller NAME]
                           --sample-period T --out DIR [--precision double|float] [--fmu]
    ehss export plant [--problem FILE | --plant-file FILE] [--load NAME] --out DIR
    ehss export tune PROBLEM --out DIR      (PROBLEM's [plant] fmu = "axis.fmu")
    ehss export robustness PROBLEM --gains best.json --vary NAME=LOW:HIGH ... [--n N]
                           [--seed S] --out DIR

Every bad input (gains of another controller, a sample period <= 0, an unreadable file) is
one ``error:`` line and exit status 2, and nothing is written: the files are made in a
temporary folder and moved into DIR only when all of them were built.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
from pathlib import Path

__all__ = ["NAME", "add_parser", "run", "run_tune_fmu", "main"]

NAME = "export"  # the sub-command (ehss.cli's command-module protocol)


class ExportError(ValueError):
    """A bad input of ``ehss export``: reported as one line, exit status 2."""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``export`` on the ``ehss`` command's subparsers."""
    p = subparsers.add_parser(
        NAME, help="export a controller as C99 / FMU, the plant as an FMU",
        description="Export a controller's digital loop as C99 (and a co-simulation FMU) and "
        "the plant models as model-exchange FMUs; tune and check a controller against a "
        "plant FMU (docs/export.md).",
    )  # fmt: skip
    sub = p.add_subparsers(dest="export_what", required=True)
    c = sub.add_parser("controller", help="the digital controller as C99 (and an FMU)")
    c.add_argument("--gains", required=True, help="best.json of ehss tune (or the same form)")
    c.add_argument("--problem", help="problem file: the plant (current limit, x0) and the "
                   "controller's settings and design model")  # fmt: skip
    c.add_argument("--controller", help="registered controller the gains must belong to")
    c.add_argument("--sample-period", type=float, required=True, help="sample period T [s]")
    c.add_argument("--out", required=True, help="output folder")
    c.add_argument("--precision", choices=("double", "float"), default="double")
    c.add_argument("--fmu", action="store_true",
                   help="also build the co-simulation FMU (needs ehss[fmi])")
    pl = sub.add_parser("plant", help="the plant models as model-exchange FMUs")
    pl.add_argument("--problem", help="problem file whose plant is exported")
    pl.add_argument("--plant-file", help="a valve-cylinder plant file (docs/plants.md)")
    pl.add_argument("--load", action="append", help="load model (default: every one)")
    pl.add_argument("--out", required=True, help="output folder")
    tu = sub.add_parser("tune", help="tune against the plant FMU of [plant] fmu (FMPy)")
    tu.add_argument("problem", help="problem file with [plant] fmu = \"axis.fmu\"")
    tu.add_argument("--out", required=True, help="output folder (best.json)")
    ro = sub.add_parser("robustness", help="the cost over scenarios of the plant FMU's "
                        "parameters (FMPy)")  # fmt: skip
    ro.add_argument("problem", help="problem file with [plant] fmu = \"axis.fmu\"")
    ro.add_argument("--gains", required=True, help="best.json of the gains to check")
    ro.add_argument("--vary", action="append", required=True, metavar="NAME=LOW:HIGH",
                    help="an FMU parameter and its range, in its unit (repeatable)")
    ro.add_argument("--n", type=int, default=16, help="Latin-hypercube scenarios (16)")
    ro.add_argument("--seed", type=int, default=0)
    ro.add_argument("--out", required=True, help="output folder (robustness.json)")
    p.set_defaults(func=run)
    return p


def _read_json(path) -> dict:
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ExportError(f"--gains {str(path)!r}: cannot read: {exc.strerror}") from None
    except ValueError as exc:
        raise ExportError(f"--gains {str(path)!r}: not valid JSON: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("gains"), dict):
        raise ExportError(f"--gains {str(path)!r}: expected an object with 'controller' and "
                          "'gains' (what ehss tune writes to best.json)")  # fmt: skip
    return data


def controller_from_files(gains_path, problem_path=None, name=None, sample_period=None):
    """(controller, plant) from a gains file and an optional problem file."""
    from ..controllers import REGISTRY
    from ..plant import plant_from_name

    if sample_period is None or isinstance(sample_period, bool) or not (
        math.isfinite(sample_period) and sample_period > 0
    ):
        raise ExportError(f"--sample-period must be a period > 0 [s], got {sample_period!r}")
    data = _read_json(gains_path)
    named = data.get("controller")
    if name is not None and named is not None and named != name:
        raise ExportError(f"--gains {str(gains_path)!r} holds gains of controller {named!r}, "
                          f"not of --controller {name!r}")  # fmt: skip
    name = name or named
    if name not in REGISTRY:
        raise ExportError(f"controller must be one of {sorted(REGISTRY)}, got {name!r}")
    if problem_path is not None:
        from ..tuning import load_problem, read_gains

        try:
            problem = load_problem(problem_path)
            if problem.controller_name != name:
                raise ExportError(f"--problem {problem_path} tunes {problem.controller_name!r}, "
                                  f"the gains are for {name!r}")  # fmt: skip
            ctrl = read_gains(problem, gains_path)
        except ExportError:
            raise
        except ValueError as exc:
            raise ExportError(str(exc)) from None
        plant = problem.plant
    else:
        cls = REGISTRY[name]
        settings = {k: v for k, v in (data.get("settings") or {}).items()
                    if k in cls.setting_names() or k == "design"}  # fmt: skip
        settings.pop("sample_period", None)
        gains = data["gains"]
        unknown = sorted(set(gains) - set(cls.tunable_names()))
        if unknown:
            raise ExportError(f"--gains {str(gains_path)!r}: {unknown} are not gains of "
                              f"{name!r} (its gains: {list(cls.tunable_names())})")  # fmt: skip
        try:
            ctrl = cls.from_settings(**settings)
            vec = ctrl.tunable_vector()
            for i, n in enumerate(cls.tunable_names()):
                if n in gains:
                    vec[i] = float(gains[n])
            ctrl = ctrl.with_tunables(vec)
        except (TypeError, ValueError) as exc:
            raise ExportError(f"--gains {str(gains_path)!r}: {exc}") from None
        plant = plant_from_name("vibrator-ground")
    return ctrl.replace(sample_period=float(sample_period)), plant


def _export_controller(args, tmp: Path) -> list[str]:
    from .clib import write_controller

    ctrl, plant = controller_from_files(args.gains, args.problem, args.controller,
                                        args.sample_period)  # fmt: skip
    files = [p.name for p in write_controller(ctrl, plant, tmp, real=args.precision)]
    if args.fmu:
        from .fmu import controller_fmu

        files.append(controller_fmu(ctrl, plant, tmp / f"{ctrl.name}.fmu").name)
    manifest = {
        "controller": ctrl.name, "gains": ctrl.gains.as_dict(),
        "sample_period_s": ctrl.sample_period, "precision": args.precision,
        "current_limit_A": plant.current_limit, "files": files,
        "source": f"{type(ctrl).__module__}.law via ehss.export.loop.digital_step",
    }  # fmt: skip
    (tmp / "export.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return files + ["export.json"]


def _export_plant(args, tmp: Path) -> list[str]:
    from ..plant import LOAD_MODELS, plant_from_name
    from .fmu import plant_fmu

    if args.problem is not None and args.plant_file is not None:
        raise ExportError("give --problem or --plant-file, not both")
    if args.plant_file is not None:
        from ..plants import load_plant_file

        try:
            plants = {"valve-cylinder": load_plant_file(args.plant_file)}
        except ValueError as exc:
            raise ExportError(str(exc)) from None
    elif args.problem is not None:
        from ..tuning import load_problem

        try:
            problem = load_problem(args.problem)
        except ValueError as exc:
            raise ExportError(str(exc)) from None
        plants = {problem.load_name: problem.plant}
    else:
        loads = args.load or list(LOAD_MODELS)
        bad = sorted(set(loads) - set(LOAD_MODELS))
        if bad:
            raise ExportError(f"--load must be one of {list(LOAD_MODELS)}, got {bad}")
        plants = {ld: plant_from_name(ld) for ld in loads}
    return [plant_fmu(p, tmp / f"plant_{ld}.fmu", name=ld).name for ld, p in plants.items()]


def _export_tune(args, tmp: Path) -> list[str]:
    import numpy as np

    from .fmu_plant import FMUError, load_fmu_problem, tune_fmu

    try:
        problem, fmu = load_fmu_problem(args.problem)
        try:
            res = tune_fmu(problem, fmu)
        finally:
            fmu.close()
    except FMUError as exc:
        raise ExportError(str(exc)) from None
    G = problem.controller.tunable_vector()
    names = problem.controller.tunable_names()
    for n, v in zip(problem.names, res.x, strict=True):
        G[names.index(n)] = v
    ctrl = problem.controller.with_tunables(G)
    best = {
        "controller": problem.controller_name,
        "gains": {**ctrl.gains.as_dict(),
                  **{n: float(getattr(ctrl, n)) for n in problem.names
                     if n in ctrl.SETTING_SLOTS}},
        "settings": json.loads(json.dumps(ctrl.settings())),
        "tuned": list(problem.names),
        "objective": float(res.fun) if np.isfinite(res.fun) else None,
        "plant_fmu": str(fmu.path),
        "optimizer": "abc", "nfev": int(res.nfev), "nit": int(res.nit),
        "history": [float(v) if np.isfinite(v) else None for v in res.history],
    }  # fmt: skip
    (tmp / "best.json").write_text(json.dumps(best, indent=2) + "\n")
    return ["best.json"]


def _parse_vary(items) -> dict:
    out = {}
    for item in items:
        name, _, rng = item.partition("=")
        lo, _, hi = rng.partition(":")
        try:
            out[name] = (float(lo), float(hi))
        except ValueError:
            raise ExportError(f"--vary {item!r}: expected NAME=LOW:HIGH") from None
    return out


def _export_robustness(args, tmp: Path) -> list[str]:
    from .fmu_plant import FMUError, fmu_robustness, load_fmu_problem

    ranges = _parse_vary(args.vary)
    try:
        problem, fmu = load_fmu_problem(args.problem)
        try:
            from ..tuning import read_gains

            try:
                ctrl = read_gains(problem, args.gains)
            except ValueError as exc:
                raise ExportError(str(exc)) from None
            result = fmu_robustness(problem, fmu, ctrl, ranges, args.n, args.seed)
        finally:
            fmu.close()
    except FMUError as exc:
        raise ExportError(str(exc)) from None
    result = {"controller": problem.controller_name, "gains": ctrl.gains.as_dict(),
              "plant_fmu": str(fmu.path), **result}  # fmt: skip
    (tmp / "robustness.json").write_text(json.dumps(result, indent=2) + "\n")
    return ["robustness.json"]


def run(args) -> int:
    """Run ``ehss export``; 0 on success, 2 on a bad input (one ``ehss: error:`` line)."""
    from .build import CompilerError
    from .fmu import FMIHeadersMissing
    from .translate import TranslationError

    out = Path(args.out)
    try:
        with tempfile.TemporaryDirectory(prefix="ehss-export-") as t:
            tmp = Path(t)
            make = {"controller": _export_controller, "plant": _export_plant,
                    "tune": _export_tune, "robustness": _export_robustness}[args.export_what]
            files = make(args, tmp)
            out.mkdir(parents=True, exist_ok=True)
            for f in files:
                shutil.move(str(tmp / f), str(out / f))
    except (ExportError, TranslationError, CompilerError, FMIHeadersMissing) as exc:
        print(f"ehss: error: {exc}", file=sys.stderr)
        return 2
    for f in files:
        print(out / f)
    return 0


def run_tune_fmu(problem, out) -> int:
    """``ehss export tune PROBLEM --out DIR`` from another command (``ehss tune`` on a
    problem file with ``[plant] fmu``)."""
    return run(argparse.Namespace(export_what="tune", problem=problem, out=out))


def main(argv=None) -> int:
    """``python -m ehss.export ...``: the same as ``ehss export ...``."""
    parser = argparse.ArgumentParser(prog="ehss")
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub)
    args = parser.parse_args(["export", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)
