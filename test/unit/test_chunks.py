"""ftrm_ros.bag.chunks: MCAP files from batches of rows and bytes, read back by independent readers.

Every file written here is checked four ways:

1. :func:`validate_mcap`, a structural check written for these tests from the MCAP specification
   (parsing records with ``mcap.records``' own ``read`` methods): magic, the data-section and
   summary CRCs, every summary offset group, every ChunkIndex against its Chunk record (offset,
   length, sizes, times, compression, the uncompressed CRC), every MessageIndex entry against the
   Message record it points to (channel, log time; each message indexed exactly once), the
   statistics, the metadata index. The mcap readers do not look at MessageIndex records at all,
   so this is what catches a wrong index offset (``test_the_checks_catch_*``);
2. ``mcap.reader.SeekingReader`` and ``NonSeekingReader`` with CRC validation: every message's
   topic, log time, publish time, sequence and bytes, in file order and in log-time order,
   against the expected order computed here in plain Python (a sort by log time, channel id,
   batch position, row);
3. ``mcap_ros2``'s decoder on every message (built from the schema text alone), values compared
   with the inputs;
4. ``rosbags`` (skipped when it is not installed): per-topic counts, timestamps and raw bytes.
"""
from __future__ import annotations

import io
import struct
import zlib
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import CRCValidationError
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray, String

from ftrm_ros.bag import cdr, chunks
from ftrm_ros.bag.chunks import BulkWriter, MessageBatch, encode_chunks
from ftrm_ros.bag.writer import message_definition

NS = 1_000_000_000
START_NS = 5 * NS
TICK_NS = 1_000_000

# ---------------------------------------------------------------------------------------------
# An independent structural check
# ---------------------------------------------------------------------------------------------

_RECORD_CLASSES = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.CHUNK: Chunk,
                   Opcode.MESSAGE_INDEX: MessageIndex, Opcode.CHUNK_INDEX: ChunkIndex,
                   Opcode.STATISTICS: Statistics, Opcode.METADATA: Metadata,
                   Opcode.METADATA_INDEX: MetadataIndex, Opcode.SUMMARY_OFFSET: SummaryOffset,
                   Opcode.DATA_END: DataEnd, Opcode.FOOTER: Footer}


def _records(data: bytes, start: int, end: int) -> list[tuple[int, int, int, bytes]]:
    """``(offset, opcode, record length, body)`` of the records in ``data[start:end]``."""
    out = []
    position = start
    while position < end:
        opcode = data[position]
        (length,) = struct.unpack_from("<Q", data, position + 1)
        body = data[position + 9:position + 9 + length]
        assert len(body) == length, f"record at {position} runs past the end"
        out.append((position, opcode, length, body))
        position += 9 + length
    assert position == end, f"records end at {position}, expected {end}"
    return out


def _parse(opcode: int, body: bytes):
    return _RECORD_CLASSES[opcode].read(ReadDataStream(io.BytesIO(body)))


