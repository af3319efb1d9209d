"""Write MCAP files from batches of ready-made message payloads, vectorised with numpy.

``mcap.writer.Writer.add_message`` costs a few microseconds of Python per message (a ``Message``
record object, a ``RecordBuilder`` and an index entry each). This module writes the same files
from *batches*: per channel, the CDR payloads of N messages as an ``(N, size)`` ``uint8`` array
(what :mod:`ftrm_ros.bag.cdr` makes) or as N ``bytes`` (any other message), with their log
times, publish times and sequence numbers as arrays. The Message records of all batches are built
with numpy, merged into log-time order, cut into chunks, zstd-compressed and indexed in a few
numpy calls per batch and per chunk, whatever N is.

Pieces:

- :class:`MessageBatch` -- one channel's messages: ``channel_id``, ``data`` (rows or a list of
  bytes), ``log_time``, ``publish_time``, ``sequence`` (``(N,)`` arrays, scalars broadcast);
- :func:`encode_chunks` -- batches in, :class:`EncodedChunk` s out (no I/O): the messages of all
  batches in log-time order, **stable**: messages with equal log times are ordered by channel id,
  then by the position of their batch in the list (among batches of that channel), then by their
  row in the batch -- so the same messages always give the same bytes however they were split
  into batches, as long as each channel's messages come in the same order; each chunk is one
  zstd-compressed Chunk record (uncompressed CRC set) followed by one MessageIndex record per
  channel in it (ascending channel id), as ``bytes`` ready to append to a file, plus what its
  ChunkIndex needs;
- :class:`BulkWriter` -- a whole file on a binary stream: magic and Header, Schema, Channel,
  chunks (:meth:`BulkWriter.write_messages` or, for callers that pace their own I/O,
  :meth:`BulkWriter.encode` + :meth:`BulkWriter.write_chunk`), Metadata, and at
  :meth:`BulkWriter.finish` DataEnd (with the data-section CRC), the summary section (schemas,
  channels, statistics, chunk indexes, metadata indexes, summary offsets) and the Footer (with
  the summary CRC) and closing magic.

Every record except Message and MessageIndex is made by ``mcap.records``' own classes through
``mcap.data_stream.RecordBuilder``; opcodes come from ``mcap.opcode.Opcode`` and the magic from
``mcap.writer.MCAP0_MAGIC``. Message and MessageIndex records are laid out here with numpy (the
MCAP specification's layouts, little-endian: Message = opcode ``u8``, record length ``u64``,
``channel_id u16``, ``sequence u32``, ``log_time u64``, ``publish_time u64``, data;
MessageIndex = opcode, length, ``channel_id u16``, ``u32`` byte length of the entries, entries
of ``(log_time u64, offset u64)``, the offset of each Message record from the start of the
chunk's uncompressed records); the tests read them back with ``mcap.reader`` (both readers,
CRCs validated), ``mcap_ros2`` and ``rosbags``.

Chunks end like mcap's ``Writer`` ends them: after the message that makes the chunk's
uncompressed records exceed ``chunk_size``. Compression is zstd at level 3 (``zstandard``'s
default, which ``mcap.writer`` uses).

Each :class:`BulkWriter` method hands the stream exactly one ``write`` call (looping only on a
short count), and updates its own state only after that call returned: a caller that cuts the
file back after a failed call (as :class:`ftrm_ros.bag.writer.McapRecorder` does) can keep going
with a consistent writer, or stop with a file that ends at a record boundary.
"""
from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC
from numpy.lib.stride_tricks import as_strided

__all__ = [
    "COMPRESSION",
    "DEFAULT_CHUNK_SIZE",
    "MESSAGE_RECORD_OVERHEAD",
    "ZSTD_LEVEL",
    "BulkWriter",
    "EncodedChunk",
    "EncodedMessages",
    "MessageBatch",
    "encode_chunks",
]

