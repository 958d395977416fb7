"""Bad input and faults of the second catalogue (docs/tuning.md, docs/identification.md):
one named error and exit status 2 or a recorded failure; nothing half-written, nothing
outside ``--out``; a folder keeps one whole result.
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import numpy as np
import pytest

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


def test_a_checkpoint_of_another_run_is_refused_before_the_problem_is_rewritten(
    tmp_path, capsys
):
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
