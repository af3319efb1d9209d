"""The axial-excitation FE oracle (ftrm_ros.validation.fe_axial) against published and closed forms.

References: Greenhill's heavy column (Timoshenko & Gere, Theory of Elastic Stability, §2.10:
q L³/EI = 7.837, the root (9/4) z² of J_{−1/3}(z) = 0), Euler's clamped-free column
P_cr = π²EI/(4L²), the clamped-free roots β_n L of 1 + cos βL cosh βL = 0, first-order
perturbation of ω² with the analytic mode shape, Liouville's formula, and the Mathieu
characteristic values a_k(q), b_k(q) of scipy.special for the single-mode reduction.
"""
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq
from scipy.special import jv, mathieu_a, mathieu_b

from ftrm_ros.validation import fe_axial

BEAM = fe_axial.PAPER_BEAM
LENGTH = BEAM["length"]
FLEXURAL_RIGIDITY = BEAM["youngs_modulus"] * BEAM["width"] * BEAM["thickness"] ** 3 / 12.0
MASS_PER_LENGTH = BEAM["density"] * BEAM["width"] * BEAM["thickness"]
CLAMPED_FREE_BETA_L = np.array([1.875104069, 4.694091133, 7.854757438, 10.99554073])
GREENHILL_PRINTED = 7.837  # Timoshenko & Gere, to the printed 4 digits


def model(n_elements: int, tip_mass: float = 0.0, **options):
    """The paper's beam with the module's default quadrature unless options say otherwise."""
    return fe_axial.assemble_axial(**BEAM, n_elements=n_elements, tip_mass=tip_mass, **options)


def greenhill() -> float:
    """(9/4) z², z the first positive zero of J_{−1/3}."""
    zero = brentq(lambda z: jv(-1.0 / 3.0, z), 1.0, 3.0, xtol=1e-15)
    return 2.25 * zero**2


def exact_omega(beta_l):
    return (np.asarray(beta_l) / LENGTH) ** 2 * np.sqrt(FLEXURAL_RIGIDITY / MASS_PER_LENGTH)


def analytic_g11() -> float:
    """∫(L − x) φ′² dx / ∫ φ² dx for the first analytic clamped-free mode (Ĝ_11 of Eq. A4)."""
    beta = CLAMPED_FREE_BETA_L[0] / LENGTH
    bl = CLAMPED_FREE_BETA_L[0]
    sigma = (np.cosh(bl) + np.cos(bl)) / (np.sinh(bl) + np.sin(bl))
    shape = lambda x: np.cosh(beta * x) - np.cos(beta * x) - sigma * (np.sinh(beta * x) - np.sin(beta * x))
    slope = lambda x: beta * (np.sinh(beta * x) + np.sin(beta * x) - sigma * (np.cosh(beta * x) - np.cos(beta * x)))
    numerator = quad(lambda x: (LENGTH - x) * slope(x) ** 2, 0.0, LENGTH, epsabs=0, epsrel=1e-13)[0]
    return numerator / quad(lambda x: shape(x) ** 2, 0.0, LENGTH, epsabs=0, epsrel=1e-13)[0]


def observed_order(errors) -> np.ndarray:
    errors = np.abs(np.asarray(errors))
    return np.log2(errors[:-1] / errors[1:])


def test_self_weight_buckling_is_greenhills_7837():
    exact = greenhill()
    assert exact == pytest.approx(GREENHILL_PRINTED, abs=5e-4)
    assert fe_axial.self_weight_buckling_parameter(model(32)) == pytest.approx(exact, rel=1e-7)


def test_self_weight_buckling_converges_at_fourth_order_from_above():
    errors = [fe_axial.self_weight_buckling_parameter(model(n)) - greenhill() for n in (4, 8, 16)]
    assert min(errors) > 0.0
    assert observed_order(errors) == pytest.approx([4.0, 4.0], abs=0.15)


