"""ftrm_ros.bag.writer: MCAP files as rosbag2's MCAP storage writes them, crash- and disk-full-safe.

Files are read back with ``mcap.reader`` and decoded with ``mcap_ros2.decoder.DecoderFactory``
(a CDR decoder built from the schema text alone, independent of rclpy). No ROS graph is needed.
"""
from __future__ import annotations

import array
import contextlib
import errno
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped, Vector3Stamped
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Chunk, DataEnd, Footer, Header
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rclpy.duration import Duration, Infinite
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSLivelinessPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64MultiArray, MultiArrayDimension, String
from test_chunks import validate_mcap  # the structural MCAP check (test/unit is on sys.path)
from visualization_msgs.msg import Marker

from ftrm_ros.bag import cdr
from ftrm_ros.bag import writer as recording
from ftrm_ros.bag.writer import (
    DefinitionNotFoundError,
    McapRecorder,
    RecordingError,
    message_definition,
    message_type_name,
    offered_qos_profiles_yaml,
    resolve_output_path,
    type_description_hash,
)
from ftrm_ros.testing import LineReader

SHARE = Path(os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)[0]) / "share"
QOS = QoSProfile(depth=10)
SLOW_TEST_TIMEOUT_S = 60
STALL_GUARD_S = 30.0  # a stalled disk comes back after this long even if the test never lets it


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------

def stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def sample_messages() -> list[tuple[str, object]]:
    """One message of each kind, values chosen exactly representable in float32 where needed."""
    header_ns = 1_500_000_123
    vector = Vector3Stamped()
    vector.header.stamp = stamp(header_ns)
    vector.header.frame_id = "base"
    vector.vector.x, vector.vector.y, vector.vector.z = 1.25, -2.5, 1e-9
    point = PointStamped()
    point.header.stamp = stamp(header_ns)
    point.header.frame_id = "tip"
    point.point = Point(x=0.575, y=-0.001, z=3.0)
    joints = JointState()
    joints.header.stamp = stamp(header_ns)
    joints.name = ["slider", "beam_mode_1"]
    joints.position = [0.1, 0.2]
    joints.velocity = [-1.0, 2.0]
    joints.effort = [10.5, 0.0]
    modes = Float64MultiArray()
    modes.layout.dim = [MultiArrayDimension(label="mode", size=3, stride=3)]
    modes.data = [1.0e-3, -2.0e-4, 3.5]
    diagnostics = DiagnosticArray()
    diagnostics.header.stamp = stamp(header_ns)
    diagnostics.status = [DiagnosticStatus(level=DiagnosticStatus.WARN, name="sim", message="late",
                                           hardware_id="ftrm",
                                           values=[KeyValue(key="overruns", value="3")])]
    marker = Marker()
    marker.header.stamp = stamp(header_ns)
    marker.header.frame_id = "base"
    marker.ns = "beam"
    marker.id = 7
    marker.type = Marker.LINE_STRIP
    marker.action = Marker.ADD
    marker.pose.orientation.w = 1.0
    marker.scale.x = 0.01
    marker.color = ColorRGBA(r=0.25, g=0.5, b=0.75, a=1.0)
    marker.lifetime.nanosec = 40_000_000
    marker.points = [Point(x=0.0, y=0.0, z=0.0), Point(x=0.1, y=0.002, z=0.0)]
    marker.colors = [ColorRGBA(r=1.0, g=0.0, b=0.0, a=0.5)] * 2
    marker.text = "beam"
    return [("/ftrm/tip_deflection", vector), ("/ftrm/tip", point), ("/ftrm/joint_states", joints),
            ("/ftrm/modes", modes), ("/diagnostics", diagnostics), ("/ftrm/beam_marker", marker),
            ("/ftrm/status", String(data="running"))]


def assert_same_message(original, decoded, where: str = "msg") -> None:
    """Field-by-field comparison of an rclpy message with an mcap_ros2-decoded one."""
    for field in original.get_fields_and_field_types():
        value = getattr(original, field)
        other = getattr(decoded, field)
        path = f"{where}.{field}"
        if hasattr(value, "get_fields_and_field_types"):
            assert_same_message(value, other, path)
        elif isinstance(value, bytes) and isinstance(other, int):  # a ROS `byte` field
            assert value == bytes([other]), f"{path}: {value!r} != {other!r}"
        elif isinstance(value, (list, tuple, array.array, bytes)) or hasattr(value, "tolist"):
            items = list(value.tolist() if hasattr(value, "tolist") else value)
            other_items = list(other)
            assert len(items) == len(other_items), path
            for index, (a, b) in enumerate(zip(items, other_items)):
                if hasattr(a, "get_fields_and_field_types"):
                    assert_same_message(a, b, f"{path}[{index}]")
                else:
                    assert a == b, f"{path}[{index}]: {a!r} != {b!r}"
        else:
            assert value == other, f"{path}: {value!r} != {other!r}"


class NonSeekable(io.RawIOBase):
    """A file seen as a pipe: forces ``make_reader`` to use its streaming reader."""

    def __init__(self, path: Path):
        self._file = open(path, "rb")

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def readinto(self, buffer) -> int:
        return self._file.readinto(buffer)

    def close(self) -> None:
        self._file.close()
        super().close()


def stream_messages(path: Path):
    """Decode every message a streaming reader gets from a possibly truncated file.

    Returns ``(messages, ending)`` where messages are ``(topic, log_time, publish_time, sequence,
    decoded)`` and ending is ``"complete"``, or the exception that ended the read at the tail:
    :class:`EndOfFile` when the file ends at a record boundary, or another error when it ends in
    a partly written record (a write cut short by SIGKILL).
    """
    messages = []
    with io.BufferedReader(NonSeekable(path)) as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert type(reader).__name__ == "NonSeekingReader"
        try:
            for _schema, channel, message, decoded in reader.iter_decoded_messages(
                    log_time_order=False):
                messages.append((channel.topic, message.log_time, message.publish_time,
                                 message.sequence, decoded))
        except Exception as exc:  # the tail of a file that was never closed
            return messages, exc
    return messages, "complete"


def run_child(code: str, *args: str, timeout: float = SLOW_TEST_TIMEOUT_S, **kwargs):
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args],
                          capture_output=True, text=True, timeout=timeout, **kwargs)