#: A chunk is ended after the message that makes its uncompressed records exceed this [bytes].
DEFAULT_CHUNK_SIZE = 1024 * 1024
#: zstandard's default level, which ``mcap.writer.Writer`` uses (``zstandard.compress``).
ZSTD_LEVEL = 3
#: The Chunk ``compression`` field.
COMPRESSION = "zstd"
#: Bytes of a Message record besides its data: opcode (1), record length (8), channel_id (2),
#: sequence (4), log_time (8), publish_time (8).
MESSAGE_RECORD_OVERHEAD = 31
_UINT32_MAX = 2**32 - 1
_UINT16_MAX = 2**16 - 1
_HEADER_FIELDS = ["opcode", "length", "channel_id", "sequence", "log_time", "publish_time"]
_HEADER_FORMATS = ["u1", "<u8", "<u2", "<u4", "<u8", "<u8"]
_HEADER_OFFSETS = [0, 1, 9, 11, 15, 23]


# --------------------------------------------------------------------------------------------
# Input
# --------------------------------------------------------------------------------------------

def _times(values: Any, n: int, what: str) -> np.ndarray:
    """``values`` as ``(n,)`` uint64 nanoseconds (a scalar is broadcast); ValueError/TypeError
    name ``what``."""
    array = np.asarray(values)
    if array.dtype.kind not in "iu":
        raise TypeError(f"{what} must be integer nanoseconds, got dtype {array.dtype}")
    if array.dtype.kind == "i" and array.size and int(array.min()) < 0:
        raise ValueError(f"{what} must be >= 0 (MCAP times are uint64), got {int(array.min())}")
    try:
        return np.broadcast_to(array.astype(np.uint64, copy=False), (n,))
    except ValueError:
        raise ValueError(f"{what} has shape {array.shape}, expected ({n},) or a scalar") from None


