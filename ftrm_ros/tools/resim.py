"""Re-simulation: rebuild a recorded run from its MCAP file alone and check it to the bit.

``ros2 run ftrm_ros sim --ros-args -p replay.input:=FILE.mcap`` (or ``resimulate(path)``) reads
the file's parameter set at start, every applied parameter change, every ``reset`` and every
applied setpoint/trajectory with the simulation time of the step boundary it took effect at
(``log_time``), replays them into a fresh :class:`ftrm_ros.sim.engine.Engine` in the node's order
(parameters, reset, input, step; node.py's docstring), and compares the engine's tip deflection
with every recorded ``tip/deflection`` message. It needs no ROS graph: messages are decoded with
``rclpy.serialization.deserialize_message``, which does not need ``rclpy.init``.
"""
from __future__ import annotations

import argparse
import bisect
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from rclpy.parameter import parameter_value_to_python
from rclpy.serialization import deserialize_message

from ftrm_ros.bag.reader import McapRecording, RecordingFileError
from ftrm_ros.ros.topics import role_of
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
    truncated: bool = False


def _node_time(log_time: int) -> int:
    """Records at node time 0 are logged at 1 ns (node.py ``_record``)."""
    return 0 if log_time == 1 else log_time


def read_run(path: str | Path) -> RecordedRun:
    """Read the parameters, inputs and tip deflections of a recording (tolerates a cut tail)."""
    from geometry_msgs.msg import Vector3Stamped
    from rcl_interfaces.msg import ParameterEvent
    from std_msgs.msg import String
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    run = RecordedRun()
    kinds = {"rcl_interfaces/msg/ParameterEvent": ParameterEvent, "std_msgs/msg/String": String,
             "geometry_msgs/msg/Vector3Stamped": Vector3Stamped,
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
            if role not in ("parameters", "events", "setpoint", "trajectory", "deflection"):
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
                run.tip.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, (v.x, v.y, v.z)))
        run.truncated = recording.truncated
    if not run.initial:
        raise ValueError(f"{path}: no parameter set recorded (not an ftrm_ros sim recording?)")
    run.tip.sort()
    return run


@dataclass(frozen=True)
class Comparison:
    compared: int
    max_difference: float
    identical: bool
    truncated: bool


def resimulate(path: str | Path) -> Comparison:
    """Re-run the recording and compare tip deflections bit for bit."""
    run = read_run(path)
    config = {k: v for k, v in run.initial.items() if k not in ("record.path", "replay.input")}
    engine = Engine(config)
    offset_ns = 0
    dt_ns = int(round(engine.dt * 1e9))
    if not run.tip:
        return Comparison(0, 0.0, True, run.truncated)
    end_ns = run.tip[-1][0]
    recorded = defaultdict(list)
    for stamp_ns, w in run.tip:
        recorded[stamp_ns].append(w)
    compared, worst, identical = 0, 0.0, True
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
        for stamp_ns, w in zip(stamps.tolist(), frame.deflection.tolist()):
            for recorded_w in recorded.get(stamp_ns, ()):  # the whole tip deflection (x, y, z)
                compared += 1
                worst = max(worst, *(abs(a - b) for a, b in zip(w, recorded_w)))
                identical &= tuple(w) == tuple(recorded_w)
        now = int(stamps[-1])
    return Comparison(compared, worst, identical, run.truncated)


def resimulate_and_report(path: str | Path) -> int:
    """Print the check; exit code 0 when every recorded tip deflection is reproduced exactly."""
    try:
        result = resimulate(path)
    except (OSError, ValueError, RecordingFileError) as err:
        print(f"re-simulation failed: {err}", file=sys.stderr)
        return 2
    verdict = "bit-exact" if result.identical else "DIFFERENT"
    print(f"re-simulated {path}: {result.compared} tip deflections compared, "
          f"max |difference| = {result.max_difference:.3g} m ({verdict})"
          + (" [file truncated: compared what was readable]" if result.truncated else ""))
    return 0 if result.identical and result.compared > 0 else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="resim", description=__doc__.splitlines()[0])
    parser.add_argument("file")
    return resimulate_and_report(parser.parse_args(argv).file)


if __name__ == "__main__":
    sys.exit(main())
