"""Reading ftrm_ros recordings (rosbag2-style MCAP, see :mod:`ftrm_ros.bag.writer`) back, robustly.

Shared by ``replay`` and ``report`` (and usable by anything else that reads a run). No ROS graph is
needed: nothing here imports rclpy at module level (:func:`qos_from_offered_profiles` imports
``rclpy.qos`` when called, which needs no ``rclpy.init``).

:class:`McapRecording` opens a file and decides how to read it:

- a **complete** file (MCAP magic at both ends, a footer and a summary section with chunk
  indexes, the summary CRC of the footer matching) is read through its indexes: channels,
  schemas, statistics and metadata come from the summary (``mcap.reader.SeekingReader``); the
  chunks the time window and topic filter select are read one by one, each CRC checked, and
  their messages merged in log-time order;
- anything else, in particular a **truncated** file (the recording process was killed: no
  summary, no footer, maybe a record cut short at the tail), is read as a stream from the start
  (``mcap.stream_reader.StreamReader``, in file order, which for ftrm_ros recordings is log-time
  order) up to the first record that cannot be read; the error at the tail is kept in
  :attr:`McapRecording.tail_error` and :attr:`McapRecording.truncated` is set. Channels, schemas
  and metadata are collected while streaming (:meth:`McapRecording.scan` collects them without
  reading further than needed). A file whose end is there but whose footer or summary is damaged
  (its summary CRC does not match) is streamed the same way; when such a pass reaches the
  ``DataEnd`` record the data section was complete after all and ``truncated`` is cleared
  (:attr:`McapRecording.summary_error` keeps what was wrong with the end of the file).

Damaged chunks (a flipped bit: the chunk's CRC does not match, or it does not decompress) are
found with every CRC checked. By default (``messages(skip_damaged=False)``) reading stops at the
first one, as at a truncation (``truncated`` and ``tail_error`` are set). With
``skip_damaged=True`` the chunk is left out and reading goes on with the next one; every chunk
left out is listed in :attr:`McapRecording.damaged` (:class:`DamagedChunk`: where, which log
times, how many messages of which topic were lost, read from the message indexes), so a
caller can say exactly what is missing.

Errors that make a file unusable (missing, unreadable, not MCAP, cut inside the header, a
folder without exactly one recording) raise :class:`RecordingFileError`, whose message is one
line naming the file, fit for a CLI's stderr.
"""
from __future__ import annotations

import heapq
import importlib
import io
import json
import os
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import MCAP0_MAGIC

__all__ = [
    "MAGIC",
    "PARAMETERS_METADATA",
    "DamagedChunk",
    "McapRecording",
    "RecordingFileError",
    "message_class",
    "qos_from_offered_profiles",
    "recorded_parameters",
    "resolve_recording_path",
]

#: The 8 bytes an MCAP file starts (and, when complete, ends) with.
MAGIC = MCAP0_MAGIC  # mcap's own constant, re-exported
#: Metadata record written by the sim node with every parameter, JSON-encoded values.
PARAMETERS_METADATA = "ftrm_ros.sim.parameters"
ROS2_PROFILE = "ros2"

#: A Footer record: opcode (1), length (8), summary_start (8), summary_offset_start (8), crc (4).
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4


class RecordingFileError(Exception):
    """The file cannot be read as a recording; ``str(err)`` is one line that names the file."""


def resolve_recording_path(path: str | os.PathLike[str]) -> Path:
    """The ``.mcap`` file meant by ``path``: the file itself, or the one recording of a folder
    (a rosbag2 bag folder, as ``ros2 bag`` takes it). Raises :class:`RecordingFileError` otherwise.

    In a folder, the files listed in its ``metadata.yaml`` (``relative_file_paths``) are the
    recording if there is one, else the ``*.mcap`` files in it. Exactly one file is read; a
    folder without any, a listed file that is missing, or a bag split into several files (which
    this reader does not join) is an error naming the folder and the files.
    """
    p = Path(os.fspath(path)).expanduser()
    if not p.is_dir():
        if not p.exists():
            raise RecordingFileError(f"{p}: no such file")
        return p
    listed = _bag_files_from_metadata(p)
    if listed is not None:
        files = [p / name for name in listed]
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            raise RecordingFileError(f"{p}: metadata.yaml lists {', '.join(missing)}, which "
                                     f"{'is' if len(missing) == 1 else 'are'} not in the folder")
        source = "metadata.yaml lists"
    else:
        files = sorted(f for f in p.glob("*.mcap") if f.is_file())
        source = "the folder holds"
    if len(files) == 1:
        return files[0]
    if not files:
        others = sorted(f.name for f in p.iterdir() if f.suffix in (".db3", ".bag"))
        hint = f" (only {', '.join(others)}: only MCAP is supported)" if others else ""
        raise RecordingFileError(f"{p}: a folder without a .mcap recording{hint}")
    raise RecordingFileError(
        f"{p}: {source} {len(files)} .mcap files ({', '.join(f.name for f in files)}); a recording "
        "split into several files is not supported: give one file")


