"""The engine in three axes (ftrm_ros/sim/engine.py, geometry.py, planes.py) against independent numbers.

Oracles: closed forms (the cantilever's static sag −ρA a L⁴/(8EI), docs/model.md; the critically
damped servo's step response; Greenhill's self-weight buckling (ρA g L³/EI)_cr = (3z/2)², z the
first zero of J_{−1/3}), the model-level integrators ``simulate`` / ``simulate_parametric``, the
loaded frequencies of ``AxialModel.frequencies`` ((K + a_ax G) v = Ω² M v, docs/axial.md A2) and
Floquet's exponent μ = max ln|λ|/T (docs/axial.md A4). Nothing is compared with numbers copied
from the engine's own output.

Sign conventions (ftrm_ros/sim/geometry.py): a_ax = (g − r̈)·e_a (> 0 tension, docs/axial.md A1),
u_p = (r̈ − g)·e_p per bending plane, e_w = e_a × e_t; initial.tip_deflection is w(L, 0) along e_t.
"""
import copy
import dataclasses
import functools
import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar
from scipy.special import jv

from ftrm_ros.model.axial import build_axial_model
from ftrm_ros.model.errors import ParameterError
from ftrm_ros.model.floquet import HillSystem, characteristic_exponent
from ftrm_ros.model.motion import ConstantAcceleration, HarmonicDisturbance, Hold, StageMotion
from ftrm_ros.model.parametric import AxialLoad, simulate_parametric
from ftrm_ros.model.params import Damping, ModelParams
from ftrm_ros.model.simulate import InitialConditions, simulate
from ftrm_ros.sim.engine import Engine
from ftrm_ros.sim.factory import beam_params
from ftrm_ros.sim.reference import make_setpoints, reference_from_message

G = 9.81
XYZ = ["x", "y", "z"]
#: The arm hanging from the carriage (a_ax = +g) and standing on it (a_ax = −g); e_w = −y resp. +y.
HANGING = {"stage.joints": XYZ, "beam.axis": "-z", "beam.thickness_axis": "+x"}
STANDING = {"stage.joints": XYZ, "beam.axis": "+z", "beam.thickness_axis": "+x"}
AT_REST = {"motion.profile": "hold", "disturbance.amplitude": 0.0}


def greenhill() -> float:
    """(ρA a L³/EI)_cr = (3z/2)², z the first zero of J_{−1/3} (Greenhill 1881)."""
    z = brentq(lambda z: jv(-1.0 / 3.0, z), 1.0, 2.5, xtol=1e-15)
    return (1.5 * z) ** 2


def beam_constants(config: dict) -> tuple[float, float, float, float]:
    """(ρA [kg/m], EI thickness plane, EI width plane [N m²], L [m]) of the paper beam (Section 3), or ``config``'s."""
    c = {"beam.length": 0.575, "beam.width": 0.028, "beam.thickness": 0.001, "beam.youngs_modulus": 197e9,
         "beam.density": 7850.0, **config}
    b, h, e = c["beam.width"], c["beam.thickness"], c["beam.youngs_modulus"]
    return c["beam.density"] * b * h, e * b * h**3 / 12.0, e * h * b**3 / 12.0, c["beam.length"]


def axial_model(engine: Engine, plane: str = "thickness"):
    """The AxialModel of ``engine``'s beam, built by the model layer (5 modes, corrected, ζ = 0)."""
    c = engine.config
    model = ModelParams(c["model.num_modes"], "corrected", Damping(c["beam.damping_ratio"]))
    return build_axial_model(beam_params(c), model, plane)


def run(config: dict, steps: int):
    engine = Engine(config)
    return engine, engine.advance(steps)


def fitted_frequency(t: np.ndarray, y: np.ndarray, guess: float) -> float:
    """ω minimising ‖y − (a cos ωt + b sin ωt + c)‖ (a, b, c by least squares) near ``guess``."""
    def residual(w):
        basis = np.stack([np.cos(w * t), np.sin(w * t), np.ones_like(t)], axis=1)
        coef = np.linalg.lstsq(basis, y, rcond=None)[0]
        return float(np.sum((basis @ coef - y) ** 2))
    return minimize_scalar(residual, bounds=(0.97 * guess, 1.03 * guess), method="bounded",
                           options={"xatol": 1e-10}).x


