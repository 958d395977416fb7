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
TARGETS_MS = {"one run": 100.0, "band": 300.0}


def _sweep(page, n: int, warmup: int, band: bool, low: float, high: float) -> np.ndarray:
    values = low + (high - low) * (np.arange(n + warmup) + 0.5) / (n + warmup)
    rng = np.random.default_rng(0)
    rng.shuffle(values)  # no two neighbouring moves ask for nearly the same run
    out = [move_and_time(page, "slider_lam", float(v), band=band) for v in values]
    return np.array(out[warmup:])


def _stats(ms: np.ndarray) -> dict:
    return {"n": int(ms.size), "p50_ms": float(np.percentile(ms, 50)),
            "p95_ms": float(np.percentile(ms, 95)), "max_ms": float(ms.max())}  # fmt: skip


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
    ap.add_argument("--problem", default=str(ROOT / "examples" / "table2.toml"))
    ap.add_argument("--moves", type=int, default=50, help="measured moves per case")
    ap.add_argument("--warmup", type=int, default=5, help="unmeasured moves first")
    ap.add_argument("--screenshot", default=None, help="PNG of the page after a short tuning")
    ap.add_argument("--tune-cycles", type=int, default=5, help="cycles of that tuning")
    ap.add_argument("--json", default=None, help="also write the results here")
    args = ap.parse_args(argv)
    results = {"problem": args.problem}
    with app_server(args.problem) as (url, _proc), chromium_page(url) as page:
        wait_ready(page)
        s = {"start": model_value(page, "slider_lam", "start"),
             "end": model_value(page, "slider_lam", "end")}  # fmt: skip
        results["one run"] = _stats(_sweep(page, args.moves, args.warmup, False, s["start"],
                                           s["end"]))  # fmt: skip
        page.evaluate("() => { Bokeh.documents[0].get_model_by_name('band_toggle').active = "
                      "true }")  # fmt: skip
        page.wait_for_function(
            "() => Bokeh.documents[0].get_model_by_name('status')"
            ".data.text[0].includes('scenarios failed')", timeout=120_000,
        )  # fmt: skip
        results["band"] = _stats(_sweep(page, args.moves, args.warmup, True, s["start"],
                                        s["end"]))  # fmt: skip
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
              f"{'met' if met else 'MISSED'})")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
