"""The simulation engine: one public :func:`simulate`, one batch path, one result type.

Integrators (``Integrator.method``):

- ``"sdirk"`` (what ``auto`` runs for most loops): compiled L-stable SDIRK4 with
  simplified Newton on every stage and error control; steps cross output points where u,
  interpolated directly from step endpoints, passes an error check, and land on them
  elsewhere (u is never re-evaluated at interpolated states: the high-gain law would
  amplify their error). The Newton iteration is what copes with the strongly nonlinear
  boundary layer of the paper variant's v and the orifice law at supply pressure, where a
  linearly implicit method crawls. Its first ``Integrator.bdf_startup`` seconds are
  integrated by BDF. Its steps end on the valve switch u = 0, where the orifice law changes
  branch (located, each step on one smooth branch; kernels/sdirk.py).
- ``"bdf"``: compiled variable-order BDF/NDF (orders 1-5) with box-constrained Newton for
  the estimates, 3-10x fewer RHS evaluations on smooth, well-damped loops; ``auto`` runs it
  where the controller's ``auto_method`` says so (the certainty-equivalence reading), not
  elsewhere, because it damps the paper variant's Hopf chattering and steps at its
  stability limit on lightly damped loops (PID) (docs/numerics.md).
- ``"rodas"``: compiled Rosenbrock RODAS 4(3); fast on smooth loops (the
  certainty-equivalence variant), very slow on the paper variant (kept for comparison).
- ``"rk4"``: compiled classical RK4 at the fixed step ``dt``, the law re-evaluated in every
  stage; the converged fine-step reference for chattering loops.
- ``"radau"``: scipy ``solve_ivp(method="Radau")`` on the same compiled right-hand side; the
  slow reference of the tests.

A controller with ``sample_period`` set is run through a zero-order hold whatever the
method: u (and the adaptation rates) are computed once per period and held while the plant
is integrated with RK4 substeps.

A diverging or invalid run is a result with ``success=False`` and a message; the batch path
never raises on a candidate. See docs/numerics.md for measured accuracy and cost.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from . import kernels as _k
from .io import OutputSet, atomic_path, dumps_strict
from .kernels.status import MESSAGES, Status
from .objective import METRICS, Objective
from .plant import N_PLANT_STATES, P_PD, P_SNA, P_SNP, P_SNV, P_SNX, P_SSEED, STATE_LABELS, Plant
from .plants.registry import REGISTRY as PLANTS
from .plants.registry import is_plant

__all__ = [
    "Integrator",
    "SimulationResult",
    "BatchResult",
    "simulate",
    "simulate_batch",
    "default_atol",
    "STATUS_MESSAGES",
]

# Every Integrator.method (kernels/settings.py: METHOD_CODES, with its compiled kernel).
METHODS = tuple(_k.METHOD_CODES)

STATUS_MESSAGES = {int(k): v for k, v in MESSAGES.items()}


@dataclass(frozen=True)
class Integrator:
    """Numerical settings (all explicit, with named defaults).

    Parameters
    ----------
    method : {"auto", "sdirk", "bdf", "rodas", "rk4", "radau"}
        ``auto`` (default) is the controller's ``auto_method``: ``sdirk``, or ``bdf`` for
        the certainty-equivalence reading of the adaptive backstepping law; a continuous
        sliding-mode law with pure sign switching, whose discontinuous right-hand side no
        error-controlled method can step across, runs ``rk4`` at ``dt``.
    rtol : float
        Relative tolerance [1] of the error-controlled methods.
    atol_scale : tuple of 3 floats
        Typical magnitudes of (xi1 [m], xi2 [m/s], xi3 [Pa]); the absolute tolerance of
        each state is ``rtol * scale`` (controller states use their box range).
    dt : float
        Step of ``"rk4"`` [s].
    zoh_substeps : int
        RK4 substeps of the plant per zero-order-hold period.
    h_init, h_max : float
        First and largest step [s]. ``h_max`` 0.2 s: at 0.05 s the quiet stretch after the
        transient takes 360 of a run's steps; at 0.2 s the paper variant's SDIRK needs 0.88x
        the RHS evaluations and BDF 0.62x at 15 points, where the largest Obj error against
        SDIRK at rtol 1e-9 stays 7.0e-8 / 7.6e-8 (docs/numerics.md).
    max_steps : int
        Step budget of the error-controlled methods and of fixed-step RK4; a run past it
        fails with status MAX_STEPS (bounds the cost of a chattering candidate during
        tuning). A digital controller (zero-order hold) takes exactly t_final /
        sample_period steps and is not bounded by it.
    bdf_startup : float
        Start-up of ``"sdirk"`` [s], rounded to the objective grid: the first
        ``bdf_startup`` seconds are integrated by BDF, then SDIRK continues from the state
        reached (0: SDIRK from t = 0). The start-up (load pressure at supply, estimates
        running into their bounds) took 40-90 % of SDIRK's RHS evaluations; BDF needs a
        fifth of them there, and the Hopf chattering it would damp sets in only after the
        transient (docs/numerics.md).
    max_step_rate : float
        Chattering recogniser of the compiled error-controlled methods [accepted steps per
        s of simulated time]: a run that takes more than ``max_step_rate * 0.05`` steps
        inside one 0.05 s window after the first (the start-up, whose short steps are
        physics) fails with status CHATTER. A loop chattering at 1-3 kHz needs 20 000 to
        60 000 steps per second; a smooth one after its start-up, tens to hundreds.
        Inside the start-up window, a run whose mean step is below 1 ns after 2 000 or
        more steps has stalled and fails with status UNDERFLOW (the hard start of the paper
        variant averages 1 us; a Jacobian whose pressure column steps onto the flat side of
        the orifice kink stalls candidates of the adaptive robust law in 3 us, which is why
        that column steps toward zero pressure, docs/numerics.md). Default inf (off); the
        experiments' tuning runs use ``ExperimentSpec.tuning_max_step_rate``.
    """

    method: str = "auto"
    rtol: float = 1e-7
    atol_scale: tuple[float, float, float] = (0.01, 0.1, 1e6)
    dt: float = 1e-5
    zoh_substeps: int = 1
    h_init: float = 1e-6
    h_max: float = 0.2
    max_steps: int = 5_000_000
    max_step_rate: float = math.inf
    bdf_startup: float = 0.01

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"Integrator.method must be one of {METHODS}, got {self.method!r}")
        if not (0 < self.rtol < 1):
            raise ValueError(f"Integrator.rtol must be in (0, 1), got {self.rtol!r}")
        if not (math.isfinite(self.bdf_startup) and self.bdf_startup >= 0):
            raise ValueError(
                f"Integrator.bdf_startup must be a finite time >= 0 [s] (0: off), got "
                f"{self.bdf_startup!r}"
            )
        for name in ("dt", "h_init", "h_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"Integrator.{name} must be a finite step > 0 [s], got {v!r}")
        if len(self.atol_scale) != 3 or not all(s > 0 for s in self.atol_scale):
            raise ValueError(
                f"Integrator.atol_scale must be 3 positive magnitudes, got {self.atol_scale!r}"
            )
        if not (self.max_step_rate > 0):
            raise ValueError(
                f"Integrator.max_step_rate must be > 0 steps/s (inf: off), got "
                f"{self.max_step_rate!r}"
            )
        if int(self.zoh_substeps) < 1 or int(self.max_steps) < 1:
            raise ValueError("Integrator.zoh_substeps and max_steps must be integers >= 1")


def resolve_method(controller, integrator: Integrator) -> str:
    """The method ``auto`` stands for, for this controller."""
    if integrator.method != "auto":
        return integrator.method
    if controller.discontinuous and controller.sample_period is None:
        return "rk4"
    return controller.auto_method


def default_atol(controller, integrator: Integrator, plant=None) -> np.ndarray:
    """Absolute tolerance per state: rtol times a typical magnitude (the controller states'
    magnitudes come from ``controller.state_scale()``, those of the plant's states after the
    controller's from ``plant.tail_scale()``; no plant: none of those)."""
    tail = np.zeros(0) if plant is None else plant.tail_scale()
    scale = np.concatenate([integrator.atol_scale, controller.state_scale(), tail])
    return integrator.rtol * scale.astype(float)


def _metrics_dict(m: np.ndarray) -> dict:
    out = {name: float(m[i]) for i, (name, _, _) in enumerate(METRICS)}
    return out


@dataclass
class SimulationResult:
    """Time series and scores of one closed-loop run.

    Arrays are unsqueezed: ``x`` has shape (n_samples, n_states) with ``state_labels``.
    """

    t: np.ndarray  # [s]
    x: np.ndarray  # states, see state_labels
    u: np.ndarray  # valve current [A]
    r: np.ndarray  # reference [m]
    state_labels: tuple[str, ...]
    metrics: dict
    success: bool
    status: int
    message: str
    stats: dict
    settings: dict = field(default_factory=dict)
    n_tail: int = 0  # the plant's states after the controller's (ehss.plants.registry)

    @property
    def e1(self) -> np.ndarray:
        """Tracking error xi1 - r [m]."""
        return self.x[:, 0] - self.r

    @property
    def objective(self) -> float:
        """The paper's Obj (MyEq888); +inf for a failed run."""
        return self.metrics["objective"] if self.success else math.inf

    @property
    def estimates(self) -> np.ndarray:
        """The controller's internal states (the columns between the measured block and the
        plant's tail states)."""
        return self.x[:, N_PLANT_STATES : self.x.shape[1] - self.n_tail]

    def summary(self) -> dict:
        """JSON-ready scores; a failed run's metrics cover only [0, failure_time_s].

        For a failed run ``objective`` (and the partial sum ``metrics["objective"]``) and
        ``metrics["steady_state_e1"]`` (there is no t_final) are None, so is
        ``late_max_abs_e1`` when the run ended before ``t_late``, and ``metrics_partial`` is
        True; ``max_abs_u`` is None when the current became NaN or no step was taken.
        """
        metrics = dict(self.metrics)
        if not self.success:
            metrics["objective"] = None
            metrics["steady_state_e1"] = None
            t_fail = self.stats.get("failure_time_s")
            t_late = (self.settings.get("objective") or {}).get("t_late")
            if "late_max_abs_e1" in metrics and t_fail is not None and t_late is not None \
                    and t_fail <= t_late:  # fmt: skip
                metrics["late_max_abs_e1"] = None  # the late window was never reached
        no_step = not self.success and self.stats.get("steps") == 0
        if "max_abs_u" in metrics and (no_step or not np.isfinite(self.u).all()):
            metrics["max_abs_u"] = None  # a NaN current, or a run refused whole, has no peak
        return {
            "success": self.success,
            "status": self.status,
            "message": self.message,
            "objective": self.objective,  # +inf when failed: null in the JSON files
            "metrics_partial": not self.success,
            "failure_time_s": self.stats.get("failure_time_s"),
            "metrics": metrics,
            "stats": self.stats,
            "settings": self.settings,
        }

    def save(self, path) -> Path:
        """Write ``.npz`` (one file) or, for a directory, ``timeseries.csv`` + ``result.json``.

        Files are written to temporaries in the same folder and renamed into place
        (``result.json`` last), so an interrupted save leaves the old files.
        """
        path = Path(path)
        if path.suffix == ".npz":
            with atomic_path(path) as tmp, open(tmp, "wb") as fh:
                np.savez(fh, t=self.t, x=self.x, u=self.u, r=self.r, meta=self._meta_json())
            return path
        with OutputSet(path, last="result.json") as files:
            self.write_files(files)
        return path

    def _meta_json(self) -> str:
        return dumps_strict(dict(self.summary(), state_labels=list(self.state_labels),
                                 plant_tail_states=self.n_tail))  # fmt: skip

    def write_files(self, files: OutputSet) -> None:
        """Stage ``timeseries.csv`` and ``result.json`` into ``files`` (an OutputSet)."""
        with open(files.path("timeseries.csv"), "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t_s", *self.state_labels, "u_A", "r_m", "e1_m"])
            e1 = self.e1
            for i in range(self.t.size):
                w.writerow(
                    [f"{self.t[i]:.9g}", *(f"{v:.12g}" for v in self.x[i]),
                     f"{self.u[i]:.12g}", f"{self.r[i]:.12g}", f"{e1[i]:.12g}"]
                )  # fmt: skip
        files.path("result.json").write_text(self._meta_json() + "\n")

    @classmethod
    def load(cls, path) -> SimulationResult:
        path = Path(path)
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                t, x, u, r = z["t"], z["x"], z["u"], z["r"]
        else:
            meta = json.loads((path / "result.json").read_text())
            data = np.loadtxt(path / "timeseries.csv", delimiter=",", skiprows=1, ndmin=2)
            ns = len(meta["state_labels"])
            t, x, u, r = data[:, 0], data[:, 1 : 1 + ns], data[:, 1 + ns], data[:, 2 + ns]
        metrics = {k: (math.nan if v is None else v) for k, v in meta["metrics"].items()}
        return cls(
            t=t, x=x, u=u, r=r, state_labels=tuple(meta["state_labels"]),
            metrics=metrics, success=meta["success"], status=meta["status"],
            message=meta["message"], stats=meta["stats"], settings=meta["settings"],
            n_tail=int(meta.get("plant_tail_states", 0)),
        )  # fmt: skip


