"""Reading ftrm_ros recordings (rosbag2-style MCAP, see :mod:`ftrm_ros.recording`) back, robustly.

Shared by ``replay`` and ``report`` (and usable by anything else that reads a run). No ROS graph is
needed: nothing here imports rclpy at module level (:func:`qos_from_offered_profiles` imports
``rclpy.qos`` when called, which needs no ``rclpy.init``).

:class:`McapRecording` opens a file and decides how to read it:

- a **complete** file (MCAP magic at both ends, a footer and a summary section with chunk
  indexes) is read through ``mcap.reader.SeekingReader``: channels, schemas, statistics and
  metadata come from the summary; messages in log-time order, with the time window and topic
  filter applied through the chunk indexes;
- anything else, in particular a **truncated** file (the recording process was killed: no
  summary, no footer, maybe a record cut short at the tail), is read as a stream from the start
  (``mcap.stream_reader.StreamReader``, in file order, which for ftrm_ros recordings is log-time
  order) up to the first record that cannot be read; the error at the tail is kept in
  :attr:`McapRecording.tail_error` and :attr:`McapRecording.truncated` is set. Channels, schemas
  and metadata are collected while streaming (:meth:`McapRecording.scan` collects them without
  reading further than needed).

Errors that make a file unusable (missing, unreadable, not MCAP, cut inside the header) raise
:class:`RecordingFileError`, whose message is one line naming the file, fit for a CLI's stderr.
"""
from __future__ import annotations

import importlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterable, Iterator, List, Optional, Tuple

from mcap.reader import SeekingReader
from mcap.records import Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

__all__ = [
    "MAGIC",
    "PARAMETERS_METADATA",
    "McapRecording",
    "RecordingFileError",
    "message_class",
    "qos_from_offered_profiles",
    "recorded_parameters",
    "resolve_recording_path",
]

#: The 8 bytes an MCAP file starts (and, when complete, ends) with.
MAGIC = b"\x89MCAP0\r\n"
#: Metadata record written by the sim node with every parameter, JSON-encoded values.
PARAMETERS_METADATA = "ftrm_ros.parameters"
ROS2_PROFILE = "ros2"

#: A Footer record: opcode (1), length (8), summary_start (8), summary_offset_start (8), crc (4).
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4


class RecordingFileError(Exception):
    """The file cannot be read as a recording; ``str(err)`` is one line that names the file."""


def resolve_recording_path(path: "str | os.PathLike[str]") -> Path:
    """The ``.mcap`` file meant by ``path``: the file itself, or the only ``.mcap`` in a folder
    (a rosbag2 bag folder). Raises :class:`RecordingFileError` otherwise."""
    p = Path(os.fspath(path)).expanduser()
    if p.is_dir():
        found = sorted(p.glob("*.mcap"))
        if len(found) != 1:
            what = "no .mcap file" if not found else f"{len(found)} .mcap files"
            raise RecordingFileError(f"{p} is a folder with {what}; give the .mcap file")
        return found[0]
    if not p.exists():
        raise RecordingFileError(f"{p}: no such file")
    return p


@dataclass
class ReadStats:
    """What one pass over the messages read (complete counts only after a full pass)."""

    messages: int = 0
    first_log_time: Optional[int] = None
    last_log_time: Optional[int] = None


