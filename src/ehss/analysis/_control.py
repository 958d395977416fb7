"""Lazy import of python-control (the optional extra ``ehss[control]``)."""

from __future__ import annotations


def require_control(what: str):
    """Return the ``control`` module, or raise ImportError saying what needs it."""
    try:
        import control
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise ImportError(
            f"{what} needs python-control (>= 0.10), which is not installed; "
            "install the optional extra: pip install 'ehss[control]'"
        ) from exc
    return control


def have_control() -> bool:
    """True if python-control can be imported."""
    try:
        import control  # noqa: F401
    except ImportError:  # pragma: no cover
        return False
    return True
