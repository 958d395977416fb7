"""Bad input and faults of ehss tune, identify, frequency-response, the truncated normal,
the optimizer's and the simulator's checks (docs/tuning.md, docs/analysis.md): one named
error and exit status 2 or a recorded failure; nothing half-written, nothing outside
``--out``; a folder keeps one whole result.
"""

from __future__ import annotations

import errno
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from ehss import io
from ehss.cli import main
from ehss.io import OutputLock
from test_bad_input import one_line_error, snapshot
from test_tune import small


def ehss_line(capsys, *needles) -> str:
    """The one ``ehss:`` line of stderr (progress lines beside it), without a traceback."""
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("ehss:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def _problem(tmp_path: Path, name: str = "p.json", **opt) -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(small(**opt)))
    return p


def _tuned(tmp_path: Path, capsys) -> tuple[Path, Path, dict]:
    prob = _problem(tmp_path)
    out = tmp_path / "out" / "P"
    assert main(["tune", str(prob), "--out", str(out), "--cycles", "1"]) == 0
    capsys.readouterr()
    return prob, out, snapshot(out)


# --------------------------------------------------------------------- tune: folder integrity
@pytest.mark.parametrize(
    ("extra", "opt", "needle"),
    [
        (["--workers", "0"], {"updating": "deferred"}, "--workers"),
        (["--workers", "-3"], {"updating": "deferred"}, "--workers"),
        (["--resume"], {"colony": 8}, "holds another problem"),
        (["--resume"], {"seed": 6}, "holds another problem"),
        (["--scheduler", " "], {"updating": "deferred"}, "--scheduler"),
    ],
)
def test_a_refused_tune_rerun_leaves_the_folder_resumable(tmp_path, capsys, extra, opt, needle):
    prob, out, before = _tuned(tmp_path, capsys)
    other = _problem(tmp_path, "p15.json", **opt)
    assert main(["tune", str(other), "--out", str(out), *extra]) == 2
    one_line_error(capsys, needle)
    assert snapshot(out) == before
    assert main(["tune", str(prob), "--out", str(out), "--cycles", "2", "--resume"]) == 0


def test_a_checkpoint_of_another_run_is_refused_before_the_problem_is_rewritten(tmp_path, capsys):
    prob, out, before = _tuned(tmp_path, capsys)
    # the folder's problem matches, its checkpoint was written for another colony
    other = tmp_path / "o"
    assert main(["tune", str(_problem(tmp_path, "q.json", colony=8)), "--out", str(other),
                 "--cycles", "1"]) == 0  # fmt: skip
    (out / "optimizer.ckpt.npz").write_bytes((other / "optimizer.ckpt.npz").read_bytes())
    before = snapshot(out)
    capsys.readouterr()
    assert main(["tune", str(prob), "--out", str(out), "--cycles", "2", "--resume"]) == 2
    one_line_error(capsys, "optimizer.ckpt.npz", "n_sources")
    assert snapshot(out) == before


def test_ctrl_c_on_a_rerun_leaves_no_best_json_of_the_old_problem(tmp_path, capsys, monkeypatch):
    from ehss.tuning import run as tune_run

    prob, out, _ = _tuned(tmp_path, capsys)
    other = _problem(tmp_path, "q.json", seed=9)

    def interrupt(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(tune_run, "solve", interrupt)
    assert main(["tune", str(other), "--out", str(out)]) == 130
    line = ehss_line(capsys, "interrupted", "best.json")
    assert not (out / "best.json").exists() and not (out / "report.html").exists()
    saved = json.loads((out / "problem.resolved.json").read_text())
    assert saved["optimizer"]["seed"] == 9
    assert "nothing was written" not in line


def test_ctrl_c_after_a_checkpoint_says_how_to_resume(tmp_path, capsys, monkeypatch):
    from ehss.tuning import run as tune_run

    real = tune_run.solve
    prob = _problem(tmp_path)
    out = tmp_path / "P"

    def solve_then_interrupt(*a, **k):
        real(*a, **k)  # writes the checkpoint
        raise KeyboardInterrupt

    monkeypatch.setattr(tune_run, "solve", solve_then_interrupt)
    assert main(["tune", str(prob), "--out", str(out), "--cycles", "1"]) == 130
    ehss_line(capsys, "--resume", "checkpoint")
    assert (out / "optimizer.ckpt.npz").exists() and not (out / "best.json").exists()


def test_a_full_disk_on_a_rerun_leaves_no_mixed_result(tmp_path, capsys, monkeypatch):
    prob, out, _ = _tuned(tmp_path, capsys)
    real = os.replace

    def full(src, dst, *a, **k):
        if Path(dst).name == "report.md":
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", full)
    assert main(["tune", str(_problem(tmp_path, "q.json", seed=9)), "--out", str(out)]) == 2
    line = ehss_line(capsys, "No space left", "no result (best.json)")
    assert "kept" in line
    assert not (out / "best.json").exists()
    assert not [p for p in out.iterdir() if p.name.startswith((".tune-", ".best"))]


def test_two_tunes_into_one_folder_are_refused(tmp_path, capsys):
    prob = _problem(tmp_path)
    out = tmp_path / "P"
    with OutputLock(out, "tune") as lock:
        assert main(["tune", str(prob), "--out", str(out)]) == 2
        one_line_error(capsys, "in use by another ehss tune", str(lock.path))
    assert not lock.path.exists() and not (out / "best.json").exists()


def test_a_fresh_rerun_removes_the_earlier_robust_runs_files(tmp_path, capsys):
    robust = tmp_path / "r.json"
    robust.write_text(json.dumps(small(unc=True)))
    out = tmp_path / "P"
    assert main(["tune", str(robust), "--out", str(out), "--cycles", "1"]) == 0
    assert (out / "out_of_sample.json").exists() and (out / "optimizer_nominal.ckpt.npz").exists()
    assert main(["tune", str(_problem(tmp_path)), "--out", str(out), "--cycles", "1"]) == 0
    assert not (out / "out_of_sample.json").exists()
    assert not (out / "optimizer_nominal.ckpt.npz").exists()


def test_an_unreadable_resolved_problem_is_not_called_another_problem(tmp_path, capsys):
    prob, out, _ = _tuned(tmp_path, capsys)
    (out / "problem.resolved.json").write_bytes(b"\xff\xfe{")
    assert main(["tune", str(prob), "--out", str(out), "--resume"]) == 2
    line = one_line_error(capsys, "cannot be read", "problem.resolved.json")
    assert "another problem" not in line


def test_a_problem_files_scheduler_needs_an_opt_in(tmp_path, capsys):
    d = small(updating="deferred")
    d["execution"] = {"scheduler": "tcp://127.0.0.1:1"}
    prob = tmp_path / "s.json"
    prob.write_text(json.dumps(d))
    out = tmp_path / "P"
    assert main(["tune", str(prob), "--out", str(out)]) == 2
    one_line_error(capsys, "execution.scheduler", "--scheduler-from-problem")
    assert not out.exists()


@pytest.mark.parametrize("kind", ["scalar", "pareto"])
def test_an_unreachable_scheduler_is_one_line_within_its_timeout(tmp_path, capsys, kind):
    pytest.importorskip("distributed")
    examples = Path(__file__).resolve().parents[1] / "examples"
    prob = _problem(tmp_path) if kind == "scalar" else examples / "pareto.toml"
    out = tmp_path / "P"
    t0 = time.monotonic()
    argv = ["tune", str(prob), "--out", str(out), "--scheduler", "tcp://127.0.0.1:1",
            "--scheduler-timeout", "1"]  # fmt: skip
    assert main(argv) == 2
    assert time.monotonic() - t0 < 20  # the timeout and the start, never a hang
    one_line_error(capsys, "--scheduler 'tcp://127.0.0.1:1'", "within 1 s",
                   "--scheduler-timeout")  # fmt: skip
    assert not out.exists()


def test_differential_evolution_refuses_workers_and_resume(tmp_path, capsys):
    prob = _problem(tmp_path, method="differential_evolution", updating="deferred")
    out = tmp_path / "P"
    assert main(["tune", str(prob), "--out", str(out), "--resume"]) == 2
    one_line_error(capsys, "differential_evolution", "--resume")
    assert main(["tune", str(prob), "--out", str(out), "--workers", "2"]) == 2
    one_line_error(capsys, "differential_evolution", "--workers 1")
    assert not out.exists()


def test_a_symlink_in_the_tune_folder_is_not_followed(tmp_path, capsys):
    prob, out, _ = _tuned(tmp_path, capsys)
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    (out / "best.json").unlink()
    (out / "best.json").symlink_to(victim)
    assert main(["tune", str(prob), "--out", str(out)]) == 2
    one_line_error(capsys, "symbolic link")
    assert victim.read_text() == "keep"


# --------------------------------------------------------------------- truncated normal far out
U = np.array([1e-12, 1e-6, 0.01, 0.25, 0.5, 0.75, 0.99, 1 - 1e-9])


@pytest.mark.parametrize(
    ("mean", "std", "low", "high"),
    [(590.0, 1.0, 700.0, 800.0), (910.0, 1.0, 700.0, 800.0), (0.0, 1.0, 40.0, 1e6)],
)
def test_a_truncated_normal_far_from_its_box_follows_the_truncated_density(mean, std, low, high):
    from scipy.stats import truncnorm

    from ehss.uncertainty.space import TruncatedNormal

    d = TruncatedNormal(mean, std, low, high)
    want = mean + std * truncnorm.ppf(U, (low - mean) / std, (high - mean) / std)
    np.testing.assert_allclose(d.ppf(U), want, rtol=1e-12)
    near = low if mean < low else high  # all the mass sits at the edge next to the mean
    assert np.all(np.abs(d.ppf(U[1:-1]) - near) < 0.5 * std)


def test_truncated_normal_near_its_box_matches_scipy():
    from scipy.stats import truncnorm

    from ehss.uncertainty.space import TruncatedNormal

    for mean, std, low, high in [(0.0, 1.0, -1.0, 2.0), (0.0, 1.0, 3.0, 9.0), (5.0, 2, -9.0, 1.0)]:
        want = mean + std * truncnorm.ppf(U, (low - mean) / std, (high - mean) / std)
        np.testing.assert_allclose(TruncatedNormal(mean, std, low, high).ppf(U), want, rtol=1e-7)


def test_a_far_truncated_normal_scenario_set_draws_near_the_edge():
    from ehss.plant import plant_from_name
    from ehss.uncertainty.spec import uncertainty_from_dict

    plant = plant_from_name("vibrator-ground")
    spec = uncertainty_from_dict(
        {"sampler": "mc", "n": 64, "seed": 3,
         "parameter": [{"name": "params.mass", "distribution": "truncated-normal",
                        "mean": 30.0, "std": 0.1, "low": 60.0, "high": 80.0}]},
        plant,
    )  # fmt: skip
    values = spec.sample().values[:, 0]
    assert values.min() >= 60.0 and values.max() < 60.01


# --------------------------------------------------------------------- identify: units, fits
RECORD = Path(__file__).resolve().parents[1] / "examples" / "identification_record.csv"


def _record_text(scale_t: float = 1.0, scale_u: float = 1.0) -> str:
    lines = RECORD.read_text().splitlines()
    head = lines[0].split(",")
    it, iu = head.index("t_s"), head.index("u_A")
    rows = []
    for line in lines[1:]:
        cells = line.split(",")
        cells[it] = repr(float(cells[it]) * scale_t)
        cells[iu] = repr(float(cells[iu]) * scale_u)
        rows.append(",".join(cells))
    return "\n".join([lines[0], *rows]) + "\n"


@pytest.mark.parametrize(
    ("scale_t", "scale_u", "needles"),
    [(1.0, 1e5, ("u_A", "mA", "amperes")), (1000.0, 1.0, ("t_s", "sample period", "ms"))],
)
def test_identify_names_a_record_in_the_wrong_units(tmp_path, capsys, scale_t, scale_u, needles):
    rec = tmp_path / "r.csv"
    rec.write_text(_record_text(scale_t, scale_u))
    out = tmp_path / "o"
    assert main(["identify", str(rec), "--params", "mass", "--out", str(out)]) == 2
    one_line_error(capsys, *needles)
    assert not out.exists()


def test_identify_on_a_current_in_ma_is_a_failed_fit_with_the_reason(tmp_path, capsys):
    rec = tmp_path / "r.csv"
    rec.write_text(_record_text(1.0, 1000.0))  # 0.7 "A": plausible, yet 1000 x too strong
    out = tmp_path / "o"
    rc = main(["identify", str(rec), "--params", "mass", "--sources", "2", "--cycles", "1",
               "--out", str(out)])  # fmt: skip
    fit = json.loads((out / "fit.json").read_text())
    assert rc == 1 and fit["success"] is False
    assert "failed" in fit["message"] and "units" in fit["message"]


def test_identify_names_a_gap_in_the_record(tmp_path, capsys):
    from ehss.analysis.identify import check_record

    t = np.arange(200) * 1e-3
    t[100:] += 0.5
    cols = {"t_s": t, "u_A": np.zeros(200), "x_m": np.zeros(200)}
    with pytest.raises(ValueError, match=r"row 101 .*a gap of 0.501 s in t_s"):
        check_record(cols, "rec")


def test_identify_reads_a_record_with_a_byte_order_mark(tmp_path):
    from ehss.analysis.identify import load_record

    rec = tmp_path / "bom.csv"
    rec.write_bytes(b"\xef\xbb\xbf" + RECORD.read_bytes())
    assert load_record(rec).t.size == load_record(RECORD).t.size


def test_a_binary_record_is_named(tmp_path, capsys):
    rec = tmp_path / "bin.csv"
    rec.write_bytes(bytes(range(256)) * 8)
    assert main(["identify", str(rec), "--params", "mass", "--out", str(tmp_path / "o")]) == 2
    one_line_error(capsys, str(rec), "UTF-8")


def test_a_diverged_or_singular_fit_is_a_failure_with_the_reason():
    from ehss.analysis.identify import _identifiability, _meaningless

    assert "diverged" in _meaningless({"x_m": float("nan")}, float("nan"), np.zeros(1))
    assert "singular" in _meaningless({"x_m": 1e-3}, 1e-6, np.array([np.nan]))
    assert _meaningless({"x_m": 1e-3}, 1e-6, np.array([1.0])) == ""
    corr = np.array([[1.0, 0.99995], [0.99995, 1.0]])
    note = _identifiability(["a", "b"], np.array([1.0, 2.0]), np.array([0.5, -1.0]),
                            np.array([1.5, 5.0]), corr)  # fmt: skip
    assert "a and b correlate +1.0000" in note and "interval of b contains 0" in note


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--bounds", "mass=-10:80"], "cannot be negative"),
        (["--bounds", "mass=80:10"], "LO < HI"),
        (["--rel-bounds", "1.5"], "--rel-bounds"),
        (["--rel-bounds", "-0.5"], "--rel-bounds"),
        (["--seed", "-1"], "--seed"),
    ],
)
def test_identify_refuses_bad_boxes_and_options(tmp_path, capsys, extra, needle):
    out = tmp_path / "o"
    assert main(["identify", str(RECORD), "--params", "mass", *extra, "--out", str(out)]) == 2
    one_line_error(capsys, needle)
    assert not out.exists()


