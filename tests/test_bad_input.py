"""Bad input and faults: one clear error, nothing half-written, nothing made up.

CLI cases run ``ehss.cli.main`` in-process (one through the console script) and check the
exit status, that stderr is one line without a traceback, and what is on disk afterwards.
"""

from __future__ import annotations

import errno
import json
import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ehss import io
from ehss.cli import main
from ehss.controllers import AdaptiveBackstepping, BacksteppingGains
from ehss.experiments import load_config, reproduce, resolve
from ehss.experiments.runner import OutputLock, Reproduction
from ehss.objective import Objective
from ehss.optimize import bee_colony
from ehss.optimize.bee_colony import BeeColonySolver
from ehss.plant import Disturbance, EHSSParams, plant_from_name
from ehss.references import parse_reference, step
from ehss.simulate import Integrator, SimulationResult, simulate

PLANT = plant_from_name("vibrator-ground", disturbance=Disturbance(offset=0.1))
TINY = {"all": {"t_final": 0.5, "n_runs": 2, "colony_size": 4, "max_cycles": 1,
                "grid_lam": 2, "grid_gamma": 2, "tuning_max_steps": 3000}}  # fmt: skip


def _reject(const):
    raise AssertionError(f"non-strict JSON constant {const}")


def strict_load(path: Path):
    return json.loads(Path(path).read_text(), parse_constant=_reject)


def one_line_error(capsys, *needles):
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("[ehss ")]
    assert len(lines) == 1, err
    assert lines[0].startswith("ehss: ") and "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def snapshot(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


# --------------------------------------------------------------------- simulate: failures
def test_failed_run_stops_at_the_failure_everywhere(tmp_path, capsys):
    out = tmp_path / "fail"
    assert main(["simulate", "--reference", "sine:-1", "--t-final", "2", "--out", str(out)]) == 1
    stdout = capsys.readouterr().out
    assert "FAILED at t = " in stdout and "steady-state" not in stdout and "Obj =" not in stdout
    summary = strict_load(out / "summary.json")
    result = strict_load(out / "result.json")
    t_fail = summary["failure_time_s"]
    assert 0 < t_fail < 2.0 and not summary["success"]
    assert summary["objective"] is None and summary["metrics_partial"] is True
    assert summary["metrics"]["objective"] is None
    assert summary["metrics"]["steady_state_e1"] is None
    assert result["metrics_partial"] is True and result["objective"] is None
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1, ndmin=2)
    # The series ends at the failure: no padding rows, nothing after t_fail, no zeros.
    assert data[-1, 0] <= t_fail < data[-1, 0] + 1e-3 + 1e-12
    assert np.isfinite(data).all() and abs(data[-1, 1]) > 0.1
    loaded = SimulationResult.load(out)
    assert loaded.t.size == data.shape[0] and not loaded.success


def test_failed_run_arrays_of_the_api_are_not_padded():
    res = simulate(PLANT, AdaptiveBackstepping(), parse_reference("sine:-1"),
                   objective=Objective(t_final=2.0))  # fmt: skip
    assert not res.success
    t_fail = res.stats["failure_time_s"]
    assert res.t[-1] <= t_fail and res.t.size == res.x.shape[0] == res.u.size == res.r.size
    assert res.t.size < 201 and np.isfinite(res.x).all() and np.isfinite(res.u).all()
    assert res.summary()["metrics_partial"] is True


def test_failed_run_is_marked_on_the_figure(monkeypatch, tmp_path):
    from ehss import report

    res = simulate(PLANT, AdaptiveBackstepping(), parse_reference("sine:-1"),
                   objective=Objective(t_final=2.0))  # fmt: skip
    saved = {}
    monkeypatch.setattr(report.figures, "_save", lambda fig, path: saved.setdefault("fig", fig))
    report.plot_response([res], ["ABC"], tmp_path / "x.png")
    labels = [ln.get_label() for ax in saved["fig"].axes for ln in ax.get_lines()]
    marks = [lb for lb in labels if "failed at" in lb]
    assert len(marks) == 3 and f"{res.stats['failure_time_s']:.4g} s" in marks[0]


