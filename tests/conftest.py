"""Suite-wide setup: compile the numba kernels in a second process beside the tests.

On a fresh clone numba compiles every kernel on first use (about 130 s on a machine like CI's,
one core at a time), while the suite itself runs mostly on one core. So a test run starts
``python -m ehss.warmup`` (the same as ``ehss compile``) in the background: the kernels it
finishes first are loaded from the on-disk cache by the tests instead of compiled again
(numba writes its cache files atomically, so two processes compiling one kernel only
duplicate work). The results are the same either way. ``EHSS_TEST_PRECOMPILE=0`` turns it
off.
"""

from __future__ import annotations

import os
import subprocess
import sys

_WARMUP = "ehss_warmup_process"


def pytest_sessionstart(session):
    if os.environ.get("EHSS_TEST_PRECOMPILE", "1") == "0":
        return
    import ehss  # noqa: F401  (stamps the cache's source hash before a second process reads it)

    proc = subprocess.Popen(
        [sys.executable, "-m", "ehss.warmup", "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    setattr(session.config, _WARMUP, proc)


def pytest_sessionfinish(session):
    proc = getattr(session.config, _WARMUP, None)
    if proc is not None and proc.poll() is None:  # a short selection of tests: stop it
        proc.terminate()
        proc.wait(timeout=30)
