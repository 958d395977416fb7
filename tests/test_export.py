"""The exported C of every controller against the compiled law, and the translator's subset.

The C is compiled here with the system compiler (docs/export.md, "Numbers"): it must
match the numba law on 10,000 random measured states and along a recorded zero-order-hold
run within 1e-12 relative (it is expected bit for bit); the float build's error is measured
and printed.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

from ehss.controllers import REGISTRY
from ehss.controllers.registry import control_law, project_states
from ehss.export.translate import INT, PTR, REAL, TranslationError, Translator
from ehss.objective import Objective
from ehss.plant import acceleration_at, plant_from_name, saturate_current
from ehss.references import reference_eval, sine
from ehss.simulate import simulate

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="needs a C compiler")  # fmt: skip

T = 1e-3  # sample period of the random-state check [s]
# the recorded run: a period at which every law holds the 0.05 sin t reference under a
# 0.05 A current limit (the adaptive backstepping law saturates: the limit is exercised)
T_RUN = 1e-4
REF = sine(0.05)


def _controller(name, period=T, **kw):
    return REGISTRY[name](sample_period=period, **kw)


def _random_inputs(rng, n):
    """Measured (xi1 [m], xi2 [m/s], xi3 [Pa], a [m/s^2]) and (r, r', r'', r''')."""
    y = rng.normal(size=(n, 4)) * [0.1, 0.3, 3e6, 30.0]
    ref = rng.normal(size=(n, 4)) * [0.1, 0.1, 0.1, 0.1]
    return y, ref


def _random_states(rng, controller, plant, n):
    z0 = np.asarray(controller.initial_state(plant), dtype=float)
    if z0.size == 0:
        return np.zeros((n, 0))
    scale = np.asarray(controller.state_scale())
    return z0 + rng.uniform(-0.5, 0.5, size=(n, z0.size)) * scale


def _numba_sample(controller, pp, k, y, ref, z):
    """u and the states after one sample by the compiled law and the kernel's order."""
    cp, dp = controller.to_vector(), controller.design_vector()
    zz = z.copy()
    zd = np.zeros(max(z.size, 1))
    u = control_law(k * T, y[0], y[1], y[2], y[3], zz, cp, dp, *ref, zd)
    u = saturate_current(u, pp)
    for i in range(z.size):
        zz[i] += T * zd[i]
    project_states(zz, cp)
    return u, zz


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300), initial=0.0)


@pytest.mark.parametrize("name", sorted(REGISTRY))
@pytest.mark.parametrize("limit", [None, 0.05])
def test_c_matches_law_on_random_states(name, limit, tmp_path):
    from ehss.export.clib import CompiledController

    plant = plant_from_name("vibrator-ground", current_limit=limit)
    c = _controller(name)
    cc = CompiledController(c, plant, tmp_path)
    rng = np.random.default_rng(32)
    n = 10_000 if limit is None else 1_000
    ys, refs = _random_inputs(rng, n)
    zs = _random_states(rng, c, plant, n)
    pp = plant.to_vector()
    worst_u = worst_z = 0.0
    for k in range(n):
        u, z1 = _numba_sample(c, pp, k, ys[k], refs[k], zs[k])
        cc.set_states(zs[k], k)
        uc = cc.step(*ys[k], *refs[k])
        worst_u = max(worst_u, _rel(uc, u))
        worst_z = max(worst_z, _rel(cc.states(), z1))
    print(f"{name} limit={limit}: max rel error u {worst_u:.3g}, states {worst_z:.3g}")
    assert worst_u <= 1e-12 and worst_z <= 1e-12


def _recorded_run(c, plant, t_final=0.3):
    """A zero-order-hold run with every sample stored (X, U at t = k T)."""
    obj = Objective(t_final=t_final, sample_dt=0.01)
    res = simulate(plant, c, REF, objective=obj, refine=int(round(0.01 / T_RUN)))
    assert res.success, res.message
    return res


def _replay(cc, res, plant, rp):
    """Drive the C along the recorded run; (u per sample, states per sample)."""
    pp = plant.to_vector()
    U, Z = [], []
    for k in range(len(res.t) - 1):
        x = res.x[k]
        t = k * T_RUN
        acc = acceleration_at(t, x[0], x[1], x[2], pp)
        U.append(cc.step(x[0], x[1], x[2], acc, *reference_eval(t, rp)))
        Z.append(cc.states())
    return np.array(U), np.array(Z)


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_c_matches_recorded_closed_loop(name, tmp_path):
    from ehss.export.clib import CompiledController

    plant = plant_from_name("vibrator-ground", current_limit=0.05)
    c = _controller(name, T_RUN)
    res = _recorded_run(c, plant)
    cc = CompiledController(c, plant, tmp_path)
    U, Z = _replay(cc, res, plant, REF.to_vector())
    n = c.n_states
    err_u = _rel(U, res.u[:-1])
    err_z = _rel(Z[:, :n], res.x[1:, 3:]) if n else 0.0
    ccf = CompiledController(c, plant, tmp_path / "float", real="float")
    Uf, _ = _replay(ccf, res, plant, REF.to_vector())
    scale = np.max(np.abs(res.u))
    err_f = np.max(np.abs(Uf - res.u[:-1])) / scale
    print(f"{name}: along the run max rel error u {err_u:.3g}, states {err_z:.3g}; "
          f"float build: max |u error| / max |u| = {err_f:.3g}")
    assert err_u <= 1e-12 and err_z <= 1e-12
    assert math.isfinite(err_f)


