"""The `sim` node in-process: interface, physics through the graph, inputs, parameters, services."""
import math

import numpy as np
import pytest
from conftest import Collector, call_service, start_sim
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from ftrm_ros.model.closed_form import mode_response
from ftrm_ros.model.modes import build_modal_model
from ftrm_ros.model.params import BeamParams, ModelParams
from ftrm_ros.model.simulate import InitialConditions

EXPECTED_TOPICS = {
    "/tip/deflection": "geometry_msgs/msg/Vector3Stamped",
    "/tip/position": "geometry_msgs/msg/PointStamped",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/modes": "std_msgs/msg/Float64MultiArray",
    "/stability/margins": "std_msgs/msg/Float64MultiArray",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/beam/marker": "visualization_msgs/msg/Marker",
    "/stage/setpoint": "trajectory_msgs/msg/JointTrajectoryPoint",
    "/stage/trajectory": "trajectory_msgs/msg/JointTrajectory",
}


def t_of(stamp):
    return stamp.sec + 1e-9 * stamp.nanosec


def test_topics_types_and_services_on_the_graph(ros):
    from std_srvs.srv import SetBool, Trigger
    start_sim(ros)
    probe = ros.probe()
    ros.wait_for(lambda: EXPECTED_TOPICS.items() <= {n: t[0] for n, t in probe.get_topic_names_and_types()}.items(),
                 timeout=30, what="all topics")
    assert probe.create_client(Trigger, "/reset").wait_for_service(timeout_sec=30)
    assert probe.create_client(SetBool, "/pause").wait_for_service(timeout_sec=30)
    assert ("ftrm_sim", "/") in probe.get_node_names_and_namespaces()
    margins_qos = probe.get_publishers_info_by_topic("/stability/margins")[0].qos_profile
    assert margins_qos.durability == DurabilityPolicy.TRANSIENT_LOCAL


