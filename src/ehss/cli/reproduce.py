"""``ehss reproduce``: the paper's experiments (:mod:`ehss.experiments`) and the report."""

from __future__ import annotations

import sys

from .common import check_out_dir

NAME = "reproduce"
INTERRUPTED = "interrupted; rerun with --resume to continue from the saved runs"


def add_parser(subparsers):
    from ..experiments import REGISTRY

    r = subparsers.add_parser(
        NAME,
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
        "(default: the usable cores, 1 with --quick; same results)",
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
    return r


def run(args) -> int:
    from ..experiments import load_config, reproduce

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
