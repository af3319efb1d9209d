"""The node as a ROS user meets it in the first ten minutes: simulation time and ``/clock``,
``use_sim_time``, params files under any namespace, misspelled names, refusals that name what was
set, types that ``describe`` keeps, best-effort setpoints, diagnostics while paused and under a
namespace (issue 11, items 1-4)."""
import threading
from pathlib import Path

import pytest
import yaml
from conftest import Collector, call_service, start_sim

TIMEOUT = 30.0
CONFIG = Path(__file__).parents[2] / "config" / "ftrm.yaml"


def ns_of(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def sim_with_args(ros, *args):
    """A SimNode started with command-line ROS arguments (``--ros-args`` ...), as ``ros2 run`` does."""
    from ftrm_ros.ros.node import SimNode
    return ros.add(SimNode(context=ros.context, cli_args=["--ros-args", *args]))


def set_parameters(probe, params, node="/ftrm_sim"):
    """One ``set_parameters`` call (each parameter on its own, as ``ros2 param set``); the results."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = probe.create_client(SetParameters, f"{node}/set_parameters")
    request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in params.items()])
    return call_service(client, request, TIMEOUT).results


def describe(probe, names, node="/ftrm_sim"):
    from rcl_interfaces.srv import DescribeParameters
    client = probe.create_client(DescribeParameters, f"{node}/describe_parameters")
    return call_service(client, DescribeParameters.Request(names=list(names)), TIMEOUT).descriptors


def get_values(probe, names, node="/ftrm_sim"):
    from rcl_interfaces.srv import GetParameters
    client = probe.create_client(GetParameters, f"{node}/get_parameters")
    return call_service(client, GetParameters.Request(names=list(names)), TIMEOUT).values


# -- time ------------------------------------------------------------------------------------------
def test_clock_is_published_by_default_at_clock_rate_with_the_stamps_instants(ros):
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    probe = ros.probe()
    clock = Collector(probe, Clock, "/clock", QoSProfile(depth=1000))
    tip = Collector(probe, Vector3Stamped, "/tip/deflection", QoSProfile(depth=1000))
    sim = start_sim(ros)  # defaults: /clock on, 100 Hz; streams at 1 kHz
    assert sim.pub_clock is not None
    ros.wait_for(lambda: sim.pub_clock.get_subscription_count() and probe.count_publishers("/clock") == 1
                 and sim.pub_deflection.get_subscription_count(), TIMEOUT, what="/clock and tip matched")
    ros.wait_for(lambda: len(clock.messages) >= 30 and len(tip.messages) >= 300, TIMEOUT, clock.event,
                 "30 clock ticks and 300 tip deflections")
    ticks = [ns_of(c.clock) for c in clock.messages]
    period = 10_000_000  # 100 Hz of simulation time
    assert all(t % period == 0 for t in ticks) and all(b > a for a, b in zip(ticks, ticks[1:]))
    stamps = {ns_of(m.header.stamp) for m in tip.messages}
    inside = [t for t in ticks if min(stamps) <= t <= max(stamps)]
    # Every tick in order on the 100 Hz grid, and every tick a stamp of a published step, except
    # where the node shed stream messages (counted: README, real time; a loaded machine at
    # start-up makes it shed a few dozen ms, on the old loop as well).
    missing_ticks = sum((b - a) // period - 1 for a, b in zip(ticks, ticks[1:]))
    missing_stamps = [t for t in inside if t not in stamps]
    shed = sim.outbox.dropped
    assert missing_ticks <= shed, f"{missing_ticks} clock ticks missing, {shed} messages counted as shed"
    assert len(inside) >= 20 and len(missing_stamps) <= shed, "clock values are not stamps of published steps"


def test_clock_off_at_start_is_not_advertised(ros):
    probe = ros.probe()
    sim = start_sim(ros, **{"sim.publish_clock": False})
    ros.wait_for(lambda: probe.count_publishers("/tip/deflection") == 1, TIMEOUT, what="the sim to be discovered")
    assert sim.pub_clock is None and probe.count_publishers("/clock") == 0
    assert all(r.successful for r in set_parameters(probe, {"sim.publish_clock": True}))
    ros.wait_for(lambda: probe.count_publishers("/clock") == 1, TIMEOUT, what="/clock advertised once on")


def test_use_sim_time_is_settable_and_a_dump_loads_back(ros):
    from rcl_interfaces.srv import ListParameters
    from rclpy.parameter import parameter_value_to_python
    probe = ros.probe()
    sim = start_sim(ros)
    listed = call_service(probe.create_client(ListParameters, "/ftrm_sim/list_parameters"),
                          ListParameters.Request(), TIMEOUT).result.names
    assert "use_sim_time" in listed
    [result] = set_parameters(probe, {"use_sim_time": True})
    assert result.successful, result.reason
    assert sim.get_parameter("use_sim_time").value is True
    assert sim.get_clock().ros_time_is_active  # rclpy's TimeSource took it
    # `ros2 param dump` then `ros2 param load`: every writable parameter set back to its value.
    writable = [n for n, d in zip(listed, describe(probe, listed)) if not d.read_only]
    values = dict(zip(writable, (parameter_value_to_python(v) for v in get_values(probe, writable))))
    results = set_parameters(probe, values)
    refused = {n: r.reason for n, r in zip(values, results) if not r.successful}
    assert not refused, refused
    [again] = set_parameters(probe, {"use_sim_time": False})
    assert again.successful and not sim.get_clock().ros_time_is_active


# -- parameters ------------------------------------------------------------------------------------
def test_params_file_applies_under_a_namespace_and_another_node_name(ros, tmp_path):
    data = yaml.safe_load(CONFIG.read_text())
    assert list(data) == ["/**"]
    data["/**"]["ros__parameters"]["beam"]["length"] = 0.3
    data["/**"]["ros__parameters"]["disturbance"]["frequency"] = 40.0
    path = tmp_path / "arm1.yaml"
    path.write_text(yaml.safe_dump(data))
    sim = sim_with_args(ros, "-r", "__ns:=/arm1", "-r", "__node:=takeout", "--params-file", str(path))
    assert sim.get_fully_qualified_name() == "/arm1/takeout"
    assert sim.engine.config["beam.length"] == 0.3 and sim.engine.config["disturbance.frequency"] == 40.0
    assert sim.engine.modal.beam.length == 0.3


def test_misspelled_own_parameter_is_refused_with_the_closest_name(ros):
    from ftrm_ros.model.errors import ParameterError
    with pytest.raises(ParameterError, match=r"sim\.dtt = 0\.002 is not allowed: is not a parameter of ftrm_sim "
                                             r"\(did you mean sim\.dt\?\)"):
        sim_with_args(ros, "-p", "sim.dtt:=0.002")
    with pytest.raises(ParameterError, match=r"disturbance\.frequncy .*did you mean disturbance\.frequency\?"):
        sim_with_args(ros, "-p", "disturbance.frequncy:=3.0")


def test_other_nodes_parameters_in_a_shared_file_are_only_warned_about(ros, tmp_path):
    path = tmp_path / "shared.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"controller_gain": 3.0,
                                                                 "disturbance": {"frequency": 20.0}}}}))
    sim = sim_with_args(ros, "--params-file", str(path))
    assert sim.engine.config["disturbance.frequency"] == 20.0 and not sim.has_parameter("controller_gain")


def test_refusal_names_the_parameter_that_was_set(ros):
    probe = ros.probe()
    start_sim(ros)
    [result] = set_parameters(probe, {"sim.dt": 0.005})  # breaks publish_rate <= 1/dt (1 kHz > 200 Hz)
    assert not result.successful
    assert result.reason.startswith("sim.dt = 0.005 is not allowed: with it, sim.publish_rate = 1000.0"), result.reason
    [typo] = set_parameters(probe, {"disturbance.frequncy": 3.0})
    assert not typo.successful and "did you mean disturbance.frequency?" in typo.reason


def test_an_integer_for_a_double_is_stored_as_a_double(ros):
    from rcl_interfaces.msg import ParameterType
    probe = ros.probe()
    sim = start_sim(ros, **{"sim.duration": 1000})  # an integer override, as `-p sim.duration:=1000`
    [result] = set_parameters(probe, {"disturbance.frequency": 30})  # `ros2 param set ... 30`
    assert result.successful, result.reason
    [desc_f, desc_d] = describe(probe, ["disturbance.frequency", "sim.duration"])
    [value_f, value_d] = get_values(probe, ["disturbance.frequency", "sim.duration"])
    assert desc_f.type == desc_d.type == ParameterType.PARAMETER_DOUBLE
    assert (value_f.type, value_f.double_value) == (ParameterType.PARAMETER_DOUBLE, 30.0)
    assert (value_d.type, value_d.double_value) == (ParameterType.PARAMETER_DOUBLE, 1000.0)
    ros.wait_for(lambda: sim.engine.config["disturbance.frequency"] == 30.0, TIMEOUT, what="the change applied")


# -- QoS -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("reliability", ["best_effort", "reliable"])
def test_setpoints_from_best_effort_and_reliable_publishers_both_drive_the_stage(ros, reliability):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectoryPoint
    probe = ros.probe()
    sim = start_sim(ros, **{"motion.profile": "setpoint"})
    qos = QoSProfile(depth=5, reliability=getattr(ReliabilityPolicy, reliability.upper()))
    pub = probe.create_publisher(JointTrajectoryPoint, "/stage/setpoint", qos)
    ros.wait_for(lambda: pub.get_subscription_count() == 1 and sim.count_publishers("/stage/setpoint") == 1,
                 TIMEOUT, what=f"a {reliability} setpoint publisher to match the sim")
    target = 0.0375
    # Newest wins: republish until it took effect (a best-effort sample may be lost; none is stale).
    ros.wait_for(lambda: pub.publish(JointTrajectoryPoint(positions=[target])) or (
        sim.engine.reference is not None and float(sim.engine.reference.positions[-1]) == target),
        TIMEOUT, what=f"the {reliability} setpoint {target} m to become the reference")
    assert sim.rejected_inputs == 0


# -- diagnostics -----------------------------------------------------------------------------------
def test_diagnostics_keep_coming_while_paused_and_say_so(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from std_srvs.srv import SetBool
    probe = ros.probe()
    diags = Collector(probe, DiagnosticArray, "/diagnostics", 100)
    sim = start_sim(ros)
    ros.wait_for(lambda: sim.pub_diagnostics.get_subscription_count() == 1, TIMEOUT, what="/diagnostics matched")
    reply = call_service(probe.create_client(SetBool, "/pause"), SetBool.Request(data=True), TIMEOUT)
    assert reply.success
    ros.wait_for(lambda: sim.paused, TIMEOUT, what="the pause to take effect")
    n = len(diags.messages)
    ros.wait_for(lambda: len(diags.messages) >= n + 3, TIMEOUT, diags.event, "3 diagnostics while paused")
    frozen = sim.now_ns

    def simulator(msg):
        return {st.name: st for st in msg.status}["/ftrm_sim: simulator"]
    # The first may have been built just before the pause; from the next on, all say paused.
    paused = [m for m in diags.messages[n:] if {kv.key: kv.value for kv in simulator(m).values}["paused"] == "true"]
    assert len(paused) >= 2
    for msg in paused:
        status = simulator(msg)
        values = {kv.key: kv.value for kv in status.values}
        assert (status.level, status.message, values["paused"]) == (DiagnosticStatus.OK, "paused", "true")
        assert ns_of(msg.header.stamp) == frozen  # the simulation clock stands still
    call_service(probe.create_client(SetBool, "/pause"), SetBool.Request(data=False), TIMEOUT)
    ros.wait_for(lambda: any({st.name: st for st in m.status}["/ftrm_sim: simulator"].message == "running"
                             for m in diags.messages[n + 3:]), TIMEOUT, diags.event, "'running' after resuming")


def test_two_namespaced_sims_publish_distinct_status_names(ros):
    from diagnostic_msgs.msg import DiagnosticArray
    probe = ros.probe()
    seen: set[str] = set()
    event = threading.Event()

    def on(msg):
        seen.update(st.name for st in msg.status)
        event.set()
    probe.create_subscription(DiagnosticArray, "/diagnostics", on, 100)
    sim_with_args(ros, "-r", "__ns:=/arm1")
    sim_with_args(ros, "-r", "__ns:=/arm2")
    want = {f"/arm{k}/ftrm_sim: {what}" for k in (1, 2) for what in ("simulator", "mode 1", "mode 5")}
    ros.wait_for(lambda: want <= seen, TIMEOUT, event, f"statuses {sorted(want)}")
    assert not any(name.startswith("ftrm_sim") for name in seen)
