"""The block-by-block axial stepper (model/axial_stream.py) against independent numbers.

Oracles: the same run in one block (any cut gives the same bits), ``ModalStepper`` / ``simulate``
without axial load (exact per-mode exponentials), ``AxialModel.frequencies`` (the generalized
eigenproblem), the closed-form static deflection qL⁴/(8EI) and a shooting solution of the
tensioned static beam (no assumed modes), floquet's characteristic exponent (monodromy by
Magnus), and ``simulate_parametric`` (sub-stepped fourth-order Magnus on the same equation).
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ftrm_ros.model.axial import build_axial_model
from ftrm_ros.model.axial_stream import KEPT_WORK_ROWS, AxialStream, equilibrium
from ftrm_ros.model.errors import ParameterError
from ftrm_ros.model.floquet import HillSystem, characteristic_exponent
from ftrm_ros.model.modes import exact_static_tip_deflection
from ftrm_ros.model.motion import ConstantAcceleration, HarmonicDisturbance, StageMotion, TrapezoidalMove
from ftrm_ros.model.parametric import AxialLoad, simulate_parametric
from ftrm_ros.model.params import BeamParams, Damping, ModelParams
from ftrm_ros.model.simulate import InitialConditions, simulate
from ftrm_ros.model.stepper import ModalStepper

G = 9.81
DT = 1e-3


@pytest.fixture(scope="module")
def paper():
    return build_axial_model(BeamParams())


def ripple_kicks(gamma: float, eps: float, steps: int, dt: float = DT, first: int = 0) -> np.ndarray:
    """κ_k = ∫ γε² sin(εt) dt over [t_k, t_k+1] = γε (cos εt_k − cos εt_k+1): the carriage ripple
    u = γ sin εt along the arm gives a_ax = a_s − ü = a_s + γε² sin εt."""
    t = np.arange(first, first + steps + 1) * dt
    return gamma * eps * (np.cos(eps * t[:-1]) - np.cos(eps * t[1:]))


def period_peaks(y: np.ndarray, eps: float, dt: float = DT) -> tuple[np.ndarray, np.ndarray]:
    """(time, max |y|) over each period 2π/ε of a series sampled at t = dt, 2dt, …"""
    t = np.arange(1, y.size + 1) * dt
    index = (t * eps / (2 * math.pi)).astype(int)
    times, peaks = [], []
    for j in range(index.max()):
        sel = np.flatnonzero(index == j)
        k = sel[np.argmax(np.abs(y[sel]))]
        times.append(t[k])
        peaks.append(abs(y[k]))
    return np.array(times), np.array(peaks)


# -- 1. block independence --------------------------------------------------------------------

CASES = {
    "hanging, two harmonics": ({}, "thickness", G, ((0.002, 20.0, 0.4), (0.0005, 71.0, -1.0))),
    "standing, damped": ({"damping": Damping(0.02)}, "thickness", -G, ((0.001, 35.0, 0.0),)),
    "width plane, no harmonic": ({}, "width", G, ()),
}


def run_blocks(stream: AxialStream, acc, kick, blocks, first: int = 0):
    parts, k = [], 0
    for n in blocks:
        parts.append(stream.advance(first + k, acc[k:k + n], kick[k:k + n]))
        k += n
    return np.vstack([p[0] for p in parts]), np.vstack([p[1] for p in parts])


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("seed", [0, 1])
def test_any_cut_gives_the_same_bits_as_one_block(case, seed):
    model_kw, plane, static, harmonics = CASES[case]
    axial = build_axial_model(BeamParams(), ModelParams(**model_kw), plane=plane)
    rng = np.random.default_rng(seed)
    total = 6000
    acc = rng.normal(0.0, 2.0, total)            # any held transverse acceleration
    kick = rng.normal(0.0, 3.0, total) * DT      # any axial ripple
    state = InitialConditions().modal_state(axial.modal)
    first = int(rng.integers(0, 10**7))          # a run that does not start at t = 0
    whole = run_blocks(AxialStream(axial, DT, static, harmonics, state), acc, kick, [total], first)
    sizes, left = [], total
    while left:  # short, middling and longer than the kept work array
        sizes.append(min(left, int(rng.choice([1, 2, 3, 17, 64, 333, KEPT_WORK_ROWS + 1]))))
        left -= sizes[-1]
    stream = AxialStream(axial, DT, static, harmonics, state)
    pieces = run_blocks(stream, acc, kick, sizes, first)
    assert np.array_equal(whole[0], pieces[0]) and np.array_equal(whole[1], pieces[1])
    assert np.array_equal(stream.state, np.stack([pieces[0][-1], pieces[1][-1]], axis=1))


def test_a_live_harmonic_change_keeps_the_state(paper):
    old, new = ((0.002, 20.0, 0.4),), ((0.001, 50.0, 1.0), (0.003, 12.0, 0.0))
    rng = np.random.default_rng(5)
    acc, kick = rng.normal(0, 1, 700), rng.normal(0, 1e-3, 700)
    stream = AxialStream(paper, DT, G, old, InitialConditions().modal_state(paper.modal))
    stream.advance(0, acc[:300], kick[:300])
    before = stream.state
    stream.set_harmonics(new)
    assert np.array_equal(stream.state, before)
    after = stream.advance(300, acc[300:], kick[300:])
    fresh = AxialStream(paper, DT, G, new, before).advance(300, acc[300:], kick[300:])
    assert np.array_equal(after[0], fresh[0]) and np.array_equal(after[1], fresh[1])


# -- 2. no axial load: the exact transverse stepper ---------------------------------------------

@pytest.mark.parametrize("zeta", [0.0, 0.02])
def test_no_axial_load_is_the_exact_modal_stepper(zeta):
    model = ModelParams(damping=Damping(zeta))
    axial = build_axial_model(BeamParams(), model)
    initial = InitialConditions().modal_state(axial.modal)
    # simulate(): a trapezoidal move whose jumps fall on the grid (so its hold is exact) plus a harmonic
    motion = StageMotion(TrapezoidalMove(0.0, 0.25, 0.5, 2.0, 0.25), HarmonicDisturbance(0.002, 20.0, 0.4))
    ref = simulate(motion, 1.5, DT, model=model)
    _, _, acc = motion.profile.evaluate(ref.t, "right")
    steps = ref.t.size - 1
    eta, eta_dot = AxialStream(axial, DT, 0.0, motion.harmonics, initial).advance(0, acc[:-1], np.zeros(steps))
    assert np.abs(eta.T - ref.mode_tip[:, 1:]).max() <= 1e-10 * np.abs(ref.mode_tip).max()
    assert np.abs(eta_dot.T - ref.mode_tip_velocity[:, 1:]).max() <= 1e-10 * np.abs(ref.mode_tip_velocity).max()
    # ModalStepper.run: a random held acceleration (first-order hold with equal ends) and two harmonics
    m, harmonics = axial.modal, ((0.002, 20.0, 0.4), (0.0005, 71.0, -1.0))
    u = np.random.default_rng(3).normal(0.0, 2.0, 3000)
    t = np.arange(u.size + 1) * DT
    stepper = ModalStepper(m.omega, m.zeta, m.tip_participation, DT, harmonics)
    e_ref, ed_ref = stepper.run(initial, t, np.append(u, 0.0), profile_acc_end=np.insert(u, 0, 0.0))
    eta, eta_dot = AxialStream(axial, DT, 0.0, harmonics, initial).advance(0, u, np.zeros(u.size))
    assert np.abs(eta.T - e_ref[:, 1:]).max() <= 1e-10 * np.abs(e_ref).max()
    assert np.abs(eta_dot.T - ed_ref[:, 1:]).max() <= 1e-10 * np.abs(ed_ref).max()


# -- 3. constant tension: the loaded frequency ------------------------------------------------------

def test_hanging_free_vibration_has_the_loaded_frequency(paper):
    steps = 20000
    stream = AxialStream(paper, DT, G, (), InitialConditions().modal_state(paper.modal))
    eta, _ = stream.advance(0, np.zeros(steps), np.zeros(steps))
    y, t = eta.sum(axis=1), np.arange(1, steps + 1) * DT
    k = np.flatnonzero(np.sign(y[:-1]) != np.sign(y[1:]))
    crossings = t[k] - y[k] * DT / (y[k + 1] - y[k])
    half_period = np.polyfit(np.arange(crossings.size), crossings, 1)[0]
    expected = paper.frequencies(G)[0]
    assert expected == pytest.approx(16.2264, abs=1e-4)  # docs/axial.md, and not the unloaded 15.379
    assert math.pi / half_period == pytest.approx(expected, rel=1e-4)


# -- 4. static equilibrium ---------------------------------------------------------------------------

def shooting_static_tip(beam: BeamParams, a: float, acc: float) -> float:
    """w(L) of EI w'''' − (N w')' = −ρA·acc, N = ρA(L − x)·a (no tip mass), clamped at 0, free at L
    (w'' = 0, EI w''' − N w' = 0): superposition of three DOP853 solutions from x = 0."""
    ei, ra, length = beam.flexural_rigidity, beam.mass_per_length, beam.length

    def rhs(x, y, q):
        n, dn = ra * (length - x) * a, -ra * a
        return [y[1], y[2], y[3], (q + dn * y[1] + n * y[2]) / ei]

    def end(start, q):
        return solve_ivp(rhs, (0, length), start, args=(q,), method="DOP853", rtol=1e-12, atol=1e-16).y[:, -1]

    ends = [end([0, 0, 1, 0], 0.0), end([0, 0, 0, 1], 0.0), end([0, 0, 0, 0], -ra * acc)]
    cond = [np.array([e[2], ei * e[3]]) for e in ends]  # N(L) = 0
    c = np.linalg.solve(np.column_stack(cond[:2]), -cond[2])
    return float(c[0] * ends[0][0] + c[1] * ends[1][0] + ends[2][0])