def test_successful_run_writes_strict_json_with_null_failure_time(tmp_path):
    out = tmp_path / "ok"
    assert main(["simulate", "--t-final", "0.5", "--out", str(out)]) == 0
    for name in ("summary.json", "result.json"):
        d = strict_load(out / name)
        assert d["metrics"]["failure_time"] is None and d["metrics_partial"] is False
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_radau_is_bounded_by_max_steps():
    res = simulate(PLANT, AdaptiveBackstepping(), step(0.2), objective=Objective(t_final=1.0),
                   integrator=Integrator(method="radau", max_steps=20))  # fmt: skip
    assert not res.success and res.status == 4 and "max_steps" in res.message
    assert res.stats["steps"] == 20 and res.t[-1] <= res.stats["failure_time_s"] < 1.0


def test_radau_with_a_huge_gain_fails_at_once_instead_of_running_on():
    # lam = 1e6: the pressure limit is checked at every Radau step, so the run stops there.
    ctrl = AdaptiveBackstepping(gains=BacksteppingGains(1e6, 1e-10))
    res = simulate(PLANT, ctrl, step(0.2), objective=Objective(t_final=2.0),
                   integrator=Integrator(method="radau"))  # fmt: skip
    assert not res.success and res.status in (1, 2, 4) and res.stats["steps"] < 10_000


def test_reference_as_cli_string_or_a_clear_error():
    a = simulate(PLANT, AdaptiveBackstepping(), "step:0.2", objective=Objective(t_final=0.2))
    b = simulate(PLANT, AdaptiveBackstepping(), step(0.2), objective=Objective(t_final=0.2))
    assert a.metrics["objective"] == b.metrics["objective"] and np.array_equal(a.x, b.x)
    with pytest.raises(ValueError, match="reference must be .*SineSum.*got float 0.2"):
        simulate(PLANT, AdaptiveBackstepping(), 0.2)


# --------------------------------------------------------------------- simulate: CLI checks
@pytest.mark.parametrize("module", ["ehss", "ehss.cli"])
def test_huge_horizon_is_refused_up_front_by_the_console_script(module, tmp_path):
    out = tmp_path / "big"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    p = subprocess.run(
        [sys.executable, "-m", module, "simulate", "--t-final", "1e6", "--out", str(out)],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr
    assert "GiB" in lines[0] and "--refine" in lines[0] and "--t-final" in lines[0]
    assert not out.exists()


@pytest.mark.parametrize("cmd", ["simulate", "reproduce"])
def test_out_that_is_a_file_is_refused_before_any_work(cmd, tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("keep me")
    assert main([cmd, "--out", str(f)]) == 2
    one_line_error(capsys, "--out", "is a file")
    assert main([cmd, "--out", str(f / "sub")]) == 2
    one_line_error(capsys, "--out", "is a file")
    assert f.read_text() == "keep me"


# What each command that writes an --out does first after its --out check (module, name):
# made to fail, so a command that started its work before refusing the --out is caught.
_WORK = {
    "simulate": ("ehss.simulate", "simulate"),
    "tune": ("ehss.tuning", "tune"),
    "robustness": ("ehss.uncertainty", "robustness_study"),
    "frequency-response": ("ehss.analysis.frequency", "frequency_response"),
    "identify": ("ehss.analysis.identify", "identify"),
}


@pytest.mark.parametrize("cmd", sorted(_WORK))
def test_out_that_no_one_can_create_is_refused_before_any_work(cmd, monkeypatch, tmp_path,
                                                                capsys):  # fmt: skip
    """An --out below a regular file cannot be created by any user, root included."""
    import importlib

    from ehss.tuning import EXAMPLE

    def work(*args, **kwargs):
        raise AssertionError(f"{cmd} started its work before refusing --out")

    monkeypatch.setattr(importlib.import_module(_WORK[cmd][0]), _WORK[cmd][1], work)
    problem = tmp_path / "problem.toml"
    problem.write_text(EXAMPLE)
    record = Path(__file__).resolve().parents[1] / "examples" / "identification_record.csv"
    argv = {
        "simulate": ["simulate"],
        "tune": ["tune", str(problem)],
        "robustness": ["robustness", "--n", "2"],
        "frequency-response": ["frequency-response", "--freqs", "10,20"],
        "identify": ["identify", str(record), "--params", "mass"],
    }[cmd]
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    assert main(argv + ["--out", str(afile / "out" / "deeper")]) == 2
    one_line_error(capsys, "--out", "cannot be created", f"{str(afile)!r} is a file")
    assert afile.read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "problem.toml"]


@pytest.mark.parametrize("fault", ["enospc", "ctrl-c"])
def test_rerun_into_an_existing_out_keeps_the_old_run_on_a_fault(fault, monkeypatch, tmp_path,
                                                                  capsys):  # fmt: skip
    from ehss import report

    out = tmp_path / "run"
    assert main(["simulate", "--t-final", "0.3", "--out", str(out)]) == 0
    before = snapshot(out)

    def broken(*args, **kwargs):  # the PNG is written after the CSV and result.json
        if fault == "enospc":
            raise OSError(errno.ENOSPC, "No space left on device", str(args[2]))
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "plot_response", broken)
    capsys.readouterr()
    rc = main(["simulate", "--t-final", "0.2", "--out", str(out)])
    if fault == "enospc":
        assert rc == 2
        one_line_error(capsys, "No space left on device")
    else:
        assert rc == 130
        err = capsys.readouterr().err
        assert "interrupted" in err and "--resume" not in err and "Traceback" not in err
    assert snapshot(out) == before  # the old, complete run; no temporaries left