# --------------------------------------------------------------------- identify / frequency: writes
IDENTIFY = ["identify", str(RECORD), "--params", "mass", "--sources", "2", "--cycles", "1"]
FREQ = ["frequency-response", "--controller", "sliding-mode", "--freqs", "20,100",
        "--settle-periods", "1", "--fit-periods", "1", "--settle-time", "0.1"]  # fmt: skip


@pytest.mark.parametrize(("argv", "name"), [(IDENTIFY, "fit.json"), (FREQ, "bode.png")])
def test_a_symlink_planted_in_out_is_not_written_through(tmp_path, capsys, argv, name):
    out = tmp_path / "out" / "I"
    out.mkdir(parents=True)
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    (out / name).symlink_to(Path("../../victim.txt"))
    assert main([*argv, "--out", str(out)]) == 2
    one_line_error(capsys, "symbolic link", name)
    assert victim.read_text() == "keep"


@pytest.mark.parametrize(
    ("argv", "module", "plot"),
    [(IDENTIFY, "ehss.analysis.plots", "plot_fit"), (FREQ, "ehss.analysis.plots", "plot_bode")],
)
def test_a_full_disk_on_a_rerun_keeps_the_earlier_files(tmp_path, capsys, monkeypatch, argv,
                                                       module, plot):  # fmt: skip
    import importlib

    out = tmp_path / "o"
    assert main([*argv, "--out", str(out)]) == 0
    before = snapshot(out)
    capsys.readouterr()

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(importlib.import_module(module), plot, full)
    assert main([*argv, "--out", str(out)]) == 2
    one_line_error(capsys, "No space left")
    assert snapshot(out) == before


