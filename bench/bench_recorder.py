"""Write throughput of ftrm_ros.bag.writer.McapRecorder for the simulator's message mix.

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
  GIL), ``write()`` latency, drops, and the CPU the process used per wall second;
- write_rows (``--rows-seconds``, default 60 s of simulated output): per simulated millisecond
  Vector3Stamped, PointStamped, JointState (1 joint), Float64MultiArray (5) and Clock as CDR rows
  (:mod:`ftrm_ros.bag.cdr`, encoded beforehand, not timed), plus a 10 Hz Marker and a 1 Hz
  DiagnosticArray as rclpy-serialised bytes, handed over in blocks of 100 ms (one ``write_rows``
  per topic and a ``write`` per rare message, inside ``recorder.batch()``), clock stopped when
  ``close()`` returns (the file is complete); in the same run, as the old path, the same messages
  as one ``write()`` each of rclpy-serialised bytes (serialised beforehand, not timed). Median of
  ``--reps``, messages/s and x real time (simulated seconds / wall seconds); target (``--check``):
  ``ROWS_TARGET_REALTIME_FACTOR`` (100x) for write_rows. Also the caller's share: the time spent in
  the hand-over calls alone. Paced: the same blocks handed over at 1 kHz real time for
  ``--paced-seconds``, how late the loop's ticks start;
- slow disk: every file write of the writer thread takes ``SLOW_DISK_WRITE_S`` (50 ms); the worst
  ``write()`` latency over 2000 calls (target: below ``WRITE_LATENCY_TARGET_S``, 25 ms: a
  ``write()`` that waited for the disk would take at least 50 ms);
- SIGKILL: a child records at 1 kHz with the wall clock as log time and ``flush_period_s`` = 1 s and
  is killed just before its third periodic flush (the worst case); the wall time between the last
  readable message and the kill (target: below the flush period + ``SIGKILL_LOSS_MARGIN_S``) and the
  number of messages that survived (target: more than ``SIGKILL_MIN_MESSAGES``).

The tests check these behaviours functionally (test/unit/test_recording.py: write() returns while the
disk is stalled; every message counted as written survives SIGKILL); the speed targets are here.
``--check`` exits with status 1 when a target is missed; ``--targets-only`` skips the throughput
and paced parts of write() (the write_rows case, a target, always runs).

Run: ``AMENT_PREFIX_PATH=.venv .venv/bin/python bench/bench_recorder.py [--check] [--targets-only]``.
"""
from __future__ import annotations

import argparse
import math
import signal
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped, Vector3Stamped
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64MultiArray
from visualization_msgs.msg import Marker

from ftrm_ros.bag import writer as recording
from ftrm_ros.bag.writer import McapRecorder
from ftrm_ros.testing import LineReader

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_cdr  # noqa: E402 - the 1 kHz mix as numpy inputs, CDR rows and rclpy messages

TICK_NS = 1_000_000
SLOW_DISK_WRITE_S = 0.05
WRITE_LATENCY_TARGET_S = 0.025
SIGKILL_FLUSH_PERIOD_S = 1.0
SIGKILL_AT_S = 2.9  # just before the child's third periodic flush: the worst case
SIGKILL_LOSS_MARGIN_S = 0.75
SIGKILL_MIN_MESSAGES = 1000
ROWS_TARGET_REALTIME_FACTOR = 100.0
ROWS_BLOCK_TICKS = 100      # 100 ms blocks
RARE_RATES_HZ = {"/ftrm/beam_marker": 10, "/diagnostics": 1}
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