@pytest.mark.parametrize("static", [0.0, G, -G])
def test_the_static_equilibrium_stays_put(paper, static):
    acc = 2.0
    state = equilibrium(paper, static, acc)
    assert np.array_equal(state, AxialStream.equilibrium(paper, static, acc)) and not state[:, 1].any()
    eta, eta_dot = AxialStream(paper, DT, static, (), state).advance(0, np.full(5000, acc), np.zeros(5000))
    scale = np.abs(state[:, 0]).max()
    assert np.abs(eta - state[:, 0]).max() <= 1e-12 * scale
    assert np.abs(eta_dot).max() <= 1e-12 * scale * paper.modal.omega.max()


def test_the_equilibrium_is_the_static_beam(paper):
    beam, acc = paper.modal.beam, 2.0
    # 5 modes truncate the static series Σ p_n/ω_n² at 1.5e-5 of qL⁴/(8EI) (1.9e-5 hanging).
    closed = exact_static_tip_deflection(beam, acc)
    assert equilibrium(paper, 0.0, acc)[:, 0].sum() == pytest.approx(closed, rel=2e-5)
    assert shooting_static_tip(beam, 0.0, acc) == pytest.approx(closed, rel=1e-10)
    for a in (G, -G):
        assert equilibrium(paper, a, acc)[:, 0].sum() == pytest.approx(shooting_static_tip(beam, a, acc), rel=2.5e-5)
    twenty = build_axial_model(beam, ModelParams(num_modes=20))  # and it converges to the beam: 7e-8 here
    for a in (0.0, G, -G, 40.0, -40.0):
        assert equilibrium(twenty, a, acc)[:, 0].sum() == pytest.approx(shooting_static_tip(beam, a, acc), rel=2e-7)
    tension = equilibrium(paper, G, acc)[:, 0].sum()
    assert abs(tension) < abs(closed) < abs(equilibrium(paper, -G, acc)[:, 0].sum())
    with pytest.raises(ParameterError, match="static_axial"):
        equilibrium(paper, -1.01 * paper.buckling_acceleration(), acc)