@dataclass
class BatchResult:
    """Scores of many runs: one row per (gain vector, plant), row-major over gains.

    ``objective`` is +inf where a run failed, except for runs abandoned at their cap
    (``abandoned``), where it is the partial objective: a lower bound of the full one.
    ``metrics`` has columns named by :data:`ehss.objective.METRICS`. With ``grid=True``,
    ``t_grid`` [s], ``x_grid`` (position [m]) and ``u_grid`` (applied current [A]) hold the
    runs on the objective grid; samples after a failure are NaN.
    """

    gains: np.ndarray
    objective: np.ndarray
    metrics: np.ndarray  # (n, N_METRICS)
    success: np.ndarray
    status: np.ndarray
    wall_time: float
    n_gains: int = 0
    n_plants: int = 1
    t_grid: np.ndarray | None = None
    x_grid: np.ndarray | None = None
    u_grid: np.ndarray | None = None

    @property
    def abandoned(self) -> np.ndarray:
        return self.status == int(Status.ABANDONED)

    def messages(self) -> list[str]:
        return [STATUS_MESSAGES.get(int(s), "unknown") for s in self.status]

    def by_plant(self, values) -> np.ndarray:
        """``values`` (one per row) as an (n_gains, n_plants) array."""
        return np.asarray(values).reshape(self.n_gains, self.n_plants)