def envelope_rate(t: np.ndarray, y: np.ndarray, start: float, stop: float) -> float:
    """Slope of ln|y| through the local maxima of |y| in [start, stop) (parabola-refined) [1/s]."""
    a = np.abs(y)
    i = np.flatnonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:])) + 1
    i = i[(t[i] >= start) & (t[i] < stop)]
    y0, y1, y2 = a[i - 1], a[i], a[i + 1]
    shift = 0.5 * (y0 - y2) / (y0 - 2.0 * y1 + y2)
    peaks, times = y1 - 0.25 * (y0 - y2) * shift, t[i] + shift * (t[1] - t[0])
    return float(np.polyfit(times, np.log(peaks), 1)[0])


# -- 1. the paper's configuration, rotated ------------------------------------------------------

ROTATED = [
    # the stage along x, the arm along +y with its thickness along +x (e_w = −z: gravity ⟂ both)
    ({"stage.joints": ["x"], "motion.axis": "+x", "disturbance.axis": "+x", "beam.axis": "+y",
      "beam.thickness_axis": "+x"}, 0, +1),
    # the stage along z, gravity turned along −y (still ⟂ the arm and the thickness)
    ({"stage.joints": ["z"], "motion.axis": "+z", "disturbance.axis": "+z", "beam.thickness_axis": "+z",
      "model.gravity": [0.0, -9.81, 0.0]}, 2, +1),
    # the arm leaving the clamp backwards (−x): the bending along y is the same
    ({"beam.axis": "-x"}, 1, +1),
    # the thickness along −y: the same world motion once w(L, 0), ẇ(L, 0) are turned with it
    ({"beam.thickness_axis": "-y", "initial.tip_deflection": 0.001, "initial.tip_velocity": -0.001}, 1, +1),
]


@functools.cache
def paper_run(steps: int):
    """The default engine's frame and ``simulate``'s trajectory of the same run (s0 = ½ a t², γ sin εt)."""
    trajectory = simulate(StageMotion(ConstantAcceleration(0.1), HarmonicDisturbance(0.001, 15.0)), steps * 1e-3)
    return Engine({}).advance(steps), trajectory


@pytest.mark.parametrize("rotated, axis, sign", ROTATED,
                         ids=["stage-x-arm-y", "stage-z-gravity-y", "arm-minus-x", "thickness-minus-y"])
def test_the_paper_configuration_is_the_same_physics_in_any_equivalent_orientation(rotated, axis, sign):
    """Default (stage along y, arm +x, thickness +y, gravity −z ⟂ both: no axial load) against an
    equivalent rotated configuration: the deflection along the motion and the drive force agree to
    1e-12 of their peaks; the default agrees with ``simulate`` (the batch integrator) to 1e-12."""
    steps = 3000
    default, trajectory = paper_run(steps)
    engine, frame = run(rotated, steps)
    reference = default.deflection[:, 1]
    peak = np.abs(reference).max()
    assert np.abs(sign * frame.deflection[:, axis] - reference).max() <= 1e-12 * peak
    assert np.abs(frame.joint_effort[:, 0] - default.joint_effort[:, 0]).max() \
        <= 1e-12 * np.abs(default.joint_effort).max()
    # The tip in the world: carriage + L e_a + deflection (geometry.py), the motion along its joint.
    ea = engine.geometry.axis
    assert np.allclose(frame.tip_position[:, ea.index] - frame.carriage[:, ea.index], 0.575 * ea.sign, atol=1e-15)
    # The oracle: the paper's model integrated by ``simulate``.
    assert np.abs(reference - trajectory.tip_deflection[1:]).max() <= 1e-12 * peak
    force = trajectory.drive_force(1.0)[1:]
    assert np.abs(default.joint_effort[:, 0] - force).max() <= 1e-12 * np.abs(force).max()


# -- 2. the width plane's static sag ------------------------------------------------------------

