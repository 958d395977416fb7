"""Provenance of the package's outputs: its version and the git revision of its source.

Every report and provenance file takes these from here (``ehss reproduce``'s
provenance.json, ``ehss tune``'s and ``ehss robustness``'s reports).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from . import __version__

__all__ = ["version", "git_revision", "stamp"]


def version() -> str:
    """The package version (``ehss.__version__``)."""
    return __version__


def git_revision() -> str:
    """The commit (``git rev-parse HEAD``) of the checkout the package runs from, or
    ``"unknown"`` outside a git checkout or without git."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
            cwd=Path(__file__).resolve().parent,
        )  # fmt: skip
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def stamp() -> dict:
    """``{"ehss version": ..., "git revision": ...}``: the head of a report's provenance."""
    return {"ehss version": version(), "git revision": git_revision()}
