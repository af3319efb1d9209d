"""Finite-element oracle for axial (parametric) excitation of the cantilever (issue 12).

Independent of the assumed-modes implementation in ``ftrm_ros.model``: Hermite cubic elements
(``ftrm_ros.validation.fe_beam``) plus a consistent geometric stiffness, FE eigenmodes instead of
analytic mode shapes, and a numerical monodromy matrix instead of any closed-form tongue.

Axial load and its sign
-----------------------
The arm lies on the x axis, clamped at x = 0 to the carriage, free at x = L, tip mass M_t. Let
ü_c(t) be the carriage acceleration along +x (from the clamp towards the tip) and g_x the component
of gravity along +x. In the carriage frame every particle feels the axial body force per unit mass

    a_ax(t) = g_x − ü_c(t)                                                          (A1)

(gravity plus the d'Alembert force). The arm is axially rigid at the frequencies of interest, so
the axial force N(x) (tension > 0) balances the load on the part [x, L] beyond the cut:

    N(x, t) = (ρA (L − x) + M_t) a_ax(t).                                            (A2)

a_ax > 0 is tension: the arm hanging below the carriage (g_x = +g), or the carriage pulled away
from the tip. a_ax < 0 is compression: the arm standing up (g_x = −g), or the carriage pushing.
A carriage axial ripple u_c = γ cos εt gives ü_c = −γ ε² cos εt, so a_ax = g_x + γ ε² cos εt:
a0 = g_x, a1 = γ ε². The loads are dead (fixed direction), so the transverse equation and free-
end condition are

    ρA w_tt + EI w_xxxx − (N w_x)_x = 0,   EI w_xxx(L) − N(L) w_x(L) = M_t w_tt(L),     (A3)

whose weak form adds ∫ N w_x δw_x dx to the strain energy. With Hermite cubics N_i(x) this is
K_G(t) = a_ax(t) G, G_ij = ∫ (ρA(L − x) + M_t) N_i′ N_j′ dx                        (A4)

[kg/m (w–w), kg (w–θ), kg·m (θ–θ)]. The integrand is a polynomial of degree 5 per element, so
3-point Gauss–Legendre quadrature is exact (the default; any count ≥ 3 gives the same matrix to
rounding). The semi-discrete equation is M q̈ + C q̇ + (K + a_ax(t) G) q = 0.

Floquet analysis
----------------
The FE system is projected on its n_modes lowest *unloaded FE* eigenvectors (M-normalised):
η̈ + 2ζΩ η̇ + (Ω² + a_ax(t) Ĝ) η = 0, Ĝ = Φᵀ G Φ (all couplings kept, n_modes up to all 2N
FE DOFs). For a_ax = a0 + a1 cos εt the monodromy matrix P (state (η, η̇), one period T = 2π/ε) is
integrated with solve_ivp DOP853, rtol 1e-11, atol 1e-12. The largest characteristic exponent is
μ = max ln|λ(P)| / T [1/s]. Undamped, the system is Hamiltonian, so |λ| = 1 outside a tongue and
μ = 0 there: μ has no sign change. The tongue edges therefore use the real-valued symplectic
invariants ρ_k = (λ_k + 1/λ_k)/2, the eigenvalues of (P + P⁻¹)/2 (each double): a stable pair has
ρ ∈ [−1, 1]; in a tongue of order k at ε ≈ 2ω_m/k the pair leaves the unit circle through
λ = (−1)^k, i.e. ρ crosses s = (−1)^k. The edge function f(ε) = 1 − s·ρ_m (ρ_m the invariant
nearest s) is > 0 outside, < 0 inside and smooth across the edge, so brentq applies; for one mode
it is 1 − |tr P|/2. With damping ζ > 0, μ = −ζω outside and the edges are the roots of μ(ε) itself.

Numbers for the paper's beam (L = 0.575 m, b = 0.028 m, h = 1 mm, E = 197 GPa, ρ = 7850 kg/m³,
EI = E b h³/12 = 0.459667 N·m², ρA = 0.2198 kg/m, no tip mass), printed by ``paper_beam_report()``
(``python -m ftrm_ros.validation.fe_axial``): N = 32 elements, 6 FE modes in the Floquet problem,
ζ = 0, axial ripple a1 = γ ε² about a0 = 0 (horizontal arm) unless stated:

    ω1 unloaded                         15.37881 rad/s  (closed form (1.875104/L)²√(EI/ρA) = 15.37881)
    ω1 hanging,  a_ax = +9.81 m/s²      16.22643 rad/s
    ω1 standing, a_ax = −9.81 m/s²      14.48087 rad/s
    self-weight buckling ρA a_cr L³/EI  7.837348        (Greenhill 7.837347), a_cr = 86.2146 m/s²
    Ĝ_11 (M-normalised first FE mode)   2.731962 1/m
    μ at ε = 2ω1 = 30.75762, γ = 1 mm   0.0420142 1/s   (a1 = 0.946031 m/s²)
    μ at ε = 2ω1, γ = 3 mm              0.126039 1/s
    μ at ε = 1.05·2ω1, γ = 1 and 3 mm   0 (|μ| < 2e-14: stable)
    μ at ε = 2ω1(a0), γ = 1 mm          0.0442926 1/s hanging (a0 = +g), 0.0395953 1/s standing
    principal tongue, γ = 1 mm          30.67399 … 30.84205 rad/s with a1 = γ ε² along ε,
                                        30.67353 … 30.84159 rad/s with a1 fixed at γ (2ω1)²

The numbers agree with first-order theory: μ = a1 Ĝ_11/(4ω1) = 0.0420143 (1 mm), half-width
a1 Ĝ_11/(2ω1) = 0.0840 rad/s. Convergence (measured by the report): ω1 and the buckling parameter
converge as h⁴ from above (errors of ω1 5.0e-4, 3.2e-5, 2.0e-6, 1.2e-7 rad/s at N = 4, 8, 16, 32;
of the buckling parameter 1.6e-3, 1.0e-4, 6.6e-6, 4.1e-7), so the values above are good to ≥ 7
digits; μ(1 mm) moves by 1e-10 1/s between 4 and 8 modes and by 2e-10 between 32 and 64
elements (1 mode alone gives 0.04201418, i.e. the coupling to modes 2… is 4e-9 1/s).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from ftrm_ros.validation import fe_beam
from ftrm_ros.validation.fe_beam import DOFS_PER_NODE, FEModel

RTOL, ATOL = 1e-11, 1e-12


@dataclass(frozen=True)
class AxialFEModel:
    """FE beam of fe_beam.assemble plus the geometric stiffness per unit axial acceleration.

    Attributes:
        beam: K, M (tip mass lumped at the free node) and mesh, free DOFs only.
        geometric: G of Eq. (A4), shape (2N, 2N), K_G = a_ax G.
        flexural_rigidity: EI [N·m²]; mass_per_length: ρA [kg/m]; tip_mass: M_t [kg].
    """

    beam: FEModel
    geometric: np.ndarray
    flexural_rigidity: float
    mass_per_length: float
    tip_mass: float

    @property
    def length(self) -> float:
        """L [m]."""
        return self.beam.length


def hermite_slopes(xi: np.ndarray, element_length: float) -> np.ndarray:
    """dN_i/dx of the 4 Hermite cubics (w_a, θ_a, w_b, θ_b) at local ξ = (x − x_a)/le ∈ [0, 1].

    Returns shape (4, len(ξ)) [1/m for the w functions, dimensionless for θ].
    """
    xi = np.asarray(xi, dtype=float)
    le = element_length
    return np.array([
        (-6.0 * xi + 6.0 * xi**2) / le,
        1.0 - 4.0 * xi + 3.0 * xi**2,
        (6.0 * xi - 6.0 * xi**2) / le,
        -2.0 * xi + 3.0 * xi**2,
    ])


def element_geometric_stiffness(
    element_length: float, force_a: float, force_b: float, points: int = 3
) -> np.ndarray:
    """∫ n(x) N_i′ N_j′ dx over one element for n linear from force_a (node a) to force_b (node b).

    Gauss–Legendre with `points` nodes (≥ 3 is exact: the integrand has degree 5). Units of the
    result: those of force_a times 1/m (w–w), 1 (w–θ), m (θ–θ).
    """
    if int(points) != points or points < 1:
        raise ValueError(f"points must be a positive integer, got {points!r}")
    nodes, weights = np.polynomial.legendre.leggauss(int(points))
    xi = 0.5 * (nodes + 1.0)
    force = force_a + (force_b - force_a) * xi
    slopes = hermite_slopes(xi, element_length)
    return (0.5 * element_length) * np.einsum("q,iq,jq->ij", weights * force, slopes, slopes)


def assemble_axial(
    length: float,
    width: float,
    thickness: float,
    youngs_modulus: float,
    density: float,
    n_elements: int,
    tip_mass: float = 0.0,
    tip_rotary_inertia: float = 0.0,
    quadrature_points: int = 3,
) -> AxialFEModel:
    """K, M (fe_beam.assemble, same arguments) and G of Eq. (A4) for N equal elements."""
    beam = fe_beam.assemble(length, width, thickness, youngs_modulus, density, n_elements,
                            tip_mass, tip_rotary_inertia)
    mass_per_length = density * width * thickness
    le = length / n_elements
    n_full = DOFS_PER_NODE * (n_elements + 1)
    full = np.zeros((n_full, n_full))
    for element in range(n_elements):
        force_a = mass_per_length * (length - element * le) + tip_mass
        force_b = mass_per_length * (length - (element + 1) * le) + tip_mass
        dofs = slice(DOFS_PER_NODE * element, DOFS_PER_NODE * element + 4)
        full[dofs, dofs] += element_geometric_stiffness(le, force_a, force_b, quadrature_points)
    geometric = full[DOFS_PER_NODE:, DOFS_PER_NODE:].copy()
    geometric.flags.writeable = False
    return AxialFEModel(beam, geometric, youngs_modulus * width * thickness**3 / 12.0,
                        mass_per_length, tip_mass)


def static_frequencies(model: AxialFEModel, axial_acceleration: float, n: int) -> np.ndarray:
    """First n frequencies [rad/s] of (K + a G) φ = ω² M φ under a constant a_ax [m/s²].

    Flexibility form M φ = ω⁻² (K + a G) φ as in fe_beam.mode_shapes. Raises ValueError when
    K + a G is not positive definite (a_ax at or beyond buckling, a ≤ −buckling_acceleration).
    """
    if int(n) != n or not 1 <= n <= model.beam.n_dofs:
        raise ValueError(f"n must be an integer in 1..{model.beam.n_dofs}, got {n!r}")
    stiffness = model.beam.stiffness + axial_acceleration * model.geometric
    try:
        flexibilities = scipy.linalg.eigh(
            model.beam.mass, stiffness, eigvals_only=True,
            subset_by_index=[model.beam.n_dofs - n, model.beam.n_dofs - 1])
    except np.linalg.LinAlgError as error:
        raise ValueError(f"axial_acceleration {axial_acceleration!r} m/s² buckles the beam "
                         f"(critical −{buckling_acceleration(model):.6g} m/s²)") from error
    return 1.0 / np.sqrt(flexibilities[::-1])


def buckling_acceleration(model: AxialFEModel) -> float:
    """Magnitude a_cr [m/s²] of the compressive a_ax = −a_cr that buckles the beam.

    Smallest λ of K φ = λ G φ, solved as G φ = λ⁻¹ K φ (largest eigenvalue, accurate; G is
    positive definite on the free DOFs when ρA > 0 or M_t > 0).
    """
    n = model.beam.n_dofs
    inverse = scipy.linalg.eigh(model.geometric, model.beam.stiffness, eigvals_only=True,
                                subset_by_index=[n - 1, n - 1])
    return float(1.0 / inverse[0])


def self_weight_buckling_parameter(model: AxialFEModel) -> float:
    """Dimensionless ρA a_cr L³/EI (Greenhill's heavy column: 7.837 without tip mass)."""
    return model.mass_per_length * buckling_acceleration(model) * model.length**3 / model.flexural_rigidity


@dataclass(frozen=True)
class ModalSystem:
    """The FE system on its lowest unloaded FE modes: η̈ + 2ζΩη̇ + (Ω² + a_ax Ĝ) η = 0.

    Attributes:
        omega: Ω_k unloaded FE frequencies [rad/s], shape (n,).
        geometric: Ĝ = Φᵀ G Φ with Φᵀ M Φ = I, shape (n, n) [1/m].
    """

    omega: np.ndarray
    geometric: np.ndarray

    def frequencies(self, axial_acceleration: float) -> np.ndarray:
        """Frequencies [rad/s] of the reduced system under a constant a_ax (ascending)."""
        values = np.linalg.eigvalsh(np.diag(self.omega**2) + axial_acceleration * self.geometric)
        if values[0] <= 0.0:
            raise ValueError(f"axial_acceleration {axial_acceleration!r} m/s² buckles the reduced system")
        return np.sqrt(values)


def reduce_to_modes(model: AxialFEModel, n_modes: int) -> ModalSystem:
    """Project K, M, G on the n_modes lowest unloaded FE eigenvectors (M-normalised)."""
    omega, shapes = fe_beam.mode_shapes(model.beam, n_modes)
    shapes = shapes / np.sqrt(np.einsum("ik,ij,jk->k", shapes, model.beam.mass, shapes))
    geometric = shapes.T @ model.geometric @ shapes
    return ModalSystem(omega, 0.5 * (geometric + geometric.T))


def monodromy(system: ModalSystem, a0: float, a1: float, epsilon: float,
              damping_ratio: float = 0.0) -> np.ndarray:
    """Monodromy matrix P (state (η, η̇)) over T = 2π/ε for a_ax = a0 + a1 cos εt.

    solve_ivp DOP853, rtol 1e-11, atol 1e-12, all 2n columns of the fundamental matrix at once.
    """
    if not epsilon > 0.0:
        raise ValueError(f"epsilon must be positive, got {epsilon!r}")
    if damping_ratio < 0.0:
        raise ValueError(f"damping_ratio must be non-negative, got {damping_ratio!r}")
    n = system.omega.size
    stiffness0 = np.diag(system.omega**2) + a0 * system.geometric
    stiffness1 = a1 * system.geometric
    damping = np.diag(2.0 * damping_ratio * system.omega)

    def rhs(t, y):
        state = y.reshape(2 * n, 2 * n)
        displacement, velocity = state[:n], state[n:]
        stiffness = stiffness0 + np.cos(epsilon * t) * stiffness1
        return np.concatenate((velocity, -stiffness @ displacement - damping @ velocity)).ravel()

    period = 2.0 * np.pi / epsilon
    solution = solve_ivp(rhs, (0.0, period), np.eye(2 * n).ravel(), method="DOP853",
                         rtol=RTOL, atol=ATOL)
    if not solution.success:
        raise RuntimeError(f"monodromy integration failed: {solution.message}")
    return solution.y[:, -1].reshape(2 * n, 2 * n)


def floquet_exponent(system: ModalSystem, a0: float, a1: float, epsilon: float,
                     damping_ratio: float = 0.0) -> float:
    """Largest characteristic exponent μ = max ln|λ(P)| / T [1/s] (0 when undamped and stable)."""
    multipliers = np.linalg.eigvals(monodromy(system, a0, a1, epsilon, damping_ratio))
    return float(np.log(np.max(np.abs(multipliers))) * epsilon / (2.0 * np.pi))


def tongue_function(system: ModalSystem, a0: float, a1: float, epsilon: float, order: int = 1) -> float:
    """Undamped edge function f = 1 − s ρ, s = (−1)^order, ρ the invariant nearest s (docstring).

    ρ ranges over the eigenvalues of (P + P⁻¹)/2; f > 0 outside a tongue of that order, < 0 inside.
    """
    matrix = monodromy(system, a0, a1, epsilon)
    invariants = np.linalg.eigvals(0.5 * (matrix + np.linalg.inv(matrix)))
    sign = -1.0 if order % 2 else 1.0
    nearest = invariants[np.argmin(np.abs(invariants - sign))]
    return float(1.0 - sign * nearest.real)


def tongue_edges(system: ModalSystem, a0: float, a1: float, mode: int = 0, order: int = 1,
                 damping_ratio: float = 0.0, ripple: float | None = None) -> tuple[float, float]:
    """Edges (ε_low, ε_high) [rad/s] of the tongue of `order` k near ε = 2ω_mode(a0)/k.

    Amplitude: a1 [m/s²] fixed, or, when `ripple` γ [m] is given, a1 = γ ε² along ε (a1 is then
    ignored). Undamped: brentq on tongue_function; damped: brentq on floquet_exponent. Brackets
    are found by marching outward from the centre in steps of the first-order half-width
    estimate |a1 Ĝ_mm|/(2ω) (doubling); raises ValueError if the centre is not unstable.
    """
    omega = system.frequencies(a0)[mode]
    centre = 2.0 * omega / order

    def amplitude(eps):
        return a1 if ripple is None else ripple * eps**2

    def edge_function(eps):
        if damping_ratio > 0.0:
            return -floquet_exponent(system, a0, amplitude(eps), eps, damping_ratio)
        return tongue_function(system, a0, amplitude(eps), eps, order)

    if edge_function(centre) >= 0.0:
        raise ValueError(f"ε = {centre:.6g} rad/s (2ω/{order}) is not inside a tongue at this amplitude")
    step = max(abs(amplitude(centre) * system.geometric[mode, mode]) / (2.0 * omega), 1e-9 * omega)
    edges = []
    for direction in (-1.0, 1.0):
        inner, outer = centre, centre + direction * step
        while edge_function(outer) < 0.0:
            inner, step = outer, 2.0 * step
            outer = centre + direction * step
            if outer <= 0.0:
                raise ValueError("tongue edge search reached ε ≤ 0")
        edges.append(brentq(edge_function, min(inner, outer), max(inner, outer),
                            xtol=1e-12 * centre, rtol=1e-14))
    return edges[0], edges[1]


PAPER_BEAM = {"length": 0.575, "width": 0.028, "thickness": 0.001,
              "youngs_modulus": 1.97e11, "density": 7850.0}
GRAVITY = 9.81


def paper_beam_numbers(n_elements: int = 32, n_modes: int = 6) -> dict[str, float]:
    """The issue-12 numbers for the paper's beam (module docstring), as a dict."""
    model = assemble_axial(**PAPER_BEAM, n_elements=n_elements)
    system = reduce_to_modes(model, n_modes)
    omega1 = float(static_frequencies(model, 0.0, 1)[0])
    numbers = {
        "omega1_unloaded": omega1,
        "omega1_hanging": float(static_frequencies(model, GRAVITY, 1)[0]),
        "omega1_standing": float(static_frequencies(model, -GRAVITY, 1)[0]),
        "self_weight_buckling": self_weight_buckling_parameter(model),
        "buckling_acceleration": buckling_acceleration(model),
        "G11_hat": float(system.geometric[0, 0]),
    }
    for gamma_mm in (1.0, 3.0):
        for factor, label in ((1.0, ""), (1.05, "_detuned5pct")):
            eps = 2.0 * omega1 * factor
            key = f"mu_{gamma_mm:g}mm{label}"
            numbers[key] = floquet_exponent(system, 0.0, gamma_mm * 1e-3 * eps**2, eps)
    low, high = tongue_edges(system, 0.0, 0.0, ripple=1e-3)
    numbers.update(edge_low_1mm_ripple=low, edge_high_1mm_ripple=high)
    low, high = tongue_edges(system, 0.0, 1e-3 * (2.0 * omega1) ** 2)
    numbers.update(edge_low_1mm_fixed_a1=low, edge_high_1mm_fixed_a1=high)
    for a0, label in ((GRAVITY, "hanging"), (-GRAVITY, "standing")):
        eps = 2.0 * float(static_frequencies(model, a0, 1)[0])
        numbers[f"mu_1mm_{label}"] = floquet_exponent(system, a0, 1e-3 * eps**2, eps)
    return numbers


def paper_beam_report(n_elements: int = 32, n_modes: int = 6, file=None) -> dict[str, float]:
    """Print paper_beam_numbers() (plus an element/mode convergence table) and return them."""
    file = sys.stdout if file is None else file
    numbers = paper_beam_numbers(n_elements, n_modes)
    print(f"paper beam, {n_elements} Hermite elements, {n_modes} FE modes in Floquet, zeta = 0", file=file)
    for key, value in numbers.items():
        print(f"  {key:24s} {value:.8g}", file=file)
    print("convergence in elements: n, omega1(0), omega1(+g), buckling parameter", file=file)
    for n in (2, 4, 8, 16, 32, 64):
        model = assemble_axial(**PAPER_BEAM, n_elements=n)
        print(f"  {n:3d} {static_frequencies(model, 0.0, 1)[0]:.10f} "
              f"{static_frequencies(model, GRAVITY, 1)[0]:.10f} "
              f"{self_weight_buckling_parameter(model):.10f}", file=file)
    eps = 2.0 * numbers["omega1_unloaded"]
    print("convergence of mu(eps = 2 omega1(32 el.), 1 mm): elements, modes, mu", file=file)
    for n, n_modes_k in ((32, 1), (32, 2), (32, 4), (32, 6), (32, 8), (8, 6), (16, 6), (64, 6)):
        system = reduce_to_modes(assemble_axial(**PAPER_BEAM, n_elements=n), n_modes_k)
        print(f"  {n:3d} {n_modes_k:3d} {floquet_exponent(system, 0.0, 1e-3 * eps**2, eps):.10f}", file=file)
    return numbers


if __name__ == "__main__":
    paper_beam_report()
