"""Block-by-block stepping (``ModalStream``, ``Engine.advance``): the same bits however a run is cut.

Oracles: the run in one block (a cut changes nothing, to the bit), ``ModalStepper.step`` (the
one-step map, a different computation: BLAS matrix–vector products in the original coordinates),
and the undamped closed form.
"""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftrm_ros.model.closed_form import mode_response
from ftrm_ros.model.streaming import SHORT_BLOCK, ModalStream
from ftrm_ros.sim.engine import Engine
from ftrm_ros.sim.reference import make_setpoint

CASES = {
    "paper": {},
    "damped": {"beam.damping_ratio": 0.02},
    "overdamped": {"beam.damping_ratio": 0.95},
    "no disturbance": {"disturbance.amplitude": 0.0},
    "ten modes": {"model.num_modes": 10, "beam.damping_ratio": 0.01},
}


def cut(total: int, sizes: list[int]) -> list[int]:
    out, k = [], 0
    for size in sizes:
        if k >= total:
            break
        out.append(min(size, total - k))
        k += out[-1]
    if k < total:
        out.append(total - k)
    return out


def run_stream(engine: Engine, acc: np.ndarray, blocks: list[int]):
    stream = ModalStream(engine.stepper, engine.state)
    parts, k = [], 0
    for n in blocks:
        parts.append(stream.advance(k, acc[k:k + n]))
        k += n
    return np.vstack([p[0] for p in parts]), np.vstack([p[1] for p in parts])


@pytest.mark.parametrize("case", sorted(CASES))
@settings(max_examples=15, deadline=None)
@given(sizes=st.lists(st.sampled_from([1, 2, 3, SHORT_BLOCK, SHORT_BLOCK + 1, 50, 333]), min_size=1, max_size=30),
       seed=st.integers(0, 2**32 - 1))
def test_any_cut_gives_the_same_bits_as_one_block(case, sizes, seed):
    engine = Engine(CASES[case])
    total = 1500
    acc = np.random.default_rng(seed).normal(0.0, 2.0, total)  # any s̈0 history, jumps at every step
    whole = run_stream(engine, acc, [total])
    pieces = run_stream(engine, acc, cut(total, sizes))
    # bytes, not values: the signs of zeros too (they reach the recorded CDR bytes)
    assert whole[0].tobytes() == pieces[0].tobytes() and whole[1].tobytes() == pieces[1].tobytes()


@pytest.mark.parametrize("blocks", [[1] * 40, [2, 16, 17, 5]])
def test_a_silent_run_gives_the_same_zeros_in_any_cut(blocks):
    """All inputs and the state zero: every η is ±0, and the two paths must agree on the sign."""
    engine = Engine({"disturbance.amplitude": 0.0, "initial.tip_deflection": 0.0, "initial.tip_velocity": 0.0,
                     "model.num_modes": 10})
    acc = np.zeros(sum(blocks))
    whole = run_stream(engine, acc, [acc.size])
    pieces = run_stream(engine, acc, blocks)
    assert not whole[0].any()
    assert whole[0].tobytes() == pieces[0].tobytes() and whole[1].tobytes() == pieces[1].tobytes()


@pytest.mark.parametrize("case", sorted(CASES))
def test_stream_follows_the_one_step_map(case):
    engine = Engine(CASES[case])
    total = 3000
    acc = np.random.default_rng(7).normal(0.0, 2.0, total)
    eta, eta_dot = run_stream(engine, acc, cut(total, [1, 5, 400, 17, 2000]))
    x, reference = engine.state.copy(), []
    for k in range(total):
        x = engine.stepper.step(x, k * engine.dt, acc[k], acc[k])
        reference.append(x.copy())
    reference = np.array(reference)
    peak = np.abs(reference[:, :, 0]).max()
    assert np.abs(eta - reference[:, :, 0]).max() <= 1e-12 * peak
    assert np.abs(eta_dot - reference[:, :, 1]).max() <= 1e-12 * np.abs(reference[:, :, 1]).max()
    # a negative control: one step of delay is far outside that tolerance
    assert np.abs(eta[1:] - reference[:-1, :, 0]).max() > 1e-6 * peak


def test_engine_blocks_and_steps_agree_to_the_bit_and_with_the_closed_form():
    config = {"motion.acceleration": 0.1, "disturbance.amplitude": 0.001, "disturbance.frequency": 15.0}
    by_step, by_block = Engine(config), Engine(config)
    tips = []
    for _ in range(2000):
        by_step.step()
        tips.append(by_step.tip_deflection)
    frames = [by_block.advance(n) for n in (1, 999, 16, 17, 967)]
    tip = np.concatenate([f.tip for f in frames])
    assert np.array_equal(tip, np.array(tips))
    assert np.array_equal(by_step.state, by_block.state)
    assert (by_step.stage_position0, by_step.stage_velocity0) == (by_block.stage_position0, by_block.stage_velocity0)
    m = by_block.modal
    t = np.concatenate([f.steps for f in frames]) * by_block.dt
    from ftrm_ros.model.simulate import InitialConditions
    start = InitialConditions().modal_state(m)
    closed = sum(mode_response(m.omega[i], 0.0, m.tip_participation[i], t, acceleration=0.1, amplitude=0.001,
                               frequency=15.0, eta0=start[i, 0], eta_dot0=start[i, 1]) for i in range(m.omega.size))
    assert np.abs(tip - closed).max() < 1e-9 * np.abs(closed).max()
    # the stage of the frame: ½at² + γ sin εt, computed by hand
    s = np.concatenate([f.stage_position for f in frames])
    np.testing.assert_allclose(s, 0.5 * 0.1 * t**2 + 0.001 * np.sin(15.0 * t), rtol=0, atol=1e-12)


def test_servo_profile_blocks_equal_steps_across_a_setpoint():
    config = {"motion.profile": "setpoint", "disturbance.amplitude": 0.0005}
    by_step, by_block = Engine(config), Engine(config)
    for eng in (by_step, by_block):
        eng.apply_boundary(reference=make_setpoint(0.0, [0.05]))
    for _ in range(700):
        by_step.step()
    frames = [by_block.advance(n) for n in (300, 1, 399)]
    assert np.array_equal(by_step.state, by_block.state)
    assert by_step.stage_position0 == by_block.stage_position0
    assert frames[-1].stage_acceleration[-1] == by_step.stage()[2]
    assert frames[-1].drive_force[-1] == pytest.approx(by_step.drive_force(), rel=1e-12, abs=1e-15)


def test_advance_refuses_an_empty_block():
    with pytest.raises(ValueError, match="steps must be at least 1"):
        Engine().advance(0)
