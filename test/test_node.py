"""The `sim` node in-process: interface, physics through the graph, inputs, parameters, services."""
import math
import threading

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from ftrm_ros.model.closed_form import mode_response
from ftrm_ros.model.modes import build_modal_model
from ftrm_ros.model.params import BeamParams, ModelParams
from ftrm_ros.model.simulate import InitialConditions

from conftest import call_service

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


def start_sim(ros, **params):
    from ftrm_ros.node import SimNode
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(SimNode(context=ros.context, parameter_overrides=overrides))


class Collector:
    """Subscribes to a topic and keeps every message; ``event`` wakes waiters."""

    def __init__(self, node, msg_type, topic, qos=None):
        self.messages = []
        self.event = threading.Event()
        node.create_subscription(msg_type, topic, self._on, qos or 100)

    def _on(self, msg):
        self.messages.append(msg)
        self.event.set()


def t_of(stamp):
    return stamp.sec + 1e-9 * stamp.nanosec


def test_topics_types_and_services_on_the_graph(ros):
    from std_srvs.srv import SetBool, Trigger
    start_sim(ros)
    probe = ros.probe()
    ros.wait_for(lambda: EXPECTED_TOPICS.items() <= {n: t[0] for n, t in probe.get_topic_names_and_types()}.items(),
                 what="all topics")
    assert probe.create_client(Trigger, "/reset").wait_for_service(timeout_sec=10)
    assert probe.create_client(SetBool, "/pause").wait_for_service(timeout_sec=10)
    assert ("ftrm_sim", "/") in probe.get_node_names_and_namespaces()
    margins_qos = probe.get_publishers_info_by_topic("/stability/margins")[0].qos_profile
    assert margins_qos.durability == DurabilityPolicy.TRANSIENT_LOCAL


def test_default_case_matches_closed_form(ros):
    from geometry_msgs.msg import Vector3Stamped
    probe = ros.probe()
    got = Collector(probe, Vector3Stamped, "/tip/deflection", QoSProfile(depth=1000))
    start_sim(ros, **{"sim.realtime_factor": 0.0, "sim.duration": 3.0, "sim.publish_rate": 100.0})
    ros.wait_for(lambda: len(got.messages) >= 250, event=got.event, what="250 tip deflections")
    m = build_modal_model(BeamParams(), ModelParams(num_modes=5))
    x0 = InitialConditions().modal_state(m)
    t = np.array([t_of(msg.header.stamp) for msg in got.messages])
    w = np.array([msg.vector.y for msg in got.messages])
    ref = sum(mode_response(m.omega[i], 0.0, m.tip_participation[i], t, acceleration=0.1, amplitude=0.001,
                            frequency=15.0, eta0=x0[i, 0], eta_dot0=x0[i, 1]) for i in range(5))
    assert np.all(np.diff(t) > 0)
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-9)  # 100 Hz on the simulation clock
    assert np.abs(w - ref).max() < 1e-9 * np.abs(ref).max()
    assert {msg.header.frame_id for msg in got.messages} == {"stage"}


def test_rates_in_real_time(ros):
    from geometry_msgs.msg import Vector3Stamped
    from std_msgs.msg import Float64MultiArray
    probe = ros.probe()
    tip = Collector(probe, Vector3Stamped, "/tip/deflection", QoSProfile(depth=1000))
    margins = Collector(probe, Float64MultiArray, "/stability/margins",
                        QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                   reliability=ReliabilityPolicy.RELIABLE))
    start_sim(ros, **{"sim.publish_rate": 200.0})
    ros.wait_for(lambda: len(tip.messages) >= 1, event=tip.event, timeout=15, what="first message")
    first = len(tip.messages)
    t_start = t_of(tip.messages[0].header.stamp)
    ros.wait_for(lambda: t_of(tip.messages[-1].header.stamp) - t_start >= 2.0, event=tip.event, what="2 s")
    received = len(tip.messages) - first
    # 2 s at 200 Hz: loose bounds (the tight figures are in BENCHMARKS.md).
    assert 0.8 * 400 <= received <= 1.05 * 400 + 2
    assert len(margins.messages) >= 10  # >= 10 Hz over ~2 s (latched first one included)