class MessageBatch:
    """Messages of one channel: ``data`` and per-message ``log_time``, ``publish_time``,
    ``sequence``.

    :param channel_id: the Channel record's id (``u16``).
    :param data: ``(N, size)`` ``uint8`` C-contiguous array, row i the payload of message i; or a
        sequence of N ``bytes`` (or ``bytearray``), for messages of varying size. Referenced, not
        copied: do not modify it until the batch is written.
    :param log_time: ``(N,)`` integer nanoseconds (>= 0), or one value for all.
    :param publish_time: likewise.
    :param sequence: ``(N,)`` integers in ``[0, 2**32)``, or one value for all.

    ``len(batch)`` is N. The order of the messages within the batch is kept for equal log times
    (see :func:`encode_chunks`); it need not be sorted by log time.
    """

    __slots__ = ("channel_id", "data", "log_time", "publish_time", "sequence", "_lengths")

    def __init__(self, channel_id: int, data: np.ndarray | Sequence[bytes], log_time: Any,
                 publish_time: Any, sequence: Any):
        channel_id = int(channel_id)
        if not 0 <= channel_id <= _UINT16_MAX:
            raise ValueError(f"channel_id must be in [0, 65535], got {channel_id}")
        if isinstance(data, np.ndarray):
            if data.dtype != np.uint8 or data.ndim != 2:
                raise TypeError(f"channel {channel_id}: rows must be an (N, size) uint8 array, "
                                f"got {data.dtype} of shape {data.shape}")
            if not data.flags.c_contiguous:
                raise ValueError(f"channel {channel_id}: rows must be C-contiguous")
            n = data.shape[0]
            lengths = None
        elif isinstance(data, (bytes, bytearray, memoryview, str)):
            raise TypeError(f"channel {channel_id}: data must be rows or a sequence of bytes, "
                            f"not one {type(data).__name__}")
        else:
            data = list(data)
            n = len(data)
            lengths = np.fromiter(map(len, data), dtype=np.int64, count=n)
        self.channel_id = channel_id
        self.data = data
        self._lengths = lengths
        self.log_time = _times(log_time, n, f"channel {channel_id}: log_time")
        self.publish_time = _times(publish_time, n, f"channel {channel_id}: publish_time")
        seq = np.asarray(sequence)
        if seq.dtype.kind not in "iu":
            raise TypeError(f"channel {channel_id}: sequence must be integers, got dtype {seq.dtype}")
        if seq.size and (int(seq.min()) < 0 or int(seq.max()) > _UINT32_MAX):
            raise ValueError(f"channel {channel_id}: sequence must be in [0, 2**32)")
        try:
            self.sequence = np.broadcast_to(seq.astype(np.uint32, copy=False), (n,))
        except ValueError:
            raise ValueError(f"channel {channel_id}: sequence has shape {seq.shape}, "
                             f"expected ({n},) or a scalar") from None

    def __len__(self) -> int:
        return int(self.log_time.shape[0])

    def __repr__(self) -> str:
        kind = f"rows {self.data.shape[1]} B" if self._lengths is None else "bytes"
        return f"<MessageBatch channel {self.channel_id}: {len(self)} messages, {kind}>"

    @property
    def is_rows(self) -> bool:
        return self._lengths is None

    def record_sizes(self) -> np.ndarray:
        """Size of each message's Message record [bytes], ``(N,)`` int64."""
        if self._lengths is None:
            return np.full(len(self), MESSAGE_RECORD_OVERHEAD + self.data.shape[1], dtype=np.int64)
        return self._lengths + MESSAGE_RECORD_OVERHEAD

    def record_bytes(self) -> int:
        """Total size of the batch's Message records [bytes]."""
        if self._lengths is None:
            return len(self) * (MESSAGE_RECORD_OVERHEAD + self.data.shape[1])
        return int(self._lengths.sum()) + len(self) * MESSAGE_RECORD_OVERHEAD

    @classmethod
    def trusted(cls, channel_id: int, data: np.ndarray | list[bytes], log_time: np.ndarray,
                publish_time: np.ndarray, sequence: np.ndarray) -> MessageBatch:
        """A batch from inputs already checked and converted (``(N,)`` ``uint64`` times,
        ``uint32`` sequence, rows as above or a ``list`` of bytes): no validation, no copies --
        for callers that validated at the source (:class:`ftrm_ros.bag.writer.McapRecorder`)."""
        batch = cls.__new__(cls)
        batch.channel_id = channel_id
        batch.data = data
        batch._lengths = None if isinstance(data, np.ndarray) else np.fromiter(
            map(len, data), dtype=np.int64, count=len(data))
        batch.log_time = log_time
        batch.publish_time = publish_time
        batch.sequence = sequence
        return batch

    def take(self, index: np.ndarray) -> MessageBatch:
        """The messages at ``index`` (ascending positions), as a new batch."""
        data = self.data[index] if self._lengths is None else [self.data[i] for i in index.tolist()]
        return MessageBatch.trusted(self.channel_id, data, self.log_time[index], self.publish_time[index],
                                    self.sequence[index])


# --------------------------------------------------------------------------------------------
# Building Message records
# --------------------------------------------------------------------------------------------

@lru_cache(maxsize=512)
def _record_dtype(data_size: int) -> np.dtype:
    """A Message record with ``data_size`` bytes of data as a packed structured dtype."""
    return np.dtype({"names": [*_HEADER_FIELDS, "data"],
                     "formats": [*_HEADER_FORMATS, ("u1", (data_size,))],
                     "offsets": [*_HEADER_OFFSETS, MESSAGE_RECORD_OVERHEAD],
                     "itemsize": MESSAGE_RECORD_OVERHEAD + data_size})


_HEADER_DTYPE = np.dtype({"names": _HEADER_FIELDS, "formats": _HEADER_FORMATS,
                          "offsets": _HEADER_OFFSETS, "itemsize": MESSAGE_RECORD_OVERHEAD})


def _fill_header(records: np.ndarray, channel_id: int, lengths: np.ndarray | int,
                 batch: MessageBatch, index: np.ndarray | None) -> None:
    records["opcode"] = Opcode.MESSAGE
    records["length"] = lengths
    records["channel_id"] = channel_id
    pick = (lambda a: a) if index is None else (lambda a: a[index])
    records["sequence"] = pick(batch.sequence)
    records["log_time"] = pick(batch.log_time)
    records["publish_time"] = pick(batch.publish_time)