def slow_disk(folder: Path) -> dict:
    """Worst ``write()`` latency while every file write of the writer thread takes 50 ms."""
    original = recording._FileSink.write

    def slow_write(self, data):
        time.sleep(SLOW_DISK_WRITE_S)
        return original(self, data)

    recorder = McapRecorder(folder / "slow.mcap", flush_period_s=0.05, max_queue=200)
    recording._FileSink.write = slow_write
    try:
        recorder.add_topic("/s", Float64MultiArray, QoSProfile(depth=10))
        latencies = []
        for index in range(2000):
            started = time.perf_counter()
            recorder.write("/s", Float64MultiArray(data=[float(index)]), index)
            latencies.append(time.perf_counter() - started)
            if index % 100 == 0:
                time.sleep(0.01)
        recorder.close()
    finally:
        recording._FileSink.write = original
    assert recorder.error is None, recorder.error
    assert recorder.messages_written + recorder.messages_dropped == 2000, recorder
    return {"write_max_s": max(latencies), "write_p99_s": percentile(latencies, 0.99),
            "written": recorder.messages_written, "dropped": recorder.messages_dropped}


SIGKILL_CHILD = """
    import sys, time
    from rclpy.qos import QoSProfile
    from geometry_msgs.msg import Vector3Stamped
    from builtin_interfaces.msg import Time
    from ftrm_ros.bag.writer import McapRecorder

    recorder = McapRecorder(sys.argv[1], flush_period_s=float(sys.argv[2]))
    recorder.add_topic("/ftrm/tip_deflection", Vector3Stamped, QoSProfile(depth=10))
    period_ns = 1_000_000
    next_tick = time.monotonic_ns()
    first = True
    while True:
        now = time.time_ns()  # wall clock as the 'sim time', so the parent can compare
        msg = Vector3Stamped()
        msg.header.stamp = Time(sec=now // 10**9, nanosec=now % 10**9)
        recorder.write("/ftrm/tip_deflection", msg, now)
        if first:
            print("recording", flush=True)
            first = False
        next_tick += period_ns
        delay = (next_tick - time.monotonic_ns()) / 1e9
        if delay > 0:
            time.sleep(delay)
"""


