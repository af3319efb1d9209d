"""Time stepping of the axially loaded arm: η̈ + Cη̇ + (W + a_ax(t) Ĝ) η = −p s̈(t) (docs/axial.md).

``simulate_parametric`` integrates one bending plane under a transverse stage motion (profile plus
harmonics, as ``simulate``) and an axial acceleration a_ax(t) (``AxialLoad`` or any vectorised
callable). With no axial load (None, or an ``AxialLoad`` with mean = amplitude = 0) it *is*
``simulate``: the same call, bit for bit.

Otherwise every step [t_k, t_k + dt] is split into S equal sub-steps, each mapped by the
fourth-order Magnus exponential of ``floquet.step_maps`` applied to the augmented system

    ż = [[A(t), F], [0, E]] z,    z = (y, σ, δ, sin θ_j, cos θ_j, …),

where y = (η, η̇/ω) are balanced coordinates, (σ, δ) generate the first-order hold of s̈0
(σ = s̈0, σ̇ = δ = (s̈0_{k+1} − s̈0_k)/dt, as in stepper.py) and each harmonic of the disturbance
has its own oscillator (θ̇_j = ε_j). The exosystem E is constant, so the inputs are taken exactly;
for a constant a_ax the sub-step map is exactly e^{Ã h}: the time-invariant part is exact to
rounding, the periodic part converges as h⁴ (measured in docs/axial.md).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .axial import AxialModel, build_axial_model, plane_beam
from .errors import ParameterError, check_int, check_real
from .floquet import HillSystem, _expm_batch, _product, default_substeps
from .motion import StageMotion
from .params import BeamParams, ModelParams
from .simulate import InitialConditions, Trajectory, simulate, time_grid

#: Steps whose sub-step exponentials are formed in one batch (bounds the work arrays to ~40 MB).
BATCH_SUBSTEPS = 8192


@dataclass(frozen=True)
class AxialLoad:
    """a_ax(t) = mean + amplitude·cos(frequency·t + phase) [m/s²]; > 0 is tension (docs/axial.md).

    ``mean`` is the static part, e.g. +g for an arm hanging from the carriage, −g standing on it.
    ``ripple`` builds the load of an axial carriage ripple u = γ sin(εt + φ) (plus a static part):
    a_ax = mean − ü = mean + γε² sin(εt + φ).
    """

    mean: float = 0.0
    amplitude: float = 0.0
    frequency: float = 0.0
    phase: float = 0.0

    def __post_init__(self):
        for name, low in (("mean", -1e6), ("amplitude", -1e6), ("frequency", 0.0), ("phase", -1e3)):
            set_value = check_real(f"axial.{name}", getattr(self, name), low=low, high=-low if low else 1e5)
            object.__setattr__(self, name, set_value)

    @classmethod
    def ripple(cls, displacement: float, frequency: float, phase: float = 0.0, mean: float = 0.0) -> AxialLoad:
        """The load of the carriage ripple u = γ sin(εt + φ) along the arm (a1 = γε²)."""
        gamma = check_real("axial.displacement", displacement, low=0.0, high=1e3, unit="m")
        eps = check_real("axial.frequency", frequency, low=0.0, high=1e5, unit="rad/s")
        return cls(mean=mean, amplitude=gamma * eps**2, frequency=eps, phase=phase - 0.5 * math.pi)

    @property
    def is_zero(self) -> bool:
        return self.mean == 0.0 and self.amplitude == 0.0

    def __call__(self, t) -> np.ndarray:
        return self.mean + self.amplitude * np.cos(self.frequency * np.asarray(t, dtype=float) + self.phase)


@dataclass(frozen=True)
class ParametricTrajectory(Trajectory):
    """A ``Trajectory`` under an axial load: its accelerations include −a_ax(t) Ĝ η."""

    axial_acceleration: np.ndarray = None  # a_ax(t_k) [m/s²]
    geometric_tip: np.ndarray = None       # Ĝ [1/m]

    def mode_tip_acceleration(self) -> np.ndarray:
        """η̈ = −2ζωη̇ − ω²η − a_ax Ĝη − p s̈, (num_modes, N) [m/s²]."""
        return super().mode_tip_acceleration() - self.axial_acceleration[None, :] * (self.geometric_tip @ self.mode_tip)


def _augmented(axial: AxialModel, harmonics) -> tuple[np.ndarray, np.ndarray, HillSystem]:
    """Ã0 and B̃ of the augmented balanced system (module docstring), and the Hill system."""
    system = HillSystem.from_axial(axial)
    a0, b = system._balanced()
    n, jn = system.num_modes, len(harmonics)
    size = 2 * n + 2 + 2 * jn
    big_a, big_b = np.zeros((size, size)), np.zeros((size, size))
    big_a[:2 * n, :2 * n], big_b[:2 * n, :2 * n] = a0, b
    p, om = axial.modal.tip_participation, system.omega
    big_a[n:2 * n, 2 * n] = -p / om          # −p s̈0 on η̈, balanced
    big_a[2 * n, 2 * n + 1] = 1.0            # σ̇ = δ
    for j, (gamma, eps, _phase) in enumerate(harmonics):
        c = 2 * n + 2 + 2 * j
        big_a[n:2 * n, c] = p * gamma * eps**2 / om   # −p s̈_j = p γ ε² sin θ
        big_a[c, c + 1], big_a[c + 1, c] = eps, -eps
    return big_a, big_b, system


def _step_maps(big_a, big_b, t: np.ndarray, dt: float, substeps: int, load) -> np.ndarray:
    """The Magnus map of every step (steps, m, m), sub-step exponentials batched."""
    h = dt / substeps
    g1, g2 = 0.5 - math.sqrt(3.0) / 6.0, 0.5 + math.sqrt(3.0) / 6.0
    comm = big_b @ big_a - big_a @ big_b
    out = np.empty((t.size, *big_a.shape))
    per_batch = max(1, BATCH_SUBSTEPS // substeps)
    for start in range(0, t.size, per_batch):
        times = (t[start:start + per_batch, None] + h * np.arange(substeps)[None, :]).ravel()
        a1, a2 = np.asarray(load(times + g1 * h), float), np.asarray(load(times + g2 * h), float)
        omega = (h * big_a[None] + (0.5 * h * (a1 + a2))[:, None, None] * big_b[None]
                 + (math.sqrt(3.0) / 12.0 * h * h * (a2 - a1))[:, None, None] * comm[None])
        maps = _expm_batch(omega).reshape(-1, substeps, *big_a.shape)
        for i in range(maps.shape[0]):
            out[start + i] = _product(maps[i])
    return out


def _substeps(system: HillSystem, load, dt: float, substeps: int | None) -> int:
    if substeps is not None:
        return check_int("axial.substeps", substeps, low=1, high=10**4)
    if isinstance(load, AxialLoad) and load.amplitude != 0.0 and load.frequency > 0.0:
        h_max = 2.0 * math.pi / load.frequency / default_substeps(system, load.frequency, load.amplitude)
    else:  # a general a_ax(t): resolve the highest mode with 16 sub-steps a period
        h_max = 2.0 * math.pi / system.omega.max() / 16.0
    return max(1, math.ceil(dt / h_max - 1e-9))


def simulate_parametric(motion: StageMotion, duration: float, dt: float = 1e-3,
                        axial: AxialLoad | Callable | None = None, beam: BeamParams | None = None,
                        model: ModelParams | None = None, initial: InitialConditions | None = None,
                        plane: str = "thickness", substeps: int | None = None) -> Trajectory:
    """Simulate one bending plane for ``duration`` s on the grid of ``simulate``.

    No axial load: returns ``simulate(motion, duration, dt, beam, model, initial)`` unchanged
    (``plane`` = "width" swaps b and h first). Otherwise a ``ParametricTrajectory`` from the
    sub-stepped Magnus map (module docstring); ``substeps`` per dt defaults to the Floquet
    monodromy's resolution for an ``AxialLoad`` and 16 per period of the highest mode otherwise.
    """
    if not isinstance(motion, StageMotion):
        raise ParameterError("motion", motion, "must be a StageMotion")
    beam = plane_beam(BeamParams() if beam is None else beam, plane)
    if axial is None or (isinstance(axial, AxialLoad) and axial.is_zero):
        return simulate(motion, duration, dt, beam=beam, model=model, initial=initial)
    if not callable(axial):
        raise ParameterError("axial", axial, "must be an AxialLoad or a callable a_ax(t) [m/s^2]")
    axial_model = build_axial_model(beam, model)
    initial = InitialConditions() if initial is None else initial
    dt = check_real("sim.dt", dt, low=1e-7, high=0.1, unit="s")
    t = time_grid(duration, dt)
    big_a, big_b, system = _augmented(axial_model, motion.harmonics)
    n = system.num_modes
    maps = _step_maps(big_a, big_b, t[:-1], dt, _substeps(system, axial, dt, substeps), axial)
    _, _, acc_start = motion.profile.evaluate(t, "right")
    _, _, acc_end = motion.profile.evaluate(t, "left")
    exo = [acc_start[:-1], (acc_end[1:] - acc_start[:-1]) / dt]
    for _gamma, eps, phase in motion.harmonics:
        exo += [np.sin(eps * t[:-1] + phase), np.cos(eps * t[:-1] + phase)]
    forcing = np.einsum("kij,jk->ki", maps[:, :2 * n, 2 * n:], np.array(exo).reshape(len(exo), -1))
    scale = np.concatenate([np.ones(n), system.omega])
    y = np.empty((t.size, 2 * n))
    y[0] = initial.modal_state(axial_model.modal).T.ravel() / scale
    transition = maps[:, :2 * n, :2 * n]
    for k in range(t.size - 1):
        y[k + 1] = transition[k] @ y[k] + forcing[k]
    x = (y * scale).T
    pos, vel, acc = motion.evaluate(t)
    return ParametricTrajectory(model=axial_model.modal, t=t, stage_position=pos, stage_velocity=vel,
                                stage_acceleration=acc, mode_tip=x[:n].copy(), mode_tip_velocity=x[n:].copy(),
                                axial_acceleration=np.asarray(axial(t), dtype=float) * np.ones(t.size),
                                geometric_tip=axial_model.geometric_tip)