def _bag_files_from_metadata(folder: Path) -> list[str] | None:
    """``relative_file_paths`` of ``folder/metadata.yaml`` (rosbag2), or None without a usable one."""
    meta = folder / "metadata.yaml"
    if not meta.is_file():
        return None
    try:
        import yaml
        info = yaml.safe_load(meta.read_text(encoding="utf-8"))
        names = info["rosbag2_bagfile_information"]["relative_file_paths"]
    except Exception:  # noqa: BLE001 - not a rosbag2 metadata file: look at the folder instead
        return None
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        return None
    return names


@dataclass
class DamagedChunk:
    """A chunk that could not be read (CRC mismatch, bad compressed data, bad record).

    ``offset``: where its record starts in the file; ``start_ns``/``end_ns``: the log times it
    covers (from the chunk index of a complete file, else the chunk's own header); ``error``:
    why it is unreadable; ``lost``: topic → log times of the messages it held, from the message
    index records (``None`` when they are unreadable too, so the number is unknown).
    """

    offset: int
    start_ns: int | None
    end_ns: int | None
    error: str
    lost: dict[str, list[int]] | None = None

    def lost_count(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                   end_ns: int | None = None) -> int | None:
        """Messages lost on ``topics`` (all if None) with start_ns <= log_time <= end_ns."""
        if self.lost is None:
            return None
        wanted = None if topics is None else set(topics)
        return sum(1 for topic, times in self.lost.items() if wanted is None or topic in wanted
                   for t in times if (start_ns is None or t >= start_ns) and (end_ns is None or t <= end_ns))

    def describe(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None) -> str:
        """One line: where, which log times, what was lost (on ``topics`` in the window), why."""
        span = ("" if self.start_ns is None or self.end_ns is None else
                f", log times {self.start_ns * 1e-9:.3f} to {self.end_ns * 1e-9:.3f} s")
        count = self.lost_count(topics, start_ns, end_ns)
        if count is None:
            lost = "an unknown number of messages lost (message index unreadable)"
        else:
            wanted = None if topics is None else set(topics)
            per_topic = {t: sum(1 for x in v if (start_ns is None or x >= start_ns)
                                and (end_ns is None or x <= end_ns))
                         for t, v in sorted(self.lost.items()) if wanted is None or t in wanted}
            detail = ", ".join(f"{t} {n}" for t, n in per_topic.items() if n)
            lost = f"{count} messages lost" + (f" ({detail})" if detail else "")
        return f"chunk at byte {self.offset}{span}: {lost}; {self.error}"


@dataclass
class ReadStats:
    """What one pass over the messages read (complete counts only after a full pass)."""

    messages: int = 0
    first_log_time: int | None = None
    last_log_time: int | None = None


