"""The step recurrences that no numpy call can run in one go, compiled (numba): the axially loaded
arm's (``recur``, the loop that ``axial_stream`` runs once a step) and the modes' first-order
complex recurrence (``modal_recur``, ``streaming.ModalStream``'s).

Each step of an axially loaded plane (or of the planes fused, ``AxialStreams``) is

    (top; bottom) = M (x_k, w_k),    x_{k+1} = top + κ_k · bottom

(``axial_stream``'s module docstring: M = [[P, R0], [Q, R1]]). The steps depend on each other,
so numpy can only run it as three calls a step, whose call overhead was most of the gantry's run
as fast as possible; compiled, a step costs a fraction of one such call (BENCHMARKS.md).

Every sum is taken in one fixed order (columns left to right, no reassociation, no fused
multiply–add: numba's defaults without ``fastmath``), so the bits depend neither on the block
length, nor on the alignment of the arrays, nor on the machine's BLAS kernel.

Each under-damped mode of ``ModalStream`` follows z_{k+1} = p z_k + d_k, d_k = Σ_q w_q v_qk
(``streaming``'s module docstring). ``scipy.signal.lfilter`` ran it before, one call a mode: ~25
µs of call overhead each, most of a short block's cost. ``modal_recur`` runs the same operations as
``lfilter``'s transposed direct form II for [1] / [1, −p] (y = x + s, then s = 0·x − a1·y, the
complex products written out with their zero terms, as ``ModalStream._advance_scalar`` documents),
so its bits are ``lfilter``'s for every input that is not a NaN (signed zeros, subnormals and
infinities included; ``test_recurrence.py`` holds them to the byte). Where two NaNs meet, the sign
and payload of the result may differ (x86 keeps one operand's, and the compiler may commute an
addition): a run has diverged by then.
"""
from __future__ import annotations

import numpy as np

_kernels: dict = {}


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


def _modal_loop(v, w_real, w_imag, a1, mu, state, columns, eta, eta_dot):  # pragma: no cover - run compiled
    inputs = v.shape[0]
    for row in range(columns.shape[0]):
        col = columns[row]
        sr = state[row, 0]
        si = state[row, 1]
        a1r = a1[row, 0]
        a1i = a1[row, 1]
        mr = mu[row, 0]
        mi = mu[row, 1]
        for k in range(v.shape[1]):
            xr = w_real[row, 0] * v[0, k]
            xi = w_imag[row, 0] * v[0, k]
            for q in range(1, inputs):
                xr = xr + w_real[row, q] * v[q, k]
                xi = xi + w_imag[row, q] * v[q, k]
            yr = (1.0 * xr - 0.0 * xi) + sr
            yi = (1.0 * xi + 0.0 * xr) + si
            eta[k, col] = 2.0 * yr
            eta_dot[k, col] = 2.0 * (mr * yr - mi * yi)
            sr, si = (0.0 * xr - 0.0 * xi) - (a1r * yr - a1i * yi), (0.0 * xi + 0.0 * xr) - (a1r * yi + a1i * yr)
        state[row, 0] = sr
        state[row, 1] = si


def _compile(loop=_loop):
    """The compiled kernel of ``loop`` (numba is imported, and the kernel compiled or loaded from
    its cache, on the first call: ~1 s once). Where numba finds no writable cache directory
    (neither beside this file nor in the user's cache), it is compiled without a cache."""
    kernel = _kernels.get(loop.__name__)
    if kernel is None:
        import numba
        try:
            kernel = numba.njit(cache=True, nogil=True)(loop)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            kernel = numba.njit(cache=False, nogil=True)(loop)
        _kernels[loop.__name__] = kernel
    return kernel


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
    _compile(_loop)(np.ascontiguousarray(matrix, dtype=np.float64), _c_float64(work, "work"),
               np.ascontiguousarray(kick, dtype=np.float64))


def _c_float64(array: np.ndarray, name: str) -> np.ndarray:
    """``array`` itself if C-contiguous float64 (it is written in place), else ValueError."""
    if array.dtype != np.float64 or not array.flags.c_contiguous:
        raise ValueError(f"recur/modal_recur: {name} must be a C-contiguous float64 array (written in place)")
    return array


def modal_recur(v: np.ndarray, w_real: np.ndarray, w_imag: np.ndarray, a1: np.ndarray, mu: np.ndarray,
                state: np.ndarray, columns: np.ndarray, eta: np.ndarray, eta_dot: np.ndarray) -> None:
    """Run the modes' complex recurrence over a block of N steps, in place.

    ``v`` (q, N): the inputs of each step; per mode (row r of ``w_real``, ``w_imag`` (m, q), ``a1``
    and ``mu`` (m, 2), real and imaginary parts): d = Σ_q w_q v_q in that order, y = d + s,
    η = 2 Re y and η̇ = 2 Re(μ y) into column ``columns[r]`` of ``eta`` and ``eta_dot`` (N, n),
    s ← −a1·y; ``state`` (m, 2) holds s before the block and after it. All float64 and
    C-contiguous (``eta``, ``eta_dot`` and ``state`` are written in place); raises ValueError on
    shapes that do not fit (the compiled loop does not check its bounds)."""
    m, q = w_real.shape
    count = v.shape[1] if v.ndim == 2 else -1
    if v.ndim != 2 or v.shape[0] != q or w_imag.shape != (m, q) or a1.shape != (m, 2) or mu.shape != (m, 2) \
            or state.shape != (m, 2) or columns.shape != (m,) or eta.ndim != 2 or eta.shape[0] != count \
            or eta_dot.shape != eta.shape or q < 1 or (m and (columns.min() < 0 or columns.max() >= eta.shape[1])):
        raise ValueError(f"modal_recur: v {v.shape}, weights {w_real.shape}/{w_imag.shape}, a1 {a1.shape}, mu {mu.shape}, "
                         f"state {state.shape}, columns {columns.shape}, eta {eta.shape}/{eta_dot.shape} do not fit")
    contiguous = [np.ascontiguousarray(x, dtype=np.float64) for x in (v, w_real, w_imag, a1, mu)]
    _compile(_modal_loop)(*contiguous, _c_float64(state, "state"), np.ascontiguousarray(columns, dtype=np.int64),
                          _c_float64(eta, "eta"), _c_float64(eta_dot, "eta_dot"))


def warm_up() -> None:
    """Compile (or load) the kernels now, e.g. before a real-time loop starts."""
    recur(np.zeros((2, 1)), np.zeros((2, 1)), np.zeros(1))
    modal_recur(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 2)), np.zeros((1, 2)),
                np.zeros((1, 2)), np.zeros(1, dtype=np.int64), np.zeros((1, 1)), np.zeros((1, 1)))