def test_write_json_atomic_keeps_the_old_file_on_enospc(monkeypatch, tmp_path):
    path = tmp_path / "summary.json"
    io.write_json_atomic(path, {"a": 1})
    real = Path.write_text

    def full_disk(self, text, *args, **kwargs):
        real(self, text[:3])
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", full_disk)
    with pytest.raises(OSError):
        io.write_json_atomic(path, {"a": 2})
    monkeypatch.undo()
    assert strict_load(path) == {"a": 1} and [p.name for p in tmp_path.iterdir()] == [path.name]


def test_json_is_strict_and_temporary_names_are_unique(tmp_path):
    # A fixed "X.json.tmp" (here a folder in the way) must not matter.
    (tmp_path / "x.json.tmp").mkdir()
    io.write_json_atomic(
        tmp_path / "x.json",
        {
            "nan": math.nan,
            "inf": np.float64(np.inf),
            "arr": np.array([1.0, np.nan]),
            "n": np.int64(3),
        },
    )
    assert strict_load(tmp_path / "x.json") == {"nan": None, "inf": None, "arr": [1.0, None],
                                                "n": 3}  # fmt: skip
    assert oct((tmp_path / "x.json").stat().st_mode & 0o777) == oct(0o644)


# --------------------------------------------------------------------- reproduce: CLI checks
def test_reproduce_refuses_an_unknown_experiment_among_known_ones(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["reproduce", "all", "fig5", "bogus", "--out", str(out)]) == 2
    one_line_error(capsys, "bogus")
    assert not out.exists()


@pytest.mark.parametrize(
    "toml, needles",
    [
        ('[table2]\nn_runs = "two"\n', ["n_runs", "integer", "'two'"]),
        ("[table2]\nn_runs = 1.5\n", ["n_runs", "integer", "1.5"]),
        ('[all]\nlam_bounds = "9-16"\n', ["lam_bounds", "2 numbers", "'9-16'"]),
        ("[fig5]\nmax_cycles = true\n", ["max_cycles", "integer", "True"]),
        ('[fig5]\ncontrollers = ["XYZ", "BSC"]\n', ["controllers", "XYZ", "ABC-BSC"]),
        ('[table2]\nvariants = ["papr"]\n', ["variants", "papr"]),
        ("[all]\ntuning_h_max = 0.0\n", ["tuning_h_max", "> 0 [s]", "0.0"]),
        ("[all]\ntuning_atol_scale = [0.01, 0.1]\n", ["tuning_atol_scale", "3 numbers", "0.1]"]),
        (
            "[all]\ntuning_atol_scale = [0.01, 0.1, -1.0]\n",
            ["tuning_atol_scale", "magnitudes > 0", "-1.0"],
        ),  # fmt: skip
    ],
)
def test_config_values_of_the_wrong_type_name_field_type_and_value(toml, needles, tmp_path,
                                                                    capsys):  # fmt: skip
    cfg = tmp_path / "c.toml"
    cfg.write_text(toml)
    with pytest.raises(ValueError) as info:
        load_config(cfg)
    for needle in needles:
        assert needle in str(info.value)
    out = tmp_path / "r"
    assert main(["reproduce", "fig5", "--config", str(cfg), "--out", str(out)]) == 2
    one_line_error(capsys, *needles)
    assert not out.exists()
    good = tomllib.loads("[fig5]\ncontrollers = ['BSC']\n")
    assert resolve("fig5", config=good).controllers == ("BSC",)