def _prepare(plant, controller, reference, objective, integrator):
    from .controllers import Controller
    from .references import parse_reference

    if not is_plant(plant):
        raise ValueError(
            f"plant must be a registered plant model ({', '.join(PLANTS)}), got "
            f"{type(plant).__name__}"
        )
    if not isinstance(controller, Controller):
        raise ValueError(
            f"controller must be a registered ehss controller, got {type(controller).__name__}"
        )
    if isinstance(reference, str):
        reference = parse_reference(reference)
    if not hasattr(reference, "to_vector"):
        raise ValueError(
            "reference must be an ehss.references reference (or its CLI spelling such as "
            f"'step:0.2'), got {type(reference).__name__}"
        )
    if not plant.sensors.ideal and controller.sample_period is None:
        raise ValueError(
            "Plant.sensors adds noise, quantisation or delay, which needs a digital controller: "
            f"set the controller's sample_period [s], got None for {controller.name!r}"
        )
    pp = plant.kernel_vector()
    rp = reference.to_vector()
    cp = controller.to_vector()
    dp = controller.design_vector()
    x0 = np.concatenate([np.array(plant.initial_signals()), controller.initial_state(plant),
                         plant.initial_tail()])  # fmt: skip
    atol = default_atol(controller, integrator, plant)
    n_obj = int(round(objective.t_final / objective.sample_dt))
    if abs(n_obj * objective.sample_dt - objective.t_final) > 1e-9 * objective.t_final:
        raise ValueError(
            f"Objective.t_final ({objective.t_final} s) must be a multiple of sample_dt "
            f"({objective.sample_dt} s)"
        )
    return pp, rp, cp, dp, x0, atol


