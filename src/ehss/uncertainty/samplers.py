"""Samplers: seeded points in the unit cube, mapped through each parameter's inverse CDF.

=============  ===========================================================================
sampler        points (n rows unless stated)
=============  ===========================================================================
``mc``         Monte Carlo: ``numpy.random.default_rng(seed).random((n, k))``
``lhs``        Latin hypercube (``scipy.stats.qmc.LatinHypercube``, scrambled within strata)
``sobol``      scrambled Sobol' sequence (``scipy.stats.qmc.Sobol``); n a power of 2
``saltelli``   SALib's Sobol'-index design (``SALib.sample.sobol``, first and total order):
               n (a power of 2) base points give n (k + 2) rows
``corners``    the ends of every range: ``"all"`` (2^k rows), or named corners
               (``"all-low"``, ``"all-high"``, ``"nominal"``) and dicts path -> "low" /
               "high" / "nominal" (unnamed paths at their nominal)
=============  ===========================================================================

All random draws come from the one seed, so the same seed gives the same scenarios. A seed
of None draws fresh entropy and records it, so every set can be regenerated.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence

import numpy as np

from .space import ParameterSpace

__all__ = ["SAMPLERS", "NAMED_CORNERS", "draw", "unit_points", "corner_values"]

SAMPLERS = ("mc", "lhs", "sobol", "saltelli", "corners")
NAMED_CORNERS = ("all-low", "all-high", "nominal")
MAX_ALL_CORNERS = 16  # 2^16 = 65536 rows


def _check_seed(seed) -> int:
    if seed is None:
        return int(np.random.SeedSequence().entropy)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0 or None, got {seed!r}")
    return int(seed)


# The largest scenario set drawn: a robustness study keeps each scenario's position and
# current on the objective grid (2 x 2001 floats per run), about 32 kB.
MAX_SCENARIOS = 1_000_000


def _check_n(n, sampler: str) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"n (number of scenarios) must be an integer >= 1, got {n!r}")
    n = int(n)
    if n > MAX_SCENARIOS:
        raise ValueError(
            f"n (number of scenarios) must be <= {MAX_SCENARIOS:_}, got {n:_}: each scenario "
            "is a closed-loop run per controller and reference, and its envelope is kept"
        )
    if sampler in ("sobol", "saltelli") and n & (n - 1):
        lo = 1 << (n.bit_length() - 1)
        raise ValueError(
            f"the {sampler} sampler needs n a power of 2 (its balance properties hold only "
            f"there), got {n}; use {lo} or {2 * lo}, or the 'lhs' sampler"
        )
    return n


def _qmc(cls, k: int, seed: int):
    rng = np.random.default_rng(seed)
    try:
        return cls(d=k, scramble=True, rng=rng)
    except TypeError:  # scipy < 1.15 spells it seed
        return cls(d=k, scramble=True, seed=rng)


def unit_points(sampler: str, n: int, k: int, seed: int) -> np.ndarray:
    """Points in [0, 1)^k of ``sampler`` (not corners): (n, k); (n (k + 2), k) for saltelli."""
    from scipy.stats import qmc

    if sampler == "mc":
        return np.random.default_rng(seed).random((n, k))
    if sampler == "lhs":
        return _qmc(qmc.LatinHypercube, k, seed).random(n)
    if sampler == "sobol":
        return _qmc(qmc.Sobol, k, seed).random_base2(int(n).bit_length() - 1)
    if sampler == "saltelli":
        from SALib.sample import sobol as salib_sobol

        problem = {"num_vars": k, "names": [f"x{j}" for j in range(k)], "bounds": [[0, 1]] * k}
        return salib_sobol.sample(problem, n, calc_second_order=False, scramble=True, seed=seed)
    raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")


def corner_values(space: ParameterSpace, corners) -> tuple[np.ndarray, tuple[str, ...]]:
    """Values (rows, k) [SI] and labels of the requested corners of ``space``."""
    k = len(space)
    lows = np.array([p.distribution.support[0] for p in space.parameters])
    highs = np.array([p.distribution.support[1] for p in space.parameters])
    nominal = space.nominal
    if corners is None or corners == "all":
        if k > MAX_ALL_CORNERS:
            raise ValueError(
                f"corners = 'all' gives 2^{k} scenarios; at most {MAX_ALL_CORNERS} parameters "
                "are allowed, name the corners you need instead"
            )
        rows, labels = [], []
        for bits in itertools.product((0, 1), repeat=k):
            rows.append(np.where(np.array(bits, dtype=bool), highs, lows))
            labels.append("".join("H" if b else "L" for b in bits))
        return np.array(rows), tuple(labels)
    if isinstance(corners, str | Mapping):
        corners = [corners]
    if not isinstance(corners, Sequence) or not corners:
        raise ValueError(
            f"corners must be 'all' or a non-empty list of {NAMED_CORNERS} names or dicts, "
            f"got {corners!r}"
        )
    rows, labels = [], []
    for i, c in enumerate(corners):
        if isinstance(c, str):
            if c not in NAMED_CORNERS:
                raise ValueError(f"corners[{i}] must be one of {NAMED_CORNERS}, got {c!r}")
            rows.append({"all-low": lows, "all-high": highs, "nominal": nominal}[c].copy())
            labels.append(c)
        elif isinstance(c, Mapping):
            row = nominal.copy()
            for path, where in c.items():
                if path not in space.names:
                    raise ValueError(
                        f"corners[{i}] names {path!r}, which is not an uncertain parameter "
                        f"of this space {space.names}"
                    )
                if where not in ("low", "high", "nominal"):
                    raise ValueError(
                        f"corners[{i}][{path!r}] must be 'low', 'high' or 'nominal', got {where!r}"
                    )
                j = space.names.index(path)
                row[j] = {"low": lows, "high": highs, "nominal": nominal}[where][j]
            rows.append(row)
            labels.append(",".join(f"{p}={w}" for p, w in c.items()) or "nominal")
        else:
            raise ValueError(f"corners[{i}] must be a name or a dict, got {c!r}")
    values = np.array(rows)
    if np.isnan(values).any():
        raise ValueError("a 'nominal' corner needs the nominal values (build with for_plant)")
    return values, tuple(labels)


def draw(space: ParameterSpace, sampler: str = "lhs", n: int = 256, seed: int | None = None,
         *, corners=None) -> tuple[np.ndarray, tuple[str, ...], dict, int | None]:  # fmt: skip
    """The values of a draw from ``space`` (:func:`ehss.uncertainty.scenarios.sample` makes
    them a :class:`~ehss.uncertainty.scenarios.ScenarioSet`).

    Parameters
    ----------
    space : ParameterSpace
    sampler : {"mc", "lhs", "sobol", "saltelli", "corners"}
    n : int
        Number of scenarios (for ``saltelli`` the base size: n (k + 2) rows; ignored for
        ``corners``).
    seed : int or None
        Seed of every random draw; None draws one and records it.
    corners : "all", a name, a dict or a list of them
        Only for ``sampler="corners"`` (default ``"all"``).

    Returns
    -------
    (values, labels, spec, seed)
        ``values`` (rows x parameters) [SI units of each column], the scenario labels
        (corners, else empty), the JSON-able spec that draws the set again, the seed used
        (None for corners).
    """
    if not isinstance(space, ParameterSpace):
        raise ValueError(f"space must be a ParameterSpace, got {type(space).__name__}")
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
    spec = {"parameters": space.to_dict(), "sampler": sampler}
    if sampler == "corners":
        values, labels = corner_values(space, corners)
        spec["corners"] = "all" if corners is None else corners
        return values, labels, spec, None
    if corners is not None:
        raise ValueError(f"corners are only for sampler='corners', not {sampler!r}")
    n, seed = _check_n(n, sampler), _check_seed(seed)
    values = space.ppf(unit_points(sampler, n, len(space), seed))
    spec.update(n=n, seed=seed)
    return values, (), spec, seed
