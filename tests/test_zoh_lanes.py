"""The zero-order hold's batch: rows in lockstep with a shared sensor-noise table
(kernels/fixed.py, docs/tuning.md "The digital loop's cost").

Every row of a batch must be the run it would be alone, bit for bit: the lockstep loop and
the table change how the work is scheduled, never what is computed.
"""

from __future__ import annotations

import dataclasses

import numba as nb
import numpy as np
import pytest

from ehss import kernels as K
from ehss import simulate as S
from ehss.controllers import AdaptiveBackstepping, SlidingMode
from ehss.controllers.pid import PID
from ehss.objective import METRICS, Objective
from ehss.plant import Disturbance, Sensors, Spool, hash_normal, plant_from_name
from ehss.references import step
from ehss.simulate import simulate, simulate_batch

NOISY = Sensors(position_noise=1e-6, velocity_noise=1e-3, pressure_noise=3e4,
                acceleration_noise=0.1, position_resolution=1e-6, seed=7)  # fmt: skip
BASE = plant_from_name("vibrator-ground", disturbance=Disturbance(offset=0.1))
OBJ = Objective(t_final=0.5)
STEP = step(0.2)


def _scenarios(plant, masses=(56.0, 63.0, 70.0, 77.0, 84.0)):
    return [plant.replace(params=dataclasses.replace(plant.params, mass=m)) for m in masses]


def _metrics(res):
    return np.array([res.metrics[name] for name, _, _ in METRICS])


def _assert_rows_are_single_runs(plants, ctrl, gains, caps=None):
    b = simulate_batch(plants[0], ctrl, STEP, gains, plants=plants, objective=OBJ,
                       grid=True, caps=caps)  # fmt: skip
    n_p = len(plants)
    for r in range(b.metrics.shape[0]):
        g, p = divmod(r, n_p)
        single = ctrl.with_gains(gains[g])
        cap = np.inf if caps is None else caps[r]
        one = simulate(plants[p], single, STEP, objective=OBJ)
        if cap < np.inf:  # the same cap on the single run: through a batch of one row
            one_b = simulate_batch(plants[p], single, STEP, [gains[g]], objective=OBJ,
                                   caps=[cap])  # fmt: skip
            np.testing.assert_array_equal(b.metrics[r], one_b.metrics[0])
            continue
        np.testing.assert_array_equal(b.metrics[r], _metrics(one))
        ok = np.isfinite(b.x_grid[r])
        np.testing.assert_array_equal(b.x_grid[r][ok], one.x[: ok.sum(), 0])
        np.testing.assert_array_equal(b.u_grid[r][ok], one.u[: ok.sum()])
    return b


def test_noisy_rows_in_lockstep_are_their_single_runs_bit_for_bit():
    """7 gains x 5 scenarios = 35 rows (not a multiple of LANES): successes, pressure-limit
    failures and rows that end at different samples share lockstep chunks."""
    ce = AdaptiveBackstepping(variant="certainty-equivalence", sample_period=1e-4)
    gains = np.array([[9.0, 1e-10], [10.5, 1e-9], [11.04, 1e-10], [12.5, 1e-8], [13.5585, 1e-10],
                      [15.0, 1e-7], [16.0, 1e-8]])  # fmt: skip
    b = _assert_rows_are_single_runs(_scenarios(BASE.replace(sensors=NOISY)), ce, gains)
    assert 35 % K.LANES != 0
    assert (7, 5001) in S._noise_tables  # the rows read the shared table (seed 7, 5001 samples)
    status = set(b.status.tolist())
    assert int(K.Status.OK) in status and int(K.Status.PRESSURE) in status


def test_capped_rows_stop_at_their_own_cap():
    """Caps differ per row inside a chunk: each row is abandoned where it would be alone."""
    ce = AdaptiveBackstepping(variant="certainty-equivalence", sample_period=1e-4)
    gains = np.array([[9.0, 1e-10], [11.0, 1e-9]])
    plants = _scenarios(BASE.replace(sensors=NOISY), masses=(60.0, 70.0, 80.0))
    caps = np.array([np.inf, 0.05, 0.2, 0.1, np.inf, 0.02])
    b = _assert_rows_are_single_runs(plants, ce, gains, caps=caps)
    assert (b.status == int(K.Status.ABANDONED)).sum() >= 2