def test_generated_c_compiles_cleanly_and_documents_units(tmp_path):
    from ehss.export.build import compiler
    from ehss.export.clib import write_controller

    plant = plant_from_name("vibrator-ground")
    for name in sorted(REGISTRY):
        h, c = write_controller(_controller(name), plant, tmp_path)
        proc = subprocess.run([compiler(), "-std=c99", "-pedantic", "-Wall", "-Wextra",
                               "-Werror", "-c", str(c), "-o", str(tmp_path / "x.o")],
                              capture_output=True, text=True)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        text = c.read_text()
        assert "malloc" not in text and "calloc" not in text
        assert "[Pa]" in text and "[kg]" in text  # the design model with units
        gt = REGISTRY[name].gains_type
        for gname, unit in zip(gt.NAMES, gt.UNITS, strict=True):
            assert f"gain {gname} [{unit}]" in text


def _ok(x):
    return x + 1.0


def _uses_pow(x):
    return x**2


def _uses_while(x):
    while x > 0.0:
        x -= 1.0
    return x


def _uses_list(x):
    a = [x, x]
    return a[0]


def _uses_numpy(x):
    return np.sqrt(x)


def _calls_ok(x, a):
    a[0] = _ok(x)
    return a[1]


@pytest.mark.parametrize("func", [_uses_pow, _uses_while, _uses_list, _uses_numpy])
def test_translator_refuses_constructs_outside_the_subset(func):
    with pytest.raises(TranslationError, match=func.__name__):
        Translator().add(func, [REAL])


def test_translator_refuses_functions_outside_the_package():
    def outside(x):
        return json.dumps(x)

    with pytest.raises(TranslationError):
        Translator().add(outside, [REAL])


def test_translator_writes_callees_first_and_marks_written_arrays():
    tr = Translator()
    tr.add(_calls_ok, [REAL, PTR])
    text = tr.emit()
    assert text.index("test_export_ok(") < text.index("test_export_calls_ok(")
    assert "double *a" in text and "const double *a" not in text
    tr2 = Translator()
    with pytest.raises(TranslationError, match="argument types"):
        tr2.add(_ok, [REAL])
        tr2.add(_ok, [INT])


