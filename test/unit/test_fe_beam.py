"""The finite-element oracle against independent closed forms (docs/model.md, "Correct equations").

Tolerances come from the convergence study in bench/fe_convergence.py: for Hermite cubic
elements with consistent mass the frequency error is, to leading order, the upper-bound error
ω_h/ω − 1 = (β_n L/N)⁴/1440 (the eigenvalue error (β h)⁴/720, h = L/N), approached from below
as N grows, with or without a tip mass; the tests bound the error by that expression.
"""
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from ftrm_ros.validation import fe_beam

LENGTH, WIDTH, THICKNESS, YOUNGS_MODULUS, DENSITY = 0.575, 0.028, 0.001, 197e9, 7850.0
AREA = WIDTH * THICKNESS
SECOND_MOMENT = WIDTH * THICKNESS**3 / 12.0
FLEXURAL_RIGIDITY = YOUNGS_MODULUS * SECOND_MOMENT
MASS_PER_LENGTH = DENSITY * AREA
BEAM_MASS = MASS_PER_LENGTH * LENGTH
WAVE_SPEED_FACTOR = np.sqrt(FLEXURAL_RIGIDITY / MASS_PER_LENGTH)  # ω = β² × this [m²/s]

# Clamped-free roots of 1 + cos βL cosh βL = 0, as tabulated (10 significant digits, so the
# reference frequencies ω ∝ β² carry a relative rounding error below 6e-10).
CLAMPED_FREE_BETA_L = np.array([1.875104069, 4.694091133, 7.854757438, 10.99554073, 14.13716839])
REFERENCE_ROUNDING = 1e-9


def paper_beam(n_elements: int, tip_mass: float = 0.0, tip_rotary_inertia: float = 0.0):
    return fe_beam.assemble(LENGTH, WIDTH, THICKNESS, YOUNGS_MODULUS, DENSITY, n_elements,
                            tip_mass, tip_rotary_inertia)


def frequencies_from_beta_l(beta_l: np.ndarray) -> np.ndarray:
    return (np.asarray(beta_l) / LENGTH) ** 2 * WAVE_SPEED_FACTOR


def hermite_frequency_error_bound(beta_l: np.ndarray, n_elements: int) -> np.ndarray:
    return (np.asarray(beta_l) / n_elements) ** 4 / 1440.0


def roots(function, count: int, upper: float = 20.0) -> np.ndarray:
    """First `count` positive roots of a continuous function, bracketed on a fine grid."""
    grid = np.linspace(0.01, upper, 20001)
    values = function(grid)
    brackets = np.nonzero(np.sign(values[:-1]) != np.sign(values[1:]))[0][:count]
    assert brackets.size == count
    return np.array([brentq(function, grid[i], grid[i + 1], xtol=1e-14) for i in brackets])


def tip_mass_frequency_equation(beta_l, mass_ratio):
    """1 + cos βL cosh βL + μ βL (cos βL sinh βL − sin βL cosh βL), divided by cosh² βL."""
    c, s, ch, sh = np.cos(beta_l), np.sin(beta_l), np.cosh(beta_l), np.sinh(beta_l)
    return (1.0 + c * ch + mass_ratio * beta_l * (c * sh - s * ch)) / ch**2


def tip_inertia_frequency_determinant(beta_l, mass_ratio, inertia_ratio):
    """Frequency determinant with tip mass μ = M_t/(ρAL) and rotary inertia j = J_t/(ρAL³).

    φ = C1 (cosh βx − cos βx) + C2 (sinh βx − sin βx) meets the clamp; Hamilton's principle
    gives at x = L: EI φ''' = −M_t ω² φ and EI φ'' = J_t ω² φ', with ω² = β⁴ EI/(ρA).
    For j = 0 it reduces to −2 × the tip-mass equation (checked below).
    """
    u = beta_l
    c, s, ch, sh = np.cos(u), np.sin(u), np.cosh(u), np.sinh(u)
    shear_c1 = (sh - s) + mass_ratio * u * (ch - c)
    shear_c2 = (ch + c) + mass_ratio * u * (sh - s)
    moment_c1 = (ch + c) - inertia_ratio * u**3 * (sh + s)
    moment_c2 = (sh + s) - inertia_ratio * u**3 * (ch - c)
    return (shear_c1 * moment_c2 - shear_c2 * moment_c1) / ch**2