def test_width_plane_hangs_at_its_static_sag_under_gravity_and_stays_there():
    """model.planes both, at rest: the width plane (e_w = +x × +y = +z, EI = E h b³/12) starts at
    and keeps w(L) = −ρA g L⁴/(8 EI_w) (docs/model.md), within the 5-mode truncation (~1.5e-5)."""
    engine, frame = run({"model.planes": "both", **AT_REST}, 2000)
    rho_a, _, ei_width, length = beam_constants({})
    closed = -rho_a * G * length**4 / (8.0 * ei_width)
    z = frame.deflection[:, 2]
    assert np.abs(z - closed).max() <= 5e-5 * abs(closed)
    assert np.ptp(z) <= 1e-12 * abs(closed)  # started at equilibrium: no oscillation at all


def test_tilted_gravity_starts_every_plane_at_its_loaded_equilibrium():
    """Gravity with components along the arm (tension 3 m/s²) and both bending directions: the
    engine starts at rest in the axially loaded equilibrium, so nothing moves."""
    _, frame = run({"model.planes": "both", "model.gravity": [3.0, -2.0, -9.0], **AT_REST,
                    "initial.tip_deflection": 0.0, "initial.tip_velocity": 0.0}, 2000)
    assert np.all(frame.axial == 3.0)
    rho_a, ei, ei_width, length = beam_constants({})
    sag = -rho_a * length**4 / 8.0 * np.array([2.0 / ei, 9.0 / ei_width])  # the unloaded sag, y and z
    deflection = frame.deflection[:, 1:]
    assert np.all(deflection * np.sign(sag) > 0) and np.all(np.abs(deflection) < np.abs(sag))  # tension stiffens
    assert np.all(np.ptp(deflection, axis=0) <= 1e-12 * np.abs(sag))


# -- 3. hanging and standing arms ---------------------------------------------------------------

@pytest.mark.parametrize("arm, axial", [(HANGING, G), (STANDING, -G)])
def test_free_vibration_of_a_hanging_and_a_standing_arm_has_the_loaded_frequency(arm, axial):
    """Free vibration from initial.tip_deflection at rest: Ω₁ = AxialModel.frequencies(±9.81)[0]
    (16.226 rad/s hanging, 14.481 standing, docs/axial.md) to 1e-4 relative."""
    engine, frame = run({**arm, **AT_REST, "initial.tip_deflection": 0.002, "initial.tip_velocity": 0.0}, 4000)
    assert np.all(frame.axial == axial)
    expected = axial_model(engine).frequencies(axial)[0]
    assert expected == pytest.approx(16.226 if axial > 0 else 14.481, abs=1e-3)
    measured = fitted_frequency(frame.steps * engine.dt, frame.deflection[:, 0], expected)
    assert measured == pytest.approx(expected, rel=1e-4)


def test_a_standing_arm_longer_than_its_self_weight_buckling_length_is_refused():
    """ρA g L³/EI = 7.837 (Greenhill) gives L_cr; 1 % longer is refused naming beam.axis, at
    construction and at reset, 1 % shorter runs (the 5-mode bound is 3.7e-5 above Greenhill)."""
    beta = greenhill()
    assert beta == pytest.approx(7.837347, abs=1e-6)
    rho_a, ei, _, _ = beam_constants({})
    critical = (beta * ei / (rho_a * G)) ** (1.0 / 3.0)
    with pytest.raises(ParameterError) as err:
        Engine({**STANDING, "beam.length": 1.01 * critical})
    assert err.value.name == "beam.axis"
    Engine({**HANGING, "beam.length": 1.01 * critical})  # the same arm hanging is stretched: fine
    engine = Engine({**STANDING, "beam.length": 0.99 * critical})
    config = copy.deepcopy(engine.config)
    with pytest.raises(ParameterError) as err:
        engine.apply({"beam.length": 1.01 * critical})
    assert err.value.name == "beam.axis"
    assert engine.config == config and engine.pending_reset == {}


# -- 4. parametric resonance through the engine -------------------------------------------------

PARAMETRIC = {**HANGING, "motion.profile": "hold", "disturbance.axis": "+z",
              "initial.tip_deflection": 0.001, "initial.tip_velocity": 0.01}


