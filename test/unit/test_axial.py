"""Geometric stiffness, loaded frequencies and buckling (model/axial.py) against independent numbers:
Greenhill's Bessel-function root, Euler's tip-load column, and a shooting solution of the axially
loaded beam equation computed here with scipy alone (no assumed modes)."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.special import jv

from ftrm_ros.model.axial import build_axial_model, plane_beam
from ftrm_ros.model.errors import ParameterError
from ftrm_ros.model.params import BeamParams, Damping, ModelParams


def greenhill() -> float:
    """(ρA a L³/EI)_cr: the first zero z of J_{−1/3}, as ρA a L³/EI = (3z/2)² (Greenhill 1881)."""
    z = brentq(lambda z: jv(-1.0 / 3.0, z), 1.0, 2.5, xtol=1e-15)
    return (1.5 * z) ** 2


def tip_residual(beam: BeamParams, a: float, omega: float) -> float:
    """det of the tip conditions of EI w'''' − (N w')' = ρAΩ² w, N = (ρA(L − x) + M_t) a, clamped at 0.

    Tip (Hamilton's principle with the tip mass): w''(L) = 0 and EI w''' − N w' + M_t Ω² w = 0.
    Two solutions from x = 0 (w = w' = 0, (w'', w''') = (1, 0) and (0, 1)), DOP853 at rtol 1e-12.
    """
    ei, ra, length, mt = beam.flexural_rigidity, beam.mass_per_length, beam.length, beam.tip_mass

    def rhs(x, y):
        n, dn = (ra * (length - x) + mt) * a, -ra * a
        return [y[1], y[2], y[3], (dn * y[1] + n * y[2] + ra * omega**2 * y[0]) / ei]

    rows = []
    for start in ([0, 0, 1, 0], [0, 0, 0, 1]):
        w, w1, w2, w3 = solve_ivp(rhs, (0, length), start, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
        rows.append([w2, ei * w3 - mt * a * w1 + mt * omega**2 * w])
    return rows[0][0] * rows[1][1] - rows[0][1] * rows[1][0]


def shooting_frequency(beam, a, guess):
    return brentq(lambda om: tip_residual(beam, a, om), 0.97 * guess, 1.03 * guess, xtol=1e-13)


def test_self_weight_buckling_is_greenhill_and_a_ritz_bound():
    exact = greenhill()
    assert exact == pytest.approx(7.837347, abs=1e-6)
    values = [build_axial_model(BeamParams(), ModelParams(num_modes=n)).buckling_parameter() for n in (2, 5, 10, 20)]
    assert np.all(np.diff(values) < 0) and values[-1] > exact  # Rayleigh–Ritz: from above
    assert values[1] / exact - 1 < 5e-5
    assert values[-1] / exact - 1 < 1e-7


def test_buckling_parameter_is_dimensionless():
    other = BeamParams(length=1.3, width=0.05, thickness=0.004, youngs_modulus=7e10, density=2700.0)
    a = build_axial_model(other, ModelParams(num_modes=20))
    assert a.buckling_parameter() / greenhill() - 1 < 1e-7
    assert a.buckling_acceleration() == pytest.approx(
        a.buckling_parameter() * other.flexural_rigidity / (other.mass_per_length * other.length**3), rel=1e-14)


def test_a_dominant_tip_mass_buckles_like_eulers_column():
    beam = BeamParams(tip_mass=100.0)  # μ = 791
    model = build_axial_model(beam, ModelParams(num_modes=10))
    euler = math.pi**2 * beam.flexural_rigidity / (4 * beam.length**2)
    load = model.buckling_acceleration() * beam.tip_mass
    assert load / euler - 1 == pytest.approx(0.0, abs=1e-3)
    # Dinnik's rule: the distributed weight counts as 0.3 of itself at the tip.
    assert model.buckling_acceleration() * (beam.tip_mass + 0.3 * beam.beam_mass) / euler == pytest.approx(1, abs=1e-5)


@pytest.mark.parametrize("tip_mass", [0.0, 0.05])
def test_buckling_against_the_shooting_solution(tip_mass):
    beam = BeamParams(tip_mass=tip_mass)
    model = build_axial_model(beam, ModelParams(num_modes=20))
    guess = model.buckling_acceleration()
    # Ω = 0 is a root of the residual for every a; buckling is where the static problem is singular.
    exact = brentq(lambda a: tip_residual(beam, -a, 0.0), 0.95 * guess, 1.05 * guess, xtol=1e-12)
    assert guess / exact - 1 == pytest.approx(0.0, abs=2e-7)
    assert guess > exact


@pytest.mark.parametrize("tip_mass,a", [(0.0, 9.81), (0.0, -9.81), (0.0, 50.0), (0.05, 9.81), (0.05, -9.81)])
def test_loaded_frequencies_against_the_shooting_solution(tip_mass, a):
    beam = BeamParams(tip_mass=tip_mass)
    model = build_axial_model(beam, ModelParams(num_modes=20))
    omega = model.frequencies(a)
    for n in (0, 1):
        exact = shooting_frequency(beam, a, omega[n])
        assert omega[n] / exact - 1 == pytest.approx(0.0, abs=1e-8)


def test_the_paper_beam_hanging_stiffens_and_standing_softens():
    model = build_axial_model(BeamParams(), ModelParams(num_modes=20))
    unloaded = model.modal.omega[0]
    hanging, standing = model.frequencies(9.81)[0], model.frequencies(-9.81)[0]
    assert unloaded == pytest.approx(15.3788, abs=1e-4)
    assert hanging == pytest.approx(16.2264, abs=1e-4) and standing == pytest.approx(14.4809, abs=1e-4)
    # The first-order (Rayleigh) shift Ω² ≈ ω² + a Ĝ_11 with Ĝ_11 = G_11/M_1.
    assert hanging**2 - unloaded**2 == pytest.approx(9.81 * model.geometric[0, 0] / model.mass[0], rel=1e-3)


def test_geometric_stiffness_is_symmetric_positive_definite_and_exact_in_tip_frame():
    model = build_axial_model(BeamParams(tip_mass=0.05), ModelParams(num_modes=8))
    g = model.geometric
    assert np.array_equal(g, g.T)
    assert np.linalg.eigvalsh(g).min() > 0
    # Ĝ = D M⁻¹ G D⁻¹ has the same spectrum as M⁻¹G.
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(model.geometric_tip).real),
                               np.sort(np.linalg.eigvals(g / model.mass[:, None]).real), rtol=1e-10)


def test_the_width_plane_is_the_same_code_with_b_and_h_swapped():
    beam = BeamParams()
    thick = build_axial_model(beam, ModelParams(num_modes=10))
    wide = build_axial_model(beam, ModelParams(num_modes=10), plane="width")
    ratio = beam.width / beam.thickness
    np.testing.assert_allclose(wide.modal.omega / thick.modal.omega, ratio, rtol=1e-12)
    assert wide.buckling_acceleration() / thick.buckling_acceleration() == pytest.approx(ratio**2, rel=1e-10)
    assert plane_beam(beam, "width").second_moment == pytest.approx(beam.thickness * beam.width**3 / 12, rel=1e-14)


def test_bad_input_is_named():
    model = build_axial_model()
    with pytest.raises(ParameterError, match="axial.plane"):
        plane_beam(BeamParams(), "diagonal")
    with pytest.raises(ParameterError, match=r"axial.acceleration = -100.*buckling load"):
        model.frequencies(-100.0)
    with pytest.raises(ParameterError, match="model.forcing"):
        build_axial_model(model=ModelParams(forcing="paper"))


@pytest.mark.parametrize("a", [9.81, -9.81, 50.0])
@pytest.mark.parametrize("zeta, rtol", [(0.0, 1e-9), (0.02, 1e-4)])
def test_loaded_modes_sum_to_the_coupled_frequency_response(a, zeta, rtol):
    """The stationary tip response to a transverse base shake γ e^{iεt}, from the coupled
    equations (W + aĜ − ε² + iεC) η = p γ ε² solved directly (a second method), equals the sum over
    ``loaded_modes``' modes of p_n γ ε² / (Ω_n² − ε² + 2iζ_nΩ_nε): to rounding without damping (1e-9
    at 0.1 % from a resonance), to 1e-4 with 2 % damping (the coupling its diagonal damping leaves out, second
    order in ζ); its first frequency is
    the loaded one of the published values (16.2264 hanging, 14.4809 standing)."""
    model = build_axial_model(BeamParams(), ModelParams(num_modes=5, damping=Damping(zeta)))
    loaded = model.loaded_modes(a)
    m = model.modal
    for eps in (5.0, 0.999 * loaded.omega[0], 40.0, 1.001 * loaded.omega[1], 300.0):
        coupled = np.diag(m.omega**2) + a * model.geometric_tip - eps**2 * np.eye(m.num_modes) \
            + 1j * eps * np.diag(2.0 * m.zeta * m.omega)
        direct = np.linalg.solve(coupled, m.tip_participation * eps**2).sum()
        modal = np.sum(loaded.tip_participation * eps**2
                       / (loaded.omega**2 - eps**2 + 2j * loaded.zeta * loaded.omega * eps))
        assert abs(modal - direct) <= rtol * abs(direct), eps
    if a == 9.81:
        assert loaded.omega[0] == pytest.approx(16.2264, abs=2e-3)  # 5 modes; 20 modes: 1e-4 above
    elif a == -9.81:
        assert loaded.omega[0] == pytest.approx(14.4809, abs=2e-3)


def test_loaded_modes_without_load_are_the_unloaded_modes_and_past_buckling_are_refused():
    model = build_axial_model(BeamParams(), ModelParams(num_modes=5, damping=Damping(0.01)))
    loaded = model.loaded_modes(0.0)
    np.testing.assert_allclose(loaded.omega, model.modal.omega, rtol=1e-13)
    np.testing.assert_allclose(loaded.zeta, model.modal.zeta, rtol=1e-12)
    np.testing.assert_allclose(loaded.tip_participation, model.modal.tip_participation, rtol=1e-12)
    with pytest.raises(ParameterError, match="buckling"):
        model.loaded_modes(-1.01 * model.buckling_acceleration())
