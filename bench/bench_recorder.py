"""Write throughput of ftrm_ros.recording.McapRecorder for the simulator's message mix.

The mix, per simulated millisecond: Vector3Stamped (tip deflection), PointStamped (tip position),
JointState (slider + 4 modal coordinates), Float64MultiArray (8 modal states); plus a 30 Hz
Marker (the beam as a 25-point LINE_STRIP).

Measurements (median of ``--reps`` repetitions of ``--seconds`` of simulated time), in
messages/s, payload MB/s (CDR bytes) and file MB/s (zstd-compressed MCAP):

- steady: the queue is kept below half full, so the writer thread runs in its normal mode,
  pausing between slices to give the GIL back; clock stops when the queue is empty;
- close/catch-up: everything is queued at once and ``close()`` called; the writer does not pause
  (what ``close()`` and a more than half full queue do); clock stops when the file is complete;
- paced: the mix at 1 kHz in real time for ``--paced-seconds``, without and with the recorder: how
  late each tick starts (the cost the recorder's thread imposes on a real-time loop through the
  GIL), ``write()`` latency, drops, and the CPU the process used per wall second.

Run: ``AMENT_PREFIX_PATH=.venv .venv/bin/python bench/bench_recorder.py``.
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PointStamped, Vector3Stamped
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64MultiArray
from visualization_msgs.msg import Marker

from ftrm_ros.recording import McapRecorder

TICK_NS = 1_000_000
MARKER_EVERY_TICKS = 33  # ~30 Hz
TOPICS = {
    "/ftrm/tip_deflection": Vector3Stamped,
    "/ftrm/tip": PointStamped,
    "/ftrm/joint_states": JointState,
    "/ftrm/modes": Float64MultiArray,
    "/ftrm/beam_marker": Marker,
}


def stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def tick_messages(tick: int) -> list[tuple[str, object]]:
    """The messages of one simulated millisecond, with smoothly varying values."""
    t_ns = (tick + 1) * TICK_NS
    t = t_ns * 1e-9
    deflection = 1e-3 * math.sin(15.0 * t) + 2e-4 * math.sin(97.0 * t)
    vector = Vector3Stamped()
    vector.header.stamp = stamp(t_ns)
    vector.header.frame_id = "tip"
    vector.vector.y = deflection
    point = PointStamped()
    point.header.stamp = stamp(t_ns)
    point.header.frame_id = "base"
    point.point = Point(x=0.05 * t * t, y=deflection, z=0.575)
    joints = JointState()
    joints.header.stamp = stamp(t_ns)
    joints.name = ["slider", "q1", "q2", "q3", "q4"]
    joints.position = [0.05 * t * t] + [deflection / (i + 1) ** 2 for i in range(4)]
    joints.velocity = [0.1 * t] + [15.0 * deflection / (i + 1) for i in range(4)]
    modes = Float64MultiArray()
    modes.data = [deflection * math.cos(i * t) for i in range(8)]
    messages = [("/ftrm/tip_deflection", vector), ("/ftrm/tip", point),
                ("/ftrm/joint_states", joints), ("/ftrm/modes", modes)]
    if tick % MARKER_EVERY_TICKS == 0:
        marker = Marker()
        marker.header.stamp = stamp(t_ns)
        marker.header.frame_id = "base"
        marker.ns = "beam"
        marker.type = Marker.LINE_STRIP
        marker.pose.orientation.w = 1.0
        marker.scale.x = 0.005
        marker.color = ColorRGBA(r=0.2, g=0.4, b=0.8, a=1.0)
        marker.points = [Point(x=0.05 * t * t, y=deflection * (k / 24) ** 2, z=0.575 * k / 24)
                         for k in range(25)]
        messages.append(("/ftrm/beam_marker", marker))
    return messages


def build_mix(seconds: float) -> list[tuple[str, object, int]]:
    ticks = int(seconds * 1000)
    return [(topic, msg, (tick + 1) * TICK_NS) for tick in range(ticks)
            for topic, msg in tick_messages(tick)]


def open_recorder(folder: Path, name: str, max_queue: int) -> McapRecorder:
    recorder = McapRecorder(folder / name, max_queue=max_queue)
    for topic, msg_class in TOPICS.items():
        recorder.add_topic(topic, msg_class, QoSProfile(depth=10))
    return recorder


def full_speed(folder: Path, mix, rep: int) -> tuple[float, int]:
    """All messages queued at once, then ``close()``: the writer runs without yielding (its
    close/catch-up mode). Seconds from the first write until the file is complete, file size."""
    recorder = open_recorder(folder, f"full_{rep}.mcap", max_queue=len(mix) + 1)
    write = recorder.write
    started = time.perf_counter()
    for topic, msg, log_time in mix:
        write(topic, msg, log_time)
    recorder.close()
    elapsed = time.perf_counter() - started
    assert recorder.error is None and recorder.messages_dropped == 0, recorder
    assert recorder.messages_written == len(mix)
    return elapsed, recorder.bytes_written


def steady(folder: Path, mix, rep: int) -> tuple[float, int]:
    """The queue kept below half full, so the writer yields the GIL between slices (its normal
    mode): seconds until every message has been taken off the queue, file size."""
    recorder = open_recorder(folder, f"steady_{rep}.mcap", max_queue=20_000)
    write = recorder.write
    started = time.perf_counter()
    index = 0
    while index < len(mix):
        if recorder.messages_queued < 5_000:
            for topic, msg, log_time in mix[index:index + 200]:
                write(topic, msg, log_time)
            index += 200
        else:
            time.sleep(0.001)
    while recorder.messages_queued:
        time.sleep(0.0005)
    elapsed = time.perf_counter() - started
    recorder.close()
    assert recorder.error is None and recorder.messages_dropped == 0, recorder
    assert recorder.messages_written == len(mix)
    return elapsed, recorder.bytes_written


def paced(folder: Path, seconds: float, record: bool) -> dict:
    """The mix at 1 kHz in real time: how late each tick starts, ``write()`` latency, CPU."""
    ticks = [tick_messages(tick) for tick in range(int(seconds * 1000))]
    recorder = open_recorder(folder, f"paced_{record}.mcap", max_queue=20_000) if record else None
    latencies, lateness = [], []
    cpu_started, wall_started = time.process_time(), time.perf_counter()
    next_tick = time.perf_counter()
    for tick, messages in enumerate(ticks):
        lateness.append(time.perf_counter() - next_tick)
        log_time = (tick + 1) * TICK_NS
        if recorder is not None:
            for topic, msg in messages:
                before = time.perf_counter_ns()
                recorder.write(topic, msg, log_time)
                latencies.append(time.perf_counter_ns() - before)
        next_tick += 1e-3
        delay = next_tick - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    cpu_used = time.process_time() - cpu_started
    wall = time.perf_counter() - wall_started
    result = {"late_p50_us": percentile(lateness, 0.5) * 1e6,
              "late_p99_us": percentile(lateness, 0.99) * 1e6,
              "late_max_us": max(lateness) * 1e6, "cpu_per_wall": cpu_used / wall}
    if recorder is not None:
        recorder.close()
        result.update(messages=len(latencies), dropped=recorder.messages_dropped,
                      write_p50_us=percentile(latencies, 0.5) / 1e3,
                      write_p99_us=percentile(latencies, 0.99) / 1e3,
                      write_max_us=max(latencies) / 1e3,
                      file_bytes=recorder.bytes_written, error=recorder.error)
    return result


def percentile(values: list, fraction: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(len(ordered) * fraction))]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per rep")
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--paced-seconds", type=float, default=2.0)
    args = parser.parse_args(argv)

    mix = build_mix(args.seconds)
    payload_bytes = sum(len(serialize_message(msg)) for _topic, msg, _t in mix)
    counts = {topic: sum(1 for t, _m, _l in mix if t == topic) for topic in TOPICS}
    with tempfile.TemporaryDirectory(prefix="bench_recorder_") as tmp:
        folder = Path(tmp)
        full_speed(folder, mix[:2000], -1)  # warm-up: imports, type support, caches
        modes = {
            "steady (yields GIL)": [steady(folder, mix, rep) for rep in range(args.reps)],
            "close/catch-up": [full_speed(folder, mix, rep) for rep in range(args.reps)],
        }
        baseline = paced(folder, args.paced_seconds, record=False)
        live = paced(folder, args.paced_seconds, record=True)

    sim_rate = len(mix) / args.seconds
    print(f"McapRecorder write throughput: {len(mix)} messages = {args.seconds:g} s of simulated "
          f"time ({sim_rate:.0f} msg/s), {payload_bytes / 1e6:.2f} MB CDR payload; "
          f"median of {args.reps} reps")
    print("  per topic: " + ", ".join(f"{topic} {count}" for topic, count in counts.items()))
    header = (f"  {'writer mode':<20} {'messages/s':>11} {'range':>17} {'payload MB/s':>13} "
              f"{'file MB/s':>10} {'x real time':>12}")
    print(header)
    for mode, runs in modes.items():
        elapsed = [seconds for seconds, _size in runs]
        median_s = statistics.median(elapsed)
        file_bytes = statistics.median(size for _seconds, size in runs)
        spread = f"{len(mix) / max(elapsed):,.0f}..{len(mix) / min(elapsed):,.0f}"
        print(f"  {mode:<20} {len(mix) / median_s:>11,.0f} {spread:>17} "
              f"{payload_bytes / median_s / 1e6:>13.2f} {file_bytes / median_s / 1e6:>10.2f} "
              f"{len(mix) / median_s / sim_rate:>12.1f}")
    print(f"  file/payload size (zstd chunks, 1 s flush): {file_bytes / payload_bytes:.3f}")
    print(f"Paced at 1 kHz for {args.paced_seconds:g} s:")
    print(f"  {'':<20} {'tick late p50':>14} {'p99':>9} {'max':>9} {'CPU':>6}")
    for name, run in [("loop alone", baseline), ("loop + recorder", live)]:
        print(f"  {name:<20} {run['late_p50_us']:>11.0f} us {run['late_p99_us']:>6.0f} us "
              f"{run['late_max_us']:>6.0f} us {100 * run['cpu_per_wall']:>5.0f}%")
    print(f"  write(): {live['messages']} calls, p50 {live['write_p50_us']:.1f} us, "
          f"p99 {live['write_p99_us']:.1f} us, max {live['write_max_us']:.0f} us; "
          f"dropped {live['dropped']}; file {live['file_bytes'] / 1e3 / args.paced_seconds:.0f} "
          f"kB/s" + (f"; ERROR {live['error']}" if live["error"] else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