def test_export_command_writes_c_and_refuses_bad_input(tmp_path):
    gains = tmp_path / "best.json"
    gains.write_text(json.dumps({"controller": "pid", "gains": {"kp": 0.2, "ki": 0.5}}))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "ehss.export", "controller", "--gains", str(gains),
           "--sample-period", "1e-3", "--out", str(out)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    text = (out / "ehss_pid.c").read_text()
    assert "0.2,  /* [1] I_KP: gain kp [A/m] */" in text
    bad = [
        ["--sample-period", "0"],
        ["--sample-period", "-1e-3"],
        ["--controller", "sliding-mode"],
    ]
    for extra in bad:
        out_bad = tmp_path / "bad"
        c2 = cmd[:-1] + [str(out_bad)]
        if extra[0] == "--sample-period":
            i = c2.index("--sample-period")
            c2[i + 1] = extra[1]
        else:
            c2 += extra
        proc = subprocess.run(c2, capture_output=True, text=True)
        assert proc.returncode == 2, (extra, proc.stderr)
        assert "error:" in proc.stderr
        assert not out_bad.exists()
    gains.write_text(json.dumps({"controller": "pid", "gains": {"lam": 10.0}}))
    proc = subprocess.run(cmd[:-1] + [str(tmp_path / "bad")],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 2 and "lam" in proc.stderr
    assert not (tmp_path / "bad").exists()


def test_plant_c_matches_the_compiled_plant_with_every_term_on(tmp_path):
    """The plant FMU's equations (ehss.plant.plant_rhs, acceleration_at) translated to C:
    bit for bit on random states, times and currents, with the disturbance's sine, step and
    counter-based noise, the time-varying mass and supply, and a current limit on."""
    import ctypes

    from ehss.export.build import compile_shared
    from ehss.export.codegen import plant_sources
    from ehss.plant import Disturbance, Variation, plant_rhs

    plant = plant_from_name(
        "vibrator-ground", current_limit=0.03,
        disturbance=Disturbance(offset=0.05, amplitude=0.02, omega=3.0, phase=0.1, step=0.01,
                                step_time=0.5, noise_amplitude=0.01, noise_hold=0.05,
                                noise_seed=11),
        variation=Variation(mass_amplitude=0.1, mass_omega=2.0, supply_drop=2e6,
                            drop_start=0.2, drop_duration=0.5, supply_drift=1e5),
    )  # fmt: skip
    pc = plant_sources(plant, prefix="p")
    (tmp_path / pc.hname).write_text(pc.header)
    (tmp_path / "p.c").write_text(pc.source)
    lib = ctypes.CDLL(str(compile_shared([tmp_path / "p.c"], tmp_path / "libp.so",
                                         include_dirs=[tmp_path])))  # fmt: skip
    dptr = ctypes.POINTER(ctypes.c_double)
    lib.p_rhs.argtypes = [ctypes.c_double, dptr, ctypes.c_double, dptr, dptr]
    lib.p_outputs.argtypes = [ctypes.c_double, dptr, ctypes.c_double, dptr, dptr]
    pv = plant.to_vector()
    rng = np.random.default_rng(5)
    out_c, out_n = np.zeros(3), np.zeros(3)
    worst = 0.0
    for _ in range(5000):
        t = rng.uniform(0.0, 2.0)
        x = rng.normal(size=3) * [0.1, 0.3, 1e7]
        u = rng.normal() * 0.05
        lib.p_rhs(t, x.ctypes.data_as(dptr), u, pv.ctypes.data_as(dptr),
                  out_c.ctypes.data_as(dptr))  # fmt: skip
        plant_rhs(t, x, saturate_current(u, pv), pv, out_n)
        y = np.zeros(4)
        lib.p_outputs(t, x.ctypes.data_as(dptr), u, pv.ctypes.data_as(dptr),
                      y.ctypes.data_as(dptr))  # fmt: skip
        a_c, a_n = y, [x[0], x[1], x[2], acceleration_at(t, x[0], x[1], x[2], pv)]
        worst = max(worst, _rel(out_c, out_n), _rel(a_c, a_n))
    assert worst == 0.0


def _valve_cylinders():
    """The example axis (second-order spool, Stribeck friction, entrained air) and the same
    with LuGre friction and a first-order spool."""
    import dataclasses
    from pathlib import Path

    from ehss.plants import load_plant_file

    root = Path(__file__).resolve().parents[1]
    vc = load_plant_file(root / "examples" / "plants" / "industrial_axis.toml")
    lugre = dataclasses.replace(
        vc, friction=dataclasses.replace(vc.friction, model="lugre"),
        valve=dataclasses.replace(vc.valve, spool="first-order"),
    )  # fmt: skip
    return [vc, lugre]


@pytest.mark.parametrize("which", [0, 1])
def test_valve_cylinder_c_matches_the_compiled_model(which, tmp_path):
    import ctypes

    from ehss.export.build import compile_shared
    from ehss.export.codegen import valve_cylinder_sources
    from ehss.plants.valve_cylinder import vc_rhs

    vc = _valve_cylinders()[which]
    pc = valve_cylinder_sources(vc, prefix="vc")
    (tmp_path / pc.hname).write_text(pc.header)
    (tmp_path / "vc.c").write_text(pc.source)
    lib = ctypes.CDLL(str(compile_shared([tmp_path / "vc.c"], tmp_path / "libvc.so",
                                         include_dirs=[tmp_path])))  # fmt: skip
    dptr = ctypes.POINTER(ctypes.c_double)
    lib.vc_rhs.argtypes = [ctypes.c_double, dptr, ctypes.c_double, dptr, dptr]
    pv = np.concatenate([vc.to_vector(), [vc.x0]])
    n = vc.n_states
    x0 = vc.initial_state()
    rng = np.random.default_rng(9)
    f = np.zeros(16)
    out_c, out_n = np.zeros(n), np.zeros(n)
    worst = 0.0
    for _ in range(3000):
        x = x0 + rng.normal(size=n) * np.r_[0.05, 0.2, 3e6, 3e6, 0.3, 50.0, 1e-5][:n]
        u = rng.normal() * vc.valve.rated_current
        lib.vc_rhs(0.0, x.ctypes.data_as(dptr), u, pv.ctypes.data_as(dptr),
                   out_c.ctypes.data_as(dptr))  # fmt: skip
        vc_rhs(0.0, x, u, pv[:-1], f, out_n)
        worst = max(worst, _rel(out_c, out_n))
    assert worst == 0.0
