"""Floquet analysis (model/floquet.py) and the parametric time stepper (model/parametric.py) against
independent numbers: tabulated Mathieu characteristic values (scipy.special), DOP853 monodromies,
first-order perturbation theory of sum-type combination resonance, and the loaded free vibration
from an eigen-decomposition done here."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import eig
from scipy.special import mathieu_a, mathieu_b

from ftrm_ros.model.axial import build_axial_model
from ftrm_ros.model.errors import ParameterError
from ftrm_ros.model.floquet import (
    HillSystem,
    characteristic_exponent,
    floquet_margin,
    ince_strutt,
    monodromy,
    stability_indicator,
    tongue,
)
from ftrm_ros.model.motion import ConstantAcceleration, HarmonicDisturbance, Hold, StageMotion
from ftrm_ros.model.parametric import AxialLoad, ParametricTrajectory, simulate_parametric
from ftrm_ros.model.params import BeamParams, Damping, ModelParams
from ftrm_ros.model.simulate import InitialConditions, simulate

OMEGA, G_HAT = 15.0, 2.7  # a single mode: η̈ + (ω² + a(t) ĝ) η = 0


@pytest.fixture(scope="module")
def paper():
    axial = build_axial_model(BeamParams(), ModelParams(num_modes=5))
    return axial, HillSystem.from_axial(axial)


def mathieu_edges(order: int, q: float, omega2: float) -> tuple[float, float]:
    """ε of the tongue edges of η̈ + (Ω² + γε²ĝ cos εt)η = 0: τ = εt/2 gives Mathieu's
    y'' + (a − 2q cos 2τ) y = 0 with a = 4Ω²/ε², q = −2γĝ, so ε = 2Ω/√a at a = a_r(q), b_r(q)."""
    values = mathieu_a(order, q), mathieu_b(order, q)
    return tuple(sorted(2.0 * math.sqrt(omega2) / math.sqrt(v) for v in values))


@pytest.mark.parametrize("gamma,mean", [(0.001, 0.0), (0.02, 0.0), (0.05, 9.81), (0.1, -5.0)])
@pytest.mark.parametrize("order", [1, 2])
def test_single_mode_tongue_edges_are_mathieus(gamma, mean, order):
    system = HillSystem([OMEGA], [0.0], [[G_HAT]])
    found = tongue(system, mean, gamma, (1, 1), order, kind="displacement")
    lower, upper = mathieu_edges(order, 2.0 * G_HAT * gamma, OMEGA**2 + mean * G_HAT)
    assert found.lower / lower - 1 == pytest.approx(0.0, abs=1e-9)
    assert found.upper / upper - 1 == pytest.approx(0.0, abs=1e-9)


def test_fixed_acceleration_edges_sit_on_mathieu_curves():
    """At fixed a1, q = 2a1ĝ/ε² changes with ε; each edge must satisfy a = a_1(q) or b_1(q)."""
    system = HillSystem([OMEGA], [0.0], [[G_HAT]])
    a1 = 40.0
    found = tongue(system, 0.0, a1, (1, 1), 1, kind="acceleration")
    for eps, curve in ((found.lower, mathieu_a), (found.upper, mathieu_b)):
        q = 2.0 * a1 * G_HAT / eps**2
        assert 4.0 * OMEGA**2 / eps**2 == pytest.approx(curve(1, q), rel=1e-9)


def test_monodromy_matches_dop853_for_the_paper_beam(paper):
    _, system = paper
    n = system.num_modes
    eps, a0, a1 = 2.0 * system.omega[0], 9.81, 0.003 * (2.0 * system.omega[0]) ** 2

    def rhs(t, y):
        stiff = np.diag(system.omega**2) + (a0 + a1 * np.cos(eps * t)) * system.geometric
        x = y.reshape(2 * n, 2 * n)
        return np.vstack([x[n:], -stiff @ x[:n]]).ravel()

    ref = solve_ivp(rhs, (0, 2 * math.pi / eps), np.eye(2 * n).ravel(), method="DOP853",
                    rtol=1e-13, atol=1e-13).y[:, -1].reshape(2 * n, 2 * n)
    scale = np.concatenate([np.ones(n), system.omega])  # compare in (η, η̇/ω)
    got = monodromy(system, a0, a1, eps)
    assert np.abs((got - ref) / scale[:, None] * scale[None, :]).max() < 1e-9


def test_the_paper_beams_principal_tongue(paper):
    """Mathieu's first-order growth at the tongue's center, μ = qε/4 = γĝ_11ω_1, and stability 5 % off."""
    _, system = paper
    w1, g11 = system.omega[0], system.geometric[0, 0]
    for gamma in (0.001, 0.003):
        mu = characteristic_exponent(system, 0.0, gamma * (2 * w1) ** 2, 2 * w1)
        assert mu == pytest.approx(gamma * g11 * w1, rel=1e-3)
        for off in (0.95, 1.05):
            eps = 2 * w1 * off
            assert abs(characteristic_exponent(system, 0.0, gamma * eps**2, eps)) < 1e-9
            assert stability_indicator(system, 0.0, gamma * eps**2, eps) < 0
    margin = floquet_margin(system, 0.0, 0.001, 2 * w1 * 1.05, max_order=1, num_modes=1)
    lower, upper = mathieu_edges(1, 2 * 0.001 * g11, w1**2)  # the single-mode limit
    assert margin.nearest.modes == (1, 1)
    assert margin.nearest.lower == pytest.approx(lower, abs=1e-4) and margin.nearest.upper == pytest.approx(upper, abs=1e-4)
    assert margin.margin == pytest.approx(2 * w1 * 1.05 - margin.nearest.upper, rel=1e-12)
    inside = floquet_margin(system, 0.0, 0.001, 2 * w1, max_order=1, num_modes=1)
    assert inside.margin == pytest.approx(-min(2 * w1 - lower, upper - 2 * w1), abs=1e-4)


@pytest.mark.parametrize("modes", [(1, 2), (1, 3)])
def test_sum_combination_tongue_width_is_first_order_theory(paper, modes):
    """ε = ω_m + ω_n + σ is unstable for σ² < (a1/2)² Ĝ_mnĜ_nm/(ω_mω_n) (multiple scales)."""
    _, system = paper
    m, n = modes[0] - 1, modes[1] - 1
    w, g = system.omega, system.geometric
    center = w[m] + w[n]
    a1 = 0.001 * center**2
    predicted = 0.5 * a1 * math.sqrt(g[m, n] * g[n, m] / (w[m] * w[n]))
    found = tongue(system, 0.0, 0.001, modes, 1)
    assert (found.upper - found.lower) / 2 == pytest.approx(predicted, rel=1e-2)


def test_damping_shifts_the_multipliers_exactly():
    """η = e^{−ζωt} y turns η̈ + 2ζωη̇ + (ω² + aĝ)η = 0 into ÿ + (ω²(1 − ζ²) + aĝ)y = 0."""
    zeta, eps, a1 = 0.01, 30.0, 30.0
    damped = HillSystem([OMEGA], [zeta], [[G_HAT]])
    shifted = HillSystem([OMEGA * math.sqrt(1 - zeta**2)], [0.0], [[G_HAT]])
    period = 2 * math.pi / eps
    expected = np.sort(np.abs(np.linalg.eigvals(monodromy(shifted, 0.0, a1, eps)))) * math.exp(-zeta * OMEGA * period)
    np.testing.assert_allclose(np.sort(np.abs(np.linalg.eigvals(monodromy(damped, 0.0, a1, eps)))), expected, rtol=1e-9)
    assert stability_indicator(damped, 0.0, 0.1, 40.0) == pytest.approx(-zeta * OMEGA, rel=1e-6)


def test_ince_strutt_chart_marks_the_tongue():
    system = HillSystem([OMEGA], [0.0], [[G_HAT]])
    eps = np.array([2 * OMEGA * 0.9, 2 * OMEGA, 2 * OMEGA * 1.1])
    chart = ince_strutt(system, 0.0, eps, [0.0, 0.01])
    assert chart.shape == (2, 3)
    assert np.abs(chart[0]).max() < 1e-12 and np.abs(chart[1, [0, 2]]).max() < 1e-9
    q = 2 * G_HAT * 0.01
    assert chart[1, 1] == pytest.approx(q * 2 * OMEGA / 4, rel=1e-3)


def growth_rate(run, omega):
    amp = np.hypot(run.mode_tip[0], run.mode_tip_velocity[0] / omega)
    late = run.t > 5.0
    return np.polyfit(run.t[late], np.log(amp[late]), 1)[0], amp


def test_simulation_grows_at_the_floquet_rate_inside_and_stays_bounded_outside(paper):
    _, system = paper
    w1, gamma = system.omega[0], 0.01
    for eps, inside in ((2 * w1, True), (2 * w1 * 1.05, False)):
        run = simulate_parametric(StageMotion(Hold()), 15.0, 2e-3, axial=AxialLoad.ripple(gamma, eps))
        slope, amp = growth_rate(run, w1)
        if inside:
            mu = characteristic_exponent(system, 0.0, gamma * eps**2, eps)
            assert slope == pytest.approx(mu, rel=0.02)
        else:  # quasi-periodic beat near the tongue; e^{μt} inside would be 500× by now
            assert amp.max() < 2.0 * amp[0]


def test_no_axial_load_is_the_existing_simulator_bit_for_bit():
    motion = StageMotion(ConstantAcceleration(0.1), HarmonicDisturbance(0.001, 15.0, 0.3))
    ref = simulate(motion, 2.0, 1e-3)
    for load in (None, AxialLoad()):
        run = simulate_parametric(motion, 2.0, 1e-3, axial=load)
        assert type(run) is type(ref)
        assert np.array_equal(run.mode_tip, ref.mode_tip) and np.array_equal(run.mode_tip_velocity, ref.mode_tip_velocity)
    # The Magnus path itself with a_ax ≡ 0 (a callable): the same numbers to rounding.
    forced = simulate_parametric(motion, 2.0, 1e-3, axial=lambda t: 0.0 * t)
    assert np.abs(forced.mode_tip - ref.mode_tip).max() < 1e-12 * np.abs(ref.mode_tip).max()


def test_a_constant_axial_load_is_exact_free_vibration():
    """A constant a_ax, no stage motion: η(t) = Re Σ c_k v_k e^{s_k t} from the eigenpairs of the
    first-order matrix of η̈ + Cη̇ + (W + aĜ)η = 0, with damping."""
    axial = build_axial_model(BeamParams(), ModelParams(num_modes=4, damping=Damping(0.01)))
    initial = InitialConditions(shape="static_load")
    run = simulate_parametric(StageMotion(Hold()), 3.0, 1e-2, axial=AxialLoad(mean=9.81), model=ModelParams(
        num_modes=4, damping=Damping(0.01)), initial=initial)
    n, m = 4, axial.modal
    first = np.zeros((2 * n, 2 * n))
    first[:n, n:] = np.eye(n)
    first[n:, :n] = -(np.diag(m.omega**2) + 9.81 * axial.geometric_tip)
    first[n:, n:] = -np.diag(2 * m.zeta * m.omega)
    s, v = eig(first)
    x0 = initial.modal_state(m).T.ravel()
    coeff = np.linalg.solve(v, x0)
    exact = (v[:n] @ (coeff[:, None] * np.exp(s[:, None] * run.t[None, :]))).real
    assert np.abs(run.mode_tip - exact).max() < 1e-12 * np.abs(exact).max()
    assert isinstance(run, ParametricTrajectory)
    np.testing.assert_allclose(run.mode_tip_acceleration(),
                               (first[n:, :n] @ run.mode_tip + first[n:, n:] @ run.mode_tip_velocity), rtol=1e-12,
                               atol=1e-12 * np.abs(exact).max() * m.omega.max() ** 2)


def test_bad_input_is_named(paper):
    _, system = paper
    with pytest.raises(ParameterError, match="floquet.amplitude_kind"):
        tongue(system, 0.0, 0.001, kind="velocity")
    with pytest.raises(ParameterError, match="floquet.modes"):
        tongue(system, 0.0, 0.001, modes=(1, 9))
    with pytest.raises(ParameterError, match="axial.mean"):
        tongue(system, -100.0, 0.001)
    with pytest.raises(ParameterError, match="axial.frequency"):
        AxialLoad(frequency=-1.0)
    with pytest.raises(ParameterError, match="floquet.frequency"):
        monodromy(system, 0.0, 1.0, 0.0)
