"""The paper's experiments as data: one frozen spec per table or figure.

Keys follow the paper: ``table2`` (8 ABC tuning runs), ``fig5`` ... ``fig10`` (responses),
and ``landscape`` (Obj over the tuning box, not in the paper). A TOML file overrides any
field per key (``[table2]`` ``n_runs = 4``); unknown keys or fields are errors that name
them. Every output records the resolved spec.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..controllers import REGISTRY as CONTROLLERS
from ..controllers.backstepping import VARIANTS, BacksteppingGains

__all__ = ["ExperimentSpec", "REGISTRY", "resolve", "load_config", "QUICK"]


# The controllers the `beyond` experiment tunes by ABC on the Table 2 problem (its default
# ``tune_controllers``); the figures compare them with those gains.
BEYOND_CONTROLLERS = ("pid", "adaptive-robust")
# Settings the figures give a compared controller over its defaults: the sliding-mode law
# as a digital loop, zero-order hold at 1e-4 s (docs/interpretations.md, section 4).
COMPARED_SETTINGS = {"sliding-mode": {"sample_period": 1e-4}}


def _compared() -> dict:
    """Every registered controller under its figure label (its ``label`` default): label ->
    (registered name, its settings, where its gains come from). Gains: "table2" = the Table 2
    best of each variant (one entry per variant) for the adaptive backstepping law,
    "beyond" = the ABC tuning of the `beyond` experiment, None = the controller's own
    defaults (the backstepping law's lambda = 10, gamma_a = 1e-8, docs/interpretations.md,
    section 3)."""
    out = {}
    for name, cls in CONTROLLERS.items():
        source = "table2" if name == "adaptive-backstepping" else None
        source = "beyond" if name in BEYOND_CONTROLLERS else source
        out[cls.label] = (name, dict(COMPARED_SETTINGS.get(name, {})), source)
    return out


# The controllers a figure can compare (``controller_settings`` in a spec, or a TOML
# override, changes the settings per label).
COMPARED = _compared()


# +-20 % over m_t, B, P_s, the load coefficients and the leakage coefficients (the
# friction offset is left out: its nominal bound 9 kg/s is already near F_max = 10 kg/s).
ROBUSTNESS_UNCERTAINTY = {
    "sampler": "lhs",
    "parameter": [
        {"name": n, "distribution": "uniform", "relative": 0.2}
        for n in ("params.mass", "params.bulk_modulus", "params.supply_pressure",
                  "load.theta[0]", "load.theta[1]", "load.theta[2]", "load.theta[3]",
                  "params.leakage", "params.leakage_gain")
    ],
}  # fmt: skip


@dataclass(frozen=True)
class ExperimentSpec:
    """One experiment of the paper (all times in s, amplitudes in m).

    ``kind`` names a handler of :data:`ehss.experiments.handlers.HANDLERS` (one module
    per kind under ``experiments/kinds/``).
    """

    key: str
    kind: str
    title: str
    paper_ref: str
    plant: str = "vibrator-ground"
    reference: str = "step:0.2"
    disturbance: float = 0.1  # d [m/s]
    variants: tuple[str, ...] = ("paper", "certainty-equivalence")
    controllers: tuple[str, ...] = tuple(COMPARED)
    panel: str = "output"  # what the paper's figure shows: "output" or "control"
    # Table 2 / ABC settings.
    n_runs: int = 8
    colony_size: int = 50
    max_cycles: int = 100
    lam_bounds: tuple[float, float] = BacksteppingGains.BOUNDS[0]
    gamma_bounds: tuple[float, float] = BacksteppingGains.BOUNDS[1]
    seed: int = 20160524
    updating: str = "deferred"
    # Step budget per candidate during tuning: a candidate past it (a chattering loop)
    # scores +inf instead of stalling the run.
    tuning_max_steps: int = 20000
    # Chattering recogniser of the tuning runs (Integrator.max_step_rate) [steps per s of
    # simulated time, after the start-up]; inf: off.
    tuning_max_step_rate: float = 20000.0
    # Integrator tolerance during tuning. 1e-6 is not enough for the paper variant near
    # lambda = 16: Obj errors of 3e-5 and false pressure-limit failures (measured).
    tuning_rtol: float = 1e-7
    # Integrator of every closed-loop run of the experiment (ehss.simulate.Integrator.method;
    # "auto" is each controller's auto_method: SDIRK4 for the paper variant, BDF for the
    # certainty-equivalence reading; docs/numerics.md).
    tuning_method: str = "auto"
    # Largest step of the tuning runs [s] (Integrator.h_max, whose default is 0.2 s). The
    # Table 2 problem (a step, a constant disturbance) is at rest after about 1 s, where
    # 0.2 s steps only pace the integrator: at 1.0 s, 0.94x the time per candidate at
    # lambda = 16 (paper variant and certainty-equivalence alike), the Obj error against
    # SDIRK at rtol 1e-9 unchanged (7.0e-8 at most over 40 candidates; docs/numerics.md).
    # The robustness study, whose plants vary in time, keeps the Integrator's default.
    tuning_h_max: float = 1.0
    # SDIRK's BDF start-up in the tuning runs [s] (Integrator.bdf_startup, default 0.01 s).
    # Table 2 sets 0.2 s: the adaptive backstepping law's start-up costs SDIRK more RHS
    # evaluations than BDF, and with Table 2's pressure tolerance (below) BDF up to 0.2 s
    # is the cheaper, its Obj within 5.0e-7 of a 0.1 s start-up; the candidates that change
    # status lie at the two tolerance-decided boundaries (lambda 10.9-11.1 and 12.3-12.9).
    # PID and the adaptive robust law keep 10 ms (docs/numerics.md, section 'Step control').
    tuning_bdf_startup: float = 0.01
    # Absolute-tolerance magnitudes of the tuning runs (Integrator.atol_scale: xi1 [m], xi2
    # [m/s], xi3 [Pa]; atol = rtol x scale). Table 2 sets the pressure's to 1e7 Pa (a third
    # of P_d) instead of 1e6: the load pressure dominates the error norm where the start-up
    # spends its steps, so 1e7 Pa saves RHS evaluations there, the Obj within 5.1e-7 of
    # SDIRK at rtol 1e-9 (docs/numerics.md).
    tuning_atol_scale: tuple[float, float, float] = (0.01, 0.1, 1e6)
    # Landscape grid.
    grid_lam: int = 15
    grid_gamma: int = 7
    # Settings per compared label (over COMPARED's), e.g. {"SMC": {"sample_period": 1e-3}}.
    controller_settings: dict = field(default_factory=dict)
    # Registered controllers the `beyond` experiment tunes by ABC on the Table 2 problem.
    tune_controllers: tuple[str, ...] = BEYOND_CONTROLLERS
    # Robustness: the [uncertainty] table (ehss.uncertainty.spec), its size, the references
    # and the sample periods [s] of the digital study.
    uncertainty: dict = field(default_factory=lambda: dict(ROBUSTNESS_UNCERTAINTY))
    n_scenarios: int = 256
    robust_references: tuple[str, ...] = ("step:0.2", "sum-of-sines:0.05")
    # Step budget of the robustness runs: a smooth loop on the sum of sines needs up to
    # ~25 000 steps when the plant is perturbed; a chattering one is cut here (and says so).
    robust_max_steps: int = 50000
    # The chattering recogniser is off there (inf): a loop that chatters for a while and
    # settles is a completed run of the study (at 20 000 steps/s one ABC-BSC (paper) step
    # scenario of 256 would be cut).
    robust_max_step_rate: float = math.inf
    digital_periods: tuple[float, ...] = (1e-4, 1e-3)
    # Robust tuning: sample period [s] of the tuned digital loop, out-of-sample set size.
    robust_sample_period: float = 1e-4
    oos_scenarios: int = 64
    # Spool dynamics (the paper's Assumption 3 tested): the swept -90 degree frequencies of
    # a second-order spool [Hz], its damping ratio [1], the bandwidth of the real valve the
    # controllers are re-tuned for [Hz] (inside the sweep), and the step budget of a run (a
    # limit cycle takes many steps; a run past it is a recorded failure).
    spool_bandwidths_hz: tuple[float, ...] = (30000.0, 10000.0, 3000.0, 1000.0, 500.0, 300.0,
                                              200.0, 100.0, 50.0, 30.0, 20.0, 10.0)
    spool_damping: float = 0.7
    spool_retune_hz: float = 100.0
    spool_max_steps: int = 200000
    t_final: float = 20.0
    paper_values: dict = field(default_factory=dict)
    expected_time_s: float = 10.0

    def __post_init__(self):
        if self.n_runs < 1 or self.colony_size < 4 or self.max_cycles < 0:
            raise ValueError(
                f"{self.key}: n_runs >= 1, colony_size >= 4, max_cycles >= 0 required, got "
                f"{self.n_runs}, {self.colony_size}, {self.max_cycles}"
            )
        for name in ("lam_bounds", "gamma_bounds"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{self.key}.{name} must satisfy low < high, got ({lo}, {hi})")
        for name, known in (
            ("controllers", tuple(COMPARED)), ("variants", VARIANTS),
            ("tune_controllers", tuple(CONTROLLERS)),
        ):  # fmt: skip
            unknown = [c for c in getattr(self, name) if c not in known]
            if unknown or not getattr(self, name):
                raise ValueError(
                    f"{self.key}.{name} must be a non-empty list of {list(known)}, got unknown "
                    f"entries {unknown}"
                    if unknown
                    else f"{self.key}.{name} must not be empty"
                )
        from ..simulate import METHODS

        if self.tuning_method not in METHODS:
            raise ValueError(
                f"{self.key}.tuning_method must be one of {list(METHODS)}, got "
                f"{self.tuning_method!r}"
            )
        if not (math.isfinite(self.tuning_h_max) and self.tuning_h_max > 0):
            raise ValueError(
                f"{self.key}.tuning_h_max must be a finite step > 0 [s], got {self.tuning_h_max!r}"
            )
        if not (math.isfinite(self.tuning_bdf_startup) and self.tuning_bdf_startup >= 0):
            raise ValueError(
                f"{self.key}.tuning_bdf_startup must be a finite time >= 0 [s] (0: off), got "
                f"{self.tuning_bdf_startup!r}"
            )
        sc = self.tuning_atol_scale
        if len(sc) != 3 or not all(math.isfinite(v) and v > 0 for v in sc):
            raise ValueError(
                f"{self.key}.tuning_atol_scale must be 3 finite magnitudes > 0 (xi1 [m], xi2 "
                f"[m/s], xi3 [Pa]), got {sc!r}"
            )
        bws = self.spool_bandwidths_hz
        if not bws or not all(math.isfinite(b) and b > 0 for b in bws):
            raise ValueError(
                f"{self.key}.spool_bandwidths_hz must be frequencies > 0 [Hz], got {bws!r}"
            )
        if self.spool_retune_hz not in bws:
            raise ValueError(
                f"{self.key}.spool_retune_hz must be one of spool_bandwidths_hz {list(bws)} "
                f"[Hz], got {self.spool_retune_hz!r}"
            )
        if not (math.isfinite(self.spool_damping) and self.spool_damping > 0):
            raise ValueError(
                f"{self.key}.spool_damping must be a ratio > 0 [1], got {self.spool_damping!r}"
            )
        if self.panel not in ("output", "control"):
            raise ValueError(f"{self.key}.panel must be output|control, got {self.panel!r}")

    def integrator(
        self,
        max_steps: int | None = None,
        max_step_rate: float | None = None,
        h_max: float | None = None,
    ):
        """The Integrator of this experiment's runs: ``tuning_method`` at ``tuning_rtol``,
        with the step budget ``max_steps`` (default ``tuning_max_steps``), the chattering
        recogniser ``max_step_rate`` (default ``tuning_max_step_rate``) and the largest step
        ``h_max`` [s] (default ``tuning_h_max``); SDIRK's BDF start-up is
        ``tuning_bdf_startup``, the absolute tolerances' magnitudes ``tuning_atol_scale``."""
        from ..simulate import Integrator

        steps = self.tuning_max_steps if max_steps is None else max_steps
        rate = self.tuning_max_step_rate if max_step_rate is None else max_step_rate
        h_max = self.tuning_h_max if h_max is None else h_max
        return Integrator(method=self.tuning_method, rtol=self.tuning_rtol, max_steps=steps,
                          max_step_rate=rate, h_max=h_max, bdf_startup=self.tuning_bdf_startup,
                          atol_scale=tuple(self.tuning_atol_scale))  # fmt: skip

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


