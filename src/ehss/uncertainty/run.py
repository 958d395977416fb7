"""Run controllers over a scenario set through the compiled batch path; per-scenario metrics.

Only the public engine API is used (:func:`ehss.simulate.simulate_batch`). Every controller
and reference sees the same plants in the same order (common random numbers); the scenario
changes only the plant, never the controller.
"""

from __future__ import annotations

import inspect
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .scenarios import ScenarioSet
from .stats import summarize

__all__ = ["ScenarioResults", "run_scenarios", "COST_METRICS"]

# Metrics exported per scenario; all are costs, +inf for a failed run.
COST_METRICS = (
    "objective",
    "sum_e1_sq",
    "sum_u_sq",
    "ise",
    "iae",
    "late_max_abs_e1",
    "max_abs_u",
    "total_variation_u",
    "peak_pressure_ratio",
)
SUMMARY_METRICS = ("objective", "late_max_abs_e1", "max_abs_u", "total_variation_u")


def _labelled(items, what: str, default) -> dict:
    if isinstance(items, Mapping):
        out = {str(k): v for k, v in items.items()}
    elif isinstance(items, Sequence) and not isinstance(items, str):
        out = {}
        for i, v in enumerate(items):
            label = default(v, i)
            if label in out:
                raise ValueError(f"{what} labels must be unique, got {label!r} twice")
            out[label] = v
    else:
        raise ValueError(f"{what} must be a mapping label -> object or a sequence, got {items!r}")
    if not out:
        raise ValueError(f"at least one {what[:-1]} is needed")
    return out