def test_axial_ripple_enters_with_the_sign_and_phase_of_simulate_parametric():
    """Hanging arm shaken along +z (= −e_a) by γ sin εt: a_ax = g − γε² sin εt, i.e.
    AxialLoad.ripple(γ, ε, π, mean=g); off the tongue (ε = 25 rad/s, γ = 3 mm) the engine's
    Strang split agrees with the sub-stepped Magnus integrator to 1e-5 of the peak (measured
    6.6e-7), while the ripple in the wrong phase is 4e-2 away."""
    gamma, eps, seconds = 0.003, 25.0, 3.0
    engine, frame = run({**PARAMETRIC, "disturbance.amplitude": gamma, "disturbance.frequency": eps}, 3000)
    t = frame.steps * engine.dt
    assert np.abs(frame.axial - (G - gamma * eps**2 * np.sin(eps * t))).max() <= 1e-12
    c = engine.config
    trajectory = simulate_parametric(StageMotion(Hold()), seconds, engine.dt,
                                     axial=AxialLoad.ripple(gamma, eps, math.pi, mean=G), beam=beam_params(c),
                                     model=ModelParams(5, "corrected", Damping(0.0)),
                                     initial=InitialConditions(c["initial.tip_deflection"], c["initial.tip_velocity"]))
    oracle = trajectory.tip_deflection[1:]
    assert np.abs(frame.deflection[:, 0] - oracle).max() <= 1e-5 * np.abs(oracle).max()


@pytest.mark.parametrize("gamma, seconds, window", [(0.001, 100.0, (50.0, 100.0)), (0.003, 40.0, (20.0, 40.0))])
def test_axial_ripple_at_twice_the_loaded_frequency_grows_at_the_floquet_exponent(gamma, seconds, window):
    """ε = 2Ω₁(g): the tip envelope grows as e^{μt}, μ = characteristic_exponent(Hill system of the
    thickness plane, g, γε², ε) (≈ γĝΩ₁, docs/axial.md A5). Fitted where the decaying Floquet
    solution is below e^{−2μ t₀} ≲ 1e-2 of the growing one: within 2e-3 (measured 9e-5, 5e-5)."""
    probe = Engine({**PARAMETRIC, "disturbance.amplitude": 0.0})
    model = axial_model(probe)
    eps = 2.0 * model.frequencies(G)[0]
    mu = characteristic_exponent(HillSystem.from_axial(model), G, gamma * eps**2, eps)
    assert mu == pytest.approx(gamma * model.geometric_tip[0, 0] * eps / 2.0, rel=0.05)  # Mathieu's limit
    engine, frame = run({**PARAMETRIC, "disturbance.amplitude": gamma, "disturbance.frequency": eps},
                        int(round(seconds / probe.dt)))
    rate = envelope_rate(frame.steps * engine.dt, frame.deflection[:, 0], *window)
    assert rate == pytest.approx(mu, rel=2e-3)


@pytest.mark.parametrize("gamma, detuning", [(0.001, 1.05), (0.003, 1.05), (0.003, 0.95)])
def test_axial_ripple_five_percent_off_the_principal_tongue_stays_bounded(gamma, detuning):
    """ε = 2Ω₁·(1 ± 5 %) lies outside the tongue (half-width ≈ γĝ·2Ω₁, 0.8 % at 3 mm): Floquet says
    μ = 0 and the engine's amplitude after 15 s stays within 1.2× its first 5 s (at the tongue's
    rate it would have grown e^{μ·10} ≥ 1.5×)."""
    probe = Engine({**PARAMETRIC, "disturbance.amplitude": 0.0})
    model = axial_model(probe)
    eps = detuning * 2.0 * model.frequencies(G)[0]
    assert abs(characteristic_exponent(HillSystem.from_axial(model), G, gamma * eps**2, eps)) < 1e-9
    engine, frame = run({**PARAMETRIC, "disturbance.amplitude": gamma, "disturbance.frequency": eps}, 20000)
    t, y = frame.steps * engine.dt, np.abs(frame.deflection[:, 0])
    assert y[t >= 15.0].max() <= 1.2 * y[t < 5.0].max()


# -- 5. setpoints and trajectories in three axes ------------------------------------------------

def servo_step(target: float, bandwidth: float, t: np.ndarray) -> np.ndarray:
    """s(t) = r(1 − (1 + ω_s t) e^{−ω_s t}): the critically damped servo's step response."""
    return target * (1.0 - (1.0 + bandwidth * t) * np.exp(-bandwidth * t))