_TABLE2_PAPER = {
    "objective": [2.1368, 2.1368, 2.1368, 2.1368, 2.1369, 2.1368, 2.1368, 2.1369],
    "gamma_a": [1e-10] * 8,
    "lam": [13.5585, 13.5580, 13.5583, 13.5585, 13.5580, 13.5585, 13.5581, 13.5589],
}

# expected_time_s: the wall time of a full `ehss reproduce` on a 2-core machine with the
# kernels compiled, rounded up (compile time, about 45-55 s on the first run only, excluded);
# it orders the shared pool of independent runs (longest first).
REGISTRY: dict[str, ExperimentSpec] = {
    s.key: s
    for s in (
        ExperimentSpec(
            key="table2", kind="table2", paper_ref="Table 2",
            title="Minimum objective with optimal parameters, 8 independent ABC runs",
            paper_values=_TABLE2_PAPER, expected_time_s=140.0, tuning_bdf_startup=0.2,
            tuning_atol_scale=(0.01, 0.1, 1e7),
        ),
        ExperimentSpec(
            key="beyond", kind="beyond", paper_ref="(beyond the paper)",
            title="PID and adaptive robust control tuned by ABC on the Table 2 problem",
            n_runs=1, max_cycles=50, expected_time_s=60.0,
        ),
        ExperimentSpec(
            key="fig5", kind="response", paper_ref="Fig. 5", reference="step:0.2",
            title="Output, r = 0.2 m: ABC-BSC vs BSC vs SMC (and PID, ARC)", expected_time_s=15.0,
        ),
        ExperimentSpec(
            key="fig6", kind="response", paper_ref="Fig. 6", reference="step:0.2",
            panel="control", title="Control input, r = 0.2 m", expected_time_s=5.0,
        ),
        ExperimentSpec(
            key="fig7", kind="response", paper_ref="Fig. 7", reference="step:0.3",
            title="Output, r = 0.3 m: ABC-BSC vs BSC vs SMC", expected_time_s=5.0,
        ),
        ExperimentSpec(
            key="fig8", kind="response", paper_ref="Fig. 8", reference="step:0.3",
            panel="control", title="Control input, r = 0.3 m", expected_time_s=5.0,
        ),
        ExperimentSpec(
            key="fig9", kind="response", paper_ref="Fig. 9", reference="sum-of-sines:0.05",
            title="Output, r = 0.05 (sin t + sin 2t + sin 3t) m", expected_time_s=20.0,
        ),
        ExperimentSpec(
            key="fig10", kind="response", paper_ref="Fig. 10", reference="sine:0.05",
            title="Output, r = 0.05 sin t m", expected_time_s=5.0,
        ),
        ExperimentSpec(
            key="adaptation", kind="adaptation", paper_ref="(docs/interpretations.md, section 3)",
            title="What adaptation does: scalar gain vs normalised regressor",
            reference="step:0.2", variants=("paper", "certainty-equivalence"),
            expected_time_s=2.0,
        ),
        ExperimentSpec(
            key="chattering", kind="chattering", paper_ref="(docs/interpretations.md, section 8)",
            title="The paper variant's chattering, its cause (|g| in M) and a smooth bound",
            variants=("paper",), expected_time_s=15.0,
            paper_values={"cases": [["sine:0.05", 13.5585], ["step:0.2", 12.0]]},
        ),
        ExperimentSpec(
            key="robustness", kind="robustness", paper_ref="(Abstract, Sec. 3, 5)",
            title="Parameter uncertainty, time-varying parameters and a digital loop",
            expected_time_s=190.0,
        ),
        ExperimentSpec(
            key="robust-tuning", kind="robust-tuning", paper_ref="(beyond the paper)",
            title="The gains tuned for an uncertain plant and a digital controller",
            colony_size=10, max_cycles=10, n_scenarios=8, expected_time_s=150.0,
        ),
        ExperimentSpec(
            key="pareto", kind="pareto", paper_ref="(beyond the paper)",
            title="Tracking against effort: Pareto fronts of ABC-BSC, PID and ARC",
            colony_size=40, max_cycles=30, expected_time_s=150.0,
        ),
        ExperimentSpec(
            key="spool-dynamics", kind="spool-dynamics",
            paper_ref="(Assumption 3; docs/interpretations.md, section 1)",
            title="Spool dynamics: every controller against the valve's bandwidth",
            colony_size=20, max_cycles=20, expected_time_s=120.0,
        ),
        ExperimentSpec(
            key="landscape", kind="landscape", paper_ref="(not in the paper)",
            title="Obj over the (lambda, gamma_a) box", variants=("paper", "certainty-equivalence"),
            expected_time_s=5.0,
        ),
    )
}  # fmt: skip

