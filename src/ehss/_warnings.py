"""Warnings on the command line: one log line each, as the progress lines are written.

Python's default ``warnings.showwarning`` prints the warning's file and line and then that
source line (``res = bee_colony(``), which on the command line reads as a crash. While
:func:`one_line` is active (``ehss.cli.main``, and the worker processes the experiments
start from it), a warning is written as ``[ehss HH:MM:SS] warning: <message>`` on standard
error instead. The library itself never changes how warnings are shown.
"""

from __future__ import annotations

import contextlib
import sys
import time
import warnings

__all__ = ["one_line", "active", "install"]


def _show(message, category, filename, lineno, file=None, line=None):
    """A ``warnings.showwarning`` replacement: the message on one timestamped line."""
    stream = sys.stderr if file is None else file
    if stream is None:  # no stderr (pythonw): nowhere to write
        return
    kind = "" if category in (UserWarning, RuntimeWarning) else f" ({category.__name__})"
    print(f"[ehss {time.strftime('%H:%M:%S')}] warning{kind}: {message}", file=stream, flush=True)


def active() -> bool:
    """Whether warnings are shown as one line now (a pool passes this on to its workers)."""
    return warnings.showwarning is _show


def install() -> None:
    """Show warnings as one line from now on, for the rest of this process (for workers)."""
    warnings.showwarning = _show


@contextlib.contextmanager
def one_line():
    """Within the block, warnings are shown as one line; the previous hook is restored after."""
    previous = warnings.showwarning
    warnings.showwarning = _show
    try:
        yield
    finally:
        warnings.showwarning = previous
