"""The exported FMUs through FMPy (the ehss[fmi] extra): validation, the plant against
ehss.simulate, the controller against a recorded run, no libpython (docs/export.md, "FMUs").
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ehss.controllers import REGISTRY
from ehss.objective import Objective
from ehss.plant import LOAD_MODELS, acceleration_at, plant_from_name
from ehss.references import reference_eval, step
from ehss.simulate import Integrator, simulate

fmpy = pytest.importorskip("fmpy")
pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="needs a C compiler")  # fmt: skip

T = 1e-3  # sample period [s]
REF = step(0.2)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    from ehss.export.fmu import controller_fmu, plant_fmu

    d = tmp_path_factory.mktemp("fmus")
    plant = plant_from_name("vibrator-ground", current_limit=0.05)
    out = {}
    for name in sorted(REGISTRY):
        out[name] = controller_fmu(REGISTRY[name](sample_period=T), plant, d / f"{name}.fmu")
    for ld in LOAD_MODELS:
        out[f"plant:{ld}"] = plant_fmu(plant_from_name(ld, current_limit=0.05),
                                       d / f"plant_{ld}.fmu", name=ld)  # fmt: skip
    return out


@pytest.fixture(scope="module")
def pid_run():
    """A PID run under a zero-order hold with every sample stored; the plant integrated
    with 20 RK4 substeps per period (close to the exact solution the FMU's CVode gives)."""
    plant = plant_from_name("vibrator-ground", current_limit=0.05)
    c = REGISTRY["pid"](sample_period=T)
    res = simulate(plant, c, REF, objective=Objective(t_final=1.0, sample_dt=0.01),
                   integrator=Integrator(zoh_substeps=20), refine=int(round(0.01 / T)))
    assert res.success, res.message
    return plant, c, res


def test_every_exported_fmu_validates(fmus):
    from fmpy.validation import validate_fmu

    for name, path in fmus.items():
        problems = validate_fmu(str(path))
        print(f"{name}: validate_fmu -> {problems}")
        assert problems == [], (name, problems)


def test_fmu_binaries_do_not_link_libpython(fmus, tmp_path):
    readelf = shutil.which("readelf")
    for name, path in fmus.items():
        with zipfile.ZipFile(path) as z:
            bins = [n for n in z.namelist() if n.startswith("binaries/linux64/")]
            assert len(bins) == 1 and bins[0].endswith(".so")
            assert any(n.startswith("sources/") and n.endswith(".c") for n in z.namelist())
            so = tmp_path / f"{name.replace(':', '_')}.so"
            so.write_bytes(z.read(bins[0]))
        if readelf:
            dyn = subprocess.run([readelf, "-d", str(so)], capture_output=True, text=True)
            needed = [ln for ln in dyn.stdout.splitlines() if "(NEEDED)" in ln]
        else:
            needed = [n.decode(errors="replace") for n in _needed(so.read_bytes())]
        assert needed, name
        assert not any("python" in ln for ln in needed), (name, needed)


def _needed(data: bytes):
    """NEEDED entries by a crude scan of the dynamic string table (no readelf)."""
    return [s for s in data.split(b"\0") if s.startswith(b"lib") and b".so" in s]


def test_plant_fmu_under_recorded_current_matches_simulate(fmus, pid_run):
    plant, _c, res = pid_run
    n = len(res.t)
    # piecewise constant u: the value of sample k on [t_k, t_k+1), an input event at each t_k
    rows = [(0.0, res.u[0])]
    for k in range(1, n):
        rows += [(res.t[k], res.u[k - 1]), (res.t[k], res.u[k])]
    signals = np.array(rows, dtype=[("time", np.float64), ("u", np.float64)])
    out = fmpy.simulate_fmu(str(fmus["plant:vibrator-ground"]), stop_time=res.t[-1],
                            input=signals, output_interval=T, relative_tolerance=1e-10,
                            output=["position", "velocity", "pressure"])  # fmt: skip
    t_f = out["time"]
    x_f = np.interp(res.t, t_f, out["position"])
    err = np.max(np.abs(x_f - res.x[:, 0])) / np.max(np.abs(res.x[:, 0]))
    print(f"plant FMU (FMPy CVode, rtol 1e-10) vs ehss.simulate: max |dx| / max |x| = {err:.3g}")
    assert err <= 1e-6


def test_controller_fmu_reproduces_recorded_u(fmus, pid_run):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    plant, c, res = pid_run
    path = fmus["pid"]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    pp = plant.to_vector()
    rp = REF.to_vector()
    inputs = [vr[k] for k in ("position", "velocity", "pressure", "acceleration",
                              "r", "r1", "r2", "r3")]  # fmt: skip
    worst = 0.0
    for k in range(len(res.t) - 1):
        x = res.x[k]
        t = k * T
        acc = acceleration_at(t, x[0], x[1], x[2], pp)
        fmu.setReal(inputs, [x[0], x[1], x[2], acc, *reference_eval(t, rp)])
        u = fmu.getReal([vr["u"]])[0]
        worst = max(worst, abs(u - res.u[k]) / max(abs(res.u[k]), 1e-300))
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=T)
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(unzip, ignore_errors=True)
    print(f"controller FMU vs recorded u: max rel error {worst:.3g}")
    assert worst <= 1e-12


