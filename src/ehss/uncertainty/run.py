"""Run controllers over a scenario set through the compiled batch path; per-scenario metrics.

Only the public engine API is used: one :func:`ehss.simulate.simulate_batch` call with
``plants=`` per (controller, reference) runs every scenario in one compiled, thread-parallel
call. Every controller and reference sees the same plants in the same order (common random
numbers); a scenario changes only the plant, never the controller or its design model.
With ``envelopes=True`` the position and current of every run come back on the objective
grid, are reduced at once to envelopes (median, 5-95 %, worst scenario) and dropped, so no
per-step or per-scenario time series is kept.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..io import write_json_atomic
from .plots import Envelope, envelope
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
    t_grid: np.ndarray | None = None  # [s], with envelopes
    envelopes: dict | None = None  # (controller, reference) -> {"e1": Envelope, "u": Envelope}

    @property
    def success(self) -> np.ndarray:
        return self.status == 0  # Status.OK; an abandoned (capped) run is not a success

    def envelope(self, signal: str, controller: str, reference: str) -> Envelope:
        """Envelope of ``"e1"`` (xi1 - r [m]) or ``"u"`` (applied current [A])."""
        if self.envelopes is None:
            raise ValueError("no envelopes: run run_scenarios(..., envelopes=True)")
        self._index(self.controllers, controller, "controller")
        self._index(self.references, reference, "reference")
        if signal not in ("e1", "u"):
            raise ValueError(f"signal must be 'e1' or 'u', got {signal!r}")
        return self.envelopes[(controller, reference)][signal]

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
        summary = {"wall_time_s": self.wall_time, "summary": self.summary()}
        paths["summary"] = write_json_atomic(d / "summary.json", summary, indent=1)
        if self.envelopes is not None:
            env = {
                "t_s": self.t_grid.tolist(),
                "envelopes": {
                    f"{c}|{r}": {sig: None if e is None else e.to_dict() for sig, e in sigs.items()}
                    for (c, r), sigs in self.envelopes.items()
                },
            }
            paths["envelopes"] = write_json_atomic(d / "envelopes.json", env, indent=None)
        return paths


def _reference_label(ref, i) -> str:
    if isinstance(ref, str):
        return ref
    return str(getattr(ref, "label", "") or i)


CHUNK = 32  # scenarios per compiled call: Ctrl-C acts between calls, within about a second


def _batch_in_chunks(simulate_batch, plant, ctrl, ref, gains, plants, objective, integrator,
                     grid):  # fmt: skip
    """``simulate_batch`` over ``plants`` in calls of :data:`CHUNK` scenarios (each row is an
    independent run, so the rows are those of one call), so that an interrupt is acted on
    between calls instead of after the whole set."""
    parts = [
        simulate_batch(plant, ctrl, ref, gains, plants=plants[i : i + CHUNK],
                       objective=objective, integrator=integrator, grid=grid)  # fmt: skip
        for i in range(0, len(plants), CHUNK)
    ]
    def join(name):
        return (None if getattr(parts[0], name) is None
                else np.concatenate([getattr(r, name) for r in parts]))  # fmt: skip
    return SimpleNamespace(metrics=join("metrics"), status=join("status"),
                           t_grid=parts[0].t_grid, x_grid=join("x_grid"),
                           u_grid=join("u_grid"))  # fmt: skip


def run_scenarios(
    controllers,
    plant,
    scenario_set: ScenarioSet,
    references,
    *,
    objective=None,
    integrator=None,
    envelopes: bool = False,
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
    references : mapping label -> reference, or a sequence
        SineSum objects or their CLI spelling (``"step:0.2"``); a sequence is labelled by
        ``.label`` (or the string itself).
    objective, integrator
        As for :func:`ehss.simulate.simulate_batch`. Give the integrator a step budget
        (``max_steps``) as tuning does: a scenario whose loop chatters otherwise costs
        millions of steps before it is recorded as failed.
    envelopes : bool
        Also reduce e1 = xi1 - r [m] and u [A] over the scenarios to envelopes (the worst
        scenario shown is the one with the largest Obj among the successful runs).
    progress : bool
        A tqdm bar over the (controller, reference) batches.

    Returns
    -------
    ScenarioResults
        Failed runs are recorded (status, +inf costs); nothing raises for a run.
    """
    from ..simulate import simulate_batch

    if not isinstance(scenario_set, ScenarioSet):
        raise ValueError(f"scenario_set must be a ScenarioSet, got {type(scenario_set).__name__}")
    ctrls = _labelled(controllers, "controllers", lambda c, i: str(getattr(c, "label", i)))
    refs = _labelled(references, "references", _reference_label)
    from ..references import parse_reference

    refs = {k: parse_reference(v) if isinstance(v, str) else v for k, v in refs.items()}
    plants = scenario_set.plants(plant)  # validates every scenario before any run
    n = len(plants)
    from ..objective import METRIC_INDEX, METRICS

    metrics = np.zeros((len(ctrls), len(refs), n, len(METRICS)))
    status = np.zeros((len(ctrls), len(refs), n), dtype=int)
    envs, t_grid = ({}, None) if envelopes else (None, None)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(ctrls) * len(refs), unit="batch", desc=f"{n} scenarios")
    t0 = time.perf_counter()
    try:
        for ci, (clabel, ctrl) in enumerate(ctrls.items()):
            gains = ctrl.gains.to_vector()[None, :]
            for ri, (rlabel, ref) in enumerate(refs.items()):
                res = _batch_in_chunks(
                    simulate_batch, plant, ctrl, ref, gains, plants, objective, integrator,
                    envelopes,
                )  # fmt: skip
                metrics[ci, ri] = res.metrics
                status[ci, ri] = res.status
                if envelopes:
                    t_grid = res.t_grid
                    ok = res.status == 0
                    obj = np.where(ok, res.metrics[:, METRIC_INDEX["objective"]], -np.inf)
                    worst = int(np.argmax(obj)) if ok.any() else None
                    e1 = res.x_grid - ref(res.t_grid)[0][None, :]
                    e1[~ok] = np.nan  # failed runs are counted, not drawn
                    u = np.where(ok[:, None], res.u_grid, np.nan)
                    envs[(clabel, rlabel)] = {
                        "e1": envelope(e1, worst_index=worst) if ok.any() else None,
                        "u": envelope(u, worst_index=worst) if ok.any() else None,
                    }
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return ScenarioResults(
        scenario_set=scenario_set, controllers=tuple(ctrls), references=tuple(refs),
        metrics=metrics, status=status, wall_time=time.perf_counter() - t0, t_grid=t_grid,
        envelopes=envs,
    )  # fmt: skip
