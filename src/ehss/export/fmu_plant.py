"""An external plant FMU in the digital loop: simulate, score and tune through FMPy.

A model-exchange FMU with an input for the valve current and outputs for the measured
signals (an exported ehss plant, or a Simscape or Hopsan model with those variables) takes
the place of the compiled plant: :func:`simulate_fmu` runs the registered controller's
compiled law under the zero-order hold of :func:`ehss.kernels.fixed.zoh_lanes` (the same
order: measure, law, current limit, record, RK4 substeps of the plant with u held, one
Euler step and the projection of the controller states), the FMU's derivatives giving the
plant's rates; the metrics are accumulated as the kernel's ``_record`` and ``_track_u`` do.
:class:`FMUObjective` scores candidates with the tuning problem's own cost
(:func:`ehss.tuning.robust.run_costs`), and :func:`tune_fmu` runs the problem's optimizer
on it. With ehss's own plant FMU every operation is the compiled path's, so the costs and
the tuned gains are the native ones (tests/test_fmi.py); the price is the Python loop
(docs/export.md, "An FMU as the plant").
"""

from __future__ import annotations

import ctypes
import math
import shutil
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..controllers.registry import control_law, project_states
from ..kernels import common as K
from ..plant import P_PD, saturate_current
from ..references import reference_eval

__all__ = ["FMUError", "FMUPlant", "simulate_fmu", "FMUObjective", "tune_fmu",
           "DEFAULT_VARIABLES"]  # fmt: skip

# role -> the FMU variable's default name (the exported plant's names)
DEFAULT_VARIABLES = {
    "u": "u",
    "position": "position",
    "velocity": "velocity",
    "pressure": "pressure",
    "acceleration": "acceleration",
}


class FMUError(ValueError):
    """The file is not an FMU, or lacks what the loop needs (one named message)."""


class FMUPlant:
    """A model-exchange plant FMU, loaded through FMPy.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file.
    variables : dict, optional
        role -> FMU variable name for the roles of :data:`DEFAULT_VARIABLES` (valve current
        input [A]; position [m], velocity [m/s], load pressure [Pa], acceleration [m/s^2]).
    parameters : dict, optional
        FMU parameter name -> value set before initialisation (a scenario).
    """

    def __init__(self, path, variables=None, parameters=None):
        try:
            from fmpy import extract, read_model_description
            from fmpy.fmi2 import FMU2Model
        except ImportError:
            raise FMUError("an FMU plant needs FMPy: pip install 'ehss[fmi]'") from None
        self.path = Path(path)
        if not self.path.is_file():
            raise FMUError(f"{self.path}: no such FMU file")
        if not zipfile.is_zipfile(self.path):
            raise FMUError(f"{self.path}: not an FMU (not a zip archive)")
        try:
            md = read_model_description(str(self.path), validate=False)
        except Exception as exc:  # FMPy raises bare exceptions for broken archives
            raise FMUError(f"{self.path}: not an FMU ({exc})") from None
        if md.fmiVersion != "2.0" or md.modelExchange is None:
            raise FMUError(f"{self.path}: needs an FMI 2.0 model-exchange FMU, got FMI "
                           f"{md.fmiVersion} {'co-simulation' if md.coSimulation else ''}")
        self.md = md
        names = {v.name: v for v in md.modelVariables}
        roles = {**DEFAULT_VARIABLES, **(variables or {})}
        missing = [f"{role} ({name!r})" for role, name in roles.items() if name not in names]
        if missing:
            raise FMUError(f"{self.path}: lacks the variable(s) the loop needs: "
                           f"{', '.join(missing)}")  # fmt: skip
        if names[roles["u"]].causality != "input":
            raise FMUError(f"{self.path}: {roles['u']!r} is not an input")
        self.vr_u = names[roles["u"]].valueReference
        self.vr_y = [names[roles[r]].valueReference
                     for r in ("position", "velocity", "pressure", "acceleration")]
        self.parameters = {}
        for k, v in (parameters or {}).items():
            if k not in names or names[k].causality != "parameter":
                raise FMUError(f"{self.path}: has no parameter {k!r}")
            self.parameters[names[k].valueReference] = float(v)
        self.nx = md.numberOfContinuousStates
        self._dir = extract(str(self.path))
        self.fmu = FMU2Model(guid=md.guid, unzipDirectory=self._dir,
                             modelIdentifier=md.modelExchange.modelIdentifier,
                             instanceName="ehss-plant")  # fmt: skip
        self.fmu.instantiate()
        self._fresh = True

    def start(self):
        """Initialise (or reset) the FMU at t = 0; returns its states."""
        f = self.fmu
        if not self._fresh:
            f.reset()
        self._fresh = False
        f.setupExperiment(startTime=0.0)
        if self.parameters:
            f.setReal(list(self.parameters), list(self.parameters.values()))
        f.enterInitializationMode()
        f.exitInitializationMode()
        needed = True
        while needed:
            needed, terminate, *_ = f.newDiscreteStates()
            if terminate:
                raise FMUError(f"{self.path}: the FMU terminated during initialisation")
        f.enterContinuousTimeMode()
        x = np.empty(self.nx)
        f.getContinuousStates(x.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), self.nx)
        return x

    def close(self):
        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)