def test_clamped_free_frequencies_match_beam_theory():
    n_elements = 40
    error = fe_beam.natural_frequencies(paper_beam(n_elements), 5) / frequencies_from_beta_l(
        CLAMPED_FREE_BETA_L
    ) - 1.0
    # Consistent-mass FE is a Rayleigh–Ritz method: frequencies are upper bounds.
    assert np.all(error > -REFERENCE_ROUNDING)
    # Mode 1: 5.6e-9, mode 5: 1.08e-5 against the bound 3.4e-9 … 1.08e-5.
    bound = hermite_frequency_error_bound(CLAMPED_FREE_BETA_L, n_elements)
    assert np.all(error <= 1.05 * bound + REFERENCE_ROUNDING), (error, bound)
    assert error[0] < 1e-8


@pytest.mark.parametrize("mass_ratio", [0.5, 2.0])
def test_tip_mass_frequencies_match_frequency_equation(mass_ratio):
    beta_l = roots(lambda u: tip_mass_frequency_equation(u, mass_ratio), 5)
    n_elements = 40
    model = paper_beam(n_elements, tip_mass=mass_ratio * BEAM_MASS)
    error = fe_beam.natural_frequencies(model, 5) / frequencies_from_beta_l(beta_l) - 1.0
    assert np.all(error > -1e-10)
    assert np.all(error <= 1.05 * hermite_frequency_error_bound(beta_l, n_elements)), error


@pytest.mark.parametrize("mass_ratio, inertia_ratio", [(1.0, 0.1), (0.5, 0.01)])
def test_tip_rotary_inertia_frequencies_match_frequency_determinant(mass_ratio, inertia_ratio):
    beta_l = roots(lambda u: tip_inertia_frequency_determinant(u, mass_ratio, inertia_ratio), 5)
    n_elements = 40
    model = paper_beam(n_elements, tip_mass=mass_ratio * BEAM_MASS,
                       tip_rotary_inertia=inertia_ratio * BEAM_MASS * LENGTH**2)
    error = fe_beam.natural_frequencies(model, 5) / frequencies_from_beta_l(beta_l) - 1.0
    assert np.all(error > -1e-10)
    assert np.all(error <= 1.05 * hermite_frequency_error_bound(beta_l, n_elements)), error


def test_frequency_determinant_reduces_to_tip_mass_equation():
    u = np.linspace(0.5, 15.0, 30)
    np.testing.assert_allclose(tip_inertia_frequency_determinant(u, 0.7, 0.0),
                               -2.0 * tip_mass_frequency_equation(u, 0.7), rtol=0, atol=1e-13)


def test_frequency_error_converges_at_fourth_order():
    beta_l = roots(lambda u: np.cos(u) + 1.0 / np.cosh(u), 5)  # full-precision clamped-free roots
    exact = frequencies_from_beta_l(beta_l)
    coarse, fine = (fe_beam.natural_frequencies(paper_beam(n), 5) / exact - 1.0 for n in (16, 32))
    observed_order = np.log2(coarse / fine)
    assert np.all((observed_order > 3.5) & (observed_order < 4.5)), observed_order


@pytest.mark.parametrize("tip_mass", [0.0, 0.05])
def test_static_deflection_under_constant_base_acceleration_is_nodally_exact(tip_mass):
    acceleration = 0.1
    model = paper_beam(7, tip_mass=tip_mass, tip_rotary_inertia=1e-4)
    static = np.linalg.solve(model.stiffness, -model.base_load * acceleration)
    # Uniform load q = −ρA a plus a tip force −M_t a on a cantilever.
    x = model.node_positions
    load, tip_force = -MASS_PER_LENGTH * acceleration, -tip_mass * acceleration
    deflection = (load * x**2 * (6 * LENGTH**2 - 4 * LENGTH * x + x**2) / 24
                  + tip_force * x**2 * (3 * LENGTH - x) / 6) / FLEXURAL_RIGIDITY
    slope = (load * x * (3 * LENGTH**2 - 3 * LENGTH * x + x**2) / 6
             + tip_force * x * (2 * LENGTH - x) / 2) / FLEXURAL_RIGIDITY
    np.testing.assert_allclose(static[0::2], deflection, rtol=1e-10)
    np.testing.assert_allclose(static[1::2], slope, rtol=1e-10)
    expected_tip = acceleration * (-MASS_PER_LENGTH * LENGTH**4 / (8 * FLEXURAL_RIGIDITY)
                                   - tip_mass * LENGTH**3 / (3 * FLEXURAL_RIGIDITY))
    assert static[model.tip_index] == pytest.approx(expected_tip, rel=1e-10)


