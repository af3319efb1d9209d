"""The axially loaded arm: the assumed-modes model (``ftrm_ros.model.axial``, ``floquet``,
``parametric``) against the independent finite-element oracle (``ftrm_ros.validation.fe_axial``:
Hermite-cubic elements, consistent geometric stiffness, monodromy by DOP853), written without the
modal code. Issue 12's bar: exponents within 1 %, tongue edges within 0.01 rad/s, simulated growth
within 2 % of the exponent; both are far inside it (the models converge to the same continuum).
"""
import math

import numpy as np
import pytest

from ftrm_ros.model.axial import build_axial_model
from ftrm_ros.model.floquet import HillSystem, characteristic_exponent, tongue
from ftrm_ros.model.motion import ConstantAcceleration, StageMotion
from ftrm_ros.model.parametric import AxialLoad, simulate_parametric
from ftrm_ros.model.params import BeamParams, ModelParams
from ftrm_ros.model.simulate import InitialConditions
from ftrm_ros.validation import fe_axial

G = 9.81


@pytest.fixture(scope="module")
def modal():
    return build_axial_model(BeamParams(), ModelParams(num_modes=5))


@pytest.fixture(scope="module")
def fe():
    model = fe_axial.assemble_axial(**fe_axial.PAPER_BEAM, n_elements=32)
    return model, fe_axial.reduce_to_modes(model, 6)


@pytest.mark.parametrize("a0", [0.0, G, -G, 40.0, -60.0])
def test_static_frequencies_under_axial_load_agree(a0):
    """Both converge to the continuum from above (Ritz bounds): 12 assumed modes and 64 elements
    agree to 1e-6 from buckling-near compression (−60 of −86 m/s²) to strong tension. With the
    node's 5 modes the truncation shows near buckling (3e-5 on ω₁ at −60 m/s², 3e-7 at ±g)."""
    fine = fe_axial.assemble_axial(**fe_axial.PAPER_BEAM, n_elements=64)
    theirs = fe_axial.static_frequencies(fine, a0, 3)
    np.testing.assert_allclose(build_axial_model(BeamParams(), ModelParams(num_modes=12)).frequencies(a0)[:3],
                               theirs, rtol=1e-6)
    five = build_axial_model(BeamParams(), ModelParams(num_modes=5)).frequencies(a0)[:3]
    np.testing.assert_allclose(five, theirs, rtol=4e-5 if a0 < -40 else 4e-6)


def test_buckling_load_agrees(modal, fe):
    model, _ = fe
    assert modal.buckling_acceleration() == pytest.approx(fe_axial.buckling_acceleration(model), rel=1e-4)
    assert modal.buckling_parameter() == pytest.approx(7.837347, rel=1e-4)  # Greenhill


@pytest.mark.parametrize(("gamma", "a0"), [(0.001, 0.0), (0.003, 0.0), (0.001, G), (0.003, -G)])
def test_floquet_exponent_at_the_principal_resonance_agrees_within_1_percent(modal, fe, gamma, a0):
    _, system = fe
    eps = 2.0 * modal.frequencies(a0)[0]
    a1 = gamma * eps**2
    ours = characteristic_exponent(HillSystem.from_axial(modal), a0, a1, eps)
    theirs = fe_axial.floquet_exponent(system, a0, a1, eps)
    assert theirs > 0.03
    assert ours == pytest.approx(theirs, rel=0.01)
    assert abs(ours - theirs) < 1e-5 * theirs + 1e-9  # in fact far closer than the bar


def test_no_growth_five_percent_off_the_tongue_in_either_model(modal, fe):
    _, system = fe
    eps = 1.05 * 2.0 * modal.frequencies(0.0)[0]
    a1 = 0.003 * eps**2
    assert characteristic_exponent(HillSystem.from_axial(modal), 0.0, a1, eps) < 1e-10
    assert fe_axial.floquet_exponent(system, 0.0, a1, eps) < 1e-10


@pytest.mark.parametrize("gamma", [0.001, 0.003])
def test_principal_tongue_edges_agree_within_a_hundredth_of_a_rad_per_s(modal, fe, gamma):
    _, system = fe
    ours = tongue(HillSystem.from_axial(modal), 0.0, gamma, modes=(1, 1), order=1, kind="displacement")
    lo, hi = fe_axial.tongue_edges(system, 0.0, 0.0, mode=0, order=1, ripple=gamma)
    assert ours is not None
    assert abs(ours.lower - lo) < 0.01 and abs(ours.upper - hi) < 0.01
    assert abs(ours.lower - lo) < 1e-4 and abs(ours.upper - hi) < 1e-4  # the models' actual gap
    assert lo < ours.center < hi


def test_simulated_growth_inside_the_tongue_matches_the_fe_exponent(modal, fe):
    """A time simulation of the modal model (Magnus sub-steps) grows like e^{μt} with the FE
    oracle's μ: the slope of the log of the envelope of the first mode over 60 s."""
    _, system = fe
    eps = 2.0 * modal.frequencies(0.0)[0]
    gamma = 0.003
    mu = fe_axial.floquet_exponent(system, 0.0, gamma * eps**2, eps)
    motion = StageMotion(ConstantAcceleration(0.0))  # no transverse forcing: the arm vibrates freely
    run = simulate_parametric(motion, 60.0, 1e-3, axial=AxialLoad.ripple(gamma, eps),
                              model=ModelParams(num_modes=3),
                              initial=InitialConditions(tip_deflection=-0.001, tip_velocity=0.0))
    t = run.t
    w = run.tip_deflection
    period = 2.0 * math.pi / modal.frequencies(0.0)[0]
    # The envelope: the max |w| over each vibration period, regressed on the period's midpoint.
    edges = np.arange(10.0, 60.0, period)
    peaks = [np.abs(w[(t >= a) & (t < a + period)]).max() for a in edges[:-1]]
    slope = np.polyfit(edges[:-1] + period / 2, np.log(peaks), 1)[0]
    assert slope == pytest.approx(mu, rel=0.02)