class McapRecording:
    """An MCAP file opened for reading; see the module docstring. Use as a context manager or
    call :meth:`close` (each :meth:`messages` pass opens its own file handle, so passes may be
    repeated, e.g. to loop).

    Attributes: ``path``, ``header`` (``mcap.records.Header``: ``profile``, ``library``),
    ``summary`` (``mcap.summary.Summary`` or ``None``), ``truncated`` (no usable footer/summary,
    or a read error before the end), ``tail_error`` (why reading stopped early, or ``None``),
    ``channels`` / ``schemas`` (id → record, as known so far), ``metadata`` (name → dict, as
    known so far), ``last_pass`` (:class:`ReadStats` of the latest message pass).
    """

    def __init__(self, path: "str | os.PathLike[str]"):
        self.path = resolve_recording_path(path)
        self.summary = None
        self.truncated = False
        self.tail_error: Optional[str] = None
        self.channels: Dict[int, Channel] = {}
        self.schemas: Dict[int, Schema] = {}
        self.metadata: Dict[str, Dict[str, str]] = {}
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
                else:
                    self._read_summary(f)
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

    def _read_summary(self, f) -> None:
        try:
            f.seek(0)
            reader = SeekingReader(f)
            summary = reader.get_summary()
        except Exception as exc:  # footer or summary damaged: stream instead
            self.truncated = True
            self.tail_error = f"unreadable summary section ({_describe(exc)})"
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

    def __enter__(self) -> "McapRecording":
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

    def schema_of(self, channel: Channel) -> Optional[Schema]:
        return self.schemas.get(channel.schema_id) if channel.schema_id else None

    def type_name(self, channel: Channel) -> str:
        """The channel's ``pkg/msg/Type`` (its schema name), or ``""`` without a schema."""
        schema = self.schema_of(channel)
        return schema.name if schema is not None else ""

    def topics(self) -> Dict[str, Channel]:
        """Topic name → channel (the first channel of a topic wins)."""
        out: Dict[str, Channel] = {}
        for cid in sorted(self.channels):
            out.setdefault(self.channels[cid].topic, self.channels[cid])
        return out

    def message_counts(self) -> Optional[Dict[str, int]]:
        """Messages per topic from the summary statistics (complete files), else ``None``."""
        if self.summary is None or self.summary.statistics is None:
            return None
        counts: Dict[str, int] = {}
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
        try:
            with open(self.path, "rb") as f:
                for record in StreamReader(f, skip_magic=False).records:
                    if self._note(record) or isinstance(record, (Message, DataEnd, Footer)):
                        break
        except Exception as exc:
            self.truncated = True
            self.tail_error = _describe(exc)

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

    def messages(self, topics: Optional[Iterable[str]] = None, start_ns: Optional[int] = None,
                 end_ns: Optional[int] = None, log_time_order: bool = True) -> Iterator[Tuple[Channel, Message]]:
        """Yield ``(channel, message)`` with ``start_ns <= log_time <= end_ns`` (both inclusive,
        either optional) on ``topics`` (all when ``None``).

        Complete files: in log-time order (ties in file order), or in file order with
        ``log_time_order=False`` (cheaper; the same order for ftrm_ros recordings, whose log times
        never decrease). Streamed files: always in file order;
        reading stops quietly at the first unreadable record (``truncated``/``tail_error`` are
        set then). :attr:`last_pass` counts what was yielded.
        """
        wanted = None if topics is None else frozenset(topics)
        stats = self.last_pass = ReadStats()
        source = self._indexed_messages(wanted, start_ns, end_ns, log_time_order) if self.indexed \
            else self._streamed_messages(wanted, start_ns, end_ns)
        for channel, message in source:
            stats.messages += 1
            if stats.first_log_time is None:
                stats.first_log_time = message.log_time
            stats.last_log_time = message.log_time
            yield channel, message

    def _indexed_messages(self, wanted, start_ns, end_ns, log_time_order):
        with open(self.path, "rb") as f:
            reader = SeekingReader(f)
            iterator = reader.iter_messages(
                topics=None if wanted is None else sorted(wanted), log_time_order=log_time_order,
                starting_at=start_ns, ending_before=None if end_ns is None else end_ns + 1)
            while True:
                try:
                    _schema, channel, message = next(iterator)
                except StopIteration:
                    return
                except Exception as exc:  # a damaged chunk inside a complete file
                    self.truncated = True
                    self.tail_error = f"damaged chunk ({_describe(exc)})"
                    return
                yield channel, message

    def _streamed_messages(self, wanted, start_ns, end_ns):
        with open(self.path, "rb") as f:
            records = iter(StreamReader(f, skip_magic=False).records)
            in_data = True
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    return
                except Exception as exc:
                    self.truncated = True
                    self.tail_error = _describe(exc)
                    return
                if isinstance(record, Footer):
                    return
                if isinstance(record, DataEnd):
                    in_data = False  # the summary section repeats schemas/channels: no messages
                    continue
                if not self._note(record) or not in_data:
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


