"""Encoding and MCAP writing at the simulator's 1 kHz mix: vectorised vs per-message.

The mix, per simulated millisecond, one each of: ``geometry_msgs/Vector3Stamped`` (frame
"stage"), ``geometry_msgs/PointStamped`` (frame "world"), ``sensor_msgs/JointState`` (one joint
"stage": position, velocity, effort), ``std_msgs/Float64MultiArray`` (dim "mode", 5 doubles) and
``rosgraph_msgs/Clock``. ``--ticks`` 60 000 = 60 s simulated = 300 000 messages; 100x real time
means all of them encoded and written in 0.6 s.

Encoding:

- ``rclpy``: ``rclpy.serialization.serialize_message`` per message (messages built beforehand,
  not timed: a node builds them anyway to publish them);
- ``numpy``: :mod:`ftrm_ros.bag.cdr`, one call per stream, ``(N, size)`` uint8 rows;
- ``to_bytes``: those rows cut into one ``bytes`` per message in log-time order, which is what
  the two per-message writers need as input.

Writing (each a zstd-chunked MCAP, 1 MiB chunks, profile ``ros2``, ``ros2msg`` schemas as
rosbag2 writes them, channel metadata ``offered_qos_profiles`` and ``topic_type_hash``, chunk
CRCs, message indexes, a summary, a Metadata record; messages in log-time order):

- ``mcap``: ``mcap.writer.Writer.add_message`` per message (the recorder's options, with
  ``enable_data_crcs``);
- ``foxglove``: foxglove-sdk's MCAP writer, ``Channel.log(bytes, log_time=...)`` per message
  (zstd on the calling thread: ``compression_threads=0``);
- ``bulk``: :func:`write_bulk_mcap` below, i.e. :class:`ftrm_ros.bag.chunks.BulkWriter` (what
  ``ftrm_ros.bag.writer.McapRecorder`` writes with): the Message records of all streams built
  with numpy straight from the encoders' rows and interleaved into log-time order (one row copy
  a record), cut into chunks, each compressed (zstandard, level 3 as mcap's writer), its CRC taken
  and its MessageIndex records built with numpy; Header, Schema, Channel, Chunk, Metadata,
  DataEnd, ChunkIndex, MetadataIndex, Statistics, SummaryOffset and Footer records are written by
  ``mcap.records``' own classes through ``mcap.data_stream.RecordBuilder``.

Every run times all steps back to back; reported are messages/s (median of ``--runs``), the real
time factor (simulated seconds / wall seconds) and the ratio to today's path (rclpy + mcap)
within each run (median over runs), end to end: encode (+ to_bytes) + write.

``--check`` reads the files of the last run back with ``mcap.reader`` (``SeekingReader`` and
``NonSeekingReader``, CRCs validated), compares every message (topic, log time, publish time,
sequence, bytes) with what was written, decodes them with ``mcap_ros2`` (every 7th message) and
with ``rosbags`` (all of them, when installed) and compares the values with the inputs; writes an
irregular mix (rarer streams at times off the 1 ms grid) with the bulk writer and compares it with
the same mix through ``mcap.writer.Writer``; and checks the 100x target for numpy + bulk. Exit
status 1 when anything fails.

Run: ``AMENT_PREFIX_PATH=.venv .venv/bin/python bench/bench_cdr.py [--check] [--ticks N] [--runs N]``.
"""
from __future__ import annotations

import argparse
import gc
import hashlib
import statistics
import struct
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PointStamped, Vector3Stamped
from mcap.writer import CompressionType, IndexType, Writer
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ftrm_ros.bag import cdr, chunks
from ftrm_ros.bag.writer import message_definition, offered_qos_profiles_yaml, type_description_hash

