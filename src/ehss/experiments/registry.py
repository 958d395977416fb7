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

from ..controllers.backstepping import BacksteppingGains

__all__ = ["ExperimentSpec", "REGISTRY", "resolve", "load_config", "QUICK"]


# The controllers a figure can compare.
# The controllers the figures compare: label -> (registered controller name, its settings,
# where its gains come from). Gains: "table2" = the Table 2 best of each variant (one
# entry per variant), "beyond" = the ABC tuning of the `beyond` experiment, None = the
# controller's own defaults. ``controller_settings`` in a spec (or a TOML override)
# changes the settings per label.
COMPARED = {
    "ABC-BSC": ("adaptive-backstepping", {}, "table2"),
    "BSC": ("backstepping", {}, None),  # lambda = 10, gamma_a = 1e-8 (PAPER-SPEC 3)
    "SMC": ("sliding-mode", {"sample_period": 1e-4}, None),  # ZOH 1e-4 s (PAPER-SPEC 4)
    "PID": ("pid", {}, "beyond"),
    "ARC": ("adaptive-robust", {}, "beyond"),
}


def _variants() -> tuple[str, ...]:
    from ..controllers.backstepping import VARIANTS

    return VARIANTS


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
    controllers: tuple[str, ...] = ("ABC-BSC", "BSC", "SMC", "PID", "ARC")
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
    # Table 2 sets 0.1 s: the adaptive backstepping law after its first 10 ms costs SDIRK
    # about 1 350 RHS evaluations up to 0.1 s against BDF's 460 at lambda = 16, and the Hopf
    # chattering that BDF would damp sets in after 0.35 s (measured over 80 + 120 candidates:
    # 0.93x per candidate, statuses unchanged but at the Hopf boundary lambda 12.6-12.9,
    # where the tolerance itself decides; Obj within 1.6e-7 of SDIRK at rtol 1e-9). PID and
    # the adaptive robust law keep 10 ms (ARC 1.18x the time with 0.1 s; docs/numerics.md).
    # Since the second 2026-12-22 session Table 2 sets 0.2 s: with its pressure tolerance
    # (below) BDF's 0.1-0.2 s costs less than SDIRK's, the benchmark's smooth candidates'
    # median 1.053 -> 0.945 ms, the Obj within 5.0e-7 of the 0.1 s start-up over 235 of 300
    # candidates; 14 of the 300 change status, all at the two tolerance-decided boundaries
    # (lambda 10.9-11.1, where the tight reference is smooth, and 12.3-12.9, where it
    # chatters; docs/numerics.md).
    tuning_bdf_startup: float = 0.01
    # Absolute-tolerance magnitudes of the tuning runs (Integrator.atol_scale: xi1 [m], xi2
    # [m/s], xi3 [Pa]; atol = rtol x scale). Table 2 sets the pressure's to 1e7 Pa (a third
    # of P_d) instead of 1e6: the load pressure dominates the error norm where the start-up
    # spends its steps (5.26-5.5 ms at lambda = 16), and there 0.86x the RHS evaluations
    # over the benchmark's smooth candidates, the Obj within 5.1e-7 of SDIRK at rtol 1e-9
    # (1.8e-7 with 1e6; docs/numerics.md, second session of 2026-12-22).
    tuning_atol_scale: tuple[float, float, float] = (0.01, 0.1, 1e6)
    # Landscape grid.
    grid_lam: int = 15
    grid_gamma: int = 7
    # Settings per compared label (over COMPARED's), e.g. {"SMC": {"sample_period": 1e-3}}.
    controller_settings: dict = field(default_factory=dict)
    # Registered controllers the `beyond` experiment tunes by ABC on the Table 2 problem.
    tune_controllers: tuple[str, ...] = ("pid", "adaptive-robust")
    # Robustness: the [uncertainty] table (ehss.uncertainty.spec), its size, the references
    # and the sample periods [s] of the digital study.
    uncertainty: dict = field(default_factory=lambda: dict(ROBUSTNESS_UNCERTAINTY))
    n_scenarios: int = 256
    robust_references: tuple[str, ...] = ("step:0.2", "sum-of-sines:0.05")
    # Step budget of the robustness runs: a smooth loop on the sum of sines needs up to
    # ~25 000 steps when the plant is perturbed; a chattering one is cut here (and says so).
    robust_max_steps: int = 50000
    # The chattering recogniser is off there (inf): a loop that chatters for a while and
    # settles is a completed run of the study, as it was before the recogniser (with it at
    # 20 000/s one ABC-BSC (paper) step scenario of 256 is cut, measured 2026-12-17).
    robust_max_step_rate: float = math.inf
    digital_periods: tuple[float, ...] = (1e-4, 1e-3)
    # Robust tuning: sample period [s] of the tuned digital loop, out-of-sample set size.
    robust_sample_period: float = 1e-4
    oos_scenarios: int = 64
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
        from ..controllers import REGISTRY as CONTROLLERS

        for name, known in (
            ("controllers", tuple(COMPARED)), ("variants", _variants()),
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

# expected_time_s: wall time measured in full `ehss reproduce` runs on the 2-core development
# machine on 2026-12-17 (last run, kernels compiled: total 539 s; Table 2 109 s, beyond 47 s,
# robustness 168-193 s, robust-tuning 128-148 s), rounded up; compile time (first run only,
# about 45-55 s) excluded.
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
            key="adaptation", kind="adaptation", paper_ref="(PAPER-SPEC 3)",
            title="What adaptation does: scalar gain vs normalised regressor",
            reference="step:0.2", variants=("paper", "certainty-equivalence"),
            expected_time_s=2.0,
        ),
        ExperimentSpec(
            key="chattering", kind="chattering", paper_ref="(PAPER-SPEC 8)",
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


def _typed(key: str, name: str, value, default):
    """``value`` converted to the type of the field's ``default``, or a ValueError naming it."""

    def fail(expected):
        return ValueError(f"[{key}] {name} must be {expected}, got {value!r}")

    if isinstance(default, bool):  # pragma: no cover - no bool fields today
        if not isinstance(value, bool):
            raise fail("true or false")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail("an integer")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise fail("a number")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise fail("a string")
        return value
    if isinstance(default, tuple):
        kind = type(default[0]) if default else str
        n = len(default) if kind is float else None  # bounds are (low, high) pairs
        expected = f"a list of {n} numbers, e.g. {list(default)}" if n else "a list of strings"
        if not isinstance(value, list | tuple) or (n is not None and len(value) != n):
            raise fail(expected)
        items = []
        for v in value:
            if kind is float and (isinstance(v, bool) or not isinstance(v, int | float)):
                raise fail(expected)
            if kind is str and not isinstance(v, str):
                raise fail(expected)
            items.append(float(v) if kind is float else v)
        return tuple(items)
    if isinstance(default, dict):
        if not isinstance(value, dict):
            raise fail("a table")
        return value
    return value  # pragma: no cover


def resolve(key: str, *, quick: bool = False, config: dict | None = None) -> ExperimentSpec:
    """The spec of ``key`` with the quick budget and the config's overrides applied."""
    from . import kinds  # noqa: F401  (registers the handlers)
    from .handlers import HANDLERS

    if key not in REGISTRY:
        raise ValueError(f"experiment must be one of {sorted(REGISTRY)}, got {key!r}")
    spec = REGISTRY[key]
    changes: dict = dict(QUICK) if quick else {}
    for section in ("all", key):
        for name, value in (config or {}).get(section, {}).items():
            if not hasattr(spec, name) or name in ("key", "kind"):
                raise ValueError(f"[{section}] has no field {name!r}")
            changes[name] = _typed(section, name, value, getattr(spec, name))
    if spec.kind not in HANDLERS:
        raise ValueError(
            f"{key}: ExperimentSpec.kind must be one of {sorted(HANDLERS)}, got {spec.kind!r}"
        )
    return dataclasses.replace(spec, **changes)