def qos_from_offered_profiles(text: Optional[str]) -> Tuple[Any, Optional[str]]:
    """The publisher QoS for replaying a topic from its recorded ``offered_qos_profiles``
    (rosbag2's YAML list of the recorded publishers' profiles); returns ``(QoSProfile, note)``
    with ``note`` a reason when the default had to be used or offers were mixed.

    Like ``ros2 bag play``: reliability ``reliable`` if every offer is reliable, ``best_effort``
    if any is (so every recorded subscriber pattern still matches); durability
    ``transient_local`` only if every offer is; ``keep_all`` history if every offer is, else
    ``keep_last`` with the largest recorded depth. Default (missing/unreadable metadata):
    reliable, volatile, keep-last 10. Deadline, lifespan and liveliness are not applied.
    """
    import yaml
    from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile,
                           QoSReliabilityPolicy)
    default = QoSProfile(depth=_DEFAULT_DEPTH, reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.VOLATILE, history=QoSHistoryPolicy.KEEP_LAST)
    if not text:
        return default, "no offered_qos_profiles recorded"
    try:
        offers = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        return default, f"unreadable offered_qos_profiles ({type(exc).__name__})"
    if isinstance(offers, dict):
        offers = [offers]
    if not isinstance(offers, list) or not offers or not all(isinstance(o, dict) for o in offers):
        return default, "offered_qos_profiles is not a list of profiles"

    def names(key: str) -> List[str]:
        return [str(o.get(key, "")).strip().lower() for o in offers]

    note = None
    reliability = names("reliability")
    if all(r == "reliable" for r in reliability):
        rel = QoSReliabilityPolicy.RELIABLE
    elif any(r == "best_effort" for r in reliability):
        rel = QoSReliabilityPolicy.BEST_EFFORT
        if len(set(reliability)) > 1:
            note = "mixed reliability offers: replaying best_effort"
    elif all(r == "system_default" for r in reliability):
        rel = QoSReliabilityPolicy.SYSTEM_DEFAULT
    else:
        rel = QoSReliabilityPolicy.RELIABLE
    durability = names("durability")
    if all(d == "transient_local" for d in durability):
        dur = QoSDurabilityPolicy.TRANSIENT_LOCAL
    elif all(d == "system_default" for d in durability):
        dur = QoSDurabilityPolicy.SYSTEM_DEFAULT
    else:
        dur = QoSDurabilityPolicy.VOLATILE
        if "transient_local" in durability:
            note = "mixed durability offers: replaying volatile"
    history = names("history")
    depths = []
    for offer in offers:
        try:
            depths.append(int(offer.get("depth", 0)))
        except (TypeError, ValueError):
            pass
    depth = max([d for d in depths if d > 0], default=_DEFAULT_DEPTH)
    if all(h == "keep_all" for h in history):
        return QoSProfile(history=QoSHistoryPolicy.KEEP_ALL, depth=depth, reliability=rel,
                          durability=dur), note
    return QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=depth, reliability=rel,
                      durability=dur), note


def recorded_parameters(metadata: Dict[str, Dict[str, str]]) -> Optional[Dict[str, Any]]:
    """The sim's parameters at start from the ``ftrm_ros.parameters`` metadata record (values
    JSON-decoded; a value that is not JSON is kept as its string), or ``None`` without it."""
    record = metadata.get(PARAMETERS_METADATA)
    if record is None:
        return None
    out: Dict[str, Any] = {}
    for key, value in record.items():
        try:
            out[key] = json.loads(value)
        except (TypeError, ValueError):
            out[key] = value
    return out
