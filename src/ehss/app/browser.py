"""Drive the page from a real headless Chromium (tests, the benchmark, the screenshot).

Uses the system's Chromium (Debian's ``chromium`` package) through Playwright's Python
package with ``executable_path``; Playwright's own browser downloads are never used. As root
Chromium needs ``--no-sandbox``; the network switches keep it from stalling on blocked
calls, and every launch gets an empty profile (``--user-data-dir``) (docs/app.md, section
'Browser tests').
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

__all__ = [
    "CHROMIUM_ARGS",
    "find_chromium",
    "free_port",
    "app_server",
    "chromium_page",
    "wait_ready",
    "move_and_time",
    "model_value",
    "run_count",
    "status_text",
    "progress_text",
]

CHROMIUM_ARGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--no-first-run",
)  # fmt: skip


def find_chromium() -> str | None:
    """The system Chromium's path, or None."""
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    return "/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def app_server(problem=None, *, port: int | None = None, out_dir=None, timeout: float = 180.0,
               extra=()):  # fmt: skip
    """Run ``python -m ehss.app`` in a subprocess; yield ``(url, process)``; stop it after.

    Raises RuntimeError (with the server's output) if the page does not answer in
    ``timeout`` seconds.
    """
    port = port or free_port()
    cmd = [sys.executable, "-m", "ehss.app", "--port", str(port), *extra]
    if problem is not None:
        cmd += ["--problem", str(problem)]
    if out_dir is not None:
        cmd += ["--out", str(out_dir)]
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ))
    url = f"http://127.0.0.1:{port}/"
    try:
        t0 = time.monotonic()
        while True:
            if proc.poll() is not None:
                log.seek(0)
                raise RuntimeError(f"ehss app exited ({proc.returncode}): "
                                   f"{log.read().decode(errors='replace')}")  # fmt: skip
            try:
                with urllib.request.urlopen(url, timeout=5) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if time.monotonic() - t0 > timeout:
                log.seek(0)
                raise RuntimeError(f"ehss app did not answer at {url} in {timeout:g} s: "
                                   f"{log.read().decode(errors='replace')}")  # fmt: skip
            time.sleep(0.2)
        yield url, proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        log.close()


@contextlib.contextmanager
def chromium_page(url: str, *, width: int = 1500, height: int = 1250):
    """A Playwright page of the system Chromium at ``url``. Raises RuntimeError when
    Chromium or the ``playwright`` package is missing (a browser test must fail then)."""
    exe = find_chromium()
    if exe is None:
        raise RuntimeError("chromium not found: install Debian's chromium package "
                           "(apt-get install chromium; .ci/run does)")  # fmt: skip
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise RuntimeError("the playwright package is missing: pip install 'ehss[test]'") from None
    profile = tempfile.mkdtemp(prefix="ehss-chromium-")
    try:
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                profile, executable_path=exe, headless=True, args=list(CHROMIUM_ARGS),
                viewport={"width": width, "height": height},
            )  # fmt: skip
            try:
                page = ctx.new_page()
                page.goto(url, timeout=120_000)
                yield page
            finally:
                ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


_INSTALL = """() => {
  const doc = Bokeh.documents[0];
  if (window.__ehss) return true;
  const st = {ts: 0, band: 0, waiter: null};
  window.__ehss = st;
  const check = () => {
    const w = st.waiter;
    if (w && st.ts > w.ts && (!w.band || st.band > w.band0)) {
      st.waiter = null;
      requestAnimationFrame(() => requestAnimationFrame(() => w.resolve(performance.now() - w.t0)));
    }
  };
  const ts = doc.get_model_by_name('ts'), band = doc.get_model_by_name('band');
  ts.connect(ts.properties.data.change, () => { st.ts += 1; check(); });
  band.connect(band.properties.data.change, () => { st.band += 1; check(); });
  return true;
}"""

_MOVE = """([name, value, band]) => new Promise((resolve) => {
  const doc = Bokeh.documents[0], st = window.__ehss;
  st.waiter = {ts: st.ts, band0: st.band, band: band, resolve: resolve, t0: performance.now()};
  doc.get_model_by_name(name).value = value;
})"""


def wait_ready(page, timeout: float = 120.0) -> None:
    """Wait until the first run is plotted; install the change counters of the plot data."""
    page.wait_for_function(
        "() => window.Bokeh && Bokeh.documents.length > 0 && "
        "Bokeh.documents[0].get_model_by_name('ts') && "
        "Bokeh.documents[0].get_model_by_name('ts').data.t.length > 0",
        timeout=timeout * 1000,
    )
    page.evaluate(_INSTALL)


def move_and_time(page, name: str, value, *, band: bool = False) -> float:
    """Set widget ``name`` to ``value`` in the browser, as a drag or typing does, and return
    the milliseconds until the new plot data arrived and a frame was drawn (and, with
    ``band``, the band's data too)."""
    return float(page.evaluate(_MOVE, [name, value, band]))


_VALUE = """([name, attr]) => {
  const conv = (x) => (ArrayBuffer.isView(x) || Array.isArray(x)) ? Array.from(x) : x;
  const v = Bokeh.documents[0].get_model_by_name(name)[attr];
  if (v instanceof Map) { const o = {}; for (const [k, x] of v) o[k] = conv(x); return o; }
  if (v !== null && typeof v === 'object' && !ArrayBuffer.isView(v) && !Array.isArray(v)) {
    const o = {}; for (const k of Object.keys(v)) o[k] = conv(v[k]); return o; }
  return conv(v);
}"""


def model_value(page, name: str, attr: str = "value"):
    """A property of the page's model ``name`` as the browser holds it (arrays as lists, a
    data source's ``data`` as a dict of lists)."""
    return page.evaluate(_VALUE, [name, attr])


def run_count(page) -> int:
    """The page's run counter (how many results it has shown)."""
    return int(model_value(page, "status", "data")["run"][0])


def status_text(page) -> str:
    """The page's status line (run, ok or the failure and its time, the band's failures)."""
    return str(model_value(page, "status", "data")["text"][0])


def progress_text(page) -> str:
    """The text of the tuning progress bar."""
    return str(model_value(page, "progress", "data")["text"][0])