@pytest.fixture
def recorded(tmp_path):
    """A small recording of every sample message at sim times 0, 1 ms, 2 ms (three each)."""
    qos_by_topic = {
        "/ftrm/tip": QoSProfile(depth=5, reliability=QoSReliabilityPolicy.BEST_EFFORT),
        "/ftrm/beam_marker": QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL),
    }
    samples = sample_messages()
    written = []
    wall_before = time.time_ns()
    with McapRecorder(tmp_path / "run.mcap", custom_data={"scenario": "default"}) as recorder:
        for topic, msg in samples:
            recorder.add_topic(topic, type(msg), qos_by_topic.get(topic, QOS))
        recorder.write_metadata("ftrm_parameters", {"beam.length": "0.575"})
        for tick in range(3):
            for topic, msg in samples:
                assert recorder.write(topic, msg, tick * 1_000_000)
                written.append((topic, tick * 1_000_000, msg))
    wall_after = time.time_ns()
    assert recorder.error is None
    return dict(path=recorder.path, recorder=recorder, samples=samples, written=written,
                qos_by_topic=qos_by_topic, wall=(wall_before, wall_after))


# ---------------------------------------------------------------------------------------------
# message definitions, type hashes, QoS YAML
# ---------------------------------------------------------------------------------------------

def test_message_definition_follows_rosbag2_layout():
    def msg(name: str) -> str:
        package, type_name = name.split("/")
        return (SHARE / package / "msg" / f"{type_name}.msg").read_text()

    delimiter = "=" * 80 + "\n"
    expected = (msg("geometry_msgs/PointStamped")
                + "\n" + delimiter + "MSG: geometry_msgs/Point\n" + msg("geometry_msgs/Point")
                + "\n" + delimiter + "MSG: std_msgs/Header\n" + msg("std_msgs/Header")
                + "\n" + delimiter + "MSG: builtin_interfaces/Time\n"
                + msg("builtin_interfaces/Time"))
    assert message_definition("geometry_msgs/msg/PointStamped") == expected
    assert message_definition("geometry_msgs/PointStamped") == expected
    assert message_definition("std_msgs/msg/String") == msg("std_msgs/String")


def test_message_definition_lists_each_dependency_once():
    text = message_definition("visualization_msgs/msg/Marker")
    blocks = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert len(blocks) == len(set(blocks))
    for name in ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose",
                 "geometry_msgs/Point", "geometry_msgs/Quaternion", "std_msgs/ColorRGBA",
                 "builtin_interfaces/Duration", "sensor_msgs/CompressedImage",
                 "visualization_msgs/UVCoordinate", "visualization_msgs/MeshFile"]:
        assert f"MSG: {name}" in blocks
    assert text.count("=" * 80 + "\n") == len(blocks)


def test_unknown_types_raise_clear_errors():
    with pytest.raises(DefinitionNotFoundError, match="NoSuchType"):
        message_definition("std_msgs/msg/NoSuchType")
    with pytest.raises(DefinitionNotFoundError, match="no_such_pkg"):
        message_definition("no_such_pkg/msg/Thing")
    with pytest.raises(ValueError):
        message_definition("not a type")
    with pytest.raises(TypeError):
        message_type_name(dict)


def test_type_names_and_hashes():
    assert message_type_name(JointState) == "sensor_msgs/msg/JointState"
    description = json.loads((SHARE / "std_msgs/msg/String.json").read_text())
    assert type_description_hash("std_msgs/msg/String") == \
        description["type_hashes"][0]["hash_string"]
    assert type_description_hash("std_msgs/msg/String").startswith("RIHS01_")


def test_offered_qos_profiles_yaml_is_rosbag2_v9_list():
    profile = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=7,
                         reliability=QoSReliabilityPolicy.BEST_EFFORT,
                         durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
                         deadline=Duration(seconds=1, nanoseconds=500_000_000),
                         lifespan=Infinite,
                         liveliness=QoSLivelinessPolicy.AUTOMATIC,
                         liveliness_lease_duration=Duration(nanoseconds=0),
                         avoid_ros_namespace_conventions=True)
    text = offered_qos_profiles_yaml([profile, QoSProfile(depth=10)])
    assert text.startswith("- history: keep_last\n  depth: 7\n")
    assert yaml.safe_load(text) == [
        {"history": "keep_last", "depth": 7, "reliability": "best_effort",
         "durability": "transient_local", "deadline": {"sec": 1, "nsec": 500_000_000},
         "lifespan": {"sec": 9223372036, "nsec": 854775807}, "liveliness": "automatic",
         "liveliness_lease_duration": {"sec": 0, "nsec": 0},
         "avoid_ros_namespace_conventions": True},
        {"history": "keep_last", "depth": 10, "reliability": "reliable",
         "durability": "volatile", "deadline": {"sec": 0, "nsec": 0},
         "lifespan": {"sec": 0, "nsec": 0}, "liveliness": "system_default",
         "liveliness_lease_duration": {"sec": 0, "nsec": 0},
         "avoid_ros_namespace_conventions": False}]


# ---------------------------------------------------------------------------------------------
# the file: contents, layout, metadata
# ---------------------------------------------------------------------------------------------

def test_messages_round_trip_through_an_independent_decoder(recorded):
    with open(recorded["path"], "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        got = [(channel.topic, message.log_time, message.publish_time, message.sequence, decoded)
               for _s, channel, message, decoded in reader.iter_decoded_messages(
                   log_time_order=False)]
    assert [(topic, log_time) for topic, log_time, *_ in got] == \
        [(topic, log_time) for topic, log_time, _ in recorded["written"]]
    wall_before, wall_after = recorded["wall"]
    sequences: dict[str, list[int]] = {}
    for (topic, _log_time, publish_time, sequence, decoded), (_, _, original) in zip(
            got, recorded["written"]):
        assert_same_message(original, decoded, topic)
        assert wall_before <= publish_time <= wall_after
        sequences.setdefault(topic, []).append(sequence)
    assert all(seq == [1, 2, 3] for seq in sequences.values())