def test_plant_fmu_parameters_have_units(fmus):
    from fmpy import read_model_description

    md = read_model_description(str(fmus["plant:vibrator-ground"]))
    params = [v for v in md.modelVariables if v.causality == "parameter"]
    assert {"mass", "bulk_modulus", "valve_gain", "theta1", "current_limit"} <= {
        v.name for v in params}
    assert all(v.unit for v in params)
    assert {v.name: v.unit for v in params}["bulk_modulus"] == "Pa"


def test_export_plant_command(tmp_path):
    cmd = [sys.executable, "-m", "ehss.export", "plant", "--out", str(tmp_path / "p")]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == [
        f"plant_{ld}.fmu" for ld in sorted(LOAD_MODELS)]
    bad = subprocess.run(cmd[:-1] + [str(tmp_path / "q"), "--load", "granite"],
                         capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and "error:" in bad.stderr and not (tmp_path / "q").exists()
    root = Path(__file__).resolve().parents[1]
    vc = subprocess.run(cmd + ["--plant-file", str(root / "examples/plants/paper.toml")],
                        capture_output=True, text=True)  # fmt: skip
    assert vc.returncode == 0, vc.stderr
    assert (tmp_path / "p" / "plant_valve-cylinder.fmu").exists()
    bad = subprocess.run(cmd[:-1] + [str(tmp_path / "q"), "--plant-file", "nothing.toml"],
                         capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and "error:" in bad.stderr and not (tmp_path / "q").exists()


def _pid_problem():
    from ehss.tuning.problem import problem_from_dict

    return problem_from_dict({
        "plant": {"load": "vibrator-ground", "current_limit": 0.05},
        "references": [{"r": "step:0.2", "weight": 1.0}],
        "controller": {"name": "pid", "settings": {"sample_period": T},
                       "tune": {"kp": {"low": 0.03, "high": 0.14},
                                "ki": {"low": 0.01, "high": 3.0}}},
        "objective": {"t_final": 1.0, "sample_dt": 0.01},
        "optimizer": {"colony": 8, "max_cycles": 4, "seed": 7},
    }, source="<test>")  # fmt: skip


def test_fmu_plant_loop_reproduces_the_compiled_loop(tmp_path):
    from ehss.export.fmu import plant_fmu
    from ehss.export.fmu_plant import FMUPlant, simulate_fmu

    problem = _pid_problem()
    path = plant_fmu(problem.plant, tmp_path / "axis.fmu")
    fp = FMUPlant(path)
    try:
        c = problem.controller
        native = simulate(problem.plant, c, REF, objective=problem.objective)
        m, ok, _ = simulate_fmu(fp, c, REF, problem.objective, plant=problem.plant)
    finally:
        fp.close()
    assert ok and native.success
    rel = abs(m[0] - native.objective) / native.objective
    print(f"FMU loop Obj {m[0]!r} vs compiled {native.objective!r}: rel {rel:.3g}")
    assert rel <= 1e-12


def test_tune_against_exported_plant_fmu_lands_on_the_native_gains(tmp_path):
    from ehss.export.fmu import plant_fmu
    from ehss.export.fmu_plant import FMUPlant, tune_fmu
    from ehss.tuning import solve

    problem = _pid_problem()
    native = solve(problem, [problem.plant])
    fp = FMUPlant(plant_fmu(problem.plant, tmp_path / "axis.fmu"))
    try:
        via = tune_fmu(problem, fp)
    finally:
        fp.close()
    print(f"native x {native.x} fun {native.fun!r}; FMU x {via.x} fun {via.fun!r}")
    assert np.isfinite(native.fun)
    np.testing.assert_allclose(via.x, native.x, rtol=1e-9)
    assert via.fun == pytest.approx(native.fun, rel=1e-9)


def test_fmu_plant_refuses_bad_files(tmp_path, fmus):
    from ehss.export.fmu_plant import FMUError, FMUPlant

    junk = tmp_path / "junk.fmu"
    junk.write_text("not a zip")
    with pytest.raises(FMUError, match="not an FMU"):
        FMUPlant(junk)
    with pytest.raises(FMUError, match="model-exchange"):
        FMUPlant(fmus["pid"])  # a controller: a co-simulation FMU
    with pytest.raises(FMUError, match="lacks the variable"):
        FMUPlant(fmus["plant:nominal"], variables={"position": "rod_position"})


PID_TOML = """
[plant]
load = "vibrator-ground"
current_limit = 0.05
fmu = "{fmu}"
{extra}
[[references]]
r = "step:0.2"

[controller]
name = "pid"
[controller.settings]
sample_period = 0.001
[controller.tune.kp]
low = 0.03
high = 0.14
[controller.tune.ki]
low = 0.01
high = 3.0

[objective]
t_final = 1.0

[optimizer]
colony = 8
max_cycles = 4
seed = 7
"""


def test_export_tune_command_with_a_plant_fmu(tmp_path, fmus):
    from ehss.export.fmu import plant_fmu
    from ehss.tuning import solve

    problem = _pid_problem()
    plant_fmu(problem.plant, tmp_path / "axis.fmu")
    (tmp_path / "p.toml").write_text(PID_TOML.format(fmu="axis.fmu", extra=""))
    cmd = [sys.executable, "-m", "ehss.export", "tune", str(tmp_path / "p.toml"),
           "--out", str(tmp_path / "out")]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    import json

    best = json.loads((tmp_path / "out" / "best.json").read_text())
    native = solve(problem, [problem.plant])
    assert [best["gains"]["kp"], best["gains"]["ki"]] == pytest.approx(list(native.x), rel=1e-9)
    # bad input: a file that is not an FMU, an FMU without the loop's variables
    (tmp_path / "junk.fmu").write_text("junk")
    cases = {"junk.fmu": "not an FMU", fmus["pid"].as_posix(): "model-exchange"}
    for fmu, msg in cases.items():
        (tmp_path / "bad.toml").write_text(PID_TOML.format(fmu=fmu, extra=""))
        out = tmp_path / "bad_out"
        proc = subprocess.run(cmd[:4] + [str(tmp_path / "bad.toml"), "--out", str(out)],
                              capture_output=True, text=True)  # fmt: skip
        assert proc.returncode == 2 and msg in proc.stderr, proc.stderr
        assert proc.stderr.count("error:") == 1 and not out.exists()
    extra = '[plant.fmu_variables]\nposition = "rod_position"\n'
    (tmp_path / "bad.toml").write_text(PID_TOML.format(fmu="axis.fmu", extra=extra))
    proc = subprocess.run(cmd[:4] + [str(tmp_path / "bad.toml"), "--out", str(out)],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 2 and "lacks the variable" in proc.stderr
    assert not out.exists()


def test_valve_cylinder_fmu_validates_and_matches_its_model(tmp_path):
    from fmpy.validation import validate_fmu
    from scipy.integrate import solve_ivp

    from ehss.export.fmu import plant_fmu
    from ehss.plants import load_plant_file
    from ehss.plants.valve_cylinder import vc_rhs

    root = Path(__file__).resolve().parents[1]
    vc = load_plant_file(root / "examples" / "plants" / "industrial_axis.toml")
    path = plant_fmu(vc, tmp_path / "axis.fmu")
    assert validate_fmu(str(path)) == []
    t_end, u_on = 0.2, 0.3 * vc.valve.rated_current
    signals = np.array([(0.0, 0.0), (0.05, 0.0), (0.05, u_on), (t_end, u_on)],
                       dtype=[("time", np.float64), ("u", np.float64)])  # fmt: skip
    out = fmpy.simulate_fmu(str(path), stop_time=t_end, input=signals, output_interval=1e-3,
                            relative_tolerance=1e-10, output=["position", "pressure"])  # fmt: skip
    p, f = vc.to_vector(), np.zeros(16)

    def rhs(t, x, u):
        dx = np.zeros(x.size)
        vc_rhs(t, x, u, p, f, dx)
        return dx

    x0 = vc.initial_state()
    a = solve_ivp(rhs, (0.0, 0.05), x0, args=(0.0,), method="Radau", rtol=1e-11,
                  atol=1e-12 * np.maximum(np.abs(x0), 1.0), dense_output=True)  # fmt: skip
    b = solve_ivp(rhs, (0.05, t_end), a.y[:, -1], args=(u_on,), method="Radau", rtol=1e-11,
                  atol=1e-12 * np.maximum(np.abs(x0), 1.0), dense_output=True)  # fmt: skip
    t = out["time"]
    ref = np.where(t <= 0.05, a.sol(np.minimum(t, 0.05))[0], b.sol(np.maximum(t, 0.05))[0])
    disp = ref - vc.x0
    err = np.max(np.abs(out["position"] - disp)) / np.max(np.abs(disp))
    print(f"valve-cylinder FMU (FMPy CVode) vs scipy Radau on vc_rhs: {err:.3g} of the largest "
          f"displacement")
    assert err <= 1e-6


def test_export_robustness_over_fmu_parameters_matches_native_scenarios(tmp_path):
    import dataclasses
    import json

    from ehss.export.fmu import plant_fmu

    problem = _pid_problem()
    plant_fmu(problem.plant, tmp_path / "axis.fmu")
    (tmp_path / "p.toml").write_text(PID_TOML.format(fmu="axis.fmu", extra=""))
    (tmp_path / "best.json").write_text(json.dumps({"controller": "pid",
                                                    "gains": {"kp": 0.1, "ki": 0.3}}))
    cmd = [sys.executable, "-m", "ehss.export", "robustness", str(tmp_path / "p.toml"),
           "--gains", str(tmp_path / "best.json"), "--vary", "mass=60:80", "--vary",
           "bulk_modulus=1.8e9:2.6e9", "--n", "3", "--seed", "4", "--out", str(tmp_path / "o")]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    res = json.loads((tmp_path / "o" / "robustness.json").read_text())
    assert res["parameters"] == ["mass", "bulk_modulus"] and len(res["costs"]) == 3
    c = problem.controller
    for (mass, bulk), cost in zip(res["scenarios"], res["costs"], strict=True):
        params = dataclasses.replace(problem.plant.params, mass=mass, bulk_modulus=bulk)
        native = simulate(problem.plant.replace(params=params), c, REF,
                          objective=problem.objective)  # fmt: skip
        assert cost == native.objective  # bit for bit: same operations, same constants
    bad = cmd[:-1] + [str(tmp_path / "bad")]
    bad[bad.index("mass=60:80")] = "weight=60:80"
    proc = subprocess.run(bad, capture_output=True, text=True)
    assert proc.returncode == 2 and "no parameter 'weight'" in proc.stderr
    assert not (tmp_path / "bad").exists()


def test_export_controller_command_with_problem_and_fmu(tmp_path):
    import json

    from fmpy.validation import validate_fmu

    (tmp_path / "p.toml").write_text(PID_TOML.format(fmu="axis.fmu", extra="")
                                     .replace('fmu = "axis.fmu"\n', ""))  # fmt: skip
    (tmp_path / "best.json").write_text(json.dumps({"controller": "pid",
                                                    "gains": {"kp": 0.12, "ki": 0.4}}))
    cmd = [sys.executable, "-m", "ehss.export", "controller", "--gains",
           str(tmp_path / "best.json"), "--problem", str(tmp_path / "p.toml"),
           "--sample-period", "1e-3", "--fmu", "--out", str(tmp_path / "o")]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "o"
    assert validate_fmu(str(out / "pid.fmu")) == []
    text = (out / "ehss_pid.c").read_text()
    assert "0.12,  /* [1] I_KP: gain kp [A/m] */" in text
    assert "0.05,  /* [21] current_limit [A]" in text  # the problem's [plant] current_limit
    manifest = json.loads((out / "export.json").read_text())
    assert manifest["current_limit_A"] == 0.05 and manifest["sample_period_s"] == 1e-3
    # gains of another controller than the problem's
    (tmp_path / "smc.json").write_text(json.dumps({"controller": "sliding-mode",
                                                   "gains": {"omega": 30.0}}))
    bad = cmd[:]
    bad[bad.index(str(tmp_path / "best.json"))] = str(tmp_path / "smc.json")
    bad[-1] = str(tmp_path / "bad")
    proc = subprocess.run(bad, capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.count("error:") == 1, proc.stderr
    assert "sliding-mode" in proc.stderr and not (tmp_path / "bad").exists()


def test_names_fmu_recognises_a_plant_fmu_problem(tmp_path):
    from ehss.export.fmu_plant import names_fmu

    (tmp_path / "a.toml").write_text(PID_TOML.format(fmu="axis.fmu", extra=""))
    (tmp_path / "b.toml").write_text(PID_TOML.format(fmu="axis.fmu", extra="")
                                     .replace('fmu = "axis.fmu"\n', ""))  # fmt: skip
    (tmp_path / "c.toml").write_text("not [toml")
    assert names_fmu(tmp_path / "a.toml")
    assert not names_fmu(tmp_path / "b.toml")
    assert not names_fmu(tmp_path / "c.toml") and not names_fmu(tmp_path / "missing.toml")


def test_ehss_tune_and_ehss_robustness_run_a_problem_with_a_plant_fmu(tmp_path):
    """The main commands take a problem whose ``[plant] fmu`` names a plant FMU: ``ehss
    tune`` lands on the native plant's gains, ``ehss robustness --problem`` writes the same
    scenario costs as ``ehss export robustness``."""
    import json

    from ehss.export.fmu import plant_fmu
    from ehss.tuning import solve

    problem = _pid_problem()
    plant_fmu(problem.plant, tmp_path / "axis.fmu")
    (tmp_path / "p.toml").write_text(PID_TOML.format(fmu="axis.fmu", extra=""))
    ehss = [sys.executable, "-m", "ehss"]
    proc = subprocess.run(ehss + ["tune", str(tmp_path / "p.toml"), "--out",
                                  str(tmp_path / "t")], capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    best = json.loads((tmp_path / "t" / "best.json").read_text())
    native = solve(problem, [problem.plant])
    assert [best["gains"]["kp"], best["gains"]["ki"]] == pytest.approx(list(native.x), rel=1e-9)
    vary = ["--vary", "mass=60:80", "--n", "3", "--seed", "4"]
    gains = ["--gains", str(tmp_path / "t" / "best.json")]
    a = subprocess.run(ehss + ["robustness", "--problem", str(tmp_path / "p.toml"), *gains,
                               *vary, "--out", str(tmp_path / "r")],
                       capture_output=True, text=True)  # fmt: skip
    b = subprocess.run(ehss + ["export", "robustness", str(tmp_path / "p.toml"), *gains, *vary,
                               "--out", str(tmp_path / "e")], capture_output=True, text=True)
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    ra = json.loads((tmp_path / "r" / "robustness.json").read_text())
    rb = json.loads((tmp_path / "e" / "robustness.json").read_text())
    assert ra["costs"] == rb["costs"] and len(ra["costs"]) == 3
    bad = subprocess.run(ehss + ["robustness", "--problem", str(tmp_path / "p.toml"), *gains,
                                 "--out", str(tmp_path / "bad")], capture_output=True, text=True)
    assert bad.returncode == 2 and "--vary" in bad.stderr and not (tmp_path / "bad").exists()
