"""``ehss tune``: tune a controller's gains for a problem file (docs/tuning.md)."""

from __future__ import annotations

import math
import sys

from .common import check_out_dir

NAME = "tune"


def interrupted(args) -> str:
    """The Ctrl-C line: what the folder holds and how to continue."""
    from pathlib import Path

    out = Path(args.out)
    if any((out / n).exists() for n in ("optimizer.ckpt.npz", "optimizer_nominal.ckpt.npz")):
        return (f"interrupted; {str(out)!r} holds the problem and the optimizer's checkpoint "
                f"but no result (best.json): rerun with --resume --out {args.out} to "
                "continue")  # fmt: skip
    if (out / "best.json").exists():
        return f"interrupted; {str(out)!r} holds the result it held before"
    return f"interrupted; no result (best.json) was written to {str(out)!r}"


def write_failed(args) -> str:
    """The line after a failed write (a full disk): no half result is in place."""
    return (f"no result (best.json) is in {str(args.out)!r}; what was staged was removed, "
            "the optimizer's checkpoint (if any) is kept: free space, rerun with "
            "--resume")  # fmt: skip


def add_parser(subparsers):
    tu = subparsers.add_parser(
        NAME,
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
    tu.add_argument(
        "--scheduler-from-problem",
        action="store_true",
        help="connect to the problem file's [execution] scheduler (refused without this: a "
        "problem file is data, see docs/tuning.md)",
    )
    tu.add_argument(
        "--scheduler-timeout",
        type=float,
        default=10.0,
        metavar="SECONDS",
        help="give up connecting to the scheduler after this many seconds (default 10)",
    )
    tu.add_argument("--colony", type=int, default=None, help="override optimizer.colony")
    tu.add_argument("--cycles", type=int, default=None, help="override optimizer.max_cycles")
    tu.add_argument("--seed", type=int, default=None, help="override optimizer.seed")
    return tu


def _optimizer_changes(args) -> dict:
    """The ``--colony``/``--cycles``/``--seed`` overrides, checked."""
    changes = {k: v for k, v in (("colony", args.colony), ("max_cycles", args.cycles),
                                 ("seed", args.seed)) if v is not None}  # fmt: skip
    for k, v in changes.items():
        if v < (4 if k == "colony" else 0) or (k == "colony" and v % 2):
            raise ValueError(f"--{k.replace('max_', '')}: expected "
                             f"{'an even integer >= 4' if k == 'colony' else 'an integer >= 0'}"
                             f", got {v}")  # fmt: skip
    return changes


def run(args) -> int:
    from ..tuning import EXAMPLE, load_problem, tune

    if args.example:
        print(EXAMPLE, end="")
        return 0
    if args.problem is None:
        raise ValueError("tune needs a problem file (ehss tune problem.toml --out DIR), or "
                         "--example to print one")  # fmt: skip
    from ..export.fmu_plant import names_fmu
    from ..tuning.pareto import is_pareto_file, tune_command

    if is_pareto_file(args.problem):  # [objective] kind = "pareto" (docs/pareto.md)
        return tune_command(args.problem, check_out_dir(args.out), colony=args.colony,
                            cycles=args.cycles, seed=args.seed, resume=args.resume,
                            workers=args.workers, scheduler=args.scheduler,
                            progress=sys.stderr.isatty(),
                            log=lambda m: print(m, file=sys.stderr, flush=True),
                            scheduler_from_problem=args.scheduler_from_problem,
                            scheduler_timeout=args.scheduler_timeout)  # fmt: skip
    if names_fmu(args.problem):  # [plant] fmu: the loop runs against that FMU (docs/export.md)
        from ..export.command import run_tune_fmu

        return run_tune_fmu(args.problem, str(check_out_dir(args.out)))
    problem = load_problem(args.problem)
    changes = _optimizer_changes(args)
    if changes:
        problem = problem.with_optimizer(**changes)
    if args.workers is not None and args.workers != 1 and problem.optimizer.updating != "deferred":
        raise ValueError("--workers needs the problem's optimizer.updating = 'deferred'")
    out = check_out_dir(args.out)
    best = tune(problem, out, resume=args.resume, workers=args.workers,
                scheduler=args.scheduler, progress=sys.stderr.isatty(),
                log=lambda m: print(m, file=sys.stderr, flush=True),
                scheduler_from_problem=args.scheduler_from_problem,
                scheduler_timeout=args.scheduler_timeout)  # fmt: skip
    gains = ", ".join(f"{k} = {v:.6g}" for k, v in best["gains"].items() if k in best["tuned"])
    print(
        f"best cost {best['objective']:.6g} at {gains} ({best['nfev']} evaluations, "
        f"{best['wall_time_s']:.1f} s) -> {out}"
    )
    return 0 if math.isfinite(best["objective"]) else 1
