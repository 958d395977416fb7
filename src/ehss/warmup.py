"""Compile every kernel of the package ahead of its first use (``ehss compile``).

numba compiles a kernel at its first call and keeps it in its on-disk cache (beside the
package's sources; ``_numba_cache`` drops the cache when a source changes), so the first
simulation after an install pays for the compilation: about two minutes on a 2.1 GHz
two-core machine for all of them, in the order below (rodas first, which also compiles the
closed loop; then BDF, SDIRK and the thread-parallel batch for each state size compiled
with the size a constant, and once generic; docs/numerics.md). This does it in one go,
through the public calls (so with exactly the types the package uses): in an image build,
after ``pip install``, or in a second process while something else runs (the test suite
starts one beside itself: ``tests/conftest.py``).
Each kernel already in the cache only loads.

Run: ``ehss compile`` or ``python -m ehss.warmup``.
"""

from __future__ import annotations

import sys
import time


def _loops(sizes):
    """(label, controller) for each state size in ``sizes`` and one for the generic code:
    the first registered controller (its defaults) of each size, among those an
    error-controlled method can run (not a pure sign-switching law without a sample
    period). A size no registered controller has is refused here instead of going
    uncompiled."""
    from .controllers.registry import REGISTRY, controller_from_name
    from .plant import N_PLANT_STATES

    by_size = {}
    for name in REGISTRY:
        c = controller_from_name(name)
        if not (c.discontinuous and c.sample_period is None):
            by_size.setdefault(N_PLANT_STATES + c.n_states, c)
    missing = [n for n in sizes if n not in by_size]
    if missing:
        raise ValueError(f"no registered controller has a state of size {missing}")
    generic = next(c for n, c in by_size.items() if n not in sizes)
    return [(f"{n} states", by_size[n]) for n in sizes] + [("generic state size", generic)]


def _cases():
    """(name, thunk) in the order compiled: the kernels the other code paths do not share
    first, the SDIRK chain and the batch built on it last."""
    import numpy as np

    from . import references as R
    from .analysis.identify import simulate_open_loop
    from .controllers import AdaptiveBackstepping, BacksteppingGains, SlidingMode
    from .kernels import SPECIALISED_SIZES
    from .objective import Objective
    from .plant import plant_from_name
    from .simulate import Integrator, simulate, simulate_batch

    plant = plant_from_name("vibrator-ground")
    step = R.step(0.2)
    ob = Objective(t_final=0.01)
    ctrl = AdaptiveBackstepping(gains=BacksteppingGains(16.0, 1e-8))

    def run(**kw):
        return lambda: simulate(plant, ctrl, step, objective=ob, **kw)

    t = np.linspace(0.0, 0.01, 11)
    cases = [
        ("rodas", run(integrator=Integrator("rodas"))),
        ("scipy radau (its compiled right-hand side)", run(integrator=Integrator("radau"))),
        ("rk4 and zero-order hold", lambda: simulate(plant, SlidingMode(sample_period=1e-4),
                                                     step, objective=ob)),  # fmt: skip
        ("open-loop rk4 (identify)",
         lambda: simulate_open_loop(plant, t, np.zeros(t.size), [0.0, 0.0, 0.0])),
    ]  # fmt: skip
    # SDIRK, BDF and the batch once per specialised state size (kernels/linalg.py:
    # SPECIALISED_SIZES) and once generic
    for label, c in _loops(SPECIALISED_SIZES):
        g = [list(c.gains.to_vector())]
        cases += [
            (f"bdf, {label}",
             lambda c=c: simulate(plant, c, step, objective=ob, integrator=Integrator("bdf"))),
            (f"sdirk (with its bdf start-up), {label}",
             lambda c=c: simulate(plant, c, step, objective=ob, integrator=Integrator("sdirk"))),
            (f"batch (thread-parallel), {label}",
             lambda c=c, g=g: simulate_batch(plant, c, step, g, objective=ob,
                                             integrator=Integrator("sdirk"))),
        ]  # fmt: skip
    return cases


def warm_up(log=None) -> dict[str, float]:
    """Compile (or load from the cache) every kernel; returns the seconds each took.

    ``log(message)``, if given, is called after each kernel."""
    times = {}
    for name, thunk in _cases():
        t0 = time.perf_counter()
        thunk()
        times[name] = time.perf_counter() - t0
        if log is not None:
            log(f"{name}: {times[name]:.1f} s")
    return times


def main(argv=None) -> int:
    quiet = "--quiet" in (argv if argv is not None else sys.argv[1:])
    log = None if quiet else (lambda msg: print(f"[ehss compile] {msg}", file=sys.stderr))
    t0 = time.perf_counter()
    warm_up(log)
    if log is not None:
        log(f"every kernel compiled or loaded in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
