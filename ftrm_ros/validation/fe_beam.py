"""Finite-element oracle for the translating cantilever (docs/model.md, "The system").

A uniform Euler–Bernoulli cantilever of length L is clamped at x = 0 to a slider that translates
transversely with s(t). With w(x, t) the deflection relative to the slider, the equation is

    ρA w_tt + EI w_xxxx = −ρA s̈(t),   w(0) = w'(0) = 0,  w''(L) = w'''(L) = 0,

optionally with a tip point mass M_t and rotary inertia J_t at x = L. This module discretises it
with N equal two-node Hermite cubic elements (consistent mass) and integrates in time with
Newmark-β average acceleration. It is deliberately independent of the assumed-modes model in
``ftrm_ros.model`` (different spatial basis, different time integrator) so that the two can check
each other. numpy/scipy only; all quantities SI.

Semi-discrete equations (free DOFs only, clamped node removed, DOF order (w_1, θ_1, …, w_N, θ_N),
w_i [m] the deflection and θ_i = w'(x_i) [rad] the slope at node i):

    M ẅ + C ẇ + K w = −r s̈(t),   r = (M_full e)_free,

where e is the rigid-body translation vector of the full (clamped node included) mesh, ones on the
translational DOFs and zeros on the slopes, so r contains the mass coupling of node 1 to the
clamped node and the tip mass. C = α M + β K is optional Rayleigh damping.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.linalg.lapack

DOFS_PER_NODE = 2


@dataclass(frozen=True)
class FEModel:
    """Assembled finite-element matrices of the clamped beam (free DOFs only).

    Attributes:
        length: beam length L [m].
        node_positions: x_1 … x_N of the free nodes [m]; node_positions[i] carries DOFs 2i (w)
            and 2i + 1 (θ).
        stiffness: K, shape (2N, 2N); entries in N/m (w–w), N (w–θ), N·m (θ–θ).
        mass: M, shape (2N, 2N): consistent mass plus the tip mass and rotary inertia;
            entries in kg (w–w), kg·m (w–θ), kg·m² (θ–θ).
        base_load: r [kg, kg·m], shape (2N,): the inertia load per unit slider acceleration,
            so the relative-coordinate load vector is −r s̈(t) [N, N·m].
        tip_index: index of the tip translational DOF w(L) (= 2N − 2).
    """

    length: float
    node_positions: np.ndarray
    stiffness: np.ndarray
    mass: np.ndarray
    base_load: np.ndarray
    tip_index: int

    @property
    def n_dofs(self) -> int:
        """Number of free DOFs, 2N."""
        return self.base_load.size


def _element_matrices(
    element_length: float, flexural_rigidity: float, mass_per_length: float
) -> tuple[np.ndarray, np.ndarray]:
    """Hermite cubic beam element stiffness and consistent mass, DOFs (w_a, θ_a, w_b, θ_b)."""
    le = element_length
    stiffness = (flexural_rigidity / le**3) * np.array(
        [
            [12.0, 6.0 * le, -12.0, 6.0 * le],
            [6.0 * le, 4.0 * le**2, -6.0 * le, 2.0 * le**2],
            [-12.0, -6.0 * le, 12.0, -6.0 * le],
            [6.0 * le, 2.0 * le**2, -6.0 * le, 4.0 * le**2],
        ]
    )
    mass = (mass_per_length * le / 420.0) * np.array(
        [
            [156.0, 22.0 * le, 54.0, -13.0 * le],
            [22.0 * le, 4.0 * le**2, 13.0 * le, -3.0 * le**2],
            [54.0, 13.0 * le, 156.0, -22.0 * le],
            [-13.0 * le, -3.0 * le**2, -22.0 * le, 4.0 * le**2],
        ]
    )
    return stiffness, mass


def assemble(
    length: float,
    width: float,
    thickness: float,
    youngs_modulus: float,
    density: float,
    n_elements: int,
    tip_mass: float = 0.0,
    tip_rotary_inertia: float = 0.0,
) -> FEModel:
    """Assemble K, M and r for a clamped-free beam of N equal Hermite cubic elements.

    Args:
        length: L [m].
        width: b [m].
        thickness: h [m] (cross-section A = b h, second moment I = b h³/12).
        youngs_modulus: E [Pa].
        density: ρ [kg/m³].
        n_elements: number N ≥ 1 of equal elements.
        tip_mass: point mass M_t at x = L [kg] (end effector; docs/model.md, tip mass).
        tip_rotary_inertia: rotary inertia J_t of the tip mass about its centre [kg·m²].
    """
    positive = {"length": length, "width": width, "thickness": thickness,
                "youngs_modulus": youngs_modulus, "density": density}
    for name, value in positive.items():
        if not value > 0.0:
            raise ValueError(f"{name} must be positive, got {value!r}")
    if int(n_elements) != n_elements or n_elements < 1:
        raise ValueError(f"n_elements must be a positive integer, got {n_elements!r}")
    if tip_mass < 0.0 or tip_rotary_inertia < 0.0:
        raise ValueError("tip_mass and tip_rotary_inertia must be non-negative")

    area = width * thickness
    second_moment = width * thickness**3 / 12.0
    element_stiffness, element_mass = _element_matrices(
        length / n_elements, youngs_modulus * second_moment, density * area
    )
    n_full = DOFS_PER_NODE * (n_elements + 1)
    full_stiffness = np.zeros((n_full, n_full))
    full_mass = np.zeros((n_full, n_full))
    for element in range(n_elements):
        dofs = slice(DOFS_PER_NODE * element, DOFS_PER_NODE * element + 4)
        full_stiffness[dofs, dofs] += element_stiffness
        full_mass[dofs, dofs] += element_mass
    full_mass[n_full - 2, n_full - 2] += tip_mass
    full_mass[n_full - 1, n_full - 1] += tip_rotary_inertia

    rigid_translation = np.zeros(n_full)
    rigid_translation[0::DOFS_PER_NODE] = 1.0
    free = slice(DOFS_PER_NODE, n_full)
    arrays = (
        np.linspace(0.0, length, n_elements + 1)[1:],
        full_stiffness[free, free],
        full_mass[free, free],
        (full_mass @ rigid_translation)[free],
    )
    for array in arrays:
        array.flags.writeable = False
    node_positions, stiffness, mass, base_load = arrays
    return FEModel(length, node_positions, stiffness, mass, base_load, n_full - 4)


def _check_mode_count(model: FEModel, n: int) -> None:
    if not 1 <= n <= model.n_dofs:
        raise ValueError(f"n must be in 1..{model.n_dofs}, got {n}")


def mode_shapes(model: FEModel, n: int) -> tuple[np.ndarray, np.ndarray]:
    """First n natural frequencies ω [rad/s] and mode shapes, each shape scaled to tip value 1.

    Solves K φ = ω² M φ in its flexibility form M φ = (1/ω²) K φ (scipy.linalg.eigh,
    generalised, largest eigenvalues): eigh's eigenvalue error is about machine epsilon times
    the largest eigenvalue, which in the stiffness form (λ_max/λ_1 ~ 10¹⁰ at 64 elements)
    swamps ω_1 beyond ~30 elements; in the flexibility form ω_1 is the largest and accurate.

    Returns (omega, shapes) with shapes of shape (2N, n): column k is the k-th FE eigenvector over
    all free DOFs, divided by its tip deflection so that φ_k[tip_index] = 1 (deflections
    dimensionless, slopes in 1/m).
    """
    _check_mode_count(model, n)
    flexibilities, eigenvectors = scipy.linalg.eigh(
        model.mass, model.stiffness, subset_by_index=[model.n_dofs - n, model.n_dofs - 1]
    )
    shapes = eigenvectors[:, ::-1]
    return 1.0 / np.sqrt(flexibilities[::-1]), shapes / shapes[model.tip_index]


def natural_frequencies(model: FEModel, n: int) -> np.ndarray:
    """First n natural frequencies ω_k [rad/s], ascending (flexibility form, see mode_shapes)."""
    _check_mode_count(model, n)
    flexibilities = scipy.linalg.eigh(
        model.mass,
        model.stiffness,
        eigvals_only=True,
        subset_by_index=[model.n_dofs - n, model.n_dofs - 1],
    )
    return 1.0 / np.sqrt(flexibilities[::-1])


def tip_participation(model: FEModel, n: int) -> np.ndarray:
    """Dimensionless tip participation p_k = φ_k(L) (φ_kᵀ r)/(φ_kᵀ M φ_k) of the first n modes.

    The FE counterpart of p_n = Γ_n φ_n(L) in docs/model.md: mode k contributes η_k with
    η̈_k + ω_k² η_k = −p_k s̈ to the tip deflection. Independent of the shape normalisation.
    """
    _, shapes = mode_shapes(model, n)
    modal_mass = np.einsum("ik,ij,jk->k", shapes, model.mass, shapes)
    return shapes[model.tip_index] * (shapes.T @ model.base_load) / modal_mass


@dataclass(frozen=True)
class FEResponse:
    """Newmark response sampled on the requested time grid.

    Attributes:
        time: t [s], shape (n_t,).
        displacement: w at all free DOFs [m, rad], shape (n_t, 2N).
        velocity: ẇ at all free DOFs [m/s, rad/s], shape (n_t, 2N).
        tip_index: index of the tip deflection w(L) in the DOF axis.
    """

    time: np.ndarray
    displacement: np.ndarray
    velocity: np.ndarray
    tip_index: int

    @property
    def tip_deflection(self) -> np.ndarray:
        """w(L, t) [m], relative to the slider."""
        return self.displacement[:, self.tip_index]

    @property
    def tip_velocity(self) -> np.ndarray:
        """ẇ(L, t) [m/s], relative to the slider."""
        return self.velocity[:, self.tip_index]


def simulate_response(
    model: FEModel,
    t: np.ndarray,
    base_acceleration: Callable[[np.ndarray], np.ndarray],
    tip_deflection0: float = 0.0,
    tip_velocity0: float = 0.0,
    rayleigh: tuple[float, float] = (0.0, 0.0),
    substeps: int = 1,
) -> FEResponse:
    """Integrate M ẅ + C ẇ + K w = −r s̈(t) with Newmark average acceleration (γ = 1/2, β = 1/4).

    Args:
        model: assembled FE model.
        t: uniformly spaced times [s] starting at 0, at which the response is returned.
        base_acceleration: s̈(t) [m/s²] of the slider, called once on the whole integration grid.
        tip_deflection0, tip_velocity0: w(L, 0) [m] and ẇ(L, 0) [m/s]. The initial deflection and
            velocity fields are the FE first mode shape scaled to these tip values (docs/model.md,
            "Initial conditions": tip values distributed in the first-mode shape).
        rayleigh: (α [1/s], β [s]) with C = α M + β K; modal damping ratio ζ_k = α/(2ω_k) + β ω_k/2.
        substeps: integrate with step (t[1] − t[0])/substeps and return every substeps-th state.

    The scheme is unconditionally stable, conserves the energy of the undamped free system and
    lengthens every period by ΔT/T = (ω dt)²/12 + O((ω dt)⁴): O(dt²), and unlike the modal
    model's exact per-mode discretisation. It has no algorithmic damping, so FE modes with
    ω dt ≫ 1 (excited by any jump of s̈, e.g. at t = 0) keep ringing with a wrong phase; their tip
    amplitude is tiny but makes the observed order below 2 until dt resolves modes 2–20
    (bench/fe_convergence.py).
    """
    time, output_step = _check_time_grid(t, substeps)
    step = output_step / substeps
    n_steps = (time.size - 1) * substeps
    acceleration_history = np.broadcast_to(
        np.asarray(base_acceleration(np.arange(n_steps + 1) * step), dtype=float),
        (n_steps + 1,),
    )
    mass_coefficient, stiffness_coefficient = rayleigh
    damping = mass_coefficient * model.mass + stiffness_coefficient * model.stiffness
    deflection, velocity, acceleration = _initial_state(
        model, damping, acceleration_history[0], tip_deflection0, tip_velocity0)
    displacement_out, velocity_out = _newmark_march(
        model, damping, acceleration_history, step, substeps, time.size,
        (deflection, velocity, acceleration))
    return FEResponse(time, displacement_out, velocity_out, model.tip_index)


def _check_time_grid(t: np.ndarray, substeps: int) -> tuple[np.ndarray, float]:
    """``t`` as a float array and its output step [s]; :class:`ValueError` unless ``t`` is 1-D,
    of at least two times, starts at 0, is uniformly spaced (rtol 1e-9) and increasing, and
    ``substeps`` is a positive integer."""
    time = np.asarray(t, dtype=float)
    if time.ndim != 1 or time.size < 2 or time[0] != 0.0:
        raise ValueError("t must be a 1-D array of at least two times starting at 0")
    output_step = time[1] - time[0]
    if output_step <= 0.0 or not np.allclose(
        np.diff(time), output_step, rtol=1e-9, atol=0.0
    ):
        raise ValueError("t must be uniformly spaced and increasing")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    return time, output_step


def _initial_state(
    model: FEModel,
    damping: np.ndarray,
    base_acceleration0: float,
    tip_deflection0: float,
    tip_velocity0: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(w, ẇ, ẅ) at t = 0: the FE first mode shape scaled to the tip values (zero when both are
    0), and ẅ solved from M ẅ = −r s̈(0) − C ẇ − K w."""
    deflection = np.zeros(model.n_dofs)
    velocity = np.zeros(model.n_dofs)
    if tip_deflection0 != 0.0 or tip_velocity0 != 0.0:
        first_mode = mode_shapes(model, 1)[1][:, 0]
        deflection = tip_deflection0 * first_mode
        velocity = tip_velocity0 * first_mode
    acceleration = scipy.linalg.solve(
        model.mass,
        -model.base_load * base_acceleration0 - damping @ velocity - model.stiffness @ deflection,
        assume_a="pos",
    )
    return deflection, velocity, acceleration