def _place(out: np.ndarray, records: np.ndarray, offsets: np.ndarray) -> int:
    """Copy ``records`` (n, r) uint8 into ``out`` at the byte ``offsets`` (ascending, the
    records not overlapping): one fancy-indexed row assignment into a view of ``out`` whose row k
    is the r bytes from byte k, i.e. one r-byte copy per record whatever the spacing (a periodic
    mix of channels is irregular wherever a slower channel's record sits between two of this
    one's). Returns the number of copies (1, or 0 for no records)."""
    n, r = records.shape
    if n == 0:
        return 0
    windows = as_strided(out, shape=(out.shape[0] - r + 1, r), strides=(out.strides[0], out.strides[0]))
    windows[offsets] = records
    return 1


def _place_batch(out: np.ndarray, batch: MessageBatch, offsets: np.ndarray,
                 index: np.ndarray | None) -> int:
    """Write the Message records of ``batch`` (or of its messages at ``index``) to ``out`` at
    ``offsets`` (ascending). Returns the number of copies made."""
    channel_id = batch.channel_id
    if batch.is_rows:
        rows = batch.data if index is None else batch.data[index]
        n, size = rows.shape
        records = np.empty(n, dtype=_record_dtype(size))
        _fill_header(records, channel_id, 22 + size, batch, index)
        records["data"] = rows
        return _place(out, records.view(np.uint8).reshape(n, MESSAGE_RECORD_OVERHEAD + size), offsets)
    data = batch.data if index is None else [batch.data[i] for i in index.tolist()]
    lengths = batch._lengths if index is None else batch._lengths[index]
    n = len(data)
    if n and int(lengths.min()) == int(lengths.max()):   # all one size: lay them out as rows
        size = int(lengths[0])
        rows = np.frombuffer(b"".join(data), dtype=np.uint8).reshape(n, size)
        records = np.empty(n, dtype=_record_dtype(size))
        _fill_header(records, channel_id, 22 + size, batch, index)
        records["data"] = rows
        return _place(out, records.view(np.uint8).reshape(n, MESSAGE_RECORD_OVERHEAD + size), offsets)
    headers = np.empty(n, dtype=_HEADER_DTYPE)
    _fill_header(headers, channel_id, lengths + 22, batch, index)
    copies = _place(out, headers.view(np.uint8).reshape(n, MESSAGE_RECORD_OVERHEAD), offsets)
    payload = np.frombuffer(b"".join(data), dtype=np.uint8)
    if payload.size:
        source_start = np.cumsum(lengths) - lengths
        target = np.repeat(offsets + MESSAGE_RECORD_OVERHEAD - source_start, lengths)
        target += np.arange(payload.size, dtype=np.int64)
        out[target] = payload
        copies += 1
    return copies


# --------------------------------------------------------------------------------------------
# Chunks
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class EncodedChunk:
    """One chunk, ready to append to a file: ``data`` is the Chunk record followed by its
    MessageIndex records. ``message_index_offsets`` are relative to the start of ``data``;
    :meth:`chunk_index` makes the ChunkIndex once the chunk's position in the file is known."""

    data: bytes = field(repr=False)
    chunk_length: int
    message_index_offsets: dict[int, int]
    message_index_length: int
    message_start_time: int
    message_end_time: int
    compressed_size: int
    uncompressed_size: int
    message_count: int
    channel_counts: dict[int, int]

    def chunk_index(self, chunk_start_offset: int) -> ChunkIndex:
        return ChunkIndex(
            message_start_time=self.message_start_time, message_end_time=self.message_end_time,
            chunk_start_offset=chunk_start_offset, chunk_length=self.chunk_length,
            message_index_offsets={cid: chunk_start_offset + rel
                                   for cid, rel in self.message_index_offsets.items()},
            message_index_length=self.message_index_length, compression=COMPRESSION,
            compressed_size=self.compressed_size, uncompressed_size=self.uncompressed_size)


