"""The spool-dynamics experiment's measures: the oscillation of a signal and the bandwidth
where a controller loses its nominal performance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ehss.experiments.kinds.spool_dynamics import (
    LOSS_FACTOR,
    hydraulic_natural_frequency_hz,
    limit_cycle,
    threshold,
)
from ehss.plant import PAPER


def test_limit_cycle_measures_amplitude_and_frequency_of_the_late_window():
    t = np.arange(0.0, 20.0, 2e-4)
    y = 0.5 + np.where(t > 12.0, 3e-3 * np.sin(2 * math.pi * 137.0 * t), 0.2 * np.exp(-t))
    amp, freq = limit_cycle(t, y, 20.0)
    assert amp == pytest.approx(3e-3, rel=1e-3)
    assert freq == pytest.approx(137.0, abs=1.0 / 5.0)  # the window's frequency resolution
    assert limit_cycle(t, np.full_like(t, 2.0), 20.0) == (0.0, 0.0)


def _rows(objs):
    return [{"bandwidth_hz": bw, "success": math.isfinite(o), "objective": o}
            for bw, o in objs]  # fmt: skip


def test_threshold_is_the_first_loss_from_the_top():
    rows = _rows([(1e4, 1.0), (1e3, 1.5), (100.0, 2.5), (10.0, 1.0)])
    assert threshold(1.0, rows) == {"loses_at_hz": 100.0, "keeps_down_to_hz": 1e3}
    assert threshold(1.0, _rows([(1e4, math.inf), (1e3, 1.0)])) == {
        "loses_at_hz": 1e4, "keeps_down_to_hz": None}  # fmt: skip
    assert threshold(1.0, _rows([(1e4, LOSS_FACTOR), (10.0, 1.9)])) == {
        "loses_at_hz": None, "keeps_down_to_hz": 10.0}  # fmt: skip


def test_the_paper_plants_hydraulic_natural_frequency():
    # sqrt(4 B S^2 / (V_t m)) with Table 1: 531.84 rad/s (docs/interpretations.md, section 1)
    assert 2 * math.pi * hydraulic_natural_frequency_hz(PAPER) == pytest.approx(531.84, rel=1e-5)
