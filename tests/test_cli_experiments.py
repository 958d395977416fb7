"""CLI and experiment registry: every key runs at a tiny budget; errors name the thing."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ehss.cli import main
from ehss.experiments import REGISTRY, load_config, resolve, ultimate_bound
from ehss.experiments.runner import Reproduction
from ehss.simulate import Integrator, SimulationResult

TINY = {"all": {"t_final": 0.5, "n_runs": 2, "colony_size": 4, "max_cycles": 1,
                "grid_lam": 2, "grid_gamma": 2, "tuning_max_steps": 3000}}  # fmt: skip


def _check_table2(out, key, spec, html):
    for variant in spec.variants:
        s = json.loads((out / "table2" / variant / "summary.json").read_text())
        assert len(s["runs"]) == 2
        assert np.isfinite(s["best"]["objective"])
        assert 9 <= s["best"]["lam"] <= 16 and 1e-10 <= s["best"]["gamma_a"] <= 1e-7
        conv = np.loadtxt(out / "table2" / variant / "convergence.csv",
                          delimiter=",", skiprows=1, ndmin=2)  # fmt: skip
        assert conv.shape[1] == 3 and np.all(np.diff(conv[:, 1:], axis=0) <= 0)


def _check_response(out, key, spec, html):
    data = np.loadtxt(out / key / f"{key}.csv", delimiter=",", skiprows=1)
    assert data.shape[0] == 501 and np.isfinite(data).all()
    sims = sorted((out / "sims").glob("*.npz"))
    assert sims, "the response kind saved no simulation"
    for f in sims:
        assert SimulationResult.load(f).t[-1] == pytest.approx(0.5)


def _check_chattering(out, key, spec, html):
    assert len(list((out / "chattering").glob("*.png"))) == 2
    assert "sqrt(g^2 + delta^2)" in html


def _check_adaptation(out, key, spec, html):
    pngs = sorted((out / "adaptation").glob("beta_hat_*.png"))
    assert [p.name for p in pngs] == ["beta_hat_certainty-equivalence.png", "beta_hat_paper.png"]
    assert "theta_hat3(20)" in html


def _check_beyond(out, key, spec, html):
    from ehss.controllers import REGISTRY as CONTROLLERS

    for name in spec.tune_controllers:
        s = json.loads((out / "beyond" / name / "summary.json").read_text())
        assert len(s["runs"]) == 2 and np.isfinite(s["best"]["objective"])
        bounds = CONTROLLERS[name].gains_type.bounds()
        for (lo, hi), v in zip(bounds, s["best"]["gains"].values(), strict=True):
            assert lo <= v <= hi
    assert "Beyond the paper" in html


def _check_robustness(out, key, spec, html):
    s = json.loads((out / "robustness" / "robustness.json").read_text())
    assert s["n_scenarios"] == 8  # the quick budget
    labels = set(s["evidence"]["robustness"]["step:0.2"])
    assert {"ABC-BSC (paper)", "ABC-BSC (CE)", "BSC", "SMC", "PID", "ARC"} == labels
    assert len(s["evidence"]["varying"]) == 4 and len(s["digital"]) == 12
    assert "Ledger of the paper" in html
    # its plants vary in time: the Integrator's h_max, not the tuning runs' 1 s
    summary = json.loads((out / "robustness" / "constant" / "summary.json").read_text())
    assert summary["integrator"]["h_max"] == Integrator().h_max < spec.tuning_h_max


def _check_robust_tuning(out, key, spec, html):
    for name in ("gains", "gains_k_o_epsilon"):
        best = json.loads((out / "robust_tuning" / name / "best.json").read_text())
        assert 9 <= best["gains"]["lam"] <= 16 and "out_of_sample" in best
    assert "Robust tuning" in html
    assert f"colony {spec.colony_size}, {spec.max_cycles} cycles: a reduced budget" in html


def test_robust_tuning_section_names_its_budget(tmp_path):
    """The report calls the budget the paper's only at Table 2's colony and cycles (as
    examples/robust_tuning_paper_budget.toml sets them)."""
    from ehss.experiments.kinds import robust_tuning as rt
    from ehss.experiments.registry import load_config, resolve

    class Rep:
        out = tmp_path

        def __init__(self, spec):
            self._spec = spec

        def spec(self, key):
            return self._spec

    config = load_config(Path(__file__).parents[1] / "examples" / "robust_tuning_paper_budget.toml")
    for spec, words in ((resolve("robust-tuning"), "a reduced budget"),
                        (resolve("robust-tuning", config=config), "the paper's budget")):
        body = rt.section(Rep(spec), {"robust-tuning": {"problems": {}, "check": {}}})["body"]
        assert f"colony {spec.colony_size}, {spec.max_cycles} cycles: {words})" in body
    assert (resolve("robust-tuning", config=config).colony_size, config["robust-tuning"]
            ["n_scenarios"]) == (50, 32)  # fmt: skip


def _check_pareto(out, key, spec, html):
    s = json.loads((out / "pareto" / "summary.json").read_text())
    assert len(s) == 4 * 3 and all(v["points"] >= 1 for v in s.values())
    assert "tracking against effort" in html


def _check_landscape(out, key, spec, html):
    grid = np.loadtxt(out / "landscape" / "paper.csv", delimiter=",", skiprows=1)
    assert grid.shape == (4, 4)


def _check_spool(out, key, spec, html):
    from ehss.experiments.kinds.spool_dynamics import LOSS_FACTOR, threshold

    s = json.loads((out / "spool_dynamics" / "summary.json").read_text())
    assert set(s["controllers"]) == {"ABC-BSC (paper)", "ABC-BSC (CE)", "BSC", "SMC", "PID",
                                     "ARC"}  # fmt: skip
    for e in s["controllers"].values():
        for key_ in ("sweep", "recheck"):
            sw = e[key_]
            assert [r["bandwidth_hz"] for r in sw["rows"]] == list(spec.spool_bandwidths_hz)
            # the threshold is the one the rows give
            got = threshold(sw["nominal"]["objective"], sw["rows"])
            assert (got["loses_at_hz"], got["keeps_down_to_hz"]) == (
                sw["loses_at_hz"], sw["keeps_down_to_hz"])  # fmt: skip
            lost = sw["loses_at_hz"]
            if lost is not None:
                row = next(r for r in sw["rows"] if r["bandwidth_hz"] == lost)
                assert not row["success"] or row["objective"] > LOSS_FACTOR * (
                    sw["nominal"]["objective"])  # fmt: skip
        assert e["retuned"]["nfev"] >= 4
    rows = np.genfromtxt(out / "spool_dynamics" / "sweep.csv", delimiter=",", names=True,
                         dtype=None, encoding="utf-8")  # fmt: skip
    assert rows.size == 6 * 2 * (1 + len(spec.spool_bandwidths_hz))
    assert "Spool dynamics: the paper" in html and "(10) the spool dynamics" in html


# What each experiment kind's output must show at the tiny budget: kind -> check(out folder,
# registry key, resolved spec, report HTML).
KIND_CHECKS = {
    "table2": _check_table2,
    "response": _check_response,
    "chattering": _check_chattering,
    "adaptation": _check_adaptation,
    "beyond": _check_beyond,
    "robustness": _check_robustness,
    "robust-tuning": _check_robust_tuning,
    "pareto": _check_pareto,
    "landscape": _check_landscape,
    "spool-dynamics": _check_spool,
}


def test_every_registered_kind_has_an_output_check_and_a_registry_entry():
    from ehss.experiments.handlers import HANDLERS

    assert set(KIND_CHECKS) == set(HANDLERS)
    assert {s.kind for s in REGISTRY.values()} == set(HANDLERS)


@pytest.mark.parametrize("kind", sorted(KIND_CHECKS))
def test_every_kind_runs_and_its_outputs_parse(kind, tmp_path):
    """Every registry entry of ``kind`` at the tiny budget, in one reproduction."""
    from ehss.experiments import reproduce

    keys = [k for k, s in REGISTRY.items() if s.kind == kind]
    html = reproduce(keys, out=tmp_path, quick=True, config=TINY)
    assert html.exists() and html.read_text().count("<img") >= len(keys)
    prov = json.loads((tmp_path / "provenance.json").read_text())
    assert sorted(prov["experiments"]) == sorted(keys) and prov["version"]
    cfg = json.loads((tmp_path / "config.json").read_text())
    text = html.read_text()
    for key in keys:
        assert cfg[key]["t_final"] == 0.5
        KIND_CHECKS[kind](tmp_path, key, resolve(key, quick=True, config=TINY), text)


def _toml(config: dict) -> str:
    return "".join(
        f"[{table}]\n" + "".join(f"{k} = {v!r}\n" for k, v in fields.items())
        for table, fields in config.items()
    )


def test_reproduce_quick_end_to_end_and_resume(tmp_path, capsys):
    """The whole command line path (every experiment, the report, resume), at the tiny
    budget of the registry test above through ``--config`` (the quick budget alone took a
    minute of the suite's ten)."""
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(_toml(TINY))
    assert load_config(cfg) == TINY
    common = ["--quick", "--config", str(cfg), "--out", str(tmp_path)]
    assert main(["reproduce", *common]) == 0
    html = (tmp_path / "report.html").read_text()
    assert "Table 2" in html and "http://" not in html and "https://" not in html
    first = json.loads((tmp_path / "table2" / "paper" / "summary.json").read_text())
    # Resume reloads the finished runs instead of recomputing them.
    assert main(["reproduce", "table2", "--resume", *common]) == 0
    again = json.loads((tmp_path / "table2" / "paper" / "summary.json").read_text())
    assert again["runs"] == first["runs"]
    assert "reloaded" in capsys.readouterr().err


def test_table2_runs_are_deterministic_under_the_seed(tmp_path):
    a = Reproduction(out=tmp_path / "a", quick=True, config=TINY).run("table2")
    b = Reproduction(out=tmp_path / "b", quick=True, config=TINY).run("table2")
    assert [r["objective"] for r in a["paper"]["runs"]] == [
        r["objective"] for r in b["paper"]["runs"]
    ]


def test_config_errors_name_the_unknown_thing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[table2]\nn_runz = 3\n")
    with pytest.raises(ValueError, match="n_runz"):
        load_config(bad)
    bad.write_text("[tabel2]\nn_runs = 3\n")
    with pytest.raises(ValueError, match="tabel2"):
        load_config(bad)
    good = tmp_path / "good.toml"
    good.write_text("[table2]\nn_runs = 3\nlam_bounds = [10.0, 12.0]\n")
    spec = resolve("table2", config=tomllib.loads(good.read_text()))
    assert spec.n_runs == 3 and spec.lam_bounds == (10.0, 12.0)
    good.write_text('[table2]\ntuning_method = "euler"\n')
    with pytest.raises(ValueError, match=r"table2.tuning_method.*'euler'"):
        resolve("table2", config=load_config(good))
    good.write_text('[table2]\ntuning_method = "sdirk"\n')
    integ = resolve("table2", config=load_config(good)).integrator()
    assert (integ.method, integ.rtol, integ.max_steps) == ("sdirk", 1e-7, 20000)
    good.write_text("[table2]\nlam_bounds = [12.0, 10.0]\n")
    with pytest.raises(ValueError, match="lam_bounds.*low < high"):
        resolve("table2", config=load_config(good))
    assert main(["reproduce", "fig99", "--out", str(tmp_path)]) == 2


def test_ultimate_bound_matches_a_direct_computation():
    lam = 16.0
    a4, a5, a6 = 1.5 + lam, 1 + lam**-3 + 0.5 / lam, lam**-4
    phi = np.array([[1, lam, a4 / lam**2], [0, 1, a5 / lam**2], [0, 0, a6 / lam**2]])
    smin = np.linalg.eigvalsh(phi @ phi.T).min()
    assert ultimate_bound(lam, 0.1) == pytest.approx(0.01 / (lam * smin), rel=1e-6)


def test_cli_simulate_writes_summary_csv_and_png(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["simulate", "--controller", "adaptive-backstepping", "--reference", "step:0.2",
               "--plant", "vibrator-ground", "--set", "lam=13.5585", "--set", "gamma_a=1e-10",
               "--out", str(out)])  # fmt: skip
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] and summary["objective"] == pytest.approx(0.213126, rel=1e-4)
    assert summary["gains"] == {"lam": 13.5585, "gamma_a": 1e-10}
    assert summary["peak_valve_current_A"] > 0.5  # the paper variant's first-ms spike
    assert 0.99 < summary["peak_pressure_ratio"] <= 1.0001
    assert summary["integrator"]["steps"] > 0
    assert (out / "timeseries.csv").exists() and (out / "response.png").stat().st_size > 10_000
    loaded = SimulationResult.load(out)
    assert loaded.metrics["objective"] == pytest.approx(summary["objective"])


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["simulate", "--reference", "ramp:0.2"], "sum-of-sines"),
        (["simulate", "--set", "lambda=9"], "valid"),
        (["simulate", "--set", "lam=abc"], "number"),
        (["simulate", "--set", "lam=-1"], "lam"),
    ],
)
def test_cli_bad_input_gives_an_error_listing_valid_choices(argv, needle, tmp_path, capsys):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    assert needle in capsys.readouterr().err


