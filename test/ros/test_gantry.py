"""The node in three axes (issue 12, item 3): config/gantry.yaml's vertical arm on an x-y-z stage,
both bending planes, every joint, ``stability/floquet`` latched, ``/diagnostics`` ERROR inside an
instability tongue, refusals of impossible geometry. Expected numbers come from the model's own
oracles (``floquet.characteristic_exponent``, ``AxialModel.frequencies``), not from the node."""
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import Collector, call_service, start_sim

TIMEOUT = 30.0
CONFIG = Path(__file__).parents[2] / "config"


def gantry(ros, *args):
    from ftrm_ros.ros.node import SimNode
    return ros.add(SimNode(context=ros.context, cli_args=[
        "--ros-args", "--params-file", str(CONFIG / "ftrm.yaml"), "--params-file", str(CONFIG / "gantry.yaml"),
        *args]))


def latched(probe, msg_type, topic):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    qos = QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
    return Collector(probe, msg_type, topic, qos)


def set_parameter(probe, name, value):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = probe.create_client(SetParameters, "/ftrm_sim/set_parameters")
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    return call_service(client, request, TIMEOUT).results[0]


def hanging_exponent(gamma, eps):
    from ftrm_ros.model.axial import build_axial_model
    from ftrm_ros.model.floquet import HillSystem, characteristic_exponent
    from ftrm_ros.model.params import BeamParams
    system = HillSystem.from_axial(build_axial_model(BeamParams()))
    return characteristic_exponent(system, 9.81, gamma * eps**2, eps)


def test_gantry_streams_every_joint_both_planes_and_latched_floquet(ros):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectoryPoint
    probe = ros.probe()
    joints = Collector(probe, JointState, "/joint_states", 1000)
    tip = Collector(probe, Vector3Stamped, "/tip/deflection", 1000)
    position = Collector(probe, PointStamped, "/tip/position", 1000)
    modes = Collector(probe, Float64MultiArray, "/modes", 1000)
    diag = Collector(probe, DiagnosticArray, "/diagnostics", 100)
    floquet = latched(probe, Float64MultiArray, "/stability/floquet")
    sim = gantry(ros)
    assert sim.engine.geometry.joints == ("x", "y", "z") and len(sim.engine.planes) == 2
    ros.wait_for(lambda: len(joints.messages) > 50 and len(tip.messages) > 50 and len(modes.messages) > 50
                 and len(position.messages) > 50 and floquet.messages, TIMEOUT, tip.event, "the gantry's streams")
    j = joints.messages[-1]
    assert list(j.name) == ["x", "y", "z"] and len(j.position) == len(j.velocity) == len(j.effort) == 3
    # The vertical joint, at rest, carries the arm's weight and shakes it: (m_s + ρAL)(g − γε² sin εt)
    # (no bending plane along z), at every stamp.
    mass = 1.0 + 7850.0 * 0.028 * 0.001 * 0.575
    for m in joints.messages:
        t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        assert m.effort[2] == pytest.approx(mass * (9.81 - 0.001 * 20.0**2 * math.sin(20.0 * t)), rel=1e-9)
    # Thickness along x bends; the width plane (along -y) carries no transverse load: exactly zero.
    assert any(abs(m.vector.x) > 1e-5 for m in tip.messages) and all(m.vector.y == 0.0 and m.vector.z == 0.0
                                                                      for m in tip.messages)
    # The tip hangs L below the carriage (the carriage moves by the 1 mm vertical shake).
    assert all(abs(m.point.z + 0.575) <= 0.001 + 1e-12 for m in position.messages)
    dims = [(d.label, d.size, d.stride) for d in modes.messages[-1].layout.dim]
    assert dims == [("plane", 2, 10), ("mode", 5, 5)] and len(modes.messages[-1].data) == 10
    first = floquet.messages[-1]
    assert [(d.label, d.size) for d in first.layout.dim] == [("plane", 2), ("exponent,tongue_margin", 2)]
    mu, margin, mu_w, margin_w = first.data
    assert mu == pytest.approx(0.0, abs=1e-6) and 0 < margin < math.inf  # 20 rad/s: outside every tongue
    assert margin_w == math.inf and mu_w == pytest.approx(0.0, abs=1e-6)

    # Into the principal tongue of the hanging arm: the exponent of the Hill system, ERROR.
    eps = 32.4529
    assert set_parameter(probe, "disturbance.frequency", eps).successful
    ros.wait_for(lambda: len(floquet.messages) > 1, 60.0, floquet.event, "new Floquet margins")
    mu, margin = floquet.messages[-1].data[:2]
    # The node's Hill system keeps the modes below 4ε (here modes 1, 2): within 0.1 % of all five.
    assert mu == pytest.approx(hanging_exponent(0.001, eps), rel=2e-3) and mu > 0.04 and margin < 0
    count = len(diag.messages)
    ros.wait_for(lambda: len(diag.messages) > count + 1, TIMEOUT, diag.event, "diagnostics after the change")
    levels = {s.name: s.level for s in diag.messages[-1].status}
    assert levels["/ftrm_sim: floquet thickness"] == b"\x02" and levels["/ftrm_sim: floquet width"] == b"\x00"
    simulator = next(s for s in diag.messages[-1].status if s.name == "/ftrm_sim: simulator")
    values = {v.key: v.value for v in simulator.values}
    # The arm hangs: gravity pulls it, the 1 mm shake at 32 rad/s takes ~1 m/s² of it, no compression.
    assert float(values["buckling_load [m/s^2]"]) == pytest.approx(sim.engine.buckling_load, rel=1e-5)
    assert values["steps_past_buckling"] == "0" and float(values["peak_axial_compression [m/s^2]"]) == 0.0

    # One setpoint, three positions: x and y go there, z stays.
    pub = probe.create_publisher(JointTrajectoryPoint, "/stage/setpoint", 10)
    ros.wait_for(lambda: pub.get_subscription_count() > 0, TIMEOUT, what="setpoint matched")
    target = JointTrajectoryPoint(positions=[0.01, -0.02, 0.0])

    def arrived():
        pub.publish(target)
        p = joints.messages[-1].position
        return abs(p[0] - 0.01) < 1e-4 and abs(p[1] + 0.02) < 1e-4
    ros.wait_for(arrived, TIMEOUT, joints.event, "x and y at the setpoint")
    assert abs(joints.messages[-1].position[2]) <= 0.001 + 1e-9  # z: only the shake
    assert sim.loop_error is None and ros.error is None