# Largest stored time series of one run [bytes]; above it simulate refuses up front.
MAX_OUTPUT_BYTES = 1 << 30


def _as_reference(reference):
    """A SineSum, or the CLI spelling ("step:0.2", "sine:0.05", ...) parsed into one."""
    from .references import SineSum, parse_reference

    if isinstance(reference, str):
        return parse_reference(reference)
    if not isinstance(reference, SineSum):
        raise ValueError(
            "reference must be an ehss.references.SineSum (e.g. references.step(0.2)) or a "
            f"string such as 'step:0.2', got {type(reference).__name__} {reference!r}"
        )
    return reference


def _check_output_size(n_samples: int, n_states: int, objective: Objective, refine: int):
    size = n_samples * (n_states + 2) * 8  # X, U and r, float64
    if size > MAX_OUTPUT_BYTES:
        raise ValueError(
            f"the stored time series would take {size / 2**30:.3g} GiB ({n_samples} samples x "
            f"{n_states + 2} columns x 8 bytes; limit {MAX_OUTPUT_BYTES / 2**30:g} GiB) for "
            f"t_final = {objective.t_final:g} s at refine = {refine}; lower refine (--refine) "
            "or the horizon (--t-final)"
        )


def _until_failure(t, X, U, t_fail):
    """Cut the series of a failed run after its last recorded sample (t <= failure time).

    Samples past the failure were never computed; they are dropped, not padded.
    """
    keep = t.size
    if math.isfinite(t_fail):
        keep = int(np.searchsorted(t, t_fail * (1 + 1e-12) + 1e-15, side="right"))
    # Trailing samples the integrator never wrote (still NaN) carry no information either.
    written = ~(np.isnan(X[:keep]).all(axis=1) & np.isnan(U[:keep]))
    keep = int(np.flatnonzero(written)[-1]) + 1 if written.any() else 0
    return t[:keep], X[:keep], U[:keep]


