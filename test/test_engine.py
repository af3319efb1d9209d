"""The node's engine: stage servo, references and live changes (ROS-free)."""
import numpy as np
import pytest

from ftrm_ros.engine import SETPOINT_HORIZON_S, Engine, make_setpoint, make_trajectory


def run(engine, seconds):
    for _ in range(int(round(seconds / engine.dt))):
        engine.step()


def test_setpoint_stream_stopping_leaves_the_stage_on_its_extrapolated_target():
    eng = Engine({"motion.profile": "setpoint", "disturbance.amplitude": 0.0})
    eng.set_reference(make_setpoint(0.0, [0.0], [0.1]))
    run(eng, 3.0)
    # r = p + v τ for τ ≤ 0.1 s, then held: the stage ends at rest at p + 0.1 v, no servo offset.
    assert eng.stage_position0 == pytest.approx(0.1 * SETPOINT_HORIZON_S, abs=1e-6)
    assert abs(eng.stage_velocity0) < 1e-6


def test_selecting_setpoint_starts_from_the_current_position_not_an_old_input():
    eng = Engine({"motion.profile": "hold", "disturbance.amplitude": 0.0})
    eng.set_reference(make_setpoint(0.0, [0.5]))  # received under hold: recorded, not acted on
    run(eng, 0.5)
    assert eng.stage_position0 == pytest.approx(0.0, abs=1e-12)
    eng.apply({"motion.profile": "setpoint"})
    run(eng, 1.0)
    assert abs(eng.stage_position0) < 1e-9


def test_trajectory_starting_later_is_joined_from_where_the_stage_is():
    eng = Engine({"motion.profile": "setpoint", "disturbance.amplitude": 0.0})
    eng.set_reference(make_trajectory(0.0, ["stage"], [1.0, 2.0], [[0.05], [0.10]]))
    accelerations = []
    for _ in range(2500):
        eng.step()
        accelerations.append(eng.stage()[2])
    # A ramp 0 → 0.05 m over the first second: the servo meets its 0.05 m/s slope with
    # 2 ω_s Δv = 6 m/s², far from the 50 m/s² limit it hit when the first point was held from t = 0.
    assert max(abs(a) for a in accelerations) == pytest.approx(2 * 60.0 * 0.05, rel=1e-6)
    assert eng.stage_position0 == pytest.approx(0.10, abs=1e-4)


def test_live_frequency_change_keeps_stage_position_and_velocity_continuous():
    eng = Engine({"motion.profile": "hold"})
    run(eng, 10.0)
    before = eng.stage()
    eng.apply({"disturbance.frequency": 15.1})
    after = eng.stage()
    assert after[0] == pytest.approx(before[0], abs=1e-12)
    # The velocity of the disturbance scales with ε (γε cos θ) but θ itself is continuous.
    g, eps_old, eps_new = 0.001, 15.0, 15.1
    theta_before = np.arcsin((before[0] - eng.stage_position0) / g)
    theta_after = np.arcsin((after[0] - eng.stage_position0) / g)
    assert theta_after == pytest.approx(theta_before, abs=1e-9)
    assert (after[1] - eng.stage_velocity0) / eps_new == pytest.approx((before[1] - eng.stage_velocity0) / eps_old,
                                                                       rel=1e-9)