TICK_NS = 1_000_000
START_NS = 1_000_000_000          # simulated time of the first tick
PUBLISH_OFFSET_NS = 1_750_000_000_000_000_000  # stands in for the wall clock of publish_time
CHUNK_SIZE = 1024 * 1024
N_MODES = 5
PROFILE = "ros2"
LIBRARY = "ftrm_ros bench_cdr bulk writer"
METADATA = ("ftrm_ros.bench", {"what": "bench_cdr"})
TARGET_REALTIME_FACTOR = 100.0


# --------------------------------------------------------------------------------------------
# Streams
# --------------------------------------------------------------------------------------------

@dataclass
class Stream:
    """One channel's messages, in log-time order: CDR ``rows`` (N, size) and their times."""

    topic: str
    type_name: str
    rows: np.ndarray
    log_time: np.ndarray       # int64 ns
    publish_time: np.ndarray   # int64 ns
    sequence: np.ndarray       # uint32, per channel from 1


@dataclass
class Inputs:
    stamp_ns: np.ndarray
    tip: np.ndarray        # (N, 3)
    position: np.ndarray   # (N, 3)
    joint: np.ndarray      # (N, 3): position, velocity, effort
    modes: np.ndarray      # (N, 5)


TOPICS = [
    ("/ftrm/tip/deflection", "geometry_msgs/msg/Vector3Stamped"),
    ("/ftrm/tip/position", "geometry_msgs/msg/PointStamped"),
    ("/ftrm/joint_states", "sensor_msgs/msg/JointState"),
    ("/ftrm/modes", "std_msgs/msg/Float64MultiArray"),
    ("/clock", "rosgraph_msgs/msg/Clock"),
]


def make_inputs(ticks: int, seed: int = 1) -> Inputs:
    rng = np.random.default_rng(seed)
    stamp_ns = START_NS + np.arange(ticks, dtype=np.int64) * TICK_NS
    return Inputs(stamp_ns, rng.standard_normal((ticks, 3)), rng.standard_normal((ticks, 3)),
                  rng.standard_normal((ticks, 3)), rng.standard_normal((ticks, N_MODES)))


def encode_numpy(inp: Inputs) -> list[np.ndarray]:
    s = inp.stamp_ns
    return [
        cdr.vector3_stamped(s, inp.tip[:, 0], inp.tip[:, 1], inp.tip[:, 2], "stage"),
        cdr.point_stamped(s, inp.position[:, 0], inp.position[:, 1], inp.position[:, 2], "world"),
        cdr.joint_state(s, ["stage"], inp.joint[:, 0:1], inp.joint[:, 1:2], inp.joint[:, 2:3]),
        cdr.float64_multiarray(inp.modes, "mode"),
        cdr.clock(s),
    ]


def make_streams(inp: Inputs, rows: list[np.ndarray]) -> list[Stream]:
    n = inp.stamp_ns.shape[0]
    seq = np.arange(1, n + 1, dtype=np.uint32)
    return [Stream(topic, type_name, r, inp.stamp_ns, inp.stamp_ns + PUBLISH_OFFSET_NS, seq)
            for (topic, type_name), r in zip(TOPICS, rows)]


def build_rclpy_messages(inp: Inputs) -> list[list]:
    """The same messages as rclpy objects, per tick in stream order (log-time order)."""
    out = []
    for i in range(inp.stamp_ns.shape[0]):
        sec, nanosec = divmod(int(inp.stamp_ns[i]), 1_000_000_000)
        v = Vector3Stamped()
        v.header.stamp.sec, v.header.stamp.nanosec, v.header.frame_id = sec, nanosec, "stage"
        v.vector.x, v.vector.y, v.vector.z = (float(x) for x in inp.tip[i])
        p = PointStamped()
        p.header.stamp.sec, p.header.stamp.nanosec, p.header.frame_id = sec, nanosec, "world"
        p.point.x, p.point.y, p.point.z = (float(x) for x in inp.position[i])
        j = JointState()
        j.header.stamp.sec, j.header.stamp.nanosec = sec, nanosec
        j.name = ["stage"]
        j.position, j.velocity, j.effort = [float(inp.joint[i, 0])], [float(inp.joint[i, 1])], [float(inp.joint[i, 2])]
        m = Float64MultiArray()
        m.layout.dim = [MultiArrayDimension(label="mode", size=N_MODES, stride=N_MODES)]
        m.data = inp.modes[i].tolist()
        c = Clock()
        c.clock.sec, c.clock.nanosec = sec, nanosec
        out.extend((v, p, j, m, c))
    return out