# Small budgets for smoke tests (`ehss reproduce --quick`).
QUICK = {
    "n_runs": 2,
    "colony_size": 6,
    "max_cycles": 2,
    "grid_lam": 3,
    "grid_gamma": 2,
    "t_final": 2.0,
    "tuning_max_steps": 5000,
    "n_scenarios": 8,
    "oos_scenarios": 8,
}


def load_config(path) -> dict:
    """Read a TOML override file: ``{key: {field: value}}``; unknown names are errors."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"config file {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config file {str(path)!r} is not valid TOML: {exc}") from None
    fields = {f.name for f in dataclasses.fields(ExperimentSpec)} - {"key", "kind"}
    where = f"config {str(path)!r}"
    for key, table in data.items():
        if key not in REGISTRY and key != "all":
            raise ValueError(
                f"config {str(path)!r}: unknown experiment [{key}]; valid: "
                f"{sorted(REGISTRY)} or [all]"
            )
        if not isinstance(table, dict):
            raise ValueError(f"config {str(path)!r}: [{key}] must be a table of fields")
        unknown = sorted(set(table) - fields)
        if unknown:
            raise ValueError(
                f"config {str(path)!r}: unknown field(s) {unknown} in [{key}]; valid: "
                f"{sorted(fields)}"
            )
    # Every value is checked now, before any experiment runs.
    for key in REGISTRY:
        if key in data or "all" in data:
            try:
                resolve(key, config=data)
            except ValueError as exc:
                raise ValueError(f"{where}: {exc}") from None
    return data


_FIELD_TYPES = {f.name: str(f.type) for f in dataclasses.fields(ExperimentSpec)}


def _typed(key: str, name: str, value, default):
    """``value`` as the type of field ``name`` (:func:`ehss.tuning.settings.typed`; numbers may
    be infinite), or a ValueError naming the section, the field and the value."""
    from ..tuning.settings import SettingTypeError, typed

    try:
        return typed(value, _FIELD_TYPES[name], finite=False)
    except SettingTypeError as exc:
        eg = f", e.g. {list(default)}" if isinstance(default, tuple) and default else ""
        raise ValueError(f"[{key}] {name} must be {exc.expected}{eg}, got {value!r}") from None


def _controller_settings(section: str, table: dict) -> dict:
    """The ``controller_settings`` of a config section: label -> settings of that compared
    controller, each typed by its field; unknown labels and keys are errors."""
    from ..tuning.settings import parse_settings

    out = {}
    for label, settings in table.items():
        if label not in COMPARED:
            raise ValueError(
                f"[{section}] controller_settings: unknown controller label {label!r}; valid: "
                f"{list(COMPARED)}"
            )
        where = f"[{section}] controller_settings.{label}"
        if not isinstance(settings, dict):
            raise ValueError(f"{where} must be a table of settings, got {settings!r}")
        out[label] = parse_settings(COMPARED[label][0], settings, where=where)
    return out


def resolve(key: str, *, quick: bool = False, config: dict | None = None) -> ExperimentSpec:
    """The spec of ``key`` with the quick budget and the config's overrides applied (its
    ``kind`` is checked against the registered handlers where it runs,
    :meth:`ehss.experiments.runner.Reproduction.spec`)."""
    if key not in REGISTRY:
        raise ValueError(f"experiment must be one of {sorted(REGISTRY)}, got {key!r}")
    spec = REGISTRY[key]
    changes: dict = dict(QUICK) if quick else {}
    for section in ("all", key):
        for name, value in (config or {}).get(section, {}).items():
            if not hasattr(spec, name) or name in ("key", "kind"):
                raise ValueError(f"[{section}] has no field {name!r}")
            changes[name] = _typed(section, name, value, getattr(spec, name))
            if name == "controller_settings":
                changes[name] = _controller_settings(section, changes[name])
    return dataclasses.replace(spec, **changes)
