"""Render a report in headless Chromium and check that every figure loaded.

    python scripts/check_report.py out/report.html [--screenshot out/report.png]

The report's inline script writes ``data-images-ok="N/M"`` on ``<body>`` after the load
event; Chromium's ``--dump-dom`` prints the DOM after the virtual-time budget, so the
attribute tells how many of the M images decoded (``naturalWidth > 0``).

Exit status: 0 every figure rendered, 1 some did not (or the attribute is missing),
2 Chromium is not installed.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

CANDIDATES = ("/usr/bin/chromium", "chromium")
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--virtual-time-budget=5000",
)
TIMEOUT_S = 120
_ATTR = re.compile(r'data-images-ok="(\d+)/(\d+)"')


class ChromiumNotFoundError(FileNotFoundError):
    """No Debian ``chromium`` binary on this machine."""


def find_chromium() -> str | None:
    """Path of the chromium binary, or None."""
    for name in CANDIDATES:
        found = shutil.which(name)
        if found:
            return found
    return None


def _run(binary: str, extra: list[str], url: str) -> subprocess.CompletedProcess:
    # A fresh profile per run: no state, no lock shared with another browser.
    with tempfile.TemporaryDirectory(prefix="ehss-chromium-") as profile:
        cmd = [binary, *FLAGS, f"--user-data-dir={profile}", *extra, url]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S)
    if proc.returncode != 0:
        raise RuntimeError(
            f"chromium exited with status {proc.returncode}: {' '.join(cmd)}\n{proc.stderr[-2000:]}"
        )
    return proc


def check_report(html_path, screenshot=None) -> tuple[int, int]:
    """Load ``html_path`` in headless Chromium; return (images loaded, images in the page).

    With ``screenshot``, also write a 1280 x 4000 PNG of the top of the page.
    Raises ``ChromiumNotFoundError`` without Chromium, ``FileNotFoundError`` for a missing
    report and ``RuntimeError`` if the page did not report its images.
    """
    html_path = Path(html_path).resolve()
    if not html_path.is_file():
        raise FileNotFoundError(f"html_path {str(html_path)!r} does not exist")
    binary = find_chromium()
    if binary is None:
        raise ChromiumNotFoundError(
            "chromium not found (looked for /usr/bin/chromium and 'chromium' on PATH); "
            "install it with: apt-get update && apt-get install -y chromium"
        )
    url = html_path.as_uri()
    dom = _run(binary, ["--dump-dom"], url).stdout
    m = _ATTR.search(dom)
    if m is None:
        raise RuntimeError(
            f"{html_path.name}: <body> has no data-images-ok attribute after load; "
            "is it a report written by ehss.report.write_report?"
        )
    n_ok, n_total = int(m.group(1)), int(m.group(2))
    if screenshot is not None:
        shot = Path(screenshot).resolve()
        shot.parent.mkdir(parents=True, exist_ok=True)
        _run(binary, [f"--screenshot={shot}", "--window-size=1280,4000"], url)
        if not shot.is_file():
            raise RuntimeError(f"chromium did not write the screenshot {str(shot)!r}")
    return n_ok, n_total


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("html", help="report.html written by ehss.report.write_report")
    parser.add_argument("--screenshot", metavar="PNG", help="also save a screenshot here")
    args = parser.parse_args(argv)
    try:
        n_ok, n_total = check_report(args.html, screenshot=args.screenshot)
    except ChromiumNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, RuntimeError, subprocess.TimeoutExpired) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"{n_ok}/{n_total} figures rendered")
    if args.screenshot:
        print(f"screenshot: {args.screenshot}")
    if n_ok != n_total:
        print(f"error: {n_total - n_ok} figure(s) did not render", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