def validate_mcap(data: bytes) -> dict:
    """Check a complete MCAP file's bytes against the specification; returns what was found:
    ``chunks`` (per chunk: its ChunkIndex and its ``(offset, Message)`` list), ``statistics``,
    ``schemas``, ``channels``, ``metadata``. Raises AssertionError on anything inconsistent."""
    assert data[:8] == MCAP0_MAGIC and data[-8:] == MCAP0_MAGIC
    footer_at = len(data) - 8 - 29
    assert data[footer_at] == Opcode.FOOTER and struct.unpack_from("<Q", data, footer_at + 1)[0] == 20
    footer = _parse(Opcode.FOOTER, data[footer_at + 9:footer_at + 29])
    # data section: the records after the magic, up to and including DataEnd
    position, data_records = 8, []
    while True:
        opcode = data[position]
        (length,) = struct.unpack_from("<Q", data, position + 1)
        data_records.append((position, opcode, length, data[position + 9:position + 9 + length]))
        position += 9 + length
        if opcode == Opcode.DATA_END:
            break
    data_end_at = data_records[-1][0]
    data_end = _parse(Opcode.DATA_END, data_records[-1][3])
    assert data_end.data_section_crc == zlib.crc32(data[:data_end_at]), "data section CRC"
    assert footer.summary_start == position, "summary starts right after DataEnd"
    assert footer.summary_crc == zlib.crc32(data[footer.summary_start:footer_at + 25]), "summary CRC"
    assert data_records[0][1] == Opcode.HEADER
    # summary section and its offsets
    summary = _records(data, footer.summary_start, footer_at)
    groups: dict[int, list] = defaultdict(list)
    for offset, opcode, length, body in summary:
        groups[opcode].append((offset, length, body))
    offsets = [_parse(Opcode.SUMMARY_OFFSET, body) for _, _, body in groups.pop(Opcode.SUMMARY_OFFSET, [])]
    first_offset_record = min((o for o, op, _, _ in summary if op == Opcode.SUMMARY_OFFSET), default=None)
    assert footer.summary_offset_start == first_offset_record
    assert {o.group_opcode for o in offsets} == set(groups), "one summary offset per group"
    for o in offsets:
        members = groups[o.group_opcode]
        assert o.group_start == members[0][0]
        assert o.group_length == sum(9 + length for _, length, _ in members)
    parsed = {opcode: [_parse(opcode, body) for _, _, body in members] for opcode, members in groups.items()}
    # schemas and channels: the same records in the data section and the summary
    in_data = defaultdict(list)
    for offset, opcode, _, body in data_records:
        in_data[opcode].append((offset, body))
    for opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
        assert [body for _, body in in_data[opcode]] == [body for _, _, body in groups.get(opcode, [])]
    schemas = {s.id: s for s in parsed.get(Opcode.SCHEMA, [])}
    channels = {c.id: c for c in parsed.get(Opcode.CHANNEL, [])}
    assert all(c.schema_id in schemas for c in channels.values())
    # chunks: every Chunk record of the data section is indexed, in order
    chunk_indexes = parsed.get(Opcode.CHUNK_INDEX, [])
    assert [ci.chunk_start_offset for ci in chunk_indexes] == [o for o, _ in in_data[Opcode.CHUNK]]
    found_chunks, counts, total = [], defaultdict(int), 0
    decompressor = zstandard.ZstdDecompressor()
    for ci in chunk_indexes:
        start = ci.chunk_start_offset
        assert data[start] == Opcode.CHUNK
        (length,) = struct.unpack_from("<Q", data, start + 1)
        assert ci.chunk_length == 9 + length
        chunk = _parse(Opcode.CHUNK, data[start + 9:start + 9 + length])
        assert chunk.compression == ci.compression == "zstd"
        assert len(chunk.data) == ci.compressed_size
        raw = decompressor.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        assert len(raw) == chunk.uncompressed_size == ci.uncompressed_size
        assert chunk.uncompressed_crc == zlib.crc32(raw) != 0
        inner = _records(raw, 0, len(raw))
        assert {op for _, op, _, _ in inner} == {Opcode.MESSAGE}
        messages = [(offset, Message.read(ReadDataStream(io.BytesIO(body)), length))
                    for offset, _, length, body in inner]
        times = [m.log_time for _, m in messages]
        assert (chunk.message_start_time, chunk.message_end_time) == (min(times), max(times)) \
            == (ci.message_start_time, ci.message_end_time)
        # message indexes: right after the chunk, one per channel in it, every message once
        index_records = _records(data, start + ci.chunk_length, start + ci.chunk_length + ci.message_index_length)
        assert {op for _, op, _, _ in index_records} == {Opcode.MESSAGE_INDEX}
        by_offset = {offset: m for offset, m in messages}
        seen = []
        assert set(ci.message_index_offsets) == {m.channel_id for _, m in messages}
        for offset, _, _, body in index_records:
            index = _parse(Opcode.MESSAGE_INDEX, body)
            assert ci.message_index_offsets[index.channel_id] == offset
            for log_time, message_offset in index.records:
                message = by_offset.get(message_offset)
                assert message is not None, f"MessageIndex entry at {message_offset} is not a Message record"
                assert (message.channel_id, message.log_time) == (index.channel_id, log_time)
                seen.append(message_offset)
        assert sorted(seen) == sorted(by_offset), "every message indexed exactly once"
        for _, m in messages:
            assert m.channel_id in channels
            counts[m.channel_id] += 1
        total += len(messages)
        found_chunks.append((ci, messages))
    # statistics and metadata
    (statistics,) = parsed[Opcode.STATISTICS]
    all_times = [m.log_time for _, messages in found_chunks for _, m in messages]
    assert statistics.message_count == total
    assert statistics.chunk_count == len(chunk_indexes)
    assert statistics.channel_message_counts == dict(counts)
    assert (statistics.schema_count, statistics.channel_count) == (len(schemas), len(channels))
    assert (statistics.message_start_time, statistics.message_end_time) == \
        ((min(all_times), max(all_times)) if all_times else (0, 0))
    metadata = {}
    metadata_indexes = parsed.get(Opcode.METADATA_INDEX, [])
    assert [mi.offset for mi in metadata_indexes] == [o for o, _ in in_data[Opcode.METADATA]]
    for mi in metadata_indexes:
        assert data[mi.offset] == Opcode.METADATA
        record = _parse(Opcode.METADATA, data[mi.offset + 9:mi.offset + mi.length])
        assert record.name == mi.name
        metadata[record.name] = record.metadata
    assert statistics.metadata_count == len(metadata_indexes)
    return {"chunks": found_chunks, "statistics": statistics, "schemas": schemas, "channels": channels,
            "metadata": metadata}


