"""The modal simulator against an independent method: the finite-element oracle.

``ftrm_ros.validation.fe_beam`` discretises the same beam with Hermite cubic Euler–Bernoulli
elements (consistent mass, clamped base moving, tip mass and rotary inertia) and integrates with
Newmark average acceleration: different spatial basis, different time integrator. The tolerances
are set from convergence studies, never from the code under test:

- Frequencies (bench/fe_convergence.py table 1; test_fe_beam.py): consistent-mass FE is a
  Rayleigh–Ritz method, so ω_FE ≥ ω, and ω_FE/ω − 1 ≈ (β_n L/N)⁴/1440 (observed order 4.0):
  at N = 40 from 3.4e-9 (mode 1) to 1.1e-5 (mode 5). The oracle's author recommends rtol 2e-5.
- Tip participations: error ≈ 2 × the frequency error (the eigenvalue error), bound 2.5 × it.
- Tip history, paper case (a = 0.1 m/s², γ = 1 mm, ε = 5 rad/s, w(L,0) = −1 mm, ẇ(L,0) = 1 mm/s,
  2 s; bench/fe_convergence.py tables 2–3, and here with a 1 ms output grid, N = 32):
  max|w_FE − w_modal| = 3.7e-7 m (4 substeps), 1.5e-7 (8), 5.0e-8 (16), 3.6e-8 (32): Newmark's
  O(dt²) error until the floor of the FE mesh (9.7e-9 m at N = 32) and the five-mode truncation
  (1.5e-5 of the static deflection beyond mode 5, table 4). Tolerance for 16 substeps: 2e-7 m.
- Damped near-resonance case (ε = 15 rad/s, 2.5 % below ω_1; Rayleigh α = 2·0.02·ω_1 1/s,
  β = 1e-5 s; 3 s; amplitude 22 mm), study run for this test: 2.2e-6 m (2 substeps), 5.6e-7 (4),
  1.5e-7 (8), 5.7e-8 (16); FE with 64 substeps against the modal model: 3.2e-8. Order 2, so for
  8 substeps the tolerance is 3e-7 m (2 × observed).
"""
import numpy as np
import pytest

from ftrm_ros.model.modes import build_modal_model
from ftrm_ros.model.motion import ConstantAcceleration, HarmonicDisturbance, StageMotion
from ftrm_ros.model.params import BeamParams, Damping, ModelParams
from ftrm_ros.model.simulate import simulate
from ftrm_ros.validation import fe_beam

BEAM = BeamParams()  # the paper's steel strip
OUTPUT_STEP = 1e-3


def fe_model(n_elements: int, tip_mass: float = 0.0, tip_rotary_inertia: float = 0.0) -> fe_beam.FEModel:
    return fe_beam.assemble(BEAM.length, BEAM.width, BEAM.thickness, BEAM.youngs_modulus, BEAM.density,
                            n_elements, tip_mass, tip_rotary_inertia)


def hermite_bound(wavenumber_l: np.ndarray, n_elements: int) -> np.ndarray:
    """Leading-order relative frequency error of Hermite cubic consistent-mass elements."""
    return (np.asarray(wavenumber_l) / n_elements) ** 4 / 1440.0


TIP_CASES = [(0.0, 0.0), (0.5 * BEAM.beam_mass, 0.0), (0.05, 1e-4)]  # (M_t [kg], J_t [kg m²])


@pytest.mark.parametrize("tip_mass, tip_rotary_inertia", TIP_CASES)
def test_frequencies_match_fe(tip_mass, tip_rotary_inertia):
    beam = BeamParams(tip_mass=tip_mass, tip_rotary_inertia=tip_rotary_inertia)
    modal = build_modal_model(beam, ModelParams(num_modes=5))
    n_elements = 40
    fe = fe_beam.natural_frequencies(fe_model(n_elements, tip_mass, tip_rotary_inertia), 5)
    error = fe / modal.omega - 1.0
    assert np.all(error > -1e-10), error  # Rayleigh–Ritz upper bound
    assert np.all(error < 2e-5), error
    assert np.all(error <= 1.05 * hermite_bound(modal.wavenumber_L, n_elements) + 1e-10), error