def test_dominant_tip_mass_buckles_at_euler_load():
    tip_mass = 1e9 * MASS_PER_LENGTH * LENGTH
    euler = np.pi**2 * FLEXURAL_RIGIDITY / (4.0 * LENGTH**2)
    errors = [tip_mass * fe_axial.buckling_acceleration(model(n, tip_mass)) / euler - 1.0 for n in (2, 4, 8)]
    assert errors[-1] == pytest.approx(0.0, abs=3e-6)
    assert observed_order(errors) == pytest.approx([4.0, 4.0], abs=0.3)


def test_unloaded_frequencies_are_the_clamped_free_roots():
    omega = fe_axial.static_frequencies(model(32), 0.0, 4)
    bound = 2.0 * (CLAMPED_FREE_BETA_L / 32) ** 4 / 1440.0 + 1e-9
    error = omega / exact_omega(CLAMPED_FREE_BETA_L) - 1.0
    assert np.all(np.abs(error) <= bound), (error, bound)


def test_frequency_converges_at_fourth_order():
    exact = exact_omega(CLAMPED_FREE_BETA_L[0])
    errors = [fe_axial.static_frequencies(model(n), 0.0, 1)[0] - exact for n in (4, 8, 16)]
    assert observed_order(errors) == pytest.approx([4.0, 4.0], abs=0.15)


def test_axial_load_shifts_omega_squared_by_the_analytic_rayleigh_quotient():
    """d(ω₁²)/da at a = 0 is ∫N̂ φ′²/∫ρAφ² (first-order perturbation): tension stiffens."""
    fe = model(32)
    step = 0.05
    upper, lower = (fe_axial.static_frequencies(fe, a, 1)[0] ** 2 for a in (step, -step))
    slope = (upper - lower) / (2.0 * step)
    assert slope == pytest.approx(analytic_g11(), rel=1e-5)
    assert fe_axial.reduce_to_modes(fe, 1).geometric[0, 0] == pytest.approx(analytic_g11(), rel=1e-6)


def test_constant_force_element_matches_the_textbook_geometric_stiffness():
    le, force = 0.07, 3.0
    textbook = force / (30.0 * le) * np.array([
        [36.0, 3 * le, -36.0, 3 * le],
        [3 * le, 4 * le**2, -3 * le, -le**2],
        [-36.0, -3 * le, 36.0, -3 * le],
        [3 * le, -le**2, -3 * le, 4 * le**2],
    ])
    np.testing.assert_allclose(fe_axial.element_geometric_stiffness(le, force, force), textbook,
                               rtol=1e-13, atol=1e-15)


def test_three_gauss_points_integrate_the_linear_force_exactly():
    le = 0.1
    exact = fe_axial.element_geometric_stiffness(le, 2.0, 0.5, points=8)
    np.testing.assert_allclose(fe_axial.element_geometric_stiffness(le, 2.0, 0.5, points=3), exact,
                               rtol=1e-13, atol=1e-14)
    assert not np.allclose(fe_axial.element_geometric_stiffness(le, 2.0, 0.5, points=2), exact,
                           rtol=1e-6, atol=0.0)
    assembled = model(8).geometric
    np.testing.assert_allclose(assembled, model(8, quadrature_points=8).geometric,
                               rtol=1e-12, atol=1e-12 * np.abs(assembled).max())


def mathieu_edges(omega, g, a1, order):
    """ε where a = 4ω²/ε² equals b_k(q) or a_k(q), q = 2 a1 g/ε² (η̈ + (ω² + a1 g cos εt) η = 0)."""
    def residual(eps, characteristic):
        return 4.0 * omega**2 / eps**2 - characteristic(order, 2.0 * a1 * g / eps**2)
    centre = 2.0 * omega / order
    low = brentq(residual, 0.7 * centre, centre, args=(mathieu_a,), xtol=1e-13)
    high = brentq(residual, centre, 1.3 * centre, args=(mathieu_b,), xtol=1e-13)
    return low, high


@pytest.mark.parametrize(("order", "a1"), [(1, 20.0), (2, 60.0)])
def test_single_mode_tongue_edges_are_mathieu_characteristic_values(order, a1):
    omega, g = 10.0, 1.0
    system = fe_axial.ModalSystem(np.array([omega]), np.array([[g]]))
    edges = fe_axial.tongue_edges(system, 0.0, a1, order=order)
    np.testing.assert_allclose(edges, mathieu_edges(omega, g, a1, order), rtol=1e-9)