@dataclass
class EncodedMessages:
    """What :func:`encode_chunks` made: ``chunks`` in file order, ``log_times`` of the messages
    in them in file (= log-time) order, ``rest``: the messages not put in a chunk (only with
    ``full_chunks_only``; the batches they came from, in the same order, subsets in their own
    order), and ``copies``, the number of array copies made (one per batch's fixed-size records,
    two for a batch of messages of several sizes)."""

    chunks: list[EncodedChunk]
    log_times: np.ndarray
    rest: list[MessageBatch]
    copies: int

    @property
    def message_count(self) -> int:
        return int(self.log_times.shape[0])


def _message_indexes(channels: np.ndarray, log_times: np.ndarray,
                     offsets: np.ndarray) -> tuple[bytes, dict[int, int], dict[int, int]]:
    """MessageIndex records of one chunk (ascending channel id), their offsets relative to the
    first one, and the message count per channel."""
    by_channel = np.argsort(channels, kind="stable")
    ids, first, counts = np.unique(channels[by_channel], return_index=True, return_counts=True)
    entries = np.empty((channels.shape[0], 2), dtype="<u8")
    entries[:, 0] = log_times[by_channel]
    entries[:, 1] = offsets[by_channel]
    pieces, relative, position = [], {}, 0
    for cid, lo, count in zip(ids.tolist(), first.tolist(), counts.tolist()):
        body = entries[lo:lo + count].tobytes()
        # opcode u8, record length u64, channel_id u16, entries length u32, entries
        piece = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + len(body), cid, len(body)) + body
        relative[cid] = position
        position += len(piece)
        pieces.append(piece)
    return b"".join(pieces), relative, dict(zip(ids.tolist(), counts.tolist()))


@dataclass(frozen=True)
class _MergedOrder:
    """The log-time merge of batches concatenated by channel id (see :func:`_merge_order`).

    ``bounds[k]:bounds[k + 1]`` are batch k's rows in the concatenation; ``rank`` maps each
    concatenated row to its place in merged order; ``offset`` (n + 1 values) is the byte offset
    of each merged message's record in the uncompressed stream, ``offset[n]`` its total size;
    ``log_time`` [ns] and ``channel`` are per merged message.
    """

    n: int
    bounds: np.ndarray
    rank: np.ndarray
    offset: np.ndarray
    log_time: np.ndarray
    channel: np.ndarray


def _merge_order(by_channel: Sequence[MessageBatch]) -> _MergedOrder:
    """Merge the non-empty ``by_channel`` batches (sorted by channel id, stable) into log-time
    order, ties kept in concatenation order (channel id, batch position, row)."""
    counts = np.array([len(b) for b in by_channel], dtype=np.int64)
    bounds = np.concatenate(([0], np.cumsum(counts)))
    log_time = np.concatenate([b.log_time for b in by_channel])
    order = np.argsort(log_time, kind="stable")
    n = order.shape[0]
    sizes = np.concatenate([b.record_sizes() for b in by_channel])[order]
    offset = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(sizes, out=offset[1:])
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n, dtype=np.int64)
    sorted_log_time = log_time[order]
    sorted_channel = np.repeat(np.array([b.channel_id for b in by_channel], dtype=np.uint16),
                               counts)[order]
    return _MergedOrder(n, bounds, rank, offset, sorted_log_time, sorted_channel)


def _chunk_cuts(offset: np.ndarray, n: int, chunk_size: int, full_chunks_only: bool) -> list[int]:
    """Chunk boundaries in merged order, starting at 0: a chunk ends after the message whose
    record makes it exceed ``chunk_size`` bytes, or at message n (omitted, with
    ``full_chunks_only``, when the last chunk does not exceed ``chunk_size``)."""
    cuts = [0]
    while cuts[-1] < n:
        a = cuts[-1]
        b = int(np.searchsorted(offset, offset[a] + chunk_size, side="right"))
        if b > n:           # the rest does not exceed chunk_size
            if full_chunks_only:
                break
            b = n
        cuts.append(b)
    return cuts