def test_frequency_response_with_every_point_failed_is_not_success(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["frequency-response", "--controller", "sliding-mode", "--freqs", "600,700",
               "--settle-periods", "1", "--fit-periods", "1", "--settle-time", "0.1",
               "--out", str(out)])  # fmt: skip
    assert rc == 1
    ehss_line(capsys, "every one of the 2 points failed")
    assert (out / "summary.json").exists()


# --------------------------------------------------------------------- silent acceptance, sizes
def test_a_gains_file_missing_a_gain_names_it(tmp_path):
    from ehss.tuning.gains import read_gains_file

    g = tmp_path / "best.json"
    g.write_text(json.dumps({"controller": "adaptive-backstepping", "gains": {"lam": 12.0}}))
    with pytest.warns(UserWarning, match="no gain gamma_a"):
        gains, _ = read_gains_file(g, "adaptive-backstepping")
    assert gains == {"lam": 12.0}
    g.write_text(json.dumps({"controller": "adaptive-backstepping", "gains": {}}))
    with pytest.raises(ValueError, match="no gain of controller"):
        read_gains_file(g, "adaptive-backstepping")


def test_best_json_settings_of_another_variant_are_refused(tmp_path, capsys):
    prob = _problem(tmp_path)
    out = tmp_path / "P"
    assert main(["tune", str(prob), "--out", str(out), "--cycles", "1"]) == 0
    best = json.loads((out / "best.json").read_text())
    best["settings"]["variant"] = "paper"
    (out / "best.json").write_text(json.dumps(best))
    capsys.readouterr()
    sim = tmp_path / "S"
    assert main(["simulate", "--problem", str(prob), "--gains", str(out / "best.json"),
                 "--out", str(sim)]) == 2  # fmt: skip
    one_line_error(capsys, "settings.variant", "paper")
    assert not sim.exists()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"colony_size": 2_000_000_000}, "n_sources must be <= 1000000"),
        ({"bounds": [(-1e308, 1e308)]}, "finite width"),
    ],
)
def test_the_colony_and_its_box_are_checked_up_front(kwargs, match):
    from ehss.optimize import bee_colony

    args = {"bounds": [(0.0, 1.0)], "max_cycles": 1, **kwargs}
    with pytest.raises(ValueError, match=match):
        bee_colony(lambda x: float(x[0]), **args)