@pytest.mark.parametrize("tip_mass, tip_rotary_inertia", TIP_CASES)
def test_tip_participations_match_fe(tip_mass, tip_rotary_inertia):
    """Observed at N = 40: ≈ 2 × the frequency error without rotary inertia (up to 2.1e-5 for
    mode 5; bound 2.5 × (βL/N)⁴/1440, as in test_fe_beam.py), and with
    J_t = 1e-4 kg m² up to 4.6e-6 (mode 4), converging at order 4 toward the modal value
    (N = 20, 40, 80: 7.4e-5, 4.6e-6, 2.9e-7), so rtol 2e-5 there."""
    beam = BeamParams(tip_mass=tip_mass, tip_rotary_inertia=tip_rotary_inertia)
    modal = build_modal_model(beam, ModelParams(num_modes=5))
    sizes = (40,) if tip_rotary_inertia == 0.0 else (20, 40)
    relative = {n: np.abs(fe_beam.tip_participation(fe_model(n, tip_mass, tip_rotary_inertia), 5)
                          / modal.tip_participation - 1.0) for n in sizes}
    if tip_rotary_inertia == 0.0:
        assert np.all(relative[40] < 2.5 * hermite_bound(modal.wavenumber_L, 40) + 1e-10), relative[40]
        return
    assert np.all(relative[40] < 2e-5), relative[40]
    resolved = relative[40] > 1e-8  # above the round-off floor
    order = np.log2(relative[20][resolved] / relative[40][resolved])
    assert np.all((order > 3.5) & (order < 4.5)), order


def paper_case_tip(eps: float, duration: float, model: ModelParams):
    motion = StageMotion(ConstantAcceleration(0.1), HarmonicDisturbance(0.001, eps))
    return simulate(motion, duration, OUTPUT_STEP, model=model)


def base_acceleration(eps: float):
    return lambda t: 0.1 - 0.001 * eps**2 * np.sin(eps * t)


def test_paper_case_tip_history_matches_fe():
    trajectory = paper_case_tip(5.0, 2.0, ModelParams())
    fe = fe_beam.simulate(fe_model(32), trajectory.t, base_acceleration(5.0), -1e-3, 1e-3, substeps=16)
    assert np.max(np.abs(trajectory.tip_deflection - fe)) < 2e-7
    assert np.max(np.abs(fe)) > 1e-3  # 1.14 mm: the tolerance is 2e-4 of the signal


def test_damped_near_resonance_tip_history_matches_fe():
    omega_1 = build_modal_model(BEAM).omega[0]
    alpha, beta = 2 * 0.02 * omega_1, 1e-5
    trajectory = paper_case_tip(15.0, 3.0, ModelParams(damping=Damping(rayleigh_mass=alpha, rayleigh_stiffness=beta)))
    fe = fe_beam.simulate(fe_model(32), trajectory.t, base_acceleration(15.0), -1e-3, 1e-3,
                          rayleigh=(alpha, beta), substeps=8)
    assert np.max(np.abs(trajectory.tip_deflection - fe)) < 3e-7
    assert np.max(np.abs(fe)) > 0.02  # a 22 mm near-resonance beat, damped


def test_paper_forcing_fails_the_oracle():
    """The paper's Eq. 16 forcing (m_n/ρA without ∫φ²) is off by 1e-4 m on a 1.1 mm signal:
    over 500 × the tolerance the corrected model meets."""
    trajectory = paper_case_tip(5.0, 2.0, ModelParams(forcing="paper"))
    fe = fe_beam.simulate(fe_model(16), trajectory.t, base_acceleration(5.0), -1e-3, 1e-3, substeps=4)
    assert np.max(np.abs(trajectory.tip_deflection - fe)) > 5e-5
