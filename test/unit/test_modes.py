"""Modes of the clamped-free arm against theory (docs/model.md "Correct equations")."""
import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss
from scipy.integrate import quad
from scipy.optimize import brentq

from ftrm_ros.model.modes import build_modal_model, exact_static_tip_deflection, wavenumbers
from ftrm_ros.model.params import BeamParams, ModelParams

# Clamped-free βL roots (Blevins, Formulas for Natural Frequency and Mode Shape, Table 8-1).
TABLE_ROOTS = [1.875104069, 4.694091133, 7.854757438, 10.99554073, 14.13716839, 17.27875953]


def gauss(length, points=512):
    nodes, weights = leggauss(points)
    return 0.5 * length * (nodes + 1), 0.5 * length * weights


def test_wavenumbers_match_table():
    np.testing.assert_allclose(wavenumbers(6), TABLE_ROOTS, rtol=2e-9)


def test_high_wavenumbers_approach_asymptote():
    lam = wavenumbers(20)
    # λ_n → (n − ½)π with the gap shrinking like e^{−λ}.
    assert abs(lam[-1] - 19.5 * np.pi) < 1e-12
    np.testing.assert_allclose(np.diff(lam)[5:], np.pi, atol=1e-6)


@pytest.mark.parametrize("mu", [0.5, 2.0])
def test_tip_mass_frequency_equation(mu):
    def textbook(lam):  # docs/model.md, unscaled
        return 1 + np.cos(lam) * np.cosh(lam) + mu * lam * (np.cos(lam) * np.sinh(lam) - np.sin(lam) * np.cosh(lam))
    grid = np.linspace(0.01, 12.0, 5000)
    vals = textbook(grid)
    roots = [brentq(textbook, a, b, xtol=1e-14) for a, b, va, vb in zip(grid, grid[1:], vals, vals[1:]) if va * vb < 0]
    np.testing.assert_allclose(wavenumbers(len(roots), mass_ratio=mu), roots, rtol=1e-10)


def test_tip_mass_lowers_frequencies_and_modes_are_mass_orthogonal():
    plain = BeamParams()
    beam = BeamParams(tip_mass=0.1)
    m = build_modal_model(beam, ModelParams(num_modes=8))
    assert np.all(m.omega < build_modal_model(plain, ModelParams(num_modes=8)).omega)
    x, w = gauss(beam.length)
    phi = m.shape(x)
    tip = m.shape(np.array([beam.length]))[:, 0]
    gram = beam.mass_per_length * (phi * w) @ phi.T + beam.tip_mass * np.outer(tip, tip)
    off = gram - np.diag(np.diag(gram))
    assert np.abs(off).max() < 1e-10 * np.diag(gram).max()


def test_stable_shapes_orthonormal_to_mode_20():
    beam = BeamParams()
    m = build_modal_model(beam, ModelParams(num_modes=20))
    x, w = gauss(beam.length, 700)
    phi = m.shape(x)
    gram = (phi * w) @ phi.T / beam.length
    np.testing.assert_allclose(gram, np.eye(20), atol=1e-11)
    # Clamped root and the classic tip value ±2 of the normalised shape.
    np.testing.assert_allclose(m.shape(np.array([0.0]))[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(m.shape(np.array([beam.length]))[:, 0], 2.0 * (-1.0) ** np.arange(20), rtol=1e-11)


def test_textbook_form_loses_digits_where_stable_form_does_not():
    beam = BeamParams()
    m = build_modal_model(beam, ModelParams(num_modes=20))
    lam = m.wavenumber_L[-1]
    beta = lam / beam.length
    sig = (np.cosh(lam) + np.cos(lam)) / (np.sinh(lam) + np.sin(lam))
    x = np.array([beam.length])
    textbook = np.cosh(beta * x) - np.cos(beta * x) - sig * (np.sinh(beta * x) - np.sin(beta * x))
    stable = m.shape(x)[-1]
    assert abs(stable[0] - 2.0 * (-1) ** 19) < 1e-11
    assert abs(textbook[0] - stable[0]) > 1e-6  # the cancellation the stable form avoids


def test_tip_participations_sum_to_one():
    m = build_modal_model(BeamParams(), ModelParams(num_modes=40))
    partial = np.cumsum(m.tip_participation)
    # An alternating series: the mean of consecutive partial sums converges much faster.
    mean = 0.5 * (partial[1:] + partial[:-1])
    assert abs(mean[-1] - 1.0) < 5e-4
    assert abs(mean[-1] - 1.0) < 0.2 * abs(mean[8] - 1.0)  # error falls like 1/n²
    assert abs(partial[-1] - 1.0) < abs(partial[9] - 1.0) < abs(partial[1] - 1.0)


def test_static_tip_deflection_five_modes():
    beam = BeamParams()
    m = build_modal_model(beam, ModelParams(num_modes=5))
    exact = -beam.mass_per_length * 0.1 * beam.length**4 / (8 * beam.flexural_rigidity)
    assert exact == pytest.approx(exact_static_tip_deflection(beam, 0.1), rel=1e-15)
    assert m.static_tip_deflection(0.1) == pytest.approx(exact, rel=1e-4)


def test_static_tip_deflection_with_tip_mass():
    beam = BeamParams(tip_mass=0.05)
    m = build_modal_model(beam, ModelParams(num_modes=12))
    exact = -(beam.mass_per_length * beam.length**4 / 8 + 0.05 * beam.length**3 / 3) * 0.1 / beam.flexural_rigidity
    assert m.static_tip_deflection(0.1) == pytest.approx(exact, rel=1e-4)


def test_paper_forcing_off_by_integral_of_printed_shape_squared():
    beam = BeamParams()
    corrected = build_modal_model(beam, ModelParams(num_modes=5))
    paper = build_modal_model(beam, ModelParams(num_modes=5, forcing="paper"))
    for i, lam in enumerate(corrected.wavenumber_L):
        b, L = lam / beam.length, beam.length
        k = (np.sin(b * L) + np.sinh(b * L)) / (np.cos(b * L) + np.cosh(b * L))

        def printed(x):  # Eq. 4 exactly as printed
            return np.sin(b * x) - np.sinh(b * x) - k * (np.cos(b * x) - np.cosh(b * x))
        integral_sq = quad(lambda x: printed(x) ** 2, 0, L, epsabs=1e-13, limit=200)[0]
        integral = quad(printed, 0, L, epsabs=1e-13, limit=200)[0]
        assert integral == pytest.approx(2 / b, rel=1e-9)  # docs/model.md: m_i/ρA = 2/β_i
        assert paper.tip_participation[i] / corrected.tip_participation[i] == pytest.approx(integral_sq, rel=1e-9)
    np.testing.assert_allclose(paper.shape_integral_paper, [1.067, 0.554, 0.576, 0.575, 0.575], atol=6e-4)
    # The paper's static tip comes out 7.4 % too large (docs/model.md item 1).
    assert paper.static_tip_deflection(0.1) / corrected.static_tip_deflection(0.1) == pytest.approx(1.074, abs=1e-3)


def test_first_natural_frequency_of_the_paper_beam():
    beam = BeamParams()
    omega1 = 1.875104069**2 / beam.length**2 * np.sqrt(beam.youngs_modulus * beam.thickness**2 / (12 * beam.density))
    m = build_modal_model(beam)
    assert m.omega[0] == pytest.approx(omega1, rel=1e-9)
    assert m.omega[0] == pytest.approx(15.38, abs=0.005)
