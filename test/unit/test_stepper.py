"""The exact stepper against closed forms, its two paths against each other, and its properties."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from ftrm_ros.model.closed_form import mode_response, stationary_amplitude
from ftrm_ros.model.errors import ParameterError
from ftrm_ros.model.modes import build_modal_model, exact_static_tip_deflection
from ftrm_ros.model.motion import ConstantAcceleration, HarmonicDisturbance, StageMotion
from ftrm_ros.model.params import BeamParams, Damping, ModelParams
from ftrm_ros.model.simulate import InitialConditions, simulate
from ftrm_ros.model.stepper import ModalStepper


def modal(zeta=0.0, n=5, **beam):
    return build_modal_model(BeamParams(**beam), ModelParams(num_modes=n, damping=Damping(zeta)))


def closed_form_tip(m, t, a, gamma, eps, phase, x0):
    return np.array([mode_response(m.omega[i], m.zeta[i], m.tip_participation[i], t, acceleration=a,
                                   amplitude=gamma, frequency=eps, phase=phase,
                                   eta0=x0[i, 0], eta_dot0=x0[i, 1]) for i in range(m.num_modes)])


@pytest.mark.parametrize("zeta,eps,phase", [
    (0.0, 15.0, 0.0),     # the paper's near-resonance case
    (0.0, None, 0.0),     # exactly at ω_1: secular growth
    (0.0, 5.0, 0.4),
    (0.02, 15.0, 0.7),    # damped
    (0.02, None, 0.0),    # damped at resonance
    (1.0, 15.0, 0.0),     # critically damped
    (0.0, 200.0, 0.0),    # between ω_2 and ω_3
])
def test_stepper_matches_closed_form(zeta, eps, phase):
    m = modal(zeta)
    eps = m.omega[0] if eps is None else eps
    dt = 1e-3
    stepper = ModalStepper(m.omega, m.zeta, m.tip_participation, dt, ((0.001, eps, phase),))
    t = np.arange(10001) * dt
    x0 = InitialConditions().modal_state(m)
    eta, _ = stepper.run(x0, t, np.full(t.size, 0.1))
    ref = closed_form_tip(m, t, 0.1, 0.001, eps, phase, x0)
    assert np.abs(eta.sum(0) - ref.sum(0)).max() <= 1e-9 * np.abs(ref.sum(0)).max()
    assert np.abs(eta - ref).max() <= 1e-9 * np.abs(ref).max()


def test_resonance_grows_linearly():
    m = modal(0.0, n=1)
    eps = m.omega[0]
    t = np.arange(20001) * 1e-3
    stepper = ModalStepper(m.omega, m.zeta, m.tip_participation, 1e-3, ((0.001, eps, 0.0),))
    eta, _ = stepper.run(np.zeros((1, 2)), t, np.zeros(t.size))
    expected = m.tip_participation[0] * 0.001 * (np.sin(eps * t) - eps * t * np.cos(eps * t)) / 2
    np.testing.assert_allclose(eta[0], expected, atol=1e-10 * np.abs(expected).max())


def test_one_step_and_batch_paths_agree():
    m = modal(0.01)
    stepper = ModalStepper(m.omega, m.zeta, m.tip_participation, 1e-3, ((0.001, 15.0, 0.2), (0.0005, 40.0, 1.0)))
    t = np.arange(10001) * 1e-3
    acc = 0.1 + 0.05 * np.sin(0.3 * t)  # smooth non-constant profile
    x0 = InitialConditions().modal_state(m)
    eta, eta_dot = stepper.run(x0, t, acc)
    x = x0.copy()
    loop = [x.copy()]
    for k in range(t.size - 1):
        x = stepper.step(x, t[k], acc[k], acc[k + 1])
        loop.append(x)
    loop = np.array(loop)  # (N, n, 2)
    assert np.abs(loop[:, :, 0].T - eta).max() <= 1e-12
    assert np.abs(loop[:, :, 1].T - eta_dot).max() <= 1e-10 * np.abs(eta_dot).max()


def test_against_solve_ivp_for_a_nonlinear_profile():
    """A second, generic method: RK45 on the modal ODE with the exact s̈(t)."""
    m = modal(0.01, n=3)
    dt = 1e-3
    t = np.arange(3001) * dt
    acc = 0.2 * t  # linear s̈: FOH exact
    stepper = ModalStepper(m.omega, m.zeta, m.tip_participation, dt, ((0.002, 30.0, 0.0),))
    eta, _ = stepper.run(np.zeros((3, 2)), t, acc)

    def rhs(time, y):
        sdd = 0.2 * time - 0.002 * 900.0 * np.sin(30.0 * time)
        q, v = y[:3], y[3:]
        return np.concatenate([v, -2 * m.zeta * m.omega * v - m.omega**2 * q - m.tip_participation * sdd])
    sol = solve_ivp(rhs, (0, t[-1]), np.zeros(6), t_eval=t, rtol=1e-11, atol=1e-14, method="DOP853")
    assert np.abs(sol.y[:3] - eta).max() < 1e-8 * np.abs(eta).max()


def test_settled_static_tip_and_drive_force():
    beam = BeamParams()
    m = build_modal_model(beam, ModelParams(num_modes=5, damping=Damping(0.3)))
    run = simulate(StageMotion(ConstantAcceleration(0.1)), duration=20.0, modal_model=m)
    exact = exact_static_tip_deflection(beam, 0.1)
    assert run.tip_deflection[-1] == pytest.approx(exact, rel=1e-4)
    # Settled: the beam moves rigidly with the stage, so F = (m_s + ρAL) a.
    assert run.drive_force(stage_mass=2.0)[-1] == pytest.approx((2.0 + beam.beam_mass) * 0.1, rel=1e-6)
    assert run.tip_position[-1] == pytest.approx(0.5 * 0.1 * 20.0**2 + run.tip_deflection[-1], rel=1e-15)


def test_stationary_amplitude_matches_simulation():
    m = modal(0.05, n=3)
    eps = 12.0
    run = simulate(StageMotion(ConstantAcceleration(0.0), HarmonicDisturbance(0.001, eps)), 40.0,
                   modal_model=m, initial=InitialConditions(0.0, 0.0))
    tail = run.mode_tip[0, run.t > 30.0]
    predicted = stationary_amplitude(m.omega[0], m.zeta[0], m.tip_participation[0], 0.001, eps)
    assert 0.5 * (tail.max() - tail.min()) == pytest.approx(predicted, rel=1e-4)


def test_constant_velocity_never_enters():
    """Galilean invariance: v moves the stage, not the beam (docs/model.md)."""
    from ftrm_ros.model.motion import ConstantVelocity
    dist = HarmonicDisturbance(0.001, 5.0)
    slow = simulate(StageMotion(ConstantVelocity(0.01), dist), 5.0)
    fast = simulate(StageMotion(ConstantVelocity(3.0), dist), 5.0)
    np.testing.assert_array_equal(slow.tip_deflection, fast.tip_deflection)
    assert not np.array_equal(slow.tip_position, fast.tip_position)


@settings(max_examples=40, deadline=None)
@given(length=st.floats(0.1, 2.0), thickness=st.floats(2e-4, 5e-3), n=st.integers(1, 20),
       dt=st.floats(1e-5, 1e-2), zeta=st.floats(0.0, 0.2))
def test_stepper_is_stable_for_any_omega_dt(length, thickness, n, dt, zeta):
    m = build_modal_model(BeamParams(length=length, thickness=thickness),
                          ModelParams(num_modes=n, damping=Damping(zeta)))
    stepper = ModalStepper(m.omega, m.zeta, m.tip_participation, dt)
    radius = np.abs(np.linalg.eigvals(stepper.transition)).max(axis=-1)
    assert np.all(radius <= 1.0 + 1e-12)
    # Free response energy never grows: E = η̇² + ω²η² per mode.
    x = np.ones((n, 2)) * 1e-3
    energy0 = x[:, 1] ** 2 + m.omega**2 * x[:, 0] ** 2
    for _ in range(50):
        x = stepper.step(x, 0.0, 0.0, 0.0)
    energy = x[:, 1] ** 2 + m.omega**2 * x[:, 0] ** 2
    assert np.all(energy <= energy0 * (1 + 1e-9))


@settings(max_examples=25, deadline=None)
@given(a=st.floats(-5.0, 5.0), gamma=st.floats(0.0, 0.01), eps=st.floats(0.0, 300.0),
       n=st.integers(1, 8), zeta=st.floats(0.0, 0.1))
def test_superposition(a, gamma, eps, n, zeta):
    m = build_modal_model(BeamParams(), ModelParams(num_modes=n, damping=Damping(zeta)))
    zero = InitialConditions(0.0, 0.0)
    both = simulate(StageMotion(ConstantAcceleration(a), HarmonicDisturbance(gamma, eps)), 2.0, modal_model=m, initial=zero)
    acc = simulate(StageMotion(ConstantAcceleration(a)), 2.0, modal_model=m, initial=zero)
    dist = simulate(StageMotion(ConstantAcceleration(0.0), HarmonicDisturbance(gamma, eps)), 2.0, modal_model=m, initial=zero)
    scale = max(np.abs(both.tip_deflection).max(), 1e-15)
    assert np.abs(both.tip_deflection - acc.tip_deflection - dist.tip_deflection).max() <= 1e-10 * scale


@pytest.mark.parametrize("kwargs,name", [
    (dict(length=-1.0), "beam.length"),
    (dict(thickness=float("nan")), "beam.thickness"),
    (dict(youngs_modulus="steel"), "beam.youngs_modulus"),
    (dict(tip_mass=-0.1), "beam.tip_mass"),
    (dict(density=float("inf")), "beam.density"),
])
def test_bad_beam_values_name_the_parameter(kwargs, name):
    with pytest.raises(ParameterError) as err:
        BeamParams(**kwargs)
    assert err.value.name == name
    assert name in str(err.value) and "must be" in str(err.value)


def test_bad_model_and_step_values():
    with pytest.raises(ParameterError, match="model.num_modes"):
        ModelParams(num_modes=0)
    with pytest.raises(ParameterError, match="model.forcing"):
        ModelParams(forcing="printed")
    with pytest.raises(ParameterError, match="beam.damping_ratio"):
        ModelParams(num_modes=3, damping=Damping((0.1, 0.2)))
    with pytest.raises(ParameterError, match="model.forcing"):
        build_modal_model(BeamParams(tip_mass=0.1), ModelParams(forcing="paper"))
    m = modal()
    with pytest.raises(ParameterError, match="sim.dt"):
        ModalStepper(m.omega, m.zeta, m.tip_participation, 0.0)
    with pytest.raises(ParameterError, match="sim.dt.*disturbance"):
        ModalStepper(m.omega, m.zeta, m.tip_participation, 0.05, ((0.001, 100.0, 0.0),))


def test_trapezoidal_move_on_grid_is_exact_against_ode():
    """Acceleration jumps on grid points: one-sided FOH keeps the step exact (RK as the oracle)."""
    from ftrm_ros.model.motion import TrapezoidalMove
    move = TrapezoidalMove(0.0, 0.3, v_max=0.5, a_max=2.0)  # breakpoints 0, 0.25, 0.6, 0.85 s
    assert np.allclose(move.breakpoints() / 1e-3, np.round(move.breakpoints() / 1e-3))
    m = modal(0.01, n=3)
    run = simulate(StageMotion(move), 1.5, modal_model=m, initial=InitialConditions(0.0, 0.0))
    pieces, y = [], np.zeros(6)
    edges = np.concatenate([move.breakpoints(), [1.5]])
    for lo, hi in zip(edges[:-1], edges[1:]):
        sdd = float(move.evaluate(np.array([0.5 * (lo + hi)]))[2][0])

        def rhs(time, state, sdd=sdd):
            q, v = state[:3], state[3:]
            return np.concatenate([v, -2 * m.zeta * m.omega * v - m.omega**2 * q - m.tip_participation * sdd])
        sel = (run.t >= lo - 1e-12) & (run.t <= hi + 1e-12)
        sol = solve_ivp(rhs, (lo, hi), y, t_eval=run.t[sel], rtol=1e-12, atol=1e-15, method="DOP853")
        pieces.append((sel, sol.y[:3]))
        y = sol.y[:, -1]
    for sel, ref in pieces:
        assert np.abs(run.mode_tip[:, sel] - ref).max() < 1e-8 * np.abs(run.mode_tip).max()


def step_loop(stepper, x0, t, acc, end):
    """The one-step path (one mat-vec per step): an independent second implementation of ``run``."""
    x, states = x0.copy(), [x0.copy()]
    for k in range(t.size - 1):
        x = stepper.step(x, t[k], acc[k], end[k + 1])
        states.append(x)
    return np.array(states)  # (N, n, 2)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 7), steps=st.integers(1, 3000),
       dt=st.sampled_from([1e-4, 1e-3, 5e-3]), harmonics=st.integers(0, 2), t0=st.sampled_from([0.0, 0.37]))
def test_batch_scan_equals_the_one_step_path(seed, n, steps, dt, harmonics, t0):
    """Every path of ``run`` (blocked scan, per-mode complex filter for heavily damped modes, real
    filter for ζ ≥ 0.9) against the one-step map, with jumps of s̈0 on the grid, padding of the
    last block (steps not a multiple of B) and several harmonics.

    Tolerance: 1e-12 of each signal's peak, plus the rounding both paths carry independently,
    which a lightly damped mode keeps: each step adds ~ε_mach·|f_k|, and the harmonic phase is
    rounded differently (``step`` rounds ε·t_k + φ at every step, the scan ε·t_bB + φ at the block
    start and adds ε·j·dt exactly), by δθ ~ a few ulp(θ) (4.5e-13 rad at θ ≈ 2400 rad), so the
    bound is (8·ε_mach + δθ)·Σ_k |f_k| (η̇'s ω times η's). A wrong block carry or gain gives
    errors of the order of the signal itself, far above it."""
    rng = np.random.default_rng(seed)
    omega = np.sort(rng.uniform(5.0, 3000.0, n))
    zeta = rng.choice([0.0, 0.01, 0.3, 0.89, 0.95, 1.0, 2.0], n)
    harm = tuple((float(rng.uniform(1e-4, 1e-2)), float(rng.uniform(1.0, 0.7 / dt)), float(rng.uniform(0, 6)))
                 for _ in range(harmonics))
    stepper = ModalStepper(omega, zeta, rng.normal(size=n), dt, harm)
    t = t0 + np.arange(steps + 1) * dt
    acc = rng.normal(size=t.size)
    end = acc + (rng.random(t.size) < 0.1) * rng.normal(size=t.size)  # one-sided values at jumps
    x0 = rng.normal(size=(n, 2)) * 1e-3
    eta, eta_dot = stepper.run(x0, t, acc, profile_acc_end=end)
    loop = step_loop(stepper, x0, t, acc, end)
    theta_max = max((abs(h[1]) * t[-1] + abs(h[2]) for h in harm), default=0.0)
    phase_rounding = 4 * np.spacing(theta_max) if harm else 0.0
    forcing = np.abs(stepper.forcing_sequence(t, acc, end))  # (n, 2, N−1): |f_k| per mode and component
    eps = np.finfo(float).eps
    for i in range(n):  # per mode and component, relative to that signal's peak
        # ζ ≥ 0.9 modes take the real second-order filter, whose poles crowd z = 1 as ω·dt → 0:
        # its coefficients carry ~ε_mach/(ω dt)² relative error (documented in ``run``).
        crowding = 10 * np.finfo(float).eps / (omega[i] * dt) ** 2 if zeta[i] >= 0.9 else 0.0
        noise = (8 * eps + phase_rounding) * (forcing[i, 0].sum() + forcing[i, 1].sum() / omega[i])  # on η [m]
        for got, ref, scale in ((eta[i], loop[:, i, 0], 1.0), (eta_dot[i], loop[:, i, 1], omega[i])):
            tolerance = (1e-12 + crowding) * np.abs(ref).max() + scale * noise
            assert np.abs(got - ref).max() <= tolerance
    eta_only, none = stepper.run(x0, t, acc, velocity=False, profile_acc_end=end)
    assert none is None
    np.testing.assert_array_equal(eta_only, eta)


def test_each_batch_path_is_taken():
    """The mode split of ``run`` for one block length: scanned, filtered one by one, over-damped."""
    from ftrm_ros.model.stepper import BLOCK_MAX_DECAY, scan_block_length

    dt = 1e-3
    block = scan_block_length(10_000)
    heavy_omega = 2.0 * BLOCK_MAX_DECAY / (0.5 * dt * (block - 1))  # ζω dt (B−1) = 2 × the limit
    stepper = ModalStepper(np.array([15.0, 900.0, heavy_omega, 40.0]), np.array([0.0, 0.01, 0.5, 1.5]),
                           np.ones(4), dt)
    scanned, filtered, overdamped = stepper._mode_paths(block)
    assert scanned.tolist() == [0, 1] and filtered.tolist() == [2] and overdamped.tolist() == [3]
    t = np.arange(10_001) * dt
    acc = np.sin(3.0 * t)
    x0 = np.full((4, 2), 1e-3)
    eta, eta_dot = stepper.run(x0, t, acc)
    loop = step_loop(stepper, x0, t, acc, acc)
    assert np.abs(eta - loop[:, :, 0].T).max() <= 1e-12 * np.abs(eta).max()
    assert np.abs(eta_dot - loop[:, :, 1].T).max() <= 1e-12 * np.abs(eta_dot).max()


def test_concurrent_batch_runs_do_not_share_work_arrays():
    """``run`` reuses pooled work arrays; runs in threads must still give the serial answers."""
    from concurrent.futures import ThreadPoolExecutor

    m = modal(0.01)
    stepper = ModalStepper(m.omega, m.zeta, m.tip_participation, 1e-3, ((0.001, 15.0, 0.0),))
    t = np.arange(20_001) * 1e-3
    cases = [(np.full(t.size, a), InitialConditions(-1e-3 * a, 0.0).modal_state(m)) for a in np.linspace(0.1, 2.0, 8)]
    serial = [stepper.run(x0, t, acc)[0] for acc, x0 in cases]
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(lambda case: stepper.run(case[1], t, case[0])[0], cases * 3))
    for k, eta in enumerate(threaded):
        np.testing.assert_array_equal(eta, serial[k % len(cases)])


def test_long_runs_are_scanned_in_chunks_with_the_same_numbers(monkeypatch):
    """A batch run longer than one chunk continues each chunk from the last one's state."""
    import ftrm_ros.model.stepper as stepper_module

    m = modal(0.01)
    stepper = ModalStepper(m.omega, m.zeta, m.tip_participation, 1e-3, ((0.001, 15.0, 0.2), (0.0005, 140.0, 1.0)))
    t = np.arange(4_321) * 1e-3
    acc = 0.1 + 0.05 * np.sin(0.3 * t)
    x0 = InitialConditions().modal_state(m)
    whole = stepper.run(x0, t, acc)
    monkeypatch.setattr(stepper_module, "SCAN_MAX_CHUNK_BLOCKS", 7)  # ~40 chunks, the last one partial
    chunked = stepper.run(x0, t, acc)
    loop = step_loop(stepper, x0, t, acc, acc)
    for k, (a, b) in enumerate(zip(whole, chunked)):
        ref = loop[:, :, k].T
        assert np.abs(b - ref).max() <= 1e-12 * np.abs(ref).max()
        assert np.abs(b - a).max() <= 1e-12 * np.abs(ref).max()
