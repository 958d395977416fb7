"""The ``ehss app`` sub-command: ``add_parser(subparsers)`` and ``run(args) -> int``."""

from __future__ import annotations

import argparse

__all__ = ["NAME", "add_parser", "run"]

NAME = "app"  # the sub-command (ehss.cli's command-module protocol)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``app`` to an ``argparse`` sub-parser set; ``run`` is its handler (set as the
    ``func`` default)."""
    p = subparsers.add_parser(
        NAME,
        help="serve an interactive page to simulate, score and tune a problem (Bokeh)",
        description="Serve a page with a slider per tunable gain, the plant's main "
        "parameters, live plots and metrics, a robustness band, the linearised Bode plot, "
        "tuning in the background and saving (docs/app.md). Binds 127.0.0.1 unless --host "
        "says otherwise. Needs the 'app' extra (pip install 'ehss[app]').",
    )
    p.add_argument("--problem", default=None,
                   help="problem file (.toml or .json, docs/tuning.md); default the example "
                        "of `ehss tune --example` (the paper's Table 2 problem)")  # fmt: skip
    p.add_argument("--port", type=int, default=8050, help="TCP port (default 8050)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this machine only)")  # fmt: skip
    p.add_argument("--refine", type=int, default=1,
                   help="plotted samples per objective sample (default 1; `ehss simulate "
                        "--refine` with the same value gives the same run)")  # fmt: skip
    p.add_argument("--out", default="ehss-app",
                   help="default folder of the page's 'save' (default ./ehss-app)")  # fmt: skip
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Load the problem, check the options and serve until Ctrl-C. Returns the exit code."""
    try:
        import bokeh  # noqa: F401
    except ImportError:
        raise ValueError("ehss app needs bokeh: pip install 'ehss[app]'") from None
    from ..tuning import load_problem
    from .server import default_problem, serve

    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be in [0, 65535], got {args.port}")
    if args.refine < 1:
        raise ValueError(f"--refine must be an integer >= 1, got {args.refine}")
    problem = load_problem(args.problem) if args.problem else default_problem()
    return serve(problem, host=args.host, port=args.port, refine=args.refine, out_dir=args.out)