def test_file_is_laid_out_like_rosbag2_mcap_storage(recorded):
    path = recorded["path"]
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {record.name: record.metadata for record in reader.iter_metadata()}
    assert header.profile == "ros2"
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(recorded["written"])
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert all(c.message_index_offsets for c in summary.chunk_indexes)
    assert {m.name for m in summary.metadata_indexes} == {"rosbag2", "ftrm_parameters"}

    types = {topic: message_type_name(type(msg)) for topic, msg in recorded["samples"]}
    assert sorted(s.name for s in summary.schemas.values()) == sorted(set(types.values()))
    for schema in summary.schemas.values():
        assert schema.encoding == "ros2msg"
        assert schema.data.decode() == message_definition(schema.name)
    assert {c.topic for c in summary.channels.values()} == set(types)
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert summary.schemas[channel.schema_id].name == types[channel.topic]
        assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert channel.metadata["topic_type_hash"] == type_description_hash(types[channel.topic])
        qos = recorded["qos_by_topic"].get(channel.topic, QOS)
        profiles = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert len(profiles) == 1
        assert profiles[0]["depth"] == qos.depth
        assert profiles[0]["reliability"] == qos.reliability.name.lower()
        assert profiles[0]["durability"] == qos.durability.name.lower()
        assert set(profiles[0]) == {"history", "depth", "reliability", "durability", "deadline",
                                    "lifespan", "liveliness", "liveliness_lease_duration",
                                    "avoid_ros_namespace_conventions"}
    assert metadata["ftrm_parameters"] == {"beam.length": "0.575"}

    records = list(StreamReader(str(path), emit_chunks=True, validate_crcs=True).records)
    assert isinstance(records[0], Header)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert chunks and all(c.uncompressed_crc != 0 and c.compression == "zstd" for c in chunks)
    assert [r for r in records if isinstance(r, DataEnd)][0].data_section_crc != 0
    assert [r for r in records if isinstance(r, Footer)][0].summary_crc != 0