def test_a_three_axis_setpoint_moves_the_named_joints_along_the_servo_step_response():
    """set_reference({0: x, 2: z}) from make_setpoints: x and z follow the servo's closed-form step
    response within its first-order discretisation (error ∝ ω_s dt, halves with dt), y stays put."""
    targets = [0.01, 0.02, -0.008]  # ω_s² r < 50 m/s²: no acceleration clipping
    errors = {}
    for dt in (1e-3, 5e-4):
        engine = Engine({"stage.joints": XYZ, "motion.profile": "setpoint", "disturbance.amplitude": 0.0,
                         "sim.dt": dt})
        references = make_setpoints(0.0, XYZ, targets)
        engine.set_reference({0: references[0], 2: references[2]})
        frame = engine.advance(int(round(1.0 / dt)))
        t, ws = frame.steps * dt, engine.config["stage.servo_bandwidth"]
        for j in (0, 2):
            error = np.abs(frame.joint_position[:, j] - servo_step(targets[j], ws, t)).max()
            assert error <= 0.25 * ws * dt * abs(targets[j])  # measured 0.19 ω_s dt |r|
            assert frame.joint_position[-1, j] == pytest.approx(targets[j], abs=1e-12)
            errors[dt, j] = error
        assert np.all(frame.joint_position[:, 1] == 0.0) and np.all(frame.joint_velocity[:, 1] == 0.0)
    for j in (0, 2):
        assert errors[1e-3, j] / errors[5e-4, j] == pytest.approx(2.0, rel=0.05)


def test_a_joint_trajectory_naming_only_z_moves_only_z():
    """A JointTrajectory for 'z' alone (0.02 m at 0.5 s, 0.03 m at 1 s) sent while x settles on a
    setpoint: z reaches 0.03 m, x and y do exactly what they do without the trajectory."""
    def point(position, seconds):
        return SimpleNamespace(positions=[position], velocities=[],
                               time_from_start=SimpleNamespace(sec=int(seconds), nanosec=int(round(seconds % 1 * 1e9))))

    message = SimpleNamespace(joint_names=["z"], points=[point(0.02, 0.5), point(0.03, 1.0)])
    reference = reference_from_message("trajectory", message, XYZ)
    assert list(reference) == [2]
    engines = [Engine({"stage.joints": XYZ, "motion.profile": "setpoint", "disturbance.amplitude": 0.0})
               for _ in range(2)]
    for engine in engines:
        engine.set_reference({0: make_setpoints(0.0, XYZ, [0.01, 0.0, 0.0])[0]})
        engine.advance(100)
    engines[0].set_reference(reference)
    moved, still = (engine.advance(1500) for engine in engines)
    assert np.array_equal(moved.joint_position[:, :2], still.joint_position[:, :2])
    assert np.array_equal(moved.joint_velocity[:, :2], still.joint_velocity[:, :2])
    assert np.all(still.joint_position[:, 2] == 0.0)
    assert moved.joint_position[-1, 2] == pytest.approx(0.03, abs=1e-9)


# -- 6. constant acceleration along the arm -----------------------------------------------------

def test_constant_acceleration_along_the_arm_past_buckling_is_refused_and_nothing_applied():
    """Arm along +x, motion.axis ±x: a_ax = ∓a compresses the arm for ±a > 0. Past a_cr =
    7.837 EI/(ρA L³) = 86.21 m/s² (Greenhill) apply() raises naming motion.acceleration and leaves
    engine.config as it was; just below, or pulling the arm, is applied."""
    rho_a, ei, _, length = beam_constants({})
    critical = greenhill() * ei / (rho_a * length**3)
    engine = Engine({"stage.joints": XYZ, "motion.axis": "+x"})
    before = copy.deepcopy(engine.config)
    with pytest.raises(ParameterError) as err:
        engine.apply({"motion.acceleration": 1.01 * critical})
    assert err.value.name == "motion.acceleration"
    assert engine.config == before and engine.pending_reset == {}
    frame = engine.advance(10)
    assert np.all(frame.axial == -0.1)  # still the old 0.1 m/s² tip-first
    for fine in (0.99 * critical, -1.01 * critical):
        engine.apply({"motion.acceleration": fine})
        assert engine.config["motion.acceleration"] == fine
    backwards = Engine({"stage.joints": XYZ, "motion.axis": "-x", **AT_REST})
    before = copy.deepcopy(backwards.config)
    with pytest.raises(ParameterError) as err:  # −x backwards at −a: tip-first again
        backwards.apply({"motion.profile": "constant_acceleration", "motion.acceleration": -1.01 * critical})
    assert err.value.name == "motion.acceleration"
    assert backwards.config == before
    with pytest.raises(ParameterError):
        Engine({"stage.joints": XYZ, "motion.axis": "+x", "motion.acceleration": 1.01 * critical})