# --------------------------------------------------------------------------------------------
# Merging streams into log-time order
# --------------------------------------------------------------------------------------------

@dataclass
class Merge:
    """All messages in log-time order (ties: stream order): for message k of the file,
    ``stream[k]``, ``index[k]`` (row in its stream), ``log_time[k]``; ``offset[k]`` where its
    Message record starts in the concatenated records (``offset[-1]`` the total length);
    ``placed[s]`` the offsets of stream ``s``'s records, in its own order."""

    stream: np.ndarray
    index: np.ndarray
    order: np.ndarray          # position of each message in the streams' concatenation
    log_time: np.ndarray
    offset: np.ndarray
    placed: list[np.ndarray]


def merge(streams: list[Stream]) -> Merge:
    counts = [s.log_time.shape[0] for s in streams]
    log_time = np.concatenate([s.log_time for s in streams])
    stream_of = np.repeat(np.arange(len(streams), dtype=np.int64), counts)
    order = np.argsort(log_time, kind="stable")        # stable: equal times keep stream order
    sizes = np.array([31 + s.rows.shape[1] for s in streams], dtype=np.int64)[stream_of[order]]
    offset = np.zeros(order.shape[0] + 1, dtype=np.int64)
    np.cumsum(sizes, out=offset[1:])
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    bounds = np.concatenate(([0], np.cumsum(counts)))
    placed = [offset[rank[bounds[i]:bounds[i + 1]]] for i in range(len(streams))]
    index = np.concatenate([np.arange(c, dtype=np.int64) for c in counts])[order]
    return Merge(stream_of[order], index, order, log_time[order], offset, placed)


def rows_to_bytes(streams: list[Stream], m: Merge) -> list[bytes]:
    """One ``bytes`` per message, in log-time order (the input of the per-message writers)."""
    buffers = [s.rows.tobytes() for s in streams]
    widths = np.array([s.rows.shape[1] for s in streams], dtype=np.int64)[m.stream]
    start = m.index * widths
    return [buffers[k][a:b] for k, a, b in zip(m.stream.tolist(), start.tolist(), (start + widths).tolist())]


# --------------------------------------------------------------------------------------------
# Writers
# --------------------------------------------------------------------------------------------

def _channel_metadata(type_name: str) -> dict[str, str]:
    return {"offered_qos_profiles": offered_qos_profiles_yaml([QoSProfile(depth=10)]),
            "topic_type_hash": type_description_hash(type_name)}


def write_mcap_writer(path: Path, streams: list[Stream], m: Merge, data: list[bytes]) -> None:
    """(a) ``mcap.writer.Writer.add_message`` per message, the recorder's writer options."""
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD, index_types=IndexType.ALL,
                   repeat_channels=True, repeat_schemas=True, use_chunking=True, use_statistics=True,
                   use_summary_offsets=True, enable_crcs=True, enable_data_crcs=True)
        w.start(profile=PROFILE, library="ftrm_ros bench_cdr mcap.writer")
        ids = []
        for s in streams:
            schema = w.register_schema(s.type_name, "ros2msg", message_definition(s.type_name).encode())
            ids.append(w.register_channel(s.topic, "cdr", schema, _channel_metadata(s.type_name)))
        channel = np.array(ids)[m.stream].tolist()
        log = m.log_time.tolist()
        pub = np.concatenate([s.publish_time for s in streams])[m.order].tolist()
        seq = np.concatenate([s.sequence for s in streams])[m.order].tolist()
        add = w.add_message
        for c, t, d, p, q in zip(channel, log, data, pub, seq):
            add(c, t, d, p, q)
        w.add_metadata(*METADATA)
        w.finish()


