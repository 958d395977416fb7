"""Keep numba's on-disk cache consistent with the package's source.

numba invalidates a cached function when *its own* file changes, not when a function it
calls (and has compiled into itself) changes: the kernels would keep an old control law
after an edit of ``controllers/backstepping.py``. So at import the package hashes the
source files compiled code can come from (:func:`kernel_sources`) and, when the hash
differs from the one recorded beside the cache, removes the package's cache files
(``*.nbi``, ``*.nbc``) before anything is compiled or loaded.

:func:`kernel_sources` is computed from the source: every module that compiles a function
with numba and every package module those import from (their functions and constants are
frozen into the compiled code), and nothing else, so a new kernel module, or a new import
of one, cannot be missed, and an edit of the experiments, the tuning layer, the report or
the command line leaves the compiled kernels (minutes to rebuild) in place. Parsing the
package takes a few hundred milliseconds, so it is done only when a source file of the
package changed (its size or modification time): the stamp beside the cache records both
that signature and the hash; an unchanged package costs a ``stat`` per file.
"""

from __future__ import annotations

import ast
import hashlib
import os
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
_STAMP = _ROOT / "__pycache__" / "numba-source.sha256"
_NUMBA = ("njit", "jit", "cfunc", "vectorize", "guvectorize")


def _module(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _compiles(tree) -> bool:
    """Does the module decorate or wrap a function with numba?"""
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and ast.unparse(node.func).split(".")[-1] in _NUMBA:
            return True
        if isinstance(node, ast.FunctionDef):
            for d in node.decorator_list:
                if ast.unparse(d.func if isinstance(d, ast.Call) else d).split(".")[-1] in _NUMBA:
                    return True
    return False


def _imports(mod: str, path: Path, tree, modules: dict) -> set:
    """Package modules that ``mod`` imports names from (relative imports)."""
    pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level > 0:
            base = pkg.split(".") if pkg else []
            if node.level > 1:
                base = base[: len(base) - (node.level - 1)]
            target = ".".join(base + (node.module.split(".") if node.module else []))
            for alias in node.names:
                sub = f"{target}.{alias.name}".strip(".")
                if sub in modules:
                    out.add(sub)
                elif target in modules:
                    out.add(target)
    return out


def kernel_sources(root: Path | None = None) -> tuple[str, ...]:
    """The package's files (relative paths) whose source compiled code depends on: the
    import closure of every module that compiles with numba."""
    root = _ROOT if root is None else Path(root)
    modules = {_module(p, root): p for p in root.rglob("*.py")}
    trees = {m: ast.parse(p.read_text(encoding="utf-8")) for m, p in modules.items()}
    closure, stack = set(), sorted(m for m, t in trees.items() if _compiles(t))
    while stack:
        m = stack.pop()
        if m not in closure:
            closure.add(m)
            stack.extend(_imports(m, modules[m], trees[m], modules))
    return tuple(sorted(modules[m].relative_to(root).as_posix() for m in closure))


def __getattr__(name):
    if name == "KERNEL_SOURCES":  # computed on demand: parsing the package takes a while
        return kernel_sources()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _signature() -> str:
    """Names, sizes and modification times of the package's source files."""
    h = hashlib.sha256()
    for p in sorted(_ROOT.rglob("*.py")):
        st = p.stat()
        h.update(f"{p.relative_to(_ROOT).as_posix()}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def source_hash() -> str:
    h = hashlib.sha256()
    for name in kernel_sources():
        h.update(name.encode())
        h.update((_ROOT / name).read_bytes())
    return h.hexdigest()


def clear() -> int:
    """Remove the package's numba cache files (``*.nbi``, ``*.nbc``); returns how many."""
    n = 0
    for pattern in ("*.nbi", "*.nbc"):
        for f in _ROOT.rglob(pattern):
            f.unlink(missing_ok=True)
            n += 1
    return n


def is_damaged_cache_error(exc: BaseException) -> bool:
    """Whether ``exc`` was raised while numba loaded a cache file (a truncated or corrupt
    ``.nbi``/``.nbc``: an UnpicklingError, EOFError or the like from numba's caching)."""
    import pickle

    if not isinstance(exc, pickle.UnpicklingError | EOFError | ValueError | TypeError
                      | AttributeError | ImportError):  # fmt: skip
        return False
    tb = exc.__traceback__
    while tb is not None:
        name = tb.tb_frame.f_code.co_filename.replace(os.sep, "/")
        if "/numba/core/caching.py" in name or "/numba/core/serialize.py" in name:
            return True
        tb = tb.tb_next
    return False


def ensure_consistent() -> None:
    try:
        signature = _signature()
        stamp = _STAMP.read_text().split("\n") if _STAMP.exists() else []
        if stamp[:1] == [signature]:
            return
        digest = source_hash()
        if stamp[1:2] != [digest]:
            clear()
        _STAMP.parent.mkdir(exist_ok=True)
        tmp = _STAMP.with_name(f"{_STAMP.name}.{os.getpid()}.tmp")
        tmp.write_text(f"{signature}\n{digest}")
        tmp.replace(_STAMP)
    except OSError:
        # A read-only install: numba then caches elsewhere (or not at all); nothing to do.
        pass
