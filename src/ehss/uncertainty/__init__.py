"""Parameter uncertainty: spaces over the plant's fields, samplers, scenario sets, statistics.

A scenario changes only the *true* plant (:class:`ehss.plant.Plant`); the controller keeps
its own design model. Typical use::

    from ehss.plant import plant_from_name
    from ehss import uncertainty as unc

    plant = plant_from_name("vibrator-ground")
    space = unc.ParameterSpace.relative(plant, {"params.mass": 0.2, "params.bulk_modulus": 0.2})
    scenarios = unc.sample(space, "lhs", n=256, seed=1)   # the same set for every controller
    plants = scenarios.plants(plant)                       # one Plant per scenario
    summary = unc.summarize(objective_per_scenario)        # mean, quantiles, failures
    robust = unc.Aggregate("cvar", alpha=0.9)(obj_matrix)  # (n_cand, n_scen) -> (n_cand,)

or, from a TOML file (docs/uncertainty.md, examples/uncertainty.toml)::

    spec = unc.load_uncertainty("examples/uncertainty.toml", plant)
    scenarios = spec.sample()
"""

from . import plots
from .robustness import RobustnessResult, peak_rss_mib, robustness_study
from .run import COST_METRICS, ScenarioResults, run_scenarios
from .samplers import NAMED_CORNERS, SAMPLERS, corner_values, draw, unit_points
from .scenarios import ScenarioSet, read_json, sample
from .sensitivity import SensitivityResult, rank_correlations, sensitivity, sobol_indices
from .space import (
    DISTRIBUTIONS,
    Discrete,
    Distribution,
    LogUniform,
    Parameter,
    ParameterSpace,
    TruncatedNormal,
    Uniform,
    apply,
    get_value,
    relative_uniform,
    unit_of,
    valid_paths,
)
from .spec import UncertaintySpec, load_uncertainty, uncertainty_from_dict
from .stats import AGGREGATES, Aggregate, cvar, ecdf, failed, mean_plus_k_std, summarize

__all__ = [
    "AGGREGATES",
    "COST_METRICS",
    "ScenarioResults",
    "run_scenarios",
    "RobustnessResult",
    "robustness_study",
    "peak_rss_mib",
    "Aggregate",
    "DISTRIBUTIONS",
    "Discrete",
    "Distribution",
    "LogUniform",
    "NAMED_CORNERS",
    "Parameter",
    "ParameterSpace",
    "SAMPLERS",
    "ScenarioSet",
    "SensitivityResult",
    "TruncatedNormal",
    "UncertaintySpec",
    "Uniform",
    "apply",
    "corner_values",
    "cvar",
    "draw",
    "ecdf",
    "failed",
    "get_value",
    "load_uncertainty",
    "mean_plus_k_std",
    "plots",
    "rank_correlations",
    "read_json",
    "relative_uniform",
    "sample",
    "sensitivity",
    "sobol_indices",
    "summarize",
    "uncertainty_from_dict",
    "unit_of",
    "unit_points",
    "valid_paths",
]
