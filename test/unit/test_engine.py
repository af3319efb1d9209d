"""The node's engine: stage servo, references and live changes (ROS-free)."""
import math

import pytest

from ftrm_ros.sim.engine import Engine
from ftrm_ros.sim.reference import SETPOINT_HORIZON_S, make_setpoint, make_trajectory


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


def test_live_frequency_change_keeps_the_disturbance_phase_continuous():
    # Disturbance s_d(t) = γ sin(θ(t)), θ continuous across a live change of ε at t_c:
    # θ(t) = ε_old t + φ before, θ(t) = ε_old t_c + φ + ε_new (t − t_c) after. Expected values
    # come from this formula and the step count alone, never from the engine's outputs.
    g, eps_old, eps_new, phi, dt = 0.001, 15.0, 15.1, 0.3, 0.001
    eng = Engine({"motion.profile": "hold", "disturbance.amplitude": g, "disturbance.frequency": eps_old,
                  "disturbance.phase": phi, "sim.dt": dt})
    change_steps = 10_000
    for _ in range(change_steps):
        eng.step()
    t_c = change_steps * dt
    theta_c = eps_old * t_c + phi
    before = eng.stage()
    assert before[0] - eng.stage_position0 == pytest.approx(g * math.sin(theta_c), abs=1e-12)
    assert before[1] - eng.stage_velocity0 == pytest.approx(g * eps_old * math.cos(theta_c), abs=1e-12)
    eng.apply({"disturbance.frequency": eps_new})
    after = eng.stage()
    # Position continuous; velocity γ ε cos θ takes the new ε at the same phase.
    assert after[0] == pytest.approx(before[0], abs=1e-12)
    assert after[0] - eng.stage_position0 == pytest.approx(g * math.sin(theta_c), abs=1e-12)
    assert after[1] - eng.stage_velocity0 == pytest.approx(g * eps_new * math.cos(theta_c), abs=1e-12)
    # ... and the phase then advances at ε_new from θ(t_c) (not from ε_new t_c + φ, a 1 rad jump).
    for k in range(1, 501):
        eng.step()
        theta = theta_c + eps_new * k * dt
        position, velocity, _ = eng.stage()
        assert position - eng.stage_position0 == pytest.approx(g * math.sin(theta), abs=1e-12), k
        assert velocity - eng.stage_velocity0 == pytest.approx(g * eps_new * math.cos(theta), abs=1e-12), k
