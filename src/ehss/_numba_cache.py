"""Keep numba's on-disk cache consistent with the package's source.

numba invalidates a cached function when *its own* file changes, not when a function it
calls (and has compiled into itself) changes: the kernels would keep an old control law
after an edit of ``controllers/backstepping.py``. So at import the package hashes the
source files compiled code can come from (:data:`KERNEL_SOURCES`) and, when the hash
differs from the one recorded beside the cache, removes the package's cache files
(``*.nbi``, ``*.nbc``) before anything is compiled or loaded. Cost: hashing ~20 small
files (about a millisecond).

:data:`KERNEL_SOURCES` is every module that compiles a function with numba and every
package module those import from (their functions and constants are frozen into the
compiled code), and nothing else: an edit of the experiments, the tuning layer, the
report or the command line leaves the compiled kernels (about 130 s to rebuild on a
2-core machine) in place. ``tests/test_numba_cache.py`` recomputes that closure from the
modules' source, so a new kernel module, or a new import of one, cannot be missed.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
_STAMP = _ROOT / "__pycache__" / "numba-source.sha256"


# Package modules, relative to the package root, whose source compiled code depends on.
KERNEL_SOURCES = (
    "_jit.py",
    "analysis/_control.py",
    "analysis/identify.py",
    "analysis/linearize.py",
    "analysis/plots.py",
    "controllers/adaptive_robust.py",
    "controllers/backstepping.py",
    "controllers/base.py",
    "controllers/pid.py",
    "controllers/registry.py",
    "controllers/sliding_mode.py",
    "kernels/batch.py",
    "kernels/bdf.py",
    "kernels/common.py",
    "kernels/fixed.py",
    "kernels/linalg.py",
    "kernels/rodas.py",
    "kernels/sdirk.py",
    "kernels/status.py",
    "optimize/_backends.py",
    "optimize/bee_colony.py",
    "plant.py",
    "references.py",
)


def source_hash() -> str:
    h = hashlib.sha256()
    for name in sorted(KERNEL_SOURCES):
        path = _ROOT / name
        h.update(name.encode())
        h.update(path.read_bytes() if path.exists() else b"<missing>")
    return h.hexdigest()


def ensure_consistent() -> None:
    try:
        digest = source_hash()
        if _STAMP.exists() and _STAMP.read_text() == digest:
            return
        for pattern in ("*.nbi", "*.nbc"):
            for f in _ROOT.rglob(pattern):
                f.unlink(missing_ok=True)
        _STAMP.parent.mkdir(exist_ok=True)
        tmp = _STAMP.with_name(f"{_STAMP.name}.{os.getpid()}.tmp")
        tmp.write_text(digest)
        tmp.replace(_STAMP)
    except OSError:
        # A read-only install: numba then caches elsewhere (or not at all); nothing to do.
        pass