def test_rosbag2_metadata_record_at_close(recorded):
    with open(recorded["path"], "rb") as stream:
        records = [r for r in make_reader(stream).iter_metadata() if r.name == "rosbag2"]
    assert len(records) == 1 and set(records[0].metadata) == {"serialized_metadata"}
    bag = yaml.safe_load(records[0].metadata["serialized_metadata"])
    assert list(bag) == ["version", "storage_identifier", "duration", "starting_time",
                         "message_count", "topics_with_message_count", "compression_format",
                         "compression_mode", "relative_file_paths", "files", "custom_data",
                         "ros_distro"]
    assert bag["version"] == 9
    assert bag["storage_identifier"] == "mcap"
    assert bag["ros_distro"] == os.environ.get("ROS_DISTRO", "jazzy")
    assert bag["message_count"] == len(recorded["written"])
    assert bag["starting_time"] == {"nanoseconds_since_epoch": 0}
    assert bag["duration"] == {"nanoseconds": 2_000_000}
    assert bag["relative_file_paths"] == [recorded["path"].name]
    assert bag["files"][0]["path"] == recorded["path"].name
    assert bag["files"][0]["message_count"] == len(recorded["written"])
    assert bag["custom_data"] == {"scenario": "default"}
    topics = {t["topic_metadata"]["name"]: t for t in bag["topics_with_message_count"]}
    assert set(topics) == {topic for topic, _ in recorded["samples"]}
    for topic, msg in recorded["samples"]:
        info = topics[topic]
        assert info["message_count"] == 3
        assert info["topic_metadata"]["type"] == message_type_name(type(msg))
        assert info["topic_metadata"]["serialization_format"] == "cdr"
        assert info["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
        assert isinstance(info["topic_metadata"]["offered_qos_profiles"], list)


def test_counters_and_log_time(recorded):
    recorder = recorded["recorder"]
    assert recorder.messages_written == len(recorded["written"])
    assert recorder.messages_dropped == 0
    assert recorder.bytes_written == recorded["path"].stat().st_size
    with open(recorded["path"], "rb") as stream:
        times = [m.log_time for _s, _c, m in make_reader(stream).iter_messages(
            log_time_order=False)]
    assert times == [log_time for _, log_time, _ in recorded["written"]]


# ---------------------------------------------------------------------------------------------
# API behaviour
# ---------------------------------------------------------------------------------------------

def test_close_is_idempotent_and_late_writes_count_as_dropped(tmp_path):
    recorder = McapRecorder(tmp_path / "a.mcap")
    recorder.add_topic("/s", String, QOS)
    assert recorder.write("/s", String(data="x"), 5)
    recorder.close()
    recorder.close()
    assert recorder.closed and recorder.messages_written == 1
    assert recorder.write("/s", String(data="late"), 6) is False
    assert recorder.messages_dropped == 1
    with pytest.raises(RuntimeError, match="closed"):
        recorder.add_topic("/t", String, QOS)


def test_write_and_add_topic_reject_programming_errors(tmp_path):
    with McapRecorder(tmp_path / "a.mcap") as recorder:
        recorder.add_topic("/s", String, QOS)
        with pytest.raises(KeyError, match="/nope"):
            recorder.write("/nope", String(), 0)
        with pytest.raises(TypeError, match="std_msgs/msg/String"):
            recorder.write("/s", Point(), 0)
        with pytest.raises(TypeError):
            recorder.write("/s", String(), 1.5)
        with pytest.raises(ValueError):
            recorder.write("/s", String(), -1)
        with pytest.raises(ValueError, match="already"):
            recorder.add_topic("/s", String, QOS)
        with pytest.raises(TypeError, match="QoSProfile"):
            recorder.add_topic("/t", String, 10)
        with pytest.raises(ValueError, match="reserved"):
            recorder.write_metadata("rosbag2", {})
        with pytest.raises(TypeError):
            recorder.write_metadata("params", {"a": 1})


def test_periodic_flush_makes_data_readable_while_recording(tmp_path):
    recorder = McapRecorder(tmp_path / "live.mcap", flush_period_s=0.1)
    try:
        recorder.add_topic("/s", String, QOS)
        for index in range(50):
            recorder.write("/s", String(data=str(index)), index)
        deadline = time.monotonic() + SLOW_TEST_TIMEOUT_S
        while recorder.messages_written < 50 and time.monotonic() < deadline:
            time.sleep(0.02)
        messages, ending = stream_messages(recorder.path)
        assert isinstance(ending, EndOfFile)  # no summary yet: the stream ends after the chunk
        assert [decoded.data for *_, decoded in messages] == [str(i) for i in range(50)]
    finally:
        recorder.close()


def test_full_queue_drops_instead_of_blocking(tmp_path):
    with McapRecorder(tmp_path / "q.mcap", max_queue=8) as recorder:
        recorder.add_topic("/s", String, QOS)
        total = 5000
        accepted = sum(recorder.write("/s", String(data="x" * 100), i) for i in range(total))
    assert recorder.messages_dropped > 0
    assert accepted == recorder.messages_written
    assert recorder.messages_written + recorder.messages_dropped == total
    with open(recorder.path, "rb") as stream:
        sequences = [m.sequence for _s, _c, m in make_reader(stream).iter_messages()]
    assert len(sequences) == recorder.messages_written
    assert sequences == sorted(sequences) and sequences[-1] <= total
    assert total - len(sequences) == recorder.messages_dropped  # gaps show the drops


# ---------------------------------------------------------------------------------------------
# write_rows and batch()
# ---------------------------------------------------------------------------------------------

ROWS_TOPICS = {  # topic -> (message class, rows for the stamps)
    "/ftrm/tip_deflection": (Vector3Stamped, lambda t, v: cdr.vector3_stamped(t, v[:, 0], v[:, 1], v[:, 2], "stage")),
    "/ftrm/tip": (PointStamped, lambda t, v: cdr.point_stamped(t, v[:, 3], v[:, 4], v[:, 5], "world")),
    "/ftrm/joint_states": (JointState, lambda t, v: cdr.joint_state(t, ["stage"], v[:, 6:7], v[:, 7:8], v[:, 8:9])),
    "/ftrm/modes": (Float64MultiArray, lambda t, v: cdr.float64_multiarray(v[:, 9:14], "mode")),
    "/clock": (Clock, lambda t, v: cdr.clock(t)),
}
RARE_TOPIC = "/ftrm/status"  # String, as bytes, every RARE_EVERY ticks
RARE_EVERY = 7


class FixedWallClock:
    """The writer module's ``time`` with the wall clock (``publish_time``) frozen."""

    def __init__(self, ns: int):
        self._ns = ns

    def time_ns(self) -> int:
        return self._ns

    def __getattr__(self, name):
        return getattr(time, name)


def rows_mix(ticks: int, seed: int = 4):
    rng = np.random.default_rng(seed)
    stamps = 1_000_000_000 + np.arange(ticks, dtype=np.int64) * 1_000_000
    values = rng.standard_normal((ticks, 14))
    rows = {topic: make(stamps, values) for topic, (_, make) in ROWS_TOPICS.items()}
    rare = {tick: serialize_message(String(data="s" * (tick % 11))) for tick in range(0, ticks, RARE_EVERY)}
    return stamps, rows, rare


def open_rows_recorder(path: Path, **kwargs) -> McapRecorder:
    recorder = McapRecorder(path, **kwargs)
    for topic, (msg_class, _) in ROWS_TOPICS.items():
        recorder.add_topic(topic, msg_class, QOS)
    recorder.add_topic(RARE_TOPIC, String, QOS)
    return recorder


def file_messages(path: Path) -> list[tuple]:
    with open(path, "rb") as stream:
        return [(channel.topic, m.log_time, m.publish_time, m.sequence, m.data)
                for _s, channel, m in make_reader(stream, validate_crcs=True).iter_messages(log_time_order=False)]


@pytest.mark.parametrize("block, paired", [(100, False), (20, False), (3, False), (3, True), (20, True)])
def test_write_rows_gives_the_same_file_as_single_writes(tmp_path, monkeypatch, block, paired):
    """The same messages, as one write() per message in tick order, or as blocks of ``block``
    ticks (one write_rows per topic, going back in time from topic to topic, plus single writes
    of the rarer topic, inside batch(); the short blocks put many batches of a channel in one
    chunk, which the writer joins): byte-identical files (wall clock frozen for publish_time;
    only size-triggered writes, so the chunking does not depend on timing). ``paired``: /clock and
    /ftrm/modes log two ticks at one time, also across blocks, and everything goes in one chunk at close
    (a size-triggered cut inside one log time depends on what was handed over by then): equal
    log times within a channel keep their hand-over order, so a join of a channel's batches out
    of order, or across a single write of it, would show."""
    monkeypatch.setattr(recording, "time", FixedWallClock(1_750_000_000_123_456_789))
    ticks = 600
    stamps, rows, rare = rows_mix(ticks)
    times = {topic: stamps for topic in ROWS_TOPICS}
    shared = ("/clock", "/ftrm/modes")  # one always as rows, one rows and single writes in turn
    if paired:  # ticks 2m − 1 and 2m at one log time, so some pairs span two blocks
        k = np.arange(ticks)
        for topic in shared:
            times[topic] = stamps - ((k % 2 == 0) & (k > 0)) * 1_000_000
    chunk = 4 * 1024 * 1024 if paired else 8 * 1024
    options = dict(flush_period_s=3600.0, chunk_size_bytes=chunk, custom_data={"case": "rows"})
    (tmp_path / "single").mkdir()
    (tmp_path / "rows").mkdir()
    with open_rows_recorder(tmp_path / "single" / "run.mcap", **options) as single:
        for tick in range(ticks):
            for topic in sorted(ROWS_TOPICS, key=lambda name: paired and name not in shared):  # never back
                assert single.write(topic, rows[topic][tick].tobytes(), int(times[topic][tick]))
            if tick in rare:
                assert single.write(RARE_TOPIC, rare[tick], int(stamps[tick]))
    with open_rows_recorder(tmp_path / "rows" / "run.mcap", **options) as blocks:
        for a in range(0, ticks, block):
            with blocks.batch():
                for topic in ROWS_TOPICS:
                    if topic == "/clock" and (a // block) % 2:  # rows, then single writes, then rows
                        for tick in range(a, a + block):
                            assert blocks.write(topic, rows[topic][tick].tobytes(), int(times[topic][tick]))
                        continue
                    assert blocks.write_rows(topic, rows[topic][a:a + block], times[topic][a:a + block]) == block
                for tick in range(a, a + block):
                    if tick in rare:
                        assert blocks.write(RARE_TOPIC, rare[tick], int(stamps[tick]))
    total = ticks * len(ROWS_TOPICS) + len(rare)
    for recorder in (single, blocks):
        assert recorder.error is None and recorder.messages_dropped == 0
        assert recorder.messages_written == total and recorder.messages_out_of_order == 0
    found = validate_mcap(blocks.path.read_bytes())
    assert len(found["chunks"]) > 10 or paired
    assert blocks.path.read_bytes() == single.path.read_bytes()
    messages = file_messages(blocks.path)
    assert [t for _, t, *_ in messages] == sorted(t for _, t, *_ in messages)
    for topic in [*ROWS_TOPICS, RARE_TOPIC]:
        mine = [(t, seq, data) for name, t, _p, seq, data in messages if name == topic]
        count = len(rare) if topic == RARE_TOPIC else ticks
        assert [seq for _, seq, _ in mine] == list(range(1, count + 1))
        if topic != RARE_TOPIC:
            assert [data for *_, data in mine] == [bytes(r) for r in rows[topic]]
    assert {p for _, _, p, _, _ in messages} == {1_750_000_000_123_456_789}


def test_write_rows_files_decode_with_rosbags(tmp_path):
    pytest.importorskip("rosbags")
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    stamps, rows, _rare = rows_mix(250)
    with open_rows_recorder(tmp_path / "rows.mcap", chunk_size_bytes=4096) as recorder:
        for a in range(0, 250, 50):
            with recorder.batch():
                for topic in ROWS_TOPICS:
                    recorder.write_rows(topic, rows[topic][a:a + 50], stamps[a:a + 50])
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(recorder.path) as reader:
        assert {c.topic: c.msgcount for c in reader.connections if c.msgcount} == dict.fromkeys(ROWS_TOPICS, 250)
        got = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
        decoded = store.deserialize_cdr(got[0][2], "geometry_msgs/msg/Vector3Stamped")
    assert got == [(topic, t, data) for topic, t, _p, _s, data in file_messages(recorder.path)]
    assert decoded.header.frame_id == "stage" and decoded.header.stamp.sec == 1


class StalledDisk:
    """While active, every file write of a recorder's writer thread waits until ``release()``."""

    def __init__(self):
        self.original = recording._FileSink.write
        self.entered = threading.Event()
        self.released = threading.Event()

    def __enter__(self) -> StalledDisk:
        def stalled_write(sink, data):
            self.entered.set()
            self.released.wait(STALL_GUARD_S)
            return self.original(sink, data)
        recording._FileSink.write = stalled_write
        return self

    def release(self) -> None:
        self.released.set()

    def __exit__(self, *exc) -> None:
        self.released.set()
        recording._FileSink.write = self.original


def wait_until(condition, what: str) -> None:
    deadline = time.monotonic() + SLOW_TEST_TIMEOUT_S
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.005)


def test_write_rows_drops_exactly_like_single_writes_when_the_queue_is_full(tmp_path):
    """With the writer thread stuck on the disk, a batch that does not fit the queue is accepted
    in part (the first rows) and the rest is dropped and counted, exactly like single writes;
    the dropped messages' sequence numbers are left out of the file."""
    max_queue = 50
    stamps, rows, _rare = rows_mix(70)
    clock_rows = rows["/clock"]
    outcomes = {}
    for mode in ("rows", "single"):
        recorder = McapRecorder(tmp_path / f"{mode}.mcap", max_queue=max_queue, flush_period_s=0.05)
        try:
            with StalledDisk() as disk:
                recorder.add_topic("/clock", Clock, QOS)   # its Schema record write gets stuck
                assert disk.entered.wait(SLOW_TEST_TIMEOUT_S)
                free = max_queue - recorder.messages_queued
                if mode == "rows":
                    accepted = [recorder.write_rows("/clock", clock_rows[a:b], stamps[a:b])
                                for a, b in ((0, 30), (30, 60), (60, 65))]
                    accepted.append(int(recorder.write("/clock", clock_rows[65].tobytes(), int(stamps[65]))))
                else:
                    flags = [recorder.write("/clock", clock_rows[i].tobytes(), int(stamps[i])) for i in range(66)]
                    accepted = [sum(flags[a:b]) for a, b in ((0, 30), (30, 60), (60, 65), (65, 66))]
                    assert flags == [True] * free + [False] * (66 - free)
                assert recorder.messages_queued == recorder.max_queue == max_queue
                assert recorder.messages_dropped == 66 - free
                disk.release()
                wait_until(lambda: recorder.messages_queued == 0, "the queue to drain")
                if mode == "rows":
                    assert recorder.write_rows("/clock", clock_rows[66:70], stamps[66:70]) == 4
                else:
                    assert all(recorder.write("/clock", clock_rows[i].tobytes(), int(stamps[i])) for i in range(66, 70))
        finally:
            recorder.close()
        assert recorder.error is None
        assert recorder.messages_written == free + 4 and recorder.messages_dropped == 66 - free
        expected = [min(30, free), min(30, max(0, free - 30)), min(5, max(0, free - 60)), int(free > 65)]
        assert accepted == expected, mode
        outcomes[mode] = [(t, seq, data) for _topic, t, _p, seq, data in file_messages(recorder.path)]
    assert outcomes["rows"] == outcomes["single"]
    assert [seq for _, seq, _ in outcomes["rows"]] == [*range(1, free + 1), *range(67, 71)]
    assert [t for t, _, _ in outcomes["rows"]] == [*stamps[:free].tolist(), *stamps[66:70].tolist()]


def test_write_rows_after_close_and_empty_rows(tmp_path):
    stamps, rows, _rare = rows_mix(5)
    recorder = McapRecorder(tmp_path / "closed.mcap")
    recorder.add_topic("/clock", Clock, QOS)
    assert recorder.write_rows("/clock", rows["/clock"][:0], stamps[:0]) == 0   # nothing, no sequence used
    assert recorder.write_rows("/clock", rows["/clock"][:2], stamps[:2]) == 2
    recorder.close()
    assert recorder.write_rows("/clock", rows["/clock"][2:], stamps[2:]) == 0
    assert recorder.messages_dropped == 3 and recorder.messages_written == 2
    assert [seq for _t, seq, _d in [(m[1], m[3], m[4]) for m in file_messages(recorder.path)]] == [1, 2]


def test_write_rows_rejects_programming_errors(tmp_path):
    stamps, rows, _rare = rows_mix(4)
    clock_rows = rows["/clock"]
    with McapRecorder(tmp_path / "errors.mcap") as recorder:
        recorder.add_topic("/clock", Clock, QOS)
        with pytest.raises(KeyError, match="/nope"):
            recorder.write_rows("/nope", clock_rows, stamps)
        with pytest.raises(TypeError, match="uint8"):
            recorder.write_rows("/clock", clock_rows.astype(np.int16), stamps)
        with pytest.raises(TypeError, match="uint8"):
            recorder.write_rows("/clock", [bytes(r) for r in clock_rows], stamps)
        with pytest.raises(TypeError, match="uint8"):
            recorder.write_rows("/clock", clock_rows[0], stamps[:1])
        with pytest.raises(ValueError, match="C-contiguous"):
            recorder.write_rows("/clock", np.repeat(clock_rows, 2, axis=1)[:, ::2], stamps)
        with pytest.raises(ValueError, match="shape"):
            recorder.write_rows("/clock", clock_rows, stamps[:3])
        with pytest.raises(ValueError, match=">= 0"):
            recorder.write_rows("/clock", clock_rows, -stamps)
        with pytest.raises(TypeError, match="integer"):
            recorder.write_rows("/clock", clock_rows, stamps * 1.0)
        assert recorder.write_rows("/clock", clock_rows, stamps.tolist()) == 4
    assert recorder.messages_written == 4 and recorder.messages_dropped == 0
    assert [m[3] for m in file_messages(recorder.path)] == [1, 2, 3, 4]  # the errors used no sequence numbers


def test_batch_keeps_log_time_order_when_a_flush_falls_inside_a_block(tmp_path):
    """A block handed over as one write_rows per topic goes back in log time from one topic to
    the next. Inside batch(), a flush between the two calls writes nothing of the block, so the
    file stays in log-time order; without it the first topic's part is written first and the
    second topic's messages land out of order (and are counted)."""
    stamps, rows, _rare = rows_mix(200)
    a_rows, b_rows = rows["/clock"], rows["/ftrm/tip_deflection"]
    results = {}
    for use_batch in (True, False):
        recorder = McapRecorder(tmp_path / f"batch_{use_batch}.mcap", flush_period_s=0.02)
        try:
            recorder.add_topic("/a", Clock, QOS)
            recorder.add_topic("/b", Vector3Stamped, QOS)
            for a in range(0, 200, 100):
                before = recorder.messages_written
                block = slice(a, a + 100)
                context = recorder.batch() if use_batch else contextlib.nullcontext()
                with context:
                    assert recorder.write_rows("/a", a_rows[block], stamps[block]) == 100
                    wait_until(lambda: recorder.messages_queued == 0, "the writer to take the rows")
                    if use_batch:   # several flush periods pass: none writes the open block
                        time.sleep(0.1)
                        assert recorder.messages_written == before
                    else:           # a periodic flush writes /a's part of the block
                        wait_until(lambda: recorder.messages_written == before + 100, "a flush")
                    assert recorder.write_rows("/b", b_rows[block], stamps[block]) == 100
                wait_until(lambda: recorder.messages_written == before + 200, "the block to be written")
        finally:
            recorder.close()
        assert recorder.error is None and recorder.messages_written == 400
        times = [t for _, t, *_ in file_messages(recorder.path)]
        results[use_batch] = (times, recorder.messages_out_of_order)
    times, out_of_order = results[True]
    assert times == sorted(times) and out_of_order == 0
    times, out_of_order = results[False]
    assert times != sorted(times)
    assert out_of_order == 2 * 99  # per block, every /b message but the last is earlier than /a's last


def test_recorded_file_passes_the_structural_check(recorded):
    found = validate_mcap(recorded["path"].read_bytes())
    assert found["statistics"].message_count == len(recorded["written"])
    assert set(found["metadata"]) == {"rosbag2", "ftrm_parameters"}


def test_write_does_not_wait_for_a_stalled_disk(tmp_path, monkeypatch):
    """While the writer thread is stuck in a file write, write() keeps returning: it queues up to
    max_queue messages and drops the rest, and everything queued reaches the file once the disk
    is back. (The write() latency target with a slow disk is bench/bench_recorder.py --check.)"""
    original = recording._FileSink.write
    disk_back = threading.Event()
    stalled = threading.Event()
    calls = {"entered": 0, "returned": 0}

    def stalled_write(self, data):
        calls["entered"] += 1
        stalled.set()
        if not disk_back.wait(STALL_GUARD_S):  # a write() that waits for the disk waits this long
            disk_back.set()  # ... then the disk is back for good
        try:
            return original(self, data)
        finally:
            calls["returned"] += 1

    max_queue, total = 200, 2000
    recorder = McapRecorder(tmp_path / "stalled.mcap", flush_period_s=0.05, max_queue=max_queue)
    try:
        monkeypatch.setattr(recording._FileSink, "write", stalled_write)
        recorder.add_topic("/s", String, QOS)
        assert recorder.write("/s", String(data="first"), 0)
        # The periodic flush writes the first chunk and gets stuck in the file write.
        assert stalled.wait(SLOW_TEST_TIMEOUT_S), "the writer thread never wrote to the file"
        queued_at_stall = recorder.messages_queued
        accepted = [recorder.write("/s", String(data=str(index)), 1 + index) for index in range(total)]
        # All these write() calls returned while the disk write was still stuck.
        assert not disk_back.is_set() and calls["returned"] == 0 and calls["entered"] == 1, calls
        free = max_queue - queued_at_stall
        assert accepted == [True] * free + [False] * (total - free)
        assert recorder.messages_queued == max_queue
        assert recorder.messages_dropped == total - free
    finally:
        disk_back.set()
        recorder.close()
    assert recorder.error is None
    assert recorder.messages_written == 1 + free
    assert recorder.messages_written + recorder.messages_dropped == 1 + total
    with open(recorder.path, "rb") as stream:
        data = [decoded.data for *_, decoded in make_reader(
            stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages(log_time_order=False)]
    assert data == ["first"] + [str(index) for index in range(free)]


def test_io_error_is_stored_reported_and_raised_by_the_context_manager(tmp_path, monkeypatch):
    original = recording._FileSink.write

    def failing_write(self, data):
        if data and recorder.messages_written > 0:  # a first chunk goes through, then: disk full
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return original(self, data)

    reported = []
    with pytest.raises(RecordingError) as raised:
        with McapRecorder(tmp_path / "e.mcap", flush_period_s=0.05,
                          on_error=reported.append) as recorder:
            recorder.add_topic("/s", String, QOS)
            monkeypatch.setattr(recording._FileSink, "write", failing_write)
            for index in range(20):
                recorder.write("/s", String(data=str(index)), index)
                time.sleep(0.01)
            deadline = time.monotonic() + SLOW_TEST_TIMEOUT_S
            while recorder.error is None and time.monotonic() < deadline:
                recorder.write("/s", String(data="more"), 100)
                time.sleep(0.01)
            assert recorder.write("/s", String(data="after"), 101) is False
    error = raised.value
    assert reported == [error] and recorder.error is error
    assert error.errno == errno.ENOSPC and isinstance(error.__cause__, OSError)
    assert str(recorder.path) in str(error)
    assert recorder.messages_written > 0
    assert recorder.bytes_written == recorder.path.stat().st_size
    messages, ending = stream_messages(recorder.path)
    assert isinstance(ending, EndOfFile)
    assert len(messages) == recorder.messages_written
    assert [decoded.data for *_, decoded in messages] == \
        [str(i) for i in range(len(messages))]


# ---------------------------------------------------------------------------------------------
# output paths
# ---------------------------------------------------------------------------------------------

def test_folder_gets_a_timestamped_file_name(tmp_path):
    now = datetime(2024, 1, 2, 3, 4, 5)
    assert resolve_output_path(tmp_path, now=now) == tmp_path / "ftrm_20240102_030405.mcap"
    assert resolve_output_path(f"{tmp_path}/", now=now) == tmp_path / "ftrm_20240102_030405.mcap"
    (tmp_path / "ftrm_20240102_030405.mcap").touch()
    (tmp_path / "ftrm_20240102_030405_1.mcap").touch()
    assert resolve_output_path(tmp_path, now=now) == tmp_path / "ftrm_20240102_030405_2.mcap"


def test_recorder_in_folder_creates_new_file(tmp_path):
    with McapRecorder(f"{tmp_path}/") as recorder:
        pass
    assert recorder.path.parent == tmp_path
    assert recorder.path.name.startswith("ftrm_") and recorder.path.suffix == ".mcap"
    with open(recorder.path, "rb") as stream:
        assert make_reader(stream).get_header().profile == "ros2"


def test_file_names_get_mcap_extension(tmp_path):
    assert resolve_output_path(tmp_path / "run1") == tmp_path / "run1.mcap"
    assert resolve_output_path(tmp_path / "run1.mcap") == tmp_path / "run1.mcap"


def test_existing_file_is_never_overwritten(tmp_path):
    existing = tmp_path / "keep.mcap"
    existing.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match="keep.mcap"):
        resolve_output_path(existing)
    with pytest.raises(FileExistsError, match="keep.mcap"):
        McapRecorder(existing)
    assert existing.read_bytes() == b"precious"


def test_missing_folders_are_created_as_ros2_bag_record_does(tmp_path):
    target = resolve_output_path(tmp_path / "a" / "b" / "run.mcap")
    assert target == tmp_path / "a" / "b" / "run.mcap" and (tmp_path / "a" / "b").is_dir()
    rec = McapRecorder(f"{tmp_path}/c/d/")
    rec.close()
    assert rec.path.parent == tmp_path / "c" / "d" and rec.path.name.startswith("ftrm_") and rec.path.is_file()


def test_a_folder_that_cannot_be_created_is_a_clear_error(tmp_path):
    (tmp_path / "plain_file").write_text("not a folder")
    with pytest.raises(NotADirectoryError, match="cannot create the recording folder.*plain_file"):
        resolve_output_path(tmp_path / "plain_file" / "sub" / "run.mcap")
    with pytest.raises(NotADirectoryError, match="plain_file"):
        McapRecorder(f"{tmp_path}/plain_file/sub/")


UNWRITABLE_CHILD = """
    import sys
    from ftrm_ros.bag.writer import McapRecorder
    try:
        McapRecorder(sys.argv[1])
    except PermissionError as exc:
        print(exc)
        sys.exit(0)
    sys.exit(1)
"""


def test_unwritable_folder_is_a_clear_error(tmp_path):
    folder = tmp_path / "locked"
    folder.mkdir()
    target = folder / "run.mcap"
    if os.geteuid() != 0:
        folder.chmod(0o555)
        result = run_child(UNWRITABLE_CHILD, str(target))
    else:  # root ignores permissions: make the folder a read-only file system instead
        if shutil.which("unshare") is None:
            pytest.skip("needs unshare(1) to mount a read-only folder as root")
        command = (f"mount -t tmpfs -o ro,size=16k tmpfs '{folder}' && "
                   f"exec '{sys.executable}' -c \"$0\" '{target}'")
        result = subprocess.run(["unshare", "-m", "sh", "-c", command,
                                 textwrap.dedent(UNWRITABLE_CHILD)],
                                capture_output=True, text=True, timeout=SLOW_TEST_TIMEOUT_S)
        if result.returncode != 0 and "mount" in result.stderr:
            pytest.skip(f"cannot mount a read-only tmpfs here: {result.stderr.strip()}")
    assert result.returncode == 0, result.stdout + result.stderr
    assert str(folder) in result.stdout and "not writable" in result.stdout
    assert not target.exists()


# ---------------------------------------------------------------------------------------------
# crash safety and disk full (subprocesses)
# ---------------------------------------------------------------------------------------------

SIGKILL_CHILD = """
    import sys, time
    from rclpy.qos import QoSProfile
    from geometry_msgs.msg import Vector3Stamped
    from builtin_interfaces.msg import Time
    from ftrm_ros.bag.writer import McapRecorder

    recorder = McapRecorder(sys.argv[1], flush_period_s=float(sys.argv[2]))
    recorder.add_topic("/ftrm/tip_deflection", Vector3Stamped, QoSProfile(depth=10))
    reported = 0
    index = 0
    while True:  # until SIGKILL
        log_time = (index + 1) * 1_000_000
        msg = Vector3Stamped()
        msg.header.stamp = Time(sec=log_time // 10**9, nanosec=log_time % 10**9)
        msg.vector.x = float(index)
        recorder.write("/ftrm/tip_deflection", msg, log_time)
        index += 1
        written = recorder.messages_written  # counted once its chunk is in the kernel
        if written != reported:
            print("written", written, flush=True)
            reported = written
        time.sleep(0.0005)
"""


def test_sigkill_keeps_every_message_the_recorder_counted_as_written(tmp_path):
    """SIGKILL while recording: the file, never closed, still holds every message that the
    recorder had counted as written (its chunk was in the kernel) before the kill, as a readable
    prefix of the stream. (How much wall time a kill loses, at most about one flush period, is
    bench/bench_recorder.py --check.)"""
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", textwrap.dedent(SIGKILL_CHILD), str(path), "0.2"],
                             stdout=subprocess.PIPE, text=True)
    try:
        stdout = LineReader(child.stdout, "the recording child's stdout")
        # Several periodic flushes have reached the file: kill it in the middle of recording.
        stdout.wait_for(lambda line: line.startswith("written ") and int(line.split()[1]) >= 300,
                        timeout=SLOW_TEST_TIMEOUT_S, what="300 messages written")
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=SLOW_TEST_TIMEOUT_S)
        lines = stdout.wait_closed(timeout=SLOW_TEST_TIMEOUT_S)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL
    reported = max(int(line.split()[1]) for line in lines if line.startswith("written "))
    messages, ending = stream_messages(path)
    print(f"SIGKILL: {len(messages)} messages readable, {reported} reported written; "
          f"the read ended with {ending!r}")
    assert ending != "complete"  # no summary: the process never closed the file
    assert len(messages) >= reported >= 300
    assert [sequence for *_, sequence, _ in messages] == list(range(1, len(messages) + 1))
    for index, (_topic, log_time, _publish_time, _sequence, decoded) in enumerate(messages):
        assert log_time == (index + 1) * 1_000_000
        assert decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec == log_time
        assert decoded.vector.x == float(index)


