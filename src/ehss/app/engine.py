"""What the page computes, without any web code: its state, the problem that state stands
for, one evaluation (run, metrics, constraints, band, Bode) and the saved files.

Everything here calls the package's own engine: :func:`ehss.simulate.simulate` for the run,
:func:`ehss.simulate.simulate_batch` for the robustness band, the problem-file loader for
validation (a page state is a problem dict run through
:func:`ehss.tuning.problem_from_dict`), :func:`ehss.analysis.linearize.jacobians` for the
Bode plot. See docs/app.md.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from ..io import write_json_atomic
from ..plant import P_PD
from ..tuning.problem import CONSTRAINT_METRICS, TuningProblem, problem_from_dict

__all__ = [
    "PageState",
    "SliderSpec",
    "Engine",
    "PLANT_FIELDS",
    "STANDARD_REFERENCES",
    "DEFAULT_SCENARIOS",
    "to_toml",
]

#: The plant's main parameters on the page (EHSSParams fields) and the factor either side of
#: the problem's value that their sliders span [1].
PLANT_FIELDS = ("mass", "bulk_modulus", "supply_pressure", "piston_area", "valve_gain",
                "damping")  # fmt: skip
PLANT_SPAN = 2.0
PLANT_UNITS = {"mass": "kg", "bulk_modulus": "Pa", "supply_pressure": "Pa", "piston_area": "m^2",
               "valve_gain": "m^3 s^-1 A^-1 Pa^-1/2", "damping": "kg/s"}  # fmt: skip
#: References offered besides the problem's own (the CLI spelling, amplitude in m).
STANDARD_REFERENCES = ("step:0.2", "step:0.1", "sine:0.05", "sum-of-sines:0.05")
#: Scenarios of the robustness band by default.
DEFAULT_SCENARIOS = 32
MAX_SCENARIOS = 512
#: The band's uncertainty set where the problem has no [uncertainty] table: +-20 % on the
#: parameters of examples/robust.toml, Latin hypercube, a fixed seed (docs/app.md).
DEFAULT_UNCERTAINTY = {
    "sampler": "lhs",
    "seed": 20161215,
    "parameter": [
        {"name": "params.mass", "relative": 0.2},
        {"name": "params.bulk_modulus", "relative": 0.2},
        {"name": "params.supply_pressure", "relative": 0.2},
        {"name": "load.theta[0]", "relative": 0.2},
    ],
}
BODE_OMEGA = np.logspace(0, 4, 200)  # [rad/s]


@dataclass(frozen=True)
class SliderSpec:
    """One slider: a gain, tunable setting or plant parameter, its box, scale and unit."""

    name: str
    low: float
    high: float
    scale: str  # "linear" | "log"
    unit: str
    value: float
    group: str  # "gain" | "plant"


@dataclass(frozen=True)
class PageState:
    """Everything the page lets one change; plain values, so it pickles to a worker.

    ``tunables`` are (name, value) pairs in ``controller.tunable_names()`` order [each
    gain's unit]; ``plant`` holds (EHSSParams field, value) pairs [SI]; ``sample_period``
    [s] is None for a continuous law.
    """

    controller: str
    tunables: tuple[tuple[str, float], ...]
    reference: str
    plant: tuple[tuple[str, float], ...]
    sample_period: float | None = None
    band: bool = False
    n_scenarios: int = DEFAULT_SCENARIOS

    def with_value(self, name: str, value) -> PageState:
        """A copy with one tunable or plant parameter changed."""
        t = dict(self.tunables)
        if name in t:
            t[name] = float(value)
            return dataclasses.replace(self, tunables=tuple(t.items()))
        p = dict(self.plant)
        if name in p:
            p[name] = float(value)
            return dataclasses.replace(self, plant=tuple(p.items()))
        raise ValueError(f"no slider named {name!r}")


def _number(text) -> float:
    """A typed value as a float; raises ValueError with the reason."""
    if isinstance(text, bool):
        raise ValueError(f"expected a number, got {text!r}")
    if isinstance(text, int | float):
        v = float(text)
    else:
        s = str(text).strip()
        if not s:
            raise ValueError("empty: expected a number")
        try:
            v = float(s)
        except ValueError:
            raise ValueError(f"not a number: {s!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"expected a finite number, got {v!r}")
    return v


def _integer(text, what: str, low: int, high: int) -> int:
    v = _number(text)
    if v != int(v) or not low <= v <= high:
        raise ValueError(f"{what} must be an integer in [{low}, {high}], got {v!r}")
    return int(v)


class Engine:
    """The page's computations for one problem (picklable: it travels to the worker).

    Parameters
    ----------
    problem : TuningProblem
        The problem the page opens with: its plant, references, controller and boxes, its
        objective, integrator, constraints and uncertainty set.
    refine : int
        Stored samples per objective sample of the plotted run (the objective always uses
        the problem's grid; ``ehss simulate --refine`` with the same value gives the same
        run).
    """

    def __init__(self, problem: TuningProblem, refine: int = 1):
        if problem.plant.model != "paper":
            # its plant sliders are the paper model's constants (docs/app.md)
            raise ValueError(
                f"plant.model: the live page drives the paper model (its sliders are "
                f"EHSSParams fields), got {problem.plant.model!r}; tune this plant with "
                "`ehss tune`"
            )
        self.problem = problem
        self.refine = int(refine)
        self._base = problem.to_dict()
        self._band_cache: dict = {}
        self._plants_cache: dict = {}
        self._bode_cache: dict = {}

    # -- the state -------------------------------------------------------------------------
    def controller_names(self) -> list[str]:
        from ..controllers import REGISTRY

        return sorted(REGISTRY)

    def references(self) -> list[str]:
        own = [r.r for r in self.problem.references]
        return own + [r for r in STANDARD_REFERENCES if r not in own]

    def _controller_default(self, name: str):
        """The problem's controller, or ``name`` with its defaults and the problem's design."""
        from ..controllers import REGISTRY

        if name == self.problem.controller_name:
            return self.problem.controller
        if name not in REGISTRY:
            raise ValueError(f"controller must be one of {sorted(REGISTRY)}, got {name!r}")
        return REGISTRY[name].from_settings(design=self.problem.controller.design)

    def initial_state(self, controller: str | None = None, base: PageState | None = None):
        """The problem's own state, or (``controller``) another law with its defaults, keeping
        the reference, plant and band settings of ``base``."""
        name = controller or self.problem.controller_name
        ctrl = self._controller_default(name)
        tun = tuple(zip(ctrl.tunable_names(), map(float, ctrl.tunable_vector()), strict=True))
        params = self.problem.plant.params
        plant = tuple((f, float(getattr(params, f))) for f in PLANT_FIELDS)
        if base is None:
            return PageState(name, tun, self.problem.references[0].r, plant,
                             ctrl.sample_period)  # fmt: skip
        return dataclasses.replace(base, controller=name, tunables=tun,
                                   sample_period=ctrl.sample_period)  # fmt: skip

    def sliders(self, state: PageState) -> list[SliderSpec]:
        """Gain sliders (the problem's box where it tunes the gain, else the controller's
        documented box) and plant sliders (the problem's value / PLANT_SPAN ... x PLANT_SPAN)."""
        from ..controllers import REGISTRY

        cls = REGISTRY[state.controller]
        own = state.controller == self.problem.controller_name
        boxes = {g.name: (g.low, g.high, g.scale) for g in self.problem.tuned} if own else {}
        out = []
        for name, value in state.tunables:
            (lo, hi), scale, unit = cls.tunable_info(name)
            lo, hi, scale = boxes.get(name, (lo, hi, scale))
            if scale == "log" and value > 0:
                lo, hi = min(lo, value), max(hi, value)
            elif scale == "linear":
                lo, hi = min(lo, value), max(hi, value)
            out.append(SliderSpec(name, lo, hi, scale, unit, value, "gain"))
        units = PLANT_UNITS
        base = self.problem.plant.params
        for name, value in state.plant:
            v0 = float(getattr(base, name))
            out.append(SliderSpec(name, v0 / PLANT_SPAN, v0 * PLANT_SPAN, "log",
                                  units.get(name, ""), value, "plant"))  # fmt: skip
        return out

    def check_value(self, state: PageState, name: str, text) -> float:
        """A typed value for slider ``name``, checked: finite, inside the slider's box, and
        accepted by the controller or plant. Raises ValueError with the reason."""
        spec = {s.name: s for s in self.sliders(state)}.get(name)
        if spec is None:
            raise ValueError(f"no field named {name!r}")
        v = _number(text)
        if not spec.low <= v <= spec.high:
            raise ValueError(f"{name} = {v!r} is outside its box [{spec.low:g}, {spec.high:g}]"
                             f"{' ' + spec.unit if spec.unit else ''}")  # fmt: skip
        self.problem_for(state.with_value(name, v))  # the loader's own checks
        return v

    def check_sample_period(self, state: PageState, text) -> float | None:
        """The typed sample period [s] ("" or "continuous": None), checked: it must divide
        the stored output step. Raises ValueError with the reason."""
        s = str(text).strip().lower()
        if s in ("", "continuous", "none"):
            return None
        v = _number(s)
        if v <= 0:
            raise ValueError(f"sample period must be > 0 s, got {v!r}")
        step = self.problem.objective.sample_dt / self.refine
        ratio = step / v
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(f"sample period {v:g} s must divide the output step {step:g} s "
                             "into an integer number of periods")  # fmt: skip
        self.problem_for(dataclasses.replace(state, sample_period=v))
        return v

    def check_reference(self, text) -> str:
        """A typed reference (the CLI spelling); raises ValueError with the reason."""
        from ..references import parse_reference

        s = str(text).strip()
        parse_reference(s)
        return s

    def check_scenarios(self, text) -> int:
        """A typed number of band scenarios; raises ValueError with the reason."""
        return _integer(text, "scenarios", 1, MAX_SCENARIOS)

    def check_cycles(self, text) -> int:
        """A typed number of optimizer cycles; raises ValueError with the reason."""
        return _integer(text, "optimizer cycles", 1, 100_000)

    # -- the problem a state stands for ----------------------------------------------------
    def problem_dict(self, state: PageState) -> dict:
        """The problem dict (``TuningProblem.to_dict`` layout) that reproduces ``state``: the
        page's controller, gains, sample period, plant parameters and reference (listed
        first; a reference the problem does not have is added with weight 1)."""
        d = _copy(self._base)
        d["plant"]["params"].update(dict(state.plant))
        c = d["controller"]
        tun = dict(state.tunables)
        if state.controller == self.problem.controller_name:
            settings = dict(c["settings"])
            tune = {k: v for k, v in c["tune"].items() if k in tun}
        else:
            settings = {}
            tune = {}
            for s in self.sliders(state):
                if s.group == "gain" and s.name in self._controller_default(
                    state.controller
                ).gains_type.NAMES:
                    tune[s.name] = {"low": s.low, "high": s.high, "scale": s.scale}
        settings.update(tun)
        settings.pop("sample_period", None)
        if state.sample_period is not None:
            settings["sample_period"] = float(state.sample_period)
        d["controller"] = {"name": state.controller, "settings": settings,
                           "design": c["design"], "tune": tune}  # fmt: skip
        refs = [r for r in d["references"] if r["r"] == state.reference]
        refs = refs or [{"r": state.reference, "weight": 1.0}]
        d["references"] = refs + [r for r in d["references"] if r["r"] != state.reference]
        if "uncertainty" in d and d["uncertainty"].get("out_of_sample", {}).get("seed") is None:
            d["uncertainty"].pop("out_of_sample", None)
        return d

    def problem_for(self, state: PageState) -> TuningProblem:
        """The validated problem of ``state`` (the loader's ValueError names what is wrong)."""
        return problem_from_dict(self.problem_dict(state), source="the page")

    # -- one evaluation --------------------------------------------------------------------
    def evaluate(self, state: PageState) -> dict:
        """Run the page's loop: series, metrics, constraints, the band and the Bode plot.

        Never raises for a bad or unstable candidate: ``error`` holds a refused state's
        reason; a failed run has ``success`` False with its message and failure time.
        """
        from ..simulate import simulate

        t0 = time.perf_counter()
        try:
            problem = self.problem_for(state)
        except ValueError as exc:
            return {"error": str(exc), "state": state}
        ref = problem.references[0]
        ctrl = problem.controller
        try:
            res = simulate(problem.plant, ctrl, ref.signal, objective=problem.objective,
                           integrator=problem.integrator, refine=self.refine)  # fmt: skip
        except ValueError as exc:
            return {"error": str(exc), "state": state}
        out = {
            "state": state,
            "error": None,
            "t": res.t,
            "x1": res.x[:, 0],
            "r": res.r,
            "e1": res.e1,
            "u": res.u,
            "p": res.x[:, 2],
            "p_limit": float(problem.plant.to_vector()[P_PD]),
            "success": bool(res.success),
            "message": res.message,
            "failure_time": res.stats.get("failure_time_s"),
            "metrics": _metrics(res),
            "constraints": _constraints(problem, res, self.refine),
            "gains": {n: float(v) for n, v in zip(ctrl.tunable_names(), ctrl.tunable_vector(),
                                                  strict=True)},  # fmt: skip
            "sim_wall_s": res.stats["wall_time_s"],
        }
        out["band"] = self._band(problem, state) if state.band else None
        # the Bode plot depends on the plant and, for the linear law, its gains only
        key = (state.plant, state.controller, state.sample_period,
               state.tunables if state.controller == "pid" else None)  # fmt: skip
        if key not in self._bode_cache:
            self._bode_cache = {key: _bode(problem)}
        out["bode"] = self._bode_cache[key]
        out["wall_s"] = time.perf_counter() - t0
        return out

    def _scenarios(self, problem: TuningProblem, n: int):
        """The uncertainty set of the band (the problem's, drawn with ``n`` scenarios)."""
        from ..uncertainty.spec import uncertainty_from_dict

        key = n
        if key not in self._band_cache:
            spec = self.problem.uncertainty
            if spec is None:
                spec = uncertainty_from_dict(dict(DEFAULT_UNCERTAINTY, n=n), self.problem.plant,
                                             source="the page's default band")  # fmt: skip
            elif spec.sampler != "corners":
                spec = dataclasses.replace(spec, n=n)
            self._band_cache = {key: spec.sample()}
        return self._band_cache[key]

    def _band(self, problem: TuningProblem, state: PageState) -> dict:
        from ..simulate import simulate_batch

        sset = self._scenarios(problem, state.n_scenarios)
        key = (state.plant, state.n_scenarios)  # the scenarios of this page plant
        if key not in self._plants_cache:
            self._plants_cache = {key: sset.plants(problem.plant)}
        plants = self._plants_cache[key]
        ctrl = problem.controller
        ref = problem.references[0]
        res = simulate_batch(
            problem.plant, ctrl, ref.signal, ctrl.tunable_vector()[None, :], plants=plants,
            objective=problem.objective, integrator=problem.integrator, grid=True,
            columns=ctrl.tunable_names(),
        )  # fmt: skip
        t = res.t_grid
        x = res.x_grid
        r = ref.signal(t)[0]
        e = x - r[None, :]
        u = res.u_grid
        failed = ~res.success
        obj = res.objective[res.success]
        fail_t = res.metrics[failed, _metric_index("failure_time")]
        with np.errstate(all="ignore"):
            band = {
                "t": t,
                "x_lo": _nanmin(x), "x_hi": _nanmax(x),
                "e_lo": _nanmin(e), "e_hi": _nanmax(e),
                "u_lo": _nanmin(u), "u_hi": _nanmax(u),
            }  # fmt: skip
        band.update(
            n=int(res.success.size),
            n_failed=int(failed.sum()),
            failures=[
                {"scenario": int(i), "message": m, "time": float(tf)}
                for i, m, tf in zip(np.flatnonzero(failed), np.array(res.messages())[failed],
                                    fail_t, strict=True)
            ],  # fmt: skip
            obj_median=float(np.median(obj)) if obj.size else None,
            obj_worst=float(obj.max()) if obj.size else None,
            sampler=sset.sampler,
            wall_s=res.wall_time,
        )
        return band

    # -- saving ----------------------------------------------------------------------------
    def save(self, state: PageState, folder) -> dict:
        """Write ``best.json`` (strict JSON, the layout ``ehss simulate --gains`` reads) and
        ``problem.toml`` (loadable by ``ehss.tuning.load_problem``) into ``folder``."""
        from pathlib import Path

        from ..io import atomic_path
        from ..simulate import simulate
        from ..tuning.robust import RobustObjective

        folder = Path(folder)
        problem = self.problem_for(state)
        d = self.problem_dict(state)
        ctrl = problem.controller
        res = simulate(problem.plant, ctrl, problem.references[0].signal,
                       objective=problem.objective, integrator=problem.integrator,
                       refine=self.refine)  # fmt: skip
        G = ctrl.tunable_vector()[None, :]
        names = ctrl.tunable_names()
        cols = [names.index(n) for n in problem.names]
        cost = float(RobustObjective(problem, [problem.plant])(G[:, cols])[0])
        best = {
            "controller": problem.controller_name,
            "gains": {**ctrl.gains.as_dict(),
                      **{n: float(getattr(ctrl, n)) for n in ctrl.SETTING_SLOTS}},
            "settings": ctrl.settings(),
            "tuned": list(problem.names),
            "objective": cost,  # the problem's cost on the nominal plant
            "reference": problem.references[0].r,
            "obj": res.objective,  # the page's Obj on that reference
            "success": res.success,
            "message": res.message,
            "metrics": res.summary()["metrics"],
        }  # fmt: skip
        folder.mkdir(parents=True, exist_ok=True)
        write_json_atomic(folder / "best.json", best)
        with atomic_path(folder / "problem.toml") as tmp:
            tmp.write_text(_TOML_HEAD + to_toml(d), encoding="utf-8")
        return best


_TOML_HEAD = (
    "# The state of an `ehss app` page as a tuning problem (schema: docs/tuning.md).\n"
    "#   ehss app --problem problem.toml      opens the same page\n"
    "#   ehss simulate --problem problem.toml --gains best.json --refine 1\n\n"
)


def _copy(d):
    import copy

    return copy.deepcopy(d)


def _metric_index(name: str) -> int:
    from ..objective import METRIC_INDEX

    return METRIC_INDEX[name]


def _nanmin(a):
    ok = ~np.isnan(a).all(axis=0)
    out = np.full(a.shape[1], np.nan)
    out[ok] = np.nanmin(a[:, ok], axis=0)
    return out


def _nanmax(a):
    ok = ~np.isnan(a).all(axis=0)
    out = np.full(a.shape[1], np.nan)
    out[ok] = np.nanmax(a[:, ok], axis=0)
    return out


def _metrics(res) -> dict:
    """The page's metrics of one run (a failed run's cover [0, failure time])."""
    m = res.metrics
    return {
        "Obj": res.objective,  # +inf for a failed run
        "ISE": m["ise"],
        "late max|e1|": m["late_max_abs_e1"],
        "peak current": m["max_abs_u"],
        "TV(u)": m["total_variation_u"],
        "pressure margin": 1.0 - m["peak_pressure_ratio"],
    }


#: Units of the page's metrics.
METRIC_UNITS = {"Obj": "m^2 + A^2", "ISE": "m^2 s", "late max|e1|": "m", "peak current": "A",
                "TV(u)": "A", "pressure margin": "1 (1 - max|xi3|/P_d)"}  # fmt: skip


def _constraints(problem: TuningProblem, res, refine: int) -> list[dict]:
    """Each constraint of the problem on this run: value, bound, met or violated (the grid
    metrics from the stored samples on the objective grid, every ``refine``-th one)."""
    from ..tuning.robust import grid_metrics

    out = []
    grid = None
    for c in problem.constraints:
        unit, needs_grid = CONSTRAINT_METRICS[c.metric]
        if not res.success:
            v = math.nan
        elif needs_grid:
            if grid is None:
                t, x = res.t[::refine], res.x[::refine, 0]
                sig = problem.references[0].signal
                r_final = float(sig(np.array([problem.objective.t_final]))[0][0])
                grid = grid_metrics(t, x[None, :], sig(t)[0], r_final)
            v = float(grid[c.metric][0]) if c.metric in grid else math.nan
        else:
            v = float(res.metrics[c.metric])
        met = bool(res.success and math.isfinite(v) and v <= c.max)
        out.append({"metric": c.metric, "value": v, "max": c.max, "unit": unit,
                    "mode": c.mode, "met": met})  # fmt: skip
    return out


def _bode(problem: TuningProblem) -> dict:
    """The valve-to-position Bode plot of the plant linearised at rest, and for a linear
    law (PID) the closed loop r -> xi1 (docs/app.md, "What the page holds")."""
    from ..analysis.frequency import pid_gains_of, pid_loop_response
    from ..analysis.linearize import equilibrium, jacobians

    w = BODE_OMEGA
    try:
        A, B = jacobians(problem.plant, equilibrium(problem.plant, 0.0))
        M = 1j * w[:, None, None] * np.eye(3)[None] - A[None]
        g = np.linalg.solve(M, np.broadcast_to(B, (w.size, 3, 1)))[:, 0, 0]
    except (ValueError, np.linalg.LinAlgError) as exc:
        return {"omega": w, "error": str(exc)}
    out = {"omega": w, "plant_db": 20 * np.log10(np.abs(g)),
           "plant_phase": np.degrees(np.unwrap(np.angle(g))), "closed_loop": None}  # fmt: skip
    pid = pid_gains_of(problem.controller)
    if pid is not None and problem.controller.sample_period is None:
        T = pid_loop_response(problem.plant, pid, w)
        out["closed_loop"] = {"db": 20 * np.log10(np.abs(T)),
                              "phase": np.degrees(np.unwrap(np.angle(T)))}  # fmt: skip
    return out


# -- TOML --------------------------------------------------------------------------------------
def _key(k: str) -> str:
    import json
    import re

    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _value(v) -> str:
    import json

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"a problem file holds finite numbers only, got {v!r}")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v if x is not None) + "]"
    raise ValueError(f"cannot write {type(v).__name__} {v!r} to TOML")


def _is_table_list(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def to_toml(d: dict, prefix: str = "") -> str:
    """``d`` (a problem dict of plain values) as TOML text: scalars and lists first, then
    sub-tables, then arrays of tables; None values are left out (the loader's default)."""
    import numpy as _np

    lines = []
    subs, arrays = [], []
    for k, v in d.items():
        if isinstance(v, _np.generic):
            v = v.item()
        if v is None:
            continue
        if isinstance(v, dict):
            subs.append((k, v))
        elif _is_table_list(v):
            arrays.append((k, v))
        elif isinstance(v, list) and not v:
            continue
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    text = "\n".join(lines) + ("\n" if lines else "")
    for k, v in subs:
        name = f"{prefix}{_key(k)}"
        text += f"\n[{name}]\n" + to_toml(v, name + ".")
    for k, items in arrays:
        name = f"{prefix}{_key(k)}"
        for item in items:
            text += f"\n[[{name}]]\n" + to_toml(item, name + ".")
    return text