def test_setpoint_following_and_trajectory(ros):
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from builtin_interfaces.msg import Duration
    probe = ros.probe()
    joints = Collector(probe, JointState, "/joint_states")
    sim = start_sim(ros, **{"motion.profile": "setpoint", "disturbance.amplitude": 0.0, "sim.realtime_factor": 1.0, "sim.publish_rate": 200.0})
    pub = probe.create_publisher(JointTrajectoryPoint, "/stage/setpoint", 10)
    ros.wait_for(lambda: pub.get_subscription_count() and sim.count_publishers("/stage/setpoint"), what="matched")
    pub.publish(JointTrajectoryPoint(positions=[0.05]))
    ros.wait_for(lambda: joints.messages and abs(joints.messages[-1].position[0] - 0.05) < 1e-4,
                 event=joints.event, what="stage at 0.05 m")
    stamps = np.array([t_of(m.header.stamp) for m in joints.messages])
    accelerations = np.diff([m.velocity[0] for m in joints.messages]) / np.diff(stamps)
    assert np.abs(accelerations).max() <= 50.0 + 1e-6  # servo limit: no differentiation spikes
    traj_pub = probe.create_publisher(JointTrajectory, "/stage/trajectory", 10)
    ros.wait_for(lambda: traj_pub.get_subscription_count() and sim.count_publishers("/stage/trajectory"),
                 what="matched")
    traj = JointTrajectory(joint_names=["stage"])
    traj.points = [JointTrajectoryPoint(positions=[0.05], time_from_start=Duration(sec=0)),
                   JointTrajectoryPoint(positions=[0.15], time_from_start=Duration(sec=1))]
    traj_pub.publish(traj)
    ros.wait_for(lambda: abs(joints.messages[-1].position[0] - 0.15) < 1e-4, event=joints.event, timeout=15,
                 what="stage at 0.15 m")
    assert sim.rejected_inputs == 0


def test_bad_inputs_are_rejected_and_outputs_stay_finite(ros):
    from geometry_msgs.msg import Vector3Stamped
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from builtin_interfaces.msg import Duration
    probe = ros.probe()
    tip = Collector(probe, Vector3Stamped, "/tip/deflection")
    sim = start_sim(ros, **{"motion.profile": "setpoint", "sim.realtime_factor": 1.0, "sim.publish_rate": 100.0})
    pub = probe.create_publisher(JointTrajectoryPoint, "/stage/setpoint", 10)
    traj_pub = probe.create_publisher(JointTrajectory, "/stage/trajectory", 10)
    ros.wait_for(lambda: pub.get_subscription_count() and traj_pub.get_subscription_count()
                 and sim.count_publishers("/stage/setpoint") and sim.count_publishers("/stage/trajectory"))
    def rejected(publisher, msg):
        before = sim.rejected_inputs
        publisher.publish(msg)
        ros.wait_for(lambda: sim.rejected_inputs == before + 1, what=f"rejection of {msg}")

    for positions in ([math.nan], [math.inf], [], [0.1, 0.2], [1e300], [5e-324, 1.0]):
        rejected(pub, JointTrajectoryPoint(positions=positions))
    rejected(pub, JointTrajectoryPoint(positions=[0.01], velocities=[math.nan]))
    rejected(traj_pub, JointTrajectory(joint_names=["stage"], points=[
        JointTrajectoryPoint(positions=[0.0], time_from_start=Duration(sec=1)),
        JointTrajectoryPoint(positions=[0.1], time_from_start=Duration(sec=0))]))
    rejected(traj_pub, JointTrajectory(joint_names=["x"], points=[JointTrajectoryPoint(positions=[0.0])]))
    rejected(traj_pub, JointTrajectory(joint_names=["stage"]))
    count = len(tip.messages)
    ros.wait_for(lambda: len(tip.messages) > count + 50, event=tip.event, what="still publishing")
    assert all(math.isfinite(m.vector.y) for m in tip.messages)
    assert sim.engine.reference is None or np.all(np.isfinite(sim.engine.reference.positions))