def test_an_objective_returning_a_bool_is_a_recorded_failure():
    from ehss.optimize._backends import SafeObjective

    value, why = SafeObjective(lambda x: True)(np.zeros(1))
    assert value == float("inf") and "bool" in why


def test_refine_must_be_an_integer():
    from ehss.controllers import AdaptiveBackstepping
    from ehss.plant import plant_from_name
    from ehss.simulate import simulate

    with pytest.raises(ValueError, match=r"refine must be an integer >= 1, got 2.5"):
        simulate(plant_from_name("vibrator-ground"), AdaptiveBackstepping(), "step:0.2",
                 refine=2.5)  # fmt: skip


def test_a_scenario_set_too_large_is_refused_before_any_allocation(tmp_path, capsys):
    from ehss.uncertainty.samplers import MAX_SCENARIOS, _check_n

    with pytest.raises(ValueError, match="must be <= 1_000_000"):
        _check_n(10**9, "lhs")
    assert _check_n(MAX_SCENARIOS, "lhs") == MAX_SCENARIOS


def test_simulate_max_steps_is_an_option_and_checked(tmp_path, capsys):
    out = tmp_path / "S"
    assert main(["simulate", "--max-steps", "0", "--out", str(out)]) == 2
    one_line_error(capsys, "--max-steps", "integer >= 1")
    assert not out.exists()
    assert main(["simulate", "--t-final", "0.2", "--max-steps", "10", "--out", str(out)]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert "step budget" in summary["message"]
    assert summary["metrics"]["late_max_abs_e1"] is None  # ended before the late window


def test_a_damaged_numba_cache_is_cleared_with_a_hint(monkeypatch, capsys):
    import pickle
    from types import SimpleNamespace

    from ehss import _numba_cache
    from ehss.cli.common import run_guarded

    code = compile("def load():\n    raise pickle.UnpicklingError('invalid load key')\n",
                   "/site-packages/numba/core/caching.py", "exec")  # fmt: skip
    ns = {"pickle": pickle}
    exec(code, ns)
    cleared = []
    monkeypatch.setattr(_numba_cache, "clear", lambda: cleared.append(1) or 3)
    command = SimpleNamespace(run=lambda args: ns["load"]())
    assert run_guarded(command, SimpleNamespace()) == 2
    one_line_error(capsys, "numba", "damaged", "3 file(s) were removed", "rerun")
    assert cleared == [1]
    # any other exception is not taken for a damaged cache
    other = SimpleNamespace(run=lambda args: (_ for _ in ()).throw(EOFError("x")))
    with pytest.raises(EOFError):
        run_guarded(other, SimpleNamespace())


def test_a_function_from_standard_input_is_refused_for_a_process_pool():
    import subprocess
    import sys

    script = ("from ehss.optimize import bee_colony\n"
              "def f(x):\n    return float(x[0] ** 2)\n"
              "try:\n    bee_colony(f, [(0.0, 1.0)], max_cycles=1, workers=2, "
              "updating='deferred')\n"
              "except ValueError as exc:\n    print('REFUSED', exc)\n")  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    p = subprocess.run([sys.executable, "-"], input=script, capture_output=True, text=True,
                       env=env, timeout=300)  # fmt: skip
    assert "REFUSED" in p.stdout and "standard input" in p.stdout, p.stdout + p.stderr
    assert "Traceback" not in p.stderr


def test_frequency_response_names_its_own_options_for_a_run_too_long(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["frequency-response", "--freqs", "1e-4,1", "--out", str(out)]) == 2
    line = one_line_error(capsys, "--freqs", "--settle-periods")
    assert "--refine" not in line and "--t-final" not in line
    assert not out.exists()


def test_a_binary_uncertainty_file_is_named(tmp_path):
    from ehss.plant import plant_from_name
    from ehss.uncertainty.spec import load_uncertainty

    f = tmp_path / "u.toml"
    f.write_bytes(bytes(range(256)))
    with pytest.raises(ValueError, match=r"u\.toml: cannot read the uncertainty spec: not UTF-8"):
        load_uncertainty(f, plant_from_name("vibrator-ground"))


def test_caps_with_nan_are_named_as_nan_not_as_a_shape():
    from ehss.controllers import AdaptiveBackstepping
    from ehss.plant import plant_from_name
    from ehss.simulate import simulate_batch

    with pytest.raises(ValueError, match="NaN at row 0"):
        simulate_batch(plant_from_name("vibrator-ground"), AdaptiveBackstepping(), "step:0.2",
                       [[12.0, 1e-9]], caps=[float("nan")])  # fmt: skip


def test_a_piped_tune_logs_its_progress():
    from types import SimpleNamespace

    from ehss.tuning.run import cycle_log

    lines = []
    cb = cycle_log(lines.append, every_s=0.0)
    assert cb(SimpleNamespace(nit=3, fun=0.25, nfev=60)) is False
    assert lines == ["cycle 3: best cost 0.25 after 60 evaluations"]


def _dead_pid() -> int:
    import subprocess
    import sys

    return int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                              capture_output=True, text=True).stdout)  # fmt: skip


