"""Writing an exported controller's C and loading it back through ctypes (tests, benchmark)."""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from .build import compile_shared
from .codegen import c_prefix, controller_sources

__all__ = ["write_controller", "CompiledController"]


def write_controller(controller, plant, out_dir, real: str = "double") -> list[Path]:
    """Write ``<prefix>.h`` and ``<prefix>.c`` of the controller's digital loop into
    ``out_dir``; returns their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    hname, header, source = controller_sources(controller, plant, real=real)
    h = out_dir / hname
    c = h.with_suffix(".c")
    h.write_text(header)
    c.write_text(source)
    return [h, c]


class CompiledController:
    """The exported C of a controller, compiled to a shared library and called by ctypes.

    ``step`` takes the measured signals and the reference of one sample and returns u [A];
    ``states`` reads the controller states.
    """

    def __init__(self, controller, plant, work_dir, real: str = "double"):
        h, c = write_controller(controller, plant, work_dir, real=real)
        self.prefix = c_prefix(controller.name)
        lib_path = compile_shared([c], Path(work_dir) / f"lib{self.prefix}_{real}.so",
                                  include_dirs=[Path(work_dir)])  # fmt: skip
        self.lib = ctypes.CDLL(str(lib_path))
        self.real = ctypes.c_double if real == "double" else ctypes.c_float
        self.n = max(int(np.asarray(controller.initial_state(plant)).size), 1)
        self.n_states = int(np.asarray(controller.initial_state(plant)).size)

        class State(ctypes.Structure):
            _fields_ = [("z", self.real * self.n), ("zdot", self.real * self.n),
                        ("k", ctypes.c_int64)]  # fmt: skip

        self.state = State()
        p = self.prefix
        self._step = getattr(self.lib, f"{p}_step")
        self._step.restype = self.real
        self._step.argtypes = [ctypes.POINTER(State)] + [self.real] * 8
        self._set = getattr(self.lib, f"{p}_set_states")
        self._set.argtypes = [ctypes.POINTER(State), ctypes.POINTER(self.real)]
        getattr(self.lib, f"{p}_init")(ctypes.byref(self.state))
        self.sources = (h, c)
        self.library = lib_path

    def init(self) -> None:
        getattr(self.lib, f"{self.prefix}_init")(ctypes.byref(self.state))

    def set_states(self, z, k: int = 0) -> None:
        arr = (self.real * self.n)(*[float(v) for v in z])
        self._set(ctypes.byref(self.state), arr)
        self.state.k = int(k)

    def states(self) -> np.ndarray:
        return np.array(self.state.z[: self.n_states], dtype=float)

    def step(self, y1, y2, y3, acc, r, r1, r2, r3) -> float:
        return float(self._step(ctypes.byref(self.state), y1, y2, y3, acc, r, r1, r2, r3))
