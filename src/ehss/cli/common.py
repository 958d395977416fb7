"""What the sub-commands share: ``--set`` parsing, the ``--out`` check and gains files (each
the package's one function for it, re-exported here), and the error handling that turns
bad input into one ``ehss: error: ...`` line and exit status 2.
"""

from __future__ import annotations

import sys

from ..io import check_out_dir
from ..tuning.gains import read_gains_file

__all__ = [
    "build_controller",
    "check_out_dir",
    "int_option",
    "parse_sets",
    "read_gains_file",
    "run_guarded",
]


# ------------------------------------------------------------------------ --set KEY=VALUE
def parse_sets(controller: str, items: list[str]) -> dict:
    """``KEY=VALUE`` items as settings of the registered controller ``controller`` (the one
    settings parser, :func:`ehss.tuning.settings.parse_assignments`)."""
    from ..tuning.settings import parse_assignments

    return parse_assignments(controller, items)


def build_controller(name: str, sets: dict):
    """The registered controller ``name`` with the settings ``sets`` (from :func:`parse_sets`)."""
    from ..controllers import controller_from_name

    return controller_from_name(name, **sets)


def int_option(option: str, text, low: int) -> int:
    """``text`` as an integer >= ``low``, or a ValueError naming ``option``."""
    try:
        v = int(text)
    except (TypeError, ValueError):
        v = None
    if v is None or v < low:
        raise ValueError(f"{option} must be an integer >= {low}, got {text!r}")
    return v


# ------------------------------------------------------------------------ errors
def _interrupted_message(command, args) -> str:
    if callable(getattr(command, "interrupted", None)):
        return command.interrupted(args)
    hint = getattr(command, "INTERRUPTED", None)
    if hint is not None:
        return hint
    if not hasattr(args, "out"):
        return "interrupted; what was compiled stays in the cache"
    return f"interrupted; nothing was written, {args.out!r} holds what it held before"


def run_guarded(command, args) -> int:
    """``command.run(args)`` with every warning on one line; bad input (ValueError) and
    file-system faults (OSError) become one ``ehss: error:`` line and exit status 2, Ctrl-C
    one ``ehss: interrupted`` line and 130 (the message is the module's ``interrupted(args)``
    or ``INTERRUPTED``, where it has one; after a file-system fault its ``write_failed(args)``
    says what the folder holds)."""
    from .._warnings import one_line

    try:
        with one_line():
            return command.run(args)
    except ValueError as exc:
        print(f"ehss: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of stdout went away (``| head``): nothing to say
        sys.stderr.close()
        return 0
    except OSError as exc:  # a full disk, a folder that vanished: one line, nothing half-done
        what = f" ({exc.filename})" if exc.filename else ""
        kept = "outputs already in place were kept"
        if callable(getattr(command, "write_failed", None)):
            kept = command.write_failed(args)
        print(f"ehss: error: {exc.strerror or exc}{what}; {kept}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ehss: {_interrupted_message(command, args)}", file=sys.stderr)
        return 130
    except Exception as exc:
        from .. import _numba_cache

        if not _numba_cache.is_damaged_cache_error(exc):
            raise
        n = _numba_cache.clear()
        print(f"ehss: error: numba's on-disk cache of the compiled kernels is damaged "
              f"({type(exc).__name__}: {exc}); its {n} file(s) were removed: rerun the "
              "command (the kernels compile again, a few minutes)", file=sys.stderr)  # fmt: skip
        return 2