def _place_records(out: np.ndarray, by_channel: Sequence[MessageBatch], merged: _MergedOrder,
                   written: int, pause: Callable[[], None] | None) -> tuple[int, dict[int, np.ndarray]]:
    """Write the Message records of the first ``written`` merged messages into ``out`` at their
    offsets; return the number of copies made and, by ``id(batch)``, the rows of each batch
    left for later (those at or after ``written``). ``pause`` is called after each batch."""
    copies = 0
    rest_index: dict[int, np.ndarray] = {}
    for k, batch in enumerate(by_channel):
        places = merged.rank[merged.bounds[k]:merged.bounds[k + 1]]
        index = None
        if written < merged.n:
            keep = places < written
            if not keep.all():
                rest_index[id(batch)] = np.flatnonzero(~keep)
                if not keep.any():
                    continue
                index = np.flatnonzero(keep)
                places = places[index]
        targets = merged.offset[places]
        if targets.shape[0] > 1 and bool((targets[1:] < targets[:-1]).any()):
            ascending = np.argsort(targets, kind="stable")   # a batch not sorted by log time
            targets = targets[ascending]
            index = ascending if index is None else index[ascending]
        copies += _place_batch(out, batch, targets, index)
        if pause is not None:
            pause()
    return copies, rest_index


def _compress_chunks(out: np.ndarray, cuts: list[int], merged: _MergedOrder,
                     compressor: zstandard.ZstdCompressor,
                     pause: Callable[[], None] | None) -> list[EncodedChunk]:
    """One :class:`EncodedChunk` (Chunk record + its MessageIndex records) per pair of
    consecutive ``cuts`` over the uncompressed records in ``out``; ``pause`` is called after
    each chunk."""
    offset, sorted_log_time, sorted_channel = merged.offset, merged.log_time, merged.channel
    memory = memoryview(out)
    chunks = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        begin, end = int(offset[a]), int(offset[b])
        raw = memory[begin:end]
        compressed = compressor.compress(raw)
        builder = RecordBuilder()
        Chunk(compression=COMPRESSION, data=compressed,
              message_start_time=int(sorted_log_time[a]), message_end_time=int(sorted_log_time[b - 1]),
              uncompressed_crc=zlib.crc32(raw), uncompressed_size=end - begin).write(builder)
        chunk_record = builder.end()
        indexes, relative, per_channel = _message_indexes(
            sorted_channel[a:b], sorted_log_time[a:b], offset[a:b] - begin)
        chunks.append(EncodedChunk(
            data=chunk_record + indexes, chunk_length=len(chunk_record),
            message_index_offsets={cid: len(chunk_record) + rel for cid, rel in relative.items()},
            message_index_length=len(indexes), message_start_time=int(sorted_log_time[a]),
            message_end_time=int(sorted_log_time[b - 1]), compressed_size=len(compressed),
            uncompressed_size=end - begin, message_count=b - a, channel_counts=per_channel))
        if pause is not None:
            pause()
    return chunks


def _left_over(present: Sequence[MessageBatch], rest_index: dict[int, np.ndarray]) -> list[MessageBatch]:
    """The batches' rows not encoded (``rest_index`` by ``id(batch)``), in input order; a batch
    left out whole is returned as it is."""
    rest = []
    if rest_index:
        for batch in present:                     # input order
            index = rest_index.get(id(batch))
            if index is not None:
                rest.append(batch if index.shape[0] == len(batch) else batch.take(index))
    return rest


