"""The house rules, as tests that can fail: current truth in the tree, history in git.

See CHANGELOG.md for history and docs/numerics.md for the reference the code points to.
"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import ehss

ROOT = Path(__file__).resolve().parents[1]

# A date, or the narration of work periods, in a tracked text file.
NARRATION = re.compile(
    r"\b20\d\d-\d\d-\d\d\b"
    r"|\b(first|second|third|fourth|fifth|sixth|seventh|eighth|this|that|the day's|last|"
    r"previous|earlier) session\b"
    r"|\bsession of\b|PAPER-SPEC|shared/spec|shared/seed"
    r"|\bissue \d+|\bafter the change\b",
    re.IGNORECASE,
)
TEXT_SUFFIXES = {".py", ".md", ".toml", ".txt", ".cfg", ".yml", ".yaml", ".sh", ""}


def tracked_files() -> list[Path]:
    git = shutil.which("git")
    assert git is not None, "git is needed to list the tracked files"
    out = subprocess.run(
        [git, "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    files = [ROOT / f for f in out]
    assert len(files) > 50, f"git ls-files listed only {len(files)} files"
    return files


def test_readme_is_a_front_door():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 150, f"README.md has {len(lines)} lines (at most 150)"
    text = "\n".join(lines)
    # the two quick-start commands
    assert "pip install -e . && ehss reproduce" in text
    assert "pip install -e '.[test]' && python -m pytest -q" in text
    # its picture exists
    for image in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        assert (ROOT / image).is_file(), image


def test_no_dates_or_narration_in_tracked_files():
    hits = []
    for path in tracked_files():
        if path.suffix not in TEXT_SUFFIXES or not path.is_file():
            continue
        if path == Path(__file__).resolve():
            continue
        for k, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if NARRATION.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{k}: {line.strip()[:100]}")
    assert not hits, f"{len(hits)} lines with dates or narration:\n" + "\n".join(hits[:40])


def test_narration_pattern_catches_what_it_should():
    assert NARRATION.search("measured on 2026-12-21")
    assert NARRATION.search("since the fifth session")
    assert NARRATION.search("as PAPER-SPEC says")
    assert NARRATION.search("the benchmark of issue 12")
    assert not NARRATION.search("a session-scoped pytest fixture")


def test_numerics_is_a_reference():
    size = len((ROOT / "docs" / "numerics.md").read_text())
    assert size <= 30_000, f"docs/numerics.md has {size} characters (at most 30 000)"


def long_functions(limit: int = 150) -> list[str]:
    found = []
    for path in sorted((ROOT / "src" / "ehss").rglob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({n} lines)")
    return found


def test_no_function_over_150_lines():
    found = long_functions()
    assert not found, "functions over 150 lines:\n" + "\n".join(found)


def test_long_function_finder_finds_one(tmp_path, monkeypatch):
    body = "\n".join(f"    x{i} = {i}" for i in range(200))
    pkg = tmp_path / "src" / "ehss"
    pkg.mkdir(parents=True)
    (pkg / "m.py").write_text(f"def f():\n{body}\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert long_functions() == ["src/ehss/m.py:1 f (201 lines)"]


def test_ruff_clean():
    ruff = shutil.which("ruff")
    assert ruff is not None, "ruff is a test dependency (pip install -e '.[test]')"
    proc = subprocess.run(
        [ruff, "check", "src", "tests", "benchmarks", "scripts"],
        cwd=ROOT, capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-4000:]


@pytest.mark.slow
def test_docs_site_builds_strictly(tmp_path):
    mkdocs = shutil.which("mkdocs")
    assert mkdocs is not None, "mkdocs is a test dependency (pip install -e '.[test]')"
    proc = subprocess.run(
        [mkdocs, "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT, capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert (tmp_path / "site" / "index.html").is_file()


def test_python_m_ehss_is_the_command_line():
    proc = subprocess.run(
        [sys.executable, "-m", "ehss", "--version"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"ehss {ehss.__version__}"


def test_version_in_one_place():
    import tomllib
    from importlib.metadata import version

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "version" not in project and "version" in project["dynamic"]
    assert version("ehss") == ehss.__version__


DOC_REFERENCE = re.compile(r"docs/([a-z_]+\.md)(?:,?\s*(?:section\s*)?[\"']([^\"']+)[\"'])?")


def test_code_points_to_docs_sections_that_exist():
    """A comment's 'docs/X.md, "Section"' names a page and a heading that exist."""
    headings = {
        d.name: [h.lstrip("#").strip().lower() for h in d.read_text().splitlines()
                 if h.startswith("#")]  # fmt: skip
        for d in (ROOT / "docs").glob("*.md")
    }
    bad, seen = [], 0
    for path in tracked_files():
        if path.suffix != ".py" or path == Path(__file__).resolve():
            continue
        for k, line in enumerate(path.read_text().splitlines(), 1):
            for m in DOC_REFERENCE.finditer(line):
                seen += 1
                doc, section = m.groups()
                if doc not in headings:
                    bad.append(f"{path.relative_to(ROOT)}:{k}: no docs/{doc}")
                elif section and not any(section.lower() in h for h in headings[doc]):
                    bad.append(f"{path.relative_to(ROOT)}:{k}: no section {section!r} in {doc}")
    assert seen > 50, f"only {seen} references to docs found"
    assert not bad, "\n".join(bad)