# ---------------------------------------------------------------------------------------------
# Inputs, the expected file order, and the readers
# ---------------------------------------------------------------------------------------------

TOPICS = {  # channel id -> (topic, type)
    1: ("/ftrm/tip/deflection", "geometry_msgs/msg/Vector3Stamped"),
    2: ("/clock", "rosgraph_msgs/msg/Clock"),
    3: ("/ftrm/joint_states", "sensor_msgs/msg/JointState"),
    4: ("/ftrm/status", "std_msgs/msg/String"),
    5: ("/ftrm/margins", "std_msgs/msg/Float64MultiArray"),
}


def expected_order(batches: list[MessageBatch]) -> list[tuple]:
    """``(topic, log_time, publish_time, sequence, data)`` in the documented order: log time,
    then channel id, then the batch's position among its channel's batches, then row."""
    keyed = []
    position_in_channel: dict[int, int] = defaultdict(int)
    for batch in batches:
        position = position_in_channel[batch.channel_id]
        position_in_channel[batch.channel_id] += 1
        for row in range(len(batch)):
            data = bytes(batch.data[row])
            keyed.append(((int(batch.log_time[row]), batch.channel_id, position, row),
                          (TOPICS[batch.channel_id][0], int(batch.log_time[row]), int(batch.publish_time[row]),
                           int(batch.sequence[row]), data)))
    return [value for _, value in sorted(keyed, key=lambda kv: kv[0])]


def write_file(path: Path, batch_groups: list[list[MessageBatch]], *, chunk_size: int = 4096,
               metadata: dict | None = None) -> dict:
    """A file of the topics above, one ``write_messages`` call per group; returns what the
    writer reported."""
    with open(path, "wb") as f:
        writer = BulkWriter(f, chunk_size=chunk_size)
        writer.start(profile="ros2", library="test_chunks")
        schema_ids = {}
        for channel_id, (topic, type_name) in TOPICS.items():
            if type_name not in schema_ids:
                schema_ids[type_name] = writer.add_schema(type_name, "ros2msg", message_definition(type_name).encode())
            assert writer.add_channel(topic, "cdr", schema_ids[type_name], {"k": topic}) == channel_id
        indexes = [writer.write_messages(group) for group in batch_groups]
        for name, value in (metadata or {}).items():
            writer.add_metadata(name, value)
        writer.finish()
        statistics = writer.statistics
    return {"indexes": indexes, "statistics": statistics}


def read_messages(path: Path, reader_class, log_time_order: bool) -> list[tuple]:
    with open(path, "rb") as f:
        reader = reader_class(f, validate_crcs=True)
        return [(channel.topic, m.log_time, m.publish_time, m.sequence, m.data)
                for _, channel, m in reader.iter_messages(log_time_order=log_time_order)]


