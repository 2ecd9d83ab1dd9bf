"""How the core's compiled loops are compiled: numba, in nopython mode, cached on disk.

A kernel is compiled the first time it is called with new argument types and the machine code is kept in
the module's __pycache__ (or numba's user cache when that is read-only), so a later process loads it in
milliseconds instead of compiling (an agent does that in its warm-up, before it announces itself). No
compiler is needed: numba brings LLVM in its wheel. Arithmetic is plain IEEE double (no fastmath: no
reassociation, no fused multiply-add), and division follows numpy (inf, not an exception), so a kernel that
does a formula's operations in numpy's order gets numpy's bits.
"""

from __future__ import annotations

import numba
import numpy as np

jit = numba.njit(cache=True, error_model="numpy")
inline = numba.njit(inline="always", error_model="numpy")  # a helper of kernels, compiled into each caller


def floats(a) -> np.ndarray:
    """A kernel's array argument: C-contiguous float64 (one compiled version, no copy when it already is)."""
    return np.ascontiguousarray(a, dtype=np.float64)


@jit
def matmul(a, b):
    """a @ b for 2-D arrays, by the BLAS call numpy's matmul makes, so with numpy's bits: a matrix-vector
    product for a single row, else a matrix product. Pass a transpose made outside the kernel (`m.T` of a
    C array is F-ordered there; inside, numba copies a read-only one, and BLAS then sums in another order)."""
    if a.shape[0] == 1:
        return np.dot(a[0], b).reshape((1, b.shape[1]))
    return np.dot(a, b)


@inline
def matvec(a, x):
    """a @ x for a 2-D a and a vector x, with numpy's bits: numpy's matmul takes a single row's dot product by
    its own loop (a sum from 0, in order) and more rows to BLAS's gemv (which fuses multiply-adds), here by
    the same call."""
    if a.shape[0] == 1:
        s = 0.0
        for k in range(a.shape[1]):
            s += a[0, k] * x[k]
        return np.full(1, s)
    return np.dot(np.ascontiguousarray(a), np.ascontiguousarray(x))
