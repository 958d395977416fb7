"""numba options shared by the package's compiled functions.

:data:`LEAF` is for a compiled function that allocates nothing: the closed loop, the
control laws, the plant, the small linear algebra and the integrators' helpers. Compiled
without numba's reference-counting runtime (NRT), such a function neither increments nor
decrements the reference count of each array it receives or slices on every call; with the
runtime, every call of the closed loop made about a dozen atomic increments and decrements
(17 % of a paper-variant run's samples in ``perf``), and the runs are 0.61-0.85x as long
without them (paper variant 0.74x), bit for bit the same (docs/numerics.md). A
``LEAF`` function may take arrays, index them and pass views of them on (the caller holds
the arrays for the whole call); it may not create one (``np.empty``, slice assignment
``a[:] = b``, an array expression): numba then refuses to compile it ("NRT required but
not enabled"), and the same holds for every function a ``LEAF`` function calls, which
numba compiles in the caller's mode whatever its own decorator says (so a control law must
not allocate: the registry's dispatch is ``LEAF``). Functions that allocate (the run
kernels' work arrays) keep the default and call ``LEAF`` functions freely.

``_nrt`` is numba's own option for this (a target option of ``njit``, present in every
numba this package supports).
"""

from __future__ import annotations

LEAF = {"cache": True, "_nrt": False}

# A part of a run kernel split off for readability (a step's Newton iteration, its error
# estimate, its output on the grid): inlined by numba (IR inlining: the same operations in
# the same order) into the kernel's step loop, itself ``LEAF`` (``_steps`` in
# kernels/sdirk.py and kernels/bdf.py; the work arrays come from the caller). The parts take
# their arrays in tuples: a call passes each array as seven or more words, and a loop with
# the runtime updates the reference count of every array it unpacks. Called from a loop
# with the runtime, a Table 2 run by BDF took 0.77 ms against 0.53 ms so (this machine).
PART = {**LEAF, "inline": "always"}
