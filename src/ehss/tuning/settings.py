"""Settings from files and the command line, typed by the field they set: one parser.

A setting's type is its dataclass field's annotation (a controller's gains are numbers):
``float``, ``int``, ``str``, ``bool``, ``dict``, ``tuple[float, float]`` (so many numbers),
``tuple[float, ...]`` / ``tuple[str, ...]`` (any number of them) and ``X | None``.
:func:`typed` converts one value: a TOML/JSON value (``text=False``: lists become tuples)
or a command-line string (``text=True``: ``KEY=VALUE``'s VALUE). Its users: ``ehss
simulate --set`` and ``ehss robustness --set`` (:func:`parse_assignments`), a problem
file's ``[controller.settings]`` (:func:`parse_setting`) and the experiment registry's
config file (its fields and ``controller_settings``).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterable, Mapping

__all__ = [
    "SettingTypeError",
    "typed",
    "setting_types",
    "parse_setting",
    "parse_settings",
    "parse_assignments",
]


class SettingTypeError(ValueError):
    """A value that is not of its setting's type: ``expected ..., got VALUE``."""

    def __init__(self, expected: str, value):
        self.expected = expected
        self.value = value
        super().__init__(f"expected {expected}, got {value!r}")


def _number(value, expected: str, finite: bool, *, text: bool = False) -> float:
    given = value
    if text:
        try:
            value = float(value)
        except ValueError:
            raise SettingTypeError(expected, given) from None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SettingTypeError(expected, given)
    if finite and not math.isfinite(value):
        raise SettingTypeError(f"a finite {expected.removeprefix('a ')}", given)
    return float(value)


def typed(value, annotation: str, *, text: bool = False, finite: bool = True):
    """``value`` as the type ``annotation`` names (see the module docstring).

    Parameters
    ----------
    value
        A TOML/JSON value, or with ``text`` the string of the command line.
    annotation : str
        The field's annotation, e.g. ``"float | None"``, ``"tuple[float, float]"``.
    text : bool
        ``value`` is command-line text: ``"true"``/``"false"``/``"1"``/``"0"`` for a bool,
        ``"none"`` for an optional field; a tuple cannot be given so.
    finite : bool
        Numbers must be finite (``inf`` and ``nan`` refused).

    Raises
    ------
    SettingTypeError
        ``expected <what>, got <value>``.
    """
    kinds = [k.strip() for k in annotation.split("|")]
    optional = "None" in kinds
    kind = next((k for k in kinds if k != "None"), "None")
    if optional and (value is None or (text and str(value).lower() == "none")):
        return None
    if kind == "str":
        if not isinstance(value, str):
            raise SettingTypeError("a string", value)
        return value
    if kind == "bool":
        if text and str(value).lower() in ("true", "false", "1", "0"):
            return str(value).lower() in ("true", "1")
        if not isinstance(value, bool) or text:
            raise SettingTypeError("true or false", value)
        return value
    if kind == "int":
        if text:
            try:
                return int(value)
            except ValueError:
                raise SettingTypeError("a number", value) from None
        if isinstance(value, bool) or not isinstance(value, int):
            raise SettingTypeError("an integer", value)
        return value
    if kind == "float":
        return _number(value, "a number", finite, text=text)
    if kind == "dict":
        if not isinstance(value, Mapping):
            raise SettingTypeError("a table", value)
        return dict(value)
    m = re.fullmatch(r"tuple\[(.*)\]", kind)
    if m:
        if text:
            raise SettingTypeError("a tuple, which is set in a file, not on the command line",
                                   value)  # fmt: skip
        items = [i.strip() for i in m.group(1).split(",")]
        of = items[0]
        n = None if items[-1] == "..." else len(items)
        what = "strings" if of == "str" else "numbers"
        expected = f"a list of {n} {what}" if n else f"a list of {what}"
        if not isinstance(value, list | tuple) or (n is not None and len(value) != n):
            raise SettingTypeError(expected, value)
        if of == "str":
            if not all(isinstance(v, str) for v in value):
                raise SettingTypeError(expected, value)
            return tuple(value)
        try:
            return tuple(_number(v, "a number", finite) for v in value)
        except SettingTypeError:
            raise SettingTypeError(expected, value) from None
    return value


def setting_types(cls) -> dict[str, str]:
    """name -> annotation of every setting of controller class ``cls``
    (:meth:`~ehss.controllers.base.Controller.setting_names`; its gains are ``float``)."""
    fields = {f.name: str(f.type) for f in dataclasses.fields(cls)
              if f.name not in ("gains", "design")}  # fmt: skip
    return {**dict.fromkeys(cls.gains_type.NAMES, "float"), **fields}


def _controller_class(controller):
    from ..controllers import REGISTRY

    return REGISTRY[controller] if isinstance(controller, str) else controller


def parse_setting(controller, name: str, value, *, text: bool = False):
    """Setting ``name`` of ``controller`` (a registered name or class) from ``value``.

    Raises
    ------
    KeyError
        ``name`` is not a setting of the controller.
    SettingTypeError
        ``value`` is not of the setting's type.
    """
    return typed(value, setting_types(_controller_class(controller))[name], text=text)


def parse_settings(controller, items: Mapping, *, where: str, text: bool = False) -> dict:
    """Every setting of ``items`` (name -> value) for ``controller`` (a registered name or
    class), typed; one ValueError naming ``where`` and the key for an unknown key or a value
    of the wrong type (``design`` is kept as it is: the law's model)."""
    cls = _controller_class(controller)
    types = setting_types(cls)
    out = {}
    for key, value in items.items():
        if key == "design":
            out[key] = value
            continue
        if key not in types:
            raise ValueError(
                f"{where}: unknown key {key!r} for controller {cls.name!r}; valid: "
                f"{list(cls.setting_names())}"
            )
        try:
            out[key] = typed(value, types[key], text=text)
        except SettingTypeError as exc:
            raise ValueError(f"{where} {key}: {exc}") from None
    return out


def parse_assignments(controller: str, items: Iterable[str], *, option: str = "--set") -> dict:
    """``KEY=VALUE`` strings (``option`` on the command line) as settings of the registered
    controller ``controller``: ``--set lam=13.5`` -> ``{"lam": 13.5}``."""
    pairs = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"{option} expects KEY=VALUE, got {item!r}")
        pairs[key] = value
    return parse_settings(controller, pairs, where=option, text=True)