def test_temporaries_and_staging_folders_of_a_killed_run_are_removed(tmp_path):
    dead = _dead_pid()
    (tmp_path / f".timeseries.csv.{dead}.abc123.tmp").write_bytes(b"x" * 100)
    (tmp_path / f".robustness-{dead}-q1w2").mkdir()
    mine = tmp_path / f".result.json.{os.getpid()}.zz.tmp"
    mine.write_text("in progress")
    with io.OutputSet(tmp_path, last="result.json") as files:
        files.write_json("result.json", {"ok": True})
    assert not (tmp_path / f".timeseries.csv.{dead}.abc123.tmp").exists()
    assert mine.exists()  # a live process's temporary is not touched
    assert io.clean_stale(tmp_path, (".robustness-*",)) == 1
    assert not (tmp_path / f".robustness-{dead}-q1w2").exists()


def test_an_absurd_amplitude_fails_every_point_without_a_nan_range(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["frequency-response", "--controller", "sliding-mode", "--freqs", "20,100",
               "--amplitude", "1e6", "--settle-periods", "1", "--fit-periods", "1",
               "--settle-time", "0.1", "--out", str(out)])  # fmt: skip
    assert rc == 1
    line = ehss_line(capsys, "every one of the 2 points failed")
    assert "nan" not in line.lower()
    summary = json.loads((out / "summary.json").read_text())
    assert all(p["lag_deg"] is None for p in summary["phase_lag_deg"])


