"""The exact modal recurrence advanced block by block, with results that do not depend on the blocks.

A live simulation is cut into blocks by whatever happens at run time: one publish period in real
time, longer stretches as fast as possible, single steps while inputs arrive. Re-simulating a
recorded run must give the same bits whatever the cut, so every quantity here is computed by the
same floating-point operations for a step whatever block it falls in:

- the inputs of step k (s̈0_k held over the step and the harmonics' sin/cos of θ_jk = ε_j t_k + φ_j,
  t_k = k dt) are element-wise numpy operations on arrays of steps, and the input of each mode's
  complex coordinate, d_k = Σ_q w_q v_qk, is summed term by term in a fixed order (no BLAS product,
  whose blocking, and so rounding, depends on the array sizes);
- each under-damped mode (ζ < 0.9) then follows its exact first-order recurrence
  z_{k+1} = p z_k + d_k, p = e^{μ dt} (``ModalStepper.run``'s eigenbasis: z = (μ̄η − η̇)/(μ̄ − μ),
  η = 2 Re z, η̇ = 2 Re(μ z)), run one sample after the other by the compiled loop of
  ``recurrence.modal_recur`` (``scipy.signal.lfilter``'s operations, to the bit); the filter's
  final state is handed to the next block's call, so a run cut in two is the same computation as
  the run in one piece (the state is converted from (η, η̇) only at a reset);
- over-damped modes (ζ ≥ 0.9, where the eigenvectors merge) follow the real 2×2 map
  x_{k+1} = Φ x_k + f_k with Python floats, one step after the other.

The gains are ``ModalStepper``'s (one matrix exponential per mode and harmonic), so the result is
the exact solution of docs/model.md "Numerics that fit this model" to rounding, within ~1e-15 of
the peak of ``ModalStepper.step`` (which takes a BLAS matrix–vector product per step).
"""
from __future__ import annotations

import numpy as np

from .recurrence import modal_recur
from .stepper import ModalStepper, _complex_coordinate

#: Modes at or above this damping ratio take the real 2×2 map (as in ``ModalStepper.run``).
OVERDAMPED_ZETA = 0.9
#: Blocks of at most this many steps skip the numpy calls that build a block's inputs and run the
#: same arithmetic in Python floats (``ModalStream._advance_scalar``); the property test
#: ``test_streaming.py`` holds both to the same bits. With the compiled recurrence the numpy path
#: costs about as much from 2–4 steps on (BENCHMARKS.md, "Real-time ticks").
SHORT_BLOCK = 2


