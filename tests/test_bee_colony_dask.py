"""Dask back-end of ehss.optimize.bee_colony: bit-for-bit equal to serial evaluation."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from ehss.optimize import DaskMap, bee_colony

distributed = pytest.importorskip("distributed")

BOX = [(-5.12, 5.12)] * 4


def rastrigin(x):
    return float(10.0 * x.size + np.sum(x * x - 10.0 * np.cos(2.0 * np.pi * x)))


def sometimes_fails(x):
    if x[0] < -4.0:
        raise RuntimeError("diverged")
    return rastrigin(x)


@pytest.fixture(scope="module", params=[False, True], ids=["threads", "processes"])
def client(request):
    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=request.param,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as cluster,
        distributed.Client(cluster) as c,
    ):
        c.wait_for_workers(2)
        yield c


def test_dask_equals_serial_bit_for_bit(client):
    kw = dict(n_sources=7, limit=5, max_cycles=10, rng=31, updating="deferred")
    serial = bee_colony(rastrigin, BOX, **kw)
    dask = bee_colony(rastrigin, BOX, workers=client, **kw)
    for name in ("x", "population", "population_energies", "trials", "history_evals"):
        np.testing.assert_array_equal(getattr(serial, name), getattr(dask, name))
    assert serial.fun == dask.fun and serial.nfev == dask.nfev and serial.scouts == dask.scouts


def test_dask_by_scheduler_address_and_failures(client):
    kw = dict(n_sources=5, max_cycles=6, rng=2, updating="deferred")
    with pytest.warns(RuntimeWarning, match="diverged"):
        a = bee_colony(sometimes_fails, BOX, workers=client.scheduler.address, **kw)
    with pytest.warns(RuntimeWarning, match="diverged"):
        b = bee_colony(sometimes_fails, BOX, **kw)
    assert a.n_failed == b.n_failed > 0
    np.testing.assert_array_equal(a.history_evals, b.history_evals)


def test_one_chunk_per_worker(client):
    dm = DaskMap(client)
    assert dm.n_workers == 2
    out = dm(lambda x: float(x.sum()), [np.full(3, i, float) for i in range(9)])
    assert out == [3.0 * i for i in range(9)]
