"""Stability margins against independent numbers (docs/model.md item 4)."""
import numpy as np
import pytest
from scipy.optimize import brentq

from ftrm_ros.model.closed_form import stationary_amplitude
from ftrm_ros.model.modes import build_modal_model
from ftrm_ros.model.motion import ConstantAcceleration, HarmonicDisturbance, StageMotion
from ftrm_ros.model.params import BeamParams, Damping, ModelParams
from ftrm_ros.model.simulate import InitialConditions, simulate
from ftrm_ros.model.stability import band_half_width, margins

BETA_L = [1.875104069, 4.694091133, 7.854757438]


def model(zeta=0.0, forcing="corrected"):
    return build_modal_model(BeamParams(), ModelParams(num_modes=3, forcing=forcing, damping=Damping(zeta)))


def exact_edges(m, mode, gamma, tol):
    """Where the stationary amplitude crosses W*, by root finding on the closed form."""
    def excess(eps):
        return stationary_amplitude(m.omega[mode], m.zeta[mode], m.tip_participation[mode], gamma, eps) - tol
    peak = m.omega[mode]
    return brentq(excess, 1e-6, peak), brentq(excess, peak, 50 * peak)


@pytest.mark.parametrize("zeta,gamma", [(0.0, 1e-5), (0.002, 1e-5), (0.0, 3e-4), (0.02, 3e-4)])
def test_margin_is_the_signed_distance_to_the_exact_band_edges(zeta, gamma):
    m = model(zeta)
    tol = 1e-3
    lo, hi = exact_edges(m, 0, gamma, tol)
    result = margins(m, [(gamma, m.omega[0], 0.0)], tolerance=tol)
    assert result.half_width[0] == pytest.approx(0.5 * (hi - lo), rel=1e-9)
    if gamma == 1e-5 and zeta == 0.0:  # narrow band: docs/model.md's small-detuning half-width holds
        assert result.half_width[0] == pytest.approx(band_half_width(m, gamma, tol)[0], rel=1e-3)
    for eps, expected in ((0.5 * (lo + hi), -min(0.5 * (hi - lo), 0.5 * (hi - lo))), (hi + 0.3, 0.3),
                          (lo - 0.2, 0.2), (lo + 0.01 * (hi - lo), -0.01 * (hi - lo))):
        got = margins(m, [(gamma, eps, 0.0)], tolerance=tol)
        assert got.margin[0] == pytest.approx(expected, rel=1e-7, abs=1e-9)
        assert (got.status(tol)[0] == "ERROR") == (expected < 0)


def test_paper_case_disturbance_at_5_rad_s_is_outside_the_band():
    """With γ = W* = 1 mm the small-detuning formula would call ε = 5 rad/s 'inside'."""
    m = model(0.0)
    result = margins(m, [(0.001, 5.0, 0.0)], tolerance=0.001)
    assert result.predicted_amplitude[0] < 0.25e-3
    assert result.margin[0] > 0
    assert band_half_width(m, 0.001, 0.001)[0] > abs(5.0 - m.omega[0])  # the approximation's verdict


def test_band_without_upper_edge_when_mode_participation_exceeds_tolerance():
    m = model(0.0)
    gamma = 0.002  # |p_1| γ = 3.1 mm > W* = 1 mm: shaking far above ω_1 still moves mode 1 by 3.1 mm
    result = margins(m, [(gamma, 500.0, 0.0)], tolerance=0.001)
    assert result.margin[0] < 0
    assert stationary_amplitude(m.omega[0], 0.0, m.tip_participation[0], gamma, 500.0) > 0.001


def test_enough_damping_closes_the_band():
    m = model(0.2)
    result = margins(m, [(1e-5, m.omega[0], 0.0)], tolerance=1e-3)
    assert result.half_width[0] == 0.0 and result.margin[0] == 0.0  # |ε − ω_1| with no band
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
    harmonics = [(0.0005, 5.0, 0.0), (0.0005, m.omega[0] - 0.1, 0.0), (0.0005, 200.0, 0.0)]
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


def test_undamped_band_edges_closed_form():
    """Undamped: W_n = W* at ε = ω_n √(W*/(W* ± |p_n|γ)) (no upper edge once |p_n|γ ≥ W*)."""
    from ftrm_ros.model.stability import band_edges
    m = model(0.0)
    p = np.abs(m.tip_participation)
    for gamma, tol in ((1e-3, 5e-3), (1e-3, 1e-2), (4e-3, 5e-3)):
        lo, hi = band_edges(m, gamma, tol)
        np.testing.assert_allclose(lo, m.omega * np.sqrt(tol / (tol + p * gamma)), rtol=1e-12)
        expected_hi = np.where(p * gamma < tol, m.omega * np.sqrt(tol / np.abs(tol - p * gamma)), np.inf)
        np.testing.assert_allclose(hi, expected_hi, rtol=1e-12)
