"""Benchmark the closed-loop simulator against its peers. Run: python benchmarks/bench_simulate.py

Prints, from one run on this machine (compile time excluded: one warm-up call of each first;
the kernels are cached on disk):

1. At fixed points of the Table 2 box (both corners and the paper's optimum; at some random
   points scipy Radau takes minutes): scipy Radau (rtol 1e-8, the reference), SUNDIALS CVODE
   (BDF, through scikit-sundae, the same compiled closed loop) at rtol 1e-7 and 1e-8, and ehss
   (compiled SDIRK4 and compiled variable-order BDF, rtol 1e-7): wall time per run, RHS
   evaluations, Obj error relative to Radau.
2. At 50 random candidates over the box, one core each: CVODE (rtol 1e-7) and ehss SDIRK
   from t = 0 (with the tuning step budget), per candidate; that SDIRK split into the
   start-up (the same run stopped at 10 ms), the steady part (the rest) and the chattering
   candidates (those that run into the step budget); then SDIRK after its default BDF
   start-up (``Integrator.bdf_startup``) and ehss BDF at the same candidates, as ratios to
   SDIRK from t = 0.
   ``--variant`` picks the controller variant (``auto`` is SDIRK for the paper variant, BDF for the
   certainty-equivalence reading; both columns are printed).
3. The batch path (all cores) with its settings, among them Table 2's tuning integrator
   (the registry's ``resolve("table2").integrator()``) on one core per candidate, and a
   chattering candidate alone.
4. Memory: a batch of ``--memory-rows`` (10 000) rows; peak resident memory
   (``resource.getrusage``) after each section.
5. Table 2's wall time at the paper's budget: ``ehss reproduce table2`` (the library call
   :func:`ehss.experiments.reproduce`, its default processes) into a temporary directory,
   with each run's time and best Obj (``--table2-runs 0`` skips it; fewer runs per variant
   give a shorter check).
6. ``--spans`` (alone, in seconds): one run at a Table 2 optimum with Table 2's tuning
   integrator to increasing end times, each span's kernel time and RHS evaluations as the
   difference of two rows (where a run's time goes, without instrumenting the kernels).

How CVODE gets the right-hand side: scikit-sundae (1.2) accepts only a Python callable (its
Cython wrapper calls ``rhsfn(t, y, yp, userdata)`` as a Python object; there is no C function
pointer or ``LowLevelCallable`` entry). The callable given here is a numba-compiled function,
so the RHS itself is compiled, but every call crosses the Python boundary (boxing of t, y, yp
and the userdata tuple). It also counts its own calls, so the RHS counts include CVODE's
finite-difference Jacobians (scikit-sundae's ``nfev`` does not).
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import time

import numba as nb
import numpy as np

from ehss.controllers import AdaptiveBackstepping
from ehss.experiments.registry import resolve
from ehss.kernels import closed_loop as CLOSED_LOOP
from ehss.kernels import control_only as CONTROL_ONLY
from ehss.objective import Objective
from ehss.plant import plant_from_name
from ehss.references import step
from ehss.simulate import Integrator, simulate, simulate_batch

I0 = ".0f"  # format of counts
SDIRK = Integrator(method="sdirk")
BDF = Integrator(method="bdf")
TUNING_MAX_STEPS = 20_000  # the experiments' tuning step budget (registry: tuning_max_steps)
TUNING_MAX_STEP_RATE = 20_000.0  # their chattering recogniser (registry: tuning_max_step_rate)
START_UP = 0.01  # s: what counts as the start-up of a run
TABLE2_OPTIMUM = (16.0, 4.13e-8)  # (lambda, gamma_a): a Table 2 optimum (docs/numerics.md)


# ---------------------------------------------------------------------------------------------
# adapter to the engine's compiled closed loop: ehss.kernels.closed_loop(t, x, pp, rp, cp, dp,
# out) -> u and control_only(t, x, pp, rp, cp, dp, scratch) -> u, on the parameter vectors
# the engine builds (the one place to change if the kernels' signature changes)
# ---------------------------------------------------------------------------------------------


def _loop_vectors(plant, controller, reference, objective, integrator):
    """((pp, rp, cp, dp), x0, atol) exactly as the engine builds them for its kernels."""
    from ehss.simulate import _prepare

    pp, rp, cp, dp, x0, atol = _prepare(plant, controller, reference, objective, integrator)
    return (pp, rp, cp, dp), x0, atol


CVODE_MAX_RHS = 200_000  # a CVODE run past this many RHS evaluations is stopped (failed)


@nb.njit(cache=True)
def _cvode_rhs(t, y, yp, userdata):
    pp, rp, cp, dp, count = userdata
    count[0] += 1
    if count[0] > count[1]:  # the budget: the exception ends the CVODE run
        raise RuntimeError("RHS budget exhausted")
    CLOSED_LOOP(t, y, pp, rp, cp, dp, yp)


@nb.njit(cache=True)
def _rhs_loop(n, t, y, params, out):
    pp, rp, cp, dp = params
    acc = 0.0
    for i in range(n):
        acc += CLOSED_LOOP(t + 1e-9 * i, y, pp, rp, cp, dp, out)
    return acc


def rhs_cost(plant, controller, reference, objective, integrator, n=200_000):
    """(ns per closed-loop RHS call inside compiled code, us per call through Python)."""
    params, x0, _ = _loop_vectors(plant, controller, reference, objective, integrator)
    out = np.empty(x0.size)
    y = x0 + 1e-3 * np.abs(x0)
    _rhs_loop(10, 0.001, y, params, out)
    t0 = time.perf_counter()
    _rhs_loop(n, 0.001, y, params, out)
    compiled = (time.perf_counter() - t0) / n * 1e9
    userdata = (*params, np.array([0, 2 * n], np.int64))
    m = n // 20
    _cvode_rhs(0.001, y, out, userdata)
    t0 = time.perf_counter()
    for i in range(m):
        _cvode_rhs(0.001 + 1e-9 * i, y, out, userdata)
    return compiled, (time.perf_counter() - t0) / m * 1e6


def cvode_run(plant, controller, reference, objective, integrator, rtol):
    """One run by SUNDIALS CVODE (BDF, dense DQ Jacobian) on the engine's closed loop.

    Returns (Obj, RHS evaluations, wall s, success). Obj is summed on the same grid and with
    the same u (the law at the sampled state) as the engine's.
    """
    import sksundae

    params, x0, atol = _loop_vectors(plant, controller, reference, objective, integrator)
    atol = atol * (rtol / integrator.rtol)  # the engine's atol is rtol x scale
    count = np.array([0, CVODE_MAX_RHS], np.int64)
    userdata = (*params, count)
    n = int(round(objective.t_final / objective.sample_dt))
    t_grid = np.arange(n + 1) * objective.sample_dt
    t0 = time.perf_counter()
    solver = sksundae.cvode.CVODE(
        _cvode_rhs, userdata=userdata, method="BDF", rtol=rtol, atol=atol,
        max_step=integrator.h_max, max_num_steps=50_000,
    )  # fmt: skip
    try:
        sol = solver.solve(t_grid, x0)
    except RuntimeError:  # the budget, or CVODE's own failure
        return np.inf, int(count[0]), time.perf_counter() - t0, False
    wall = time.perf_counter() - t0
    if not sol.success or sol.y.shape[0] != t_grid.size:
        return np.inf, int(count[0]), wall, False
    scratch = np.empty(x0.size)
    r = reference(t_grid)[0]
    y = np.ascontiguousarray(sol.y)
    obj = 0.0
    for j in range(1, t_grid.size):
        u = CONTROL_ONLY(t_grid[j], y[j], *params, scratch)
        e1 = y[j, 0] - r[j]
        obj += objective.weight_error * e1 * e1 + objective.weight_control * u * u
    return obj, int(count[0]), wall, True


def ehss_run(plant, controller, reference, objective, integrator, repeat=3):
    """Best-of-``repeat`` wall time [s] of one ``simulate`` call, and its result."""
    best, res = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = simulate(plant, controller, reference, objective=objective, integrator=integrator)
        best = min(best, time.perf_counter() - t0)
    return best, res


def table2_wall(n_runs: int) -> None:
    """Section 5: Table 2 at the paper's budget through ``ehss.experiments.reproduce``."""
    import json
    import tempfile
    from pathlib import Path

    from ehss.experiments import reproduce

    config = {"table2": {"n_runs": n_runs}}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        reproduce(["table2"], out=tmp, config=config)
        wall = time.perf_counter() - t0
        print(f"\n5. Table 2 ({n_runs} runs per variant, colony 50, 100 cycles): {wall:.1f} s "
              f"wall in all (`ehss reproduce table2`, with its report)")  # fmt: skip
        for v in ("paper", "certainty-equivalence"):
            runs = [json.loads(f.read_text()) for f in sorted(Path(tmp, "table2", v).glob(
                "run*[0-9].json"))]  # fmt: skip
            obj = [r["objective"] for r in runs]
            w = [r["wall_time_s"] for r in runs]
            print(f"  {v}: runs {min(w):.1f}-{max(w):.1f} s ({sum(w):.1f} s of process time), "
                  f"best Obj {min(obj):.10f}-{max(obj):.10f}, lambda "
                  f"{sorted({round(r['lam'], 6) for r in runs})}")  # fmt: skip
    print(f"peak RSS {peak_rss_mib():.0f} MiB")