def sigkill_loss(folder: Path) -> dict:
    """Kill a recording child just before its third flush; wall time lost, messages kept."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    path = folder / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", textwrap.dedent(SIGKILL_CHILD), str(path),
                              str(SIGKILL_FLUSH_PERIOD_S)], stdout=subprocess.PIPE, text=True)
    try:
        LineReader(child.stdout, "the recording child").wait_for(lambda line: line == "recording", timeout=60)
        time.sleep(SIGKILL_AT_S)  # the scenario: record this long, then crash
        killed_at = time.time_ns()
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    log_times = []
    with open(path, "rb") as stream:  # streamed: the file has no summary or footer
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Message):
                    log_times.append(record.log_time)
        except Exception:  # noqa: BLE001 - the tail of a file that was never closed
            pass
    lost_s = (killed_at - log_times[-1]) / 1e9 if log_times else float("inf")
    return {"messages": len(log_times), "lost_s": lost_s}


# --------------------------------------------------------------------------------------------
# write_rows: blocks of CDR rows
# --------------------------------------------------------------------------------------------

ROWS_CLASSES = {
    "/ftrm/tip/deflection": Vector3Stamped,
    "/ftrm/tip/position": PointStamped,
    "/ftrm/joint_states": JointState,
    "/ftrm/modes": Float64MultiArray,
    "/clock": Clock,
    "/ftrm/beam_marker": Marker,
    "/diagnostics": DiagnosticArray,
}


class RowsMix:
    """``seconds`` of the 1 kHz mix: CDR rows per stream topic (bench_cdr's encoders), the rare
    messages as bytes ``(tick, topic, bytes)``, and for the old path every message as
    rclpy-serialised bytes ``(topic, bytes, log_time)`` in tick order."""

    def __init__(self, seconds: float):
        ticks = int(round(seconds * 1000))
        self.ticks = ticks
        self.seconds = ticks / 1000
        inputs = bench_cdr.make_inputs(ticks)
        self.stamps = inputs.stamp_ns
        self.topics = [topic for topic, _ in bench_cdr.TOPICS]
        self.rows = dict(zip(self.topics, bench_cdr.encode_numpy(inputs)))
        self.rare: list[tuple[int, str, bytes]] = []
        for tick in range(ticks):
            for topic, rate in RARE_RATES_HZ.items():
                if tick % (1000 // rate) == 0:
                    self.rare.append((tick, topic, serialize_message(self._rare_message(topic, tick))))
        messages = bench_cdr.build_rclpy_messages(inputs)   # 5 per tick, in topic order
        per_tick = len(self.topics)
        rare_at: dict[int, list] = {}
        for tick, topic, data in self.rare:
            rare_at.setdefault(tick, []).append((topic, data))
        self.singles: list[tuple[str, bytes, int]] = []
        for tick in range(ticks):
            t = int(self.stamps[tick])
            for k, topic in enumerate(self.topics):
                self.singles.append((topic, serialize_message(messages[tick * per_tick + k]), t))
            for topic, data in rare_at.get(tick, []):
                self.singles.append((topic, data, t))
        self.count = len(self.singles)

    def _rare_message(self, topic: str, tick: int):
        t_ns = int(self.stamps[tick])
        if topic == "/diagnostics":
            msg = DiagnosticArray()
            msg.header.stamp = stamp(t_ns)
            msg.status = [DiagnosticStatus(level=DiagnosticStatus.OK, name="ftrm_sim", message="ok",
                                           values=[KeyValue(key="overruns", value=str(tick))])]
            return msg
        marker = Marker()
        marker.header.stamp = stamp(t_ns)
        marker.header.frame_id = "base"
        marker.type = Marker.LINE_STRIP
        marker.pose.orientation.w = 1.0
        marker.points = [Point(x=0.0, y=1e-3 * math.sin(tick + k), z=0.575 * k / 24) for k in range(25)]
        return marker

    def blocks(self):
        """``(stamps, {topic: rows}, [(topic, bytes, log_time)])`` per 100 ms block."""
        rare = iter(self.rare)
        pending = next(rare, None)
        for a in range(0, self.ticks, ROWS_BLOCK_TICKS):
            b = min(self.ticks, a + ROWS_BLOCK_TICKS)
            singles = []
            while pending is not None and pending[0] < b:
                singles.append((pending[1], pending[2], int(self.stamps[pending[0]])))
                pending = next(rare, None)
            yield self.stamps[a:b], {topic: rows[a:b] for topic, rows in self.rows.items()}, singles


def open_rows_recorder(folder: Path, name: str, max_queue: int) -> McapRecorder:
    recorder = McapRecorder(folder / name, max_queue=max_queue)
    for topic, msg_class in ROWS_CLASSES.items():
        recorder.add_topic(topic, msg_class, QoSProfile(depth=10))
    return recorder


def rows_run(folder: Path, mix: RowsMix, rep: int) -> tuple[float, float, int]:
    """write_rows per 100 ms block until close(): (seconds to close, seconds in the hand-over
    calls, file size)."""
    blocks = list(mix.blocks())
    recorder = open_rows_recorder(folder, f"rows_{rep}.mcap", max_queue=mix.count + len(ROWS_CLASSES) + 1)
    write_rows, write, batch = recorder.write_rows, recorder.write, recorder.batch
    handing = 0.0
    started = time.perf_counter()
    for stamps, rows, singles in blocks:
        before = time.perf_counter()
        with batch():
            for topic, data in rows.items():
                write_rows(topic, data, stamps)
            for topic, data, t in singles:
                write(topic, data, t)
        handing += time.perf_counter() - before
    recorder.close()
    elapsed = time.perf_counter() - started
    assert recorder.error is None and recorder.messages_dropped == 0, recorder
    assert recorder.messages_written == mix.count and recorder.messages_out_of_order == 0, recorder
    return elapsed, handing, recorder.bytes_written


def singles_run(folder: Path, mix: RowsMix, rep: int) -> tuple[float, float, int]:
    """The old path: one write() per message of rclpy-serialised bytes until close()."""
    recorder = open_rows_recorder(folder, f"singles_{rep}.mcap", max_queue=mix.count + len(ROWS_CLASSES) + 1)
    write = recorder.write
    started = time.perf_counter()
    for topic, data, t in mix.singles:
        write(topic, data, t)
    handing = time.perf_counter() - started
    recorder.close()
    elapsed = time.perf_counter() - started
    assert recorder.error is None and recorder.messages_dropped == 0, recorder
    assert recorder.messages_written == mix.count and recorder.messages_out_of_order == 0, recorder
    return elapsed, handing, recorder.bytes_written


def paced_rows(folder: Path, mix: RowsMix, seconds: float, record: bool = True) -> dict:
    """The blocks handed over in real time (a block every 100 ms of a 1 kHz loop): how late the
    loop's ticks start, how long a block's hand-over takes; ``record=False``: the loop alone."""
    blocks = list(mix.blocks())[:max(1, int(seconds * 1000) // ROWS_BLOCK_TICKS)]
    recorder = open_rows_recorder(folder, f"paced_rows_{record}.mcap", max_queue=20_000)
    lateness, handover = [], [0.0]
    next_tick = time.perf_counter()
    for stamps, rows, singles in blocks:
        for tick in range(ROWS_BLOCK_TICKS):
            lateness.append(time.perf_counter() - next_tick)
            if record and tick == ROWS_BLOCK_TICKS - 1:
                before = time.perf_counter()
                with recorder.batch():
                    for topic, data in rows.items():
                        recorder.write_rows(topic, data, stamps)
                    for topic, data, t in singles:
                        recorder.write(topic, data, t)
                handover.append(time.perf_counter() - before)
            next_tick += 1e-3
            delay = next_tick - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
    recorder.close()
    return {"late_p50_us": percentile(lateness, 0.5) * 1e6, "late_p99_us": percentile(lateness, 0.99) * 1e6,
            "late_max_us": max(lateness) * 1e6, "handover_max_us": max(handover) * 1e6,
            "handover_p50_us": percentile(handover, 0.5) * 1e6, "dropped": recorder.messages_dropped,
            "error": recorder.error}


def rows_throughput(args) -> dict:
    started = time.perf_counter()
    mix = RowsMix(args.rows_seconds)
    print(f"write_rows case: {mix.count} messages = {mix.seconds:g} s simulated "
          f"({mix.ticks * len(mix.topics)} stream messages as rows in {mix.ticks // ROWS_BLOCK_TICKS} blocks of "
          f"{ROWS_BLOCK_TICKS} ms, {len(mix.rare)} rare as bytes); inputs built in "
          f"{time.perf_counter() - started:.1f} s (not timed); median of {args.reps} reps")
    with tempfile.TemporaryDirectory(prefix="bench_recorder_rows_") as tmp:
        folder = Path(tmp)
        small = RowsMix(1.0)
        rows_run(folder, small, -1)   # warm-up: imports, caches
        singles_run(folder, small, -1)
        runs: dict[str, list] = {"write_rows, 100 ms blocks": [], "write() of rclpy bytes (old path)": []}
        for rep in range(args.reps):
            runs["write_rows, 100 ms blocks"].append(rows_run(folder, mix, rep))
            runs["write() of rclpy bytes (old path)"].append(singles_run(folder, mix, rep))
        alone = paced_rows(folder, mix, args.paced_seconds, record=False)
        paced = paced_rows(folder, mix, args.paced_seconds)
    print(f"  {'path':<34} {'to close()':>10} {'messages/s':>12} {'range msg/s':>21} {'x real time':>12} "
          f"{'hand-over':>10} {'file MB':>8}")
    result = {}
    for name, results in runs.items():
        elapsed = [e for e, _h, _s in results]
        median_s = statistics.median(elapsed)
        handing = statistics.median(h for _e, h, _s in results)
        size = statistics.median(sz for _e, _h, sz in results)
        spread = f"{mix.count / max(elapsed):,.0f}..{mix.count / min(elapsed):,.0f}"
        factor = mix.seconds / median_s
        result[name] = {"seconds": median_s, "factor": factor, "msg_s": mix.count / median_s}
        print(f"  {name:<34} {median_s:>9.3f}s {mix.count / median_s:>12,.0f} {spread:>21} {factor:>11.1f}x "
              f"{handing:>9.3f}s {size / 1e6:>8.2f}")
    rows_s = result["write_rows, 100 ms blocks"]["seconds"]
    old_s = result["write() of rclpy bytes (old path)"]["seconds"]
    print(f"  write_rows / old path: x{old_s / rows_s:.1f} (median times)")
    print(f"  paced, a block every 100 ms at 1 kHz for {args.paced_seconds:g} s: tick late p50 / p99 / max "
          f"{paced['late_p50_us']:.0f} / {paced['late_p99_us']:.0f} / {paced['late_max_us']:.0f} us (loop alone "
          f"{alone['late_p50_us']:.0f} / {alone['late_p99_us']:.0f} / {alone['late_max_us']:.0f} us); "
          f"hand-over p50 {paced['handover_p50_us']:.0f} us, max {paced['handover_max_us']:.0f} us; "
          f"dropped {paced['dropped']}" + (f"; ERROR {paced['error']}" if paced["error"] else ""))
    return result["write_rows, 100 ms blocks"]


def percentile(values: list, fraction: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(len(ordered) * fraction))]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per rep")
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--paced-seconds", type=float, default=2.0)
    parser.add_argument("--check", action="store_true",
                        help="exit with status 1 when a target (slow-disk write() latency, SIGKILL loss) is missed")
    parser.add_argument("--targets-only", action="store_true",
                        help="only the targets: write_rows throughput, slow-disk and SIGKILL (skip the write() "
                             "throughput and paced parts)")
    parser.add_argument("--rows-seconds", type=float, default=60.0,
                        help="simulated seconds of the write_rows case (default 60: 300 000 stream messages)")
    args = parser.parse_args(argv)
    if not args.targets_only:
        throughput(args)
    rows = rows_throughput(args)
    with tempfile.TemporaryDirectory(prefix="bench_recorder_") as tmp:
        slow = slow_disk(Path(tmp))
        killed = sigkill_loss(Path(tmp))
    checks = [
        (f"write_rows, {args.rows_seconds:g} s simulated in 100 ms blocks to close(): {rows['msg_s']:,.0f} msg/s = "
         f"{rows['factor']:.0f}x real time, target >= {ROWS_TARGET_REALTIME_FACTOR:g}x",
         rows["factor"] >= ROWS_TARGET_REALTIME_FACTOR),
        (f"write() with a {SLOW_DISK_WRITE_S * 1e3:.0f} ms/write disk: worst {slow['write_max_s'] * 1e3:.2f} ms "
         f"(p99 {slow['write_p99_s'] * 1e3:.3f} ms; {slow['written']} written, {slow['dropped']} dropped), "
         f"target < {WRITE_LATENCY_TARGET_S * 1e3:.0f} ms", slow["write_max_s"] < WRITE_LATENCY_TARGET_S),
        (f"SIGKILL at {SIGKILL_AT_S:g} s with a {SIGKILL_FLUSH_PERIOD_S:g} s flush period: lost the last "
         f"{killed['lost_s']:.3f} s, target < {SIGKILL_FLUSH_PERIOD_S + SIGKILL_LOSS_MARGIN_S:g} s",
         killed["lost_s"] < SIGKILL_FLUSH_PERIOD_S + SIGKILL_LOSS_MARGIN_S),
        (f"SIGKILL: {killed['messages']} messages readable, target > {SIGKILL_MIN_MESSAGES}",
         killed["messages"] > SIGKILL_MIN_MESSAGES),
    ]
    print("Targets:")
    for text, ok in checks:
        print(f"  [{'ok' if ok else 'MISSED'}] {text}")
    if args.check and not all(ok for _text, ok in checks):
        return 1
    return 0


def throughput(args) -> None:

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


if __name__ == "__main__":
    sys.exit(main())