def _fixed_step(controller, integrator: Integrator, objective: Objective, refine: int):
    """(dt, hold) of the fixed-step kernel, or None for the adaptive methods."""
    if controller.sample_period is not None:
        dt, hold = float(controller.sample_period), True
    elif resolve_method(controller, integrator) == "rk4":
        dt, hold = float(integrator.dt), False
    else:
        return None
    ratio = objective.sample_dt / refine / dt
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        what = "sample_period" if hold else "Integrator.dt"
        raise ValueError(
            f"{what} must divide the output step {objective.sample_dt / refine:g} s "
            f"into an integer number of steps, got {dt:g} s"
        )
    return dt, hold


def simulate(
    plant: Plant,
    controller,
    reference,
    *,
    objective: Objective | None = None,
    integrator: Integrator | None = None,
    refine: int = 1,
) -> SimulationResult:
    """Simulate one closed loop over ``objective.t_final`` seconds.

    Parameters
    ----------
    plant : Plant
    controller
        A registered controller (``ehss.controllers.registry``: adaptive-backstepping,
        backstepping, sliding-mode, pid, adaptive-robust).
    reference : SineSum
        r(t) (or its CLI spelling, e.g. ``"step:0.2"``).
    objective : Objective
        Horizon, sampling grid and weights of Obj (defaults: 20 s, 0.01 s, 1, 1).
    integrator : Integrator
    refine : int
        Store ``refine`` samples per objective sample (for smooth plots); the objective
        always uses the 0.01 s grid.

    Returns
    -------
    SimulationResult
        ``success=False`` with a message where the run failed; never raises for that.
    """
    objective = objective or Objective()
    integrator = integrator or Integrator()
    reference = _as_reference(reference)
    if isinstance(refine, bool) or not (isinstance(refine, int | np.integer) or (
            isinstance(refine, float) and refine.is_integer())) or refine < 1:  # fmt: skip
        raise ValueError(f"refine must be an integer >= 1, got {refine!r}")
    refine = int(refine)
    pp, rp, cp, dp, x0, atol = _prepare(plant, controller, reference, objective, integrator)
    if isinstance(reference, str):
        from .references import parse_reference

        reference = parse_reference(reference)
    n_out = int(round(objective.t_final / objective.sample_dt)) * refine
    _check_output_size(n_out + 1, x0.size, objective, refine)
    t = np.arange(n_out + 1) * (objective.sample_dt / refine)
    # NaN, not zeros: a sample the integrator never reached must not look like data.
    X = np.full((n_out + 1, x0.size), np.nan)
    U = np.full(n_out + 1, np.nan)
    m = np.zeros(_k.N_METRICS)
    fixed = _fixed_step(controller, integrator, objective, refine)
    t0 = time.perf_counter()
    if fixed is not None:
        dt, hold = fixed
        s = _k.run_settings(
            integrator, objective, method=_k.METHOD_FIXED, refine=refine, dt=dt, hold=hold
        )
        # a digital loop reads its sensors' noise from the shared table (empty for RK4)
        _k.fixed_run(x0, pp, rp, cp, dp, s, X, U, m, _noise_table(pp[None, :], s))
        method = "zoh" if hold else "rk4"
    elif resolve_method(controller, integrator) == "radau":
        _radau(x0, objective, pp, rp, cp, dp, integrator, atol, refine, X, U, m)
        method = "radau"
    else:
        method = resolve_method(controller, integrator)
        code = _k.ADAPTIVE_METHODS[method]
        s = _k.run_settings(integrator, objective, method=code, refine=refine)
        # SDIRK and BDF compiled with the state size a constant where it is specialised
        # (kernels/linalg.py); RODAS, off the tuning path, keeps its one generic version
        dim = () if code == _k.METHOD_RODAS else (_k.size_tag(x0.size),)
        _k.ADAPTIVE_KERNELS[code](x0, pp, rp, cp, dp, atol, s, X, U, m, *dim)
    wall = time.perf_counter() - t0
    status = int(m[_k.M_STATUS])
    if status != int(Status.OK):
        t, X, U = _until_failure(t, X, U, m[_k.M_TFAIL])
    r = reference(t)[0]
    labels = (*STATE_LABELS, *controller.state_labels(), *plant.tail_labels)
    stats = {
        "method": method,
        "steps": int(m[_k.M_NSTEP]),
        "rejected": int(m[_k.M_NREJ]),
        "rhs_evaluations": int(m[_k.M_NRHS]),
        "wall_time_s": wall,
        "failure_time_s": None if math.isnan(m[_k.M_TFAIL]) else float(m[_k.M_TFAIL]),
    }
    settings = {
        "integrator": _fields(integrator),
        "objective": _fields(objective),
        "sample_period": controller.sample_period,
        "refine": refine,
        "plant": plant.model,
    }
    message = STATUS_MESSAGES[status]
    if method == "rk4" and status == int(Status.MAX_STEPS) and stats["steps"] == 0:
        # the fixed step knows its cost before the run and refuses the horizon whole
        message += (f" (the fixed RK4 step dt = {dt:g} s needs t_final / dt = "
                    f"{objective.t_final / dt:.0f} steps: raise Integrator.max_steps "
                    "(--max-steps) above that, or give the law a boundary layer)")  # fmt: skip
    return SimulationResult(
        t=t, x=X, u=U, r=r, state_labels=labels, metrics=_metrics_dict(m),
        n_tail=len(plant.tail_labels),
        success=status == int(Status.OK), status=status, message=message,
        stats=stats, settings=settings,
    )  # fmt: skip