def write_foxglove(path: Path, streams: list[Stream], m: Merge, data: list[bytes]) -> None:
    """(b) foxglove-sdk: ``Channel.log(bytes, log_time=...)`` per message (publish_time is set to
    log_time and sequence counted per channel by the SDK; neither can be given)."""
    import foxglove
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions
    ctx = foxglove.Context()
    options = MCAPWriteOptions(compression=MCAPCompression.Zstd, profile=PROFILE, chunk_size=CHUNK_SIZE,
                               compression_threads=0)
    writer = foxglove.open_mcap(str(path), allow_overwrite=True, context=ctx, writer_options=options)
    channels = [foxglove.Channel(s.topic, message_encoding="cdr", context=ctx, metadata=_channel_metadata(s.type_name),
                                 schema=foxglove.Schema(name=s.type_name, encoding="ros2msg",
                                                        data=message_definition(s.type_name).encode()))
                for s in streams]
    logs = [c.base.log for c in channels]   # the SDK's own BaseChannel.log(msg, log_time)
    for k, t, d in zip(m.stream.tolist(), m.log_time.tolist(), data):
        logs[k](d, t)
    writer.write_metadata(*METADATA)
    writer.close()
    for c in channels:
        c.close()


def write_bulk_mcap(path: Path, streams: list[Stream], *, chunk_size: int = CHUNK_SIZE,
                    metadata: tuple[str, dict[str, str]] | None = METADATA) -> dict:
    """(c) The whole file from numpy with :class:`ftrm_ros.bag.chunks.BulkWriter`: one
    :class:`~ftrm_ros.bag.chunks.MessageBatch` per stream, merged into log-time order, chunked,
    zstd-compressed, with message indexes, chunk indexes, statistics and summary offsets.
    Returns a few counts (chunks, array copies)."""
    with open(path, "wb") as f:
        writer = chunks.BulkWriter(f, chunk_size=chunk_size)
        writer.start(profile=PROFILE, library=LIBRARY)
        schema_ids: dict[str, int] = {}
        batches = []
        for s in streams:
            if s.type_name not in schema_ids:
                schema_ids[s.type_name] = writer.add_schema(s.type_name, "ros2msg",
                                                            message_definition(s.type_name).encode())
            channel_id = writer.add_channel(s.topic, "cdr", schema_ids[s.type_name], _channel_metadata(s.type_name))
            batches.append(chunks.MessageBatch(channel_id, s.rows, s.log_time, s.publish_time, s.sequence))
        encoded = writer.encode(batches)
        for chunk in encoded.chunks:
            writer.write_chunk(chunk)
        if metadata is not None:
            writer.add_metadata(*metadata)
        writer.finish()
    return {"chunks": len(encoded.chunks), "copies": encoded.copies}


# --------------------------------------------------------------------------------------------
# Checks
# --------------------------------------------------------------------------------------------

def _expected_digest(streams: list[Stream], m: Merge, publish_is_log_time: bool = False) -> tuple[int, str]:
    h = hashlib.sha256()
    data = rows_to_bytes(streams, m)
    for k, i, d in zip(m.stream.tolist(), m.index.tolist(), data):
        s = streams[k]
        pub = int(s.log_time[i]) if publish_is_log_time else int(s.publish_time[i])
        h.update(struct.pack("<QQI", int(s.log_time[i]), pub, int(s.sequence[i])) + s.topic.encode() + d)
    return len(data), h.hexdigest()


def _file_digest(messages) -> tuple[int, str]:
    h = hashlib.sha256()
    n = 0
    for _, channel, message in messages:
        h.update(struct.pack("<QQI", message.log_time, message.publish_time, message.sequence)
                 + channel.topic.encode() + message.data)
        n += 1
    return n, h.hexdigest()