# -- 5. parametric resonance -------------------------------------------------------------------------

@pytest.mark.parametrize("gamma", [1e-3, 3e-3])
def test_the_ripple_grows_at_the_floquet_rate_inside_the_tongue(paper, gamma):
    eps = 2.0 * paper.frequencies(G)[0]
    # sin εt = cos(εt − π/2): the phase AxialLoad.ripple passes too
    mu = characteristic_exponent(HillSystem.from_axial(paper), G, gamma * eps**2, eps, phase=-0.5 * math.pi)
    assert mu > 0.04
    steps = 40000
    stream = AxialStream(paper, DT, G, (), InitialConditions().modal_state(paper.modal))
    eta, _ = stream.advance(0, np.zeros(steps), ripple_kicks(gamma, eps, steps))
    times, peaks = period_peaks(eta.sum(axis=1), eps)
    late = times > 10.0  # the decaying Floquet solution has faded
    slope = np.polyfit(times[late], np.log(peaks[late]), 1)[0]
    assert slope == pytest.approx(mu, rel=0.02)


@pytest.mark.parametrize("factor", [0.95, 1.05])
def test_off_the_tongue_the_ripple_stays_bounded(paper, factor):
    gamma, eps = 3e-3, factor * 2.0 * paper.frequencies(G)[0]
    steps = 40000
    stream = AxialStream(paper, DT, G, (), InitialConditions().modal_state(paper.modal))
    eta, _ = stream.advance(0, np.zeros(steps), ripple_kicks(gamma, eps, steps))
    tip = np.abs(eta.sum(axis=1))
    assert tip[-10000:].max() <= 2.0 * tip[:10000].max()  # e^{μt} inside would be e^5 by now


