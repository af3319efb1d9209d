"""Re-simulation: rebuild a recorded run from its MCAP file alone and check it to the bit.

``ros2 run ftrm_ros sim --ros-args -p replay.input:=FILE.mcap`` (or ``resimulate(path)``) reads
the file's parameter set at start, every applied parameter change, every ``reset`` and every
applied setpoint/trajectory with the simulation time of the step boundary it took effect at
(``log_time``), replays them into a fresh :class:`ftrm_ros.sim.engine.Engine` in the node's order
(parameters, reset, input, step; node.py's docstring), and compares, to the bit, the engine's
output with every recorded message of the high-rate topics at its stamp: ``tip/deflection``
(x, y, z), ``tip/position``, ``joint_states`` (every joint's position, velocity and effort) and
``modes`` (η of every plane). It needs no ROS graph: messages are decoded with
``rclpy.serialization.deserialize_message``, which does not need ``rclpy.init``.
"""
from __future__ import annotations

import argparse
import bisect
import math
import struct
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from rclpy.parameter import parameter_value_to_python
from rclpy.serialization import deserialize_message

from ftrm_ros.bag.reader import McapRecording, RecordingFileError
from ftrm_ros.ros.topics import BY_ROLE, role_of
from ftrm_ros.sim.engine import Engine
from ftrm_ros.sim.reference import reference_from_message


@dataclass
class RecordedRun:
    """What re-simulation needs from a recording."""

    initial: dict = field(default_factory=dict)
    changes: dict = field(default_factory=dict)    # node time [ns] -> {name: value}
    resets: set = field(default_factory=set)       # node times [ns]
    inputs: dict = field(default_factory=dict)     # node time [ns] -> [(kind, msg), …] in file order
    tip: list = field(default_factory=list)        # (stamp ns, w) of tip/deflection
    others: dict = field(default_factory=dict)     # role (STREAMS) -> [(stamp ns, values)] of its messages
    truncated: bool = False


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


#: The other high-rate topics compared: role -> (values of a recorded message, values of a frame's row j).
STREAMS = {
    "position": (lambda m: (m.point.x, m.point.y, m.point.z), lambda f, j: tuple(f.tip_position[j].tolist())),
    "joints": (lambda m: (*m.position, *m.velocity, *m.effort),
               lambda f, j: (*f.joint_position[j].tolist(), *f.joint_velocity[j].tolist(), *f.joint_effort[j].tolist())),
    "modes": (lambda m: tuple(m.data),
              lambda f, j: tuple(x for eta in f.plane_eta for x in eta[j].tolist())),
}


def _node_time(log_time: int) -> int:
    """Records at node time 0 are logged at 1 ns (node.py ``_record``)."""
    return 0 if log_time == 1 else log_time


def read_run(path: str | Path) -> RecordedRun:
    """Read the parameters, inputs and high-rate outputs of a recording (tolerates a cut tail)."""
    from geometry_msgs.msg import Vector3Stamped
    from rcl_interfaces.msg import ParameterEvent
    from std_msgs.msg import String
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    run = RecordedRun()
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    kinds = {"rcl_interfaces/msg/ParameterEvent": ParameterEvent, "std_msgs/msg/String": String,
             "geometry_msgs/msg/Vector3Stamped": Vector3Stamped, "geometry_msgs/msg/PointStamped": PointStamped,
             "sensor_msgs/msg/JointState": JointState, "std_msgs/msg/Float64MultiArray": Float64MultiArray,
             "trajectory_msgs/msg/JointTrajectoryPoint": JointTrajectoryPoint,
             "trajectory_msgs/msg/JointTrajectory": JointTrajectory}
    with McapRecording(path) as recording:
        recording.require_ros2()
        for channel, message in recording.messages(log_time_order=False):
            type_name = recording.type_name(channel)
            cls = kinds.get(type_name)
            if cls is None:
                continue
            role = role_of(channel.topic, type_name)
            now = _node_time(message.log_time)
            if role not in ("parameters", "events", "setpoint", "trajectory", "deflection", *STREAMS):
                continue
            msg = deserialize_message(message.data, cls)
            if role == "parameters":
                if msg.new_parameters and not run.initial:
                    run.initial = {p.name: parameter_value_to_python(p.value) for p in msg.new_parameters}
                if msg.changed_parameters:
                    run.changes.setdefault(now, {}).update(
                        {p.name: parameter_value_to_python(p.value) for p in msg.changed_parameters})
            elif role == "events" and msg.data == "reset":
                run.resets.add(now)
            elif role in ("setpoint", "trajectory"):
                run.inputs.setdefault(now, []).append((role, msg))
            elif role == "deflection":
                v = msg.vector
                run.tip.append((_stamp(msg), (v.x, v.y, v.z)))
            else:  # modes has no header: its log time is its step's simulation time
                stamp = now if role == "modes" else _stamp(msg)
                run.others.setdefault(role, []).append((stamp, STREAMS[role][0](msg)))
        run.truncated = recording.truncated
    if not run.initial:
        raise ValueError(f"{path}: no parameter set recorded (not an ftrm_ros sim recording?)")
    run.tip.sort()
    return run


