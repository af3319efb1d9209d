"""One bending plane under a time-varying axial load, advanced block by block (docs/axial.md Eq. A3).

The live engine's stepper for the axially loaded arm. Per bending plane the tip contributions η
obey (docs/axial.md Eq. A3, a_ax > 0 tension)

    η̈ + 2ζωη̇ + (ω² + a_ax(t) Ĝ) η = −p (u_k + s̈_h(t)),    a_ax(t) = a_s + δ(t),

with u_k the transverse stage acceleration held over step k (zero-order hold), s̈_h(t) =
Σ_j −γ_j ε_j² sin(ε_j t + φ_j) the transverse harmonics (stepper.py's (γ, ε, φ) convention), a_s
the constant ``static_axial`` and δ(t) the time-varying rest of the axial acceleration, of which a
step only needs κ_k = ∫_{t_k}^{t_{k+1}} δ dt [m/s] (the ``kick``).

**Method: Strang drift–kick–drift, exact for the time-invariant part.** With the augmented state
z = (y, w), y = (η, η̇/ω) balanced as in floquet.py and w = (u, sin θ_j, cos θ_j, …) the
exosystem of the inputs (u̇ = 0, θ̇_j = ε_j), the time-invariant system ż = Ã z (a_s in Ã, the
inputs taken exactly as ``parametric._augmented`` does, but with a zero-order hold of u instead
of its first-order hold) has the exact half-step map e^{Ã dt/2} = [[H, F], [0, E]] (``expm``).
A step is

    drift dt/2 (exact),   kick y ← (I + κ_k B) y,   drift dt/2 (exact),

where B y = (0, −Ĝη/ω) is δ's part of the system matrix: B² = 0, so the kick is the exact flow
of the δ term alone over the step, carrying its integral κ_k. Composed once (in x = (η, η̇)):

    x_{k+1} = P x_k + R0 w_k + κ_k (Q x_k + R1 w_k),    P = H², R0 = HF + FE, Q = HBH, R1 = HBF,

i.e. one matrix–vector product [[P, R0], [Q, R1]] (x_k, w_k) of fixed size and one axpy a step.
With κ ≡ 0 the step is e^{Ã dt} to rounding: a constant axial load (hanging arm, a_s = +g), the
harmonics and a piecewise-constant u are taken exactly for every ω dt (the drifts are exact, so
the width plane with ω₅ dt ≈ 24 stays stable, unlike any explicit scheme). The δ part is
second-order accurate (a symmetric splitting whose kick is δ's exact integral): it misses the
Magnus commutator term ∝ ∫(t − t_mid) δ dt · [A, B], which a kick of δ's integral alone cannot
carry. Measured for the paper beam, 5 modes (``test/unit/test_axial_stream.py``):

- a_s = 0, κ ≡ 0: agrees with ``ModalStepper.run`` (random held u, two harmonics) and
  ``simulate`` to ≤ 1.6e-13 of the peak, damped or not (a different, exact computation);
- a_s = +9.81 with the axial ripple γ = 3 mm at ε = 2Ω₁ (a1 = γε² ≈ 3.2 m/s², inside the
  principal tongue, so errors grow with the solution) plus a transverse 0.5 m/s², 5 s, dt = 1 ms:
  max error of η 1.6e-5 of its peak (η̇: 2.9e-5) against ``simulate_parametric``'s sub-stepped
  fourth-order Magnus; 4.0e-6 at dt = 0.5 ms (second order); γ = 1 mm: 4.3e-6; γ = 3 mm off
  the tongue (ε = 25 rad/s): 9.1e-7. That is above the 1e-5 first targeted; the test bounds it
  at the measured value × 2 (3.2e-5), and the error falls as dt²;
- the growth rate of that ripple over 40 s is floquet's exponent μ to 4.6e-5 relative when
  started on the growing Floquet solution (the splitting moves the tongue by O((Ω dt)²)); the
  test's fit from a first-mode start over 10–40 s: 2.7e-4 (γ = 1 mm), 5.4e-5 (3 mm);
- the width plane (ω₅ dt ≈ 24) under the same ripple, 0.5 s: 8.5e-7 of the peak against Magnus.

**Block independence to the bit.** A run cut into any blocks gives the same bits as in one block:
the inputs of step k are element-wise numpy operations (θ_jk = ε_j·(k·dt) + φ_j on the float k,
then numpy's sin/cos, which are the same function of each element whatever the array length),
and every step is the same compiled loop (``recurrence.recur``: each sum in one fixed order, no
fused multiply–add), so its bits depend neither on N nor on the machine's BLAS. No call whose
size depends on the block length N touches the recurrence.

Cost: the recurrence is compiled (numba) because, as three numpy calls a step, its call overhead
was most of an axially loaded run as fast as possible; figures in BENCHMARKS.md.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from .axial import AxialModel
from .errors import ParameterError, check_real
from .recurrence import recur, warm_up

Harmonic = tuple[float, float, float]  # (γ [m], ε [rad/s], φ [rad]): stage displacement γ sin(εt + φ)

#: Blocks of up to this many steps reuse one work array kept by the stream (no allocation a call).
KEPT_WORK_ROWS = 4096


def _check_harmonics(harmonics) -> tuple[Harmonic, ...]:
    try:
        items = tuple(tuple(h) for h in harmonics)
    except TypeError:
        raise ParameterError("harmonics", harmonics, "must be a sequence of (amplitude, frequency, phase)") from None
    out = []
    for j, h in enumerate(items):
        if len(h) != 3:
            raise ParameterError(f"harmonics[{j}]", h, "must be an (amplitude [m], frequency [rad/s], phase [rad])")
        out.append((check_real(f"harmonics[{j}].amplitude", h[0], low=-1e3, high=1e3, unit="m"),
                    check_real(f"harmonics[{j}].frequency", h[1], low=0.0, high=1e7, unit="rad/s"),
                    check_real(f"harmonics[{j}].phase", h[2], low=-1e6, high=1e6, unit="rad")))
    return tuple(out)


def _check_series(name: str, value, count: int | None = None) -> np.ndarray:
    """``value`` as a 1-D float64 array (of ``count`` values), all finite; else ParameterError naming it."""
    try:
        array = value if type(value) is np.ndarray and value.dtype == np.float64 else np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "must be a 1-D array of finite numbers") from None
    if array.ndim != 1 or (count is not None and array.size != count):
        want = "a 1-D array" + ("" if count is None else f" of {count} values (one per step)")
        raise ParameterError(name, f"shape {array.shape}", f"must be {want}")
    # Short blocks (the live engine's usual case) skip numpy's per-call overhead.
    finite = all(map(math.isfinite, array.tolist())) if array.size <= 64 else bool(np.isfinite(array).all())
    if not finite:
        raise ParameterError(name, "non-finite values", "must be finite")
    return array


def equilibrium(axial: AxialModel, static_axial: float, acc: float) -> np.ndarray:
    """The static state under a constant a_ax = ``static_axial`` and stage acceleration ``acc``.

    (diag ω² + a Ĝ) η = −p·acc, η̇ = 0 (docs/axial.md Eq. A3 at rest), returned as (num_modes, 2).
    Raises ParameterError when a is at or beyond the buckling load (no static equilibrium).
    """
    a = check_real("static_axial", static_axial, low=-1e6, high=1e6, unit="m/s^2")
    acc = check_real("acc", acc, low=-1e6, high=1e6, unit="m/s^2")
    if axial.frequency_squared(a)[0] <= 0.0:
        raise ParameterError("static_axial", a, f"must be > {-axial.buckling_acceleration():.6g} m/s^2 "
                             "(the buckling load) for a static equilibrium")
    modal = axial.modal
    stiffness = np.diag(modal.omega**2) + a * axial.geometric_tip
    state = np.zeros((axial.num_modes, 2))
    state[:, 0] = np.linalg.solve(stiffness, -modal.tip_participation * acc)
    return state


class AxialStream:
    """The state of one bending plane, advanced over blocks of steps of ``dt`` (module docstring).

    ``state`` (num_modes, 2) is (η_n, η̇_n) [m, m/s] after the last step. ``set_harmonics`` takes
    new transverse harmonics (a live change) without touching the state; ``set_state`` starts
    from a new state. ``static_axial`` a_s [m/s²] is part of the exact drift; any finite value is
    taken (past buckling the exact drift grows, as the linear arm does).
    """

    equilibrium = staticmethod(equilibrium)

    def __init__(self, axial: AxialModel, dt: float, static_axial: float,
                 harmonics: tuple[Harmonic, ...] = (), state: np.ndarray | None = None):
        if not isinstance(axial, AxialModel):
            raise ParameterError("axial", axial, "must be an AxialModel (axial.build_axial_model)")
        self.axial = axial
        self.dt = check_real("dt", dt, low=1e-7, high=0.1, unit="s")
        self.static_axial = check_real("static_axial", static_axial, low=-1e6, high=1e6, unit="m/s^2")
        n = axial.num_modes
        warm_up()  # compiled here at the latest (the engine does it earlier, off the physics thread: Engine._build)
        self._x = np.zeros(2 * n)  # (η, η̇)
        self._work = None  # kept (rows, 2n + w) work array of ``advance``, made by ``set_harmonics``
        self.set_harmonics(harmonics)
        if state is not None:
            self.set_state(state)

    @property
    def num_modes(self) -> int:
        return self.axial.num_modes

    @property
    def state(self) -> np.ndarray:
        """(η_n, η̇_n) after the last step, (num_modes, 2) [m, m/s] (a copy)."""
        n = self.num_modes
        return np.stack([self._x[:n], self._x[n:]], axis=1)

    def set_state(self, state) -> None:
        """Start from ``state`` (num_modes, 2) = (η_n, η̇_n) [m, m/s] (a reset); the gains are kept."""
        try:
            state = np.asarray(state, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError("state", state, "must be a (num_modes, 2) array of finite numbers") from None
        n = self.num_modes
        if state.shape != (n, 2):
            raise ParameterError("state", f"shape {state.shape}", f"must have shape ({n}, 2): (η_n, η̇_n)")
        if not np.all(np.isfinite(state)):
            raise ParameterError("state", "non-finite values", "must be finite")
        self._x[:n] = state[:, 0]
        self._x[n:] = state[:, 1]

    def set_harmonics(self, harmonics) -> None:
        """Use the transverse harmonics (γ_j, ε_j, φ_j) from the next step on; the state is kept."""
        self.harmonics = _check_harmonics(harmonics)
        self._frequencies = np.array([h[1] for h in self.harmonics])
        self._phases = np.array([h[2] for h in self.harmonics])
        self._matrix = self._step_matrix()
        self._work = np.empty((2, self._matrix.shape[1]))

    def _step_matrix(self) -> np.ndarray:
        """[[P, R0], [Q, R1]] (4n, 2n + w) in x = (η, η̇) (module docstring)."""
        axial, n, jn = self.axial, self.num_modes, len(self.harmonics)
        om, zeta, p = axial.modal.omega, axial.modal.zeta, axial.modal.tip_participation
        g_hat = axial.geometric_tip
        m, w = 2 * n, 1 + 2 * jn
        big = np.zeros((m + w, m + w))
        big[:n, n:m] = np.diag(om)
        big[n:m, :n] = -np.diag(om) - self.static_axial * g_hat / om[:, None]
        big[n:m, n:m] = -np.diag(2.0 * zeta * om)
        big[n:m, m] = -p / om                              # −p u, balanced
        for j, (gamma, eps, _phase) in enumerate(self.harmonics):
            c = m + 1 + 2 * j
            big[n:m, c] = p * gamma * eps**2 / om          # −p s̈_j = p γ ε² sin θ_j
            big[c, c + 1], big[c + 1, c] = eps, -eps       # d/dt (sin θ, cos θ) = ε (cos θ, −sin θ)
        half = expm(0.5 * self.dt * big)
        h, f, e = half[:m, :m], half[:m, m:], half[m:, m:]
        b = np.zeros((m, m))
        b[n:, :n] = -g_hat / om[:, None]
        hb = h @ b
        scale = np.concatenate([np.ones(n), om])          # x = S y, S = diag(1, ω)
        blocks = [h @ h, h @ f + f @ e, hb @ h, hb @ f]
        for i in (0, 2):
            blocks[i] = blocks[i] * (scale[:, None] / scale[None, :])
        for i in (1, 3):
            blocks[i] = blocks[i] * scale[:, None]
        matrix = np.empty((2 * m, m + w))
        matrix[:m, :m], matrix[:m, m:], matrix[m:, :m], matrix[m:, m:] = blocks
        return matrix

    def _inputs(self, first_step: int, acc: np.ndarray, out: np.ndarray) -> None:
        """w_k = (u_k, sin θ_jk, cos θ_jk, …) of steps first_step … into ``out`` (N, w)."""
        out[:, 0] = acc
        if self._frequencies.size:
            t = np.arange(first_step, first_step + acc.size, dtype=float) * self.dt
            theta = self._frequencies[None, :] * t[:, None] + self._phases[None, :]  # (N, J), contiguous
            out[:, 1::2] = np.sin(theta)
            out[:, 2::2] = np.cos(theta)

    def advance(self, first_step: int, acc: np.ndarray, kick: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Steps ``first_step`` … ``first_step + N − 1`` (t_k = k·dt).

        ``acc`` (N,) is u_k [m/s²], held over step k; ``kick`` (N,) is κ_k = ∫_{t_k}^{t_{k+1}}
        (a_ax − static_axial) dt [m/s]. Returns η and η̇ after each step, both (N, num_modes);
        ``state`` becomes the last row.
        """
        if isinstance(first_step, bool) or not isinstance(first_step, (int, np.integer)) or first_step < 0:
            raise ParameterError("first_step", first_step, "must be an integer >= 0 (the index of the first step)")
        acc = _check_series("acc", acc)
        kick = _check_series("kick", kick, acc.size)
        n, count = self.num_modes, acc.size
        m = 2 * n
        if count == 0:
            return np.empty((0, n)), np.empty((0, n))
        matrix = self._matrix
        work = self._work  # row k: (x_k, w_k)
        if work.shape[0] < count + 1:
            work = np.empty((count + 1, matrix.shape[1]))
            if count + 1 <= KEPT_WORK_ROWS:
                self._work = work
        work = work[:count + 1]
        self._inputs(int(first_step), acc, work[:count, m:])
        work[0, :m] = self._x
        recur(matrix, work, kick)
        self._x[:] = work[count, :m]
        return work[1:, :n].copy(), work[1:, n:m].copy()