# -- 6. against the sub-stepped Magnus integrator ---------------------------------------------------

def test_agrees_with_simulate_parametric(paper):
    """γ = 3 mm at ε = 2Ω₁ under a_s = g plus a transverse 0.5 m/s²: measured 1.58e-5 of the peak of η
    (η̇: 2.85e-5) at dt = 1 ms, 3.96e-6 at 0.5 ms (Strang, second order); bounds: measured × 2."""
    gamma, eps = 3e-3, 2.0 * paper.frequencies(G)[0]
    motion = StageMotion(ConstantAcceleration(0.5))
    errors = []
    for dt in (DT, 0.5 * DT):
        ref = simulate_parametric(motion, 5.0, dt, axial=AxialLoad.ripple(gamma, eps, mean=G))
        steps = ref.t.size - 1
        stream = AxialStream(paper, dt, G, (), InitialConditions().modal_state(paper.modal))
        eta, eta_dot = stream.advance(0, np.full(steps, 0.5), ripple_kicks(gamma, eps, steps, dt))
        errors.append(np.abs(eta.T - ref.mode_tip[:, 1:]).max() / np.abs(ref.mode_tip).max())
        assert np.abs(eta_dot.T - ref.mode_tip_velocity[:, 1:]).max() <= 6e-5 * np.abs(ref.mode_tip_velocity).max()
    assert errors[0] <= 3.2e-5
    assert 3.0 < errors[0] / errors[1] < 5.0  # second order


# -- 7. the stiff plane: ω·dt ≫ 1 -------------------------------------------------------------------

def test_the_width_plane_is_stable_and_accurate_at_large_omega_dt():
    width = build_axial_model(BeamParams(), plane="width")
    om = width.modal.omega
    assert om[-1] * DT > 20.0
    gamma, eps = 3e-3, 2.0 * build_axial_model(BeamParams()).frequencies(G)[0]
    # the width plane is far from its own tongues: neutral (μ = 0 to rounding) under this ripple
    assert abs(characteristic_exponent(HillSystem.from_axial(width), G, gamma * eps**2, eps)) < 1e-9
    state = np.column_stack([np.full(5, 1e-5), 1e-5 * om])
    steps = 20000
    eta, eta_dot = AxialStream(width, DT, G, (), state).advance(0, np.zeros(steps), ripple_kicks(gamma, eps, steps))
    amplitude = np.hypot(eta, eta_dot / om)  # per mode; an explicit scheme would blow up in a few steps
    assert np.all(amplitude[-5000:].max(axis=0) <= 1.01 * amplitude[:5000].max(axis=0))
    # and it is accurate there: against the Magnus integrator (which sub-steps each ms ~60 times)
    ref = simulate_parametric(StageMotion(ConstantAcceleration(0.5)), 0.5, DT,
                              axial=AxialLoad.ripple(gamma, eps, mean=G), plane="width")
    steps = ref.t.size - 1
    stream = AxialStream(width, DT, G, (), InitialConditions().modal_state(width.modal))
    eta, _ = stream.advance(0, np.full(steps, 0.5), ripple_kicks(gamma, eps, steps))
    assert np.abs(eta.T - ref.mode_tip[:, 1:]).max() <= 2e-6 * np.abs(ref.mode_tip).max()