def set_params(probe, params, timeout=10):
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
    ros.wait_for(lambda: margins.messages, event=margins.event, what="latched margins")
    omega1 = sim.engine.modal.omega[0]
    assert margins.messages[-1].data[0] < 0  # 15 rad/s is inside mode 1's band for W* = 5 mm
    assert margins.messages[-1].layout.dim[0].label == "mode"

    result = set_params(probe, {"disturbance.frequency": 60.0})
    assert result.successful, result.reason
    ros.wait_for(lambda: sim.engine.config["disturbance.frequency"] == 60.0, what="applied at a step")
    ros.wait_for(lambda: margins.messages[-1].data[0] > 0, event=margins.event, what="margins updated")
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
    tip = Collector(probe, Vector3Stamped, "/tip/deflection")
    sim = start_sim(ros, **{"sim.realtime_factor": 2.0, "sim.publish_rate": 100.0})
    assert set_params(probe, {"beam.length": 0.5}).successful
    ros.wait_for(lambda: sim.engine.pending_reset.get("beam.length") == 0.5, what="held for reset")
    assert sim.engine.modal.beam.length == 0.575

    call = call_service
    pause = probe.create_client(SetBool, "/pause")
    assert call(pause, SetBool.Request(data=True)).success
    ros.wait_for(lambda: sim.paused)
    frozen = sim.engine.step_index
    frozen_time = sim.now_ns * 1e-9
    assert call(pause, SetBool.Request(data=True)).success  # a second round trip: time did not move
    assert sim.engine.step_index == frozen
    assert max(t_of(m.header.stamp) for m in tip.messages) <= frozen_time + 1e-9
    assert call(pause, SetBool.Request(data=False)).success
    ros.wait_for(lambda: sim.engine.step_index > frozen + 10, what="running again")

    reply = call(probe.create_client(Trigger, "/reset"), Trigger.Request())
    assert reply.success and "beam.length" in reply.message
    ros.wait_for(lambda: sim.engine.modal.beam.length == 0.5, what="reset applied")
    stamp_after = sim.now_ns
    assert stamp_after > 0  # the simulation clock keeps running across reset
    m = build_modal_model(BeamParams(length=0.5), ModelParams(num_modes=5))
    np.testing.assert_allclose(sim.engine.modal.omega, m.omega)


def test_clock_diagnostics_marker_modes_and_joint_states(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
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
    start_sim(ros, **{"sim.realtime_factor": 1.0, "sim.publish_rate": 50.0, "sim.publish_clock": True,
                      "stage.mass": 2.0})
    ros.wait_for(lambda: len(diags.messages) >= 2 and len(marker.messages) >= 20, timeout=20, what="diagnostics")
    batch = simulate(StageMotion(ConstantAcceleration(0.1), HarmonicDisturbance(0.001, 15.0)), 60.0)
    # /clock carries the simulation time of the published steps.
    ticks = [t_of(c.clock) for c in clock.messages]
    np.testing.assert_allclose(np.diff(ticks), 0.02, atol=1e-9)
    # One status per mode plus the simulator; mode 1 is inside its band at 15 rad/s (ERROR).
    status = diags.messages[-1].status
    assert len(status) == 6
    assert status[0].level == DiagnosticStatus.ERROR and status[1].level == DiagnosticStatus.OK
    values = {kv.key: kv.value for kv in status[0].values}
    assert float(values["omega_n [rad/s]"]) == pytest.approx(batch.model.omega[0], rel=1e-5)
    sim_values = {kv.key: kv.value for kv in status[-1].values}
    assert {"achieved_realtime_factor", "step_overruns", "large_deflection"} <= sim_values.keys()
    # Marker: the deflected beam from the clamp (s) to the tip (s + w(L)), 21 points.
    last = marker.messages[-1]
    k = int(round(t_of(last.header.stamp) / 1e-3))
    assert last.type == Marker.LINE_STRIP and len(last.points) == 21 and last.header.frame_id == "world"
    assert last.points[0].y == pytest.approx(batch.stage_position[k], abs=1e-12)
    assert last.points[-1].y == pytest.approx(batch.tip_position[k], abs=1e-12)
    assert last.points[-1].x == pytest.approx(0.575)
    # Modes sum to the tip deflection; joint effort is the drive force of the batch path.
    m = modes.messages[-1]
    assert m.layout.dim[0].label == "mode" and m.layout.dim[0].size == 5
    j = joints.messages[-1]
    k = int(round(t_of(j.header.stamp) / 1e-3))
    assert j.position[0] == pytest.approx(batch.stage_position[k], abs=1e-12)
    assert j.velocity[0] == pytest.approx(batch.stage_velocity[k], abs=1e-12)
    assert j.effort[0] == pytest.approx(batch.drive_force(2.0)[k], rel=1e-9, abs=1e-12)