# -- 7. the weight on a vertical joint ----------------------------------------------------------

@pytest.mark.parametrize("arm", [HANGING, STANDING, {"stage.joints": XYZ, "model.planes": "both"}],
                         ids=["hanging", "standing", "horizontal-both-planes"])
def test_the_vertical_joint_carries_the_weight_at_rest(arm):
    """At rest the z joint's drive force is (m_s + ρAL)·g, whatever the arm's orientation and its
    vibration in the other directions (the horizontal arm's width plane sags along z, statically)."""
    engine, frame = run({**arm, **AT_REST}, 500)
    rho_a, _, _, length = beam_constants({})
    weight = (engine.config["stage.mass"] + rho_a * length) * G
    assert np.abs(frame.joint_effort[:, 2] - weight).max() <= 1e-9 * weight


# -- 8. block independence ----------------------------------------------------------------------

BLOCK_RUNS = {
    "setpoint": {**HANGING, "model.planes": "both", "disturbance.axis": "+z", "disturbance.amplitude": 0.002,
                 "disturbance.frequency": 30.0, "motion.profile": "setpoint"},
    "axial-acceleration": {**HANGING, "model.planes": "both", "disturbance.axis": "+x",
                           "motion.axis": "+z", "motion.acceleration": 0.5},
}


@pytest.mark.parametrize("name", sorted(BLOCK_RUNS))
def test_a_three_axis_axial_run_does_not_depend_on_how_it_is_cut_into_blocks(name):
    """advance(1000) equals advance(1) + advance(999), 7 + 500 + 493 and a thousand one-step blocks
    (the node in real time), field by field, to the bit."""
    def cut(blocks):
        engine = Engine(BLOCK_RUNS[name])
        if name == "setpoint":
            points = make_setpoints(0.0, XYZ, [0.005, -0.003, 0.004])
            engine.set_reference({0: points[0], 2: points[2]})
        return [engine.advance(n) for n in blocks]

    whole, = cut([1000])
    assert whole.axial is not None and len(whole.plane_eta) == 2
    for blocks in ([1, 999], [7, 500, 493], [1] * 1000):
        parts = cut(blocks)
        for field in dataclasses.fields(whole):
            value = getattr(whole, field.name)
            if isinstance(value, tuple):
                for i, array in enumerate(value):
                    assert np.array_equal(array, np.concatenate([getattr(p, field.name)[i] for p in parts])), field.name
            else:
                assert np.array_equal(value, np.concatenate([getattr(p, field.name) for p in parts])), field.name


# -- the sign of disturbance.axis ---------------------------------------------------------------

ANTIPHASE = {"motion.profile": "hold", "disturbance.amplitude": 0.002, "disturbance.frequency": 20.0,
             "disturbance.phase": 0.3}


def test_a_negative_disturbance_axis_bends_the_arm_in_antiphase():
    """disturbance.axis −y shakes the carriage by −γ sin(εt + φ) = γ sin(εt + φ + π): the bending
    is ``simulate``'s with φ + π, to 1e-12 of the peak."""
    engine, frame = run({**ANTIPHASE, "disturbance.axis": "-y"}, 2000)
    oracle = simulate(StageMotion(Hold(), HarmonicDisturbance(0.002, 20.0, 0.3 + math.pi)), 2.0).tip_deflection[1:]
    assert np.abs(frame.deflection[:, 1] - oracle).max() <= 1e-12 * np.abs(oracle).max()