# -- 8. bad input -------------------------------------------------------------------------------------

def test_bad_input_is_named(paper):
    stream = AxialStream(paper, DT, G)
    ok = np.zeros(3)
    for acc, kick, name in ((np.zeros((3, 1)), ok, "acc"), (ok, np.zeros(4), "kick"), (ok, np.zeros((1, 3)), "kick"),
                            (np.array([0.0, np.nan, 0.0]), ok, "acc"), (ok, np.array([0.0, 0.0, np.inf]), "kick"),
                            (np.full(100, np.inf), np.zeros(100), "acc"), ("abc", ok, "acc")):
        with pytest.raises(ValueError, match=name):
            stream.advance(0, acc, kick)
    for first in (-1, 1.5, True):
        with pytest.raises(ValueError, match="first_step"):
            stream.advance(first, ok, ok)
    for bad in (np.zeros((4, 2)), "abc"):
        with pytest.raises(ValueError, match="state"):
            stream.set_state(bad)
    with pytest.raises(ValueError, match="state"):
        AxialStream(paper, DT, G, state=np.full((5, 2), np.nan))
    with pytest.raises(ValueError, match="harmonics"):
        stream.set_harmonics(((0.001, 20.0),))
    with pytest.raises(ValueError, match="harmonics"):
        stream.set_harmonics(((0.001, math.inf, 0.0),))
    with pytest.raises(ValueError, match="dt"):
        AxialStream(paper, 0.0, G)
    with pytest.raises(ValueError, match="static_axial"):
        AxialStream(paper, DT, math.nan)
    with pytest.raises(ValueError, match="axial"):
        AxialStream(paper.modal, DT, G)
    assert np.array_equal(stream.state, np.zeros((5, 2)))  # nothing stepped
    eta, eta_dot = stream.advance(0, [], [])
    assert eta.shape == eta_dot.shape == (0, 5)


def test_fused_planes_equal_the_planes_stepped_one_by_one_and_any_cut(paper):
    """AxialStreams (one block-diagonal product a step) against each plane's own AxialStream:
    within rounding of the peak; and block-independent to the bit itself."""
    from ftrm_ros.model.axial_stream import AxialStreams
    width = build_axial_model(BeamParams(), plane="width")
    rng = np.random.default_rng(7)
    steps, eps = 3000, 32.45
    kick = ripple_kicks(0.001, eps, steps)
    accs = [rng.normal(0.0, 0.5, steps), np.full(steps, 9.81)]
    harmonics = [((0.001, 20.0, 0.3),), ()]

    def streams():
        out = []
        for model, h, start in zip((paper, width), harmonics, (0.001, -0.0002)):
            state = np.zeros((5, 2))
            state[0, 0] = start
            out.append(AxialStream(model, DT, G, h, state))
        return out

    alone = [s.advance(0, a, kick) for s, a in zip(streams(), accs)]
    fused = AxialStreams(streams()).advance(0, accs, kick)
    for (eta, eta_dot), (f_eta, f_dot) in zip(alone, fused):
        assert np.abs(f_eta - eta).max() <= 1e-13 * np.abs(eta).max()
        assert np.abs(f_dot - eta_dot).max() <= 1e-13 * np.abs(eta_dot).max()
    parts, whole = AxialStreams(streams()), AxialStreams(streams())
    first = parts.advance(0, [a[:1] for a in accs], kick[:1])
    second = parts.advance(1, [a[1:1234] for a in accs], kick[1:1234])
    third = parts.advance(1234, [a[1234:] for a in accs], kick[1234:])
    for p, (eta, eta_dot) in enumerate(whole.advance(0, accs, kick)):
        assert np.array_equal(np.concatenate([first[p][0], second[p][0], third[p][0]]), eta)
        assert np.array_equal(np.concatenate([first[p][1], second[p][1], third[p][1]]), eta_dot)