def _fields(settings) -> dict:
    """A frozen dataclass of scalars and tuples (Integrator, Objective) as a dict: what
    ``dataclasses.asdict`` returns for them, without its deep copy (50 us per
    ``simulate`` call)."""
    return {f.name: getattr(settings, f.name) for f in fields(settings)}


def _radau(x0, objective, pp, rp, cp, dp, integrator, atol, refine, X, U, m):
    """scipy Radau on the compiled right-hand side; fills X, U, m like the kernels.

    Stepped one step at a time so that ``Integrator.max_steps`` bounds it like the compiled
    methods (status MAX_STEPS), and a non-finite or over-pressure state stops it at once.
    """
    from scipy.integrate import Radau

    n = x0.size
    scratch = np.empty(n)

    def rhs(t, x):
        out = np.empty(n)
        _k.closed_loop(t, x, pp, rp, cp, dp, out)
        return out

    t_grid = np.arange(X.shape[0]) * (objective.sample_dt / refine)
    pd = pp[P_PD]
    s = _k.run_settings(integrator, objective, method=None, refine=refine)
    _k._init_metrics(m)

    def record(j, y):
        u = _k.control_only(t_grid[j], y, pp, rp, cp, dp, scratch)
        _k._record(j, t_grid[j], y, u, rp, s, (X, U, m))
        _k._track_u(u, y, pd, m)
        return _k._check_state(t_grid[j], y, u, pd, math.inf, m)

    solver = Radau(rhs, 0.0, x0, objective.t_final, rtol=integrator.rtol, atol=atol)
    j = 0
    ok = record(0, x0.copy())
    nstep = 0
    while ok and j + 1 < t_grid.size:
        if nstep >= int(integrator.max_steps):
            m[_k.M_STATUS] = int(Status.MAX_STEPS)
            m[_k.M_TFAIL] = solver.t
            break
        solver.step()
        nstep += 1
        if solver.status == "failed":
            m[_k.M_STATUS] = int(Status.SOLVER)
            m[_k.M_TFAIL] = solver.t
            m[_k.M_NSTEP] = nstep
            break
        if not np.isfinite(solver.y).all() or abs(solver.y[2]) >= pd * (1 + _k.PRESSURE_MARGIN):
            _k._check_state(solver.t, solver.y, 0.0, pd, math.inf, m)
            break
        dense = solver.dense_output()
        done = solver.status == "finished"
        while j + 1 < t_grid.size and (done or t_grid[j + 1] <= solver.t * (1 + 1e-14)):
            j += 1
            if not record(j, np.asarray(dense(t_grid[j]), dtype=float)):
                ok = False
                break
    m[_k.M_NSTEP] = nstep
    m[_k.M_NRHS] = solver.nfev


# The largest shared sensor-noise table [rows of 4 standard normals]: 2^21 rows (64 MiB)
# cover 209 s at a 1e-4 s period; the draws of later samples are computed in the run.
NOISE_TABLE_ROWS = 2**21
_noise_tables: dict = {}