def test_a_negative_disturbance_axis_moves_the_published_carriage_in_antiphase():
    """disturbance.axis −y: the carriage and the joint move by −γ sin(εt + φ) (geometry.py:
    "the carriage moves by ±γ sin(εt + φ)"), and the drive force is ``simulate``'s with φ + π."""
    engine, frame = run({**ANTIPHASE, "disturbance.axis": "-y"}, 2000)
    t = frame.steps * engine.dt
    expected = -0.002 * np.sin(20.0 * t + 0.3)
    assert np.abs(frame.carriage[:, 1] - expected).max() <= 1e-15
    assert np.abs(frame.joint_position[:, 0] - expected).max() <= 1e-15
    oracle = simulate(StageMotion(Hold(), HarmonicDisturbance(0.002, 20.0, 0.3 + math.pi)), 2.0).drive_force(1.0)[1:]
    assert np.abs(frame.joint_effort[:, 0] - oracle).max() <= 1e-12 * np.abs(oracle).max()


def test_a_live_acceleration_that_buckles_the_arm_after_a_pending_reset_is_refused_now():
    """A standing arm, its constant acceleration along +z; motion.axis −z waits for the reset. A
    live motion.acceleration fine for the running arm but buckling after that reset is refused
    when set, naming it, with nothing applied (not only when the reset fails later)."""
    from ftrm_ros.model.errors import ParameterError
    engine = Engine({**HANGING, "beam.axis": "+z", "motion.axis": "+z", "motion.acceleration": 10.0})
    assert engine.apply({"motion.axis": "-z"}) == ["motion.axis"]
    before, pending = dict(engine.config), engine.pending_reset
    with pytest.raises(ParameterError) as err:
        engine.apply({"motion.acceleration": -80.0})  # now: tension 70; after the reset: 89.8 compression
    assert err.value.name == "motion.acceleration"
    assert dict(engine.config) == before and engine.pending_reset == pending
    engine.reset()  # the pending change still builds
    assert engine.geometry.axial_loaded and engine.config["motion.axis"] == "-z"


@pytest.mark.parametrize("config", [{}, {"motion.profile": "constant_velocity"}, {"beam.damping_ratio": 0.02}])
def test_the_papers_layout_takes_a_shortcut_with_the_general_paths_bits(config, monkeypatch):
    """The paper's layout builds its frames with fewer numpy calls (``Engine._paper_frame``) and a
    one-step block's running sums in Python floats: every field equals the general path's (the
    shortcut disabled) and a thousand one-step blocks equal one block, to the bit."""
    def frames(blocks, general=False):
        engine = Engine(config)
        if general:
            monkeypatch.setattr(type(engine.geometry), "is_paper", property(lambda self: False))
        out = [engine.advance(n) for n in blocks]
        monkeypatch.undo()
        return out

    def joined(parts, name):
        value = getattr(parts[0], name)
        if isinstance(value, tuple):
            return [np.concatenate([getattr(p, name)[i] for p in parts]) for i in range(len(value))]
        return np.concatenate([getattr(p, name) for p in parts]) if value is not None else None

    assert Engine(config).geometry.is_paper
    whole, = frames([1000])
    for parts in (frames([1] * 1000), frames([1000], general=True), frames([1] * 1000, general=True)):
        for field in dataclasses.fields(whole):
            a, b = joined([whole], field.name), joined(parts, field.name)
            if isinstance(a, list):
                assert all(np.array_equal(x, y) for x, y in zip(a, b)), field.name
            else:
                assert (a is None and b is None) or np.array_equal(a, b), field.name


# -- 10. the margins of an axially loaded arm ------------------------------------------------------

SHAKEN_SIDEWAYS = {"disturbance.axis": "+x", "disturbance.amplitude": 1e-3, "disturbance.frequency": 15.0}


@pytest.mark.parametrize("arm, omega_1", [(HANGING, 16.2264), (STANDING, 14.4809)], ids=["hanging", "standing"])
def test_the_margins_of_a_vertical_arm_are_about_its_loaded_modes(arm, omega_1):
    """A vertical arm shaken sideways: its thickness plane's margins are those of the modes under
    gravity (the published loaded first frequencies, as test_axial.py; 5 modes to 2e-3), not the
    unloaded 15.3788 rad/s, and equal ``margins`` of ``AxialModel.loaded_modes`` at g."""
    from ftrm_ros.model.stability import margins
    engine = Engine({**arm, **SHAKEN_SIDEWAYS})
    plane = engine.planes[0]
    assert plane.name == "thickness" and plane.margins.omega[0] == pytest.approx(omega_1, abs=2e-3)
    assert abs(plane.margins.omega[0] - 15.3788) > 0.8
    (gamma, eps, phi), = plane.harmonics
    assert (abs(gamma), eps) == (1e-3, 15.0)
    expected = margins(plane.axial.loaded_modes(G if arm is HANGING else -G), ((abs(gamma), eps, phi),),
                       engine.config["stability.criterion"], engine.config["stability.tolerance"])
    np.testing.assert_array_equal(plane.margins.margin, expected.margin)