def test_phase_at_outside_the_frequencies_is_refused_before_the_work(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["frequency-response", "--freqs", "20,100", "--phase-at", "500",
                 "--out", str(out)]) == 2  # fmt: skip
    one_line_error(capsys, "--phase-at 500", "--freqs")
    assert not out.exists()


def test_pool_workers_leave_ctrl_c_to_the_parent():
    import signal

    from ehss.optimize._backends import _ignore_sigint

    old = signal.getsignal(signal.SIGINT)
    try:
        _ignore_sigint()
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)


def test_a_huge_colony_is_refused_before_the_tune_folder_changes(tmp_path, capsys):
    prob = _problem(tmp_path)
    out = tmp_path / "P"
    assert main(["tune", str(prob), "--out", str(out), "--colony", "2000000000"]) == 2
    one_line_error(capsys, "n_sources must be <= 1000000")
    assert not out.exists()


def test_simulate_batch_records_gains_the_controller_refuses():
    """A negative gamma_a in a batch is a recorded failure (Status.INVALID, Obj inf), not a
    run scored as ok; the other rows are the same as without it."""
    from ehss.controllers import controller_from_name
    from ehss.kernels import Status
    from ehss.plant import plant_from_name
    from ehss.simulate import simulate_batch

    c = controller_from_name("adaptive-backstepping")
    plant = plant_from_name("vibrator-ground")
    good = np.array([[13.5585, 1e-10], [16.0, 1e-9]])
    mixed = np.array([[13.5585, 1e-10], [13.5585, -1e-9], [16.0, 1e-9]])
    a = simulate_batch(plant, c, "step:0.2", good)
    b = simulate_batch(plant, c, "step:0.2", mixed)
    assert b.status[1] == int(Status.INVALID) and not b.success[1]
    assert b.objective[1] == np.inf
    assert np.array_equal(b.objective[[0, 2]], a.objective)
    assert "refuses" in b.messages()[1]


