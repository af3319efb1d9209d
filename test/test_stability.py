"""Stability margins against independent numbers (PHYSICS.md item 4)."""
import numpy as np
import pytest
from scipy.optimize import brentq

from ftrm_ros.model.closed_form import stationary_amplitude
from ftrm_ros.model.modes import build_modal_model
from ftrm_ros.model.motion import ConstantAcceleration, FourierDisturbance, HarmonicDisturbance, StageMotion
from ftrm_ros.model.params import BeamParams, Damping, ModelParams
from ftrm_ros.model.simulate import InitialConditions, simulate
from ftrm_ros.model.stability import margins

BETA_L = [1.875104069, 4.694091133, 7.854757438]


def model(zeta=0.0, forcing="corrected"):
    return build_modal_model(BeamParams(), ModelParams(num_modes=3, forcing=forcing, damping=Damping(zeta)))


@pytest.mark.parametrize("zeta", [0.0, 0.002])
def test_band_edges_where_the_exact_amplitude_reaches_the_tolerance(zeta):
    m = model(zeta)
    gamma, tol = 1e-5, 1e-3  # a narrow band, where the small-detuning half-width is accurate
    result = margins(m, [(gamma, m.omega[0], 0.0)], tolerance=tol)
    half = result.half_width[0]
    assert half > 0

    def excess(eps):
        return stationary_amplitude(m.omega[0], m.zeta[0], m.tip_participation[0], gamma, eps) - tol
    upper = brentq(excess, m.omega[0], m.omega[0] + 5.0)
    lower = brentq(excess, m.omega[0] - 5.0, m.omega[0])
    assert 0.5 * (upper - lower) == pytest.approx(half, rel=2e-2)
    inside = margins(m, [(gamma, m.omega[0] + 0.5 * half, 0.0)], tolerance=tol)
    outside = margins(m, [(gamma, m.omega[0] + 1.5 * half, 0.0)], tolerance=tol)
    assert inside.margin[0] == pytest.approx(-0.5 * half) and outside.margin[0] == pytest.approx(0.5 * half)
    assert inside.status(tol)[0] == "ERROR" and outside.status(tol)[0] in ("OK", "WARN")


def test_enough_damping_closes_the_band():
    m = model(0.2)
    result = margins(m, [(1e-5, m.omega[0], 0.0)], tolerance=1e-3)
    assert result.half_width[0] == 0.0 and result.margin[0] == 0.0
    assert result.predicted_amplitude[0] < 1e-3


def test_paper_eq30_as_printed():
    m = model(forcing="paper")
    gamma = 0.002
    result = margins(m, [(gamma, 20.0, 0.0)], criterion="paper_eq30")
    beta = np.array(BETA_L) / 0.575
    expected = 0.25 * (2.0 / beta) * m.omega * gamma  # σ = ±¼ (m_n/ρA)|ω_n|γ, m_n/ρA = 2/β_n
    np.testing.assert_allclose(result.half_width, expected, rtol=1e-8)
    np.testing.assert_allclose(result.margin, np.abs(20.0 - m.omega) - expected, rtol=1e-8)


def test_fourier_worst_harmonic_and_per_harmonic_figures():
    m = model(0.01)
    harmonics = [(0.001, 5.0, 0.0), (0.0005, m.omega[0] - 0.1, 0.0), (0.001, 200.0, 0.0)]
    result = margins(m, harmonics, tolerance=1e-3)
    assert result.worst_harmonic[0] == 1 and result.margin[0] < 0
    assert result.per_harmonic_margin.shape == (3, 3)
    for j, (g, eps, _) in enumerate(harmonics):
        np.testing.assert_allclose(result.per_harmonic_amplitude[j],
                                   np.abs(m.tip_participation) * g * eps**2
                                   / np.sqrt((m.omega**2 - eps**2) ** 2 + (2 * m.zeta * m.omega * eps) ** 2))


def test_criterion_agrees_with_simulated_stationary_amplitude():
    """A second method: simulate to steady state inside and outside the band."""
    m = model(0.02)
    gamma, tol = 2e-4, 2e-3
    half = margins(m, [(gamma, m.omega[0], 0.0)], tolerance=tol).half_width[0]
    for eps, inside in ((m.omega[0] + 0.5 * half, True), (m.omega[0] + 2.0 * half, False)):
        run = simulate(StageMotion(ConstantAcceleration(0.0), HarmonicDisturbance(gamma, eps)), 60.0,
                       modal_model=m, initial=InitialConditions(0.0, 0.0))
        tail = run.mode_tip[0, run.t > 45.0]
        assert (0.5 * (tail.max() - tail.min()) > tol) == inside
        assert (margins(m, [(gamma, eps, 0.0)], tolerance=tol).margin[0] < 0) == inside


def test_large_deflection_flag_of_the_paper_case():
    near = simulate(StageMotion(ConstantAcceleration(0.1), HarmonicDisturbance(0.001, 15.0)), 10.0)
    far = simulate(StageMotion(ConstantAcceleration(0.1), HarmonicDisturbance(0.001, 5.0)), 10.0)
    assert near.large_deflection and np.abs(near.tip_deflection).max() > 0.05 * 0.575
    assert not far.large_deflection
