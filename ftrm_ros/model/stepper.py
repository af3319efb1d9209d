"""Exact discrete-time integration of the modal equations (PHYSICS.md "Numerics that fit").

Each mode's tip contribution η_n obeys the LTI equation η̈ + 2ζωη̇ + ω²η = −p s̈(t). With the
state x = (η, η̇) and the stage acceleration split as s̈ = s̈0 + Σ_j s̈_j (the profile plus the
harmonic disturbance terms s̈_j = −γ_j ε_j² sin(ε_j t + φ_j), Eq. 1), one step of length dt is

    x_{k+1} = Φ x_k + g0 s̈0_k + g1 s̈0_{k+1} + Σ_j H_j (sin θ_j,k, cos θ_j,k),   θ_j,k = ε_j t_k + φ_j.

Φ = e^{A dt}; (g0, g1) is the first-order hold of s̈0 (exact when s̈0 is linear over the step);
H_j is the exact response over the step to the harmonic, obtained by appending the harmonic's
own oscillator (θ̇ = ε) to the state and taking one matrix exponential. So the step is exact to
rounding for any piecewise-linear profile plus any set of harmonics, unconditionally stable for
every ω dt, and has no CFL-type limit (PHYSICS.md). All gains come from one ``expm`` per mode and
harmonic, computed once per (ω_n, ζ_n, p_n, ε_j, dt).

Two paths give the same numbers: ``ModalStepper.step`` (one step, the real-time node) and
``ModalStepper.run`` (a whole trajectory as one second-order IIR filter per mode through
``scipy.signal.lfilter``, in C).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from .errors import ParameterError, check_real

Harmonic = tuple[float, float, float]  # (amplitude γ [m], frequency ε [rad/s], phase φ [rad])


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
        # Component arrays for the one-step path (a handful of small numpy operations a step).
        self._phi = [self.transition[:, i, j].copy() for i in range(2) for j in range(2)]
        self._hs = self.harmonic_gain[:, :, :, 0].copy()  # (n, J, 2): gain on sin θ_j
        self._hc = self.harmonic_gain[:, :, :, 1].copy()  # gain on cos θ_j

    @property
    def num_modes(self) -> int:
        return self.omega.size

    def harmonic_phase_terms(self, t: np.ndarray) -> np.ndarray:
        """(sin θ_j, cos θ_j) at times t: shape (J, 2, len(t))."""
        theta = self._frequencies[:, None] * np.asarray(t, dtype=float)[None, :] + self._phases[:, None]
        return np.stack([np.sin(theta), np.cos(theta)], axis=1)

    def disturbance_acceleration(self, t: np.ndarray) -> np.ndarray:
        """Σ_j −γ_j ε_j² sin θ_j at times t (what the harmonics add to s̈)."""
        t = np.asarray(t, dtype=float)
        total = np.zeros_like(t)
        for amplitude, frequency, phase in self.harmonics:
            total -= amplitude * frequency**2 * np.sin(frequency * t + phase)
        return total

    def step(self, state: np.ndarray, time: float, profile_acc_now: float, profile_acc_next: float) -> np.ndarray:
        """Advance ``state`` (num_modes, 2) from ``time`` to ``time + dt``; returns the new state.

        ``profile_acc_now``/``_next`` are s̈0 at the two ends of the step (the harmonics are added
        exactly, from ``time``). The same map as ``run`` (see the module docstring).
        """
        eta, eta_dot = state[:, 0], state[:, 1]
        p00, p01, p10, p11 = self._phi
        new = np.empty_like(state)
        forcing = self.g0 * profile_acc_now + self.g1 * profile_acc_next  # (n, 2)
        if self.harmonics:
            theta = self._frequencies * time + self._phases
            forcing = forcing + self._hs.transpose(0, 2, 1) @ np.sin(theta) + self._hc.transpose(0, 2, 1) @ np.cos(theta)
        new[:, 0] = p00 * eta + p01 * eta_dot + forcing[:, 0]
        new[:, 1] = p10 * eta + p11 * eta_dot + forcing[:, 1]
        return new

    def forcing_sequence(self, t: np.ndarray, profile_acc: np.ndarray,
                         profile_acc_end: np.ndarray | None = None) -> np.ndarray:
        """f_k (num_modes, 2, N): the input term of x_{k+1} = Φ x_k + f_k on the grid t.

        ``profile_acc[k]`` is s̈0 at the start of step k (just after t_k) and ``profile_acc_end[k]``
        at its end (just before t_{k+1}); they differ only where s̈0 jumps on a grid point.
        """
        profile_acc = np.asarray(profile_acc, dtype=float)
        end = profile_acc if profile_acc_end is None else np.asarray(profile_acc_end, dtype=float)
        f = self.g0[:, :, None] * profile_acc[None, None, :]
        f[:, :, :-1] += self.g1[:, :, None] * end[None, None, 1:]
        if self.harmonics:
            d = self.harmonic_phase_terms(t)  # (J, 2, N)
            f = f + np.einsum("njab,jbk->nak", self.harmonic_gain, d)
        return f

    def run(self, initial_state: np.ndarray, t: np.ndarray, profile_acc: np.ndarray,
            velocity: bool = True, profile_acc_end: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """Whole trajectory on the uniform grid ``t`` (t[k] = t[0] + k dt): η (n, N) and η̇ (n, N).

        Each mode is one second-order IIR filter: with Φ's characteristic polynomial
        z² + a1 z + a2, the output obeys y_k + a1 y_{k−1} + a2 y_{k−2} = e_k with
        e_k = f0_{k−1} − Φ11 f0_{k−2} + Φ01 f1_{k−2} for y = η (and the analogue for η̇),
        so ``lfilter([1], [1, a1, a2], e)`` runs it in C; the first two outputs come from exact
        steps and seed the filter's initial conditions.
        """
        from scipy.signal import lfilter  # imported here: scipy.signal costs ~1 s of start-up

        t = np.asarray(t, dtype=float)
        nsteps = t.size
        f = self.forcing_sequence(t, profile_acc, profile_acc_end)  # (n, 2, N)
        x0 = np.asarray(initial_state, dtype=float)
        phi = self.transition
        a1 = -(phi[:, 0, 0] + phi[:, 1, 1])
        a2 = phi[:, 0, 0] * phi[:, 1, 1] - phi[:, 0, 1] * phi[:, 1, 0]
        # The first two states exactly, by the recurrence itself.
        x1 = np.einsum("nij,nj->ni", phi, x0) + f[:, :, 0]
        outputs = []
        for component in ((0, 1) if velocity else (0,)):
            other = 1 - component
            y = np.empty((self.num_modes, nsteps))
            y[:, 0] = x0[:, component]
            if nsteps > 1:
                y[:, 1] = x1[:, component]
            if nsteps > 2:
                # e_k for k >= 2: f_c,k−1 − Φ_oo f_c,k−2 + Φ_co f_o,k−2 (c = component, o = other).
                e = (f[:, component, 1:-1] - phi[:, other, other, None] * f[:, component, :-2]
                     + phi[:, component, other, None] * f[:, other, :-2])
                for i in range(self.num_modes):
                    den = [1.0, a1[i], a2[i]]
                    # Transposed direct form II state after y_0, y_1 (so y_2 = e_2 − a1 y_1 − a2 y_0).
                    zi = [-a1[i] * y[i, 1] - a2[i] * y[i, 0], -a2[i] * y[i, 1]]
                    y[i, 2:], _ = lfilter([1.0], den, e[i], zi=zi)
            outputs.append(y)
        return outputs[0], (outputs[1] if velocity else None)