class AxialStreams:
    """Several ``AxialStream`` (the bending planes of one arm, under the same axial load) advanced
    together: one block-diagonal matrix–vector product a step instead of one per plane. Each
    plane keeps its own stream: its state, harmonics and gains; this class only fuses their step.
    The result is block-independent as ``AxialStream.advance`` is (one fixed-size product a step)
    and the same numbers as the planes stepped one by one: the fused product's extra terms are
    exact zeros, added in order."""

    def __init__(self, streams: list[AxialStream]):
        self.streams = list(streams)
        self._sources: list = []
        self._build()

    def _build(self) -> None:
        sizes = [(2 * s.num_modes, s._matrix.shape[1] - 2 * s.num_modes) for s in self.streams]
        xs, ws = sum(m for m, _ in sizes), sum(w for _, w in sizes)
        matrix = np.zeros((2 * xs, xs + ws))
        xo, wo = 0, xs
        for s, (m, w) in zip(self.streams, sizes):
            top, bottom = s._matrix[:m], s._matrix[m:]
            matrix[xo:xo + m, xo:xo + m], matrix[xo:xo + m, wo:wo + w] = top[:, :m], top[:, m:]
            matrix[xs + xo:xs + xo + m, xo:xo + m], matrix[xs + xo:xs + xo + m, wo:wo + w] = bottom[:, :m], bottom[:, m:]
            xo, wo = xo + m, wo + w
        self._matrix, self._sizes, self._xs = matrix, sizes, xs
        self._sources = [s._matrix for s in self.streams]
        self._work = np.empty((2, matrix.shape[1]))  # rows (x_k, w_k), kept for blocks up to KEPT_WORK_ROWS

    def advance(self, first_step: int, accs: list, kick: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """``AxialStream.advance`` of every plane at once: ``accs`` one u series per plane, one
        ``kick`` series for all; returns each plane's (η, η̇)."""
        if any(a is not b for a, b in zip(self._sources, (s._matrix for s in self.streams))):
            self._build()  # a plane's harmonics changed (set_harmonics)
        if isinstance(first_step, bool) or not isinstance(first_step, (int, np.integer)) or first_step < 0:
            raise ParameterError("first_step", first_step, "must be an integer >= 0 (the index of the first step)")
        kick = _check_series("kick", kick)
        count, xs = kick.size, self._xs
        accs = [_check_series("acc", a, count) for a in accs]
        if count == 0:
            return [(np.empty((0, s.num_modes)), np.empty((0, s.num_modes))) for s in self.streams]
        if self._work.shape[0] < count + 1:
            work = np.empty((count + 1, self._matrix.shape[1]))
            if count + 1 <= KEPT_WORK_ROWS:
                self._work = work
        work = self._work[:count + 1] if self._work.shape[0] >= count + 1 else work[:count + 1]
        xo, wo = 0, xs
        for s, acc, (m, w) in zip(self.streams, accs, self._sizes):
            s._inputs(int(first_step), acc, work[:count, wo:wo + w])
            work[0, xo:xo + m] = s._x
            xo, wo = xo + m, wo + w
        recur(self._matrix, work, kick)
        out, xo = [], 0
        for s, (m, _) in zip(self.streams, self._sizes):
            n = s.num_modes
            s._x[:] = work[count, xo:xo + m]
            out.append((work[1:, xo:xo + n].copy(), work[1:, xo + n:xo + m].copy()))
            xo += m
        return out