def test_unreachable_scheduler_is_one_line_after_the_timeout(tmp_path, capsys):
    # dask.distributed is in the test extra (pyproject's [project.optional-dependencies])
    out = tmp_path / "r"
    argv = ["reproduce", "table2", "--quick", "--scheduler", "tcp://127.0.0.1:1",
            "--scheduler-timeout", "1", "--out", str(out)]  # fmt: skip
    assert main(argv) == 2
    one_line_error(capsys, "tcp://127.0.0.1:1", "1 s", "--scheduler-timeout")
    assert not out.exists()


def test_a_second_reproduction_into_one_out_is_refused(tmp_path, capsys):
    out = tmp_path / "r"
    with OutputLock(out) as lock:
        assert main(["reproduce", "fig5", "--quick", "--out", str(out)]) == 2
        one_line_error(capsys, str(lock.path), f"pid {os.getpid()}")
    assert not lock.path.exists()
    # A lock left by a process that is gone is taken over.
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()  # fmt: skip
    lock.path.write_text(dead + "\n")
    with OutputLock(out):
        assert lock.path.read_text().strip() == str(os.getpid())


# --------------------------------------------------------------------- reproduce: resume
def _runs(summary):
    return [(r["objective"], r["lam"], r["gamma_a"]) for r in summary["paper"]["runs"]]


def test_resume_redoes_runs_of_another_configuration(tmp_path, capsys):
    cfg = {"all": dict(TINY["all"], variants=["paper"])}
    first = Reproduction(out=tmp_path, quick=True, config=cfg).run("table2")
    changed = {"all": dict(cfg["all"], lam_bounds=[10.0, 11.0], seed=7)}
    capsys.readouterr()
    again = Reproduction(out=tmp_path, quick=True, config=changed, resume=True).run("table2")
    err = capsys.readouterr().err
    assert err.count("another configuration") >= 2 and "reloaded" not in err
    fresh = Reproduction(out=tmp_path / "fresh", quick=True, config=changed).run("table2")
    assert _runs(again) == _runs(fresh) != _runs(first)
    assert all(10.0 <= r["lam"] <= 11.0 for r in again["paper"]["runs"])
    for k in (1, 2):
        run = strict_load(tmp_path / "table2" / "paper" / f"run{k}.json")
        assert (
            run["fingerprint"]
            == strict_load(tmp_path / "table2" / "paper" / f"run{k}.ckpt.json")["fingerprint"]
        )
    # The same configuration again: everything reloaded, nothing redone.
    same = Reproduction(out=tmp_path, quick=True, config=changed, resume=True).run("table2")
    assert _runs(same) == _runs(fresh) and capsys.readouterr().err.count("reloaded") == 2


