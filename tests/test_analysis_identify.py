"""Identification: the open-loop model run, bad records named, and recovery of the
synthetic truth of examples/identification_record.csv within the reported intervals."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ehss.analysis.identify import (
    apply_parameters,
    check_record,
    identify,
    load_record,
    parse_bounds,
    simulate_open_loop,
    write_identification,
)
from ehss.plant import Disturbance, plant_from_name

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
RECORD = EXAMPLES / "identification_record.csv"
META = json.loads(RECORD.with_suffix(".json").read_text())
BASE = plant_from_name("vibrator-ground", disturbance=Disturbance.zero())


def _reject(name):
    raise ValueError(f"non-strict JSON constant {name}")


def test_rk4_open_loop_matches_radau_on_held_current():
    rec = load_record(RECORD)
    plant = apply_parameters(BASE, META["truth"])
    n = 90  # 50 ms rest + 40 ms of excitation keeps the Radau reference short
    ref = simulate_open_loop(plant, rec.t[:n], rec.u[:n], (0, 0, 0), method="radau")
    X = simulate_open_loop(plant, rec.t[:n], rec.u[:n], (0, 0, 0))
    assert np.abs(ref[:, 0]).max() > 1e-4  # the rod does move
    assert np.abs(X[:, 0] - ref[:, 0]).max() < 1e-3 * META["noise_std"]["x_m"]
    assert np.abs(X[:, 2] - ref[:, 2]).max() < 1e-2 * META["noise_std"]["p_Pa"]
    # RK4 is fourth order: doubling the substeps cuts the error ~16x
    e1 = np.abs(simulate_open_loop(plant, rec.t[:n], rec.u[:n], (0, 0, 0), substeps=2)
                - ref)[:, 2].max()  # fmt: skip
    e2 = np.abs(simulate_open_loop(plant, rec.t[:n], rec.u[:n], (0, 0, 0), substeps=4)
                - ref)[:, 2].max()  # fmt: skip
    assert 10 < e1 / e2 < 22


def test_fit_recovers_truth_within_reported_intervals(tmp_path):
    rec = load_record(RECORD)
    names = list(META["truth"])
    res = identify(rec, names, plant=BASE, n_sources=6, max_cycles=4, rng=1)
    assert res.success, res.message
    for i, name in enumerate(names):
        truth = META["truth"][name]
        assert res.ci_low[i] <= truth <= res.ci_high[i], (name, res.values[i], res.std[i])
        assert res.std[i] < 0.02 * truth  # informative record: intervals of a few % at most
        assert abs(res.values[i] - res.base[i]) > 5 * res.std[i]  # it moved off Table 1
    # residuals at the noise level of the record
    for ch, sigma in META["noise_std"].items():
        assert res.residual_rms[ch] == pytest.approx(sigma, rel=0.1)
    assert res.residual_variance == pytest.approx(1.0, rel=0.1)
    summary = write_identification(res, tmp_path)
    data = json.loads((tmp_path / "fit.json").read_text(), parse_constant=_reject)
    assert data == summary
    assert set(data["parameters"]) == set(names)
    head = (tmp_path / "fit.csv").read_text().splitlines()[0]
    assert head == "t_s,x_m_measured,p_Pa_measured,x_m_simulated,p_Pa_simulated"
    assert (tmp_path / "fit.png").read_bytes()[:4] == b"\x89PNG"


def test_fit_is_deterministic_under_a_seed():
    rec = load_record(RECORD)
    a = identify(rec, ["bulk_modulus"], plant=BASE, n_sources=4, max_cycles=2, rng=3)
    b = identify(rec, ["bulk_modulus"], plant=BASE, n_sources=4, max_cycles=2, rng=3)
    assert a.values.tolist() == b.values.tolist() and a.abc_nfev == b.abc_nfev


def _cols(n=20):
    t = np.arange(n) * 1e-3
    return {"t_s": t, "u_A": np.zeros(n), "x_m": np.zeros(n), "p_Pa": np.zeros(n)}


@pytest.mark.parametrize(
    "change, pattern",
    [
        (lambda c: c.pop("u_A"), r"missing column\(s\) \['u_A'\]"),
        (lambda c: c["x_m"].__setitem__(7, math.nan), r"row 8 \(line 9\): column x_m is not"),
        (lambda c: c["t_s"].__setitem__(5, 0.0), r"row 6 \(line 7\): column t_s must increase"),
        (lambda c: c["x_m"].__setitem__(3, 250.0), r"row 4 .*column x_m = 250.0 exceeds 10 m"),
        (lambda c: c["u_A"].__setitem__(2, 5e3), r"row 3 .*column u_A = 5000.0 exceeds 1000 A"),
        (lambda c: c["p_Pa"].__setitem__(9, 3e9), r"row 10 .*column p_Pa .* exceeds 1e\+09 Pa"),
    ],
)
def test_bad_records_are_named(change, pattern):
    cols = _cols()
    change(cols)
    with pytest.raises(ValueError, match=pattern):
        check_record(cols)


def test_bad_record_files(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        load_record(tmp_path / "nope.csv")
    f = tmp_path / "r.csv"
    f.write_text("t_s,u_A,x_m\n" + "".join(f"{i * 1e-3},0,0\n" for i in range(12)) + "x,0,0\n")
    with pytest.raises(ValueError, match=r"row 13 \(line 14\): column t_s is not a number"):
        load_record(f)
    f.write_text("t_s,u_A,x_m\n0,0,0\n0.001,0\n")
    with pytest.raises(ValueError, match=r"row 2 \(line 3\): expected 3 fields"):
        load_record(f)
    f.write_text("t_s,u_A,x_m\n" + "".join(f"{i * 1e-3},0,0\n" for i in range(5)))
    with pytest.raises(ValueError, match="at least 10 rows"):
        load_record(f)


def test_bad_fit_arguments():
    rec = load_record(RECORD)
    with pytest.raises(ValueError, match="unknown parameter 'bulk'"):
        identify(rec, ["bulk"], plant=BASE)
    with pytest.raises(ValueError, match="is 0 in the base plant"):
        identify(rec, ["theta3"], plant=plant_from_name("nominal"))
    assert parse_bounds(["mass=50:90"], ["mass"]) == {"mass": (50.0, 90.0)}
    with pytest.raises(ValueError, match="not among --params"):
        parse_bounds(["mass=50:90"], ["damping"])
    with pytest.raises(ValueError, match="NAME=LO:HI"):
        parse_bounds(["mass=50"], ["mass"])
