"""Keep numba's on-disk cache consistent with the package's source.

numba invalidates a cached function when *its own* file changes, not when a function it
calls (and has compiled into itself) changes: the kernels would keep an old control law
after an edit of ``controllers/backstepping.py``. So at import the package hashes its own
source files and, when the hash differs from the one recorded beside the cache, removes
the package's cache files (``*.nbi``, ``*.nbc``) before anything is compiled or loaded.
Cost: hashing ~40 small files (about a millisecond).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
_STAMP = _ROOT / "__pycache__" / "numba-source.sha256"


def source_hash() -> str:
    h = hashlib.sha256()
    for path in sorted(_ROOT.rglob("*.py")):
        h.update(path.relative_to(_ROOT).as_posix().encode())
        h.update(path.read_bytes())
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