def check_file(path: Path, expected: list[tuple], values: dict | None = None) -> dict:
    """All the checks of the module docstring; ``values`` maps (topic, log_time, sequence) to a
    function that checks the mcap_ros2-decoded message."""
    found = validate_mcap(path.read_bytes())
    file_order = [m for _, messages in found["chunks"] for _, m in messages]
    assert len(file_order) == len(expected)
    for reader_class in (SeekingReader, NonSeekingReader):
        assert read_messages(path, reader_class, log_time_order=False) == expected, reader_class.__name__
    assert read_messages(path, SeekingReader, log_time_order=True) == expected  # file order is log-time order
    times = [t for _, t, *_ in expected]
    assert times == sorted(times)
    # mcap_ros2 decodes every message
    factory = DecoderFactory()
    decoders = {}
    with open(path, "rb") as f:
        reader = SeekingReader(f)
        summary = reader.get_summary()
        for _, channel, message in reader.iter_messages(log_time_order=False):
            decode = decoders.setdefault(channel.id, factory.decoder_for("cdr", summary.schemas[channel.schema_id]))
            decoded = decode(message.data)
            if values is not None:
                values[(channel.topic, message.log_time, message.sequence)](decoded)
    return found


def check_with_rosbags(path: Path, expected: list[tuple]) -> None:
    pytest.importorskip("rosbags")
    from rosbags.rosbag2 import Reader
    counts = defaultdict(int)
    for topic, *_ in expected:
        counts[topic] += 1
    with Reader(path) as reader:
        assert {c.topic: c.msgcount for c in reader.connections if c.msgcount} == dict(counts)
        got = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    # rosbags yields in log-time order, equal times in file order within a chunk
    assert got == [(topic, t, data) for topic, t, _, _, data in expected]