def check_file(path: Path, streams: list[Stream], m: Merge, *, publish_is_log_time: bool = False,
               decode_every: int = 7, rosbags_check: bool = True) -> list[str]:
    """Problems found in ``path`` (empty when it is right)."""
    from mcap.reader import NonSeekingReader, SeekingReader
    from mcap_ros2.decoder import DecoderFactory
    problems = []
    expected = _expected_digest(streams, m, publish_is_log_time)
    for name, cls in (("SeekingReader", SeekingReader), ("NonSeekingReader", NonSeekingReader)):
        with open(path, "rb") as f:
            reader = cls(f, validate_crcs=True)
            got = _file_digest(reader.iter_messages(log_time_order=False))   # file order
            if got != expected:
                problems.append(f"{path.name}: {name} file-order messages {got[0]} differ from the {expected[0]} written")
            if name == "SeekingReader":
                header, summary = reader.get_header(), reader.get_summary()
                if header.profile != PROFILE:
                    problems.append(f"{path.name}: profile {header.profile!r}")
                for s, (cid, ch) in zip(streams, sorted(summary.channels.items())):
                    schema = summary.schemas[ch.schema_id]
                    if (ch.topic, ch.message_encoding, schema.name, schema.encoding) != (s.topic, "cdr", s.type_name, "ros2msg") \
                            or ch.metadata != _channel_metadata(s.type_name) \
                            or schema.data != message_definition(s.type_name).encode():
                        problems.append(f"{path.name}: channel {cid} {ch.topic} / schema do not match")
                stats = summary.statistics
                if stats.message_count != expected[0] or stats.chunk_count != len(summary.chunk_indexes):
                    problems.append(f"{path.name}: statistics {stats}")
                if {ci.compression for ci in summary.chunk_indexes} != {"zstd"}:
                    problems.append(f"{path.name}: chunk compression {({ci.compression for ci in summary.chunk_indexes})}")
                metadata = {md.name: md.metadata for md in reader.iter_metadata()}
                if metadata.get(METADATA[0]) != METADATA[1]:
                    problems.append(f"{path.name}: metadata {metadata}")
                got_sorted = _file_digest(reader.iter_messages(log_time_order=True))
                if got_sorted != expected:
                    problems.append(f"{path.name}: SeekingReader log-time order differs from the file order")
    # decode with mcap_ros2 (every decode_every-th message) and compare with the inputs
    with open(path, "rb") as f:
        reader = SeekingReader(f, decoder_factories=[DecoderFactory()])
        decoders = {}
        factory = DecoderFactory()
        mismatches = 0
        for k, (_, channel, message) in enumerate(reader.iter_messages(log_time_order=False)):
            if k % decode_every:
                continue
            schema = reader.get_summary().schemas[channel.schema_id]
            decode = decoders.setdefault(channel.id, factory.decoder_for("cdr", schema))
            if not _values_match(decode(message.data), channel.topic, message.log_time, streams):
                mismatches += 1
        if mismatches:
            problems.append(f"{path.name}: mcap_ros2 decoded {mismatches} messages that differ from the inputs")
    if rosbags_check:
        problems += _check_rosbags(path, streams)
    return problems


_INPUTS: dict[str, dict[int, tuple]] = {}


