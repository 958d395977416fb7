"""Benchmark ``ehss app``: slider-move-to-updated-plot latency in a real headless Chromium.

Run: python benchmarks/bench_app.py [--problem examples/table2.toml] [--moves 50]
     [--screenshot docs/images/app.png]

Starts ``python -m ehss.app`` on a free port, opens the page in the system Chromium
(``ehss.app.browser``), and moves the ``lam`` slider ``--moves`` times across its box (one
move at a time: set the slider's value in the browser as a drag does, then wait). The
latency of a move is measured in the browser: from setting the value to the first animation
frame after the new plot data arrived (with the band on: after the band's data arrived too),
``performance.now()`` both ends. Prints p50, p95 and max [ms] for one run and for the
band of 32 scenarios of the problem's uncertainty set (its default set without one), after
``--warmup`` unmeasured moves each. With ``--screenshot`` it then runs a short tuning
(``--tune-cycles``) and saves a screenshot of the page with the band and the best-so-far
curve. Targets (docs/app.md): p95 <= 100 ms for one run, <= 300 ms with the band.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ehss.app.browser import (
    app_server,
    chromium_page,
    model_value,
    move_and_time,
    status_text,
    wait_ready,
)

ROOT = Path(__file__).resolve().parents[1]
_TICK = os.sysconf("SC_CLK_TCK")


def _tree_cpu(root: int) -> float:
    """CPU seconds (user + system) used so far by ``root`` and its living descendants."""
    parent, cpu = {}, {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            f = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(d.name)] = int(f[1])
        cpu[int(d.name)] = (int(f[11]) + int(f[12])) / _TICK
    total = 0.0
    for pid in cpu:
        p = pid
        while p not in (root, 0, 1) and p in parent:
            p = parent[p]
        if p == root:
            total += cpu[pid]
    return total


class _Cpu:
    """CPU seconds of the app (server and its worker) and of everything else this process
    started (the browser and Playwright's driver) over a stretch of moves."""

    def __init__(self, server_pid: int):
        self.server = server_pid

    def now(self) -> tuple[float, float]:
        app = _tree_cpu(self.server)
        return app, _tree_cpu(os.getpid()) - app
TARGETS_MS = {"one run": 100.0, "band": 300.0}


def _sweep(page, n: int, warmup: int, band: bool, low: float, high: float) -> np.ndarray:
    values = low + (high - low) * (np.arange(n + warmup) + 0.5) / (n + warmup)
    rng = np.random.default_rng(0)
    rng.shuffle(values)  # no two neighbouring moves ask for nearly the same run
    out = [move_and_time(page, "slider_lam", float(v), band=band) for v in values]
    return np.array(out[warmup:])


def _measure(page, cpu: _Cpu, n: int, warmup: int, band: bool, low, high) -> dict:
    a0, b0 = cpu.now()
    load0 = os.getloadavg()[0]
    ms = _sweep(page, n, warmup, band, low, high)
    a1, b1 = cpu.now()
    k = n + warmup
    return {"n": int(ms.size), "p50_ms": float(np.percentile(ms, 50)),
            "p95_ms": float(np.percentile(ms, 95)), "max_ms": float(ms.max()),
            "cpu_app_ms_per_move": 1e3 * (a1 - a0) / k,
            "cpu_browser_ms_per_move": 1e3 * (b1 - b0) / k,
            "load_average": [load0, os.getloadavg()[0]]}  # fmt: skip


def _screenshot(page, path: Path, cycles: int) -> None:
    page.evaluate(f"() => {{ Bokeh.documents[0].get_model_by_name('cycles').value = "
                  f"'{cycles}' }}")  # fmt: skip
    page.get_by_role("button", name="tune").click()
    page.wait_for_function("() => Bokeh.documents[0].get_model_by_name('progress')"
                           ".data.text[0].includes('done')", timeout=600_000)  # fmt: skip
    time.sleep(2.0)  # the tuned gains' run and band
    path.parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(path), full_page=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--problem", default=os.path.relpath(ROOT / "examples" / "table2.toml"))
    ap.add_argument("--moves", type=int, default=50, help="measured moves per case")
    ap.add_argument("--warmup", type=int, default=5, help="unmeasured moves first")
    ap.add_argument("--screenshot", default=None, help="PNG of the page after a short tuning")
    ap.add_argument("--tune-cycles", type=int, default=5, help="cycles of that tuning")
    ap.add_argument("--json", default=None, help="also write the results here")
    args = ap.parse_args(argv)
    results = {"problem": args.problem}
    with app_server(args.problem) as (url, proc), chromium_page(url) as page:
        wait_ready(page)
        cpu = _Cpu(proc.pid)
        s = {"start": model_value(page, "slider_lam", "start"),
             "end": model_value(page, "slider_lam", "end")}  # fmt: skip
        results["one run"] = _measure(page, cpu, args.moves, args.warmup, False, s["start"],
                                      s["end"])  # fmt: skip
        page.evaluate("() => { Bokeh.documents[0].get_model_by_name('band_toggle').active = "
                      "true }")  # fmt: skip
        page.wait_for_function(
            "() => Bokeh.documents[0].get_model_by_name('status')"
            ".data.text[0].includes('scenarios failed')", timeout=120_000,
        )  # fmt: skip
        results["band"] = _measure(page, cpu, args.moves, args.warmup, True, s["start"],
                                   s["end"])  # fmt: skip
        results["band"]["scenarios"] = int(model_value(page, "scenarios"))
        results["band"]["status"] = status_text(page)
        if args.screenshot:
            _screenshot(page, Path(args.screenshot), args.tune_cycles)
    ok = True
    for case, target in TARGETS_MS.items():
        r = results[case]
        met = r["p95_ms"] <= target
        ok &= met
        print(f"{case:8s}: p50 {r['p50_ms']:7.1f} ms, p95 {r['p95_ms']:7.1f} ms, max "
              f"{r['max_ms']:7.1f} ms over {r['n']} moves (target p95 <= {target:g} ms: "
              f"{'met' if met else 'MISSED'}); CPU per move: app {r['cpu_app_ms_per_move']:.1f} "
              f"ms, browser {r['cpu_browser_ms_per_move']:.1f} ms; load average "
              f"{r['load_average'][0]:.1f} -> {r['load_average'][1]:.1f}")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