def _noise_table(PP: np.ndarray, settings: np.ndarray) -> np.ndarray:
    """The sensor-noise table the rows of a zero-order-hold batch share (docs/tuning.md,
    "The digital loop's cost"): drawn once per (seed, length) in this process, when every
    row has the same noise seed and some noise; else an empty table. Sets the settings'
    ``S_NSEED`` to the table's seed (-1 for none)."""
    settings[_k.S_NSEED] = -1.0
    seeds = np.unique(PP[:, P_SSEED])
    if (settings[_k.S_METHOD] != _k.METHOD_FIXED or settings[_k.S_HOLD] == 0.0
            or seeds.size != 1 or not PP[:, [P_SNX, P_SNV, P_SNP, P_SNA]].any()):  # fmt: skip
        return np.empty((0, 4))
    seed = int(seeds[0])
    n = min(int(round(settings[_k.S_T_FINAL] / settings[_k.S_DT])) + 1, NOISE_TABLE_ROWS)
    table = _noise_tables.get((seed, n))
    if table is None:  # (threads that race draw the same table twice: harmless)
        table = _k.noise_table(seed, n)
        _noise_tables.clear()  # one table at a time: a new horizon or seed replaces it
        _noise_tables[seed, n] = table
    settings[_k.S_NSEED] = seed
    return table


def _refused_rows(controller, gains: np.ndarray, names) -> np.ndarray:
    """Rows of ``gains`` whose gain values the controller's gains type refuses (a negative
    gain, a zero lambda): such a row is a recorded failure (``Status.INVALID``), not a run.
    Only checked when the columns are the controller's gains."""
    gtype = controller.gains_type
    out = np.zeros(gains.shape[0], dtype=bool)
    if tuple(names) != tuple(gtype.NAMES):
        return out
    for i, row in enumerate(gains):
        if not np.isfinite(row).all():
            continue
        try:
            gtype.from_vector(row)
        except ValueError:
            out[i] = True
    return out