def gantry_values() -> dict:
    import yaml
    tree = yaml.safe_load((CONFIG / "gantry.yaml").read_text())["/**"]["ros__parameters"]
    return {f"{group}.{name}": value for group, values in tree.items() for name, value in values.items()}


@pytest.mark.parametrize(("bad", "name"), [
    ({"beam.thickness_axis": "-z"}, "beam.thickness_axis"),             # parallel to the arm
    ({"beam.axis": "+z", "beam.length": 3.0}, "beam.axis"),             # standing, past self-weight buckling
    ({"stage.joints": ["x", "x"]}, "stage.joints"),
    ({"stage.joints": ["stage"]}, "motion.axis"),                       # no joint moves along x
])
def test_impossible_geometry_is_refused_at_start_naming_the_parameter(ros, bad, name):
    from ftrm_ros.model.errors import ParameterError
    with pytest.raises(ParameterError) as err:
        start_sim(ros, **{**gantry_values(), **bad})
    assert err.value.name == name, str(err.value)


def test_live_refusal_names_the_axis_and_applies_nothing(ros):
    probe = ros.probe()
    sim = gantry(ros)
    before = dict(sim.engine.config), sim.engine.pending_reset
    result = set_parameter(probe, "beam.thickness_axis", "+z")
    assert not result.successful and "beam.thickness_axis" in result.reason and "perpendicular" in result.reason
    assert (dict(sim.engine.config), sim.engine.pending_reset) == before