def _rk4_hold(f, t, y, dt, nsub, ks, yt, p_y, p_yt, p_k):
    """nsub RK4 steps of the FMU's states ``y`` over [t, t + dt] with its input held: the
    operations of the kernel's hold branch (kernels/fixed.py), the FMU giving the rates."""
    nx = y.size
    k1, k2, k3, k4 = ks
    hs = dt / nsub
    for _ in range(nsub):
        ts = t
        f.setTime(ts)
        f.setContinuousStates(p_y, nx)
        f.getDerivatives(p_k[0], nx)
        np.add(y, 0.5 * hs * k1, out=yt)
        f.setTime(ts + 0.5 * hs)
        f.setContinuousStates(p_yt, nx)
        f.getDerivatives(p_k[1], nx)
        np.add(y, 0.5 * hs * k2, out=yt)
        f.setContinuousStates(p_yt, nx)
        f.getDerivatives(p_k[2], nx)
        np.add(y, hs * k3, out=yt)
        f.setTime(ts + hs)
        f.setContinuousStates(p_yt, nx)
        f.getDerivatives(p_k[3], nx)
        y += hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        t = ts + hs
    return t


def simulate_fmu(fmu_plant: FMUPlant, controller, reference, objective, *, plant=None,
                 zoh_substeps: int = 1, store_grid: bool = False):  # fmt: skip
    """One digital closed loop against the FMU; (metrics vector, success, x grid or None).

    ``plant`` (an :class:`ehss.plant.Plant`) gives the loop's valve current limit and the
    supply difference P_d of the failure check, as the compiled loop takes them from the
    plant vector. The metrics use the layout of ``ehss.kernels.common`` (``M_*``).
    """
    from ..plant import Plant

    T = controller.sample_period
    if T is None:
        raise FMUError("an FMU plant needs a digital controller (sample_period [s])")
    plant = plant or Plant()
    if not plant.sensors.ideal:
        raise FMUError("an FMU plant takes its measured signals from the FMU: [plant.sensors] "
                       "noise, quantisation and delay are not applied to it; remove them")
    pp = plant.to_vector()
    rp = reference.to_vector()
    cp, dp = controller.to_vector(), controller.design_vector()
    f = fmu_plant.fmu
    y = fmu_plant.start()
    nx = y.size
    z = np.asarray(controller.initial_state(plant), dtype=float).copy()
    zd = np.zeros(max(z.size, 1))
    k1, k2, k3, k4, yt = (np.empty(nx) for _ in range(5))
    ptr = ctypes.POINTER(ctypes.c_double)
    p_y, p_yt = y.ctypes.data_as(ptr), yt.ctypes.data_as(ptr)
    p_k = [a.ctypes.data_as(ptr) for a in (k1, k2, k3, k4)]
    m = np.zeros(K.N_METRICS)
    m[K.M_TFAIL] = np.nan
    m[K.M_UPREV] = np.nan
    pd = pp[P_PD]
    n_steps = int(round(objective.t_final / T))
    stride = int(round(objective.sample_dt / T))
    if abs(stride * T - objective.sample_dt) > 1e-9 * objective.sample_dt:
        raise FMUError(f"the sample period {T} s must divide objective.sample_dt "
                       f"{objective.sample_dt} s")  # fmt: skip
    grid = np.full(n_steps // stride + 1, np.nan) if store_grid else None
    vr_y, n_y = fmu_plant.vr_y, len(fmu_plant.vr_y)
    vr_y_c = (ctypes.c_uint * n_y)(*vr_y)
    y_out = (ctypes.c_double * n_y)()
    vr_u_c = (ctypes.c_uint * 1)(fmu_plant.vr_u)
    u_in = (ctypes.c_double * 1)()
    ok = True
    for k in range(n_steps + 1):
        t = k * T
        f.setTime(t)
        f.setContinuousStates(p_y, nx)
        f.fmi2GetReal(f.component, vr_y_c, n_y, y_out)
        y1, y2, y3, acc = y_out
        r, r1, r2, r3 = reference_eval(t, rp)
        u = saturate_current(control_law(t, y1, y2, y3, acc, z, cp, dp, r, r1, r2, r3, zd), pp)
        if k % stride == 0:
            j = k // stride
            if grid is not None:
                grid[j] = y1
            _record(j, t, y1, u, r, objective, m)
        _track(u, y3, pd, m)
        if not _check(t, y, u, y3, pd, m):
            ok = False
            break
        if k == n_steps:
            break
        u_in[0] = u
        f.fmi2SetReal(f.component, vr_u_c, 1, u_in)
        _rk4_hold(f, t, y, T, zoh_substeps, (k1, k2, k3, k4), yt, p_y, p_yt, p_k)
        for i in range(z.size):
            z[i] += T * zd[i]
        project_states(z, cp)
    m[K.M_NSTEP] = k
    return m, ok, grid


def _record(j, t, y1, u, r, objective, m):
    """The kernel's ``_record`` at grid point j (refine 1): objective and error metrics."""
    if j == 0:
        return
    dt_obj = objective.sample_dt
    e1 = y1 - r
    m[K.M_SE1] += e1 * e1
    m[K.M_SU2] += u * u
    m[K.M_OBJ] += objective.weight_error * e1 * e1 + objective.weight_control * u * u
    m[K.M_ISE] += e1 * e1 * dt_obj
    m[K.M_IAE] += abs(e1) * dt_obj
    if t > objective.t_late and abs(e1) > m[K.M_LATE]:
        m[K.M_LATE] = abs(e1)
    m[K.M_SS] = e1


def _track(u, y3, pd, m):
    """The kernel's ``_track_u``: peak current, total variation of u, peak |xi3| / P_d."""
    if abs(u) > m[K.M_UMAX]:
        m[K.M_UMAX] = abs(u)
    if not math.isnan(m[K.M_UPREV]):
        m[K.M_TV] += abs(u - m[K.M_UPREV])
    m[K.M_UPREV] = u
    p = abs(y3) / pd
    if p > m[K.M_PMAX]:
        m[K.M_PMAX] = p


def _check(t, y, u, y3, pd, m):
    """The kernel's ``_check_state`` without a cap."""
    from ..kernels.status import ST_NONFINITE, ST_PRESSURE

    if not math.isfinite(u) or not np.isfinite(y).all():
        m[K.M_STATUS] = ST_NONFINITE
        m[K.M_TFAIL] = t
        return False
    if abs(y3) >= pd * (1.0 + K.PRESSURE_MARGIN):
        m[K.M_STATUS] = ST_PRESSURE
        m[K.M_TFAIL] = t
        return False
    return True


class FMUObjective:
    """``f(X) -> cost`` of a tuning problem with the FMU as the (nominal) plant.

    Each row runs :func:`simulate_fmu` per reference; the cost of a run is the problem's
    (:func:`ehss.tuning.robust.run_costs`: its terms, constraints and +inf for a failure),
    summed over the references with their weights. Counters: ``n_calls``, ``n_runs``.
    """

    deterministic = True

    def __init__(self, problem, fmu_plant: FMUPlant, zoh_substeps: int | None = None):
        self.problem = problem
        self.fmu = fmu_plant
        names = problem.controller.tunable_names()
        self._cols = [names.index(n) for n in problem.names]
        self._base = problem.controller.tunable_vector()
        integ = problem.integrator
        self.zoh_substeps = int(zoh_substeps or getattr(integ, "zoh_substeps", 1) or 1)
        self.n_calls = 0
        self.n_runs = 0

    def run_cost(self, controller, ref) -> float:
        from ..tuning.robust import run_costs

        p = self.problem
        m, ok, grid = simulate_fmu(self.fmu, controller, ref.signal, p.objective,
                                   plant=p.plant, zoh_substeps=self.zoh_substeps,
                                   store_grid=p.needs_grid)  # fmt: skip
        self.n_runs += 1
        n = int(round(p.objective.t_final / p.objective.sample_dt)) + 1
        res = SimpleNamespace(
            metrics=m[None, :], success=np.array([ok]),
            t_grid=np.arange(n) * p.objective.sample_dt,
            x_grid=(grid if grid is not None else np.full(n, np.nan))[None, :],
        )  # fmt: skip
        cost, _ = run_costs(p, res, ref)
        return float(cost[0])

    def __call__(self, X):
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        X = np.atleast_2d(X)
        out = np.zeros(X.shape[0])
        for i, row in enumerate(X):
            G = self._base.copy()
            G[self._cols] = row
            try:
                ctrl = self.problem.controller.with_tunables(G)
            except ValueError:
                out[i] = np.inf
                continue
            total = 0.0
            for ref in self.problem.references:
                if ref.weight != 0:
                    total += ref.weight * self.run_cost(ctrl, ref)
            out[i] = total if np.isfinite(total) else np.inf
        self.n_calls += X.shape[0]
        return float(out[0]) if single else out


def tune_fmu(problem, fmu_plant: FMUPlant):
    """Minimise the problem's cost with the FMU as its plant by the problem's ABC settings
    (seed and stream as ``ehss tune``); returns the optimizer's result."""
    from ..optimize import bee_colony

    if problem.uncertainty is not None:
        raise FMUError("tuning against an FMU plant runs the nominal plant only; remove "
                       "[uncertainty]")  # fmt: skip
    o = problem.optimizer
    if o.method != "abc":
        raise FMUError("tuning against an FMU plant runs the ABC optimizer only")
    rng = np.random.default_rng(np.random.SeedSequence(o.seed).spawn(o.stream + 1)[o.stream])
    func = FMUObjective(problem, fmu_plant)
    return bee_colony(func, problem.bounds, colony_size=o.colony, limit=o.limit,
                      max_cycles=o.max_cycles, max_evals=o.max_evals, max_time=o.max_time,
                      rng=rng, updating=o.updating, scale=problem.scales,
                      vectorized=True)  # fmt: skip


def load_fmu_problem(path):
    """(problem, FMUPlant) of a problem file whose ``[plant]`` names an FMU.

    ``[plant] fmu = "axis.fmu"`` (relative to the problem file), optional
    ``[plant.fmu_variables]`` (role -> FMU variable name, roles of
    :data:`DEFAULT_VARIABLES`) and ``[plant.fmu_parameters]`` (FMU parameter -> value). The
    other ``[plant]`` keys keep their meaning for the loop: ``current_limit`` [A] is the
    valve current limit the loop applies, ``[plant.params]`` the supply difference of the
    failure check and the controller's default design model.
    """
    import tomllib

    from ..tuning.problem import problem_from_dict

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise FMUError(f"{path}: cannot read the problem file: {exc.strerror}") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise FMUError(f"{path}: not valid TOML: {exc}") from None
    plant = dict(data.get("plant") or {})
    if "fmu" not in plant:
        raise FMUError(f"{path}: plant.fmu: expected the plant FMU's file name")
    fmu = plant.pop("fmu")
    variables = plant.pop("fmu_variables", None)
    parameters = plant.pop("fmu_parameters", None)
    if not isinstance(fmu, str):
        raise FMUError(f"{path}: plant.fmu: expected a file name, got {fmu!r}")
    for key, table in (("fmu_variables", variables), ("fmu_parameters", parameters)):
        if table is not None and not isinstance(table, dict):
            raise FMUError(f"{path}: plant.{key}: expected a table, got {table!r}")
    unknown = sorted(set(variables or {}) - set(DEFAULT_VARIABLES))
    if unknown:
        raise FMUError(f"{path}: plant.fmu_variables: unknown role(s) {unknown}; roles: "
                       f"{sorted(DEFAULT_VARIABLES)}")  # fmt: skip
    try:
        problem = problem_from_dict({**data, "plant": plant}, source=str(path))
    except ValueError as exc:
        raise FMUError(str(exc)) from None
    fmu_path = (path.parent / fmu) if not Path(fmu).is_absolute() else Path(fmu)
    return problem, FMUPlant(fmu_path, variables=variables, parameters=parameters)


def fmu_robustness(problem, fmu_plant: FMUPlant, controller, ranges: dict, n: int,
                   seed: int = 0) -> dict:  # fmt: skip
    """The problem's cost of ``controller`` on ``n`` Latin-hypercube scenarios of the FMU's
    parameters (``ranges``: FMU parameter -> (low, high) in its unit).

    Returns ``{"parameters": names, "scenarios": [[values...]], "costs": [...],
    "summary": {mean, median, worst, failed}}``; a failed run costs +inf (None in JSON).
    """
    from scipy.stats import qmc

    names = {v.name: v for v in fmu_plant.md.modelVariables}
    for k, (lo, hi) in ranges.items():
        if k not in names or names[k].causality != "parameter":
            raise FMUError(f"{fmu_plant.path}: has no parameter {k!r}")
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise FMUError(f"parameter {k}: expected low < high, got {lo!r}, {hi!r}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise FMUError(f"n must be an integer >= 1, got {n!r}")
    keys = list(ranges)
    lo = np.array([ranges[k][0] for k in keys])
    hi = np.array([ranges[k][1] for k in keys])
    pts = lo + qmc.LatinHypercube(d=len(keys), seed=seed).random(n) * (hi - lo)
    base = dict(fmu_plant.parameters)
    obj = FMUObjective(problem, fmu_plant)
    costs = []
    try:
        for row in pts:
            fmu_plant.parameters = {**base, **{names[k].valueReference: float(v)
                                               for k, v in zip(keys, row, strict=True)}}
            total = 0.0
            for ref in problem.references:
                if ref.weight != 0:
                    total += ref.weight * obj.run_cost(controller, ref)
            costs.append(total if np.isfinite(total) else math.inf)
    finally:
        fmu_plant.parameters = base
    c = np.array(costs)
    ok = np.isfinite(c)
    summary = {"mean": float(c[ok].mean()) if ok.any() else None,
               "median": float(np.median(c[ok])) if ok.any() else None,
               "worst": float(c.max()) if ok.all() else None,
               "failed": int((~ok).sum())}  # fmt: skip
    return {"parameters": keys, "scenarios": pts.tolist(),
            "costs": [float(v) if np.isfinite(v) else None for v in c], "summary": summary}


def names_fmu(path) -> bool:
    """Whether the TOML problem file at ``path`` names a plant FMU (``[plant] fmu``); False
    for anything unreadable (the regular loader then reports it)."""
    import tomllib

    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    plant = data.get("plant")
    return isinstance(plant, dict) and "fmu" in plant
