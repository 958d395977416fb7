"""Gains files: what ``ehss tune`` writes (``best.json``), read back for a controller.

One reader for every command that takes a gains file (``ehss simulate --gains``, ``ehss
simulate --problem P --gains``, ``ehss robustness --gains`` and ``--from-reproduce``).
Accepted forms:

- ``{"controller": name, "gains": {...}, "settings": {...}}``: what ``ehss tune`` writes
  (``gains`` may hold the tuned settings such as ``k_o`` beside the gains); ``settings``
  may also be ``ehss simulate``'s summary settings with a nested ``"controller"`` table;
- ``{"best": {"lam": ..., "gamma_a": ..., "objective": ...}, "variant": ...}``: ``ehss
  reproduce``'s ``table2/<variant>/summary.json`` (keys of ``best`` that are not gains are
  ignored; a top-level ``variant`` becomes the controller's ``variant`` setting), or
  ``beyond/<controller>/summary.json`` (``best.gains``).
"""

from __future__ import annotations

import math
from pathlib import Path

from ..io import read_json_strict

__all__ = ["read_gains_file", "read_gains"]


def _tuples(v):
    if isinstance(v, list):
        return tuple(_tuples(x) for x in v)
    return v


def read_gains_file(path, controller: str, *, where: str | None = None) -> tuple[dict, dict]:
    """(gains, settings) of registered ``controller`` from a strict JSON gains file.

    Parameters
    ----------
    path : path-like
        The gains file (see the module docstring for its forms).
    controller : str
        A registered controller name; the file's gains must be its gains or tunable settings.
    where : str, optional
        How messages name the file (default ``--gains 'PATH'``).

    Returns
    -------
    (dict, dict)
        The gains and tunable settings found (name -> float, in their units), and the other
        settings of the file (lists as tuples; ``design`` as it is).

    Raises
    ------
    ValueError
        One line naming the file: unreadable, not strict JSON, of another controller, an
        unknown gain, a gain that is not a finite number, or no gain at all.
    """
    from ..controllers import REGISTRY

    path = Path(path)
    where = f"--gains {str(path)!r}" if where is None else where
    data = read_json_strict(path, what="the gains file", where=where)
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
    cls = REGISTRY[controller]
    names = cls.tunable_names()
    named = data.get("controller")
    if isinstance(named, str) and named != controller:
        raise ValueError(f"{where}: controller: the gains are for {named!r}, not {controller!r} "
                         f"(the file holds gains of controller {named!r})")  # fmt: skip
    if isinstance(data.get("gains"), dict):
        raw = data["gains"]
        unknown = sorted(set(raw) - set(names))
        if unknown:
            raise ValueError(
                f"{where}: unknown gain(s) {unknown} for controller {controller!r}; "
                f"valid: {list(names)}"
            )
    elif isinstance(data.get("best"), dict):
        best = data["best"]
        best = best["gains"] if isinstance(best.get("gains"), dict) else best
        raw = {k: v for k, v in best.items() if k in names}
    else:
        raise ValueError(
            f'{where}: expected a \'gains\' object ({{"controller": ..., "gains": {{...}}}}) '
            "or a 'best' object (reproduce's table2 summary), found keys "
            f"{sorted(data)}"
        )
    if not raw:
        raise ValueError(f"{where}: no gain of controller {controller!r} ({list(names)}) found")
    gains = {}
    for k, v in raw.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"{where}: gain {k!r} must be a finite number, got {v!r}")
        gains[k] = float(v)
    missing = [n for n in cls.gains_type.NAMES if n not in gains]
    if missing:
        import warnings

        warnings.warn(f"{where}: no gain {', '.join(missing)} in the file: the controller's "
                      "default is used", stacklevel=2)  # fmt: skip
    settings = data.get("settings") or {}
    if not isinstance(settings, dict):
        raise ValueError(f"{where}: 'settings' must be an object, got {settings!r}")
    if isinstance(settings.get("controller"), dict):
        settings = settings["controller"]
    settings = {k: v if k == "design" else _tuples(v) for k, v in settings.items()}
    if isinstance(data.get("variant"), str) and "variant" in cls.setting_names():
        settings.setdefault("variant", data["variant"])
    return gains, settings


def read_gains(problem, path):
    """The controller of tuning problem ``problem`` with the gains of a gains file (the
    problem's fixed settings kept; a file whose settings differ from them, e.g. another
    ``variant``, is refused; see :func:`read_gains_file`)."""
    from ..io import to_jsonable

    gains, settings = read_gains_file(path, problem.controller_name, where=str(path))
    names = problem.controller.tunable_names()
    mine = problem.controller.settings()
    for key, value in settings.items():
        if key in names or key == "label" or key not in mine:
            continue
        if to_jsonable(value) != to_jsonable(mine[key]):
            raise ValueError(
                f"{path}: settings.{key}: the gains were tuned with {key} = {value!r}, the "
                f"problem's controller has {mine[key]!r}; use gains tuned for this problem"
            )
    vec = problem.controller.tunable_vector()
    for name, value in gains.items():
        vec[names.index(name)] = value
    try:
        return problem.controller.with_tunables(vec)
    except ValueError as exc:
        raise ValueError(f"{path}: gains: {exc}") from None
