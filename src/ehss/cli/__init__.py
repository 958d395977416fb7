"""Command line ``ehss``: one module per sub-command.

Each module of :data:`COMMANDS` has ``NAME`` (the sub-command), ``add_parser(subparsers)``
(its arguments and help) and ``run(args) -> int`` (its exit status); what they share is in
:mod:`ehss.cli.common`. The CLI is a function of argv (``main(argv=None) -> int``) calling
the library in-process: bad input is one ``ehss: error: ...`` line and exit status 2.
"""

from __future__ import annotations

import argparse

from .. import __version__
from ..app import command as app
from ..export import command as export
from . import (
    compile_kernels,
    frequency_response,
    identify,
    list_experiments,
    plant,
    reproduce,
    robustness,
    simulate,
    tune,
)
from .common import check_out_dir, read_gains_file, run_guarded

__all__ = ["COMMANDS", "build_parser", "check_out_dir", "main", "read_gains_file"]

# The sub-commands, in the order ``ehss --help`` lists them.
COMMANDS = (
    simulate,
    tune,
    reproduce,
    robustness,
    compile_kernels,
    list_experiments,
    frequency_response,
    identify,
    plant,
    export,
    app,
)


def build_parser() -> argparse.ArgumentParser:
    """The ``ehss`` parser, built from :data:`COMMANDS` (and the controllers registered now)."""
    p = argparse.ArgumentParser(
        prog="ehss",
        description="Electro-hydraulic servo position control: simulate the EHSS under "
        "adaptive backstepping (ABC-BSC), fixed-gain backstepping (BSC) or sliding-mode "
        "control (SMC), and reproduce Ayinde & El-Ferik's ABC tuning (Table 2, Figs. 5-10).",
    )
    p.add_argument("--version", action="version", version=f"ehss {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    command = next(c for c in COMMANDS if c.NAME == args.command)
    return run_guarded(command, args)