class McapRecording:
    """An MCAP file opened for reading; see the module docstring. Use as a context manager or
    call :meth:`close` (each :meth:`messages` pass opens its own file handle, so passes may be
    repeated, e.g. to loop).

    Attributes: ``path``, ``header`` (``mcap.records.Header``: ``profile``, ``library``),
    ``summary`` (``mcap.summary.Summary`` or ``None``), ``truncated`` (no usable footer/summary
    and no streaming pass has reached the end of the data section yet, or a read error before
    the end), ``tail_error`` (why reading stopped early, or ``None``), ``summary_error`` (what
    is wrong with the end of the file when it has no usable footer/summary, or ``None``),
    ``damaged`` (chunk offset → :class:`DamagedChunk`, the chunks found unreadable so far),
    ``channels`` / ``schemas`` (id → record, as known so far), ``metadata`` (name → dict, as
    known so far), ``last_pass`` (:class:`ReadStats` of the latest message pass).
    """

    def __init__(self, path: str | os.PathLike[str]):
        self.path = resolve_recording_path(path)
        self.summary = None
        self.truncated = False
        self.tail_error: str | None = None
        self.summary_error: str | None = None
        self.damaged: dict[int, DamagedChunk] = {}
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.last_pass = ReadStats()
        self._scanned = False
        try:
            size = self.path.stat().st_size
            with open(self.path, "rb") as f:
                head = f.read(len(MAGIC))
                if head != MAGIC:
                    raise RecordingFileError(self._not_mcap(head, size))
                f.seek(0)
                try:
                    first = next(iter(StreamReader(f, skip_magic=False).records))
                except Exception as exc:  # cut inside the header, or garbage after the magic
                    raise RecordingFileError(
                        f"{self.path}: MCAP file without a readable header ({_describe(exc)})") from None
                if not isinstance(first, Header):
                    raise RecordingFileError(
                        f"{self.path}: MCAP file does not start with a header record")
                self.header: Header = first
                tail = b""
                if size >= 2 * len(MAGIC) + _FOOTER_SIZE:
                    f.seek(-len(MAGIC), io.SEEK_END)
                    tail = f.read(len(MAGIC))
                if tail != MAGIC:
                    self.truncated = True  # killed before the footer: stream what is there
                    self.summary_error = "no footer at the end of the file"
                else:
                    self._read_summary(f, size)
        except RecordingFileError:
            raise
        except IsADirectoryError:
            raise RecordingFileError(f"{self.path} is a folder, not an MCAP file") from None
        except OSError as exc:
            raise RecordingFileError(f"{self.path}: cannot read: {exc.strerror or exc}") from None

    # -- opening -----------------------------------------------------------------------------
    def _not_mcap(self, head: bytes, size: int) -> str:
        if size == 0:
            return f"{self.path}: empty file, not an MCAP recording"
        if MAGIC.startswith(head):
            return f"{self.path}: truncated inside the MCAP magic ({size} bytes), not a recording"
        kind = ""
        stripped = head.lstrip()
        if stripped[:1] in (b"{", b"["):
            kind = " (looks like JSON)"
        elif head.startswith(b"SQLite"):
            kind = " (looks like SQLite: a rosbag2 .db3 bag? only MCAP is supported)"
        elif head.startswith(b"#ROSBAG"):
            kind = " (a ROS 1 bag)"
        return f"{self.path}: not an MCAP file{kind}: it does not start with the MCAP magic"

    def _read_summary(self, f, size: int) -> None:
        try:
            f.seek(size - len(MAGIC) - _FOOTER_SIZE)
            footer = next(iter(StreamReader(f, skip_magic=True).records))
            if not isinstance(footer, Footer):
                raise ValueError(f"expected the footer record, found {type(footer).__name__}")
            if footer.summary_start and footer.summary_crc:
                if not 0 < footer.summary_start <= size - len(MAGIC) - _FOOTER_SIZE:
                    raise ValueError(f"footer points outside the file (summary at byte {footer.summary_start})")
                f.seek(footer.summary_start)
                covered = f.read(size - len(MAGIC) - 4 - footer.summary_start)  # up to the CRC field
                if zlib.crc32(covered) != footer.summary_crc:
                    raise ValueError("summary CRC mismatch")
            f.seek(0)
            reader = SeekingReader(f)
            summary = reader.get_summary()
        except Exception as exc:  # footer or summary damaged: stream instead
            self.truncated = True
            self.summary_error = f"unreadable summary section ({_describe(exc)})"
            return
        if summary is None or not summary.chunk_indexes:
            return  # a valid file without summary/index: stream it, nothing is missing
        self.summary = summary
        self.channels.update(summary.channels)
        self.schemas.update(summary.schemas)
        try:
            for record in reader.iter_metadata():
                self.metadata[record.name] = dict(record.metadata)
        except Exception as exc:
            self.tail_error = f"unreadable metadata ({_describe(exc)})"
        self._scanned = True

    def __enter__(self) -> McapRecording:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Nothing stays open between passes; kept for symmetry and future use."""

    # -- queries -----------------------------------------------------------------------------
    @property
    def profile(self) -> str:
        return self.header.profile

    @property
    def indexed(self) -> bool:
        """True when messages are read through the summary's chunk indexes (complete file)."""
        return self.summary is not None

    def require_ros2(self) -> None:
        """Raise :class:`RecordingFileError` unless the header profile is ``ros2``."""
        if self.header.profile != ROS2_PROFILE:
            shown = repr(self.header.profile) if self.header.profile else "empty"
            raise RecordingFileError(
                f"{self.path}: MCAP profile is {shown}, not 'ros2': not a ROS 2 recording")

    def schema_of(self, channel: Channel) -> Schema | None:
        return self.schemas.get(channel.schema_id) if channel.schema_id else None

    def type_name(self, channel: Channel) -> str:
        """The channel's ``pkg/msg/Type`` (its schema name), or ``""`` without a schema."""
        schema = self.schema_of(channel)
        return schema.name if schema is not None else ""

    def topics(self) -> dict[str, Channel]:
        """Topic name → channel (the first channel of a topic wins)."""
        out: dict[str, Channel] = {}
        for cid in sorted(self.channels):
            out.setdefault(self.channels[cid].topic, self.channels[cid])
        return out

    def message_counts(self) -> dict[str, int] | None:
        """Messages per topic from the summary statistics (complete files), else ``None``."""
        if self.summary is None or self.summary.statistics is None:
            return None
        counts: dict[str, int] = {}
        for cid, channel in self.channels.items():
            counts[channel.topic] = counts.get(channel.topic, 0) + \
                self.summary.statistics.channel_message_counts.get(cid, 0)
        return counts

    def scan(self) -> None:
        """Collect channels, schemas and metadata of a streamed file: read records up to the
        first message (the recorder declares every topic and the parameters before it). Channels
        that appear later are added while :meth:`messages` streams."""
        if self._scanned:
            return
        self._scanned = True
        for record in self._stream_records(skip_damaged=True):
            if self._note(record) or isinstance(record, (Message, DataEnd, Footer)):
                break

    def _note(self, record: Any) -> bool:
        """Remember a schema/channel/metadata record; True for a message."""
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Message):
            return True
        return False

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None, log_time_order: bool = True,
                 skip_damaged: bool = False) -> Iterator[tuple[Channel, Message]]:
        """Yield ``(channel, message)`` with ``start_ns <= log_time <= end_ns`` (both inclusive,
        either optional) on ``topics`` (all when ``None``).

        Complete files: in log-time order (ties in file order), or in file order with
        ``log_time_order=False`` (cheaper; the same order for ftrm_ros recordings, whose log times
        never decrease). Streamed files: always in file order; reading stops quietly at the first
        unreadable record (``truncated``/``tail_error`` are set then). A damaged chunk stops the
        pass the same way, or with ``skip_damaged=True`` is left out (see :attr:`damaged`) and
        the pass goes on. :attr:`last_pass` counts what was yielded.
        """
        wanted = None if topics is None else frozenset(topics)
        stats = self.last_pass = ReadStats()
        source = self._indexed_messages(wanted, start_ns, end_ns, log_time_order, skip_damaged) \
            if self.indexed else self._streamed_messages(wanted, start_ns, end_ns, skip_damaged)
        for channel, message in source:
            stats.messages += 1
            if stats.first_log_time is None:
                stats.first_log_time = message.log_time
            stats.last_log_time = message.log_time
            yield channel, message

    def _damage(self, offset: int, start_ns: int | None, end_ns: int | None, exc: BaseException,
                lost: dict[str, list[int]] | None, skip: bool) -> bool:
        """Note a damaged chunk; returns whether to go on (else the pass stops, as truncated)."""
        error = _describe(exc)
        if isinstance(exc, CRCValidationError):
            error = "CRC mismatch (the chunk's data was altered)"
        if offset not in self.damaged:
            self.damaged[offset] = DamagedChunk(offset, start_ns, end_ns, error, lost)
        if not skip:
            self.truncated = True
            self.tail_error = f"damaged chunk at byte {offset} ({error})"
        return skip

    def _lost_from_indexes(self, f, chunk_index: ChunkIndex) -> dict[str, list[int]] | None:
        """Topic → log times of a chunk's messages, from its message index records."""
        lost: dict[str, list[int]] = {}
        try:
            for channel_id, offset in sorted(chunk_index.message_index_offsets.items()):
                f.seek(offset)
                record = next(iter(StreamReader(f, skip_magic=True).records))
                if not isinstance(record, MessageIndex) or record.channel_id != channel_id:
                    return None
                channel = self.channels.get(channel_id)
                topic = channel.topic if channel is not None else f"(channel {channel_id})"
                lost.setdefault(topic, []).extend(t for t, _ in record.records)
        except Exception:  # noqa: BLE001 - then the number is unknown
            return None
        return lost if chunk_index.message_index_offsets else None

    def _read_indexed_chunk(self, f, chunk_index: ChunkIndex) -> list[Any]:
        """The records of one chunk, every CRC checked; raises on any damage."""
        f.seek(chunk_index.chunk_start_offset)
        raw = f.read(chunk_index.chunk_length)
        if len(raw) != chunk_index.chunk_length:
            raise ValueError("the chunk runs past the end of the file")
        stream = ReadDataStream(io.BytesIO(raw))
        opcode, length = stream.read1(), stream.read8()
        if opcode != Opcode.CHUNK or length != chunk_index.chunk_length - 9:
            raise ValueError("the chunk index does not point at a chunk record")
        return breakup_chunk(Chunk.read(stream), validate_crc=True)

    def _indexed_messages(self, wanted, start_ns, end_ns, log_time_order, skip):
        summary = self.summary
        ids = None if wanted is None else {cid for cid, c in summary.channels.items() if c.topic in wanted}
        candidates = [ci for ci in summary.chunk_indexes
                      if (start_ns is None or ci.message_end_time >= start_ns)
                      and (end_ns is None or ci.message_start_time <= end_ns)
                      and (ids is None or not ci.message_index_offsets or ids & set(ci.message_index_offsets))]
        with open(self.path, "rb") as f:
            def load(ci: ChunkIndex) -> list[tuple[Channel, Message]] | None:
                try:
                    records = self._read_indexed_chunk(f, ci)
                except Exception as exc:  # noqa: BLE001 - a damaged chunk inside a complete file
                    go_on = self._damage(ci.chunk_start_offset, ci.message_start_time, ci.message_end_time,
                                         exc, self._lost_from_indexes(f, ci), skip)
                    return [] if go_on else None
                out = []
                for record in records:
                    if not isinstance(record, Message):
                        continue
                    channel = summary.channels.get(record.channel_id)
                    if channel is None or (ids is not None and record.channel_id not in ids):
                        continue
                    if (start_ns is not None and record.log_time < start_ns) or \
                            (end_ns is not None and record.log_time > end_ns):
                        continue
                    out.append((channel, record))
                return out

            if not log_time_order:
                for ci in sorted(candidates, key=lambda c: c.chunk_start_offset):
                    loaded = load(ci)
                    if loaded is None:
                        return
                    yield from loaded
                return
            # Merge by log time: a chunk is opened before any message at or after its start time
            # is yielded; ties in file order (chunk offset, then position in the chunk).
            heap: list[tuple[int, int, int, int, Any]] = [
                (ci.message_start_time, 0, ci.chunk_start_offset, 0, ci) for ci in candidates]
            heapq.heapify(heap)
            while heap:
                _, kind, offset, _, item = heapq.heappop(heap)
                if kind == 0:
                    loaded = load(item)
                    if loaded is None:
                        return
                    for position, (channel, message) in enumerate(loaded):
                        heapq.heappush(heap, (message.log_time, 1, offset, position, (channel, message)))
                else:
                    yield item

    def _stream_records(self, skip_damaged: bool) -> Iterator[Any]:
        """Every record of the data section in file order, chunks broken up (CRCs checked),
        up to ``DataEnd`` (which is yielded, and clears ``truncated``) or the first unreadable
        record (``truncated``/``tail_error`` set). Damaged chunks: see :meth:`messages`."""
        with open(self.path, "rb") as f:
            reader = StreamReader(f, skip_magic=False, emit_chunks=True, validate_crcs=True)
            records = iter(reader.records)
            pending: DamagedChunk | None = None  # a damaged chunk: its message indexes follow it
            first_index = False
            while True:
                position = f.tell()
                try:
                    record = next(records)
                except StopIteration:
                    return
                except CRCValidationError as exc:
                    if isinstance(exc.record, DataEnd):  # the data section was read to its end
                        if not self.damaged:
                            self.tail_error = ("data section CRC mismatch: a record outside the message "
                                               "chunks is altered")
                        self.truncated = False
                        yield exc.record
                        return
                    self.truncated = True
                    self.tail_error = _describe(exc)
                    return
                except Exception as exc:  # noqa: BLE001 - cut or garbled record: the rest is lost
                    self.truncated = True
                    self.tail_error = _describe(exc)
                    return
                if isinstance(record, MessageIndex):
                    if pending is not None:
                        if first_index:  # counted afresh on every pass
                            pending.lost, first_index = {}, False
                        channel = self.channels.get(record.channel_id)
                        topic = channel.topic if channel is not None else f"(channel {record.channel_id})"
                        pending.lost.setdefault(topic, []).extend(t for t, _ in record.records)
                    continue
                pending = None
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except Exception as exc:  # noqa: BLE001 - damaged chunk
                        if not self._damage(position, record.message_start_time, record.message_end_time,
                                            exc, None, skip_damaged):
                            return
                        pending, first_index = self.damaged[position], True
                        continue
                    yield from inner
                    continue
                if isinstance(record, DataEnd):
                    self.truncated = False  # the data section is complete
                    yield record
                    return
                if isinstance(record, Footer):
                    return
                yield record

    def _streamed_messages(self, wanted, start_ns, end_ns, skip):
        for record in self._stream_records(skip):
            if not self._note(record):
                continue
            channel = self.channels.get(record.channel_id)
            if channel is None:
                continue  # a message before its channel: not valid MCAP; skip it
            if wanted is not None and channel.topic not in wanted:
                continue
            if start_ns is not None and record.log_time < start_ns:
                continue
            if end_ns is not None and record.log_time > end_ns:
                continue
            yield channel, record


