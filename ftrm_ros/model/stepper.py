"""Exact discrete-time integration of the modal equations (docs/model.md "Numerics that fit").

Each mode's tip contribution η_n obeys the LTI equation η̈ + 2ζωη̇ + ω²η = −p s̈(t). With the
state x = (η, η̇) and the stage acceleration split as s̈ = s̈0 + Σ_j s̈_j (the profile plus the
harmonic disturbance terms s̈_j = −γ_j ε_j² sin(ε_j t + φ_j), Eq. 1), one step of length dt is

    x_{k+1} = Φ x_k + g0 s̈0_k + g1 s̈0_{k+1} + Σ_j H_j (sin θ_j,k, cos θ_j,k),   θ_j,k = ε_j t_k + φ_j.

Φ = e^{A dt}; (g0, g1) is the first-order hold of s̈0 (exact when s̈0 is linear over the step);
H_j is the exact response over the step to the harmonic, obtained by appending the harmonic's
own oscillator (θ̇ = ε) to the state and taking one matrix exponential. So the step is exact to
rounding for any piecewise-linear profile plus any set of harmonics, unconditionally stable for
every ω dt, and has no CFL-type limit (docs/model.md). All gains come from one ``expm`` per mode and
harmonic, computed once per (ω_n, ζ_n, p_n, ε_j, dt).

Two paths give the same numbers: ``ModalStepper.step`` (one step, the real-time node) and
``ModalStepper.run`` (a whole trajectory at once: a blocked scan of each mode's exact recurrence
in a few whole-array numpy/BLAS operations, see ``ModalStepper.run``).
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm
from scipy.linalg.lapack import ztbtrs

from .errors import ParameterError, check_real

Harmonic = tuple[float, float, float]  # (amplitude γ [m], frequency ε [rad/s], phase φ [rad])

#: A mode is filtered by the blocked scan when its decay over one block, ζω·dt·(B − 1), is at
#: most this (so the scaled prefix sums stay far inside the double range: e^40 ≈ 2e17); heavier
#: damped modes take the per-mode filter (``ModalStepper._run_complex``).
BLOCK_MAX_DECAY = 40.0
#: A long batch run is scanned in chunks of about this many (block × mode) columns, at most
#: ``SCAN_MAX_CHUNK_BLOCKS`` blocks: it bounds the work arrays and keeps them in cache (measured
#: best near 2 500–5 000: 100 000 steps of 20 modes took 166 ms in chunks of 1 024 blocks,
#: 37 ms in chunks of 128, against 60 ms for one ``lfilter`` per mode).
SCAN_CHUNK_COLUMNS = 4096
SCAN_MAX_CHUNK_BLOCKS = 1024


def _scaled_mode_matrix(omega: float, zeta: float) -> np.ndarray:
    """A in the balanced coordinates y = (η, η̇/ω): ω [[0, 1], [−1, −2ζ]].

    The raw matrix [[0, 1], [−ω², −2ζω]] is far from normal for large ω, and its exponential
    loses ~ω dt digits; in balanced coordinates ``expm`` keeps the undamped map a rotation to
    rounding, so |eig Φ| ≤ 1 holds for every ω dt. Φ = D e^{A_y dt} D⁻¹ with D = diag(1, ω).
    """
    return omega * np.array([[0.0, 1.0], [-1.0, -2.0 * zeta]])


def _scaled_transition(omega: float, zeta: float, dt: float) -> np.ndarray | None:
    """e^{A_y dt} in closed form for ζ < 1 (None otherwise).

    e^{A t} = e^{−ζωt} [cos ω_d t · I + sin ω_d t / ω_d · (A + ζω I)], ω_d = ω√(1−ζ²). For ζ = 0 it
    is a rotation whose determinant is 1 to rounding, so an undamped mode neither grows nor decays
    over any number of steps, however large ω dt is (``expm`` drifts by ~1e−12 at ω dt ~ 500).
    """
    if zeta >= 1.0:
        return None
    wd = omega * np.sqrt(1.0 - zeta * zeta)
    c, s = np.cos(wd * dt), np.sin(wd * dt)
    shifted = _scaled_mode_matrix(omega, zeta) + zeta * omega * np.eye(2)
    return np.exp(-zeta * omega * dt) * (c * np.eye(2) + (s / wd) * shifted)


def hold_gains(omega: np.ndarray, zeta: np.ndarray, participation: np.ndarray, dt: float):
    """Φ (n,2,2), g0 (n,2), g1 (n,2) of the first-order hold for every mode.

    From the exponential of the augmented matrix [[A, b, 0], [0, 0, 1/dt], [0, 0, 0]]·dt with
    b = (0, −p): its block (0:2, 2) is ∫e^{A(dt−τ)}b dτ and (0:2, 3) is ∫e^{A(dt−τ)}b τ/dt dτ.
    """
    n = omega.size
    transition = np.empty((n, 2, 2))
    g0 = np.empty((n, 2))
    g1 = np.empty((n, 2))
    for i in range(n):
        scale = np.array([1.0, omega[i]])  # D
        aug = np.zeros((4, 4))
        aug[:2, :2] = _scaled_mode_matrix(omega[i], zeta[i])
        aug[1, 2] = -participation[i] / omega[i]
        aug[2, 3] = 1.0 / dt
        e = expm(aug * dt)
        closed = _scaled_transition(omega[i], zeta[i], dt)
        transition[i] = scale[:, None] * (e[:2, :2] if closed is None else closed) / scale[None, :]
        g1[i] = scale * e[:2, 3]
        g0[i] = scale * (e[:2, 2] - e[:2, 3])
    return transition, g0, g1


def harmonic_gains(omega: np.ndarray, zeta: np.ndarray, participation: np.ndarray,
                   harmonics: tuple[Harmonic, ...], dt: float) -> np.ndarray:
    """H (n, J, 2, 2): the exact step response of each mode to each harmonic's (sin θ, cos θ).

    The harmonic's forcing on η is −p s̈_j = p γ ε² sin θ; the exosystem d = (sin θ, cos θ) obeys
    ḋ = [[0, ε], [−ε, 0]] d. Exponentiating the coupled 4×4 system over dt gives x_{k+1} = Φ x_k
    + H d_k exactly (also at ε = ω with ζ = 0, where the response grows linearly).
    """
    n, jn = omega.size, len(harmonics)
    gains = np.zeros((n, jn, 2, 2))
    for j, (amplitude, frequency, _phase) in enumerate(harmonics):
        if amplitude == 0.0 or frequency == 0.0:
            continue
        for i in range(n):
            scale = np.array([1.0, omega[i]])
            aug = np.zeros((4, 4))
            aug[:2, :2] = _scaled_mode_matrix(omega[i], zeta[i])
            aug[1, 2] = participation[i] * amplitude * frequency**2 / omega[i]
            aug[2, 3] = frequency
            aug[3, 2] = -frequency
            gains[i, j] = scale[:, None] * expm(aug * dt)[:2, 2:]
    return gains


def check_dt(dt: float, harmonics: tuple[Harmonic, ...] = ()) -> float:
    """dt must be positive, ≤ 0.1 s, and resolve every harmonic with at least 8 steps a period."""
    dt = check_real("sim.dt", dt, low=1e-7, high=0.1, unit="s")
    for amplitude, frequency, _ in harmonics:
        if amplitude > 0 and frequency * dt > 2.0 * np.pi / 8.0:
            raise ParameterError("sim.dt", dt, f"must be <= {2 * np.pi / (8 * frequency):.6g} s to resolve "
                                 f"the disturbance at {frequency:g} rad/s with 8 steps a period")
    return dt


class _Workspace:
    """A small thread-safe pool of the batch scan's work arrays, reused across runs.

    A 10 s, 5-mode run needs ~2 MB of temporaries; allocated fresh, glibc handed them back to the
    kernel on free (trim) and every run paid them again as page faults: 1.7 ms a run instead of
    0.81 ms (measured), more than the arithmetic.
    Arrays are taken out while in use (so concurrent runs never share one); at most ``max_bytes``
    are kept, the shapes returned least recently evicted first.
    """

    def __init__(self, max_bytes: int = 64 * 2**20):
        self._free: dict[tuple, list[np.ndarray]] = {}
        self._bytes = 0
        self._max_bytes = max_bytes
        self._lock = threading.Lock()

    def take(self, shape: tuple[int, ...], dtype=float) -> np.ndarray:
        key = (shape, np.dtype(dtype).str)
        with self._lock:
            stack = self._free.get(key)
            if stack:
                array = stack.pop()
                self._bytes -= array.nbytes
                return array
        return np.empty(shape, dtype=dtype)

    def give(self, *arrays: np.ndarray) -> None:
        with self._lock:
            for array in arrays:
                if array.nbytes > self._max_bytes:
                    continue
                key = (array.shape, array.dtype.str)
                stack = self._free.pop(key, [])  # re-inserted last: the dict runs least recent first
                stack.append(array)
                self._free[key] = stack
                self._bytes += array.nbytes
                while self._bytes > self._max_bytes:  # evict the least recently returned shapes
                    oldest = next(iter(self._free))
                    self._bytes -= sum(a.nbytes for a in self._free.pop(oldest))


_WORKSPACE = _Workspace()


def scan_block_length(steps: int) -> int:
    """Block length B of the batch scan for ``steps`` steps: about √(steps/25), within [4, 32].

    The scan costs ~B whole-array additions plus a chain of steps/B block starts; the optimum
    measured for 10⁴ steps and 5 modes is near B = 20 (``bench/bench_core.py``).
    """
    return int(min(32, max(4, round(math.sqrt(steps / 25.0)))))


def _complex_coordinate(mu: np.ndarray, state: np.ndarray) -> np.ndarray:
    """z = (μ̄η − η̇)/(μ̄ − μ) of the states (m, 2) (``ModalStepper.run``)."""
    mub = mu.conjugate()
    return (mub * state[:, 0] - state[:, 1]) / (mub - mu)


def _write_blocks(out: np.ndarray, modes: np.ndarray, values: np.ndarray, steps: int) -> None:
    """out[modes[r], 1 + bB + j] = values[j, r, b] for the first ``steps`` steps."""
    block = values.shape[0]
    full = steps // block
    tail = steps - full * block
    for row, i in enumerate(modes):
        out[i, 1:1 + full * block].reshape(full, block)[...] = values[:, row, :full].T
        if tail:
            out[i, 1 + full * block:1 + steps] = values[:tail, row, full]


@dataclass
class ModalStepper:
    """Exact stepper for all modes of one modal model, one dt and one set of harmonics.

    ``state`` has shape (num_modes, 2): (η_n, η̇_n) [m, m/s]. The time of the state is
    ``step_index * dt`` (kept as an integer so that long runs do not drift).
    """

    omega: np.ndarray
    zeta: np.ndarray
    participation: np.ndarray
    dt: float
    harmonics: tuple[Harmonic, ...] = ()

    def __post_init__(self):
        self.omega = np.asarray(self.omega, dtype=float)
        self.zeta = np.asarray(self.zeta, dtype=float)
        self.participation = np.asarray(self.participation, dtype=float)
        self.harmonics = tuple((float(a), float(f), float(p)) for a, f, p in self.harmonics)
        self.dt = check_dt(self.dt, self.harmonics)
        self.transition, self.g0, self.g1 = hold_gains(self.omega, self.zeta, self.participation, self.dt)
        self.harmonic_gain = harmonic_gains(self.omega, self.zeta, self.participation, self.harmonics, self.dt)
        self._frequencies = np.array([h[1] for h in self.harmonics])
        self._phases = np.array([h[2] for h in self.harmonics])
        # The one-step path as one matrix-vector product on u = (x_k, s̈0_k, s̈0_{k+1}, sin θ_jk, cos θ_jk…):
        # [blockdiag(Φ) | g0 | g1 | H].
        n, jn = self.num_modes, len(self.harmonics)
        matrix = np.zeros((2 * n, 2 * n + 2 + 2 * jn))
        for i in range(n):
            matrix[2 * i:2 * i + 2, 2 * i:2 * i + 2] = self.transition[i]
        matrix[:, 2 * n] = self.g0.reshape(-1)
        matrix[:, 2 * n + 1] = self.g1.reshape(-1)
        if jn:
            matrix[:, 2 * n + 2:] = self.harmonic_gain.transpose(0, 2, 1, 3).reshape(2 * n, 2 * jn)
        self._step_matrix = matrix
        self._scan_cache: dict = {}  # blocked-scan constants per (block length, modes)

    @property
    def num_modes(self) -> int:
        return self.omega.size

    def step(self, state: np.ndarray, time: float, profile_acc_now: float, profile_acc_next: float) -> np.ndarray:
        """Advance ``state`` (num_modes, 2) from ``time`` to ``time + dt``; returns the new state.

        ``profile_acc_now``/``_next`` are s̈0 at the two ends of the step (the harmonics are added
        exactly, from ``time``). The same map as ``run`` (see the module docstring).
        """
        n2 = 2 * self.num_modes
        u = np.empty(self._step_matrix.shape[1])
        u[:n2] = np.ravel(state)
        u[n2] = profile_acc_now
        u[n2 + 1] = profile_acc_next
        if self.harmonics:
            theta = self._frequencies * time + self._phases
            u[n2 + 2::2] = np.sin(theta)
            u[n2 + 3::2] = np.cos(theta)
        return (self._step_matrix @ u).reshape(-1, 2)

    def forcing_sequence(self, t: np.ndarray, profile_acc: np.ndarray,
                         profile_acc_end: np.ndarray | None = None) -> np.ndarray:
        """f_k (num_modes, 2, N−1): the input term of x_{k+1} = Φ x_k + f_k for the steps on t.

        ``profile_acc[k]`` is s̈0 at the start of step k (just after t_k) and ``profile_acc_end[k]``
        at its end (just before t_{k+1}); they differ only where s̈0 jumps on a grid point.
        """
        t = np.asarray(t, dtype=float)
        acc = np.asarray(profile_acc, dtype=float)
        end = acc if profile_acc_end is None else np.asarray(profile_acc_end, dtype=float)
        n = self.num_modes
        return (self._step_matrix[:, 2 * n:] @ self._input_basis(t, acc, end)).reshape(n, 2, -1)

    def run(self, initial_state: np.ndarray, t: np.ndarray, profile_acc: np.ndarray,
            velocity: bool = True, profile_acc_end: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """Whole trajectory on the uniform grid ``t`` (t[k] = t[0] + k dt): η (n, N) and η̇ (n, N).

        Under-damped modes (ζ < 0.9) are advanced in the eigenbasis of A: with μ = ω(−ζ + i√(1−ζ²))
        and the eigenvector (1, μ), the complex coordinate z = (μ̄η − η̇)/(μ̄ − μ) obeys the
        first-order recurrence z_{k+1} = p z_k + w·f_k with p = e^{μ dt} and w = (μ̄, −1)/(μ̄ − μ),
        and η = 2 Re z, η̇ = 2 Re(μz). The pole sits exactly on its circle, so rounding does not
        grow as ω dt → 0 (as it does for a real second-order filter whose poles crowd z = 1).

        The recurrence is scanned in blocks of B steps (``_run_blocked``): inside a block,
        z_{bB+j+1} = p^j (p c_b + Σ_{i≤j} p^{−i} d_{bB+i}) with c_b = z_{bB}, so each block is a
        prefix sum of pre-scaled inputs (the scale p^{−i} is folded into the gains, and the
        harmonics enter as e^{iθ} at the block start, so no per-sample sin/cos is needed); the
        block starts follow the short recurrence c_{b+1} = p^B c_b + p^{B−1} Σ_j p^{−j} d_{bB+j},
        solved as one bidiagonal system (LAPACK ``ztbtrs``). Everything is a handful of whole-array
        numpy/BLAS operations over all modes at once. Modes too damped for the scaled sums
        (ζω·dt·(B − 1) > ``BLOCK_MAX_DECAY``) take one complex ``lfilter`` each instead, and
        modes with ζ ≥ 0.9 (where the eigenvectors merge) a real second-order filter with Φ's
        characteristic polynomial z² + a1 z + a2: y_k + a1 y_{k−1} + a2 y_{k−2} =
        f_c,k−1 − Φ_oo f_c,k−2 + Φ_co f_o,k−2 (c the output component, o the other); its poles
        crowd z = 1 as ω dt → 0, so those modes carry ~ε_mach/(ω dt)² relative rounding.
        """
        t = np.asarray(t, dtype=float)
        n, nsteps = self.num_modes, t.size
        x0 = np.asarray(initial_state, dtype=float)
        eta = np.empty((n, nsteps))
        eta[:, 0] = x0[:, 0]
        eta_dot = np.empty((n, nsteps)) if velocity else None
        if velocity:
            eta_dot[:, 0] = x0[:, 1]
        if nsteps > 1:
            acc = np.asarray(profile_acc, dtype=float)
            end = acc if profile_acc_end is None else np.asarray(profile_acc_end, dtype=float)
            block = scan_block_length(nsteps - 1)
            scanned, filtered, overdamped = self._mode_paths(block)
            if scanned.size:
                self._run_blocked(scanned, block, x0, t, acc, end, eta, eta_dot)
            if filtered.size or overdamped.size:
                from scipy.signal import lfilter  # imported here: scipy.signal costs ~1 s of start-up
                v = self._input_basis(t, acc, end)  # (q, N−1): f_k = G v_k
                rest_dot = np.empty((n, nsteps)) if eta_dot is None else eta_dot
                if filtered.size:
                    self._run_complex(filtered, x0, v, eta, rest_dot, lfilter)
                for i in overdamped:
                    f = self._step_matrix[2 * i:2 * i + 2, 2 * n:] @ v  # (2, N−1)
                    self._run_real(i, x0[i], f, eta[i], rest_dot[i], lfilter)
        return eta, eta_dot

    def _input_basis(self, t: np.ndarray, acc: np.ndarray, end: np.ndarray) -> np.ndarray:
        """v_k = (s̈0_k, s̈0end_{k+1}, sin θ_jk, cos θ_jk …) for the steps k = 0 … N−2, (q, N−1)."""
        v = np.empty((self._step_matrix.shape[1] - 2 * self.num_modes, t.size - 1))
        v[0] = acc[:-1]
        v[1] = end[1:]
        if self.harmonics:
            theta = self._frequencies[:, None] * t[None, :-1] + self._phases[:, None]
            np.sin(theta, out=v[2::2])
            np.cos(theta, out=v[3::2])
        return v

    def _eigenbasis(self, modes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """μ = ω(−ζ + i√(1−ζ²)) (m,) and w·G (m, q), w = (μ̄, −1)/(μ̄ − μ), of the under-damped ``modes``.

        w·G maps the input basis v_k onto the complex coordinate's input: z_{k+1} = e^{μ dt} z_k + w·G v_k.
        """
        n = self.num_modes
        omega, zeta = self.omega[modes], self.zeta[modes]
        mu = omega * (-zeta + 1j * np.sqrt(1.0 - zeta * zeta))
        mub = mu.conjugate()
        gain = self._step_matrix[:, 2 * n:].reshape(n, 2, -1)[modes]  # G (m, 2, q)
        return mu, (mub[:, None] * gain[:, 0] - gain[:, 1]) / (mub - mu)[:, None]

    def _mode_paths(self, block: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mode indices (scanned, filtered one by one, over-damped) for block length B (``run``)."""
        paths = self._scan_cache.get(("paths", block))
        if paths is None:
            under = self.zeta < 0.9
            scanned = under & (self.zeta * self.omega * self.dt * (block - 1) <= BLOCK_MAX_DECAY)
            paths = (np.flatnonzero(scanned), np.flatnonzero(under & ~scanned), np.flatnonzero(~under))
            self._scan_cache[("paths", block)] = paths
        return paths

    def _scan_tables(self, modes: np.ndarray, block: int) -> dict:
        """Constants of the blocked scan for ``modes`` and block length B (cached per stepper)."""
        key = (block, modes.tobytes())
        tables = self._scan_cache.get(key)
        if tables is not None:
            return tables
        dt = self.dt
        mu, weights = self._eigenbasis(modes)
        weights = 2.0 * weights  # 2w·G: the factor 2 of η = 2 Re z is carried, so η = Re(p^j S) below
        j = np.arange(block)
        pole = np.exp(mu * dt)
        # p^j as powers of the rounded pole (not e^{μ j dt}): the scan then follows the same
        # per-step rotation as ``step`` and the per-mode filter, instead of drifting from them by
        # ~ε_mach·ω·dt per step (which would be closer to the exact solution, but not to ``step``).
        powers = np.ones((block, modes.size), dtype=complex)
        powers[1:] = pole
        rotation = np.cumprod(powers, axis=0)  # p^j (B, m)
        inverse = 1.0 / rotation  # p^{−j}
        scaled = inverse[:, :, None] * weights[None]  # (B, m, q) on (s̈0_k, s̈0end_{k+1}, …)
        for h, frequency in enumerate(self._frequencies):
            # Harmonic h at step bB + j: θ = θ_b + εj·dt, so (sin θ, cos θ) = R_j (cos θ_b, sin θ_b)
            # and its columns multiply (cos θ_b, sin θ_b), the same for every j of block b.
            sin_j, cos_j = np.sin(frequency * dt * j)[:, None], np.cos(frequency * dt * j)[:, None]
            w_sin, w_cos = weights[None, :, 2 + 2 * h], weights[None, :, 3 + 2 * h]
            scaled[:, :, 2 + 2 * h] = inverse * (w_sin * sin_j + w_cos * cos_j)
            scaled[:, :, 3 + 2 * h] = inverse * (w_sin * cos_j - w_cos * sin_j)
        tables = {
            "mu": mu,
            "pole": pole,
            "pole_block": rotation[-1] * pole,
            "pole_last": rotation[-1].copy(),
            "gains": np.ascontiguousarray(np.concatenate([scaled.real, scaled.imag], axis=1)),  # (B, 2m, q)
            "rotation": rotation[:, :, None].copy(),
            "rotation_velocity": (mu[None, :] * rotation)[:, :, None].copy(),
            "bands": {},
        }
        if len(self._scan_cache) >= 8:
            self._scan_cache.clear()
        self._scan_cache[key] = tables
        return tables

    def _run_blocked(self, modes: np.ndarray, block: int, x0: np.ndarray, t: np.ndarray, acc: np.ndarray,
                     end: np.ndarray, eta: np.ndarray, eta_dot: np.ndarray | None) -> None:
        """η, η̇ of the under-damped ``modes`` by the blocked scan described in ``run``.

        Long runs go in chunks (``SCAN_CHUNK_COLUMNS``), each starting from the complex state the
        previous one ended with (the scan's own carry), so the work arrays stay cache-sized and
        are reused from the pool however long the run.
        """
        tables = self._scan_tables(modes, block)
        twice_z = 2.0 * _complex_coordinate(tables["mu"], x0[modes])
        steps = t.size - 1
        chunk = max(1, min(SCAN_MAX_CHUNK_BLOCKS, SCAN_CHUNK_COLUMNS // modes.size)) * block
        for first in range(0, steps, chunk):
            last = min(first + chunk, steps)  # this chunk: steps first … last−1
            part = slice(first, last + 1)
            twice_z = self._scan_chunk(tables, modes, block, twice_z, t[part], acc[part], end[part],
                                       eta[:, part], None if eta_dot is None else eta_dot[:, part])

    def _scan_chunk(self, tables: dict, modes: np.ndarray, block: int, twice_z: np.ndarray, t: np.ndarray,
                    acc: np.ndarray, end: np.ndarray, eta: np.ndarray, eta_dot: np.ndarray | None) -> np.ndarray:
        """One chunk of the scan from the state 2z (m,) at t[0]; returns 2z at t[−1]."""
        m, nblocks = modes.size, -(-(t.size - 1) // block)
        basis = _WORKSPACE.take((block, tables["gains"].shape[2], nblocks))  # inputs of step bB + j at [j, :, b]
        drive = _WORKSPACE.take((block, 2 * m, nblocks))
        sums = _WORKSPACE.take((block, m, nblocks), complex)
        try:
            return self._scan(tables, modes, block, twice_z, t, acc, end, eta, eta_dot, basis, drive, sums)
        finally:
            _WORKSPACE.give(basis, drive, sums)

    def _scan(self, tables: dict, modes: np.ndarray, block: int, twice_z: np.ndarray, t: np.ndarray,
              acc: np.ndarray, end: np.ndarray, eta: np.ndarray, eta_dot: np.ndarray | None,
              basis: np.ndarray, drive: np.ndarray, sums: np.ndarray) -> np.ndarray:
        """The scan itself, in the work arrays ``basis`` (B, q, nb), ``drive`` (B, 2m, nb), ``sums``."""
        m, steps = modes.size, t.size - 1
        nblocks = -(-steps // block)
        length = nblocks * block
        gains = tables["gains"]
        if length == steps:
            start_acc, end_acc = acc[:-1], end[1:]
        else:  # zero-padded last block; its extra outputs are dropped
            start_acc, end_acc = np.zeros(length), np.zeros(length)
            start_acc[:steps], end_acc[:steps] = acc[:-1], end[1:]
        basis[:, 0, :] = start_acc.reshape(nblocks, block).T
        basis[:, 1, :] = end_acc.reshape(nblocks, block).T
        for h, (frequency, phase) in enumerate(zip(self._frequencies, self._phases)):
            theta = frequency * t[:steps:block] + phase
            basis[:, 2 + 2 * h, :] = np.cos(theta)
            basis[:, 3 + 2 * h, :] = np.sin(theta)
        np.matmul(gains, basis, out=drive)  # (B, 2m, nb): Re and Im of p^{−j}·2w·f_{bB+j}
        # Block starts: c_0 = 2 z_0, c_{b+1} = p^B c_b + p^{B−1} Σ_j drive[j, b].
        total = drive.sum(axis=0)
        rhs = np.empty((m, nblocks), dtype=complex)
        rhs[:, 0] = twice_z
        np.multiply(total[:m, :-1] + 1j * total[m:, :-1], tables["pole_last"][:, None], out=rhs[:, 1:])
        bands = tables["bands"].get(nblocks)
        if bands is None:  # unit lower-bidiagonal, one chain of nb unknowns per mode
            bands = np.ones((2, m, nblocks), dtype=complex)
            bands[1] = -tables["pole_block"][:, None]
            bands[1, :, -1] = 0.0
            bands = bands.reshape(2, -1)
            tables["bands"] = {nblocks: bands}
        starts, info = ztbtrs(bands, rhs.reshape(-1), uplo="L", diag="U")
        if info != 0:  # pragma: no cover - a unit-diagonal triangular solve cannot be singular
            raise FloatingPointError(f"ztbtrs failed (info={info})")
        entry = tables["pole"][:, None] * starts.reshape(m, nblocks)  # p c_b
        drive[0, :m] += entry.real
        drive[0, m:] += entry.imag
        for j in range(1, block):  # prefix sums over each block
            np.add(drive[j], drive[j - 1], out=drive[j])
        sums.real = drive[:, :m]
        sums.imag = drive[:, m:]
        product = drive.reshape(-1).view(complex).reshape(block, m, nblocks)  # drive's memory, no longer needed
        np.multiply(tables["rotation"], sums, out=product)  # 2 z = p^j S
        _write_blocks(eta, modes, product.real, steps)
        final = product[(steps - 1) % block, :, (steps - 1) // block].copy()  # 2 z after the last step
        if eta_dot is not None:
            np.multiply(tables["rotation_velocity"], sums, out=product)  # 2 μ z
            _write_blocks(eta_dot, modes, product.real, steps)
        return final

    def _run_complex(self, modes: np.ndarray, x0: np.ndarray, v: np.ndarray, eta: np.ndarray,
                     eta_dot: np.ndarray, lfilter) -> None:
        """η, η̇ of the under-damped ``modes``, each from one first-order complex filter (``run``)."""
        mu, weights = self._eigenbasis(modes)
        poles = np.exp(mu * self.dt)
        # w·f_k = w·G v_k for all modes and steps in one product.
        drive = np.empty((modes.size, v.shape[1]), dtype=complex)
        drive.real = weights.real @ v  # two real products: numpy's complex @ real is ~25× slower
        drive.imag = weights.imag @ v
        z0 = _complex_coordinate(mu, x0[modes])
        for row, i in enumerate(modes):
            z, _ = lfilter([1.0], [1.0, -poles[row]], drive[row], zi=[poles[row] * z0[row]])  # z_1 … z_{N−1}
            eta[i, 1:] = 2.0 * z.real
            eta_dot[i, 1:] = 2.0 * (mu[row].real * z.real - mu[row].imag * z.imag)

    def _run_real(self, i: int, x0: np.ndarray, f: np.ndarray, eta: np.ndarray, eta_dot: np.ndarray,
                  lfilter) -> None:
        """η, η̇ of mode i from two real second-order filters (see ``run``)."""
        phi = self.transition[i]
        a1 = -(phi[0, 0] + phi[1, 1])
        a2 = phi[0, 0] * phi[1, 1] - phi[0, 1] * phi[1, 0]
        x1 = phi @ x0 + f[:, 0]
        for component, y in ((0, eta), (1, eta_dot)):
            other = 1 - component
            y[1] = x1[component]
            if y.size > 2:
                e = f[component, 1:] - phi[other, other] * f[component, :-1] + phi[component, other] * f[other, :-1]
                # Transposed direct form II state after y_0, y_1 (so y_2 = e_2 − a1 y_1 − a2 y_0).
                zi = [-a1 * y[1] - a2 * y[0], -a2 * y[1]]
                y[2:], _ = lfilter([1.0], [1.0, a1, a2], e, zi=zi)