def _values_match(msg, topic: str, log_time: int, streams: list[Stream]) -> bool:
    values = _INPUTS[topic][log_time]
    sec, nanosec = divmod(log_time, 1_000_000_000)
    stamp = msg.clock if topic == "/clock" else (None if topic == "/ftrm/modes" else msg.header.stamp)
    if stamp is not None and (stamp.sec, stamp.nanosec) != (sec, nanosec):
        return False
    if topic == "/ftrm/tip/deflection":
        return (msg.vector.x, msg.vector.y, msg.vector.z) == values and msg.header.frame_id == "stage"
    if topic == "/ftrm/tip/position":
        return (msg.point.x, msg.point.y, msg.point.z) == values and msg.header.frame_id == "world"
    if topic == "/ftrm/joint_states":
        return (list(msg.name), msg.position[0], msg.velocity[0], msg.effort[0]) == (["stage"], *values)
    if topic == "/ftrm/modes":
        return tuple(msg.data) == values and [(d.label, d.size, d.stride) for d in msg.layout.dim] == [("mode", N_MODES, N_MODES)]
    return True


def _remember_inputs(inp: Inputs) -> None:
    t = inp.stamp_ns.tolist()
    _INPUTS["/ftrm/tip/deflection"] = dict(zip(t, map(tuple, inp.tip.tolist())))
    _INPUTS["/ftrm/tip/position"] = dict(zip(t, map(tuple, inp.position.tolist())))
    _INPUTS["/ftrm/joint_states"] = dict(zip(t, map(tuple, inp.joint.tolist())))
    _INPUTS["/ftrm/modes"] = dict(zip(t, map(tuple, inp.modes.tolist())))
    _INPUTS["/clock"] = dict.fromkeys(t, ())


def _check_rosbags(path: Path, streams: list[Stream]) -> list[str]:
    try:
        from rosbags.rosbag2 import Reader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        print("  rosbags not installed: skipped")
        return []
    store = get_typestore(Stores.ROS2_JAZZY)
    problems = []
    with Reader(path) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        if counts != {s.topic: s.log_time.shape[0] for s in streams}:
            problems.append(f"{path.name}: rosbags sees {counts}")
        if any(not c.ext.offered_qos_profiles for c in reader.connections):
            problems.append(f"{path.name}: rosbags read no offered_qos_profiles")
        mismatches = n = 0
        for connection, timestamp, raw in reader.messages():
            n += 1
            msg = store.deserialize_cdr(raw, connection.msgtype)
            if not _values_match(_RosbagsView(msg, connection.topic), connection.topic, timestamp, streams):
                mismatches += 1
        if mismatches or n != sum(counts.values()):
            problems.append(f"{path.name}: rosbags read {n} messages, {mismatches} differ from the inputs")
    return problems


class _RosbagsView:
    """rosbags' numpy arrays as the sequences _values_match compares."""

    def __init__(self, msg, topic):
        self._msg = msg

    def __getattr__(self, name):
        value = getattr(self._msg, name)
        return value.tolist() if isinstance(value, np.ndarray) else value


def irregular_streams(seed: int = 2) -> list[Stream]:
    """A mix with rarer streams off the 1 ms grid and equal times across streams."""
    rng = np.random.default_rng(seed)
    ticks = 3000
    inp = make_inputs(ticks, seed)
    streams = make_streams(inp, encode_numpy(inp))
    rare_t = np.sort(rng.choice(np.arange(START_NS, START_NS + ticks * TICK_NS, 37_000), 200, replace=False))
    rare_t[::5] = START_NS + (rare_t[::5] - START_NS) // TICK_NS * TICK_NS   # some exactly on ticks
    n = rare_t.shape[0]
    seq = np.arange(1, n + 1, dtype=np.uint32)
    margins = cdr.float64_multiarray(rng.standard_normal((n, 3)), "margin")
    bursty = np.sort(np.concatenate([rare_t[:50], rare_t[:50] + 1]))   # pairs 1 ns apart
    streams.append(Stream("/ftrm/stability/margins", "std_msgs/msg/Float64MultiArray", margins, rare_t,
                          rare_t + PUBLISH_OFFSET_NS, seq))
    streams.append(Stream("/ftrm/events", "geometry_msgs/msg/Vector3Stamped",
                          cdr.vector3_stamped(bursty, 1.0, 2.0, 3.0, "a longer frame id"), bursty,
                          bursty + 7, np.arange(1, bursty.shape[0] + 1, dtype=np.uint32)))
    return streams