def encode_chunks(batches: Sequence[MessageBatch], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                  compressor: zstandard.ZstdCompressor | None = None,
                  full_chunks_only: bool = False,
                  pause: Callable[[], None] | None = None) -> EncodedMessages:
    """Merge ``batches`` into log-time order and encode them as chunks (no I/O).

    Order: by log time; equal log times by channel id, then by the batch's position in
    ``batches`` among batches of its channel, then by row. A chunk ends after the message that
    makes its uncompressed Message records exceed ``chunk_size`` bytes, or at the last message.
    With ``full_chunks_only`` the last chunk is made only if it reached ``chunk_size``; otherwise
    its messages are returned in ``rest`` (to be encoded with later messages).

    ``pause``, if given, is called between pieces of work (after each batch's records are placed,
    after each chunk is compressed and indexed): a thread sharing the GIL with a real-time loop
    can sleep there briefly (most of this work is small numpy calls, which hold the GIL).
    """
    if chunk_size < 0:
        raise ValueError(f"chunk_size must be >= 0, got {chunk_size}")
    compressor = compressor or zstandard.ZstdCompressor(level=ZSTD_LEVEL)
    present = [b for b in batches if len(b)]
    if not present:
        return EncodedMessages([], np.empty(0, dtype=np.uint64), [], 0)
    # concatenation order: by channel id, stable (then batch position, then row)
    by_channel = sorted(present, key=lambda b: b.channel_id)
    merged = _merge_order(by_channel)
    cuts = _chunk_cuts(merged.offset, merged.n, chunk_size, full_chunks_only)
    written = cuts[-1]
    if written == 0:
        return EncodedMessages([], np.empty(0, dtype=np.uint64), list(present), 0)
    out = np.empty(int(merged.offset[written]), dtype=np.uint8)
    copies, rest_index = _place_records(out, by_channel, merged, written, pause)
    chunks = _compress_chunks(out, cuts, merged, compressor, pause)
    return EncodedMessages(chunks, merged.log_time[:written], _left_over(present, rest_index), copies)


# --------------------------------------------------------------------------------------------
# A whole file
# --------------------------------------------------------------------------------------------