def test_a_live_acceleration_along_the_arm_moves_its_margins_with_the_load():
    """Constant acceleration of the z joint pulls on the hanging arm (a_ax = g + a, as the frames
    carry it): the margins are rebuilt at the new load (margins_version counts it) and their first
    frequency is the loaded one there; a change that leaves the load as it was rebuilds nothing."""
    config = {**HANGING, **SHAKEN_SIDEWAYS, "motion.profile": "constant_acceleration", "motion.axis": "+z",
              "motion.acceleration": 0.0}
    engine = Engine(config)
    axial = engine.planes[0].axial
    version, first = engine.margins_version, engine.planes[0].margins.omega[0]
    assert first == pytest.approx(axial.frequencies(G)[0], rel=1e-12)
    engine.apply({"motion.acceleration": 5.0})
    assert engine.margins_version == version + 1
    moved = engine.planes[0].margins.omega[0]
    assert abs(moved - first) > 0.1
    assert moved == pytest.approx(axial.frequencies(G + 5.0)[0], rel=1e-12)  # the carriage accelerating up pulls
    assert np.all(engine.advance(3).axial == G + 5.0)  # the load the frames carry
    streams = list(engine._streams)
    engine.apply({"motion.acceleration": -2.0})  # the load only: the streams and their gains are kept
    assert engine.margins_version == version + 2 and engine._streams == streams
    assert engine.planes[0].margins.omega[0] == pytest.approx(axial.frequencies(G - 2.0)[0], rel=1e-12)
    engine.apply({"motion.velocity": 0.3})  # not the load
    assert engine.margins_version == version + 2


# -- 11. compression past buckling during a move --------------------------------------------------

def test_a_servo_move_along_the_arm_past_its_buckling_load_is_counted():
    """The hanging strip buckles under a compression a_cr = 7.837 EI/(ρA L³) = 86.21 m/s²
    (Greenhill). z setpoints 5 cm up and down with the servo's acceleration limit at 200 m/s²:
    the servo's acceleration or braking turns gravity's tension into a compression past a_cr for a
    while; the engine counts exactly the steps whose a_ax (frame.axial) is at or below −a_cr, and
    peak_compression is the largest −a_ax, at most the servo's limit less gravity's 9.81. Nothing
    is refused: the move happens (the linear model then diverges, which /diagnostics and the
    summary report)."""
    rho_a, ei, _, length = beam_constants({})
    critical = greenhill() * ei / (rho_a * length**3)
    counted = []
    for target in (0.05, -0.05):
        engine = Engine({**HANGING, **AT_REST, "motion.profile": "setpoint", "stage.max_acceleration": 200.0})
        assert critical < engine.buckling_load < 1.0001 * critical  # 5 modes: Rayleigh–Ritz, from above
        engine.apply_boundary(reference={2: make_setpoints(0.0, XYZ, [0.0, 0.0, target])[2]})
        axial = np.concatenate([engine.advance(100).axial for _ in range(5)])
        compressed = int(np.count_nonzero(axial <= -engine.buckling_load))
        assert engine.buckled_steps == compressed
        assert engine.peak_compression == max(0.0, -float(axial.min()))
        assert engine.peak_compression <= 200.0 - G + 1e-9
        counted.append(compressed)
    assert max(counted) > 0


def test_gravity_and_slow_moves_never_count_as_buckling():
    engine = Engine({**HANGING, **AT_REST, "motion.profile": "setpoint"})
    engine.apply_boundary(reference={2: make_setpoints(0.0, XYZ, [0.0, 0.0, 0.01])[2]})
    engine.advance(500)
    assert engine.buckled_steps == 0 and 0.0 <= engine.peak_compression < engine.buckling_load
    assert math.isinf(Engine().buckling_load) and Engine().buckled_steps == 0  # the paper's arm: no axial load