def test_cli_list_and_help(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for key in REGISTRY:
        assert key in out
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "ABC-BSC" in capsys.readouterr().out


def test_cli_compile_leaves_every_entry_kernel_compiled(capsys):
    """`ehss compile` goes through every kernel the package calls from Python; afterwards
    each has a compiled specialisation (in this process; on disk for the next ones)."""
    from ehss import kernels as K
    from ehss.analysis.identify import _rk4_zoh

    assert main(["compile"]) == 0
    err = capsys.readouterr().err
    for name in ("rodas", "scipy radau", "rk4", "identify", "bdf", "sdirk", "batch"):
        assert name in err
    assert "every kernel compiled or loaded" in err
    entry = (K.sdirk_run, K.bdf_run, K.rodas_run, K.fixed_run, K.batch_run, K.closed_loop,
             K.control_only, _rk4_zoh)  # fmt: skip
    assert all(len(f.signatures) >= 1 for f in entry)
    # SDIRK, BDF and the batch for each specialised state size and for the generic one
    assert "generic state size" in err
    n_sig = len(K.SPECIALISED_SIZES) + 1
    assert all(len(f.signatures) >= n_sig for f in (K.sdirk_run, K.bdf_run, K.batch_run))
    assert main(["compile", "--quiet"]) == 0 and capsys.readouterr().err == ""


def test_table2_serial_equals_process_pool_bit_for_bit(tmp_path):
    serial = Reproduction(out=tmp_path / "s", quick=True, config=TINY).run("table2")
    pooled = Reproduction(out=tmp_path / "p", quick=True, config=TINY, workers=2).run("table2")
    for variant in serial:
        a = [(r["objective"], r["lam"], r["gamma_a"]) for r in serial[variant]["runs"]]
        b = [(r["objective"], r["lam"], r["gamma_a"]) for r in pooled[variant]["runs"]]
        assert a == b


def test_table2_runs_in_single_threaded_processes_equal_serial_bit_for_bit(tmp_path):
    """run_workers = 2: the independent ABC runs of both variants go to one pool of
    processes (single-threaded on 2 cores); every saved run (values, histories, counters)
    and both summaries are those of the in-process loop."""
    serial = Reproduction(out=tmp_path / "s", quick=True, config=TINY).run("table2")
    pooled = Reproduction(out=tmp_path / "p", quick=True, config=TINY, run_workers=2).run("table2")
    assert list(serial) == list(pooled) == ["paper", "certainty-equivalence"]
    for variant in serial:
        assert serial[variant]["best"] == pooled[variant]["best"]
        assert len(serial[variant]["runs"]) >= 2
        for k in range(1, len(serial[variant]["runs"]) + 1):
            a, b = (
                json.loads((tmp_path / t / "table2" / variant / f"run{k}.json").read_text())
                for t in ("s", "p")
            )
            a.pop("wall_time_s"), b.pop("wall_time_s")
            assert a == b


def test_run_workers_must_be_a_positive_integer(tmp_path):
    from ehss.experiments import reproduce

    with pytest.raises(ValueError, match=r"run_workers must be an integer >= 1 .*got 0"):
        reproduce(["table2"], out=tmp_path / "x", quick=True, run_workers=0)
    assert not (tmp_path / "x").exists()
    assert main(["reproduce", "table2", "--run-workers", "-1", "--out", str(tmp_path / "y")]) == 2
    assert not (tmp_path / "y").exists()


def test_run_workers_default_is_the_usable_cores_and_one_for_a_smoke_test(tmp_path):
    import os

    from ehss.experiments.common import usable_cores
    from ehss.experiments.runner import default_run_workers

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert usable_cores() == cores >= 1
    assert default_run_workers(quick=False) == cores
    assert default_run_workers(quick=True) == 1
    assert Reproduction(out=tmp_path / "a").run_workers == cores
    assert Reproduction(out=tmp_path / "b", quick=True).run_workers == 1
    assert Reproduction(out=tmp_path / "c", quick=True, run_workers=3).run_workers == 3


def test_table2_on_a_dask_cluster_equals_serial(tmp_path):
    distributed = pytest.importorskip("distributed")
    serial = Reproduction(out=tmp_path / "s", quick=True, config=TINY).run("table2")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        dask = Reproduction(
            out=tmp_path / "d", quick=True, config=TINY, scheduler=cluster.scheduler_address
        ).run("table2")
    for variant in serial:
        a = [(r["objective"], r["lam"], r["gamma_a"]) for r in serial[variant]["runs"]]
        b = [(r["objective"], r["lam"], r["gamma_a"]) for r in dask[variant]["runs"]]
        assert a == b


def test_fingerprint_of_a_tuning_result_covers_the_integrators_defaults(monkeypatch):
    """A saved Table 2 run is redone under --resume when an Integrator default it ran with
    changes (h_max, bdf_startup), not only when a spec field does."""
    import dataclasses

    from ehss.experiments.common import _TUNING_FIELDS, fingerprint
    from ehss.experiments.registry import ExperimentSpec

    spec = resolve("table2")
    before = fingerprint(spec, _TUNING_FIELDS, variant="paper", run=1)
    assert before == fingerprint(spec, _TUNING_FIELDS, variant="paper", run=1)
    original = ExperimentSpec.integrator
    for change in ({"h_max": 0.05}, {"bdf_startup": 0.0}):
        monkeypatch.setattr(
            ExperimentSpec, "integrator",
            lambda self, *a, _c=change, **k: dataclasses.replace(original(self, *a, **k), **_c),
        )  # fmt: skip
        assert fingerprint(spec, _TUNING_FIELDS, variant="paper", run=1) != before


def test_beyond_runs_in_single_threaded_processes_equal_serial_bit_for_bit(tmp_path):
    """The `beyond` runs (every controller's, together) in a pool of two: every saved run
    (values, histories, counters) is that of the in-process loop."""
    cfg = {"all": dict(TINY["all"], tune_controllers=["pid"])}
    Reproduction(out=tmp_path / "s", quick=True, config=cfg).run("beyond")
    Reproduction(out=tmp_path / "p", quick=True, config=cfg, run_workers=2).run("beyond")
    for k in (1, 2):
        a, b = (
            json.loads((tmp_path / t / "beyond" / "pid" / f"run{k}.json").read_text())
            for t in ("s", "p")
        )
        a.pop("wall_time_s"), b.pop("wall_time_s")
        assert a == b
    a, b = (json.loads((tmp_path / t / "beyond" / "pid" / "summary.json").read_text())
            for t in ("s", "p"))  # fmt: skip
    assert a["best"] == b["best"] and len(a["runs"]) == 2


def test_robust_tuning_problems_in_processes_equal_serial(tmp_path):
    """`robust-tuning`'s two problems in a pool of two: each problem's best record (gains,
    objectives, out-of-sample costs) and convergence file are those of the in-process loop."""
    key = next(k for k, s in REGISTRY.items() if s.kind == "robust-tuning")
    cfg = {"all": dict(TINY["all"], n_scenarios=2, oos_scenarios=2)}
    for t, n in (("s", 1), ("p", 2)):
        Reproduction(out=tmp_path / t, quick=True, config=cfg, run_workers=n).run(key)
    for name in ("gains", "gains_k_o_epsilon"):
        a, b = (json.loads((tmp_path / t / "robust_tuning" / name / "best.json").read_text())
                for t in ("s", "p"))  # fmt: skip
        for rec in (a, b):
            rec.pop("wall_time_s")
            rec.get("nominal_tuned", {}).pop("wall_time_s", None)
        assert a == b and "out_of_sample" in a
        conv = [(tmp_path / t / "robust_tuning" / name / "convergence.csv").read_text()
                for t in ("s", "p")]  # fmt: skip
        assert conv[0] == conv[1]


def test_table2_and_beyond_share_one_pool_and_equal_serial(tmp_path, capsys):
    """`reproduce table2 beyond` with run_workers = 2 puts both experiments' runs into one
    pool (beyond's longer runs first); every saved run and summary is that of the
    one-process reproduction, and provenance and report say the two ran side by side."""
    from ehss.experiments import reproduce

    cfg = {"all": dict(TINY["all"], tune_controllers=["pid"])}
    for t, n in (("s", 1), ("p", 2)):
        reproduce(["table2", "beyond"], out=tmp_path / t, quick=True, config=cfg, run_workers=n)
    err = capsys.readouterr().err
    assert "table2 + beyond: 6 runs side by side in 2 processes" in err
    runs = sorted(f.relative_to(tmp_path / "s") for f in (tmp_path / "s").rglob("run*.json")
                  if "ckpt" not in f.name)  # fmt: skip
    assert len(runs) == 6
    for rel in runs:
        a, b = (json.loads((tmp_path / t / rel).read_text()) for t in ("s", "p"))
        a.pop("wall_time_s"), b.pop("wall_time_s")
        assert a == b, rel
    for rel in ("table2/paper", "table2/certainty-equivalence", "beyond/pid"):
        a, b = (json.loads((tmp_path / t / rel / "summary.json").read_text()) for t in "sp")
        assert a["best"] == b["best"]
    prov = {t: json.loads((tmp_path / t / "provenance.json").read_text()) for t in "sp"}
    assert prov["s"]["side_by_side"] == [] and prov["p"]["side_by_side"] == [["table2", "beyond"]]
    assert "table2 and beyond ran side by side" in (tmp_path / "p" / "report.html").read_text()


def test_figure_runs_side_by_side_in_processes_equal_serial(tmp_path, capsys):
    """With run_workers = 2 the reproduction computes the figure kinds' simulations (here
    fig5's and chattering's) in two processes before those kinds run; every saved run (time
    series, metrics, status, steps) is that of the one-process reproduction, and the kinds
    then simulate nothing more."""
    from ehss.experiments import reproduce

    keys = ["fig5", "chattering"]
    for t, n in (("s", 1), ("p", 2)):
        reproduce(keys, out=tmp_path / t, quick=True, config=TINY, run_workers=n)
    err = capsys.readouterr().err
    files = sorted(f.name for f in (tmp_path / "s" / "sims").glob("*.npz"))
    assert len(files) >= 8
    assert sorted(f.name for f in (tmp_path / "p" / "sims").glob("*.npz")) == files
    assert f"figures: {len(files)} simulations in 2 processes" in err
    for name in files:
        a, b = (SimulationResult.load(tmp_path / t / "sims" / name) for t in ("s", "p"))
        for arr in ("t", "x", "u", "r"):
            assert np.array_equal(getattr(a, arr), getattr(b, arr)), (name, arr)
        assert a.metrics == b.metrics and a.status == b.status
        assert a.stats["steps"] == b.stats["steps"] and a.settings == b.settings


def test_in_processes_shares_the_cores_among_its_processes():
    """Each process of the pool gets cores // processes numba threads (at least one)."""
    import numba

    from ehss.experiments.common import in_processes, usable_cores

    cores = usable_cores()
    for n in (1, 2):
        got = dict(in_processes(numba.get_num_threads, {k: () for k in range(n)}, n))
        assert sorted(got) == list(range(n))
        assert set(got.values()) == {max(1, cores // n)}


def test_warnings_on_the_command_line_are_one_log_line_in_workers_too(capsys):
    """Under ``ehss.cli.main`` a warning is one ``[ehss ...] warning:`` line (no source line),
    the pools the experiments start inherit that, and the previous hook comes back after."""
    import warnings

    from ehss._warnings import active, one_line
    from ehss.experiments.common import in_processes

    before = warnings.showwarning
    with one_line():
        assert active()
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.warn("objective evaluation failed (test)", RuntimeWarning, stacklevel=1)
        assert dict(in_processes(active, {0: ()}, 1)) == {0: True}
    assert warnings.showwarning is before and not active()
    assert dict(in_processes(active, {0: ()}, 1)) == {0: False}
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 1
        and err[0].startswith("[ehss ")
        and err[0].endswith("] warning: objective evaluation failed (test)")
    )
    assert main(["list"]) == 0 and warnings.showwarning is before