def test_static_axial_load_shifts_the_tongue_with_the_loaded_frequency():
    omega, g, a0, a1 = 10.0, 1.0, 19.0, 20.0
    system = fe_axial.ModalSystem(np.array([omega]), np.array([[g]]))
    edges = fe_axial.tongue_edges(system, a0, a1)
    np.testing.assert_allclose(edges, mathieu_edges(np.sqrt(omega**2 + a0 * g), g, a1, 1), rtol=1e-9)


def test_growth_rate_at_the_principal_resonance_matches_first_order_theory():
    """μ = a1 Ĝ_11/(4ω₁) at ε = 2ω₁ to first order in a1 Ĝ_11/ω₁² (≈ 0.011 here)."""
    system = fe_axial.reduce_to_modes(model(16), 4)
    omega = exact_omega(CLAMPED_FREE_BETA_L[0])
    eps, gamma = 2.0 * omega, 1e-3
    expected = gamma * eps**2 * analytic_g11() / (4.0 * omega)
    assert fe_axial.floquet_exponent(system, 0.0, gamma * eps**2, eps) == pytest.approx(expected, rel=2e-3)
    detuned = fe_axial.floquet_exponent(system, 0.0, gamma * (1.05 * eps) ** 2, 1.05 * eps)
    assert detuned == pytest.approx(0.0, abs=1e-8)


def test_damped_monodromy_obeys_liouvilles_formula():
    system = fe_axial.reduce_to_modes(model(8), 3)
    zeta, eps = 0.02, 25.0
    determinant = np.linalg.det(fe_axial.monodromy(system, 1.0, 5.0, eps, zeta))
    expected = np.exp(-2.0 * zeta * system.omega.sum() * 2.0 * np.pi / eps)
    assert determinant == pytest.approx(expected, rel=1e-8)


@pytest.mark.parametrize("epsilon", [19.0, 20.0, 20.5, 22.0])
def test_damped_exponent_is_the_undamped_one_at_the_damped_frequency_minus_zeta_omega(epsilon):
    """One mode: x = e^{−ζωt} y turns the damped equation into the undamped one with ω²(1 − ζ²)."""
    omega, g, a1, zeta = 10.0, 1.0, 20.0, 0.01
    damped = fe_axial.ModalSystem(np.array([omega]), np.array([[g]]))
    shifted = fe_axial.ModalSystem(np.array([omega * np.sqrt(1.0 - zeta**2)]), np.array([[g]]))
    expected = fe_axial.floquet_exponent(shifted, 0.0, a1, epsilon) - zeta * omega
    assert fe_axial.floquet_exponent(damped, 0.0, a1, epsilon, zeta) == pytest.approx(expected, abs=1e-9)


def test_damping_narrows_the_tongue():
    system = fe_axial.ModalSystem(np.array([10.0]), np.array([[1.0]]))
    undamped = fe_axial.tongue_edges(system, 0.0, 20.0)
    damped = fe_axial.tongue_edges(system, 0.0, 20.0, damping_ratio=0.01)
    assert undamped[0] < damped[0] < damped[1] < undamped[1]


def test_compression_beyond_buckling_is_refused():
    fe = model(8)
    critical = fe_axial.buckling_acceleration(fe)
    assert fe_axial.static_frequencies(fe, -0.99 * critical, 1)[0] > 0.0
    with pytest.raises(ValueError, match="buckles the beam"):
        fe_axial.static_frequencies(fe, -1.01 * critical, 1)


def test_bad_arguments_are_refused():
    system = fe_axial.ModalSystem(np.array([10.0]), np.array([[1.0]]))
    with pytest.raises(ValueError, match="epsilon must be positive"):
        fe_axial.monodromy(system, 0.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="not inside a tongue"):
        fe_axial.tongue_edges(system, 0.0, 0.0)
    with pytest.raises(ValueError, match="points must be a positive integer"):
        fe_axial.element_geometric_stiffness(0.1, 1.0, 1.0, points=0)
