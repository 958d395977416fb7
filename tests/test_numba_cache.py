"""The numba cache is dropped exactly when a source its compiled code depends on changes."""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import pytest

import ehss._numba_cache as nc

ROOT = Path(nc.__file__).resolve().parent
@pytest.mark.slow
def test_kernel_sources_are_the_import_closure_of_every_compiling_module():
    """The list holds every module that compiles with numba, is closed under the package
    imports of its members, holds nothing else, and leaves out the layers above the
    kernels (properties checked here; the closure itself is computed by the package)."""
    modules = {nc._module(p, ROOT): p for p in ROOT.rglob("*.py")}
    trees = {m: ast.parse(p.read_text()) for m, p in modules.items()}
    seeds = {m for m, t in trees.items() if nc._compiles(t)}
    assert {"plant", "kernels.sdirk", "controllers.backstepping", "analysis.identify"} <= seeds
    listed = set(nc.kernel_sources())
    assert listed == set(nc.KERNEL_SOURCES)
    assert all((ROOT / name).is_file() for name in listed)
    rel = {m: modules[m].relative_to(ROOT).as_posix() for m in modules}
    members = {m for m in modules if rel[m] in listed}
    assert {rel[m] for m in seeds} <= listed
    imported = set()
    for m in members:
        deps = nc._imports(m, modules[m], trees[m], modules)
        assert deps <= members, (m, sorted(deps - members))
        imported |= deps
    assert members <= seeds | imported  # nothing beyond the closure
    for upper in ("cli/__init__.py", "report/figures.py", "experiments/runner.py", "io.py"):
        assert upper not in listed


def test_a_new_kernel_module_is_a_kernel_source(tmp_path):
    """The list is computed from the source: a module that compiles with numba, and what it
    imports from the package, join it without an edit of ``_numba_cache``."""
    copy = tmp_path / "ehss"
    shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "kernels" / "extra.py").write_text(
        "import numba as nb\n\nfrom ..io import atomic_path  # noqa: F401\n\n\n"
        "@nb.njit\ndef f(x):\n    return x\n",
        encoding="utf-8",
    )
    before = set(nc.kernel_sources(ROOT))
    after = set(nc.kernel_sources(copy))
    assert after - before == {"kernels/extra.py", "io.py"}


@pytest.mark.slow
def test_source_hash_changes_with_a_kernel_source_and_only_then(tmp_path, monkeypatch):
    copy = tmp_path / "ehss"
    shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(nc, "_ROOT", copy)
    before = nc.source_hash()
    assert before == nc.source_hash()
    (copy / "experiments" / "runner.py").write_text("# edited\n", encoding="utf-8")
    (copy / "cli.py").write_text("# edited\n", encoding="utf-8")
    assert nc.source_hash() == before
    with open(copy / "controllers" / "backstepping.py", "a", encoding="utf-8") as fh:
        fh.write("\n# edited\n")
    assert nc.source_hash() != before


def test_a_changed_kernel_source_drops_the_cache_files(tmp_path, monkeypatch):
    copy = tmp_path / "ehss"
    shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(nc, "_ROOT", copy)
    monkeypatch.setattr(nc, "_STAMP", copy / "__pycache__" / "numba-source.sha256")
    nc.ensure_consistent()
    cached = copy / "kernels" / "__pycache__" / "sdirk.sdirk_run-1.py311.nbi"
    cached.parent.mkdir(parents=True)
    cached.write_bytes(b"index")
    nc.ensure_consistent()  # nothing changed: kept
    assert cached.exists()
    (copy / "report.py").write_text("# edited\n", encoding="utf-8")
    nc.ensure_consistent()  # not a kernel source: kept (the package's signature changed)
    assert cached.exists()
    nc.ensure_consistent()  # nothing changed since
    assert cached.exists()
    with open(copy / "plant.py", "a", encoding="utf-8") as fh:
        fh.write("\n# edited\n")
    nc.ensure_consistent()
    assert not cached.exists()