def test_a_recorded_gantry_run_resimulates_bit_for_bit(ros, tmp_path):
    """Setpoints of three joints, a trajectory naming z only, a change into the tongue and a reset:
    the re-simulation reproduces every recorded tip deflection (x, y, z) exactly."""
    from builtin_interfaces.msg import Duration
    from std_srvs.srv import Trigger
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from ftrm_ros.tools.resim import resimulate
    path = tmp_path / "gantry.mcap"
    probe = ros.probe()
    sim = gantry(ros, "-p", f"record.path:={path}", "-p", "sim.publish_rate:=250.0")
    pub = probe.create_publisher(JointTrajectoryPoint, "/stage/setpoint", 10)
    traj = probe.create_publisher(JointTrajectory, "/stage/trajectory", 10)
    ros.wait_for(lambda: pub.get_subscription_count() and traj.get_subscription_count()
                 and sim.count_publishers("/stage/setpoint") and sim.count_publishers("/stage/trajectory"),
                 TIMEOUT, what="matched")

    def steps(n):
        start = sim.engine.step_index
        ros.wait_for(lambda: sim.engine.step_index > start + n, TIMEOUT, what=f"{n} steps")

    for k in range(1, 4):
        pub.publish(JointTrajectoryPoint(positions=[0.01 * k, -0.005 * k, 0.002 * k]))
        ros.wait_for(lambda k=k: sim.engine.references[1] is not None
                     and sim.engine.references[1].positions[0] == -0.005 * k, TIMEOUT, what=f"setpoint {k}")
        steps(60)
    traj.publish(JointTrajectory(joint_names=["z"], points=[
        JointTrajectoryPoint(positions=[0.0], time_from_start=Duration(sec=0)),
        JointTrajectoryPoint(positions=[0.03], time_from_start=Duration(nanosec=200_000_000))]))
    ros.wait_for(lambda: sim.engine.references[2].times.size > 1, TIMEOUT, what="trajectory applied")
    steps(100)
    assert set_parameter(probe, "disturbance.frequency", 32.4529).successful
    steps(100)
    assert call_service(probe.create_client(Trigger, "/reset"), Trigger.Request(), TIMEOUT).success
    ros.wait_for(lambda: sim.engine.step_index < 50, TIMEOUT, what="reset")
    steps(150)
    sim.close()
    result = resimulate(path)
    assert result.compared >= 100 and not result.truncated
    assert result.identical, f"max difference {result.max_difference}"


def test_the_papers_configuration_has_no_floquet_topic_until_a_change_loads_the_arm_axially(ros):
    """The default keeps exactly its outputs; turning the arm to hang (beam.axis −z, applied at the
    reset) advertises stability/floquet at once and publishes the hanging arm's margins."""
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger
    probe = ros.probe()
    floquet = latched(probe, Float64MultiArray, "/stability/floquet")
    sim = start_sim(ros)
    ros.wait_for(lambda: probe.count_publishers("/tip/deflection") == 1, TIMEOUT, what="the sim discovered")
    assert sim.pub_floquet is None and probe.count_publishers("/stability/floquet") == 0
    assert set_parameter(probe, "beam.axis", "-z").successful
    ros.wait_for(lambda: probe.count_publishers("/stability/floquet") == 1, TIMEOUT, what="floquet advertised")
    assert call_service(probe.create_client(Trigger, "/reset"), Trigger.Request(), TIMEOUT).success
    ros.wait_for(lambda: floquet.messages, TIMEOUT, floquet.event, "the hanging arm's margins")
    mu, margin = floquet.messages[-1].data  # the disturbance shakes along y: no periodic axial load
    assert mu == pytest.approx(0.0, abs=1e-9) and margin == math.inf
    assert sim.engine.geometry.static_axial == 9.81


def test_diagnostics_count_buckling_as_of_their_own_step(ros, tmp_path):
    """As fast as possible a block of several seconds is advanced before its rows go out: each
    recorded /diagnostics report still gives the steps past buckling up to its own stamp, and the
    warning in every report (oracle: the engine alone, counting a_ax <= -(buckling load) row by
    row over the same steps)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from mcap.reader import SeekingReader
    from rclpy.serialization import deserialize_message

    from ftrm_ros.sim.engine import Engine
    config = {"stage.joints": ["x", "y", "z"], "beam.axis": "+z", "beam.thickness_axis": "+x",
              "disturbance.axis": "z", "disturbance.amplitude": 0.01, "disturbance.frequency": 100.0,
              "motion.profile": "hold"}
    path = tmp_path / "buckling.mcap"
    sim = start_sim(ros, **config, **{"sim.realtime_factor": 0.0, "sim.duration": 6.0, "record.path": str(path)})
    ros.wait_for(lambda: sim.done, timeout=60, what="the 6 s run")
    sim.close()
    engine = Engine(config)
    past = engine.advance(6000).axial <= -engine.buckling_load
    reports = []
    with open(path, "rb") as f:
        for _, _, message in SeekingReader(f).iter_messages(topics=["/diagnostics"]):
            status = deserialize_message(message.data, DiagnosticArray).status[-1]
            values = {kv.key: kv.value for kv in status.values}
            reports.append((message.log_time, status.message, int(values["steps_past_buckling"])))
    assert [t for t, _, _ in reports] == [k * 1_000_000_000 for k in range(1, 7)]
    for t, text, count in reports:
        k = t // 1_000_000  # steps up to the report's own
        assert count == int(np.count_nonzero(past[:k])) > 0, t
        assert "buckling load" in text, (t, text)