def ns_of(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def wait_matched(ros, probe, *publishers):
    """Until each of the sim's ``publishers`` has matched the probe's subscription, both ways."""
    ros.wait_for(lambda: all(pub.get_subscription_count() >= 1 and probe.count_publishers(pub.topic_name) >= 1
                             for pub in publishers),
                 timeout=30, what="matching of " + ", ".join(pub.topic_name for pub in publishers))


#: Real-time factor while the probe's subscriptions match (one 1 ms step per 0.1 s of wall time),
#: before a test switches the node to as fast as possible (``go_flat_out``): so no message of
#: interest is published before the probe can receive it, and none is lost (as fast as possible
#: nothing is shed, and the probe's queues are deeper than the run).
SLOW_START = 0.01


def go_flat_out(ros, probe, sim, *publishers):
    """Wait for matching, then run as fast as possible; return the simulation time at matching [ns]."""
    wait_matched(ros, probe, *publishers)
    matched_ns = sim.now_ns
    result = set_params(probe, {"sim.realtime_factor": 0.0})
    assert result.successful, result.reason
    return matched_ns


def test_default_case_matches_closed_form(ros):
    from geometry_msgs.msg import Vector3Stamped
    probe = ros.probe()
    got = Collector(probe, Vector3Stamped, "/tip/deflection", QoSProfile(depth=1000))
    sim = start_sim(ros, **{"sim.realtime_factor": SLOW_START, "sim.duration": 3.0, "sim.publish_rate": 100.0})
    matched_ns = go_flat_out(ros, probe, sim, sim.pub_deflection)
    ros.wait_for(lambda: got.messages and ns_of(got.messages[-1].header.stamp) == 3_000_000_000,
                 event=got.event, timeout=30, what="the tip deflection at the end of the run (3 s)")
    stamps = np.array([ns_of(msg.header.stamp) for msg in got.messages])
    # Every 10 ms step from the first received to the end, in order, none lost or repeated; the
    # first is no later than the first publish step after matching.
    assert 0 < stamps[0] <= matched_ns + 10_000_000, (stamps[0], matched_ns)
    np.testing.assert_array_equal(stamps, np.arange(stamps[0], 3_000_000_001, 10_000_000))
    assert stamps.size >= 290
    m = build_modal_model(BeamParams(), ModelParams(num_modes=5))
    x0 = InitialConditions().modal_state(m)
    t = stamps * 1e-9
    w = np.array([msg.vector.y for msg in got.messages])
    ref = sum(mode_response(m.omega[i], 0.0, m.tip_participation[i], t, acceleration=0.1, amplitude=0.001,
                            frequency=15.0, eta0=x0[i, 0], eta_dot0=x0[i, 1]) for i in range(5))
    assert np.abs(w - ref).max() < 1e-9 * np.abs(ref).max()
    assert {msg.header.frame_id for msg in got.messages} == {"stage"}


def test_rates_on_the_simulation_clock(ros):
    """Each topic at its rate on the simulation clock, counted over a whole run (the wall-clock
    rates are measured by bench/bench_node_rates.py)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from std_msgs.msg import Float64MultiArray
    from visualization_msgs.msg import Marker
    probe = ros.probe()
    tip = Collector(probe, Vector3Stamped, "/tip/deflection", QoSProfile(depth=1000))
    marker = Collector(probe, Marker, "/beam/marker", QoSProfile(depth=1000))
    diags = Collector(probe, DiagnosticArray, "/diagnostics", QoSProfile(depth=100))
    margins = Collector(probe, Float64MultiArray, "/stability/margins",
                        QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                   reliability=ReliabilityPolicy.RELIABLE))
    sim = start_sim(ros, **{"sim.realtime_factor": SLOW_START, "sim.duration": 2.0, "sim.publish_rate": 200.0})
    matched_ns = go_flat_out(ros, probe, sim, sim.pub_deflection, sim.pub_marker, sim.pub_diagnostics,
                             sim.pub_margins)
    # Before the first margins update (0.1 s): the only margins published so far are the latched ones.
    assert matched_ns < 100_000_000, f"matching took {matched_ns * 1e-9:.3f} s of simulated time"
    ros.wait_for(lambda: diags.messages and ns_of(diags.messages[-1].header.stamp) == 2_000_000_000,
                 event=diags.event, timeout=30, what="the diagnostics at the end of the run (2 s)")
    ros.wait_for(lambda: tip.messages and ns_of(tip.messages[-1].header.stamp) == 2_000_000_000,
                 event=tip.event, timeout=30, what="the tip deflection at 2 s")
    ros.wait_for(lambda: len(margins.messages) >= 21, event=margins.event, timeout=30, what="21 margins")
    # 30 Hz marker: the 1 ms step at or after each multiple j P of its period, i.e. ceil(j P / 1 ms).
    marker_period = 33_333_333
    expected_markers = [-(-j * marker_period // 1_000_000) * 1_000_000 for j in range(1, 61)]
    assert expected_markers[-1] == 2_000_000_000
    ros.wait_for(lambda: marker.messages and ns_of(marker.messages[-1].header.stamp) == 2_000_000_000,
                 event=marker.event, timeout=30, what="the marker at 2 s")
    ros.wait_for(lambda: sim.done, timeout=30, what="the end of the run")
    # 200 Hz: every 5 ms, from the first one after matching to the end.
    stamps = np.array([ns_of(m.header.stamp) for m in tip.messages])
    assert stamps[0] <= matched_ns + 5_000_000
    np.testing.assert_array_equal(stamps, np.arange(stamps[0], 2_000_000_001, 5_000_000))
    got_markers = [ns_of(m.header.stamp) for m in marker.messages]
    assert got_markers == [s for s in expected_markers if s >= got_markers[0]]
    assert got_markers[0] <= matched_ns + marker_period + 1_000_000
    # 1 Hz diagnostics at 1 s and 2 s; 10 Hz margins: the latched one, then 0.1 s, 0.2 s, ... 2.0 s
    # (no later: the run ended), all equal (nothing changed).
    assert [ns_of(d.header.stamp) for d in diags.messages] == [1_000_000_000, 2_000_000_000]
    assert len(margins.messages) == 21
    assert all(list(m.data) == list(margins.messages[0].data) for m in margins.messages)
    assert len(margins.messages[0].data) == 5


def test_setpoint_following_and_trajectory(ros):
    from builtin_interfaces.msg import Duration
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    probe = ros.probe()
    joints = Collector(probe, JointState, "/joint_states")
    sim = start_sim(ros, **{"motion.profile": "setpoint", "disturbance.amplitude": 0.0, "sim.realtime_factor": 1.0, "sim.publish_rate": 200.0})
    pub = probe.create_publisher(JointTrajectoryPoint, "/stage/setpoint", 10)
    ros.wait_for(lambda: pub.get_subscription_count() and sim.count_publishers("/stage/setpoint"), timeout=30, what="matched")
    pub.publish(JointTrajectoryPoint(positions=[0.05]))
    ros.wait_for(lambda: joints.messages and abs(joints.messages[-1].position[0] - 0.05) < 1e-4,
                 event=joints.event, timeout=30, what="stage at 0.05 m")
    stamps = np.array([t_of(m.header.stamp) for m in joints.messages])
    accelerations = np.diff([m.velocity[0] for m in joints.messages]) / np.diff(stamps)
    assert np.abs(accelerations).max() <= 50.0 + 1e-6  # servo limit: no differentiation spikes
    traj_pub = probe.create_publisher(JointTrajectory, "/stage/trajectory", 10)
    ros.wait_for(lambda: traj_pub.get_subscription_count() and sim.count_publishers("/stage/trajectory"),
                 timeout=30, what="matched")
    traj = JointTrajectory(joint_names=["stage"])
    traj.points = [JointTrajectoryPoint(positions=[0.05], time_from_start=Duration(sec=0)),
                   JointTrajectoryPoint(positions=[0.15], time_from_start=Duration(sec=1))]
    traj_pub.publish(traj)
    ros.wait_for(lambda: abs(joints.messages[-1].position[0] - 0.15) < 1e-4, event=joints.event, timeout=30,
                 what="stage at 0.15 m")
    assert sim.rejected_inputs == 0


def test_bad_inputs_are_rejected_and_outputs_stay_finite(ros):
    from builtin_interfaces.msg import Duration
    from geometry_msgs.msg import Vector3Stamped
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    probe = ros.probe()
    tip = Collector(probe, Vector3Stamped, "/tip/deflection")
    sim = start_sim(ros, **{"motion.profile": "setpoint", "sim.realtime_factor": 1.0, "sim.publish_rate": 100.0})
    pub = probe.create_publisher(JointTrajectoryPoint, "/stage/setpoint", 10)
    traj_pub = probe.create_publisher(JointTrajectory, "/stage/trajectory", 10)
    ros.wait_for(lambda: pub.get_subscription_count() and traj_pub.get_subscription_count()
                 and sim.count_publishers("/stage/setpoint") and sim.count_publishers("/stage/trajectory"),
                 timeout=30, what="matched")

    def rejected(publisher, msg):
        before = sim.rejected_inputs
        publisher.publish(msg)
        ros.wait_for(lambda: sim.rejected_inputs == before + 1, timeout=30, what=f"rejection of {msg}")

    for positions in ([math.nan], [math.inf], [], [0.1, 0.2], [1e300], [5e-324, 1.0]):
        rejected(pub, JointTrajectoryPoint(positions=positions))
    rejected(pub, JointTrajectoryPoint(positions=[0.01], velocities=[math.nan]))
    rejected(traj_pub, JointTrajectory(joint_names=["stage"], points=[
        JointTrajectoryPoint(positions=[0.0], time_from_start=Duration(sec=1)),
        JointTrajectoryPoint(positions=[0.1], time_from_start=Duration(sec=0))]))
    rejected(traj_pub, JointTrajectory(joint_names=["x"], points=[JointTrajectoryPoint(positions=[0.0])]))
    rejected(traj_pub, JointTrajectory(joint_names=["stage"]))
    count = len(tip.messages)
    ros.wait_for(lambda: len(tip.messages) > count + 50, event=tip.event, timeout=30, what="still publishing")
    assert all(math.isfinite(m.vector.y) for m in tip.messages)
    assert (sim.rejected_inputs, sim.accepted_inputs) == (10, 0)
    # Nothing was accepted: no reference yet (setpoint profile from the start), the stage is where
    # it started.
    assert sim.engine.reference is None and sim.engine.stage_position0 == 0.0
    # A valid setpoint after them is taken as it is.
    pub.publish(JointTrajectoryPoint(positions=[0.02]))
    ros.wait_for(lambda: sim.engine.reference is not None, timeout=30, what="the valid setpoint applied")
    ref = sim.engine.reference
    assert list(ref.positions) == [0.02] and ref.velocities is None and ref.accelerations is None
    assert ref.times.size == 1 and 0 < ref.times[0] <= sim.engine.time
    assert (sim.rejected_inputs, sim.accepted_inputs) == (10, 1)


def set_params(probe, params, timeout=30):
    from rcl_interfaces.srv import SetParametersAtomically
    client = probe.create_client(SetParametersAtomically, "/ftrm_sim/set_parameters_atomically")
    request = SetParametersAtomically.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                          for k, v in params.items()])
    return call_service(client, request, timeout).result


def test_live_parameter_change_and_atomic_rejection(ros):
    from std_msgs.msg import Float64MultiArray
    probe = ros.probe()
    latched = QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    margins = Collector(probe, Float64MultiArray, "/stability/margins", latched)
    sim = start_sim(ros, **{"sim.realtime_factor": 1.0, "sim.publish_rate": 100.0})
    ros.wait_for(lambda: margins.messages, event=margins.event, timeout=30, what="latched margins")
    omega1 = sim.engine.modal.omega[0]
    assert margins.messages[-1].data[0] < 0  # 15 rad/s is inside mode 1's band for W* = 5 mm
    assert margins.messages[-1].layout.dim[0].label == "mode"

    result = set_params(probe, {"disturbance.frequency": 60.0})
    assert result.successful, result.reason
    ros.wait_for(lambda: sim.engine.config["disturbance.frequency"] == 60.0, timeout=30, what="applied at a step")
    ros.wait_for(lambda: margins.messages[-1].data[0] > 0, event=margins.event, timeout=30, what="margins updated")
    # Outside the band now: the distance from 60 rad/s to the band's upper edge, where the
    # stationary amplitude of mode 1 falls to W* = 5 mm (root of the closed form).
    from scipy.optimize import brentq

    from ftrm_ros.model.closed_form import stationary_amplitude
    p1 = sim.engine.modal.tip_participation[0]
    upper = brentq(lambda e: stationary_amplitude(omega1, 0.0, p1, 0.001, e) - 0.005, omega1, 60.0)
    assert margins.messages[-1].data[0] == pytest.approx(60.0 - upper, rel=1e-9)

    before = dict(sim.engine.config)
    mixed = set_params(probe, {"disturbance.frequency": 20.0, "disturbance.amplitude": -1.0})
    assert not mixed.successful and "disturbance.amplitude" in mixed.reason
    cross = set_params(probe, {"sim.publish_rate": 5000.0})
    assert not cross.successful and "sim.publish_rate" in cross.reason
    wrong_type = set_params(probe, {"beam.length": "long"})
    assert not wrong_type.successful
    read_only = set_params(probe, {"record.path": "/tmp/x.mcap"})
    assert not read_only.successful
    assert sim.get_parameter("disturbance.frequency").value == 60.0
    assert {k: v for k, v in sim.engine.config.items()} == before


def test_reset_applies_pending_beam_values_and_pause_stops_time(ros):
    from geometry_msgs.msg import Vector3Stamped
    from std_srvs.srv import SetBool, Trigger
    probe = ros.probe()
    tip = Collector(probe, Vector3Stamped, "/tip/deflection", QoSProfile(depth=1000))
    sim = start_sim(ros, **{"sim.realtime_factor": 2.0, "sim.publish_rate": 100.0})
    period_ns = 10_000_000
    wait_matched(ros, probe, sim.pub_deflection)
    ros.wait_for(lambda: tip.messages, event=tip.event, timeout=30, what="a first tip deflection")
    assert set_params(probe, {"beam.length": 0.5}).successful
    ros.wait_for(lambda: sim.engine.pending_reset.get("beam.length") == 0.5, timeout=30, what="held for reset")
    assert sim.engine.modal.beam.length == 0.575

    pause = probe.create_client(SetBool, "/pause")
    assert call_service(pause, SetBool.Request(data=True), 30).success
    ros.wait_for(lambda: sim.paused, timeout=30, what="paused")
    frozen = sim.engine.step_index
    frozen_ns = sim.now_ns
    assert frozen_ns == frozen * 1_000_000  # no reset yet: the simulation clock is the step count
    # The last message published before the pause: the last 10 ms step up to the frozen one.
    last_ns = frozen_ns - frozen_ns % period_ns
    ros.wait_for(lambda: any(ns_of(m.header.stamp) == last_ns for m in tip.messages), event=tip.event,
                 timeout=30, what=f"the tip deflection stamped {last_ns} ns (the last before the pause)")
    assert call_service(pause, SetBool.Request(data=True), 30).success  # a second round trip: time did not move
    assert sim.engine.step_index == frozen and sim.now_ns == frozen_ns
    assert max(ns_of(m.header.stamp) for m in tip.messages) == last_ns

    # Reset while paused: the pending beam length applies, the physics' time restarts at 0, the
    # simulation clock stays where it was (it keeps running across reset, without a jump).
    reply = call_service(probe.create_client(Trigger, "/reset"), Trigger.Request(), 30)
    assert reply.success and "beam.length" in reply.message
    # The physics thread applies the reset in parts (model, state, clock offset): wait for all.
    ros.wait_for(lambda: sim.engine.modal.beam.length == 0.5 and sim.engine.step_index == 0
                 and sim.now_ns == frozen_ns, timeout=30, what="reset applied (model, state and clock)")
    assert sim.paused and sim.engine.time == 0.0
    m = build_modal_model(BeamParams(length=0.5), ModelParams(num_modes=5))
    np.testing.assert_allclose(sim.engine.modal.omega, m.omega)
    before = len(tip.messages)

    assert call_service(pause, SetBool.Request(data=False), 30).success
    ros.wait_for(lambda: len(tip.messages) >= before + 20, event=tip.event, timeout=30,
                 what="20 tip deflections after the reset")
    # After it: stamped from the reset time on, every 10 ms of the new run, none before it, and the
    # deflection is the 0.5 m beam's closed form from t = 0 at the reset time.
    after = tip.messages[before:]
    stamps = np.array([ns_of(msg.header.stamp) for msg in after])
    np.testing.assert_array_equal(stamps, frozen_ns + period_ns * np.arange(1, len(after) + 1))
    t = (stamps - frozen_ns) * 1e-9
    x0 = InitialConditions().modal_state(m)
    ref = sum(mode_response(m.omega[i], 0.0, m.tip_participation[i], t, acceleration=0.1, amplitude=0.001,
                            frequency=15.0, eta0=x0[i, 0], eta_dot0=x0[i, 1]) for i in range(5))
    w = np.array([msg.vector.y for msg in after])
    assert np.abs(w - ref).max() < 1e-9 * np.abs(ref).max()


def expected_mode_diagnostics(model, amplitude=0.001, frequency=15.0, tolerance=0.005):
    """Per mode, what /diagnostics must report for an undamped model, from the band edges in
    closed form: W_n(eps) = |p_n| gamma eps^2 / |omega_n^2 - eps^2| = W* at
    eps^2 = W* omega_n^2 / (W* +- |p_n| gamma)."""
    out = []
    for omega, p in zip(model.omega, np.abs(model.tip_participation)):
        assert p * amplitude < tolerance  # so every band has an upper edge
        lo = omega * math.sqrt(tolerance / (tolerance + p * amplitude))
        hi = omega * math.sqrt(tolerance / (tolerance - p * amplitude))
        amplification = frequency**2 / abs(omega**2 - frequency**2)
        predicted = p * amplitude * amplification
        if lo <= frequency <= hi:
            margin = -min(frequency - lo, hi - frequency)
        else:
            margin = lo - frequency if frequency < lo else frequency - hi
        level = "ERROR" if margin < 0 else ("WARN" if predicted > 0.5 * tolerance else "OK")
        out.append((level, {"omega_n [rad/s]": omega, "detuning [rad/s]": frequency - omega,
                            "band_half_width [rad/s]": 0.5 * (hi - lo), "margin [rad/s]": margin,
                            "amplification": amplification, "predicted_amplitude [m]": predicted}))
    return out


def test_clock_diagnostics_marker_modes_and_joint_states(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import Vector3Stamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from visualization_msgs.msg import Marker

    from ftrm_ros.model.motion import ConstantAcceleration, HarmonicDisturbance, StageMotion
    from ftrm_ros.model.simulate import simulate
    probe = ros.probe()
    deep = QoSProfile(depth=1000)
    clock = Collector(probe, Clock, "/clock", deep)
    diags = Collector(probe, DiagnosticArray, "/diagnostics", deep)
    marker = Collector(probe, Marker, "/beam/marker", deep)
    modes = Collector(probe, Float64MultiArray, "/modes", deep)
    joints = Collector(probe, JointState, "/joint_states", deep)
    tip = Collector(probe, Vector3Stamped, "/tip/deflection", deep)
    sim = start_sim(ros, **{"sim.realtime_factor": 1.0, "sim.publish_rate": 50.0, "sim.publish_clock": True, "sim.clock_rate": 50.0,
                            "stage.mass": 2.0})
    wait_matched(ros, probe, sim.pub_clock, sim.pub_diagnostics, sim.pub_marker, sim.pub_modes, sim.pub_joints,
                 sim.pub_deflection)
    ros.wait_for(lambda: len(diags.messages) >= 2 and len(marker.messages) >= 20 and len(clock.messages) >= 50
                 and len(modes.messages) >= 50 and len(tip.messages) >= 50 and joints.messages,
                 timeout=30, what="2 diagnostics, 20 markers, 50 clock, modes and tip messages, a joint state")
    batch = simulate(StageMotion(ConstantAcceleration(0.1), HarmonicDisturbance(0.001, 15.0)), 60.0)
    period_ns = 20_000_000  # 50 Hz
    # /clock carries the simulation time of the published steps: every 20 ms, in order, and the
    # same instants as the stamps of the tip deflections.
    ticks = np.array([ns_of(c.clock) for c in clock.messages])
    assert ticks.size >= 50 and ticks[0] > 0 and ticks[0] % period_ns == 0
    np.testing.assert_array_equal(ticks, ticks[0] + period_ns * np.arange(ticks.size))
    tip_stamps = [ns_of(m.header.stamp) for m in tip.messages]
    common = set(range(max(ticks[0], tip_stamps[0]), min(ticks[-1], tip_stamps[-1]) + 1, period_ns))
    assert len(common) >= 40
    assert common <= set(ticks.tolist()) and common <= set(tip_stamps)

    # One status per mode plus the simulator, at whole seconds of simulation time, 1 s apart.
    stamps = [ns_of(d.header.stamp) for d in diags.messages]
    assert stamps[0] % 1_000_000_000 == 0 and np.all(np.diff(stamps) == 1_000_000_000), stamps
    last = diags.messages[-1]
    status = last.status
    assert [st.name for st in status] == [f"/ftrm_sim: mode {n}" for n in range(1, 6)] + ["/ftrm_sim: simulator"]
    level = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN, "ERROR": DiagnosticStatus.ERROR}
    expected = expected_mode_diagnostics(batch.model)
    assert expected[0][0] == "ERROR"  # mode 1 is inside its band at 15 rad/s
    for st, (want_level, want) in zip(status, expected):
        values = {kv.key: kv.value for kv in st.values}
        assert st.level == level[want_level], st.name
        assert values.pop("criterion") == "amplitude"
        assert values.keys() == want.keys()
        for key, value in want.items():  # printed with 6 significant digits
            assert float(values[key]) == pytest.approx(value, rel=1e-5), (st.name, key)
    # The simulator: the time and tip deflection of the step it was published at, the configured
    # values, no input, no recording (rates and overrun counts are wall-clock figures: not checked).
    sim_values = {kv.key: kv.value for kv in status[-1].values}
    k = stamps[-1] // 1_000_000
    w = batch.tip_deflection[k]
    assert sim_values["simulation_time [s]"] == f"{stamps[-1] * 1e-9:.3f}"
    assert sim_values["tip_deflection_over_length"] == f"{abs(w) / 0.575:.4f}"
    assert sim_values["large_deflection"] == ("true" if abs(w) > 0.03 * 0.575 else "false") == "false"
    assert {key: sim_values[key] for key in ("rejected_inputs", "dropped_inputs", "failed_publications",
                                             "recording")} == {"rejected_inputs": "0", "dropped_inputs": "0",
                                                               "failed_publications": "0", "recording": "off"}
    assert int(sim_values["step_overruns"]) >= 0 and "achieved_realtime_factor" in sim_values

    # Marker: the deflected beam from the clamp (s) to the tip (s + w(L)), 21 points.
    last = marker.messages[-1]
    k = int(round(t_of(last.header.stamp) / 1e-3))
    assert last.type == Marker.LINE_STRIP and len(last.points) == 21 and last.header.frame_id == "world"
    assert last.points[0].y == pytest.approx(batch.stage_position[k], abs=1e-12)
    assert last.points[-1].y == pytest.approx(batch.tip_position[k], abs=1e-12)
    assert last.points[-1].x == pytest.approx(0.575)

    # /modes holds the modal tip contributions eta_n = phi_n(L) q_n of a published step (the
    # state the node steps): each message equals the batch's per-mode values at one step of the
    # 50 Hz grid, consecutive messages are consecutive steps, and the modes sum to the tip
    # deflection published for that same step.
    grid = np.arange(0, batch.t.size, period_ns // 1_000_000)
    on_grid = batch.mode_tip[:, grid]  # (modes, steps)
    tip_by_stamp = {ns_of(m.header.stamp): m.vector.y for m in tip.messages}
    steps, paired = [], 0
    for msg in modes.messages:
        assert msg.layout.dim[0].label == "mode" and msg.layout.dim[0].size == 5
        eta = np.array(msg.data)
        index = int(np.argmin(np.abs(on_grid - eta[:, None]).max(axis=0)))
        np.testing.assert_allclose(eta, on_grid[:, index], rtol=0, atol=1e-12)
        steps.append(int(grid[index]))
        if steps[-1] * 1_000_000 in tip_by_stamp:
            paired += 1
            assert eta.sum() == pytest.approx(tip_by_stamp[steps[-1] * 1_000_000], rel=1e-14, abs=1e-18)
    assert np.all(np.diff(steps) == period_ns // 1_000_000), steps
    assert paired >= 40

    # Joint effort is the drive force of the batch path.
    j = joints.messages[-1]
    k = int(round(t_of(j.header.stamp) / 1e-3))
    assert j.position[0] == pytest.approx(batch.stage_position[k], abs=1e-12)
    assert j.velocity[0] == pytest.approx(batch.stage_velocity[k], abs=1e-12)
    assert j.effort[0] == pytest.approx(batch.drive_force(2.0)[k], rel=1e-9, abs=1e-12)


def test_fast_run_whose_second_holds_more_messages_than_the_recorder_queue_completes(ros, tmp_path):
    """dt 0.1 ms at 10 kHz: one second of output (40 000 stream messages) exceeds the recorder's
    queue (20 000); blocks are sized to fit, nothing is dropped, and the run ends."""
    from mcap.reader import make_reader
    path = tmp_path / "dense.mcap"
    sim = start_sim(ros, **{"sim.dt": 1e-4, "sim.publish_rate": 10000.0, "sim.realtime_factor": 0.0,
                            "sim.duration": 1.5, "record.path": str(path)})
    ros.wait_for(lambda: sim.done, timeout=120, what="the 1.5 s run to end")
    sim.close()
    assert sim.recorder.messages_dropped == 0 and sim.recorder.error is None
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    assert counts["/tip/deflection"] == counts["/modes"] == 15000  # every 0.1 ms step of 1.5 s