@dataclass
class ScenarioResults:
    """Metrics of every (controller, reference, scenario).

    ``metrics`` has shape (n_controllers, n_references, n_scenarios, n_metrics) with columns
    :data:`ehss.objective.METRICS`; ``status`` and ``success`` have the first three axes.
    """

    scenario_set: ScenarioSet
    controllers: tuple[str, ...]
    references: tuple[str, ...]
    metrics: np.ndarray
    status: np.ndarray
    wall_time: float  # [s]
    path: str  # "plants" (one batch per controller and reference) or "per-scenario"

    @property
    def success(self) -> np.ndarray:
        return self.status == 0

    def metric(self, name: str, controller: str, reference: str) -> np.ndarray:
        """One metric over the scenarios [its unit]; +inf where the run failed (costs)."""
        from ..objective import METRIC_INDEX

        if name not in METRIC_INDEX:
            raise ValueError(f"metric must be one of {tuple(METRIC_INDEX)}, got {name!r}")
        c = self._index(self.controllers, controller, "controller")
        r = self._index(self.references, reference, "reference")
        col = self.metrics[c, r, :, METRIC_INDEX[name]].copy()
        if name in COST_METRICS:
            col[~self.success[c, r]] = np.inf
        return col

    def messages(self, controller: str, reference: str) -> list[str]:
        from ..simulate import STATUS_MESSAGES

        c = self._index(self.controllers, controller, "controller")
        r = self._index(self.references, reference, "reference")
        return [STATUS_MESSAGES.get(int(s), "unknown") for s in self.status[c, r]]

    @staticmethod
    def _index(labels, label, what) -> int:
        if label not in labels:
            raise ValueError(f"{what} must be one of {labels}, got {label!r}")
        return labels.index(label)

    def columns(self, metrics: Sequence[str] = COST_METRICS) -> dict:
        """``"controller|reference|metric"`` -> per-scenario values, plus status columns."""
        out = {}
        for c in self.controllers:
            for r in self.references:
                for m in metrics:
                    out[f"{c}|{r}|{m}"] = self.metric(m, c, r)
                out[f"{c}|{r}|status"] = self.status[
                    self.controllers.index(c), self.references.index(r)
                ].tolist()
        return out

    def summary(self, metrics: Sequence[str] = SUMMARY_METRICS) -> dict:
        """{controller: {reference: {metric: summarize(...)}}}; failures with their reasons."""
        return {
            c: {
                r: {m: summarize(self.metric(m, c, r), self.messages(c, r)) for m in metrics}
                for r in self.references
            }
            for c in self.controllers
        }

    def save(self, directory) -> dict[str, Path]:
        """Write scenarios.json (set + per-scenario results), metrics.csv and summary.json."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        cols = self.columns()
        paths = {
            "scenarios": self.scenario_set.save(d / "scenarios.json", results=cols),
            "metrics": self.scenario_set.to_csv(d / "metrics.csv", results=cols),
        }
        summary = {"wall_time_s": self.wall_time, "path": self.path, "summary": self.summary()}
        text = json.dumps(_strict(summary), indent=1, allow_nan=False)
        (d / "summary.json").write_text(text)
        paths["summary"] = d / "summary.json"
        return paths


def _strict(obj):
    if isinstance(obj, dict):
        return {k: _strict(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_strict(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _batch_takes_plants(simulate_batch) -> bool:
    try:
        return "plants" in inspect.signature(simulate_batch).parameters
    except (TypeError, ValueError):
        return False


def run_scenarios(
    controllers,
    plant,
    scenario_set: ScenarioSet,
    references,
    *,
    objective=None,
    integrator=None,
    progress: bool = False,
) -> ScenarioResults:
    """Score each controller (with its own gains) on every scenario and reference.

    Parameters
    ----------
    controllers : mapping label -> controller, or a sequence (labelled by ``.label``)
        Each with the gains to test already set (``controller.with_gains(...)``).
    plant : ehss.plant.Plant
        The nominal true plant; scenario i is ``scenario_set.plant(plant, i)``.
    scenario_set : ScenarioSet
        The same set for every controller (common random numbers).
    references : mapping label -> reference, or a sequence (labelled by ``.label``)
    objective, integrator
        As for :func:`ehss.simulate.simulate_batch`.
    progress : bool
        A tqdm bar over the runs.

    Returns
    -------
    ScenarioResults
        Failed runs are recorded (status, +inf costs); nothing raises for a run.
    """
    from ..simulate import simulate_batch

    if not isinstance(scenario_set, ScenarioSet):
        raise ValueError(f"scenario_set must be a ScenarioSet, got {type(scenario_set).__name__}")
    ctrls = _labelled(controllers, "controllers", lambda c, i: str(getattr(c, "label", i)))
    refs = _labelled(references, "references", lambda r, i: str(getattr(r, "label", "") or i))
    plants = scenario_set.plants(plant)  # validates every scenario before any run
    n = len(plants)
    from ..objective import METRICS

    metrics = np.zeros((len(ctrls), len(refs), n, len(METRICS)))
    status = np.zeros((len(ctrls), len(refs), n), dtype=int)
    by_plants = _batch_takes_plants(simulate_batch)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(ctrls) * len(refs) * n, unit="run", desc="scenarios")
    t0 = time.perf_counter()
    try:
        for ci, ctrl in enumerate(ctrls.values()):
            gains = ctrl.gains.to_vector()[None, :]
            for ri, ref in enumerate(refs.values()):
                if by_plants:
                    res = simulate_batch(
                        plant, ctrl, ref, gains, plants=plants, objective=objective,
                        integrator=integrator,
                    )  # fmt: skip
                    metrics[ci, ri] = res.metrics
                    status[ci, ri] = res.status
                    if bar is not None:
                        bar.update(n)
                    continue
                for si, p in enumerate(plants):
                    res = simulate_batch(p, ctrl, ref, gains, objective=objective,
                                         integrator=integrator)  # fmt: skip
                    metrics[ci, ri, si] = res.metrics[0]
                    status[ci, ri, si] = res.status[0]
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return ScenarioResults(
        scenario_set=scenario_set, controllers=tuple(ctrls), references=tuple(refs),
        metrics=metrics, status=status, wall_time=time.perf_counter() - t0,
        path="plants" if by_plants else "per-scenario",
    )  # fmt: skip