class ModalStream:
    """The modal state of one model, advanced over blocks of steps of ``stepper.dt``.

    ``state`` (num_modes, 2) is (η_n, η̇_n) after the last step. ``set_stepper`` takes new input
    gains (a live change of the harmonics) without touching the state; ``set_state`` starts from a
    new state (a reset).
    """

    def __init__(self, stepper: ModalStepper, state: np.ndarray):
        self.set_stepper(stepper)
        self.set_state(state)

    def set_stepper(self, stepper: ModalStepper) -> None:
        """Use the gains of ``stepper`` (same modes and dt as before, or a fresh state follows)."""
        self.stepper = stepper
        n = stepper.num_modes
        self._under = np.flatnonzero(stepper.zeta < OVERDAMPED_ZETA)
        self._over = np.flatnonzero(stepper.zeta >= OVERDAMPED_ZETA)
        self._mu, weights = stepper._eigenbasis(self._under)
        self._filters = [np.array([1.0, -p]) for p in np.exp(self._mu * stepper.dt)]
        # The input weights w (modes, q) and the poles as the arrays of ``recurrence.modal_recur``.
        self._kernel_args = (np.ascontiguousarray(weights.real), np.ascontiguousarray(weights.imag),
                             np.array([[a[1].real, a[1].imag] for a in self._filters]).reshape(-1, 2),
                             np.column_stack([self._mu.real, self._mu.imag]).reshape(-1, 2),
                             np.asarray(self._under, dtype=np.int64))
        gains = stepper._step_matrix[:, 2 * n:].reshape(n, 2, -1)  # G (n, 2, q)
        self._over_gain = gains[self._over]
        self._over_phi = stepper.transition[self._over]
        self._frequencies = stepper._frequencies
        self._phases = stepper._phases
        # The same numbers as Python floats, for ``_advance_scalar``.
        self._scalar = (self._frequencies.tolist(), self._phases.tolist(), weights.real.tolist(), weights.imag.tolist(),
                        [(float(a[1].real), float(a[1].imag)) for a in self._filters],
                        self._mu.real.tolist(), self._mu.imag.tolist(), self._under.tolist(),
                        [(phi.ravel().tolist(), gain.tolist()) for phi, gain in zip(self._over_phi, self._over_gain)],
                        self._over.tolist())

    def set_state(self, state: np.ndarray) -> None:
        self.state = np.array(state, dtype=float)
        z0 = _complex_coordinate(self._mu, self.state[self._under])
        # lfilter's state before a step: p z_k (transposed direct form II of y_k = x_k + p y_{k−1}).
        self._zf = [complex(-a[1] * z) for a, z in zip(self._filters, z0)]

    def _inputs(self, first_step: int, acc: np.ndarray) -> np.ndarray:
        """v (q, N): s̈0_k twice (held over the step) and (sin θ_jk, cos θ_jk) for k = first_step …"""
        count = acc.size
        v = np.empty((2 + 2 * self._frequencies.size, count))
        v[0] = acc
        v[1] = acc
        if self._frequencies.size:
            t = np.arange(first_step, first_step + count, dtype=float) * self.stepper.dt
            theta = self._frequencies[:, None] * t[None, :] + self._phases[:, None]
            v[2::2] = np.sin(theta)  # contiguous in and out, as in ``_advance_scalar``
            v[3::2] = np.cos(theta)
        return v

    def advance(self, first_step: int, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Steps ``first_step`` … ``first_step + N − 1`` with s̈0 = ``acc`` (N,) held over each.

        Returns η and η̇ after each step, both (N, num_modes); ``state`` becomes the last row.
        """
        acc = np.ascontiguousarray(acc, dtype=float)
        count = acc.size
        if 0 < count <= SHORT_BLOCK:
            return self._advance_scalar(first_step, acc.tolist())
        n = self.stepper.num_modes
        eta = np.empty((count, n))
        eta_dot = np.empty((count, n))
        if count == 0:
            return eta, eta_dot
        v = self._inputs(first_step, acc)
        if self._under.size:
            w_real, w_imag, a1, mu, columns = self._kernel_args
            state = np.array([(z.real, z.imag) for z in self._zf])
            modal_recur(v, w_real, w_imag, a1, mu, state, columns, eta, eta_dot)
            self._zf = [complex(r, i) for r, i in state.tolist()]
        for row, i in enumerate(self._over):
            phi, gain = self._over_phi[row], self._over_gain[row]
            f0 = gain[0, 0] * v[0]
            f1 = gain[1, 0] * v[0]
            for q in range(1, v.shape[0]):
                f0 = f0 + gain[0, q] * v[q]
                f1 = f1 + gain[1, q] * v[q]
            x0, x1 = float(self.state[i, 0]), float(self.state[i, 1])
            p00, p01, p10, p11 = (float(x) for x in phi.ravel())
            for k, (a, b) in enumerate(zip(f0.tolist(), f1.tolist())):
                x0, x1 = p00 * x0 + p01 * x1 + a, p10 * x0 + p11 * x1 + b
                eta[k, i], eta_dot[k, i] = x0, x1
        self.state[:, 0] = eta[-1]
        self.state[:, 1] = eta_dot[-1]
        return eta, eta_dot

    def _advance_scalar(self, first_step: int, acc: list[float]) -> tuple[np.ndarray, np.ndarray]:
        """``advance`` for a short block with the same operations on Python floats.

        Element-wise numpy arithmetic on float64 is IEEE arithmetic, operation for operation, so
        the inputs, their weighted sums (same order of terms) and the outputs come out the same;
        sin/cos are numpy's on the same θ; the complex recurrence is ``lfilter``'s transposed
        direct form II for [1] / [1, a1]: y = x + s, then s = 0·x − a1·y, the complex product as
        (ar br − ai bi, ar bi + ai br) with its zero terms (checked to the byte, signed zeros and
        subnormals included, for every pole with a non-zero imaginary part, which every
        under-damped pole has: lfilter normalises a by a0 = 1, which can only flip the sign of
        an imaginary zero), which ``recurrence.modal_recur`` runs compiled. It skips the numpy
        calls of a block's inputs; ``test_streaming.py`` holds both paths to the same bits.
        """
        freqs, phases, w_real, w_imag, filters, mu_r, mu_i, under, over, over_index = self._scalar
        dt, n, count = self.stepper.dt, self.stepper.num_modes, len(acc)
        thetas = [f * (float(first_step + k) * dt) + ph for k in range(count) for f, ph in zip(freqs, phases)]
        sines = np.sin(thetas).tolist() if thetas else []
        cosines = np.cos(thetas).tolist() if thetas else []
        h = len(freqs)
        inputs = []
        for k in range(count):
            v = [acc[k], acc[k]]
            for j in range(h):
                v.append(sines[k * h + j])
                v.append(cosines[k * h + j])
            inputs.append(v)
        eta = np.empty((count, n))
        eta_dot = np.empty((count, n))
        for row, i in enumerate(under):
            wr, wi = w_real[row], w_imag[row]
            a1r, a1i = filters[row]
            s = self._zf[row]
            sr, si = s.real, s.imag
            mr, mi = mu_r[row], mu_i[row]
            for k, v in enumerate(inputs):
                xr, xi = wr[0] * v[0], wi[0] * v[0]
                for q in range(1, len(v)):
                    xr, xi = xr + wr[q] * v[q], xi + wi[q] * v[q]
                # y = b0·x + s and s = b1·x − a1·y with b = (1, 0): lfilter's complex products,
                # zero terms included, so that even the signs of zeros come out the same.
                yr, yi = (1.0 * xr - 0.0 * xi) + sr, (1.0 * xi + 0.0 * xr) + si
                eta[k, i] = 2.0 * yr
                eta_dot[k, i] = 2.0 * (mr * yr - mi * yi)
                sr, si = (0.0 * xr - 0.0 * xi) - (a1r * yr - a1i * yi), (0.0 * xi + 0.0 * xr) - (a1r * yi + a1i * yr)
            self._zf[row] = complex(sr, si)
        for (phi, gain), i in zip(over, over_index):
            p00, p01, p10, p11 = phi
            x0, x1 = float(self.state[i, 0]), float(self.state[i, 1])
            for k, v in enumerate(inputs):
                f0, f1 = gain[0][0] * v[0], gain[1][0] * v[0]
                for q in range(1, len(v)):
                    f0, f1 = f0 + gain[0][q] * v[q], f1 + gain[1][q] * v[q]
                x0, x1 = p00 * x0 + p01 * x1 + f0, p10 * x0 + p11 * x1 + f1
                eta[k, i], eta_dot[k, i] = x0, x1
        self.state[:, 0] = eta[-1]
        self.state[:, 1] = eta_dot[-1]
        return eta, eta_dot
