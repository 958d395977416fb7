"""``ehss robustness`` and ``ehss.uncertainty.robustness_study``.

Tiny sets (4-8 scenarios) and a 0.3 s horizon keep every case under a few seconds.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from ehss import uncertainty as unc
from ehss.cli import main
from ehss.controllers import controller_from_name
from ehss.objective import Objective
from ehss.plant import Disturbance, plant_from_name
from ehss.references import parse_reference
from ehss.simulate import Integrator, simulate_batch
from ehss.tuning import read_gains_file

T_FINAL = 0.3
SHORT = ["--t-final", str(T_FINAL)]
PLANT = plant_from_name("vibrator-ground", disturbance=Disturbance(offset=0.1))
TOML_2 = """
[uncertainty]
sampler = "lhs"
n = 4
seed = 11
[[uncertainty.parameter]]
name = "params.mass"
relative = 0.2
[[uncertainty.parameter]]
name = "params.bulk_modulus"
relative = 0.2
"""


def _reject(const):
    raise AssertionError(f"non-strict JSON constant {const}")


def strict(path: Path):
    return json.loads(Path(path).read_text(), parse_constant=_reject)


def read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def column(path: Path, name: str) -> np.ndarray:
    header, rows = read_csv(path)
    j = header.index(name)
    return np.array([float(r[j]) if r[j] else math.inf for r in rows])


@pytest.fixture
def spec(tmp_path) -> Path:
    p = tmp_path / "u.toml"
    p.write_text(TOML_2)
    return p


@pytest.fixture
def gains_file(tmp_path) -> Path:
    p = tmp_path / "best.json"
    p.write_text(
        json.dumps(
            {
                "controller": "adaptive-backstepping",
                "gains": {"lam": 16.0, "gamma_a": 1e-10},
                "settings": {"variant": "paper"},
            }
        )
    )
    return p


def run_cli(args, out: Path) -> int:
    return main(["robustness", *SHORT, *args, "--out", str(out)])


def one_line_error(capsys, *needles):
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("[ehss ")]
    assert len(lines) == 1, err
    assert lines[0].startswith("ehss: error: ") and "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


# ------------------------------------------------------------------------- end to end
def test_command_end_to_end(tmp_path, spec, gains_file, capsys):
    import matplotlib.image as mpimg

    out = tmp_path / "out"
    args = [
        "--controller",
        "adaptive-backstepping",
        "--gains",
        str(gains_file),
        "--controller",
        "backstepping",
        "--set",
        "lam=5",
        "--uncertainty",
        str(spec),
        "--reference",
        "step:0.2",
        "--reference",
        "sine:0.05",
    ]
    assert run_cli(args, out) == 0
    assert "adaptive-backstepping on step:0.2: Obj median" in capsys.readouterr().out
    summary = strict(out / "summary.json")
    strict(out / "envelopes.json")
    s_set, cols = unc.read_json(out / "scenarios.json")
    assert len(s_set) == 4 and s_set.names == ("params.mass", "params.bulk_modulus")
    ctrls = summary["controllers"]
    assert list(ctrls) == ["adaptive-backstepping", "backstepping"]
    assert ctrls["adaptive-backstepping"]["gains"] == {"lam": 16.0, "gamma_a": 1e-10}
    assert ctrls["backstepping"]["gains"]["lam"] == 5.0
    assert summary["peak_rss_MiB"] > 50 and summary["n_runs"] == 2 * 2 * 4
    header, rows = read_csv(out / "metrics.csv")
    assert header[:4] == ["scenario", "label", "params.mass [kg]", "params.bulk_modulus [Pa]"]
    assert "backstepping|sine:0.05|late_max_abs_e1" in header and len(rows) == 4
    # the summary is computed from the per-scenario values written beside it
    obj = column(out / "metrics.csv", "backstepping|step:0.2|objective")
    st = summary["summary"]["backstepping"]["step:0.2"]["objective"]
    assert st["mean"] == pytest.approx(obj.mean(), rel=1e-12)
    assert st["q95"] == pytest.approx(np.quantile(obj, 0.95), rel=1e-12)
    assert st["worst"] == obj.max() and st["failure_rate"] == 0.0
    np.testing.assert_array_equal(cols["backstepping|step:0.2|objective"], obj)
    # a stiffer loop (lam 16 vs 5) tracks the step better in every scenario
    obj_abc = column(out / "metrics.csv", "adaptive-backstepping|step:0.2|sum_e1_sq")
    assert (obj_abc < column(out / "metrics.csv", "backstepping|step:0.2|sum_e1_sq")).all()
    sens = summary["sensitivity"]["backstepping"]["step:0.2"]["objective"]
    assert sens["method"] == "spearman" and len(sens["rho"]) == 2
    figures = sorted((out / "figures").glob("*.png"))
    # 2 refs x 2 ECDF metrics + 2 x 2 envelopes + 2 x 2 sensitivity
    assert len(figures) == 12
    for f in figures:
        img = mpimg.imread(f)
        assert img.ndim == 3 and img.shape[0] > 100
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 12 and "http" not in html.split("<body>")[1]
    md = (out / "report.md").read_text()
    assert "Reference sine:0.05" in md and "peak resident memory" in md
    assert not list(out.glob(".robustness-*"))  # the staging folder is gone


def test_common_random_numbers_across_controllers(tmp_path, spec, gains_file):
    both, solo = tmp_path / "both", tmp_path / "solo"
    assert (
        run_cli(
            [
                "--controller",
                "backstepping",
                "--controller",
                "adaptive-backstepping",
                "--gains",
                str(gains_file),
                "--uncertainty",
                str(spec),
            ],
            both,
        )
        == 0
    )
    assert (
        run_cli(
            [
                "--controller",
                "adaptive-backstepping",
                "--gains",
                str(gains_file),
                "--uncertainty",
                str(spec),
            ],
            solo,
        )
        == 0
    )
    s_both, c_both = unc.read_json(both / "scenarios.json")
    s_solo, c_solo = unc.read_json(solo / "scenarios.json")
    assert s_both == s_solo  # one set, saved once, applied to every controller
    key = "adaptive-backstepping|step:0.2|objective"
    np.testing.assert_array_equal(c_both[key], c_solo[key])
    # and scenario i is the same plant for both controllers: each equals its own run there
    ctrl = controller_from_name("backstepping")
    obj = Objective(t_final=T_FINAL, t_late=T_FINAL / 2)
    integ = Integrator(max_steps=20000)
    for i, p in enumerate(s_both.plants(PLANT)):
        one = simulate_batch(
            p, ctrl, "step:0.2", ctrl.gains.to_vector()[None], objective=obj, integrator=integ
        )
        assert c_both["backstepping|step:0.2|objective"][i] == one.objective[0]


def test_same_seed_same_results_other_seed_other_scenarios(tmp_path, spec):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    common = ["--controller", "backstepping", "--uncertainty", str(spec)]
    assert run_cli(common + ["--seed", "3"], a) == 0
    assert run_cli(common + ["--seed", "3"], b) == 0
    assert run_cli(common + ["--seed", "4"], c) == 0
    assert (a / "metrics.csv").read_bytes() == (b / "metrics.csv").read_bytes()
    assert (a / "envelopes.json").read_bytes() == (b / "envelopes.json").read_bytes()
    ha, ra = read_csv(a / "metrics.csv")
    hc, rc = read_csv(c / "metrics.csv")
    assert ha == hc and ra[0][2] != rc[0][2]


def test_zero_width_equals_the_nominal_run_bit_for_bit(tmp_path):
    p = tmp_path / "zero.toml"
    p.write_text(TOML_2.replace("relative = 0.2", "relative = 0.0"))
    out = tmp_path / "out"
    assert (
        run_cli(
            [
                "--controller",
                "adaptive-backstepping",
                "--set",
                "lam=16",
                "--uncertainty",
                str(p),
                "--n",
                "3",
            ],
            out,
        )
        == 0
    )
    ctrl = controller_from_name("adaptive-backstepping", lam=16.0)
    obj = Objective(t_final=T_FINAL, t_late=T_FINAL / 2)
    nominal = simulate_batch(
        PLANT,
        ctrl,
        "step:0.2",
        ctrl.gains.to_vector()[None],
        objective=obj,
        integrator=Integrator(max_steps=20000),
        grid=True,
    )
    from ehss.objective import METRIC_INDEX

    _, cols = unc.read_json(out / "scenarios.json")
    for m in unc.COST_METRICS:
        want = nominal.metrics[0, METRIC_INDEX[m]]
        assert (cols[f"adaptive-backstepping|step:0.2|{m}"] == want).all(), m
    env = strict(out / "envelopes.json")["envelopes"]["adaptive-backstepping|step:0.2"]
    e1 = nominal.x_grid[0] - parse_reference("step:0.2")(nominal.t_grid)[0]
    assert env["e1"]["median"] == e1.tolist() and env["e1"]["q05"] == e1.tolist()
    assert env["u"]["worst"] == nominal.u_grid[0].tolist()


# ---------------------------------------------------------------------------- sensitivity
def test_sensitivity_sobol_for_saltelli_spearman_otherwise(tmp_path, spec):
    sal, lhs = tmp_path / "sal", tmp_path / "lhs"
    assert (
        run_cli(
            [
                "--controller",
                "backstepping",
                "--uncertainty",
                str(spec),
                "--sampler",
                "saltelli",
                "--n",
                "4",
            ],
            sal,
        )
        == 0
    )
    summary = strict(sal / "summary.json")
    assert summary["scenario_set"]["n"] == 4 * (2 + 2)  # Saltelli: n (k + 2) rows
    s = summary["sensitivity"]["backstepping"]["step:0.2"]["objective"]
    assert s["method"] == "sobol" and s["rho"] is None
    assert all(v is not None for v in s["first"] + s["total"])
    assert set(s["ranking"]) == {"params.mass", "params.bulk_modulus"}
    # the ranking is the order of the total-order indices
    total = dict(zip(s["names"], s["total"], strict=True))
    assert total[s["ranking"][0]] >= total[s["ranking"][1]]
    assert run_cli(["--controller", "backstepping", "--uncertainty", str(spec)], lhs) == 0
    s = strict(lhs / "summary.json")["sensitivity"]["backstepping"]["step:0.2"]["objective"]
    assert s["method"] == "spearman" and s["first"] is None
    set_, cols = unc.read_json(lhs / "scenarios.json")
    from scipy.stats import spearmanr

    y = cols["backstepping|step:0.2|objective"]
    for j in range(len(s["names"])):
        assert s["rho"][j] == pytest.approx(spearmanr(set_.values[:, j], y).statistic)


def test_failures_are_counted_with_reasons(tmp_path):
    p = tmp_path / "ps.toml"
    p.write_text(
        '[uncertainty]\nsampler = "corners"\n[[uncertainty.parameter]]\n'
        'name = "params.supply_pressure"\ndistribution = "discrete"\n'
        "values = [2e5, 3e7]\n"
    )
    out = tmp_path / "out"
    res = unc.robustness_study(
        {"BSC": controller_from_name("backstepping")},
        PLANT,
        unc.load_uncertainty(p, PLANT).sample(),
        ["step:0.2"],
        objective=Objective(t_final=T_FINAL, t_late=0.15),
        out=out,
    )
    st = strict(out / "summary.json")["summary"]["BSC"]["step:0.2"]["objective"]
    assert st["n_failed"] == 1 and st["failure_rate"] == 0.5 and st["worst"] is None
    assert list(st["failure_reasons"]) == [res.results.messages("BSC", "step:0.2")[0]]
    assert "1 of 2 runs failed" in (out / "report.md").read_text()


# ------------------------------------------------------------------------------ gains files
def test_gains_reader_forms(tmp_path):
    p = tmp_path / "g.json"
    p.write_text(
        json.dumps(
            {
                "variant": "certainty-equivalence",
                "best": {"objective": 2.1, "lam": 13.5, "gamma_a": 2e-10},
            }
        )
    )
    gains, settings = read_gains_file(p, "adaptive-backstepping")
    assert gains == {"lam": 13.5, "gamma_a": 2e-10}
    assert settings == {"variant": "certainty-equivalence"}
    # a settings table as ehss simulate writes it (controller settings nested, tuples as lists)
    ctrl = controller_from_name("adaptive-backstepping", lam=12.0)
    p.write_text(
        json.dumps(
            {
                "controller": "adaptive-backstepping",
                "gains": {"lam": 12.0},
                "settings": {"plant": "x", "controller": ctrl.settings()},
            }
        )
    )
    gains, settings = read_gains_file(p, "adaptive-backstepping")
    again = controller_from_name("adaptive-backstepping", **settings, **gains)
    assert again == ctrl


def test_from_reproduce_reads_table2(tmp_path, spec):
    res_dir = tmp_path / "results"
    for variant, lam in (("paper", 16.0), ("certainty-equivalence", 9.0)):
        d = res_dir / "table2" / variant
        d.mkdir(parents=True)
        (d / "summary.json").write_text(
            json.dumps(
                {"variant": variant, "best": {"objective": 2.0, "lam": lam, "gamma_a": 1e-10}}
            )
        )
    out = tmp_path / "out"
    assert (
        run_cli(
            [
                "--controller",
                "adaptive-backstepping",
                "--from-reproduce",
                str(res_dir),
                "--controller",
                "adaptive-backstepping",
                "--from-reproduce",
                str(res_dir),
                "--variant",
                "certainty-equivalence",
                "--uncertainty",
                str(spec),
            ],
            out,
        )
        == 0
    )
    ctrls = strict(out / "summary.json")["controllers"]
    paper = ctrls["adaptive-backstepping (paper)"]
    ce = ctrls["adaptive-backstepping (certainty-equivalence)"]
    assert paper["gains"]["lam"] == 16.0 and paper["settings"]["variant"] == "paper"
    assert ce["gains"]["lam"] == 9.0 and ce["settings"]["variant"] == "certainty-equivalence"


# ------------------------------------------------------------------------------ bad input
BAD_TOML = "[uncertainty\nsampler = 'lhs'\n"


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["--controller", "pidd"], ["--controller must be one of", "'pidd'"]),
        (["--uncertainty", "MISSING.toml"], ["MISSING.toml", "cannot read"]),
        (["--uncertainty", "BAD"], ["not valid TOML"]),
        (["--n", "0"], ["--n must be an integer >= 1", "'0'"]),
        (["--n", "many"], ["--n must be an integer >= 1", "'many'"]),
        (["--sampler", "grid"], ["--sampler must be one of", "'grid'"]),
        (["--sampler", "sobol", "--n", "3"], ["power of 2", "got 3"]),
        (["--seed", "-1"], ["--seed must be an integer >= 0"]),
        (["--gains", "MISSING.json"], ["MISSING.json", "cannot read the gains file"]),
        (["--gains", "NAN"], ["NaN"]),
        (["--gains", "SMC"], ["the gains are for 'sliding-mode'"]),
        (["--from-reproduce", "NODIR"], ["table2/paper/summary.json", "does not exist"]),
        (["--variant", "paper"], ["--variant is the Table 2 variant"]),
        (["--set", "lam=abc"], ["--set lam: expected a number", "'abc'"]),
        (["--reference", "ramp:1"], ["reference kind must be one of", "'ramp'"]),
        (["--t-final", "-1"], ["--t-final must be a finite number > 0"]),
        (["--out", "FILE"], ["--out must be a directory", "which is a file"]),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(args, needles, tmp_path, spec, capsys):
    files = {
        "BAD": tmp_path / "bad.toml",
        "NAN": tmp_path / "nan.json",
        "SMC": tmp_path / "smc.json",
        "FILE": tmp_path / "a-file",
    }
    files["BAD"].write_text(BAD_TOML)
    files["NAN"].write_text('{"gains": {"lam": NaN}}')
    files["SMC"].write_text('{"controller": "sliding-mode", "gains": {"omega": 1}}')
    files["FILE"].write_text("keep me")
    names = {
        "MISSING.toml": str(tmp_path / "MISSING.toml"),
        "MISSING.json": str(tmp_path / "MISSING.json"),
        "NODIR": str(tmp_path / "nodir"),
    }
    args = [str(files[a]) if a in files else names.get(a, a) for a in args]
    if "--uncertainty" not in args:
        args += ["--uncertainty", str(spec)]
    if "--out" in args:
        out = Path(args[args.index("--out") + 1])
        assert main(["robustness", *SHORT, *args]) == 2
        assert out.read_text() == "keep me"
    else:
        out = tmp_path / "out"
        assert run_cli(args, out) == 2
        assert not out.exists()
    one_line_error(capsys, *needles)