SPAN_ENDS = (2.1e-4, 5.2e-3, 6.1e-3, 0.01, 0.11, 0.2, 0.5, 1.0, 20.0)  # s


def spans_table(plant, controller, reference, integrator, repeat=25) -> None:
    """Section 6 (``--spans``): one run to increasing end times, so each span's share of a
    run's kernel time and RHS evaluations is the difference of two rows.

    Each row is a run of its own from t = 0 (best kernel time of ``repeat``); a row that
    ends inside ``integrator.bdf_startup`` runs BDF alone to that time (the same settings as
    the start-up, which ends its last step there), later rows the integrator itself, grid
    10 ms. Where the time goes is then read off without instrumenting the kernels.
    """
    g = controller.gains
    print(f"\n6. one run at (lambda, gamma_a) = ({g.lam:g}, {g.gamma_a:g}) to increasing end times "
          f"(kernel time, best of {repeat}; {integrator.method}, BDF start-up "
          f"{integrator.bdf_startup:g} s, h_max {integrator.h_max:g} s)")  # fmt: skip
    print(f"{'end s':>9} | {'ms':>6} {'median':>6} | {'rhs':>5} {'steps':>5} {'rej':>4} | "
          f"{'span ms':>7} {'span rhs':>8}")  # fmt: skip
    prev_ms, prev_rhs = 0.0, 0
    for t_end in SPAN_ENDS:
        if t_end <= integrator.bdf_startup:
            obj = Objective(t_final=t_end, sample_dt=t_end)
            integ = dataclasses.replace(integrator, method="bdf", bdf_startup=0.0)
        else:
            obj = Objective(t_final=t_end, sample_dt=0.01)
            integ = integrator
        walls = []
        for _ in range(repeat):
            res = simulate(plant, controller, reference, objective=obj, integrator=integ)
            walls.append(res.stats["wall_time_s"] * 1e3)
        best, rhs = min(walls), res.stats["rhs_evaluations"]
        flag = "" if res.status == 0 else f"  status {res.status}"
        print(f"{t_end:9.2e} | {best:6.3f} {np.median(walls):6.3f} | {rhs:5d} "
              f"{res.stats['steps']:5d} {res.stats['rejected']:4d} | {best - prev_ms:7.3f} "
              f"{rhs - prev_rhs:8d}{flag}")  # fmt: skip
        prev_ms, prev_rhs = best, rhs


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far [MiB] (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--variant", default="paper", choices=["paper", "certainty-equivalence"])
    ap.add_argument("--candidates", type=int, default=50)
    ap.add_argument("--radau-points", type=int, default=3)
    ap.add_argument("--skip-batch", action="store_true")
    ap.add_argument("--skip-chatter", action="store_true")
    ap.add_argument(
        "--memory-rows", type=int, default=10_000, help="rows of the memory check (0: skip)"
    )
    ap.add_argument(
        "--table2-runs", type=int, default=resolve("table2").n_runs,
        help="runs per variant of the Table 2 timing (default: the paper's 8; 0: skip)",
    )  # fmt: skip
    ap.add_argument(
        "--spans", action="store_true",
        help="print only section 6: one run at the Table 2 optimum to increasing end times",
    )  # fmt: skip
    args = ap.parse_args(argv)
    plant = plant_from_name("vibrator-ground")
    ref = step(0.2)
    ctrl = AdaptiveBackstepping(variant=args.variant)
    table2_integ = resolve("table2").integrator()
    if args.spans:
        c = ctrl.with_gains(list(TABLE2_OPTIMUM))
        simulate(plant, c, ref, integrator=table2_integ)  # compile / load
        spans_table(plant, c, ref, table2_integ)
        return
    objective = Objective()
    start_obj = Objective(t_final=START_UP, sample_dt=START_UP)
    default = Integrator()
    tuning = Integrator(method="sdirk", max_steps=TUNING_MAX_STEPS)
    # SDIRK from t = 0 (no BDF start-up): its own start-up and steady part are split below
    tuning_pure = dataclasses.replace(tuning, bdf_startup=0.0)
    tuning_bdf = dataclasses.replace(tuning, method="bdf")
    # warm-up / compile
    simulate(plant, ctrl, ref, integrator=Integrator(rtol=1e-5))
    simulate_batch(plant, ctrl, ref, [[13.0, 1e-9], [14.0, 1e-8]])
    cvode_run(plant, ctrl.with_gains([13.0, 1e-9]), ref, objective, default, 1e-5)

    rng = np.random.default_rng(0)
    G = np.column_stack([rng.uniform(9, 16, args.candidates),
                         10 ** rng.uniform(-10, -7, args.candidates)])  # fmt: skip
    G[0], G[1], G[2] = (9.0, 1e-10), (16.0, 1e-7), (13.5585, 1e-10)
    print(f"variant={args.variant}, step 0.2 m, vibrator-ground, 20 s, ehss rtol "
          f"{default.rtol:g}; CVODE: BDF, dense DQ Jacobian, same atol/rtol ratio, h_max "
          f"{default.h_max:g} s, RHS through Python (numba-compiled)")  # fmt: skip

    ns, us = rhs_cost(plant, ctrl.with_gains([13.0, 1e-9]), ref, objective, default)
    print(f"one closed-loop RHS evaluation: {ns:.0f} ns inside compiled code, {us:.2f} us "
          f"through Python as CVODE calls it")  # fmt: skip

    # -- 1. fixed points against Radau -----------------------------------------------------
    print("\n1. one run per point; rel. err = |Obj - Obj_radau| / Obj_radau")
    head = (f"{'point':>22} | {'radau s':>7} {'rhs':>6} | {'cvode7 ms':>9} {'rhs':>6} "
            f"{'err':>7} | {'cvode8 ms':>9} {'rhs':>6} {'err':>7} | {'sdirk ms':>7} {'rhs':>6} "
            f"{'err':>7} | {'bdf ms':>7} {'rhs':>6} {'err':>7}")  # fmt: skip
    print(head)
    ratio = {"radau": [], "cvode7": [], "cvode8": [], "bdf": []}
    for lam, gam in G[: args.radau_points]:
        c = ctrl.with_gains([lam, gam])
        t0 = time.perf_counter()
        rr = simulate(plant, c, ref, integrator=Integrator(method="radau", rtol=1e-8))
        t_radau = time.perf_counter() - t0
        o_ref = rr.objective
        cv = {}
        for key, rtol in (("cvode7", 1e-7), ("cvode8", 1e-8)):
            runs = [cvode_run(plant, c, ref, objective, default, rtol) for _ in range(3)]
            cv[key] = (runs[0][0], runs[0][1], min(r[2] for r in runs))
        t_e, res = ehss_run(plant, c, ref, objective, SDIRK)
        t_b, rb = ehss_run(plant, c, ref, objective, BDF)
        row = f"({lam:6.3f}, {gam:8.2e}) | {t_radau:7.3f} {rr.stats['rhs_evaluations']:6d}"
        for key in ("cvode7", "cvode8"):
            o, nr, w = cv[key]
            row += f" | {w * 1e3:9.2f} {nr:6d} {abs(o - o_ref) / o_ref:7.1e}"
            ratio[key].append(w / t_e)
        for t_x, rx in ((t_e, res), (t_b, rb)):
            row += (f" | {t_x * 1e3:7.2f} {rx.stats['rhs_evaluations']:6d} "
                    f"{abs(rx.objective - o_ref) / o_ref:7.1e}")  # fmt: skip
        ratio["radau"].append(t_radau / t_e)
        ratio["bdf"].append(t_b / t_e)
        print(row)
    if ratio["radau"]:
        print("wall time relative to ehss SDIRK (same point): " + ", ".join(
            f"{k} {min(v):.2f}-{max(v):.2f}x" for k, v in ratio.items()))  # fmt: skip
    print(f"peak RSS {peak_rss_mib():.0f} MiB")

    # -- 2. every candidate, one core ------------------------------------------------------
    print(f"\n2. {len(G)} candidates over the box, one core each; ehss with the tuning budget "
          f"({TUNING_MAX_STEPS} steps); 'ehss' = SDIRK from t = 0, start-up = its first "
          f"{START_UP * 1e3:.0f} ms; then SDIRK after the BDF start-up and BDF")  # fmt: skip
    rows, bdf_rows, hyb_rows = [], [], []
    for lam, gam in G:
        c = ctrl.with_gains([lam, gam])
        o_cv, n_cv, w_cv, ok_cv = cvode_run(plant, c, ref, objective, default, 1e-7)
        w_e, res = ehss_run(plant, c, ref, objective, tuning_pure, repeat=2)
        w_s, rs = ehss_run(plant, c, ref, start_obj, tuning_pure, repeat=2)
        w_b, rb = ehss_run(plant, c, ref, objective, tuning_bdf, repeat=2)
        w_h, rh = ehss_run(plant, c, ref, objective, tuning, repeat=2)
        bdf_rows.append((w_b, rb.stats["rhs_evaluations"], rb.objective, rb.status))
        hyb_rows.append((w_h, rh.stats["rhs_evaluations"], rh.objective, rh.status))
        rows.append((lam, gam, w_cv, n_cv, o_cv, ok_cv, w_e, res.stats["rhs_evaluations"],
                     res.objective, res.status, w_s, rs.stats["rhs_evaluations"]))  # fmt: skip
    A = np.array([r[:9] + (float(r[9]),) + r[10:] for r in rows], dtype=float)
    chatter = A[:, 9] == 4  # step budget exhausted
    smooth = ~chatter & (A[:, 9] == 0)
    both = smooth & (A[:, 5] > 0)

    def stats(v, f=".2f"):
        return f"median {np.median(v):8{f}}, min {v.min():8{f}}, max {v.max():8{f}}"

    if smooth.any():
        print(f"smooth candidates ({int(smooth.sum())}):")
        print(
            f"  ehss total     ms  {stats(A[smooth, 6] * 1e3)};  rhs {stats(A[smooth, 7], '.0f')}"
        )
        print(
            f"  ehss start-up  ms  {stats(A[smooth, 10] * 1e3)};  rhs {stats(A[smooth, 11], '.0f')}"
        )
        steady_w = np.maximum(A[smooth, 6] - A[smooth, 10], 0.0)
        steady_n = A[smooth, 7] - A[smooth, 11]
        print(f"  ehss steady    ms  {stats(steady_w * 1e3)};  rhs {stats(steady_n, '.0f')}")
        share = A[smooth, 10] / A[smooth, 6]
        print(f"  start-up share of the wall time: median {np.median(share):.0%}, "
              f"max {share.max():.0%}")  # fmt: skip
    if both.any():
        print(f"  CVODE rtol 1e-7 ms {stats(A[both, 2] * 1e3)};  rhs {stats(A[both, 3], '.0f')}")
        d = np.abs(A[both, 4] - A[both, 8]) / A[both, 8]
        print(f"  |Obj_cvode - Obj_ehss| / Obj_ehss: median {np.median(d):.1e}, max {d.max():.1e}"
              f"  (agreement, not an error: no reference at these points)")  # fmt: skip
        w = np.flatnonzero(both)[np.argmax(d)]
        print(f"  largest disagreement at ({A[w, 0]:.3f}, {A[w, 1]:.2e}): ehss {A[w, 7]:.0f} rhs,"
              f" CVODE {A[w, 3]:.0f} rhs")  # fmt: skip
        r = A[both, 2] / A[both, 6]
        print(f"  CVODE wall / ehss wall: median {np.median(r):.2f}, {r.min():.2f}-{r.max():.2f}")
    if (~smooth).any():
        print(f"chattering or failed candidates ({int((~smooth).sum())}):")
        for i in np.flatnonzero(~smooth):
            lam, gam = A[i, 0], A[i, 1]
            cv = f"{A[i, 2] * 1e3:.1f} ms, {A[i, 3]:.0f} rhs" + ("" if A[i, 5] else " (failed)")
            print(f"  ({lam:6.3f}, {gam:8.2e}): ehss {A[i, 6] * 1e3:.1f} ms, {A[i, 7]:.0f} rhs, "
                  f"status {A[i, 9]:.0f}; CVODE {cv}")  # fmt: skip
    H = np.array(hyb_rows, dtype=float)
    ok = smooth & (H[:, 3] == 0)
    if ok.any():
        d = np.abs(H[ok, 2] - A[ok, 8]) / A[ok, 8]
        r = H[ok, 0] / A[ok, 6]
        print(f"SDIRK after its {tuning.bdf_startup * 1e3:.0f} ms BDF start-up (the default) at "
              f"the candidates SDIRK from t = 0 completes ({int(ok.sum())}): ms "
              f"{stats(H[ok, 0] * 1e3)};  rhs {stats(H[ok, 1], '.0f')}")  # fmt: skip
        print(
            f"  wall / SDIRK from t = 0: median {np.median(r):.2f}, {r.min():.2f}-{r.max():.2f};"
            f" |Obj - Obj_sdirk| / Obj_sdirk: median {np.median(d):.1e}, max {d.max():.1e}; "
            f"mean over all {len(G)}: {H[:, 0].mean() * 1e3:.2f} ms, {H[:, 1].mean():.0f} rhs"
        )
    B = np.array(bdf_rows, dtype=float)
    ok = smooth & (B[:, 3] == 0)
    if ok.any():
        d = np.abs(B[ok, 2] - A[ok, 8]) / A[ok, 8]
        print(f"BDF ({tuning_bdf.method}) at the candidates SDIRK completes ({int(ok.sum())}): "
              f"ms {stats(B[ok, 0] * 1e3)};  rhs {stats(B[ok, 1], '.0f')}")  # fmt: skip
        r = B[ok, 0] / A[ok, 6]
        print(f"  BDF wall / SDIRK wall: median {np.median(r):.2f}, {r.min():.2f}-{r.max():.2f};"
              f" |Obj_bdf - Obj_sdirk| / Obj_sdirk: median {np.median(d):.1e}, "
              f"max {d.max():.1e}")  # fmt: skip
    print(
        "  BDF status per candidate where SDIRK's is not 0: "
        + ", ".join(
            f"{A[i, 0]:.3f}: sdirk {A[i, 9]:.0f} / bdf {B[i, 3]:.0f}"
            for i in np.flatnonzero(~smooth)
        )
    )
    print(f"mean over all {len(G)} candidates (what a tuning run pays): ehss "
          f"{A[:, 6].mean() * 1e3:.2f} ms, {A[:, 7].mean():.0f} rhs; CVODE "
          f"{A[:, 2].mean() * 1e3:.2f} ms, {A[:, 3].mean():.0f} rhs")  # fmt: skip
    print(f"peak RSS {peak_rss_mib():.0f} MiB")

    # -- 3. the batch path -----------------------------------------------------------------
    if not args.skip_batch:
        for title, c, integ in (
            ("default settings", ctrl, default),
            (f"tuning step budget {TUNING_MAX_STEPS}", ctrl, tuning),
            (
                f"tuning budget + step-rate check {TUNING_MAX_STEP_RATE:g}/s (the experiments' "
                f"budget and recogniser; the Integrator's h_max and start-up)",
                ctrl,
                dataclasses.replace(tuning, max_step_rate=TUNING_MAX_STEP_RATE),
            ),
            ("Table 2's tuning integrator (registry)", ctrl, table2_integ),
            ("g_bound='smooth' (chattering fix)", ctrl.replace(g_bound="smooth"), default),
        ):
            b = simulate_batch(plant, c, ref, G, integrator=integ)
            per = b.wall_time / len(G)
            steps = b.metrics[:, 10]
            print(
                f"\n3. batch, {title}: {len(G)} candidates in {b.wall_time:.3f} s on all cores "
                f"= {per * 1e3:.2f} ms per candidate; {int(b.success.sum())} succeeded; steps "
                f"median {np.median(steps):.0f}, max {steps.max():.0f}"
            )
            for i in np.argsort(b.metrics[:, 12])[-3:]:
                print(
                    f"  costliest: lambda {G[i, 0]:.3f}, gamma_a {G[i, 1]:.2e}: "
                    f"{b.metrics[i, 10]:.0f} steps, {b.metrics[i, 12]:.0f} rhs, "
                    f"TV(u) {b.metrics[i, 8]:.2f}, status {b.status[i]}"
                )
        print(f"peak RSS {peak_rss_mib():.0f} MiB")
    if args.memory_rows:
        # 4. memory: a large batch keeps no per-step state (grid=False), so its peak RSS is
        # the imports plus n_rows x N_METRICS floats, whatever the number of steps.
        n = args.memory_rows
        Gm = np.column_stack([rng.uniform(13, 16, n), 10 ** rng.uniform(-10, -7, n)])
        before = peak_rss_mib()
        cm = AdaptiveBackstepping(variant="certainty-equivalence")
        b = simulate_batch(plant, cm, ref, Gm, integrator=tuning_bdf)
        print(
            f"\n4. memory: batch of {n} rows (certainty-equivalence, {b.metrics[:, 10].sum():.0f}"
            f" steps in all) in {b.wall_time:.1f} s = {b.wall_time / n * 1e3:.2f} ms per row "
            f"on all cores; peak RSS {before:.0f} MiB before, {peak_rss_mib():.0f} MiB after"
        )
    if not args.skip_batch:
        # Table 2's tuning integrator, one run per candidate on one core: what ABC pays
        rows, runs = [], []
        for lam, gam in G:
            res = simulate(plant, ctrl.with_gains([lam, gam]), ref, integrator=table2_integ)
            rows.append((res.stats["wall_time_s"], res.stats["rhs_evaluations"], res.status))
            runs.append(res)
        R = np.array(rows, dtype=float)
        ok = R[:, 2] == 0
        at16 = ok & (G[:, 0] == 16.0)
        print(
            f"\n3. Table 2's tuning integrator (h_max {table2_integ.h_max:g} s, BDF start-up "
            f"{table2_integ.bdf_startup:g} s, atol_scale {list(table2_integ.atol_scale)}), one "
            f"run per candidate, kernel time: {int(ok.sum())} of {len(G)} complete, ms "
            f"{stats(R[ok, 0] * 1e3)};  rhs {stats(R[ok, 1], '.0f')}; at lambda = 16: "
            f"{R[at16, 0].mean() * 1e3:.2f} ms"
        )
        # its accuracy: against SDIRK at rtol 1e-9 with the same start-up and the
        # Integrator's atol, h_max 0.05 s; a reference that chatters (the Hopf boundary,
        # lambda ~12.4-13.2, where the tolerance decides the branch) or fails is left out
        refi = dataclasses.replace(default, method="sdirk", rtol=1e-9, h_max=0.05,
                                   bdf_startup=table2_integ.bdf_startup,
                                   max_steps=200_000)  # fmt: skip
        errs, left = [], []
        for i in np.flatnonzero(ok):
            a = runs[i]
            r = simulate(plant, ctrl.with_gains(list(G[i])), ref, integrator=refi)
            if r.status != 0 or r.metrics["total_variation_u"] > 2 * a.metrics["total_variation_u"]:
                left.append(f"({G[i, 0]:.3f}, {G[i, 1]:.2e})")
                continue
            errs.append(abs(a.objective - r.objective) / r.objective)
        errs = np.array(errs)
        print(
            f"  Obj against SDIRK at rtol 1e-9 (same start-up): {len(errs)} rows, median "
            f"{np.median(errs):.1e}, max {errs.max():.1e}, {int((errs > 1e-6).sum())} above "
            f"1e-6; left out (the reference chatters or fails): {', '.join(left) or 'none'}"
        )
    if args.table2_runs:
        table2_wall(args.table2_runs)
    if not args.skip_chatter:
        c = ctrl.with_gains([12.0, 1e-10])
        for rtol in (1e-6, 1e-7):
            t0 = time.perf_counter()
            res = simulate(plant, c, ref, integrator=Integrator(rtol=rtol))
            print(
                f"\nchattering candidate lambda = 12, rtol {rtol:g}: Obj {res.objective:.6f} "
                f"(spec RK4 reference 0.25154), TV(u) {res.metrics['total_variation_u']:.1f}, "
                f"{res.stats['steps']} steps, {time.perf_counter() - t0:.2f} s"
            )
        print(f"peak RSS {peak_rss_mib():.0f} MiB")


if __name__ == "__main__":
    main()
