"""Plant models beyond the paper's (docs/plants.md).

``valve_cylinder``: the model of a real axis (single- or double-rod cylinder with two
chamber pressures, a datasheet valve with spool dynamics, friction, end stops, entrained
air), its derived quantities (``ehss plant``) and its reduction to the paper's design model.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

__all__ = ["load_plant_file"]


def load_plant_file(path):
    """The plant of the ``[plant]`` table of a TOML file, validated (ValueError names the
    file and the problem)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except FileNotFoundError:
        raise ValueError(f"plant file {str(path)!r} does not exist") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"plant file {str(path)!r} is not valid TOML: {exc}") from None
    except IsADirectoryError:
        raise ValueError(f"plant file {str(path)!r} is a directory") from None
    table = data.get("plant")
    if not isinstance(table, dict):
        raise ValueError(f"{str(path)!r} has no [plant] table")
    from .registry import REGISTRY

    model = table.get("model", "valve-cylinder")
    others = [m for m in REGISTRY if m != "paper"]
    if model not in others:
        raise ValueError(f"{str(path)!r}: plant.model must be one of {others} (the paper model "
                         f"is a problem file's [plant] table), got {model!r}")  # fmt: skip
    try:
        return REGISTRY[model].from_dict(table)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{str(path)!r}: {exc}") from None