class BulkWriter:
    """An MCAP file on ``stream`` (a binary file object positioned at its start, or anything with
    a ``write`` method), written from :class:`MessageBatch` es.

    Use::

        writer = BulkWriter(open("run.mcap", "wb"))
        writer.start(profile="ros2", library="me")
        schema = writer.add_schema("std_msgs/msg/String", "ros2msg", definition)
        channel = writer.add_channel("/topic", "cdr", schema, {"key": "value"})
        writer.write_messages([MessageBatch(channel, rows, log_times, publish_times, sequences)])
        writer.add_metadata("name", {"key": "value"})
        writer.finish()                # DataEnd, summary, footer; the stream is not closed

    Messages are in log-time order within each :meth:`write_messages` call; the file is in
    log-time order when each call's messages are not earlier than the previous call's.

    :attr:`position` is the number of bytes written; :attr:`statistics` the Statistics record as
    it would be written now. Schema and channel ids are assigned from 1 in call order.
    """

    def __init__(self, stream: Any, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression_level: int = ZSTD_LEVEL):
        if chunk_size < 0:
            raise ValueError(f"chunk_size must be >= 0, got {chunk_size}")
        self._stream = stream
        self.chunk_size = int(chunk_size)
        self._compressor = zstandard.ZstdCompressor(level=compression_level)
        self.position = 0
        self._data_crc = 0
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._message_count = 0
        self._channel_counts: dict[int, int] = {}
        self._start_time: int | None = None
        self._end_time: int | None = None
        self._started = False
        self._finished = False

    # ---- output -------------------------------------------------------------------------------

    def _write(self, data: bytes) -> int:
        """One ``stream.write`` (repeated only on a short count); returns where ``data`` starts.
        The position and CRC advance only once it returned."""
        if self._finished:
            raise RuntimeError("the MCAP file is finished")
        view = memoryview(data)
        done = 0
        while done < len(view):
            count = self._stream.write(view[done:] if done else view)
            done = len(view) if count is None else done + count
        start = self.position
        self._data_crc = zlib.crc32(data, self._data_crc)
        self.position += len(data)
        return start

    @staticmethod
    def _records(*records) -> bytes:
        builder = RecordBuilder()
        for record in records:
            record.write(builder)
        return builder.end()

    # ---- data section -------------------------------------------------------------------------

    def start(self, profile: str = "", library: str = "") -> None:
        """The magic and the Header record."""
        if self._started:
            raise RuntimeError("start() was already called")
        self._write(MCAP0_MAGIC + self._records(Header(profile=profile, library=library)))
        self._started = True

    def _require_started(self) -> None:
        if not self._started:
            raise RuntimeError("call start() first")

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Write a Schema record; returns its id."""
        self._require_started()
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=bytes(data))
        self._write(self._records(schema))
        self._schemas.append(schema)
        return schema.id

    def add_channel(self, topic: str, message_encoding: str, schema_id: int,
                    metadata: Mapping[str, str] | None = None) -> int:
        """Write a Channel record; returns its id."""
        self._require_started()
        if schema_id and not 1 <= schema_id <= len(self._schemas):
            raise ValueError(f"unknown schema id {schema_id}")
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata or {}))
        self._write(self._records(channel))
        self._channels.append(channel)
        return channel.id

    def encode(self, batches: Sequence[MessageBatch], *, full_chunks_only: bool = False,
               pause: Callable[[], None] | None = None) -> EncodedMessages:
        """:func:`encode_chunks` with this writer's chunk size and compressor (no I/O)."""
        known = len(self._channels)
        for batch in batches:
            if len(batch) and not 1 <= batch.channel_id <= known:
                raise ValueError(f"unknown channel id {batch.channel_id}")
        return encode_chunks(batches, chunk_size=self.chunk_size, compressor=self._compressor,
                             full_chunks_only=full_chunks_only, pause=pause)

    def write_chunk(self, chunk: EncodedChunk) -> ChunkIndex:
        """Append one encoded chunk and its message indexes; returns its ChunkIndex."""
        self._require_started()
        start = self._write(chunk.data)
        index = chunk.chunk_index(start)
        self._chunk_indexes.append(index)
        self._message_count += chunk.message_count
        for cid, count in chunk.channel_counts.items():
            self._channel_counts[cid] = self._channel_counts.get(cid, 0) + count
        if self._start_time is None or chunk.message_start_time < self._start_time:
            self._start_time = chunk.message_start_time
        if self._end_time is None or chunk.message_end_time > self._end_time:
            self._end_time = chunk.message_end_time
        return index

    def write_messages(self, batches: Sequence[MessageBatch]) -> list[ChunkIndex]:
        """Encode ``batches`` (see :func:`encode_chunks`) and append the chunks; returns their
        ChunkIndex records."""
        return [self.write_chunk(chunk) for chunk in self.encode(batches).chunks]

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write a Metadata record (indexed in the summary)."""
        self._require_started()
        record = self._records(Metadata(name=name, metadata=dict(data)))
        start = self._write(record)
        self._metadata_indexes.append(MetadataIndex(offset=start, length=len(record), name=name))

    @property
    def statistics(self) -> Statistics:
        return Statistics(
            message_count=self._message_count, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0,
            metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=self._start_time or 0, message_end_time=self._end_time or 0,
            channel_message_counts=dict(sorted(self._channel_counts.items())))

    @property
    def chunk_indexes(self) -> list[ChunkIndex]:
        return list(self._chunk_indexes)

    @property
    def finished(self) -> bool:
        return self._finished

    # ---- summary ------------------------------------------------------------------------------

    def finish(self) -> None:
        """DataEnd, the summary section, the Footer and the closing magic, in one write. The stream
        is neither flushed nor closed."""
        self._require_started()
        data_end = self._records(DataEnd(data_section_crc=self._data_crc))
        summary_start = self.position + len(data_end)
        builder = RecordBuilder()
        offsets = []

        def group(opcode: Opcode, records: Sequence[Any]) -> None:
            if records:
                begin = builder.count
                for record in records:
                    record.write(builder)
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                             group_length=builder.count - begin))

        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [self.statistics])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        footer_prefix = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start)
        summary_crc = zlib.crc32(footer_prefix, zlib.crc32(summary))
        footer = self._records(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                      summary_crc=summary_crc))
        self._write(data_end + summary + footer + MCAP0_MAGIC)
        self._finished = True
