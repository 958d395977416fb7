"""What the sub-commands share: ``--set`` parsing, the ``--out`` check, gains files, and
the error handling that turns bad input into one ``ehss: error: ...`` line and exit status 2.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..io import check_out_dir

__all__ = [
    "build_controller",
    "check_out_dir",
    "int_option",
    "parse_sets",
    "read_gains_file",
    "run_guarded",
]


# ------------------------------------------------------------------------ --set KEY=VALUE
def _parse_value(cls, key: str, value: str):
    """A ``--set`` value as the type of the controller field (or gain) it sets."""
    import dataclasses

    kind = "float"
    if key not in cls.gains_type.NAMES:
        ftype = {f.name: str(f.type) for f in dataclasses.fields(cls)}[key]
        if ftype == "str":
            return value
        if ftype == "bool":
            if value.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"--set {key}: expected true or false, got {value!r}")
            return value.lower() in ("true", "1")
        if ftype.startswith("tuple"):
            raise ValueError(f"--set {key}: a tuple setting is set in a problem file, not --set")
        if "None" in ftype and value.lower() == "none":
            return None
        kind = "int" if ftype.startswith("int") else "float"
    try:
        number = int(value) if kind == "int" else float(value)
    except ValueError:
        raise ValueError(f"--set {key}: expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"--set {key}: expected a finite number, got {value!r}")
    return number


def parse_sets(controller: str, items: list[str]) -> dict:
    """``KEY=VALUE`` items as settings of the registered controller ``controller``."""
    from ..controllers import REGISTRY

    cls = REGISTRY[controller]
    valid = cls.setting_names()
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        if key not in valid:
            raise ValueError(
                f"--set: unknown key {key!r} for controller {controller!r}; valid: {list(valid)}"
            )
        out[key] = _parse_value(cls, key, value)
    return out


def build_controller(name: str, sets: dict):
    """The registered controller ``name`` with the settings ``sets`` (from :func:`parse_sets`)."""
    from ..controllers import controller_from_name

    return controller_from_name(name, **sets)


def int_option(option: str, text, low: int) -> int:
    """``text`` as an integer >= ``low``, or a ValueError naming ``option``."""
    try:
        v = int(text)
    except (TypeError, ValueError):
        v = None
    if v is None or v < low:
        raise ValueError(f"{option} must be an integer >= {low}, got {text!r}")
    return v


# ------------------------------------------------------------------------ --out
def _reject_constant(name):
    raise ValueError(f"non-standard JSON constant {name!r} (strict JSON has no NaN/Infinity)")


def _tuples(v):
    if isinstance(v, list):
        return tuple(_tuples(x) for x in v)
    return v


def _load_json_object(path: Path, where: str) -> dict:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"{where}: cannot read the gains file: {exc.strerror}") from None
    import json

    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where}: not valid JSON: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
    return data


def read_gains_file(path, controller: str) -> tuple[dict, dict]:
    """(gains, settings) of ``controller`` from a strict JSON gains file.

    Accepted forms: ``{"controller": name, "gains": {...}, "settings": {...}}`` (what
    ``ehss tune`` writes; ``settings`` may also be ``ehss simulate``'s summary settings with
    a nested ``"controller"`` table), and a ``"best"`` wrapper ``{"best": {"lam": ...,
    "gamma_a": ..., "objective": ...}, "variant": ...}`` (``ehss reproduce``'s
    table2/<variant>/summary.json; keys of ``best`` that are not gains are ignored, and a
    top-level ``variant`` becomes the controller's ``variant`` setting).
    """
    from ..controllers import REGISTRY

    path = Path(path)
    where = f"--gains {str(path)!r}"
    data = _load_json_object(path, where)
    cls = REGISTRY[controller]
    names = cls.gains_type.NAMES
    named = data.get("controller")
    if isinstance(named, str) and named != controller:
        raise ValueError(f"{where} holds gains of controller {named!r}, not {controller!r}")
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
    settings = data.get("settings") or {}
    if not isinstance(settings, dict):
        raise ValueError(f"{where}: 'settings' must be an object, got {settings!r}")
    if isinstance(settings.get("controller"), dict):
        settings = settings["controller"]
    settings = {k: v if k == "design" else _tuples(v) for k, v in settings.items()}
    if isinstance(data.get("variant"), str) and "variant" in cls.setting_names():
        settings.setdefault("variant", data["variant"])
    return gains, settings


# ------------------------------------------------------------------------ errors
def _interrupted_message(command, args) -> str:
    hint = getattr(command, "INTERRUPTED", None)
    if hint is not None:
        return hint
    if not hasattr(args, "out"):
        return "interrupted; what was compiled stays in the cache"
    return f"interrupted; nothing was written, {args.out!r} holds what it held before"


def run_guarded(command, args) -> int:
    """``command.run(args)`` with every warning on one line; bad input (ValueError) and
    file-system faults (OSError) become one ``ehss: error:`` line and exit status 2, Ctrl-C
    one ``ehss: interrupted`` line and 130 (the message is the module's ``INTERRUPTED``,
    where it has one)."""
    from .._warnings import one_line

    try:
        with one_line():
            return command.run(args)
    except ValueError as exc:
        print(f"ehss: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of stdout went away (``| head``): nothing to say
        sys.stderr.close()
        return 0
    except OSError as exc:  # a full disk, a folder that vanished: one line, nothing half-done
        what = f" ({exc.filename})" if exc.filename else ""
        print(
            f"ehss: error: {exc.strerror or exc}{what}; outputs already in place were kept",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print(f"ehss: {_interrupted_message(command, args)}", file=sys.stderr)
        return 130