DISK_FULL_CHILD = """
    import json, resource, signal, shutil, sys, time
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    from ftrm_ros.bag.writer import McapRecorder

    path, mode, copy_to = sys.argv[1], sys.argv[2], sys.argv[3]
    if mode == "rlimit":
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (256 * 1024, 256 * 1024))
    reported = []
    recorder = McapRecorder(path, flush_period_s=0.02, chunk_size_bytes=32 * 1024,
                            on_error=reported.append)
    recorder.add_topic("/ftrm/joint_states", JointState, QoSProfile(depth=10))
    deadline = time.monotonic() + 30
    index = 0
    while recorder.error is None and time.monotonic() < deadline:
        msg = JointState()
        msg.name = ["q%d" % i for i in range(20)]
        msg.position = [float(index + i) for i in range(20)]
        recorder.write("/ftrm/joint_states", msg, index)
        index += 1
        if index % 200 == 0:
            time.sleep(0.005)
    recorder.close()
    if copy_to != "-":
        shutil.copyfile(path, copy_to)
    error = recorder.error
    print(json.dumps({"errno": getattr(error, "errno", None), "error": str(error),
                      "cause": type(error.__cause__).__name__ if error else None,
                      "reported": len(reported) == 1 and reported[0] is error,
                      "written": recorder.messages_written, "dropped": recorder.messages_dropped,
                      "attempted": index, "bytes": recorder.bytes_written}))
"""