def test_tip_participation_matches_continuous_modes():
    """p_n = φ_n(L) ∫φ_n dx / ∫φ_n² dx from the closed-form clamped-free modes, by quadrature."""
    beta_l = roots(lambda u: np.cos(u) + 1.0 / np.cosh(u), 5)
    expected = []
    for u in beta_l:
        k = u / LENGTH
        shape_ratio = (np.sinh(u) - np.sin(u)) / (np.cosh(u) + np.cos(u))

        def mode(x, k=k, shape_ratio=shape_ratio):
            return np.cosh(k * x) - np.cos(k * x) - shape_ratio * (np.sinh(k * x) - np.sin(k * x))

        integral = quad(mode, 0.0, LENGTH, epsabs=0.0, epsrel=1e-13)[0]
        norm = quad(lambda x: mode(x) ** 2, 0.0, LENGTH, epsabs=0.0, epsrel=1e-13)[0]
        expected.append(mode(LENGTH) * integral / norm)
    n_elements = 40
    participation = fe_beam.tip_participation(paper_beam(n_elements), 5)
    # Observed error ≈ 2 × the frequency error, i.e. the eigenvalue error (βh)⁴/720.
    tolerance = 2.5 * hermite_frequency_error_bound(beta_l, n_elements)
    assert np.all(np.abs(participation / np.array(expected) - 1.0) < tolerance)
    assert participation[0] == pytest.approx(1.5660, abs=1e-4)


def test_tip_participation_sums_to_one_over_all_modes():
    model = paper_beam(20)
    assert fe_beam.tip_participation(model, model.n_dofs).sum() == pytest.approx(1.0, abs=1e-8)


def test_mode_shapes_are_tip_normalised_and_mass_orthogonal():
    model = paper_beam(12)
    omega, shapes = fe_beam.mode_shapes(model, 4)
    np.testing.assert_array_equal(omega, fe_beam.natural_frequencies(model, 4))
    np.testing.assert_allclose(shapes[model.tip_index], 1.0)
    modal_mass = shapes.T @ model.mass @ shapes
    off_diagonal = modal_mass - np.diag(np.diag(modal_mass))
    assert np.max(np.abs(off_diagonal)) < 1e-12 * np.max(np.diag(modal_mass))


def trapezoidal_oscillator_history(omega, damping_ratio, step, n_steps, deflection0):
    """w_k of q̈ + 2ζω q̇ + ω² q = 0, q(0) = deflection0, q̇(0) = 0, by the trapezoidal rule
    (identical to Newmark average acceleration) on the 2×2 first-order system."""
    system = np.array([[0.0, 1.0], [-omega**2, -2.0 * damping_ratio * omega]])
    one_step = np.linalg.solve(np.eye(2) - 0.5 * step * system, np.eye(2) + 0.5 * step * system)
    state, history = np.array([deflection0, 0.0]), [deflection0]
    for _ in range(n_steps):
        state = one_step @ state
        history.append(state[0])
    return np.array(history)


def test_free_first_mode_vibration_is_newmark_exact_and_energy_conserving():
    """With s̈ = 0 and a first-mode initial shape only FE mode 1 moves, and average acceleration
    maps it exactly to w(L, t_k) = w0 cos(ω̄ t_k), ẇ(L, t_k) = −w0 ω sin(ω̄ t_k), with
    ω̄ = (2/dt) arctan(ω dt/2): constant amplitude and energy, period lengthened by
    ΔT/T = (ω dt)²/12 + O((ω dt)⁴)."""
    model = paper_beam(20)
    fe_omega = fe_beam.natural_frequencies(model, 1)[0]  # the time integrator is under test here
    step, tip_deflection0 = 2e-3, 1e-3
    time = np.arange(1001) * step
    response = fe_beam.simulate_response(model, time, np.zeros_like,
                                         tip_deflection0=tip_deflection0)
    discrete_omega = 2.0 / step * np.arctan(fe_omega * step / 2.0)
    np.testing.assert_allclose(response.tip_deflection,
                               tip_deflection0 * np.cos(discrete_omega * time), rtol=0, atol=1e-12)
    np.testing.assert_allclose(response.tip_velocity,
                               -tip_deflection0 * fe_omega * np.sin(discrete_omega * time),
                               rtol=0, atol=1e-12 * fe_omega)

    energy = 0.5 * (np.einsum("ti,ij,tj->t", response.velocity, model.mass, response.velocity)
                    + np.einsum("ti,ij,tj->t", response.displacement, model.stiffness,
                                response.displacement))
    assert np.ptp(energy) < 1e-9 * energy[0]

    omega = frequencies_from_beta_l(CLAMPED_FREE_BETA_L[0])
    tip = response.tip_deflection
    downward = np.nonzero((tip[:-1] > 0.0) & (tip[1:] <= 0.0))[0]
    crossings = time[downward] + step * tip[downward] / (tip[downward] - tip[downward + 1])
    period = (crossings[-1] - crossings[0]) / (crossings.size - 1)
    elongation = period * omega / (2.0 * np.pi) - 1.0
    assert elongation == pytest.approx((omega * step) ** 2 / 12.0, rel=0.02)  # 7.9e-5