def _describe(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    name = type(exc).__name__
    if name == "EndOfFile":
        return "the file ends in the middle of a record"
    return f"{name}: {text}" if text else name


# --------------------------------------------------------------------------------------------
# Message types, QoS, parameters
# --------------------------------------------------------------------------------------------

def message_class(type_name: str) -> type:
    """The rosidl Python class of ``pkg/msg/Type`` (imported from ``pkg.msg``); raises
    :class:`LookupError` with the reason when the type is not installed or the name is odd."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(p.isidentifier() for p in parts):
        raise LookupError(f"{type_name!r} is not a ROS 2 message type name (pkg/msg/Type)")
    package, namespace, name = parts
    try:
        module = importlib.import_module(f"{package}.{namespace}")
    except ImportError:
        raise LookupError(f"message package {package!r} is not installed") from None
    cls = getattr(module, name, None)
    if cls is None or not hasattr(type(cls), "_TYPE_SUPPORT"):
        raise LookupError(f"{package} has no message type {name!r}")
    return cls


_DEFAULT_DEPTH = 10


def _parse_offers(text: str | None) -> tuple[list[dict] | None, str | None]:
    """The recorded ``offered_qos_profiles`` YAML as a non-empty list of profile dicts (a single
    dict becomes a list of one), or ``(None, reason)`` when missing or unreadable."""
    import yaml
    if not text:
        return None, "no offered_qos_profiles recorded"
    try:
        offers = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        return None, f"unreadable offered_qos_profiles ({type(exc).__name__})"
    if isinstance(offers, dict):
        offers = [offers]
    if not isinstance(offers, list) or not offers or not all(isinstance(o, dict) for o in offers):
        return None, "offered_qos_profiles is not a list of profiles"
    return offers, None


def _offered_names(offers: list[dict], key: str) -> list[str]:
    """The value of ``key`` in every offer, as a stripped lower-case string ("" when missing)."""
    return [str(o.get(key, "")).strip().lower() for o in offers]


def _replay_reliability(reliability: list[str]) -> tuple[Any, str | None]:
    """Reliability to replay with, from the offers' names, and a note when offers were mixed:
    reliable if all are, best_effort if any is, system_default if all are, else reliable."""
    from rclpy.qos import QoSReliabilityPolicy
    if all(r == "reliable" for r in reliability):
        return QoSReliabilityPolicy.RELIABLE, None
    if any(r == "best_effort" for r in reliability):
        note = "mixed reliability offers: replaying best_effort" if len(set(reliability)) > 1 else None
        return QoSReliabilityPolicy.BEST_EFFORT, note
    if all(r == "system_default" for r in reliability):
        return QoSReliabilityPolicy.SYSTEM_DEFAULT, None
    return QoSReliabilityPolicy.RELIABLE, None


def _replay_durability(durability: list[str]) -> tuple[Any, str | None]:
    """Durability to replay with, from the offers' names, and a note when offers were mixed:
    transient_local or system_default if all offers are, else volatile."""
    from rclpy.qos import QoSDurabilityPolicy
    if all(d == "transient_local" for d in durability):
        return QoSDurabilityPolicy.TRANSIENT_LOCAL, None
    if all(d == "system_default" for d in durability):
        return QoSDurabilityPolicy.SYSTEM_DEFAULT, None
    note = "mixed durability offers: replaying volatile" if "transient_local" in durability else None
    return QoSDurabilityPolicy.VOLATILE, note


def _replay_depth(offers: list[dict]) -> int:
    """The largest positive integer ``depth`` of the offers, ``_DEFAULT_DEPTH`` when none."""
    depths = []
    for offer in offers:
        try:
            depths.append(int(offer.get("depth", 0)))
        except (TypeError, ValueError):
            pass
    return max([d for d in depths if d > 0], default=_DEFAULT_DEPTH)


def qos_from_offered_profiles(text: str | None) -> tuple[Any, str | None]:
    """The publisher QoS for replaying a topic from its recorded ``offered_qos_profiles``
    (rosbag2's YAML list of the recorded publishers' profiles); returns ``(QoSProfile, note)``
    with ``note`` a reason when the default had to be used or offers were mixed.

    Like ``ros2 bag play``: reliability ``reliable`` if every offer is reliable, ``best_effort``
    if any is (so every recorded subscriber pattern still matches); durability
    ``transient_local`` only if every offer is; ``keep_all`` history if every offer is, else
    ``keep_last`` with the largest recorded depth. Default (missing/unreadable metadata):
    reliable, volatile, keep-last 10. Deadline, lifespan and liveliness are not applied.
    """
    from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
    offers, problem = _parse_offers(text)
    if offers is None:
        return QoSProfile(depth=_DEFAULT_DEPTH, reliability=QoSReliabilityPolicy.RELIABLE,
                          durability=QoSDurabilityPolicy.VOLATILE,
                          history=QoSHistoryPolicy.KEEP_LAST), problem
    rel, reliability_note = _replay_reliability(_offered_names(offers, "reliability"))
    dur, durability_note = _replay_durability(_offered_names(offers, "durability"))
    note = durability_note if durability_note is not None else reliability_note
    depth = _replay_depth(offers)
    if all(h == "keep_all" for h in _offered_names(offers, "history")):
        return QoSProfile(history=QoSHistoryPolicy.KEEP_ALL, depth=depth, reliability=rel,
                          durability=dur), note
    return QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=depth, reliability=rel,
                      durability=dur), note


def recorded_parameters(metadata: dict[str, dict[str, str]]) -> dict[str, Any] | None:
    """The sim's parameters at start from the ``ftrm_ros.sim.parameters`` metadata record (values
    JSON-decoded; a value that is not JSON is kept as its string), or ``None`` without it."""
    record = metadata.get(PARAMETERS_METADATA)
    if record is None:
        return None
    out: dict[str, Any] = {}
    for key, value in record.items():
        try:
            out[key] = json.loads(value)
        except (TypeError, ValueError):
            out[key] = value
    return out
