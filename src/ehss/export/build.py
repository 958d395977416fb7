"""Compiling the exported C with the system compiler (``$CC``, else ``cc``, else ``gcc``)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

__all__ = ["CFLAGS", "compiler", "compile_shared", "CompilerError"]

# -ffp-contract=off: no fused multiply-add, which numba does not emit either, so every
# operation rounds as the compiled law's does (docs/export.md, "Numbers").
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-ffp-contract=off", "-Wall", "-Wextra")


class CompilerError(RuntimeError):
    """No C compiler, or the compiler refused the sources (its output attached)."""


def compiler() -> str:
    """The C compiler's path; CompilerError if there is none."""
    for cand in (os.environ.get("CC"), "cc", "gcc"):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    raise CompilerError("no C compiler found (set CC, or install gcc)")


def compile_shared(sources, out, include_dirs=(), flags=CFLAGS, libs=("-lm",)) -> Path:
    """Compile C ``sources`` into the shared library ``out``; returns its path."""
    out = Path(out)
    cmd = [compiler(), "-shared", *flags, *(f"-I{d}" for d in include_dirs),
           *(str(s) for s in sources), "-o", str(out), *libs]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CompilerError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    return out