def check_irregular(folder: Path) -> list[str]:
    """The bulk writer on an irregular mix (small chunks) equals mcap's Writer message for message."""
    from mcap.reader import SeekingReader
    streams = irregular_streams()
    m = merge(streams)
    bulk, ref = folder / "irregular_bulk.mcap", folder / "irregular_mcap.mcap"
    info = write_bulk_mcap(bulk, streams, chunk_size=64 * 1024)
    with open(ref, "wb") as f:
        w = Writer(f, chunk_size=64 * 1024, compression=CompressionType.ZSTD, enable_data_crcs=True)
        w.start(profile=PROFILE)
        for s in streams:
            w.register_channel(s.topic, "cdr", w.register_schema(s.type_name, "ros2msg", message_definition(s.type_name).encode()),
                               _channel_metadata(s.type_name))
        for data, k, i in zip(rows_to_bytes(streams, m), m.stream.tolist(), m.index.tolist()):
            s = streams[k]
            w.add_message(k + 1, int(s.log_time[i]), data, int(s.publish_time[i]), int(s.sequence[i]))
        w.finish()
    digests = []
    for path in (bulk, ref):
        with open(path, "rb") as f:
            digests.append(_file_digest(SeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False)))
    problems = [] if digests[0] == digests[1] == _expected_digest(streams, m) else \
        [f"irregular mix: bulk {digests[0][0]} messages, mcap.writer {digests[1][0]}: contents differ"]
    from mcap.reader import NonSeekingReader
    with open(bulk, "rb") as f:
        if _file_digest(NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False)) != digests[1]:
            problems.append("irregular mix: NonSeekingReader reads the bulk file differently")
    print(f"  irregular mix: {digests[0][0]} messages in {info['chunks']} chunks, {info['copies']} array copies: "
          f"{'same as mcap.writer' if not problems else 'DIFFERENT'}")
    return problems


# --------------------------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------------------------

