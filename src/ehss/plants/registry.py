"""The one registry of plant models: name -> class, and the compiled dispatch of their
signals and rates (docs/plants.md, "The plant seam").

Each line of :data:`_ENTRIES` names ``module:Class``; that is the only place a plant model
is named. A model's class declares its registry ``model`` name and ``MODEL_CODE`` (its line's
index here, written into slot ``P_MODEL`` of its kernel vector), and the methods the Python
side reads: ``kernel_vector()``, ``initial_signals()``, ``initial_tail()``,
``tail_labels``, ``tail_scale()``, ``design_params``, ``sensors`` and ``current_limit``. Its
module defines two compiled functions the kernels call through the dispatch generated here:

- ``signals(t, x, pp) -> (xi1 [m], xi2 [m/s], xi3 [Pa], xi2' [m/s^2])``, the measured
  block every control law reads (position, velocity, load pressure, acceleration);
- ``rates(t, x, u, acc, pp, out)``: the plant's rates under the valve current ``u`` [A],
  given the acceleration of ``signals``.

The kernels' state vector is the measured block (3 states), the controller's states, then
the model's other states (``pp[P_NTAIL]`` of them, its "tail"). An unknown code gives NaN,
which the run reports as non-finite, never another model's equations.
"""

from __future__ import annotations

import importlib
import math  # noqa: F401  (used by the generated dispatch)

import numba as nb

from .._jit import LEAF
from ..plant import P_MODEL  # noqa: F401  (used by the generated dispatch)

__all__ = ["REGISTRY", "PLANT_TYPES", "plant_signals", "plant_rates", "plant_only_rates",
           "is_plant"]  # fmt: skip

_ENTRIES = (
    "ehss.plant:Plant",
    "ehss.plants.valve_cylinder:ValveCylinder",
)

REGISTRY: dict[str, type] = {}
_MODULES: list = []
for _code, _entry in enumerate(_ENTRIES):
    _mod, _, _cls = _entry.partition(":")
    _module = importlib.import_module(_mod)
    _klass = getattr(_module, _cls)
    if _klass.MODEL_CODE != _code:
        raise RuntimeError(
            f"plant {_entry}: MODEL_CODE is {_klass.MODEL_CODE}, its line in "
            f"ehss.plants.registry._ENTRIES is {_code}"
        )
    REGISTRY[_klass.model] = _klass
    _MODULES.append(_module)
PLANT_TYPES = tuple(REGISTRY.values())


def is_plant(obj) -> bool:
    """True for an instance of a registered plant model."""
    return isinstance(obj, PLANT_TYPES)


def _generate():
    sig = ["def plant_signals(t, x, pp):", "    code = pp[P_MODEL]"]
    rat = ["def plant_rates(t, x, u, acc, pp, out):", "    code = pp[P_MODEL]"]
    ns = globals()  # generated functions live in this module (numba's cache reloads them here)
    for i, module in enumerate(_MODULES):
        # each model's functions inlined into the dispatch, as the control laws are into
        # theirs (ehss/controllers/registry.py)
        ns[f"_signals{i}"] = nb.njit(_nrt=False, inline="always")(module.signals.py_func)
        ns[f"_rates{i}"] = nb.njit(_nrt=False, inline="always")(module.rates.py_func)
        sig += [f"    if code == {float(i)!r}:", f"        return _signals{i}(t, x, pp)"]
        rat += [f"    if code == {float(i)!r}:", f"        _rates{i}(t, x, u, acc, pp, out)",
                "        return"]  # fmt: skip
    sig.append("    return math.nan, math.nan, math.nan, math.nan")
    rat += ["    for i in range(out.shape[0]):", "        out[i] = math.nan"]
    exec(compile("\n".join(sig) + "\n\n\n" + "\n".join(rat) + "\n", __file__, "exec"), ns)
    opts = {**LEAF, "inline": "always"}
    return nb.njit(**opts)(ns["plant_signals"]), nb.njit(**opts)(ns["plant_rates"])


plant_signals, plant_rates = _generate()
plant_signals.__doc__ = (
    "The measured block (xi1 [m], xi2 [m/s], xi3 [Pa], xi2' [m/s^2]) of the model whose "
    "kernel vector is ``pp``; NaN for an unknown model code."
)
plant_rates.__doc__ = (
    "The rates of the plant's states (the measured block and the tail) into ``out`` under "
    "the valve current ``u`` [A], given the acceleration ``acc`` of plant_signals."
)


@nb.njit(**LEAF)
def plant_only_rates(t, x, u, pp, out):
    """The plant's rates under the held current ``u`` [A] (the zero-order hold's substeps),
    its acceleration from :func:`plant_signals`."""
    acc = plant_signals(t, x, pp)[3]
    plant_rates(t, x, u, acc, pp, out)
