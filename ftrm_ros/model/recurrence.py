"""The axially loaded arm's step recurrence, compiled (numba): the loop that ``axial_stream``
runs once a step.

Each step of an axially loaded plane (or of the planes fused, ``AxialStreams``) is

    (top; bottom) = M (x_k, w_k),    x_{k+1} = top + κ_k · bottom

(``axial_stream``'s module docstring: M = [[P, R0], [Q, R1]]). The steps depend on each other,
so numpy can only run it as three calls a step, whose call overhead was most of the gantry's run
as fast as possible; compiled, a step costs a fraction of one such call (BENCHMARKS.md).

Every sum is taken in one fixed order (columns left to right, no reassociation, no fused
multiply–add: numba's defaults without ``fastmath``), so the bits depend neither on the block
length, nor on the alignment of the arrays, nor on the machine's BLAS kernel.
"""
from __future__ import annotations

import numpy as np

_kernel = None


def _loop(matrix, work, kick):  # pragma: no cover - run compiled; its bits are tested through ``recur``
    size = matrix.shape[0] // 2
    cols = matrix.shape[1]
    for k in range(kick.shape[0]):
        kappa = kick[k]
        for i in range(size):
            top = 0.0
            bottom = 0.0
            for j in range(cols):
                x = work[k, j]
                top += matrix[i, j] * x
                bottom += matrix[size + i, j] * x
            work[k + 1, i] = top + bottom * kappa


def _compile():
    """The compiled kernel (numba is imported, and the kernel compiled or loaded from its cache,
    on the first call: ~1 s once, so that a model without an axial load never pays it). Where
    numba finds no writable cache directory (neither beside this file nor in the user's cache),
    it is compiled without a cache."""
    global _kernel
    if _kernel is None:
        import numba
        try:
            kernel = numba.njit(cache=True, nogil=True)(_loop)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            kernel = numba.njit(cache=False, nogil=True)(_loop)
        _kernel = kernel
    return _kernel


def recur(matrix: np.ndarray, work: np.ndarray, kick: np.ndarray) -> None:
    """Run the recurrence over a block, in place.

    ``matrix`` (2s, c) C-contiguous float64: rows 0…s−1 give ``top``, rows s…2s−1 ``bottom``;
    ``work`` (N + 1, c) C-contiguous float64: row k holds (x_k, w_k) (x_k in its first s
    columns), and gets x_{k+1} in the first s columns of row k + 1 (its other columns, the
    inputs, are read only); ``kick`` (N,) float64: κ_k. Raises ValueError on shapes that do not
    fit (the compiled loop does not check its bounds).
    """
    rows, cols = matrix.shape
    if rows % 2 or work.ndim != 2 or work.shape[1] != cols or kick.ndim != 1 \
            or work.shape[0] < kick.shape[0] + 1 or cols < rows // 2:
        raise ValueError(f"recur: matrix {matrix.shape}, work {work.shape} and kick {kick.shape} do not fit "
                         "((2s, c), (N + 1, c), (N,) with c >= s)")
    _compile()(np.ascontiguousarray(matrix, dtype=np.float64), _c_float64(work, "work"),
               np.ascontiguousarray(kick, dtype=np.float64))


def _c_float64(array: np.ndarray, name: str) -> np.ndarray:
    """``array`` itself if C-contiguous float64 (it is written in place), else ValueError."""
    if array.dtype != np.float64 or not array.flags.c_contiguous:
        raise ValueError(f"recur: {name} must be a C-contiguous float64 array (written in place)")
    return array


def warm_up() -> None:
    """Compile (or load) the kernel now, e.g. before a real-time loop starts."""
    recur(np.zeros((2, 1)), np.zeros((2, 1)), np.zeros(1))