def _timed(fn, *args):
    gc.collect()
    t0 = time.perf_counter()
    result = fn(*args)
    return time.perf_counter() - t0, result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ticks", type=int, default=60_000, help="1 ms ticks (5 messages each), default 60000")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--check", action="store_true", help="verify the files and the 100x target")
    ap.add_argument("--keep", type=Path, help="write the files to this folder instead of a temporary one")
    args = ap.parse_args(argv)
    try:
        import foxglove  # noqa: F401
        have_foxglove = True
    except ImportError:
        have_foxglove = False
        print("foxglove-sdk not installed: its path is skipped")

    inp = make_inputs(args.ticks)
    n_messages = 5 * args.ticks
    sim_s = args.ticks * TICK_NS * 1e-9
    t0 = time.perf_counter()
    messages = build_rclpy_messages(inp)
    print(f"{n_messages} messages ({args.ticks} ticks, {sim_s:g} s simulated); rclpy messages built in "
          f"{time.perf_counter() - t0:.2f} s (not timed)")
    folder_ctx = tempfile.TemporaryDirectory(prefix="bench_cdr_") if args.keep is None else None
    folder = Path(folder_ctx.name) if folder_ctx else args.keep
    folder.mkdir(parents=True, exist_ok=True)

    steps = ["enc_rclpy", "enc_numpy", "to_bytes", "w_mcap", "w_foxglove", "w_bulk"]
    times: dict[str, list[float]] = {k: [] for k in steps}
    sizes = {}
    for run in range(args.runs):
        t, rclpy_bytes = _timed(lambda: [serialize_message(x) for x in messages])
        times["enc_rclpy"].append(t)
        t, rows = _timed(encode_numpy, inp)
        times["enc_numpy"].append(t)
        streams = make_streams(inp, rows)
        m = merge(streams)            # (cheap; timed inside w_bulk below as well)
        t, data = _timed(rows_to_bytes, streams, m)
        times["to_bytes"].append(t)
        if run == 0:                  # the numpy rows must equal rclpy's outside padding: sizes
            assert [len(b) for b in rclpy_bytes[:5]] == [r.shape[1] for r in rows], "row sizes differ from rclpy"
        t, _ = _timed(write_mcap_writer, folder / "a_mcap.mcap", streams, m, data)
        times["w_mcap"].append(t)
        if have_foxglove:
            t, _ = _timed(write_foxglove, folder / "b_foxglove.mcap", streams, m, data)
            times["w_foxglove"].append(t)
        t, info = _timed(lambda: write_bulk_mcap(folder / "c_bulk.mcap", streams))
        times["w_bulk"].append(t)
        del rclpy_bytes, data
        print(f"run {run + 1}: " + ", ".join(f"{k} {v[-1]:.3f}s" for k, v in times.items() if v))
    for name in ("a_mcap", "b_foxglove", "c_bulk"):
        p = folder / f"{name}.mcap"
        if p.exists():
            sizes[name] = p.stat().st_size

    paths = {
        "today: rclpy serialize + mcap.writer": ["enc_rclpy", "w_mcap"],
        "numpy cdr + to_bytes + mcap.writer": ["enc_numpy", "to_bytes", "w_mcap"],
        "numpy cdr + to_bytes + foxglove-sdk": ["enc_numpy", "to_bytes", "w_foxglove"],
        "numpy cdr + bulk writer": ["enc_numpy", "w_bulk"],
    }
    print(f"\nsteps, median of {args.runs} runs (messages/s):")
    for k in steps:
        if times[k]:
            med = statistics.median(times[k])
            print(f"  {k:11s} {med:7.3f} s  {n_messages / med:12,.0f} msg/s")
    print(f"\nend to end, median of {args.runs} runs; ratio = speed / today's speed within each run (median):")
    base = [sum(times[s][r] for s in paths["today: rclpy serialize + mcap.writer"]) for r in range(args.runs)]
    results = {}
    for label, parts in paths.items():
        if not all(times[p] for p in parts):
            continue
        per_run = [sum(times[p][r] for p in parts) for r in range(args.runs)]
        med = statistics.median(per_run)
        ratio = statistics.median(b / x for b, x in zip(base, per_run))
        results[label] = med
        print(f"  {label:38s} {med:7.3f} s  {n_messages / med:12,.0f} msg/s  {sim_s / med:7.1f}x real time  "
              f"x{ratio:6.1f} vs today")
    print("  file sizes: " + ", ".join(f"{k} {v / 1e6:.2f} MB" for k, v in sizes.items())
          + f"; bulk: {info['chunks']} chunks, {info['copies']} array copies")

    if not args.check:
        return 0
    print("\nchecks:")
    _remember_inputs(inp)
    problems = []
    for name, publish_is_log_time in (("a_mcap", False), ("b_foxglove", True), ("c_bulk", False)):
        p = folder / f"{name}.mcap"
        if not p.exists():
            continue
        t0 = time.perf_counter()
        found = check_file(p, streams, m, publish_is_log_time=publish_is_log_time)
        print(f"  {p.name}: {'OK' if not found else 'FAILED'} ({time.perf_counter() - t0:.1f} s: both mcap readers "
              "with CRCs, every message's bytes/times, mcap_ros2 and rosbags decode)")
        problems += found
    problems += check_irregular(folder)
    bulk = results.get("numpy cdr + bulk writer")
    if bulk is not None:
        factor = sim_s / bulk
        ok = factor >= TARGET_REALTIME_FACTOR
        print(f"  target: numpy cdr + bulk writer at {factor:.0f}x real time (>= {TARGET_REALTIME_FACTOR:g}x): "
              f"{'met' if ok else 'MISSED'}")
        if not ok:
            problems.append("real-time target missed")
    for p in problems:
        print("  PROBLEM:", p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