def _newmark_march(
    model: FEModel,
    damping: np.ndarray,
    acceleration_history: np.ndarray,
    step: float,
    substeps: int,
    n_out: int,
    state: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """March the Newmark average-acceleration scheme (γ = 1/2, β = 1/4) from ``state`` = (w, ẇ,
    ẅ) at t = 0 over ``len(acceleration_history) − 1`` steps of ``step`` [s], s̈ taken from
    ``acceleration_history``; return w and ẇ at every ``substeps``-th step, shape (n_out, 2N)
    each (row 0 the initial state)."""
    mass, stiffness, base_load = model.mass, model.stiffness, model.base_load
    deflection, velocity, acceleration = state
    n_steps = acceleration_history.shape[0] - 1
    displacement_out = np.empty((n_out, model.n_dofs))
    velocity_out = np.empty((n_out, model.n_dofs))
    displacement_out[0], velocity_out[0] = deflection, velocity
    lu_factors, pivots = scipy.linalg.lu_factor(
        stiffness + (2.0 / step) * damping + (4.0 / step**2) * mass
    )
    # LAPACK getrs on lu_factor's output is scipy.linalg.lu_solve without its per-call checks
    # (5 µs instead of 23 µs per step at 80 DOFs).
    (getrs,) = scipy.linalg.lapack.get_lapack_funcs(("getrs",), (lu_factors,))
    for n in range(1, n_steps + 1):
        rhs = (
            -base_load * acceleration_history[n]
            + mass @ ((4.0 / step**2) * deflection + (4.0 / step) * velocity + acceleration)
            + damping @ ((2.0 / step) * deflection + velocity)
        )
        new_deflection, _ = getrs(lu_factors, pivots, rhs)
        new_acceleration = (
            (4.0 / step**2) * (new_deflection - deflection) - (4.0 / step) * velocity - acceleration
        )
        velocity = velocity + 0.5 * step * (acceleration + new_acceleration)
        deflection, acceleration = new_deflection, new_acceleration
        if n % substeps == 0:
            displacement_out[n // substeps] = deflection
            velocity_out[n // substeps] = velocity
    return displacement_out, velocity_out


def simulate(
    model: FEModel,
    t: np.ndarray,
    base_acceleration: Callable[[np.ndarray], np.ndarray],
    tip_deflection0: float = 0.0,
    tip_velocity0: float = 0.0,
    rayleigh: tuple[float, float] = (0.0, 0.0),
    substeps: int = 1,
) -> np.ndarray:
    """Tip deflection w(L, t) [m] on t; see :func:`simulate_response` for the arguments."""
    return simulate_response(
        model, t, base_acceleration, tip_deflection0, tip_velocity0, rayleigh, substeps
    ).tip_deflection