def test_resume_redoes_a_truncated_checkpoint_and_run_file(tmp_path, capsys):
    cfg = {"all": dict(TINY["all"], variants=["paper"], n_runs=1)}
    first = Reproduction(out=tmp_path, quick=True, config=cfg).run("table2")
    folder = tmp_path / "table2" / "paper"
    for name in ("run1.json", "run1.ckpt.npz"):
        data = (folder / name).read_bytes()
        (folder / name).write_bytes(data[: len(data) // 2])
    capsys.readouterr()
    again = Reproduction(out=tmp_path, quick=True, config=cfg, resume=True).run("table2")
    err = capsys.readouterr().err
    assert "run1.json is not reusable" in err and "run1.ckpt.npz is not reusable" in err
    assert "redoing" in err and "Traceback" not in err
    assert _runs(again) == _runs(first)


def test_resume_resimulates_figures_and_landscape_of_another_configuration(tmp_path, capsys):
    cfg = {"all": dict(TINY["all"], variants=["paper"], controllers=["BSC"])}
    rep = Reproduction(out=tmp_path, quick=True, config=cfg)
    rep.run("fig5")
    rep.run("landscape")
    changed = {"all": dict(cfg["all"], t_final=0.3, grid_lam=3)}
    capsys.readouterr()
    rep2 = Reproduction(out=tmp_path, quick=True, config=changed, resume=True)
    res = rep2.run("fig5")
    grid = rep2.run("landscape")
    err = capsys.readouterr().err
    assert "simulating it again" in err and "computing it again" in err
    assert all(r.t[-1] == pytest.approx(0.3) for r in res.values())
    assert grid["paper"][2].shape == (2, 3)
    # Truncated simulation file: redone, not a BadZipFile traceback.
    sim = next((tmp_path / "sims").glob("*.npz"))
    sim.write_bytes(sim.read_bytes()[:100])
    rep3 = Reproduction(out=tmp_path, quick=True, config=changed, resume=True)
    rep3.run("fig5")
    assert "unreadable" in capsys.readouterr().err
    assert SimulationResult.load(sim).t[-1] == pytest.approx(0.3)


def test_reproduce_outputs_are_strict_json(tmp_path):
    reproduce(["table2"], out=tmp_path, quick=True, config=TINY)
    files = list(tmp_path.rglob("*.json"))
    assert len(files) >= 8
    for f in files:
        strict_load(f)
    assert not list(tmp_path.rglob("*.tmp")) and not (tmp_path / OutputLock.NAME).exists()


# --------------------------------------------------------------------- optimizer
def _sphere(x):
    return float(np.sum(x**2))


def test_unpicklable_objective_is_refused_before_the_pool_starts():
    with pytest.raises(ValueError, match="picklable.*module level.*workers=1"):
        bee_colony(lambda x: float(np.sum(x**2)), [(-1, 1)] * 2, workers=2,
                   updating="deferred", max_cycles=2, rng=0)  # fmt: skip


@pytest.mark.parametrize(
    "kw", [{}, {"updating": "deferred"}, {"vectorized": True, "updating": "deferred"}]
)
def test_objective_returning_a_string_is_a_failure(kw):
    def as_text(x):
        if x.ndim == 2:
            return np.array(["1.0"] * len(x))
        return "1.0"

    with pytest.warns(RuntimeWarning, match="failed"):
        res = bee_colony(as_text, [(-1, 1)] * 2, n_sources=3, max_cycles=2, rng=0, **kw)
    assert res.n_failed == res.nfev > 0 and not res.success and res.fun == math.inf


def test_checkpoint_in_a_missing_folder_is_refused_before_evaluating(tmp_path):
    calls = []

    def f(x):
        calls.append(1)
        return _sphere(x)

    with pytest.raises(ValueError, match="does not exist"):
        bee_colony(f, [(-1, 1)] * 2, max_cycles=2, checkpoint=tmp_path / "no" / "c.npz")
    assert calls == []


def test_truncated_checkpoint_is_a_named_value_error(tmp_path):
    ckpt = tmp_path / "c.npz"
    bee_colony(_sphere, [(-1, 1)] * 2, max_cycles=2, rng=0, checkpoint=ckpt)
    ckpt.write_bytes(ckpt.read_bytes()[:200])
    with pytest.raises(ValueError, match=r"c\.npz.*unreadable"):
        BeeColonySolver(_sphere, [(-1, 1)] * 2, max_cycles=3, rng=0, checkpoint=ckpt, resume=True)


# --------------------------------------------------------------------- plant parameters
def test_numpy_scalars_are_accepted_and_stored_as_float_bool_is_not():
    for value in (np.float32(70), np.int64(70), np.float64(70.0)):
        p = EHSSParams(mass=value)
        assert type(p.mass) is float and p.mass == 70.0
    assert EHSSParams(mass=np.float32(70)) == EHSSParams(mass=70.0)
    for value in (True, np.bool_(True)):
        with pytest.raises(ValueError, match="EHSSParams.mass .*got"):
            EHSSParams(mass=value)
