"""Does the controller seam slow the kernels? Per-candidate cost of the same batch on two
source trees (before and after), alternated in one run so machine noise hits both alike.

    python benchmarks/bench_seam.py /path/to/tree_before /path/to/tree_after [--rounds 3]

Each measurement runs in a fresh process with ``PYTHONPATH=<tree>/src`` and
``NUMBA_NUM_THREADS=1`` (one core): 48 candidates over the Table 2 box (paper variant,
0.2 m step, tuning budget 20 000 steps) plus 8 certainty-equivalence ones; compile time
excluded (a warm-up batch first). Prints ms per candidate and the after/before ratio.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys

CHILD = r"""
import time, numpy as np
from ehss.plant import plant_from_name
from ehss.controllers import AdaptiveBackstepping
from ehss.references import parse_reference
from ehss.simulate import simulate_batch, Integrator
P = plant_from_name("vibrator-ground"); ref = parse_reference("step:0.2")
rng = np.random.default_rng(1)
G = np.column_stack([rng.uniform(9, 16, 48), 10 ** rng.uniform(-10, -7, 48)])
integ = Integrator(max_steps=20000)
simulate_batch(P, AdaptiveBackstepping(), ref, G[:2], integrator=integ)  # compile / warm
t = time.perf_counter()
b = simulate_batch(P, AdaptiveBackstepping(), ref, G, integrator=integ)
c = simulate_batch(P, AdaptiveBackstepping(variant="certainty-equivalence"), ref, G[:8],
                   integrator=integ)
dt = time.perf_counter() - t
print(dt / 56 * 1e3, float(np.sum(b.objective[np.isfinite(b.objective)])))
"""


def measure(tree: str) -> tuple[float, float]:
    env = dict(os.environ, PYTHONPATH=os.path.join(tree, "src"), NUMBA_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True,
                         text=True, check=True).stdout.split()  # fmt: skip
    return float(out[0]), float(out[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    measure(a.before), measure(a.after)  # compile both caches
    rb, ra = [], []
    for _ in range(a.rounds):
        (tb, sb), (ta, sa) = measure(a.before), measure(a.after)
        rb.append(tb)
        ra.append(ta)
        print(f"before {tb:7.2f} ms/candidate   after {ta:7.2f} ms/candidate   "
              f"ratio {ta / tb:5.3f}   same Obj sum: {sb == sa}")  # fmt: skip
    ratios = [a_ / b_ for a_, b_ in zip(ra, rb, strict=True)]
    print(f"median ratio after/before: {statistics.median(ratios):.3f}")


if __name__ == "__main__":
    main()