def test_rayleigh_damped_first_mode_decays_at_modal_rate():
    model = paper_beam(20)
    fe_omega = fe_beam.natural_frequencies(model, 1)[0]
    damping_ratio, step, n_steps, tip_deflection0 = 0.02, 1e-3, 2000, 1e-3
    time = np.arange(n_steps + 1) * step
    tip = fe_beam.simulate(model, time, np.zeros_like, tip_deflection0=tip_deflection0,
                           rayleigh=(2.0 * damping_ratio * fe_omega, 0.0))
    expected = trapezoidal_oscillator_history(fe_omega, damping_ratio, step, n_steps,
                                              tip_deflection0)
    np.testing.assert_allclose(tip, expected, rtol=0, atol=1e-12)
    # Against the exact damped oscillation: Newmark's phase error ω t (ω dt)²/12, 6e-4 rad at 2 s.
    omega = frequencies_from_beta_l(CLAMPED_FREE_BETA_L[0])
    damped_omega = omega * np.sqrt(1.0 - damping_ratio**2)
    exact = tip_deflection0 * np.exp(-damping_ratio * omega * time) * (
        np.cos(damped_omega * time)
        + damping_ratio / np.sqrt(1.0 - damping_ratio**2) * np.sin(damped_omega * time))
    phase_error_bound = omega * time[-1] * (omega * step) ** 2 / 12.0
    assert np.max(np.abs(tip - exact)) < 1.2 * tip_deflection0 * phase_error_bound


def test_damped_response_to_constant_acceleration_settles_to_static_deflection():
    acceleration = 0.1
    omega = frequencies_from_beta_l(CLAMPED_FREE_BETA_L[0])
    # 3 s of ζ_1 = 0.5 (every mode decays at least as e^(−αt/2) = 1e-10). Average acceleration has
    # no algorithmic damping, so modes with ω dt ≫ 1 barely decay: the stiffness-proportional
    # term and dt/10 substeps (highest FE mode 2.6e4 rad/s) make the high modes settle too.
    time = np.arange(301) * 0.01
    tip = fe_beam.simulate(paper_beam(10), time, lambda t: np.full_like(t, acceleration),
                           tip_deflection0=-1e-3, tip_velocity0=1e-3, rayleigh=(omega, 1e-4),
                           substeps=10)
    static_tip = -MASS_PER_LENGTH * acceleration * LENGTH**4 / (8.0 * FLEXURAL_RIGIDITY)
    assert tip[-1] == pytest.approx(static_tip, rel=1e-8)
    assert tip[0] == -1e-3


def test_substeps_equal_a_finer_output_grid():
    model = paper_beam(8)

    def base_acceleration(t):
        return 0.1 - 0.001 * 25.0 * np.sin(5.0 * t)

    coarse_time = np.arange(51) * 0.01
    fine_time = np.arange(251) * 0.002
    coarse = fe_beam.simulate(model, coarse_time, base_acceleration, -1e-3, 1e-3, substeps=5)
    fine = fe_beam.simulate(model, fine_time, base_acceleration, -1e-3, 1e-3)
    np.testing.assert_allclose(coarse, fine[::5], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("bad_time", [np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.1, 0.3]),
                                      np.array([0.0])])
def test_simulate_rejects_bad_time_grids(bad_time):
    with pytest.raises(ValueError):
        fe_beam.simulate(paper_beam(4), bad_time, np.zeros_like)


def test_assemble_rejects_nonphysical_input():
    with pytest.raises(ValueError):
        fe_beam.assemble(LENGTH, WIDTH, THICKNESS, YOUNGS_MODULUS, -1.0, 10)
    with pytest.raises(ValueError):
        fe_beam.assemble(LENGTH, WIDTH, THICKNESS, YOUNGS_MODULUS, DENSITY, 0)