def check_disk_full_result(result, path: Path, expected_errno: int) -> None:
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["errno"] == expected_errno, report
    assert report["cause"] == "OSError" or report["cause"].endswith("Error"), report
    assert report["reported"], "on_error was not called exactly once with the error"
    assert str(path.name) in report["error"]
    assert report["written"] > 0
    assert report["written"] + report["dropped"] == report["attempted"]
    assert path.stat().st_size == report["bytes"]
    messages, ending = stream_messages(path)
    assert isinstance(ending, EndOfFile)  # cut back to a record boundary, no half record
    assert len(messages) == report["written"]
    for index, (_topic, log_time, _pt, _seq, decoded) in enumerate(messages):
        assert log_time == index
        assert list(decoded.position) == [float(index + i) for i in range(20)]


def test_file_size_limit_stops_recording_and_keeps_earlier_data(tmp_path):
    path = tmp_path / "limited.mcap"
    result = run_child(DISK_FULL_CHILD, str(path), "rlimit", "-")
    check_disk_full_result(result, path, errno.EFBIG)
    assert path.stat().st_size <= 256 * 1024


def test_full_disk_stops_recording_and_keeps_earlier_data(tmp_path):
    if shutil.which("unshare") is None:
        pytest.skip("needs unshare(1) to mount a private tmpfs")
    mount_point = tmp_path / "tiny"
    mount_point.mkdir()
    probe = subprocess.run(["unshare", "-m", "sh", "-c",
                            f"mount -t tmpfs -o size=256k tmpfs '{mount_point}'"],
                           capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a private tmpfs here: {probe.stderr.strip()}")
    copy = tmp_path / "full.mcap"
    inner = mount_point / "full.mcap"
    command = (f"mount -t tmpfs -o size=256k tmpfs '{mount_point}' && exec '{sys.executable}' -c "
               f"\"$0\" '{inner}' tmpfs '{copy}'")
    result = subprocess.run(["unshare", "-m", "sh", "-c", command,
                             textwrap.dedent(DISK_FULL_CHILD)],
                            capture_output=True, text=True, timeout=SLOW_TEST_TIMEOUT_S)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert str(inner) in report["error"]
    check_disk_full_result(result, copy, errno.ENOSPC)


def test_staging_joins_only_consecutive_rows_batches_of_a_channel():
    """What the writer hands to the encoder (``_Staging.batches``), per channel in hand-over order:
    rows batches of one channel are joined until a single write of that channel, a batch of
    other-sized rows or bytes comes between (other channels do not interrupt a join)."""
    from ftrm_ros.bag.chunks import MessageBatch

    def rows(channel, first, n, width=8):
        data = np.full((n, width), first % 256, dtype=np.uint8)
        t = np.arange(first, first + n, dtype=np.uint64)
        return MessageBatch.trusted(channel, data, t, t, t.astype(np.uint32))

    staging = recording._Staging()
    staging.add_batch(rows(1, 0, 2))
    staging.add_batch(rows(2, 0, 2))          # another channel: 1 keeps joining
    staging.add_batch(rows(1, 2, 3))
    staging.add_single(1, b"single", 5, 5, 5)  # ends channel 1's join
    staging.add_batch(rows(1, 6, 1))
    staging.add_batch(rows(1, 7, 2, width=4))  # other-sized rows: a new part
    other = recording._Staging()              # a batch() group handed over later
    other.add_batch(rows(1, 9, 1, width=4))
    other.add_single(2, b"x", 10, 10, 10)
    staging.extend(other)
    parts = [(b.channel_id, b.log_time.tolist()) for b in staging.batches()]
    assert parts == [(1, [0, 1, 2, 3, 4]), (2, [0, 1]), (1, [5]), (1, [6]), (1, [7, 8, 9]), (2, [10])]
    assert staging.bytes == sum(b.record_bytes() for b in staging.batches())
