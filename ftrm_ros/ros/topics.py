"""The one table of the `sim` node's topics: name, type, QoS, whether it may be shed, recorded.

The node creates its publishers and subscriptions from it and declares its recording from it;
re-simulation, the report and replay recognise a recorded channel by it (``role_of``), so a run
recorded under a namespace (``-r __ns:=/arm1``) is read the same way. Names are relative to the
node's namespace unless absolute (``~/`` is the node's private namespace), as rclpy resolves them.
Importing this module needs no ROS.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Topic:
    role: str              # what the tools call it
    name: str              # as the node creates it
    type: str              # pkg/msg/Type
    qos: str               # "stream" (reliable, volatile, depth 10), "latched" (transient local,
    #                        depth 1), "input" (reliable, volatile, depth 5) or "setpoint" (best
    #                        effort, volatile, depth 5: matches reliable and best-effort
    #                        publishers): ros/node.py's profiles
    direction: str         # "out" (published), "in" (subscribed), "record" (recorded only)
    droppable: bool = False  # under a middleware stall the publisher thread may shed it (real time)


TOPICS: tuple[Topic, ...] = (
    Topic("deflection", "tip/deflection", "geometry_msgs/msg/Vector3Stamped", "stream", "out", droppable=True),
    Topic("position", "tip/position", "geometry_msgs/msg/PointStamped", "stream", "out", droppable=True),
    Topic("joints", "joint_states", "sensor_msgs/msg/JointState", "stream", "out", droppable=True),
    Topic("modes", "modes", "std_msgs/msg/Float64MultiArray", "stream", "out", droppable=True),
    Topic("margins", "stability/margins", "std_msgs/msg/Float64MultiArray", "latched", "out"),
    Topic("floquet", "stability/floquet", "std_msgs/msg/Float64MultiArray", "latched", "out"),
    Topic("diagnostics", "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "stream", "out"),
    Topic("marker", "beam/marker", "visualization_msgs/msg/Marker", "stream", "out"),
    Topic("clock", "/clock", "rosgraph_msgs/msg/Clock", "stream", "out", droppable=True),
    Topic("setpoint", "stage/setpoint", "trajectory_msgs/msg/JointTrajectoryPoint", "setpoint", "in"),
    Topic("trajectory", "stage/trajectory", "trajectory_msgs/msg/JointTrajectory", "input", "in"),
    Topic("parameters", "/parameter_events", "rcl_interfaces/msg/ParameterEvent", "stream", "record"),
    Topic("events", "~/events", "std_msgs/msg/String", "stream", "record"),
)
BY_ROLE: dict[str, Topic] = {t.role: t for t in TOPICS}


def _tail(topic: Topic) -> str:
    """What the resolved name of ``topic`` ends with, whatever the namespace and node name."""
    return topic.name.lstrip("~").lstrip("/")


def role_of(topic: str, type_name: str) -> str | None:
    """The role of a recorded channel ``topic`` of type ``type_name`` (None: not one of ours).

    A channel matches when its type is the table's and its name is the table's name under any
    namespace (``/arm1/tip/deflection`` is ``deflection``); an absolute name must match exactly.
    """
    for t in TOPICS:
        if t.type != type_name:
            continue
        if t.name.startswith("/"):
            if topic == t.name:
                return t.role
        elif topic == "/" + _tail(t) or topic.endswith("/" + _tail(t)):
            return t.role
    return None


def inputs() -> tuple[Topic, ...]:
    """The topics the node subscribes to (a replay leaves them out by default)."""
    return tuple(t for t in TOPICS if t.direction == "in")
