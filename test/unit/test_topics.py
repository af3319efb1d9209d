"""The topic table: how recorded channels are recognised, under any namespace."""
import pytest

from ftrm_ros.ros.topics import BY_ROLE, TOPICS, inputs, role_of


@pytest.mark.parametrize("topic, type_name, role", [
    ("/tip/deflection", "geometry_msgs/msg/Vector3Stamped", "deflection"),
    ("/arm1/tip/deflection", "geometry_msgs/msg/Vector3Stamped", "deflection"),
    ("/arm1/tip/deflection", "geometry_msgs/msg/PointStamped", None),      # the type must match too
    ("/other_tip/deflection", "geometry_msgs/msg/Vector3Stamped", None),   # a whole name, not a suffix
    ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "diagnostics"),
    ("/arm1/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", None),    # absolute: exactly
    ("/ftrm_sim/events", "std_msgs/msg/String", "events"),
    ("/arm1/ftrm_sim/events", "std_msgs/msg/String", "events"),
    ("/parameter_events", "rcl_interfaces/msg/ParameterEvent", "parameters"),
    ("/stability/margins", "std_msgs/msg/Float64MultiArray", "margins"),
    ("/modes", "std_msgs/msg/Float64MultiArray", "modes"),
])
def test_role_of_a_recorded_channel(topic, type_name, role):
    assert role_of(topic, type_name) == role


def test_the_table_is_consistent():
    assert len(BY_ROLE) == len(TOPICS)
    assert {t.role for t in inputs()} == {"setpoint", "trajectory"}
    assert all(t.qos in ("stream", "latched", "input", "setpoint") and t.direction in ("out", "in", "record") for t in TOPICS)
    assert {t.role for t in TOPICS if t.droppable} == {"deflection", "position", "joints", "modes", "clock"}
    # every name resolves to one role only (no two entries could claim the same channel)
    for t in TOPICS:
        name = t.name.replace("~", "/ftrm_sim") if t.name.startswith("~") else t.name
        name = name if name.startswith("/") else "/" + name
        assert role_of(name, t.type) == t.role
