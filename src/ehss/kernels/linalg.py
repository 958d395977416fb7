"""Small dense linear algebra for the implicit methods (n <= 11): LU, solve, explicit
inverse and its product, error norm.

Every function takes an optional ``dim``, the state size as a compile-time constant
(:func:`size_tag`): ``None`` (the default) reads the size from the arrays; a tuple of
``n`` Nones makes ``n`` part of the argument types, so numba compiles a specialisation in
which every loop bound is a constant and LLVM unrolls the loops (a 7 x 7 solve 0.6-0.7x, an
LU 0.6x; the same operations in the same order, so bit for bit the same results). The
arrays must then have that size: the kernels check ``len(dim)`` against their state once.
"""

from __future__ import annotations

import math

import numba as nb

from .._jit import LEAF

# State sizes the integrators are compiled for with the size a constant (``size_tag``): 3
# plant states + 4 estimates (the adaptive and the fixed-gain backstepping laws: Table 2's
# and every adaptive tuning run). Each size costs a compilation of the SDIRK, BDF and batch
# kernels, 42-45 s on a 2-core machine, at install and in every fresh CI run; ARC's 6 and
# the PID's 5 as well would run their rows in 0.70x the time and take the test suite from
# 267 to 381 s (docs/numerics.md). Other sizes run the generic code.
SPECIALISED_SIZES = (7,)

# ``inline="always"`` (numba's IR inlining into every caller) on the helpers that run once
# per Newton iteration and are a loop or two over the state: ``_apply`` and ``_norm`` here,
# ``_hold_residual``, ``_zero_held`` and ``_box_correction`` in kernels/common.py. A call
# passes each array as seven words; these helpers' arithmetic is about as long. Together
# 0.937x at the Table 2 optimum and 0.944x over the benchmark's 50 candidates, bit for bit
# the same; a fresh compilation ~9 % longer. Inlined as well and measured slower (more
# code in kernels that are already large): ``_solve`` (1.04x), the projection of the
# estimates (1.02x), the closed loop at the Newton iterations and the Jacobian (1.14x)
# (docs/numerics.md).


def size_tag(n: int):
    """The ``dim`` argument of the kernels for a state of size ``n``: ``(None,) * n`` for a
    specialised size, else ``None`` (the generic code)."""
    return (None,) * n if n in SPECIALISED_SIZES else None


@nb.njit(inline="always")
def _size(dim, a):
    """The state size: ``len(dim)`` (a constant) for a specialised ``dim``, else ``a``'s
    first dimension."""
    return a.shape[0] if dim is None else len(dim)


@nb.njit(**LEAF)
def _lu(a, piv, dim=None):
    """In-place LU with partial pivoting of a small dense matrix; False if singular.

    The diagonal keeps the *reciprocals* of U's pivots (computed here anyway): the back
    substitution of :func:`_solve` then multiplies where it would divide, which takes the
    divisions, one per row and each waiting for the last, off its chain of dependent
    operations. :func:`_inverse` multiplied by the same reciprocals already.
    """
    n = _size(dim, a)
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                p = i
        if big == 0.0 or not math.isfinite(big):
            return False
        piv[k] = p
        if p != k:
            for j in range(n):
                tmp = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = tmp
        inv = 1.0 / a[k, k]
        a[k, k] = inv
        for i in range(k + 1, n):
            a[i, k] *= inv
            f = a[i, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= f * a[k, j]
    return True


@nb.njit(**LEAF)
def _solve(a, piv, b, dim=None):
    """Solve in place with the factors of :func:`_lu` (reciprocal pivots on the diagonal)."""
    n = _size(dim, a)
    for k in range(n):
        p = piv[k]
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
    for i in range(n):
        s = b[i]
        for j in range(i):
            s -= a[i, j] * b[j]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= a[i, j] * b[j]
        b[i] = s * a[i, i]


@nb.njit(**LEAF)
def _inverse(a, piv, w, dim=None):
    """Write into ``w`` the inverse of the matrix whose factors :func:`_lu` left in ``a``.

    Column-oriented over all n right-hand sides at once, so that the n columns are
    independent chains of operations. Worth it where one factorisation serves many
    solves (the stage Newton iterations of a step): a product with ``w``
    (:func:`_apply`) costs a third of :func:`_solve` on this machine, whose
    substitutions are chains of dependent operations.
    """
    n = _size(dim, a)
    for i in range(n):
        for j in range(n):
            w[i, j] = 0.0
        w[i, i] = 1.0
    for k in range(n):
        p = piv[k]
        if p != k:
            for j in range(n):
                tmp = w[k, j]
                w[k, j] = w[p, j]
                w[p, j] = tmp
    for k in range(n):  # L (unit lower triangular)
        for i in range(k + 1, n):
            f = a[i, k]
            if f != 0.0:
                for j in range(n):
                    w[i, j] -= f * w[k, j]
    for k in range(n - 1, -1, -1):  # U
        d = a[k, k]  # 1 / U_kk, as _lu left it
        for j in range(n):
            w[k, j] *= d
        for i in range(k):
            f = a[i, k]
            if f != 0.0:
                for j in range(n):
                    w[i, j] -= f * w[k, j]


@nb.njit(**LEAF, inline="always")
def _apply(w, b, tmp, dim=None):
    """b <- w b in place (``tmp``: scratch of b's length)."""
    n = _size(dim, b)
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += w[i, j] * b[j]
        tmp[i] = s
    for i in range(n):
        b[i] = tmp[i]


@nb.njit(**LEAF, inline="always")
def _norm(v, y, atol, rtol, dim=None):
    n = _size(dim, v)
    s = 0.0
    for i in range(n):
        s += (v[i] / (atol[i] + rtol * abs(y[i]))) ** 2
    return math.sqrt(s / n)