def test_delay_spool_tail_and_substeps_in_lockstep():
    """The one-sample delay (HELD per row), a plant tail (the spool's two states) and two
    RK4 substeps per period."""
    plant = BASE.replace(sensors=dataclasses.replace(NOISY, delay=True, seed=3),
                         spool=Spool(bandwidth_hz=300.0, damping=0.7))  # fmt: skip
    smc = SlidingMode(sample_period=1e-4)
    gains = np.array([[40.0, 50.0], [60.0, 50.0], [80.0, 30.0]])
    b = simulate_batch(plant, smc, STEP, gains, plants=_scenarios(plant, (60.0, 80.0)),
                       objective=OBJ, integrator=S.Integrator(zoh_substeps=2))  # fmt: skip
    for r in range(6):
        g, p = divmod(r, 2)
        one = simulate(_scenarios(plant, (60.0, 80.0))[p], smc.with_gains(gains[g]), STEP,
                       objective=OBJ, integrator=S.Integrator(zoh_substeps=2))  # fmt: skip
        np.testing.assert_array_equal(b.metrics[r], _metrics(one))


def test_noise_table_holds_the_counter_based_draws():
    tab = K.noise_table(7, 1000)
    assert tab.shape == (1000, 4)
    for k in (0, 1, 17, 999):
        for c in range(4):
            assert tab[k, c] == hash_normal(7, k, c)
    # standard normals: mean and spread of 4000 draws
    assert abs(tab.mean()) < 0.06 and abs(tab.std() - 1.0) < 0.04


def test_table_shorter_than_the_run_and_mixed_seeds_give_the_same_rows(monkeypatch):
    """Draws past the table's end are computed; rows with different seeds get no table."""
    gains = np.array([[0.1, 0.05, 1e-4, 0.01]])  # kp, ki, kd, tau_d
    pid = PID(sample_period=1e-4).with_gains(gains[0])
    plant = BASE.replace(sensors=NOISY)
    full = simulate_batch(plant, pid, STEP, gains, plants=_scenarios(plant), objective=OBJ)
    monkeypatch.setattr(S, "NOISE_TABLE_ROWS", 1234)
    monkeypatch.setattr(S, "_noise_tables", {})
    short = simulate_batch(plant, pid, STEP, gains, plants=_scenarios(plant), objective=OBJ)
    np.testing.assert_array_equal(full.metrics, short.metrics)
    mixed = [p.replace(sensors=dataclasses.replace(NOISY, seed=s))
             for p, s in zip(_scenarios(plant), (7, 8, 7, 9, 7), strict=True)]  # fmt: skip
    settings = K.run_settings(S.Integrator(), OBJ, method=K.METHOD_FIXED, dt=1e-4, hold=True)
    PP = np.stack([p.kernel_vector() for p in mixed])
    assert S._noise_table(PP, settings).shape == (0, 4) and settings[K.S_NSEED] == -1
    b = simulate_batch(plant, pid, STEP, gains, plants=mixed, objective=OBJ)
    for r, p in enumerate(mixed):
        np.testing.assert_array_equal(b.metrics[r], _metrics(simulate(p, pid, STEP,
                                                                      objective=OBJ)))


@pytest.mark.parametrize("threads", [1, 2])
def test_serial_equals_parallel(threads):
    ce = AdaptiveBackstepping(variant="certainty-equivalence", sample_period=1e-4)
    gains = np.array([[9.0, 1e-10], [11.0, 1e-9], [13.0, 1e-8]])
    plants = _scenarios(BASE.replace(sensors=NOISY))
    ref = simulate_batch(plants[0], ce, STEP, gains, plants=plants, objective=OBJ)
    before = nb.get_num_threads()
    nb.set_num_threads(min(threads, nb.config.NUMBA_NUM_THREADS))
    try:
        b = simulate_batch(plants[0], ce, STEP, gains, plants=plants, objective=OBJ)
    finally:
        nb.set_num_threads(before)
    np.testing.assert_array_equal(ref.metrics, b.metrics)


def test_single_run_reads_the_table_or_draws_the_same(monkeypatch):
    """`simulate` of a noisy digital loop: from the shared table, or drawing every sample
    (a table of one row), the same run."""
    ce = AdaptiveBackstepping(variant="certainty-equivalence", sample_period=1e-4)
    plant = BASE.replace(sensors=NOISY)
    table = simulate(plant, ce, STEP, objective=OBJ)
    monkeypatch.setattr(S, "NOISE_TABLE_ROWS", 1)
    monkeypatch.setattr(S, "_noise_tables", {})
    drawn = simulate(plant, ce, STEP, objective=OBJ)
    assert list(S._noise_tables) == [(7, 1)]
    np.testing.assert_array_equal(_metrics(table), _metrics(drawn))
    np.testing.assert_array_equal(table.x, drawn.x)
    np.testing.assert_array_equal(table.u, drawn.u)