@dataclass(frozen=True)
class Comparison:
    compared: int           # tip deflections compared
    max_difference: float   # largest |difference| of any compared value, in the unit of ``worst_topic``
    identical: bool         # every recorded message compared and equal to the bit
    truncated: bool
    others: dict = field(default_factory=dict)  # role -> messages compared (tip/position, joint_states, modes)
    uncompared: int = 0     # recorded messages whose stamp is no simulated step (a different file)
    worst_topic: str = ""   # the topic of max_difference


def _same_bits(a: tuple, b: tuple) -> bool:
    """Equal to the bit (−0.0 is not 0.0, a NaN equals the same NaN)."""
    return len(a) == len(b) and struct.pack(f"<{len(a)}d", *a) == struct.pack(f"<{len(b)}d", *b)


def _by_stamp(messages: list) -> dict:
    out = defaultdict(list)
    for stamp_ns, values in messages:
        out[stamp_ns].append(values)
    return out


def resimulate(path: str | Path) -> Comparison:
    """Re-run the recording and compare its high-rate topics bit for bit (module docstring)."""
    run = read_run(path)
    config = {k: v for k, v in run.initial.items() if k not in ("record.path", "replay.input")}
    engine = Engine(config)
    offset_ns = 0
    dt_ns = int(round(engine.dt * 1e9))
    if not run.tip:
        return Comparison(0, 0.0, True, run.truncated)
    roles = [role for role in STREAMS if role in run.others]  # in STREAMS order
    recorded = {"deflection": _by_stamp(run.tip), **{role: _by_stamp(run.others[role]) for role in roles}}
    rows = {"deflection": lambda f, j: tuple(f.deflection[j].tolist()), **{role: STREAMS[role][1] for role in roles}}
    end_ns = max(max(by_stamp) for by_stamp in recorded.values())
    counts = dict.fromkeys(recorded, 0)
    worst, worst_role, identical = 0.0, "deflection", True
    now = 0
    events = sorted(set(run.changes) | run.resets | set(run.inputs))
    while now <= end_ns:
        # At each boundary, the node's order (``Engine.apply_boundary``); the newest input wins.
        inputs = run.inputs.get(now)
        done = engine.apply_boundary(run.changes.get(now), now in run.resets,
                                     reference_from_message(*inputs[-1], engine.geometry.joints) if inputs else None)
        if done.reset:
            offset_ns, dt_ns = now, int(round(engine.dt * 1e9))
        # Then one block up to the next recorded event (or the end): the engine gives the same
        # bits however a run is cut, so the node's own blocks need not be known.
        later = bisect.bisect_right(events, now)
        upcoming = events[later] if later < len(events) else end_ns + dt_ns
        steps = max(1, -(-(min(upcoming, end_ns + dt_ns) - now) // dt_ns))
        frame = engine.advance(steps)
        stamps = offset_ns + frame.steps * dt_ns
        for j, stamp_ns in enumerate(stamps.tolist()):
            for role, by_stamp in recorded.items():
                found = by_stamp.get(stamp_ns)
                if not found:
                    continue
                mine = rows[role](frame, j)
                for values in found:
                    counts[role] += 1
                    identical &= _same_bits(tuple(values), mine)
                    difference = max((abs(a - b) for a, b in zip(values, mine)), default=0.0) \
                        if len(values) == len(mine) else math.inf
                    if difference > worst:
                        worst, worst_role = difference, role
        now = int(stamps[-1])
    totals = {"deflection": len(run.tip), **{role: len(run.others[role]) for role in roles}}
    uncompared = sum(totals[role] - counts[role] for role in totals)
    return Comparison(counts.pop("deflection"), worst, identical and uncompared == 0, run.truncated, counts,
                      uncompared, BY_ROLE[worst_role].name)


def resimulate_and_report(path: str | Path) -> int:
    """Print the check; exit code 0 when every recorded message is reproduced exactly."""
    try:
        result = resimulate(path)
    except (OSError, ValueError, RecordingFileError) as err:
        print(f"re-simulation failed: {err}", file=sys.stderr)
        return 2
    verdict = "bit-exact" if result.identical else "DIFFERENT"
    also = ", ".join(f"{count} {BY_ROLE[role].name}" for role, count in result.others.items())
    where = f" ({result.worst_topic})" if result.max_difference > 0 else ""
    print(f"re-simulated {path}: {result.compared} tip deflections compared"
          + (f" (and {also})" if also else "")
          + f", max |difference| = {result.max_difference:.3g}{where} ({verdict})"
          + (f" [{result.uncompared} recorded messages at no simulated step]" if result.uncompared else "")
          + (" [file truncated: compared what was readable]" if result.truncated else ""))
    return 0 if result.identical and result.compared > 0 else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="resim", description=__doc__.splitlines()[0])
    parser.add_argument("file")
    return resimulate_and_report(parser.parse_args(argv).file)


if __name__ == "__main__":
    sys.exit(main())