def mixed_batches(n: int = 300, seed: int = 3) -> tuple[list[MessageBatch], dict]:
    """Rows of three fixed-layout types and bytes of two variable-size types, with equal log
    times across channels, a rarer stream off the tick grid, and per-message publish times."""
    rng = np.random.default_rng(seed)
    stamps = START_NS + np.arange(n, dtype=np.int64) * TICK_NS
    xyz = rng.standard_normal((n, 3))
    joints = rng.standard_normal((n, 3))
    publish = 1_700_000_000 * NS + np.arange(n, dtype=np.int64) * 997
    seq = np.arange(1, n + 1)
    rare_t = np.sort(rng.choice(np.arange(START_NS, START_NS + n * TICK_NS, 37_000), n // 10, replace=False))
    rare_t[::3] = START_NS + (rare_t[::3] - START_NS) // TICK_NS * TICK_NS        # some on the ticks
    texts = ["x" * int(k) for k in rng.integers(0, 40, rare_t.shape[0])]
    margin_values = [rng.standard_normal(int(k)).tolist() for k in rng.integers(0, 6, rare_t.shape[0])]
    half = n // 2
    batches = [
        # a channel's rows split over two batches, the later listed first for another channel
        MessageBatch(3, cdr.joint_state(stamps[:half], ["stage"], joints[:half, :1], joints[:half, 1:2],
                                        joints[:half, 2:]), stamps[:half], publish[:half], seq[:half]),
        MessageBatch(1, cdr.vector3_stamped(stamps, *xyz.T, "stage"), stamps, publish, seq),
        MessageBatch(4, [serialize_message(String(data=t)) for t in texts], rare_t, rare_t + 7,
                     np.arange(1, rare_t.shape[0] + 1)),
        MessageBatch(2, cdr.clock(stamps), stamps, publish, seq),
        MessageBatch(3, cdr.joint_state(stamps[half:], ["stage"], joints[half:, :1], joints[half:, 1:2],
                                        joints[half:, 2:]), stamps[half:], publish[half:], seq[half:]),
        MessageBatch(5, [serialize_message(Float64MultiArray(data=v)) for v in margin_values], rare_t, 0, 42),
    ]
    values = {}
    for i in range(n):
        t, s = int(stamps[i]), int(seq[i])
        sec, nanosec = divmod(t, NS)
        values[(TOPICS[1][0], t, s)] = lambda m, i=i, sec=sec, nanosec=nanosec: (
            _assert((m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (sec, nanosec, "stage")),
            _assert([m.vector.x, m.vector.y, m.vector.z] == xyz[i].tolist()))
        values[(TOPICS[2][0], t, s)] = lambda m, sec=sec, nanosec=nanosec: _assert(
            (m.clock.sec, m.clock.nanosec) == (sec, nanosec))
        values[(TOPICS[3][0], t, s)] = lambda m, i=i: _assert(
            (list(m.name), m.position[0], m.velocity[0], m.effort[0]) == (["stage"], *joints[i].tolist()))
    for k, t in enumerate(rare_t.tolist()):
        values[(TOPICS[4][0], t, k + 1)] = lambda m, k=k: _assert(m.data == texts[k])
        values[(TOPICS[5][0], t, 42)] = None  # several share (t, 42): checked below by bytes
    return batches, values


def _assert(condition: bool) -> None:
    assert condition


class _Values(dict):
    """Value checks; a missing or ``None`` check decodes without comparing."""

    def __getitem__(self, key):
        check = self.get(key)
        return check if check is not None else (lambda m: None)


# ---------------------------------------------------------------------------------------------
# Files: contents, order, chunking
# ---------------------------------------------------------------------------------------------

def test_mixed_rows_and_bytes_read_back_by_every_reader(tmp_path):
    batches, values = mixed_batches()
    path = tmp_path / "mixed.mcap"
    info = write_file(path, [batches], chunk_size=4096, metadata={"ftrm": {"a": "1"}})
    expected = expected_order(batches)
    found = check_file(path, expected, _Values(values))
    assert len(found["chunks"]) == len(info["indexes"][0]) > 5
    assert found["metadata"] == {"ftrm": {"a": "1"}}
    assert found["statistics"] == info["statistics"]
    assert {c.topic: c.metadata for c in found["channels"].values()} == {t: {"k": t} for t, _ in TOPICS.values()}
    assert [s.name for s in found["schemas"].values()] == list(dict.fromkeys(t for _, t in TOPICS.values()))
    check_with_rosbags(path, expected)


def test_same_messages_as_mcaps_own_writer(tmp_path):
    """mcap.writer.Writer, given the messages one by one in the expected order, writes files that
    the readers see identically (the oracle for order and contents)."""
    batches, _ = mixed_batches(n=120, seed=5)
    bulk, reference = tmp_path / "bulk.mcap", tmp_path / "reference.mcap"
    write_file(bulk, [batches], chunk_size=2048)
    expected = expected_order(batches)
    ids = {topic: channel_id for channel_id, (topic, _) in TOPICS.items()}
    with open(reference, "wb") as f:
        writer = Writer(f, chunk_size=2048, compression=CompressionType.ZSTD, enable_data_crcs=True)
        writer.start(profile="ros2")
        for channel_id, (topic, type_name) in TOPICS.items():
            schema = writer.register_schema(type_name, "ros2msg", message_definition(type_name).encode())
            assert writer.register_channel(topic, "cdr", schema, {"k": topic}) == channel_id
        for topic, log_time, publish_time, sequence, data in expected:
            writer.add_message(ids[topic], log_time, data, publish_time, sequence)
        writer.finish()
    for reader_class in (SeekingReader, NonSeekingReader):
        assert read_messages(bulk, reader_class, False) == read_messages(reference, reader_class, False) == expected


def test_equal_log_times_order_by_channel_then_batch_then_row(tmp_path):
    t = START_NS
    a = [serialize_message(String(data=f"a{i}")) for i in range(3)]
    batches = [
        MessageBatch(4, [a[0], a[1]], [t, t], 0, [1, 2]),               # channel 4, first batch
        MessageBatch(2, cdr.clock([t, t]), [t, t], 0, [1, 2]),          # channel 2
        MessageBatch(4, [a[2]], [t], 0, [3]),                           # channel 4, second batch
        MessageBatch(1, cdr.vector3_stamped([t], 1.0, 2.0, 3.0, "s"), t, 0, 9),
    ]
    path = tmp_path / "ties.mcap"
    write_file(path, [batches])
    expected = expected_order(batches)
    assert [(topic, seq) for topic, _, _, seq, _ in expected] == [
        ("/ftrm/tip/deflection", 9), ("/clock", 1), ("/clock", 2),
        ("/ftrm/status", 1), ("/ftrm/status", 2), ("/ftrm/status", 3)]
    check_file(path, expected)
    # the same messages split differently into batches give the same bytes
    other = tmp_path / "ties_split.mcap"
    write_file(other, [[MessageBatch(1, cdr.vector3_stamped([t], 1.0, 2.0, 3.0, "s"), t, 0, 9),
                        MessageBatch(4, a, [t, t, t], 0, [1, 2, 3]),
                        MessageBatch(2, cdr.clock([t]), t, 0, 1),
                        MessageBatch(2, cdr.clock([t]), t, 0, 2)]])
    assert other.read_bytes() == path.read_bytes()


def test_a_batch_not_sorted_by_log_time_is_sorted(tmp_path):
    stamps = START_NS + np.array([5, 3, 9, 1, 3], dtype=np.int64) * TICK_NS
    batches = [MessageBatch(2, cdr.clock(stamps), stamps, 0, np.arange(1, 6))]
    path = tmp_path / "unsorted.mcap"
    write_file(path, [batches])
    expected = expected_order(batches)
    assert [seq for *_, seq, _ in expected] == [4, 2, 5, 1, 3]
    check_file(path, expected)


def test_one_message(tmp_path):
    batches = [MessageBatch(2, cdr.clock([START_NS]), [START_NS], [START_NS + 1], [1])]
    path = tmp_path / "one.mcap"
    write_file(path, [batches])
    found = check_file(path, expected_order(batches))
    assert len(found["chunks"]) == 1 and found["statistics"].message_count == 1
    check_with_rosbags(path, expected_order(batches))


def test_empty_batches_and_an_empty_file(tmp_path):
    empty = [MessageBatch(2, cdr.clock(np.array([], dtype=np.int64)), np.array([], dtype=np.int64), 0, 0),
             MessageBatch(4, [], np.array([], dtype=np.int64), 0, 0)]
    path = tmp_path / "empty.mcap"
    write_file(path, [empty, []])
    found = check_file(path, [])
    assert found["chunks"] == [] and found["statistics"].message_count == 0
    # empty batches among others change nothing
    full = [MessageBatch(2, cdr.clock([START_NS, START_NS + 1]), [START_NS, START_NS + 1], 0, [1, 2])]
    with_empty, without = tmp_path / "with_empty.mcap", tmp_path / "without.mcap"
    write_file(with_empty, [[empty[0], *full, empty[1]]])
    write_file(without, [full])
    assert with_empty.read_bytes() == without.read_bytes()
    assert encode_chunks(empty).chunks == []


def test_chunk_boundaries_inside_a_batch(tmp_path):
    n = 400
    stamps = START_NS + np.arange(n, dtype=np.int64) * TICK_NS
    rows = cdr.vector3_stamped(stamps, 0.5, 1.5, 2.5, "stage")
    record = chunks.MESSAGE_RECORD_OVERHEAD + rows.shape[1]
    chunk_size = 25 * record + 3          # a chunk ends after its 26th message
    batches = [MessageBatch(1, rows, stamps, 0, np.arange(1, n + 1))]
    path = tmp_path / "boundaries.mcap"
    write_file(path, [batches], chunk_size=chunk_size)
    found = check_file(path, expected_order(batches))
    sizes = [len(messages) for _, messages in found["chunks"]]
    assert sizes == [26] * (n // 26) + ([n % 26] if n % 26 else [])
    # like mcap's Writer: a chunk ends after the message that makes it exceed chunk_size
    assert all(ci.uncompressed_size > chunk_size for ci, _ in found["chunks"][:-1])
    check_with_rosbags(path, expected_order(batches))


def test_several_write_calls_and_full_chunks_only():
    """Encoding in steps with ``full_chunks_only``, the rest carried into the next step, gives
    the same chunks as encoding everything at once, when the steps come in log-time order."""
    n, block = 300, 50
    stamps = START_NS + np.arange(n, dtype=np.int64) * TICK_NS
    texts = [serialize_message(String(data="s" * (i % 7))) for i in range(n)]
    parts = []
    for a in range(0, n, block):
        parts.append(MessageBatch(2, cdr.clock(stamps[a:a + block]), stamps[a:a + block], 0, np.arange(a, a + block) + 1))
        parts.append(MessageBatch(4, texts[a:a + block], stamps[a:a + block], 3, np.arange(a, a + block) + 1))
    whole = encode_chunks(parts, chunk_size=1000)
    assert len(whole.chunks) > 10
    rest, stepped, carried = [], [], 0
    for k in range(0, len(parts), 2):
        encoded = encode_chunks([*rest, *parts[k:k + 2]], chunk_size=1000, full_chunks_only=True)
        assert all(c.uncompressed_size > 1000 for c in encoded.chunks)
        stepped += encoded.chunks
        rest = encoded.rest
        carried += sum(len(b) for b in rest)
    stepped += encode_chunks(rest, chunk_size=1000).chunks
    assert carried > 0                                   # the rest was used
    assert [c.data for c in stepped] == [c.data for c in whole.chunks]
    assert np.array_equal(np.concatenate([encode_chunks(parts, chunk_size=1000).log_times]), np.repeat(stamps, 2))


def test_times_and_sequences_at_the_limits(tmp_path):
    big = 2**64 - 1
    batches = [MessageBatch(4, [b"\x00\x01\x00\x00\x01\x00\x00\x00\x00", b""], np.array([big - 1, big], dtype=np.uint64),
                            np.array([0, big], dtype=np.uint64), np.array([0, 2**32 - 1]))]
    path = tmp_path / "limits.mcap"
    write_file(path, [batches])
    found = validate_mcap(path.read_bytes())
    assert [(m.log_time, m.publish_time, m.sequence) for _, m in found["chunks"][0][1]] == \
        [(big - 1, 0, 0), (big, big, 2**32 - 1)]


def test_bad_inputs_are_rejected():
    rows = np.zeros((3, 8), dtype=np.uint8)
    with pytest.raises(TypeError, match="uint8"):
        MessageBatch(1, rows.astype(np.float64), [1, 2, 3], 0, 0)
    with pytest.raises(ValueError, match="C-contiguous"):
        MessageBatch(1, np.zeros((3, 16), dtype=np.uint8)[:, ::2], [1, 2, 3], 0, 0)
    with pytest.raises(ValueError, match="log_time has shape"):
        MessageBatch(1, rows, [1, 2], 0, 0)
    with pytest.raises(ValueError, match=">= 0"):
        MessageBatch(1, rows, [1, -2, 3], 0, 0)
    with pytest.raises(TypeError, match="integer nanoseconds"):
        MessageBatch(1, rows, [1.0, 2.0, 3.0], 0, 0)
    with pytest.raises(ValueError, match="sequence"):
        MessageBatch(1, rows, [1, 2, 3], 0, 2**32)
    with pytest.raises(TypeError, match="not one bytes"):
        MessageBatch(1, b"abc", [1, 2, 3], 0, 0)
    with pytest.raises(ValueError, match="channel_id"):
        MessageBatch(70_000, rows, [1, 2, 3], 0, 0)
    writer = BulkWriter(io.BytesIO())
    with pytest.raises(RuntimeError, match="start"):
        writer.add_channel("/a", "cdr", 0)
    writer.start(profile="ros2")
    with pytest.raises(ValueError, match="unknown channel"):
        writer.write_messages([MessageBatch(1, rows, [1, 2, 3], 0, 0)])
    with pytest.raises(ValueError, match="unknown schema"):
        writer.add_channel("/a", "cdr", 5)


def test_a_failed_write_leaves_the_writer_unchanged():
    class Failing(io.BytesIO):
        fail = False

        def write(self, data):
            if self.fail:
                raise OSError(28, "No space left on device")
            return super().write(data)

    stream = Failing()
    writer = BulkWriter(stream, chunk_size=100)
    writer.start(profile="ros2")
    channel = writer.add_channel("/clock", "cdr", 0)
    before = (writer.position, writer.statistics, writer.chunk_indexes)
    stream.fail = True
    with pytest.raises(OSError):
        writer.write_messages([MessageBatch(channel, cdr.clock([1, 2, 3]), [1, 2, 3], 0, 0)])
    assert (writer.position, writer.statistics, writer.chunk_indexes) == before


# ---------------------------------------------------------------------------------------------
# The checks can fail
# ---------------------------------------------------------------------------------------------

def test_the_checks_catch_a_wrong_message_index_offset(tmp_path, monkeypatch):
    batches, _ = mixed_batches(n=60)
    good = tmp_path / "good.mcap"
    write_file(good, [batches])
    validate_mcap(good.read_bytes())
    original = chunks._message_indexes

    def off_by_one(channels, log_times, offsets):
        return original(channels, log_times, offsets + 1)

    monkeypatch.setattr(chunks, "_message_indexes", off_by_one)
    bad = tmp_path / "bad.mcap"
    write_file(bad, [batches])
    # the mcap readers ignore message indexes, so they read this file as if it were fine ...
    assert read_messages(bad, SeekingReader, False) == read_messages(good, SeekingReader, False)
    # ... the structural check does not
    with pytest.raises(AssertionError, match="is not a Message record"):
        validate_mcap(bad.read_bytes())


def test_the_checks_catch_a_wrong_message_index_time(tmp_path, monkeypatch):
    batches, _ = mixed_batches(n=60)
    original = chunks._message_indexes
    monkeypatch.setattr(chunks, "_message_indexes",
                        lambda channels, log_times, offsets: original(channels, log_times[::-1].copy(), offsets))
    bad = tmp_path / "bad_time.mcap"
    write_file(bad, [batches])
    with pytest.raises(AssertionError):
        validate_mcap(bad.read_bytes())


def test_the_checks_catch_a_damaged_chunk_and_a_wrong_order(tmp_path):
    batches, _ = mixed_batches(n=60)
    path = tmp_path / "damaged.mcap"
    write_file(path, [batches])
    found = validate_mcap(path.read_bytes())
    data = bytearray(path.read_bytes())
    chunk_index = found["chunks"][0][0]
    data[chunk_index.chunk_start_offset + chunk_index.chunk_length // 2] ^= 0xFF   # inside the zstd frame
    path.write_bytes(bytes(data))
    with pytest.raises((CRCValidationError, zstandard.ZstdError)):
        read_messages(path, NonSeekingReader, False)
    with pytest.raises((AssertionError, zstandard.ZstdError)):
        validate_mcap(bytes(data))
    # and a file whose messages are not in the expected order fails check_file
    ordered = tmp_path / "ordered.mcap"
    write_file(ordered, [batches])
    expected = expected_order(batches)
    with pytest.raises(AssertionError):
        check_file(ordered, expected[::-1])


def test_the_checks_catch_a_wrong_summary_crc(tmp_path):
    path = tmp_path / "summary.mcap"
    write_file(path, [[MessageBatch(2, cdr.clock([START_NS]), [START_NS], 0, 1)]])
    data = bytearray(path.read_bytes())
    data[-8 - 4] ^= 0x01      # the footer's summary CRC
    with pytest.raises(AssertionError, match="summary CRC"):
        validate_mcap(bytes(data))


def test_pause_is_called_between_pieces_and_changes_nothing():
    batches, _ = mixed_batches(n=200, seed=11)
    calls = []
    paused = encode_chunks(batches, chunk_size=3000, pause=lambda: calls.append(1))
    plain = encode_chunks(batches, chunk_size=3000)
    assert len(calls) == len(batches) + len(plain.chunks)
    assert [c.data for c in paused.chunks] == [c.data for c in plain.chunks]


@pytest.mark.parametrize("spacing", ["regular", "periodic mix", "random"])
def test_place_puts_each_record_at_its_offset_and_nothing_else(spacing):
    """``_place`` (one row copy per record through overlapping windows of the output) against a
    plain loop: every record at its offset, every other byte untouched."""
    from ftrm_ros.bag.chunks import _place
    rng = np.random.default_rng(7)
    n, r = 500, 37
    gaps = {"regular": np.full(n, 3 * r),
            "periodic mix": np.where(np.arange(n) % 10 == 0, 2 * r + 11, 2 * r),  # a slower channel every 10th
            "random": r + rng.integers(0, 50, n)}[spacing]
    offsets = np.concatenate(([5], 5 + np.cumsum(gaps)[:-1])).astype(np.int64)
    out = np.full(int(offsets[-1]) + r + 9, 0xA5, dtype=np.uint8)
    records = rng.integers(0, 256, (n, r), dtype=np.uint8)
    expected = out.copy()
    for offset, record in zip(offsets.tolist(), records):
        expected[offset:offset + r] = record
    assert _place(out, records, offsets) == 1
    np.testing.assert_array_equal(out, expected)
    assert _place(out, records[:0], offsets[:0]) == 0