def test_resuming_a_checkpoint_under_another_seed_is_refused(tmp_path):
    """A bee colony checkpoint resumed with another integer seed would continue the old
    random stream: refused, naming the seed; the same seed resumes."""
    from ehss.optimize import bee_colony

    def f(x):
        return float(np.sum(x**2))

    ck = tmp_path / "c.npz"
    bee_colony(f, [(-1, 1), (-1, 1)], n_sources=4, max_cycles=3, rng=1, checkpoint=ck)
    with pytest.raises(ValueError, match="seed=1"):
        bee_colony(f, [(-1, 1), (-1, 1)], n_sources=4, max_cycles=5, rng=2, checkpoint=ck,
                   resume=True)  # fmt: skip
    r = bee_colony(f, [(-1, 1), (-1, 1)], n_sources=4, max_cycles=5, rng=1, checkpoint=ck,
                   resume=True)  # fmt: skip
    assert r.nit == 5


def test_sliding_mode_past_its_step_budget_says_how_many_steps_it_needs(tmp_path):
    """The continuous sliding mode runs fixed RK4 steps; a horizon past the step budget is
    refused before the first step, and the line says how many steps it needs and which
    option raises the budget (no made-up peak current)."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "ehss", "simulate", "--controller",
                           "sliding-mode", "--t-final", "60", "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)  # fmt: skip
    assert "FAILED at t = 0 s" in proc.stdout, proc.stdout + proc.stderr
    assert "6000000 steps" in proc.stdout and "--max-steps" in proc.stdout
    assert "peak |u| = n/a" in proc.stdout


def test_identify_reports_its_progress(tmp_path):
    """identify says what it fits before the work starts and when the ABC stage ends, so a
    long record is not mistaken for a hang."""
    import subprocess
    import sys
    from pathlib import Path

    record = Path(__file__).resolve().parents[1] / "examples" / "identification_record.csv"
    proc = subprocess.run([sys.executable, "-m", "ehss", "identify", str(record), "--params",
                           "bulk_modulus", "--sources", "4", "--cycles", "2", "--out",
                           str(tmp_path / "o")], capture_output=True, text=True)  # fmt: skip
    assert proc.returncode in (0, 1), proc.stderr
    assert "identify: 600 samples" in proc.stderr or "samples over" in proc.stderr
    assert "ABC done" in proc.stderr


def test_scenario_batches_in_chunks_equal_one_call(monkeypatch):
    """A scenario study runs its batch in chunks of scenarios (so Ctrl-C acts between
    compiled calls); the metrics, statuses and envelopes are those of one call."""
    import dataclasses
    from pathlib import Path

    from ehss.controllers import controller_from_name
    from ehss.plant import plant_from_name
    from ehss.references import parse_reference
    from ehss.uncertainty import run as R
    from ehss.uncertainty.spec import load_uncertainty

    plant = plant_from_name("vibrator-ground")
    root = Path(__file__).resolve().parents[1]
    ss = load_uncertainty(root / "examples" / "uncertainty.toml", plant).sample()
    ctrl = {"pid": controller_from_name("pid")}
    refs = {"step": parse_reference("step:0.2")}
    monkeypatch.setattr(R, "CHUNK", 7)
    a = R.run_scenarios(ctrl, plant, ss, refs, envelopes=True)
    monkeypatch.setattr(R, "CHUNK", 10**9)
    b = R.run_scenarios(ctrl, plant, ss, refs, envelopes=True)
    assert np.array_equal(a.metrics, b.metrics, equal_nan=True)
    assert np.array_equal(a.status, b.status)
    ea, eb = a.envelopes[("pid", "step")]["e1"], b.envelopes[("pid", "step")]["e1"]
    for f in dataclasses.fields(ea):
        va, vb = getattr(ea, f.name), getattr(eb, f.name)
        if isinstance(va, np.ndarray):
            assert np.array_equal(va, vb, equal_nan=True), f.name
