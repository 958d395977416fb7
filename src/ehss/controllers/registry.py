"""The one registry of controllers: name -> class, and the compiled dispatch of their laws.

Each line of :data:`_ENTRIES` names ``module:Class`` inside this package; that is the only
place a controller kind is named. Everything else (the CLI's ``--controller`` choices and
``--set`` keys, the experiments, ``ehss tune``, the report) reads :data:`REGISTRY`.

The compiled :func:`control_law` and :func:`project_states` are generated from the entries:
one branch per distinct law, the branch index being the kind code each controller writes
into entry 0 of its vector. An unknown code returns NaN (the run then fails as non-finite
with a message), never another law. The generated source is compiled with this file as its
file name, so numba caches it like hand-written code (and invalidates it when this file
changes).

A controller registered at run time with :func:`register` must reuse a law already listed
here (the kernels are compiled against the listed laws); a new law is a new line below.
"""

from __future__ import annotations

import importlib
import math  # noqa: F401  (used by the generated dispatch)

import numba as nb

from .._jit import LEAF

__all__ = ["REGISTRY", "register", "code_of", "controller_from_name", "control_law"]

_ENTRIES = (
    "backstepping:AdaptiveBackstepping",
    "backstepping:FixedGainBackstepping",
    "sliding_mode:SlidingMode",
    "pid:PID",
    "adaptive_robust:AdaptiveRobust",
)

REGISTRY: dict[str, type] = {}
_LAWS: list = []  # distinct compiled laws, index = kind code
_PROJECTIONS: list = []
_CODES: dict[type, int] = {}


def register(cls: type) -> type:
    """Add a controller class (by its ``name``); its module's ``law`` must be listed here."""
    import sys

    module = sys.modules[cls.__module__]
    law = module.law
    if law not in _LAWS:
        if _generated:
            raise ValueError(
                f"controller {cls.name!r}: its law {cls.__module__}.law is not compiled into "
                "the kernels; add a line 'module:Class' to ehss.controllers.registry._ENTRIES"
            )
        _LAWS.append(law)
        _PROJECTIONS.append(getattr(module, "project", None))
    if not cls.name:
        raise ValueError(f"controller class {cls.__name__} has no name")
    REGISTRY[cls.name] = cls
    _CODES[cls] = _LAWS.index(law)
    return cls


def code_of(cls: type) -> int:
    """The kind code of a registered controller class (entry 0 of its vector)."""
    if cls not in _CODES:
        raise ValueError(f"controller class {cls.__name__} is not registered in ehss.controllers")
    return _CODES[cls]


def controller_from_name(name: str, **settings):
    """Build a registered controller from its name; gain names go into its gains."""
    if name not in REGISTRY:
        raise ValueError(f"controller must be one of {sorted(REGISTRY)}, got {name!r}")
    return REGISTRY[name].from_settings(**settings)


_generated = False
for _entry in _ENTRIES:
    _mod, _, _cls = _entry.partition(":")
    register(getattr(importlib.import_module(f"{__package__}.{_mod}"), _cls))
_generated = True


def _generate():
    args = "t, y1, y2, y3, acc, z, cp, dp, r, r1, r2, r3, zdot"
    law = ["def control_law(" + args + "):", "    code = int(cp[0])"]
    proj = ["def project_states(z, cp):", "    code = int(cp[0])"]
    ns = globals()  # generated functions live in this module (numba's cache reloads them here)
    for i, f in enumerate(_LAWS):
        # each law inlined into the dispatch (numba's IR inlining of its Python function; the
        # law's own dispatcher stays for direct calls), so the law's arguments (four arrays,
        # a dozen scalars) are not marshalled on every RHS evaluation (docs/numerics.md,
        # "Cost")
        opts = {"_nrt": False, "error_model": f.targetoptions.get("error_model", "python")}
        ns[f"_law{i}"] = nb.njit(**opts, inline="always")(f.py_func)
        law += [f"    if code == {i}:", f"        return _law{i}({args})"]
        if _PROJECTIONS[i] is not None:
            ns[f"_proj{i}"] = _PROJECTIONS[i]
            proj += [f"    if code == {i}:", f"        _proj{i}(z, cp)"]
    law.append("    return math.nan")
    proj.append("    return")
    exec(compile("\n".join(law) + "\n\n\n" + "\n".join(proj) + "\n", __file__, "exec"), ns)
    opts = {**LEAF, "error_model": "numpy"}
    return nb.njit(**opts)(ns["control_law"]), nb.njit(**opts)(ns["project_states"])


control_law, project_states = _generate()
control_law.__doc__ = "u [A] of the law whose vector is ``cp`` (kind code cp[0]); NaN if unknown."
project_states.__doc__ = (
    "Keep the controller states ``z`` admissible (after a ZOH update; BDF's Newton corrections)."
)
