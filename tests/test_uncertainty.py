"""ehss.uncertainty: spaces, distributions, samplers, scenario sets, statistics, sensitivity."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from ehss import uncertainty as unc
from ehss.plant import Plant, plant_from_name

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "uncertainty.toml"

WIDTHS = {
    "params.mass": 0.2,
    "params.bulk_modulus": 0.2,
    "params.supply_pressure": 0.2,
    "load.theta[0]": 0.2,
    "params.leakage": 0.2,
}


@pytest.fixture(scope="module")
def plant() -> Plant:
    return plant_from_name("vibrator-ground")


@pytest.fixture(scope="module")
def space(plant) -> unc.ParameterSpace:
    return unc.ParameterSpace.relative(plant, WIDTHS)


def _reject(name):
    raise AssertionError(f"non-strict JSON constant {name}")


# ------------------------------------------------------------------------------- paths


def test_paths_cover_params_load_disturbance(plant):
    paths = unc.valid_paths(plant)
    for p in ("params.mass", "params.bulk_modulus", "params.leakage_gain",
              "params.spring_uncertainty", "load.theta[3]", "load.friction_amplitude",
              "disturbance.offset", "x0[2]"):  # fmt: skip
        assert p in paths
    assert "load.name" not in paths  # strings are not uncertain parameters
    assert unc.unit_of(plant, "params.bulk_modulus") == "Pa"
    assert unc.get_value(plant, "load.theta[1]") == 52500.0


def test_apply_changes_exactly_the_named_fields(plant):
    p2 = unc.apply(plant, {"params.mass": 84.0, "load.theta[1]": 1.0, "disturbance.offset": 0.0})
    assert p2.params.mass == 84.0 and p2.load.theta == (12500.0, 1.0, 100.0, 1e-10)
    assert p2.disturbance.offset == 0.0
    # every other field untouched
    v0, v2 = plant.to_vector(), p2.to_vector()
    from ehss.plant import P_D0, P_M, P_THETA

    changed = np.where(v0 != v2)[0].tolist()
    assert changed == sorted([P_M, P_THETA + 1, P_D0])
    assert plant.params.mass == 70.0  # the original is not mutated (frozen)


def test_apply_validates_coupled_fields_together(plant):
    # Raising P_r above the nominal P_s is valid only together with a higher P_s: one replace.
    p2 = unc.apply(plant, {"params.return_pressure": 320e5, "params.supply_pressure": 400e5})
    assert p2.params.pressure_difference == 80e5
    with pytest.raises(ValueError, match=r"params.return_pressure = 32000000.0 \[Pa\]"):
        unc.apply(plant, {"params.return_pressure": 320e5})


def test_zero_width_gives_the_nominal_plant_exactly(plant, space):
    s = unc.sample(space, "lhs", 16, seed=3)
    nominal = s.nominal()
    assert len(nominal) == 1 and nominal.sampler == "nominal"
    p0 = nominal.plant(plant, 0)
    assert p0 == plant
    assert np.array_equal(p0.to_vector(), plant.to_vector())
    # zero relative width on every path: every scenario is the nominal plant, bit for bit
    zero = unc.ParameterSpace.relative(plant, dict.fromkeys(WIDTHS, 0.0))
    for sampler in ("mc", "lhs", "sobol"):
        for p in unc.sample(zero, sampler, 8, seed=1).plants(plant):
            assert p == plant
            assert p.to_vector().tobytes() == plant.to_vector().tobytes()


# ------------------------------------------------------------------------ distributions


U = np.random.default_rng(7).random(2000)


def test_uniform_ppf_matches_scipy():
    d = unc.Uniform(2.0, 5.0)
    np.testing.assert_allclose(d.ppf(U), sps.uniform(loc=2.0, scale=3.0).ppf(U), rtol=1e-15)
    assert d.support == (2.0, 5.0)
    r = unc.Uniform.relative(-10.0, 0.2)
    assert (r.low, r.high) == (-12.0, -8.0)


@pytest.mark.parametrize(
    "mean,std,low,high", [(1.0, 0.5, 0.2, 1.9), (0.0, 1.0, 2.0, 6.0), (0.0, 1.0, -7.0, -3.0)]
)
def test_truncated_normal_ppf_matches_scipy(mean, std, low, high):
    d = unc.TruncatedNormal(mean, std, low, high)
    a, b = (low - mean) / std, (high - mean) / std
    ref = sps.truncnorm(a, b, loc=mean, scale=std).ppf(U)
    np.testing.assert_allclose(d.ppf(U), ref, rtol=1e-9, atol=1e-12)
    assert d.support == (low, high)


def test_log_uniform_ppf_matches_scipy():
    d = unc.LogUniform(1e-13, 1e-11)
    np.testing.assert_allclose(d.ppf(U), sps.loguniform(1e-13, 1e-11).ppf(U), rtol=1e-12)
    assert d.support == (1e-13, 1e-11)


def test_discrete_ppf_matches_scipy():
    d = unc.Discrete((3.0, 1.0, 2.0), (0.2, 0.5, 0.3))
    assert d.values == (1.0, 2.0, 3.0)  # sorted, weights along
    ref = sps.rv_discrete(values=([1, 2, 3], [0.5, 0.3, 0.2])).ppf(U)
    np.testing.assert_array_equal(d.ppf(U), ref)
    assert d.support == (1.0, 3.0)


# ----------------------------------------------------------------------------- samplers


@pytest.mark.parametrize("sampler", ["mc", "lhs", "sobol", "saltelli"])
def test_same_seed_same_scenarios(space, sampler):
    a = unc.sample(space, sampler, 16, seed=11)
    b = unc.sample(space, sampler, 16, seed=11)
    c = unc.sample(space, sampler, 16, seed=12)
    assert a == b and np.array_equal(a.values, b.values)
    assert not np.array_equal(a.values, c.values)
    lo = np.array([p.distribution.support[0] for p in space.parameters])
    hi = np.array([p.distribution.support[1] for p in space.parameters])
    assert ((a.values >= lo) & (a.values <= hi)).all()


def test_mc_is_numpy_generator(space):
    s = unc.sample(space, "mc", 10, seed=5)
    u = np.random.default_rng(5).random((10, len(space)))
    np.testing.assert_array_equal(s.values, space.ppf(u))


def _strata(space, values, n):
    out = []
    for j, p in enumerate(space.parameters):
        lo, hi = p.distribution.support
        out.append(np.sort(np.floor((values[:, j] - lo) / (hi - lo) * n).astype(int)))
    return out


def test_lhs_stratification(space):
    n = 50
    s = unc.sample(space, "lhs", n, seed=2)
    for strata in _strata(space, s.values, n):
        np.testing.assert_array_equal(strata, np.arange(n))  # one point in each of N strata


def test_sobol_balance(space):
    n = 64  # scrambled Sobol' points of 2^m rows: one point per 1/n stratum in each dimension
    s = unc.sample(space, "sobol", n, seed=4)
    for strata in _strata(space, s.values, n):
        np.testing.assert_array_equal(strata, np.arange(n))


def test_saltelli_rows(space):
    s = unc.sample(space, "saltelli", 8, seed=1)
    assert s.values.shape == (8 * (len(space) + 2), len(space))


def test_corners(space):
    k = len(space)
    s = unc.sample(space, "corners")
    assert s.values.shape == (2**k, k) and len(set(s.labels)) == 2**k
    lo = [p.distribution.support[0] for p in space.parameters]
    hi = [p.distribution.support[1] for p in space.parameters]
    assert all(((row == lo) | (row == hi)).all() for row in s.values)
    named = unc.sample(space, "corners", corners=["all-low", "all-high", {"params.mass": "high"}])
    np.testing.assert_array_equal(named.values[0], lo)
    np.testing.assert_array_equal(named.values[1], hi)
    row = named.values[2]
    assert row[0] == hi[0] and np.array_equal(row[1:], space.nominal[1:])


# -------------------------------------------------------------------------- bad inputs


@pytest.mark.parametrize(
    "paths,match",
    [
        ({"params.mas": 0.2}, r"parameter 'params.mas'; did you mean 'params.mass'"),
        ({"mass": 0.2}, r"'mass'; did you mean 'params.mass'"),
        ({"load.theta[7]": 0.2}, r"unknown uncertain parameter 'load.theta\[7\]'"),
        ({"params..mass": 0.2}, r"malformed"),
        ({"params.mass": 1.0}, r"params.mass \[kg\] is a positive quantity: .*100 %"),
        ({"params.bulk_modulus": 1.5}, r"params.bulk_modulus \[Pa\] is a positive quantity"),
        ({"params.mass": -0.1}, r"params.mass: relative width must be a finite fraction >= 0"),
        ({"disturbance.amplitude": 0.2}, r"disturbance.amplitude \[m/s\] has nominal 0"),
        ({"params.leakage": 1.5}, r"params.leakage \[m\^3 s\^-1 Pa\^-1\] must stay >= 0.*-2.09"),
    ],
)
def test_bad_relative_spaces_are_named(plant, paths, match):
    with pytest.raises(ValueError, match=match):
        unc.ParameterSpace.relative(plant, paths)


@pytest.mark.parametrize(
    "dists,match",
    [
        ({"params.mass": unc.Uniform(-5.0, 80.0)}, r"params.mass \[kg\] must stay > 0.*-5.0"),
        ({"params.total_volume": unc.Uniform(0.0, 1e-3)}, r"params.total_volume \[m\^3\]"),
        ({"params.piston_area": unc.Uniform(-1.0, 1e-3)}, r"params.piston_area \[m\^2\]"),
        (
            {"params.supply_pressure": unc.Uniform(0.5e5, 3e7)},
            r"params.supply_pressure = 50000.0 \[Pa\] \(the low end.*supply_pressure must exceed",
        ),
        (
            {
                "params.supply_pressure": unc.Uniform(2e7, 3e7),
                "params.return_pressure": unc.Uniform(0.0, 2.5e7),
            },
            r"supply_pressure \[Pa\] must stay above params.return_pressure.*P_s = 2",
        ),  # fmt: skip
        ({"x0[2]": unc.Uniform(0.0, 4e7)}, r"x0\[2\] = 40000000.0 \[Pa\].*\|xi3\| < P_d"),
        ({"params.mass": 0.2}, r"params.mass: expected an ehss.uncertainty distribution"),
    ],
)
def test_bad_absolute_spaces_are_named(plant, dists, match):
    with pytest.raises(ValueError, match=match):
        unc.ParameterSpace.for_plant(plant, dists)


def test_a_parameter_the_dynamics_ignore_warns(plant):
    # params.spring / spring_uncertainty are the controller-side nominal split; the true
    # stiffness of the plant is load.theta, so sampling them would test nothing.
    with pytest.warns(UserWarning, match=r"params.spring_uncertainty does not reach the plant"):
        unc.ParameterSpace.relative(plant, {"params.spring_uncertainty": 0.2})


def test_bad_distributions_and_sampling_are_named(space):
    with pytest.raises(ValueError, match=r"low <= high, got \(2.0, 1.0\)"):
        unc.Uniform(2.0, 1.0)
    with pytest.raises(ValueError, match="LogUniform.low must be > 0"):
        unc.LogUniform(0.0, 1.0)
    with pytest.raises(ValueError, match="TruncatedNormal.std must be >= 0, got -1.0"):
        unc.TruncatedNormal(0.5, -1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="Discrete.weights must have one weight per value"):
        unc.Discrete((1.0, 2.0), (1.0,))
    with pytest.raises(ValueError, match=r"n \(number of scenarios\) must be .* >= 1, got 0"):
        unc.sample(space, "lhs", 0, seed=1)
    with pytest.raises(ValueError, match=r"sobol sampler needs n a power of 2.*100; use 64 or 128"):
        unc.sample(space, "sobol", 100, seed=1)
    with pytest.raises(ValueError, match="seed must be an integer >= 0 or None, got -1"):
        unc.sample(space, "mc", 4, seed=-1)
    with pytest.raises(ValueError, match="sampler must be one of"):
        unc.sample(space, "halton", 4, seed=1)
    with pytest.raises(ValueError, match=r"corners\[0\] must be one of"):
        unc.sample(space, "corners", corners=["all-middle"])
    with pytest.raises(ValueError, match=r"corners\[0\] names 'params.damping'"):
        unc.sample(space, "corners", corners=[{"params.damping": "low"}])


def test_seed_none_is_recorded(space):
    s = unc.sample(space, "lhs", 8, seed=None)
    assert isinstance(s.seed, int)
    assert unc.sample(space, "lhs", 8, seed=s.seed) == s


# ----------------------------------------------------------------------- scenario sets


def test_json_round_trip_strict(tmp_path, space):
    s = unc.sample(space, "lhs", 12, seed=9)
    obj = np.linspace(1.0, 2.0, 12)
    obj[3], obj[7] = np.inf, np.nan
    path = s.save(tmp_path / "scen.json", results={"bsc.objective": obj, "status": [0] * 12})
    d = json.loads(path.read_text(), parse_constant=_reject)
    assert d["results"]["bsc.objective"][3] is None and d["results"]["bsc.objective"][7] is None
    s2, results = unc.read_json(path)
    assert s2 == s
    assert np.array_equal(s2.values, s.values)  # floats exact through JSON
    r = results["bsc.objective"]
    assert np.isnan(r[3]) and np.isnan(r[7]) and r[0] == 1.0
    assert unc.summarize(r)["n_failed"] == 2  # failures survive the round trip as failures
    assert unc.ScenarioSet.load(path).fresh(10) == s.fresh(10)
    # corners and nominal sets too
    c = unc.sample(space, "corners", corners=["all-low", {"params.mass": "high"}])
    assert unc.ScenarioSet.load(c.save(tmp_path / "c.json")) == c
    nom = s.nominal()
    assert unc.ScenarioSet.load(nom.save(tmp_path / "n.json")) == nom


def test_json_rejects_non_strict(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "ehss.scenario-set/1", "values": [[NaN]]}')
    with pytest.raises(ValueError, match="non-standard JSON constant 'NaN'"):
        unc.read_json(bad)
    with pytest.raises(ValueError, match=r"missing.json: cannot read a scenario set"):
        unc.read_json(tmp_path / "missing.json")


def test_the_package_json_writer_and_reader_are_strict(tmp_path):
    """Every JSON file goes through ehss.io: non-finite -> null, numpy and dataclasses to
    plain values, and the reader refuses NaN and Infinity naming the file."""
    import dataclasses

    from ehss.io import OutputSet, read_json_strict, write_json_atomic

    @dataclasses.dataclass
    class Box:
        low: float
        high: float

    data = {"a": np.float64(np.inf), "b": np.arange(2), "c": (1, 2.5), "d": Box(0.0, 1.0)}
    path = write_json_atomic(tmp_path / "x.json", data, indent=None)
    text = '{"a": null, "b": [0, 1], "c": [1, 2.5], "d": {"low": 0.0, "high": 1.0}}\n'
    assert path.read_text() == text
    assert read_json_strict(path)["d"] == {"low": 0.0, "high": 1.0}
    with OutputSet(tmp_path / "set", last="summary.json") as files:
        files.write_json("summary.json", {"n": 1})
    assert read_json_strict(tmp_path / "set" / "summary.json") == {"n": 1}
    (tmp_path / "bad.json").write_text('{"x": Infinity}')
    with pytest.raises(ValueError, match=r"bad.json: non-standard JSON constant 'Infinity'"):
        read_json_strict(tmp_path / "bad.json")
    (tmp_path / "cut.json").write_text('{"x": ')
    with pytest.raises(ValueError, match=r"cut.json: not valid JSON"):
        read_json_strict(tmp_path / "cut.json")


def test_csv_has_header_and_units(tmp_path, space):
    s = unc.sample(space, "mc", 4, seed=1)
    path = s.to_csv(tmp_path / "s.csv", results={"obj": [1.0, math.inf, 2.0, 3.0]})
    lines = path.read_text().splitlines()
    assert lines[0].startswith("scenario,label,params.mass [kg],params.bulk_modulus [Pa],")
    assert lines[0].endswith(",obj") and len(lines) == 5
    data = np.genfromtxt(path, delimiter=",", skip_header=1)
    np.testing.assert_array_equal(data[:, 2 : 2 + len(space)], s.values)
    assert np.isnan(data[1, -1])  # a failed run is an empty cell


def test_fresh_is_out_of_sample(space):
    s = unc.sample(space, "lhs", 32, seed=1)
    f = s.fresh(2, n=64)
    assert len(f) == 64 and f.seed == 2 and f.sampler == "lhs" and f.names == s.names
    assert s.is_disjoint(f)
    assert not s.is_disjoint(s)
    with pytest.raises(ValueError, match="seed other than"):
        s.fresh(1)
    with pytest.raises(ValueError, match="no random draw"):
        unc.sample(space, "corners").fresh(3)


def test_common_random_numbers(plant, space):
    # the set is data: the same plants, in the same order, for any number of controllers
    s = unc.sample(space, "lhs", 6, seed=8)
    a, b = s.plants(plant), s.plants(plant)
    assert a == b
    assert [p.params.mass for p in a] == s.values[:, 0].tolist()


# --------------------------------------------------------------------------- statistics


KNOWN = np.array([3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0, 5.0, 3.0])


def test_summarize_against_numpy():
    s = unc.summarize(KNOWN)
    assert s["n"] == 10 and s["n_failed"] == 0 and s["failure_rate"] == 0.0
    assert s["mean"] == np.mean(KNOWN) and s["std"] == np.std(KNOWN)
    assert s["q05"] == np.quantile(KNOWN, 0.05) and s["q50"] == np.median(KNOWN)
    assert s["q95"] == np.quantile(KNOWN, 0.95)
    assert s["worst"] == 9.0 and s["worst_index"] == 5 and s["best"] == 1.0


def test_summarize_counts_failures_and_reasons():
    x = np.concatenate([KNOWN, [np.inf, np.nan, np.inf]])
    reasons = ["ok"] * 10 + ["pressure limit", "diverged", "pressure limit"]
    s = unc.summarize(x, reasons)
    assert s["n_failed"] == 3 and s["failure_rate"] == 3 / 13
    assert s["failure_reasons"] == {"pressure limit": 2, "diverged": 1}
    assert s["mean"] == np.mean(KNOWN) and s["q95"] == np.quantile(KNOWN, 0.95)
    assert s["worst"] == math.inf and s["worst_successful"] == 9.0
    assert s["worst_successful_index"] == 5
    allbad = unc.summarize([np.inf, np.inf])
    assert math.isnan(allbad["mean"]) and allbad["failure_rate"] == 1.0


def test_ecdf_against_scipy():
    x, p, n_failed = unc.ecdf(KNOWN)
    ref = sps.ecdf(KNOWN).cdf
    np.testing.assert_array_equal(np.unique(x), ref.quantiles)
    np.testing.assert_allclose(ref.evaluate(x), p[np.searchsorted(x, x, side="right") - 1])
    x2, p2, nf = unc.ecdf(np.concatenate([KNOWN, [np.inf, np.nan]]))
    assert nf == 2 and p2[-1] == 10 / 12


def test_cvar_against_numpy():
    x = np.sort(KNOWN)
    assert unc.cvar(KNOWN, 0.8) == pytest.approx(x[-2:].mean(), rel=1e-15)  # integer tail
    assert unc.cvar(KNOWN, 0.0) == pytest.approx(KNOWN.mean(), rel=1e-15)
    rng = np.random.default_rng(0)
    for alpha in (0.5, 0.73, 0.9, 0.95, 0.999):
        y = rng.lognormal(size=37)
        var = np.quantile(y, alpha, method="inverted_cdf")
        ref = var + np.maximum(y - var, 0).mean() / (1 - alpha)  # Rockafellar-Uryasev
        assert unc.cvar(y, alpha) == pytest.approx(ref, rel=1e-12)
    assert unc.cvar(np.append(KNOWN, np.inf), 0.5) == math.inf
    assert unc.cvar(np.append(KNOWN, [np.nan, np.inf]), 0.9) == math.inf
    with pytest.raises(ValueError, match=r"alpha must be a number in \[0, 1\), got 1.0"):
        unc.cvar(KNOWN, 1.0)


def test_aggregates_on_candidate_rows():
    rows = np.vstack([KNOWN, KNOWN * 2, np.append(KNOWN[:-1], np.inf)])
    mean = unc.Aggregate("mean")(rows)
    np.testing.assert_array_equal(mean[:2], rows[:2].mean(axis=1))
    assert mean[2] == math.inf
    np.testing.assert_array_equal(unc.Aggregate("worst")(rows), [9.0, 18.0, math.inf])
    mk = unc.Aggregate("mean+kstd", k=2.0)(rows)
    np.testing.assert_allclose(mk[:2], rows[:2].mean(1) + 2 * rows[:2].std(1), rtol=1e-15)
    assert mk[2] == math.inf
    cv = unc.Aggregate("cvar", alpha=0.8)(rows)
    np.testing.assert_allclose(cv[:2], np.sort(rows[:2], axis=1)[:, -2:].mean(1), rtol=1e-15)
    assert cv[2] == math.inf
    # axis: scenarios along axis 0
    np.testing.assert_array_equal(unc.Aggregate("worst")(rows.T, axis=0), [9.0, 18.0, math.inf])
    nom = unc.Aggregate("nominal")
    assert nom(np.array([[4.0], [np.nan]])).tolist() == [4.0, math.inf]
    assert nom(rows, nominal_index=1).tolist() == [1.0, 2.0, 1.0]
    with pytest.raises(ValueError, match="nominal run only"):
        nom(rows)
    with pytest.raises(ValueError, match="aggregate kind must be one of"):
        unc.Aggregate("median")


def test_nominal_aggregate_simulates_the_nominal_set(space):
    s = unc.sample(space, "lhs", 8, seed=1)
    assert unc.Aggregate("nominal").scenarios_for(s) == s.nominal()
    assert unc.Aggregate("cvar").scenarios_for(s) is s


# -------------------------------------------------------------------------- sensitivity


def _ishigami(x, a=7.0, b=0.1):
    return np.sin(x[:, 0]) + a * np.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * np.sin(x[:, 0])


def _ishigami_set(sampler, n):
    # Any numeric plant field serves as a coordinate: the analytic function ignores the plant.
    plant = Plant(x0=(0.0, 0.0, 0.0))
    pi = math.pi
    dists = {p: unc.Uniform(-pi, pi) for p in ("disturbance.offset", "disturbance.amplitude",
                                               "disturbance.phase")}  # fmt: skip
    return unc.sample(unc.ParameterSpace.for_plant(plant, dists), sampler, n, seed=1)


def test_sobol_indices_of_ishigami():
    s = _ishigami_set("saltelli", 1024)
    res = unc.sensitivity(s, _ishigami(s.values))
    a, b = 7.0, 0.1
    v = a**2 / 8 + b * math.pi**4 / 5 + b**2 * math.pi**8 / 18 + 0.5
    v1 = 0.5 * (1 + b * math.pi**4 / 5) ** 2
    v2 = a**2 / 8
    v13 = b**2 * math.pi**8 * (1 / 18 - 1 / 50)
    s1 = np.array([v1, v2, 0.0]) / v
    st = np.array([v1 + v13, v2, v13]) / v
    assert res.method == "sobol" and res.transform == "none"
    np.testing.assert_allclose(res.first, s1, atol=0.05)
    np.testing.assert_allclose(res.total, st, atol=0.05)
    assert res.ranking == ("disturbance.offset", "disturbance.amplitude", "disturbance.phase")
    d = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert d["ranking"][0] == "disturbance.offset"


def test_rank_correlations_of_a_linear_model():
    s = _ishigami_set("lhs", 400)
    x = s.values
    y = 3.0 * x[:, 0] - 1.0 * x[:, 1] + 0.0 * x[:, 2]
    res = unc.sensitivity(s, y)
    assert res.method == "spearman"
    assert res.ranking[:2] == ("disturbance.offset", "disturbance.amplitude")
    assert res.rho[0] > 0.9 and res.rho[1] < -0.2 and abs(res.rho[2]) < 0.15
    ref = [sps.spearmanr(x[:, j], y).statistic for j in range(3)]
    np.testing.assert_allclose(res.rho, ref, rtol=1e-12)
    # failures rank worst: rho keeps its sign and the result says how it was computed
    y2 = y.copy()
    y2[np.argsort(y)[-5:]] = np.inf
    res2 = unc.sensitivity(s, y2)
    assert res2.transform == "rank" and res2.n_failed == 5
    ref2 = [sps.spearmanr(x[:, j], y2).statistic for j in range(3)]  # the 5 tie at the top
    np.testing.assert_allclose(res2.rho, ref2, rtol=1e-12)
    assert res2.ranking == res.ranking


# -------------------------------------------------------------------------------- plots


def test_plots_write_pngs_with_captions(tmp_path):
    rng = np.random.default_rng(1)
    t = np.linspace(0, 1, 101)
    e1 = 0.01 * np.exp(-5 * t) * (1 + 0.2 * rng.standard_normal((30, 1)))
    e1[4] = np.nan  # a failed scenario is left out of the envelope
    env = unc.plots.envelope(e1)
    np.testing.assert_array_equal(env.median, np.median(np.delete(e1, 4, axis=0), axis=0))
    assert env.n_failed == 1 and env.worst_index == int(np.nanargmax(np.abs(e1).max(axis=1)))
    cap = "ABC-BSC is robust against parameter uncertainties and disturbance."
    figs = [
        unc.plots.plot_ecdf({"A": rng.random(30), "B": np.append(rng.random(29), np.inf)},
                            xlabel="Obj [m^2 + A^2]", caption=cap, path=tmp_path / "ecdf.png"),
        unc.plots.plot_envelope(t, {"A": e1, "B": env}, ylabel="e1 [m]", caption=cap,
                                path=tmp_path / "env.png"),
        unc.plots.plot_sensitivity(
            unc.sensitivity(_ishigami_set("saltelli", 64),
                            _ishigami(_ishigami_set("saltelli", 64).values)),
            caption=cap, path=tmp_path / "sens.png"),
    ]  # fmt: skip
    for name, fig in zip(("ecdf", "env", "sens"), figs, strict=True):
        assert (tmp_path / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert any(cap in txt.get_text().replace("\n", " ") for txt in fig.texts)


# --------------------------------------------------------------------------------- TOML


def test_example_spec_loads(plant):
    spec = unc.load_uncertainty(EXAMPLE, plant)
    assert spec.sampler == "lhs" and spec.n == 256 and isinstance(spec.seed, int)
    s = spec.sample()
    assert s.values.shape == (256, len(spec.space))
    for j, p in enumerate(spec.space.parameters):
        lo, hi = p.distribution.support
        assert lo == pytest.approx(0.8 * p.nominal) and hi == pytest.approx(1.2 * p.nominal)
        assert s.values[:, j].min() >= lo and s.values[:, j].max() <= hi
    assert spec.sample() == s  # same spec, same set
    # resolved form round trip: load, resolve, save, load
    again = unc.uncertainty_from_dict(json.loads(json.dumps(spec.to_dict())), plant)
    assert again == spec and again.sample() == s


def _toml(tmp_path, text):
    p = tmp_path / "u.toml"
    p.write_text(text)
    return p


BASE = 'sampler = "lhs"\nn = 8\nseed = 1\n'


@pytest.mark.parametrize(
    "body,match",
    [
        (BASE + 'smpler = "mc"\n[[uncertainty.parameter]]\nname = "params.mass"\nrelative = 0.2\n',
         r"uncertainty.smpler: unknown key; did you mean 'sampler'"),
        (BASE + '[[uncertainty.parameter]]\nname = "params.mas"\nrelative = 0.2\n',
         r"uncertainty.parameter\[0\].name: unknown uncertain parameter 'params.mas'; did you "
         r"mean 'params.mass'"),
        (BASE + '[[uncertainty.parameter]]\nname = "params.mass"\nlow = 90.0\nhigh = 60.0\n',
         r"parameter\[0\]: params.mass \[kg\]: bounds reversed, low = 90.0 > high = 60.0"),
        (BASE + '[[uncertainty.parameter]]\nname = "params.mass"\nrelative = 1.2\n',
         r"params.mass \[kg\] is a positive quantity: a relative width of 120 %"),
        (BASE + '[[uncertainty.parameter]]\nname = "params.mass"\nrelativ = 0.2\n',
         r"uncertainty.parameter\[0\].relativ: unknown key; did you mean 'relative'"),
        (BASE + '[[uncertainty.parameter]]\nname = "params.mass"\nrelative = "20%"\n',
         r"parameter\[0\].relative: expected a number, got str '20%'"),
        (BASE + '[[uncertainty.parameter]]\nname = "params.mass"\nunit = "g"\nrelative = 0.2\n',
         r"parameter\[0\].unit: params.mass is in 'kg' \(SI\), the file says 'g'"),
        (BASE + '[[uncertainty.parameter]]\nname = "params.leakage"\nlow = -1e-12\nhigh = 1e-11\n',
         r"params.leakage \[m\^3 s\^-1 Pa\^-1\] must stay >= 0.*-1e-12"),
        (BASE + '[[uncertainty.parameter]]\nname = "params.supply_pressure"\nlow = 0.0\n'
         'high = 3e7\n', r"params.supply_pressure \[Pa\] must stay > 0.*0.0"),
        ('sampler = "lhs"\nn = 0\nseed = 1\n[[uncertainty.parameter]]\nname = "params.mass"\n'
         'relative = 0.2\n', r"uncertainty.n: expected an integer >= 1, got 0"),
        ('sampler = "lhs"\nn = 8\n[[uncertainty.parameter]]\nname = "params.mass"\n'
         'relative = 0.2\n', r"uncertainty.seed: required for the lhs sampler"),
        ('sampler = "sobol"\nn = 10\nseed = 1\n[[uncertainty.parameter]]\nname = "params.mass"\n'
         'relative = 0.2\n', r"uncertainty.n: the sobol sampler needs n a power of 2"),
        (BASE, r"uncertainty.parameter: expected at least one"),
        (BASE + '[uncertainty.aggregate]\nkind = "cvar"\nalpha = 1.5\n[[uncertainty.parameter]]\n'
         'name = "params.mass"\nrelative = 0.2\n',
         r"uncertainty.aggregate.alpha: expected a number in \[0, 1\), got 1.5"),
        (BASE + '[[uncertainty.parameter]]\nname = "params.mass"\ndistribution = "normal"\n',
         r"parameter\[0\].distribution: expected one of \('uniform'"),
        (BASE + '[[uncertainty.parameter]]\nname = "params.mass"\ndistribution = "truncated-'
         'normal"\nrelative_std = 0.5\n',
         r"params.mass \[kg\] must stay > 0, but its truncated-normal support reaches -35.0"),
    ],
)  # fmt: skip
def test_bad_toml_is_named(tmp_path, plant, body, match):
    path = _toml(tmp_path, "[uncertainty]\n" + body)
    with pytest.raises(ValueError, match=match) as info:
        unc.load_uncertainty(path, plant)
    assert str(path) in str(info.value)


def test_toml_file_errors(tmp_path, plant):
    with pytest.raises(ValueError, match="cannot read the uncertainty spec"):
        unc.load_uncertainty(tmp_path / "missing.toml", plant)
    with pytest.raises(ValueError, match="not valid TOML"):
        unc.load_uncertainty(_toml(tmp_path, "[uncertainty\n"), plant)
    with pytest.raises(ValueError, match="uncertainy: unknown top-level table; did you mean"):
        unc.load_uncertainty(_toml(tmp_path, "[uncertainy]\nn = 3\n"), plant)


def test_toml_distributions(tmp_path, plant):
    text = (
        '[uncertainty]\nsampler = "mc"\nn = 64\nseed = 3\n'
        '[uncertainty.aggregate]\nkind = "mean+kstd"\nk = 2.0\n'
        '[[uncertainty.parameter]]\nname = "params.leakage"\ndistribution = "log-uniform"\n'
        "factor = 2.0\n"
        '[[uncertainty.parameter]]\nname = "params.mass"\ndistribution = "truncated-normal"\n'
        "relative_std = 0.05\nrelative = 0.2\n"
        '[[uncertainty.parameter]]\nname = "disturbance.offset"\ndistribution = "discrete"\n'
        "values = [0.0, 0.1, 0.2]\n"
    )
    spec = unc.load_uncertainty(_toml(tmp_path, text), plant)
    leak, mass, dist = (p.distribution for p in spec.space.parameters)
    assert isinstance(leak, unc.LogUniform)
    assert leak.support == pytest.approx((4.1816e-12 / 2, 4.1816e-12 * 2), rel=1e-15)
    assert isinstance(mass, unc.TruncatedNormal) and mass.std == pytest.approx(3.5)
    assert mass.support == pytest.approx((56.0, 84.0))
    assert isinstance(dist, unc.Discrete) and set(spec.sample().values[:, 2]) <= {0.0, 0.1, 0.2}
    assert spec.aggregate == unc.Aggregate("mean+kstd", k=2.0)
    assert unc.uncertainty_from_dict(spec.to_dict(), plant) == spec


# ------------------------------------------------------------------- running scenarios


@pytest.fixture(scope="module")
def short_runs(plant):
    from ehss.controllers import controller_from_name
    from ehss.objective import Objective
    from ehss.references import parse_reference

    objective = Objective(t_final=0.3, sample_dt=0.01, t_late=0.15)
    ctrls = {
        "ABC-BSC": controller_from_name("adaptive-backstepping"),
        "BSC": controller_from_name("backstepping"),
    }
    refs = {"step": parse_reference("step:0.2"), "sine": parse_reference("sine:0.05")}
    return ctrls, refs, objective


def test_run_scenarios_equals_one_batch_per_plant(plant, short_runs, tmp_path):
    from ehss.simulate import simulate_batch

    ctrls, refs, objective = short_runs
    space = unc.ParameterSpace.relative(plant, {"params.mass": 0.2, "params.bulk_modulus": 0.2})
    s = unc.sample(space, "lhs", 4, seed=5)
    res = unc.run_scenarios(ctrls, plant, s, refs, objective=objective)
    assert res.metrics.shape[:3] == (2, 2, 4) and res.success.all()
    for c, ctrl in ctrls.items():
        for r, ref in refs.items():
            obj = res.metric("objective", c, r)
            for i, p in enumerate(s.plants(plant)):
                g = ctrl.gains.to_vector()[None]
                one = simulate_batch(p, ctrl, ref, g, objective=objective)
                assert obj[i] == one.objective[0]  # bit for bit, same plants for every controller
    # the scenarios reach the plant: the objective varies over them
    assert np.ptp(res.metric("objective", "BSC", "step")) > 0
    # zero-width set: the nominal run exactly
    nom = unc.run_scenarios(ctrls, plant, s.nominal(), refs, objective=objective)
    ref0 = simulate_batch(plant, ctrls["BSC"], refs["step"],
                          ctrls["BSC"].gains.to_vector()[None], objective=objective)  # fmt: skip
    assert nom.metric("objective", "BSC", "step")[0] == ref0.objective[0]
    paths = res.save(tmp_path)
    summary = json.loads(paths["summary"].read_text(), parse_constant=_reject)
    assert summary["summary"]["BSC"]["step"]["objective"]["n"] == 4
    s2, cols = unc.read_json(paths["scenarios"])
    assert s2 == s
    bsc = res.metric("objective", "BSC", "step")
    np.testing.assert_array_equal(cols["BSC|step|objective"], bsc)


def test_run_scenarios_envelopes(plant, short_runs):
    from ehss.simulate import simulate_batch

    ctrls, refs, objective = short_runs
    space = unc.ParameterSpace.relative(plant, {"params.mass": 0.2, "params.supply_pressure": 0.2})
    s = unc.sample(space, "mc", 5, seed=2)
    res = unc.run_scenarios({"BSC": ctrls["BSC"]}, plant, s, ["sine:0.05"], objective=objective,
                            envelopes=True)  # fmt: skip
    env = res.envelope("e1", "BSC", "sine:0.05")
    g = ctrls["BSC"].gains.to_vector()[None]
    e1 = []
    for p in s.plants(plant):
        one = simulate_batch(p, ctrls["BSC"], "sine:0.05", g, objective=objective, grid=True)
        e1.append(one.x_grid[0] - refs["sine"](one.t_grid)[0])
    e1 = np.array(e1)
    np.testing.assert_array_equal(res.t_grid, one.t_grid)
    np.testing.assert_array_equal(env.median, np.median(e1, axis=0))
    np.testing.assert_array_equal(env.high, np.quantile(e1, 0.95, axis=0))
    worst = int(np.argmax(res.metric("objective", "BSC", "sine:0.05")))
    assert env.worst_index == worst
    np.testing.assert_array_equal(env.worst, e1[worst])
    assert res.envelope("u", "BSC", "sine:0.05").median.shape == res.t_grid.shape


def test_run_scenarios_records_failures(plant, short_runs):
    from ehss.objective import METRIC_INDEX

    ctrls, refs, objective = short_runs
    # a supply pressure of 2 bar cannot hold the load: the pressure limit is hit, recorded
    dists = {"params.supply_pressure": unc.Discrete((2e5, 300e5))}
    s = unc.sample(unc.ParameterSpace.for_plant(plant, dists), "corners")
    res = unc.run_scenarios({"BSC": ctrls["BSC"]}, plant, s, {"step": refs["step"]},
                            objective=objective)  # fmt: skip
    ok = res.success[0, 0]
    assert ok.tolist() == [False, True]
    assert res.metric("objective", "BSC", "step")[0] == math.inf
    assert res.metrics[0, 0, 0, METRIC_INDEX["status"]] != 0
    summ = res.summary()["BSC"]["step"]["objective"]
    assert summ["n_failed"] == 1 and summ["failure_rate"] == 0.5
    assert list(summ["failure_reasons"]) == [res.messages("BSC", "step")[0]]
    with pytest.raises(ValueError, match="controller must be one of"):
        res.metric("objective", "SMC", "step")