def simulate_batch(
    plant: Plant,
    controller,
    reference,
    gains,
    *,
    plants=None,
    objective: Objective | None = None,
    integrator: Integrator | None = None,
    caps=None,
    grid: bool = False,
    columns=None,
    rows=None,
) -> BatchResult:
    """Score many gain vectors, on one plant or on each of many, in one compiled call.

    Parameters
    ----------
    plant : Plant
        The plant (ignored when ``plants`` is given).
    controller
        A registered controller; its gains are replaced row by row, its design model and
        every other setting stay as they are (a scenario never changes the controller).
    reference
        r(t) (or its CLI spelling, e.g. ``"step:0.2"``).
    gains : array (n, D)
        Gain vectors in ``controller.gains_type.NAMES`` order.
    plants : list of Plant, optional
        Scenarios: every gain row runs on every plant; rows are gains x plants, row-major
        (``BatchResult.by_plant`` reshapes).
    caps : array (n_rows,), optional
        Objective cap per row: a run stops once its partial Obj reaches its cap and reports
        that partial value (a lower bound; status ``ABANDONED``). Default: no cap.
    grid : bool
        Also return position and applied current on the objective grid (for envelopes);
        no per-step state is kept.
    columns : sequence of str, optional
        What the columns of ``gains`` are: gains or tunable settings of the controller
        (``controller.tunable_names()``, e.g. ``k_o``, ``epsilon``); default its gains.
    rows : array of int, optional
        Run only these rows of the gains x plants product (row-major indices
        ``g * n_plants + p``), in this order; the result has one row per entry (``caps``
        too), ``n_gains`` and ``n_plants`` still describe the product. Default: every row.

    Candidates that fail score +inf; nothing raises for a candidate. The ``"radau"``
    method is not available here.
    """
    objective = objective or Objective()
    integrator = integrator or Integrator()
    reference = _as_reference(reference)
    gains = np.atleast_2d(np.asarray(gains, dtype=float))
    names = tuple(controller.gains_type.NAMES if columns is None else columns)
    if gains.ndim != 2 or gains.shape[1] != len(names):
        raise ValueError(
            f"gains must have shape (n, {len(names)}) with columns {names}, got {gains.shape}"
        )
    slots = list(controller.slots_of(names))
    if integrator.method != "auto" and _k.METHOD_CODES[integrator.method] is None:
        compiled = ", ".join(repr(k) for k, c in _k.METHOD_CODES.items() if c is not None)
        raise ValueError(
            f"simulate_batch supports methods {compiled}, not {integrator.method!r}"
        )
    plants = [plant] if plants is None else list(plants)
    if not plants:
        raise ValueError("plants must hold at least one Plant, got an empty list")
    prepared = [_prepare(p, controller, reference, objective, integrator) for p in plants]
    shapes = {(q[0].size, q[4].size) for q in prepared}
    if len(shapes) > 1:
        raise ValueError(
            "plants of one batch must be one model with the same states (the same model and "
            f"the same spool and friction options), got kernel vectors and states of sizes "
            f"{sorted(shapes)}"
        )
    _, rp, cp, dp, _, atol = prepared[0]
    n_g, n_p = gains.shape[0], len(plants)
    n_rows = n_g * n_p
    PP = np.tile(np.stack([q[0] for q in prepared]), (n_g, 1))
    X0 = np.tile(np.stack([q[4] for q in prepared]), (n_g, 1))
    CP = np.tile(cp, (n_rows, 1))
    CP[:, slots] = np.repeat(gains, n_p, axis=0)
    DP = np.tile(dp, (n_rows, 1))
    bad = ~np.isfinite(np.repeat(gains, n_p, axis=0)).all(axis=1)
    refused = np.repeat(_refused_rows(controller, gains, names), n_p) & ~bad
    if rows is not None:
        rows = np.asarray(rows, dtype=np.intp).ravel()
        if rows.size and not (0 <= rows.min() and rows.max() < n_rows):
            raise ValueError(f"rows must be indices in [0, {n_rows}), got {rows.tolist()}")
        PP, X0, CP, DP, bad, refused = (a[rows] for a in (PP, X0, CP, DP, bad, refused))
        n_rows = rows.size
    if caps is None:
        caps = np.full(n_rows, math.inf)
    else:
        caps = np.asarray(caps, dtype=float).ravel()
        if caps.shape != (n_rows,):
            raise ValueError(
                f"caps must be {n_rows} numbers (one per row, inf for none), got shape {caps.shape}"
            )
        if np.isnan(caps).any():
            i = int(np.flatnonzero(np.isnan(caps))[0])
            raise ValueError(f"caps must be numbers (inf for no cap), got NaN at row {i}")
    fixed = _fixed_step(controller, integrator, objective, 1)
    if fixed is None:
        code = _k.ADAPTIVE_METHODS[resolve_method(controller, integrator)]
        settings = _k.run_settings(integrator, objective, method=code, store=grid)
    else:
        dt, hold = fixed
        settings = _k.run_settings(
            integrator, objective, method=_k.METHOD_FIXED, store=grid, dt=dt, hold=hold
        )
    n_grid = objective.n_samples + 1 if grid else 1
    out = np.zeros((n_rows, _k.N_METRICS))
    XG = np.full((n_rows, n_grid), np.nan)
    UG = np.full((n_rows, n_grid), np.nan)
    run = np.where(~(bad | refused))[0]
    t0 = time.perf_counter()
    if run.size:
        sub = np.empty((run.size, _k.N_METRICS))
        xg = np.full((run.size, n_grid), np.nan)
        ug = np.full((run.size, n_grid), np.nan)
        noise = _noise_table(PP[run], settings)
        S = np.tile(settings, (run.size, 1))  # one settings row per run, with its cap
        S[:, _k.S_CAP] = caps[run]
        _k.batch_run(
            np.ascontiguousarray(X0[run]), np.ascontiguousarray(PP[run]), rp,
            np.ascontiguousarray(CP[run]), np.ascontiguousarray(DP[run]), atol, S, xg, ug, sub,
            noise, _k.size_tag(X0.shape[1]),
        )  # fmt: skip
        out[run] = sub
        XG[run], UG[run] = xg, ug
    out[bad, _k.M_STATUS] = int(Status.NONFINITE)
    out[refused, _k.M_STATUS] = int(Status.INVALID)
    wall = time.perf_counter() - t0
    status = out[:, _k.M_STATUS].astype(int)
    success = status == int(Status.OK)
    abandoned = status == int(Status.ABANDONED)
    obj = np.where(success | abandoned, out[:, _k.M_OBJ], np.inf)
    t_grid = np.arange(n_grid) * objective.sample_dt if grid else None
    if grid:
        # nothing made up after a failure: samples past the failure time are NaN
        tfail = np.where(success, np.inf, np.nan_to_num(out[:, _k.M_TFAIL], nan=0.0))
        after = t_grid[None, :] > tfail[:, None]
        XG[after] = np.nan
        UG[after] = np.nan
    return BatchResult(
        gains=gains, objective=obj, metrics=out, success=success, status=status, wall_time=wall,
        n_gains=n_g, n_plants=n_p, t_grid=t_grid, x_grid=XG if grid else None,
        u_grid=UG if grid else None,
    )  # fmt: skip
