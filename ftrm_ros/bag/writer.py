"""Record ROS 2 messages to an MCAP file laid out the way rosbag2's MCAP storage plugin writes it.

What a file written by :class:`McapRecorder` contains (rosbag2 Jazzy, ``rosbag2_storage_mcap``
``MCAPStorage::create_topic`` / ``write`` / ``update_metadata``, and ``rosbag2_cpp``
``LocalMessageDefinitionSource``):

- header profile ``ros2``;
- one Schema per message type, named ``pkg/msg/Type``, encoding ``ros2msg``, whose text is the
  type's ``.msg`` file followed by every transitive dependency once (a line of 80 ``=``, a line
  ``MSG: pkg/Type``, then that type's ``.msg``) -- see :func:`message_definition`;
- one Channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles`` (rosbag2's
  metadata-version-9 YAML for a list of QoS profiles, see :func:`offered_qos_profiles_yaml`) and
  ``topic_type_hash`` (the ``RIHS01_...`` type description hash, see
  :func:`type_description_hash`);
- Message records with the CDR bytes of ``rclpy.serialization.serialize_message`` (or the rows
  of :mod:`ftrm_ros.bag.cdr`, given to :meth:`McapRecorder.write_rows`), ``log_time`` = the
  caller's simulation time [ns], ``publish_time`` = wall-clock time [ns] when
  :meth:`McapRecorder.write` (or ``write_rows``, one time for its whole batch) was called,
  ``sequence`` = a per-topic count of the messages handed to ``write`` / ``write_rows``
  (starting at 1, dropped ones included), so a gap in the sequence shows where messages were
  dropped;
- at close, a Metadata record named ``rosbag2`` holding ``serialized_metadata``: the YAML of
  rosbag2's ``BagMetadata`` (version 9, ``storage_identifier: mcap``, ``ros_distro``), which is
  what ``ros2 bag info`` / ``ros2 bag play`` read back from a single ``.mcap`` file;
- chunks compressed with zstd, chunk/data/summary CRCs, message indexes, and a summary section
  (repeated schemas and channels, statistics, chunk and metadata indexes, summary offsets).

The records are written by :mod:`ftrm_ros.bag.chunks` (numpy-built Message records, mcap's own
record classes for the rest). Schema and Channel records are written to the data section when the
topic is added, outside chunks.

Deviations from rosbag2, on purpose: rosbag2's default writer options are *uncompressed* chunks
without chunk CRCs (here: zstd and CRCs, as requested for this project); the ``rosbag2`` metadata
record is written once, at close (rosbag2 writes it at open and again at close); ``wstring`` is
treated as a primitive when collecting dependencies (rosbag2's list lacks it and would fall back to
IDL); there is no IDL fallback (every interface installed here ships a ``.msg`` file).

Real-time use. :meth:`McapRecorder.write` and :meth:`McapRecorder.write_rows` only append to a
bounded in-memory queue (a ``collections.deque``, under a short lock that only callers take; no
I/O, no serialisation, no copy of the rows) and return at once; the bound counts messages, and
what does not fit is counted in :attr:`McapRecorder.messages_dropped` instead of blocking or
growing memory. A background thread serialises message objects (in slices, with a 0.2 ms sleep
between them so that it hands the GIL back to the real-time loop, see ``McapRecorder._drain``; no
pauses while closing or when the queue is over half full), holds the messages, and writes them as
chunks in log-time order: whenever it holds more than ``chunk_size_bytes`` of complete batches
(whole chunks only; the remainder waits), and everything it holds every ``flush_period_s``.

Log-time order. Within what it writes at once the writer sorts by log time (equal log times: by
topic in :meth:`McapRecorder.add_topic` order, then in hand-over order), so callers may hand
messages over in any order *within a batch*; it never writes part of a batch. A batch is one
``write`` or ``write_rows`` call, or all the calls (from any thread) made inside one
``with recorder.batch():`` block. The rule: **hand batches over in non-decreasing log-time order
-- no message of a batch earlier than a message of a batch handed over before it.** Then the log
times in the file never decrease, within chunks or across them, whatever the flush timing.
A caller that hands over one block of simulated time after another, one ``write_rows`` per topic
plus single ``write`` s for the rarer topics, wraps each block in ``recorder.batch()`` (the
``write_rows`` calls of a block go back in time from one topic to the next, so a flush between two
of them could otherwise split the block). A message that breaks the rule is still written, out of
order, and counted in :attr:`McapRecorder.messages_out_of_order`.

Crash safety: the background thread writes everything it holds (from complete batches) at least
every ``flush_period_s``, each chunk with one ``write`` to an unbuffered file descriptor, so a
process killed with SIGKILL leaves a file that a streaming reader (``mcap.reader.make_reader`` on
a non-seekable stream, or ``mcap.stream_reader.StreamReader``) reads up to about
``flush_period_s`` before the kill (plus a ``batch()`` block still open then), ending at a record
boundary (or, rarely, in one record cut short). Iterate such a file with
``iter_messages(log_time_order=False)`` -- the default ``log_time_order=True`` of the
non-seeking reader loads everything before yielding anything, so the error at the truncated tail
would come first -- and stop at the ``EndOfFile`` (or other error) it raises at the tail. Data
handed to the kernel survives the death of the process, not a power cut: the file is
``fsync``-ed only at close.

I/O errors (a full disk ``ENOSPC``, a file size limit ``EFBIG``, ``EIO``, ...) never reach the
caller's thread: the background thread stores a :class:`RecordingError` in
:attr:`McapRecorder.error`, calls the optional ``on_error`` callback, cuts the file back to the end
of the last complete write (so it ends exactly at a record boundary), and stops recording; later
``write`` calls count as dropped. What was written before stays readable by a streaming reader
(the file has no summary then; ``mcap recover`` can add one).
"""
from __future__ import annotations

import atexit
import collections
import errno
import itertools
import json
import operator
import os
import re
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from datetime import datetime
from functools import cache
from pathlib import Path
from typing import Any, Union

import numpy as np
import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from mcap.writer import LIBRARY_IDENTIFIER
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSLivelinessPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)
from rclpy.serialization import serialize_message

from ftrm_ros.bag.chunks import DEFAULT_CHUNK_SIZE, MESSAGE_RECORD_OVERHEAD, BulkWriter, MessageBatch

__all__ = [
    "DefinitionNotFoundError",
    "McapRecorder",
    "RecordingError",
    "message_definition",
    "message_type_name",
    "offered_qos_profiles_yaml",
    "resolve_output_path",
    "type_description_hash",
]

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
STORAGE_IDENTIFIER = "mcap"
#: rosbag2 ``BagMetadata::version`` in Jazzy (9: QoS policies as strings, QoS lists as YAML lists).
BAG_METADATA_VERSION = 9
#: Used for ``ros_distro`` when the ``ROS_DISTRO`` environment variable is not set (the PyPI wheels
#: do not set it).
DEFAULT_ROS_DISTRO = "jazzy"
#: Name of the metadata record rosbag2 reads back (``MCAPStorage::read_metadata``).
ROSBAG2_METADATA_NAME = "rosbag2"
DEFINITION_DELIMITER = "=" * 80 + "\n"
FILE_NAME_PREFIX = "ftrm_"
FILE_EXTENSION = ".mcap"

PathLike = Union[str, "os.PathLike[str]"]


# --------------------------------------------------------------------------------------------
# Output path
# --------------------------------------------------------------------------------------------

def _make_folder(folder: Path) -> None:
    """Create ``folder`` and its parents if missing; an error names the path that failed."""
    if folder.is_dir():
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise type(err)(err.errno, f"cannot create the recording folder ({err.strerror})",
                        str(err.filename or folder)) from None


def resolve_output_path(path: PathLike, now: datetime | None = None) -> Path:
    """Return the absolute path of the MCAP file to create for the user-given ``path``.

    - ``path`` names an existing folder, or ends in ``/``: the file is
      ``<folder>/ftrm_YYYYmmdd_HHMMSS.mcap`` (local time ``now``, default: the current time); if
      that name is taken, ``_1``, ``_2``, ... is appended to the stem (never overwritten).
    - otherwise ``path`` names the file; ``.mcap`` is appended unless it already ends so (like
      rosbag2 does). An existing file is never overwritten: :class:`FileExistsError`.

    Missing folders are created (with their parents, as ``ros2 bag record -o`` does); where that
    fails, the :class:`OSError` of the failing ``mkdir`` (e.g. :class:`PermissionError`,
    :class:`NotADirectoryError` below a file) names the path. A folder without write permission
    (or on a read-only file system) raises :class:`PermissionError`. ``~`` is expanded. The check
    is advisory: :class:`McapRecorder` creates the file with ``O_EXCL``.
    """
    raw = os.fspath(path)
    if not raw:
        raise ValueError("recording path is empty")
    given = Path(raw).expanduser()
    if raw.endswith(("/", os.sep)) or given.is_dir():
        folder = given
        _make_folder(folder)
        stamp = (now if now is not None else datetime.now()).strftime("%Y%m%d_%H%M%S")
        target = folder / f"{FILE_NAME_PREFIX}{stamp}{FILE_EXTENSION}"
        for counter in itertools.count(1):
            if not os.path.lexists(target):
                break
            target = folder / f"{FILE_NAME_PREFIX}{stamp}_{counter}{FILE_EXTENSION}"
    else:
        target = given if given.suffix.lower() == FILE_EXTENSION else given.with_name(
            given.name + FILE_EXTENSION)
        if os.path.lexists(target):
            raise FileExistsError(errno.EEXIST, "refusing to overwrite existing file", str(target))
        folder = target.parent
        _make_folder(folder)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, "recording folder is not writable", str(folder))
    return target.absolute()


# --------------------------------------------------------------------------------------------
# Message types: names, definitions (schemas), type hashes, QoS
# --------------------------------------------------------------------------------------------

class DefinitionNotFoundError(LookupError):
    """No installed ``.msg`` file (or type description) for a message type name."""


def message_type_name(msg_class: type) -> str:
    """``pkg/msg/Type`` of a rosidl-generated Python message class (e.g. ``std_msgs/msg/String``).

    The generated module is ``<pkg>.msg._<type>``, the class is ``<Type>``.
    """
    parts = getattr(msg_class, "__module__", "").split(".")
    if len(parts) < 3 or parts[1] != "msg" or not hasattr(type(msg_class), "_TYPE_SUPPORT"):
        raise TypeError(f"{msg_class!r} is not a ROS 2 message class (rosidl-generated)")
    return f"{parts[0]}/{parts[1]}/{msg_class.__name__}"


_ROS_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_NAME_WITH_NAMESPACE = re.compile(rf"^({_ROS_NAME})/({_ROS_NAME})/({_ROS_NAME})$")
_TYPE_NAME_WITHOUT_NAMESPACE = re.compile(rf"^({_ROS_NAME})/({_ROS_NAME})$")
# rosbag2_cpp local_message_definition_source.cpp MSG_FIELD_TYPE_REGEX: the field type at the start
# of a line ("foo_msgs/Bar" in "foo_msgs/Bar[] bar"); comment lines never match.
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
# rosbag2's PRIMITIVE_TYPES, plus "wstring" (see the module docstring).
_PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring"})
_MAX_DEFINITION_DEPTH = 50  # ROSBAG2_CPP_LOCAL_MESSAGE_DEFINITION_SOURCE_MAX_RECURSION_DEPTH


def _split_type_name(type_name: str) -> tuple[str, str, str]:
    """``(package, namespace, Type)`` from ``pkg/msg/Type`` or ``pkg/Type`` (namespace ``msg``)."""
    match = _TYPE_NAME_WITH_NAMESPACE.match(type_name)
    if match:
        return match.group(1), match.group(2), match.group(3)
    match = _TYPE_NAME_WITHOUT_NAMESPACE.match(type_name)
    if match:
        return match.group(1), "msg", match.group(2)
    raise ValueError(f"invalid message type name {type_name!r} (expected pkg/msg/Type)")


def _interface_file(type_name: str, extension: str) -> Path:
    package, namespace, name = _split_type_name(type_name)
    try:
        share = get_package_share_directory(package)
    except (PackageNotFoundError, ValueError) as exc:
        raise DefinitionNotFoundError(
            f"no definition for {type_name!r}: package {package!r} is not in the ament index "
            f"(is AMENT_PREFIX_PATH set?)") from exc
    path = Path(share) / namespace / f"{name}{extension}"
    if not path.is_file():
        raise DefinitionNotFoundError(f"no definition for {type_name!r}: {path} does not exist")
    return path


@cache
def _msg_file_text(type_name: str) -> str:
    # Bytes as installed (rosbag2 reads the file unmodified; no newline translation).
    return _interface_file(type_name, ".msg").read_bytes().decode("utf-8")


def _msg_dependencies(text: str, package: str) -> list[str]:
    """Field types of a ``.msg`` text that are not primitives, qualified and sorted
    (rosbag2: ``parse_msg_dependencies`` into a ``std::set<std::string>``)."""
    found = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVE_TYPES:
            continue
        found.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(found)


@cache
def message_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` as rosbag2 stores it in a Schema.

    Implements ``rosbag2_cpp::LocalMessageDefinitionSource::get_full_text`` for ``.msg`` files:
    the type's ``.msg`` text, then, depth first in sorted order, each dependency not yet seen as
    ``"\\n" + "=" * 80 + "\\n" + "MSG: " + dep + "\\n" + dep's .msg text``, where ``dep`` is written
    the way the field type names it (``std_msgs/Header``; same-package types get the package
    prefixed). Texts are read from ``share/<pkg>/msg/<Type>.msg`` via the ament index.

    ``type_name`` is ``pkg/msg/Type`` or ``pkg/Type``. Raises :class:`DefinitionNotFoundError`.
    """
    seen = set()

    def append_recursive(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"reached max recursion depth resolving definition of {type_name}")
        text = _msg_file_text(name)
        result = text
        for dependency in _msg_dependencies(text, _split_type_name(name)[0]):
            if dependency not in seen:
                seen.add(dependency)
                result += "\n" + DEFINITION_DELIMITER + f"MSG: {dependency}\n"
                result += append_recursive(dependency, depth - 1)
        return result

    return append_recursive(type_name, _MAX_DEFINITION_DEPTH)


@cache
def type_description_hash(type_name: str) -> str:
    """The ``RIHS01_<sha256>`` type description hash of ``type_name`` (REP 2016), read from the
    ``share/<pkg>/msg/<Type>.json`` type description that rosidl installs beside the ``.msg``.
    rosbag2 stores the publisher's hash, which is this value, as ``topic_type_hash``."""
    package, namespace, name = _split_type_name(type_name)
    full_name = f"{package}/{namespace}/{name}"
    description = json.loads(_interface_file(type_name, ".json").read_text(encoding="utf-8"))
    for entry in description.get("type_hashes", []):
        if entry.get("type_name") == full_name:
            return str(entry["hash_string"])
    raise DefinitionNotFoundError(f"no type hash for {full_name!r} in its .json type description")


# rmw/qos_string_conversions.h names (rmw_qos_*_policy_to_str); rosbag2 writes "unknown" for
# UNKNOWN (rosbag2_storage qos.cpp, YAML::convert<rmw_qos_*_policy_t>::encode, version >= 9).
_HISTORY_NAMES = {
    QoSHistoryPolicy.SYSTEM_DEFAULT: "system_default",
    QoSHistoryPolicy.KEEP_LAST: "keep_last",
    QoSHistoryPolicy.KEEP_ALL: "keep_all",
    QoSHistoryPolicy.UNKNOWN: "unknown",
}
_RELIABILITY_NAMES = {
    QoSReliabilityPolicy.SYSTEM_DEFAULT: "system_default",
    QoSReliabilityPolicy.RELIABLE: "reliable",
    QoSReliabilityPolicy.BEST_EFFORT: "best_effort",
    QoSReliabilityPolicy.UNKNOWN: "unknown",
    QoSReliabilityPolicy.BEST_AVAILABLE: "best_available",
}
_DURABILITY_NAMES = {
    QoSDurabilityPolicy.SYSTEM_DEFAULT: "system_default",
    QoSDurabilityPolicy.TRANSIENT_LOCAL: "transient_local",
    QoSDurabilityPolicy.VOLATILE: "volatile",
    QoSDurabilityPolicy.UNKNOWN: "unknown",
    QoSDurabilityPolicy.BEST_AVAILABLE: "best_available",
}
_LIVELINESS_NAMES = {
    QoSLivelinessPolicy.SYSTEM_DEFAULT: "system_default",
    QoSLivelinessPolicy.AUTOMATIC: "automatic",
    QoSLivelinessPolicy.MANUAL_BY_TOPIC: "manual_by_topic",
    QoSLivelinessPolicy.UNKNOWN: "unknown",
    QoSLivelinessPolicy.BEST_AVAILABLE: "best_available",
}


def _rmw_time(duration: Any) -> dict[str, int]:
    """``rmw_time_t`` as rosbag2 writes it: ``{sec, nsec}`` of a duration in nanoseconds
    (rclpy's ``Infinite`` is INT64_MAX ns = RMW_DURATION_INFINITE {9223372036, 854775807};
    0 ns = RMW_DURATION_UNSPECIFIED)."""
    nanoseconds = int(duration.nanoseconds)
    return {"sec": nanoseconds // 1_000_000_000, "nsec": nanoseconds % 1_000_000_000}


def _qos_profile_dict(qos: QoSProfile) -> dict[str, Any]:
    """One QoS profile as rosbag2 Jazzy encodes it (rosbag2_storage qos.cpp,
    ``YAML::convert<rclcpp::QoS>::encode`` with version 9): keys in this order."""
    return {
        "history": _HISTORY_NAMES[QoSHistoryPolicy(qos.history)],
        "depth": int(qos.depth),
        "reliability": _RELIABILITY_NAMES[QoSReliabilityPolicy(qos.reliability)],
        "durability": _DURABILITY_NAMES[QoSDurabilityPolicy(qos.durability)],
        "deadline": _rmw_time(qos.deadline),
        "lifespan": _rmw_time(qos.lifespan),
        "liveliness": _LIVELINESS_NAMES[QoSLivelinessPolicy(qos.liveliness)],
        "liveliness_lease_duration": _rmw_time(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


#: libyaml's emitter when PyYAML has it (5x faster than the pure-Python one, the same text for
#: the plain keys, numbers and strings written here), else the pure-Python one.
_YAML_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def _dump_yaml(data: Any) -> str:
    # Block style with keys in insertion order, like yaml-cpp's YAML::Dump, and no trailing newline.
    return yaml.dump(data, Dumper=_YAML_DUMPER, sort_keys=False, default_flow_style=False,
                     width=1 << 30).rstrip("\n")


def offered_qos_profiles_yaml(profiles: Sequence[QoSProfile]) -> str:
    """The ``offered_qos_profiles`` channel-metadata string of rosbag2 Jazzy
    (``rosbag2_storage::serialize_rclcpp_qos_vector(profiles, 9)``): a YAML list with one map per
    profile: ``history``, ``depth``, ``reliability``, ``durability``, ``deadline``, ``lifespan``,
    ``liveliness``, ``liveliness_lease_duration``, ``avoid_ros_namespace_conventions``; policies
    as rmw's lower-case names, durations as ``{sec, nsec}``."""
    return _dump_yaml([_qos_profile_dict(profile) for profile in profiles])


# --------------------------------------------------------------------------------------------
# Recorder
# --------------------------------------------------------------------------------------------

class RecordingError(RuntimeError):
    """Recording stopped because writing the file failed; ``__cause__`` is the ``OSError``."""

    def __init__(self, message: str, path: Path, errno_: int | None):
        super().__init__(message)
        self.path = path
        self.errno = errno_


class _FileSink:
    """The output stream given to :class:`ftrm_ros.bag.chunks.BulkWriter`: an unbuffered file descriptor.

    Every ``write`` is written completely (``os.write`` until done) before returning, so whatever
    the writer has emitted is in the kernel, i.e. survives a SIGKILL. ``committed`` is the file
    position at the end of the last writer call that completed; :meth:`rollback` cuts the file back
    there, so a failed (partial) write never leaves half a record at the end.
    """

    def __init__(self, fd: int):
        self._fd = fd
        self.position = 0
        self.committed = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        size = len(view)
        offset = 0
        while offset < size:
            offset += os.write(self._fd, view[offset:])
        self.position += size
        return size

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        """Nothing is buffered in user space."""

    def commit(self) -> None:
        self.committed = self.position

    def rollback(self) -> None:
        os.ftruncate(self._fd, self.committed)
        self.position = self.committed

    def fsync(self) -> None:
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            os.close(fd)


class _Topic:
    """Per-topic state: ``msg_class``/``next_sequence`` are used by the callers' threads (the
    latter under the hand-over lock), the rest by the writer thread."""

    __slots__ = ("name", "msg_class", "type_name", "qos", "next_sequence", "channel_id", "written")

    def __init__(self, name: str, msg_class: type, type_name: str, qos: QoSProfile):
        self.name = name
        self.msg_class = msg_class
        self.type_name = type_name
        self.qos = qos
        self.next_sequence = 1  # unwrapped; the record holds it modulo 2**32
        self.channel_id = 0
        self.written = 0        # messages in chunks handed to the file


# Queue items (tuples; the first element tells the kind):
_REGISTER = object()  # (_REGISTER, _Topic)
_METADATA = object()  # (_METADATA, name, dict)
_ROWS = object()      # (_ROWS, _Topic, rows (N, size) uint8, log_times (N,) uint64, publish_time, first_sequence)
_OPEN = object()      # (_OPEN,): a batch() block starts
_CLOSE = object()     # (_CLOSE,): ... and ends
#                       (_Topic, msg or bytes, log_time, publish_time, sequence): one write()
_OPEN_ITEM = (_OPEN,)
_CLOSE_ITEM = (_CLOSE,)
_SEQUENCE_MASK = 0xFFFFFFFF


class _Singles:
    """Messages of one channel from single :meth:`McapRecorder.write` calls, collected on the
    writer thread until they are written."""

    __slots__ = ("channel_id", "data", "log_time", "publish_time", "sequence")

    def __init__(self, channel_id: int):
        self.channel_id = channel_id
        self.data: list[bytes] = []
        self.log_time: list[int] = []
        self.publish_time: list[int] = []
        self.sequence: list[int] = []

    def batch(self) -> MessageBatch:
        return MessageBatch.trusted(self.channel_id, self.data, np.array(self.log_time, dtype=np.uint64),
                                    np.array(self.publish_time, dtype=np.uint64),
                                    np.array(self.sequence, dtype=np.uint32))


class _Rows:
    """Consecutive ``write_rows`` batches of one channel and row size, with no single message of
    the channel between them: written as one batch (their rows concatenated), which is where
    :func:`ftrm_ros.bag.chunks.encode_chunks` puts them anyway (a channel's batches in hand-over
    order), in one copy instead of one a batch."""

    __slots__ = ("channel_id", "width", "parts")

    def __init__(self, batch: MessageBatch):
        self.channel_id = batch.channel_id
        self.width = batch.data.shape[1]
        self.parts = [batch]

    def batch(self) -> MessageBatch:
        parts = self.parts
        if len(parts) == 1:
            return parts[0]
        return MessageBatch.trusted(self.channel_id, np.concatenate([b.data for b in parts]),
                                    np.concatenate([b.log_time for b in parts]),
                                    np.concatenate([b.publish_time for b in parts]),
                                    np.concatenate([b.sequence for b in parts]))


class _Staging:
    """Messages taken off the queue and not yet written, as parts in hand-over order (a part is
    the :class:`_Rows` of consecutive ``write_rows`` batches of one channel, the
    :class:`_Singles` of one channel, or another batch), and the size of their Message records."""

    __slots__ = ("parts", "singles", "rows", "bytes")

    def __init__(self):
        self.parts: list[MessageBatch | _Singles | _Rows] = []
        self.singles: dict[int, _Singles] = {}  # the channel's last part, if it is _Singles
        self.rows: dict[int, _Rows] = {}        # the channel's last part, if it is _Rows
        self.bytes = 0

    def add_single(self, channel_id: int, data: bytes, log_time: int, publish_time: int,
                   sequence: int) -> None:
        singles = self.singles.get(channel_id)
        if singles is None:
            singles = self.singles[channel_id] = _Singles(channel_id)
            self.parts.append(singles)
            self.rows.pop(channel_id, None)  # later rows of the channel come after it
        singles.data.append(data)
        singles.log_time.append(log_time)
        singles.publish_time.append(publish_time)
        singles.sequence.append(sequence)
        self.bytes += MESSAGE_RECORD_OVERHEAD + len(data)

    def add_batch(self, batch: MessageBatch) -> None:
        self.bytes += batch.record_bytes()
        if batch.is_rows:
            self._add_rows(_Rows(batch))
        else:
            self._add_part(batch)

    def _add_rows(self, group: _Rows) -> None:
        last = self.rows.get(group.channel_id)
        if last is not None and last.width == group.width:
            last.parts.extend(group.parts)
        else:
            self._add_part(group)
            self.rows[group.channel_id] = group

    def _add_part(self, part: MessageBatch | _Singles | _Rows) -> None:
        self.parts.append(part)
        self.singles.pop(part.channel_id, None)  # later singles of the channel come after it
        self.rows.pop(part.channel_id, None)

    def extend(self, other: _Staging) -> None:
        for part in other.parts:
            if type(part) is _Rows:
                self._add_rows(part)
            else:
                self._add_part(part)
        self.singles = {}
        self.bytes += other.bytes

    def batches(self) -> list[MessageBatch]:
        return [part if type(part) is MessageBatch else part.batch() for part in self.parts]


class _Batch:
    """The context manager :meth:`McapRecorder.batch` returns (stateless, shared)."""

    __slots__ = ("_queue",)

    def __init__(self, queue: collections.deque):
        self._queue = queue

    def __enter__(self) -> None:
        self._queue.append(_OPEN_ITEM)

    def __exit__(self, exc_type, exc, traceback) -> None:
        self._queue.append(_CLOSE_ITEM)


class McapRecorder:
    """Records ROS 2 messages to an MCAP file in the background; see the module docstring.

    Use::

        recorder = McapRecorder("runs/")                       # -> runs/ftrm_YYYYmmdd_HHMMSS.mcap
        recorder.add_topic("/ftrm/tip", Vector3Stamped, qos)   # at set-up, once per topic
        recorder.write("/ftrm/tip", msg, sim_time_ns)          # in the loop: never blocks
        with recorder.batch():                                 # or a block of messages at once
            recorder.write_rows("/ftrm/tip", rows, stamps_ns)  # rows from ftrm_ros.bag.cdr
            recorder.write("/ftrm/events", data, t_ns)
        recorder.close()                                       # at shutdown: drains, finishes

    Thread safety: :meth:`write` and :meth:`write_rows` may be called from any thread; they take a
    short lock shared only by the callers (never held by the writer thread, never held during
    I/O) to number the messages and keep the queue bound exact. They take ownership of what they
    are given: ``msg`` is serialised later on the writer thread and ``rows`` is written from the
    caller's array (no copy), so do not modify either after passing it. :meth:`add_topic` and
    :meth:`write_metadata` are cheap too (they validate and enqueue) but belong to
    set-up/shutdown code: they raise on bad arguments. :meth:`close` is idempotent and also runs
    at interpreter exit.

    :param path: file or folder, see :func:`resolve_output_path`; the file is created at once
        (errors naming the path are raised here, in the caller's thread).
    :param flush_period_s: the writer writes every complete batch it holds (as chunks) at least
        this often, which bounds the data a SIGKILL can lose (plus what is queued).
    :param max_queue: messages (and set-up items) waiting for the writer thread; beyond it,
        ``write`` / ``write_rows`` drop.
    :param chunk_size_bytes: a chunk ends after the message that makes its uncompressed records
        exceed this; the writer also writes as soon as it holds more than this.
    :param on_error: called once, on the writer thread, with the :class:`RecordingError` when
        recording stops because of an I/O error (keep it short and thread-safe, e.g. a log call).
    :param custom_data: ``custom_data`` of the rosbag2 bag metadata (string keys and values).
    """

    _POLL_PERIOD_S = 0.02      # the writer thread wakes up at least this often
    _SLICE_COST = 256          # work between two GIL-releasing pauses: 8 serialisations ...
    _SERIALISE_COST = 32       # ... (each costs this), or 256 other queue items
    _SLICE_PAUSE_S = 0.0002    # see _drain
    _PAUSE_EVERY_S = 0.0003    # see _pause

    def __init__(self, path: PathLike, *, flush_period_s: float = 1.0, max_queue: int = 20_000,
                 chunk_size_bytes: int = DEFAULT_CHUNK_SIZE,
                 on_error: Callable[[RecordingError], None] | None = None,
                 custom_data: Mapping[str, str] | None = None):
        if not flush_period_s > 0:
            raise ValueError(f"flush_period_s must be > 0, got {flush_period_s!r}")
        if max_queue < 1:
            raise ValueError(f"max_queue must be >= 1, got {max_queue!r}")
        if chunk_size_bytes < 0:
            raise ValueError(f"chunk_size_bytes must be >= 0, got {chunk_size_bytes!r}")
        self._custom_data = _string_dict(custom_data or {}, "custom_data")
        self._path = resolve_output_path(path)
        self._fd = _create_file(self._path)
        self._sink = _FileSink(self._fd)
        self._flush_period_s = float(flush_period_s)
        self._max_queue = int(max_queue)
        self._wake_threshold = max(1, self._max_queue // 2)
        self._on_error = on_error
        self._queue: collections.deque[tuple] = collections.deque()
        self._batch = _Batch(self._queue)
        self._topics: dict[str, _Topic] = {}
        self._accepting = True
        self._closed = False
        self._close_lock = threading.Lock()
        self._hand_lock = threading.Lock()   # callers only: sequence numbers, queue bound
        self._drop_lock = threading.Lock()
        self._handed = 0   # queue items' messages (and set-up items) appended; under _hand_lock
        self._taken = 0    # ... taken off by the writer thread (written by it alone)
        self._dropped = 0
        self._written = 0
        self._held = 0     # messages taken off the queue, not yet in the file
        self._out_of_order = 0
        self._max_written_log_time: int | None = None
        self._error: RecordingError | None = None
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._schema_ids: dict[str, int] = {}
        self._channel_topics: list[_Topic] = []   # index: channel id - 1
        self._staged = _Staging()    # complete batches
        self._open = _Staging()      # inside batch() blocks not closed yet
        self._depth = 0              # batch() blocks open, as seen in the queue
        self._last_pause = time.perf_counter()
        try:
            self._writer = BulkWriter(self._sink, chunk_size=int(chunk_size_bytes))
            self._writer.start(profile=PROFILE, library=f"ftrm_ros.bag.writer; {LIBRARY_IDENTIFIER}")
            self._sink.commit()
        except OSError as exc:
            self._sink.close()
            try:
                os.unlink(self._path)  # created above, holds nothing useful
            except OSError:
                pass
            raise OSError(exc.errno, f"cannot write MCAP header: {exc.strerror}",
                          str(self._path)) from exc
        self._next_flush = time.monotonic() + self._flush_period_s
        self._thread = threading.Thread(target=self._run, name="ftrm-mcap-writer", daemon=True)
        self._thread.start()
        atexit.register(self.close)

    # ---- caller API -------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The file being written."""
        return self._path

    @property
    def messages_written(self) -> int:
        """Messages in chunks already handed to the file (what a crash now would keep)."""
        return self._written

    @property
    def messages_dropped(self) -> int:
        """Messages passed to :meth:`write` / :meth:`write_rows` that are not (and will not be) in
        the file: queue full, recorder closed or failed, or lost in a chunk that failed to write."""
        return self._dropped

    @property
    def messages_queued(self) -> int:
        """Messages (and set-up items) waiting for the writer thread."""
        return self._handed - self._taken

    @property
    def max_queue(self) -> int:
        """The queue bound (``max_queue``): a caller that must not lose messages (a run as fast as
        possible) can wait while ``messages_queued`` is close to it."""
        return self._max_queue

    @property
    def messages_out_of_order(self) -> int:
        """Messages written with a log time earlier than a message already in the file: 0 as long
        as callers keep the hand-over rule (module docstring, "Log-time order")."""
        return self._out_of_order

    @property
    def bytes_written(self) -> int:
        """Size of the file so far [bytes]."""
        return self._sink.position

    @property
    def error(self) -> RecordingError | None:
        """Why recording stopped early, or ``None``."""
        return self._error

    @property
    def closed(self) -> bool:
        return self._closed

    def add_topic(self, topic: str, msg_class: type, qos: QoSProfile) -> None:
        """Declare a topic before writing to it: its message class and the QoS profile its
        publisher offers (recorded as ``offered_qos_profiles``, which ``ros2 bag play`` uses).

        Resolves the schema text and type hash now, so an unknown type raises here
        (:class:`DefinitionNotFoundError`); a duplicate topic raises :class:`ValueError`.
        """
        if self._closed:
            raise RuntimeError(f"recorder for {self._path} is closed")
        if not isinstance(topic, str) or not topic:
            raise ValueError(f"topic must be a non-empty string, got {topic!r}")
        if not isinstance(qos, QoSProfile):
            raise TypeError(f"qos must be an rclpy.qos.QoSProfile, got {type(qos).__name__}")
        if topic in self._topics:
            raise ValueError(f"topic {topic!r} was already added")
        type_name = message_type_name(msg_class)
        message_definition(type_name)
        type_description_hash(type_name)
        offered_qos_profiles_yaml([qos])
        state = _Topic(topic, msg_class, type_name, qos)
        with self._hand_lock:
            self._queue.append((_REGISTER, state))  # before the topic becomes writable: FIFO order
            self._handed += 1
        self._topics[topic] = state
        self._wake.set()

    def _topic(self, topic: str) -> _Topic:
        state = self._topics.get(topic)
        if state is None:
            raise KeyError(f"topic {topic!r} was not added with add_topic()")
        return state

    def write(self, topic: str, msg: Any, log_time_ns: int) -> bool:
        """Queue ``msg`` for ``topic`` with ``log_time`` = ``log_time_ns`` (simulation time [ns],
        integer >= 0); returns whether it was queued (``False``: dropped and counted).

        ``msg`` is a message of the topic's class or its CDR bytes (``serialize_message``), so
        a caller that serialises once to publish can record the same bytes.

        Never blocks and never does I/O. Raises only for programming errors: an unknown topic
        (:class:`KeyError`), a message of another class (:class:`TypeError`), a bad time.

        A log time of 0 is valid MCAP, but some ``rosbags`` versions skip every chunk whose
        ``message_start_time`` is 0, i.e. the first ~``flush_period_s`` of a run whose clock
        starts at 0: a simulation clock starting above 0 avoids that.
        """
        state = self._topic(topic)
        if type(msg) is not state.msg_class and type(msg) is not bytes:
            raise TypeError(f"topic {topic!r} records {state.type_name}, "
                            f"got {type(msg).__module__}.{type(msg).__name__}")
        log_time_ns = operator.index(log_time_ns)
        if not 0 <= log_time_ns < 1 << 64:
            raise ValueError(f"log_time_ns must be in [0, 2**64), got {log_time_ns}")
        with self._hand_lock:
            sequence = state.next_sequence
            state.next_sequence = sequence + 1
            accepted = self._accepting and self._handed - self._taken < self._max_queue
            if accepted:
                self._queue.append((state, msg, log_time_ns, time.time_ns(), sequence & _SEQUENCE_MASK))
                self._handed += 1
                queued = self._handed - self._taken
        if not accepted:
            self._count_dropped(1)
            return False
        if queued > self._wake_threshold:
            self._wake.set()
        return True

    def write_rows(self, topic: str, rows: np.ndarray, log_times_ns: Any) -> int:
        """Queue N messages for ``topic`` at once: ``rows`` is an ``(N, size)`` ``uint8``
        C-contiguous array whose row i is the CDR payload of message i (what
        :mod:`ftrm_ros.bag.cdr` returns), ``log_times_ns`` their log times, ``(N,)`` integers
        >= 0 (simulation time [ns]). Returns how many were queued (the first ones).

        The same messages as N :meth:`write` calls with ``bytes(rows[i])``, in row order: each
        gets the next sequence number of the topic, all get the same ``publish_time`` (the wall
        clock now), and the file holds the same bytes either way. The queue bound counts
        messages: when fewer than N fit, the first ones that fit are queued and the rest are
        dropped and counted in :attr:`messages_dropped` (their sequence numbers stay unused, so
        the gap shows in the file), exactly as N single writes into the same queue would be;
        when the recorder is closed or failed, all N are dropped.

        Never blocks, never does I/O, does not copy ``rows`` (do not modify it afterwards).
        Raises for programming errors only: an unknown topic (:class:`KeyError`), rows that are
        not ``(N, size)`` uint8 (:class:`TypeError`) or not C-contiguous, log times of another
        shape or out of range (:class:`ValueError`), non-integer log times (:class:`TypeError`).
        """
        state = self._topic(topic)
        if not isinstance(rows, np.ndarray) or rows.dtype != np.uint8 or rows.ndim != 2:
            raise TypeError(f"topic {topic!r}: rows must be an (N, size) uint8 numpy array, got "
                            + (f"{rows.dtype} of shape {rows.shape}" if isinstance(rows, np.ndarray)
                               else type(rows).__name__))
        if not rows.flags.c_contiguous:
            raise ValueError(f"topic {topic!r}: rows must be C-contiguous")
        times = np.asarray(log_times_ns)
        if times.dtype.kind not in "iu":
            raise TypeError(f"topic {topic!r}: log_times_ns must be integer nanoseconds, "
                            f"got dtype {times.dtype}")
        count = rows.shape[0]
        if times.shape != (count,):
            raise ValueError(f"topic {topic!r}: log_times_ns has shape {times.shape}, "
                             f"expected ({count},) for {count} rows")
        if count == 0:
            return 0
        if times.dtype.kind == "i" and int(times.min()) < 0:
            raise ValueError(f"topic {topic!r}: log_times_ns must be >= 0, got {int(times.min())}")
        times = times.astype(np.uint64)  # a copy: the caller may reuse its array
        with self._hand_lock:
            first = state.next_sequence
            state.next_sequence = first + count
            accepted = min(count, max(0, self._max_queue - (self._handed - self._taken))) \
                if self._accepting else 0
            if accepted:
                if accepted < count:
                    rows, times = rows[:accepted], times[:accepted]
                self._queue.append((_ROWS, state, rows, times, time.time_ns(), first))
                self._handed += accepted
                queued = self._handed - self._taken
        if accepted < count:
            self._count_dropped(count - accepted)
        if accepted and queued > self._wake_threshold:
            self._wake.set()
        return accepted

    def batch(self) -> _Batch:
        """A context manager: the :meth:`write` / :meth:`write_rows` calls made inside it (on any
        thread) form one hand-over batch for the log-time order rule (module docstring): the
        writer never writes part of a batch, so within it calls may go back in log time (e.g. one
        ``write_rows`` per topic for the same 100 ms). Cheap (two queue markers), never blocks;
        blocks may nest. Keep them short: nothing handed over inside a block is written before
        the block ends (or the recorder closes)."""
        return self._batch

    def write_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add an MCAP Metadata record ``name`` with string keys and values (e.g. the scenario's
        parameters). Written soon by the writer thread, in order with the messages. The name
        ``rosbag2`` is reserved for the bag metadata written at close."""
        if self._closed:
            raise RuntimeError(f"recorder for {self._path} is closed")
        if not isinstance(name, str) or not name:
            raise ValueError(f"metadata name must be a non-empty string, got {name!r}")
        if name == ROSBAG2_METADATA_NAME:
            raise ValueError(f"metadata name {name!r} is reserved for the bag metadata")
        item = (_METADATA, name, _string_dict(data, f"metadata {name!r}"))
        with self._hand_lock:
            self._queue.append(item)
            self._handed += 1
        self._wake.set()

    def close(self) -> None:
        """Stop accepting messages, write everything queued, the ``rosbag2`` metadata record and
        the summary, ``fsync`` and close the file. Idempotent; blocks until the file is complete.
        Does not raise for I/O errors: check :attr:`error` (the context manager raises it)."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        self._accepting = False
        self._stop.set()
        self._wake.set()
        if threading.current_thread() is not self._thread:
            self._thread.join()
            self._discard_queue()  # writes that raced with the final drain or a failure
        atexit.unregister(self.close)

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, exc_type, exc, traceback) -> None:
        self.close()
        if exc_type is None and self._error is not None:
            raise self._error

    def __repr__(self) -> str:
        state = "failed" if self._error else ("closed" if self._closed else "open")
        return (f"<McapRecorder {str(self._path)!r} {state}: {self._written} written, "
                f"{self._dropped} dropped, {self.bytes_written} bytes>")

    # ---- writer thread ----------------------------------------------------------------------

    def _count_dropped(self, count: int) -> None:
        if count:
            with self._drop_lock:
                self._dropped += count

    def _run(self) -> None:
        try:
            while True:
                stopping = self._stop.is_set()
                self._drain()
                if time.monotonic() >= self._next_flush:
                    self._flush()
                if stopping:
                    break
                timeout = min(self._POLL_PERIOD_S, max(0.0, self._next_flush - time.monotonic()))
                self._wake.wait(timeout)
                self._wake.clear()
            self._finish()
        except Exception as exc:  # any failure stops recording; the caller's thread never sees it
            self._fail(exc)

    def _drain(self) -> None:
        """Take everything queued into the staging lists (serialising message objects), writing
        chunks whenever more than a chunk's worth of complete batches is staged; pause
        ``_SLICE_PAUSE_S`` after every ``_SLICE_COST`` of work, unless stopping or the queue is
        over half full (catching up).

        The pause hands the GIL back: Python threads share one, and a thread that wakes up (the
        real-time loop after its sleep) waits until the running thread releases it -- up to the
        5 ms switch interval. Serialising one message takes ~20-30 us, so a slice of 8 holds the
        GIL for ~0.2 ms; this caps the writer at ~15-20 k serialisations/s while yielding (the
        simulator produces ~5 k messages/s), and the catch-up/close path runs at full speed.
        Queue items of bytes or rows cost no serialisation (rows: O(1) per item, however many
        messages), and writing chunks is mostly numpy, zstd, CRC and ``os.write``, which release
        the GIL for large buffers.
        """
        queue = self._queue
        work = 0
        while queue:
            work += self._take(queue.popleft())
            if self._staged.bytes > self._writer.chunk_size:
                self._write_staged(full_chunks_only=True)
            if work >= self._SLICE_COST:
                work = 0
                self._end_slice()

    def _end_slice(self) -> None:
        """After a slice of ``_SLICE_COST`` work in :meth:`_drain`: flush when the flush period is
        over (the crash-loss bound under sustained load), then pause ``_SLICE_PAUSE_S`` unless
        stopping or the queue is above the wake threshold (catching up)."""
        if time.monotonic() >= self._next_flush:
            self._flush()  # keep the crash-loss bound under sustained load
        if not self._stop.is_set() and self.messages_queued <= self._wake_threshold:
            time.sleep(self._SLICE_PAUSE_S)

    def _take(self, item: tuple) -> int:
        """Apply one queue item (writer thread only) and return its work in ``_drain``'s units:
        rows go to the staging batches (the open group's while an ``_OPEN`` group is open, else
        the staged ones); ``_OPEN``/``_CLOSE`` nest groups, the outermost close moving the group to
        the staged batches; ``_REGISTER`` adds a channel; ``_METADATA`` writes what is staged, then
        the record; anything else is one message (bytes, or an object serialised here)."""
        kind = item[0]
        if kind is _ROWS:
            return self._take_rows(item)
        if kind is _OPEN:
            self._depth += 1
        elif kind is _CLOSE:
            if self._depth:
                self._depth -= 1
            if not self._depth and self._open.parts:
                self._staged.extend(self._open)
                self._open = _Staging()
        elif kind is _REGISTER:
            self._taken += 1
            self._register(item[1])
        elif kind is _METADATA:
            self._taken += 1
            self._write_staged(full_chunks_only=False)  # in order with the messages before it
            self._writer.add_metadata(item[1], item[2])
            self._sink.commit()
        else:
            return self._take_message(item)
        return 0

    def _take_rows(self, item: tuple) -> int:
        """Stage a ``_ROWS`` item (CDR rows of one channel, consecutive sequence numbers from
        ``first``, wrapped to 32 bits) as one trusted batch; work 1."""
        target = self._open if self._depth else self._staged
        _, state, rows, times, publish_time, first = item
        count = rows.shape[0]
        self._taken += count
        self._held += count
        sequence = (np.arange(first, first + count, dtype=np.int64) & _SEQUENCE_MASK).astype(np.uint32)
        target.add_batch(MessageBatch.trusted(state.channel_id, rows, times,
                                              np.full(count, publish_time, dtype=np.uint64), sequence))
        return 1

    def _take_message(self, item: tuple) -> int:
        """Stage one message item (state, msg, log_time, publish_time, sequence): bytes as they
        are (work 1), a message object serialised (work ``_SERIALISE_COST``)."""
        target = self._open if self._depth else self._staged
        state, msg, log_time, publish_time, sequence = item
        self._taken += 1
        self._held += 1
        if type(msg) is bytes:
            data = msg
            work = 1
        else:
            data = serialize_message(msg)
            work = self._SERIALISE_COST
        target.add_single(state.channel_id, data, log_time, publish_time, sequence)
        return work

    def _register(self, state: _Topic) -> None:
        schema_id = self._schema_ids.get(state.type_name)
        if schema_id is None:
            schema_id = self._writer.add_schema(
                name=state.type_name, encoding=SCHEMA_ENCODING,
                data=message_definition(state.type_name).encode("utf-8"))
            self._sink.commit()
            self._schema_ids[state.type_name] = schema_id
        state.channel_id = self._writer.add_channel(
            topic=state.name, message_encoding=MESSAGE_ENCODING, schema_id=schema_id,
            metadata={
                "offered_qos_profiles": offered_qos_profiles_yaml([state.qos]),
                "topic_type_hash": type_description_hash(state.type_name),
            })
        self._sink.commit()
        self._channel_topics.append(state)

    def _write_staged(self, *, full_chunks_only: bool) -> None:
        """Write the staged (complete) batches as chunks in log-time order; with
        ``full_chunks_only`` keep the messages that do not fill a chunk staged. Each chunk is one
        file write, committed and counted as written once it returned."""
        staged = self._staged
        if not staged.parts:
            return
        encoded = self._writer.encode(staged.batches(), full_chunks_only=full_chunks_only, pause=self._pause)
        rest = _Staging()
        for batch in encoded.rest:
            rest.add_batch(batch)
        self._staged = rest
        if not encoded.chunks:
            return
        if self._max_written_log_time is not None:  # messages earlier than the file's latest
            self._out_of_order += int(np.searchsorted(encoded.log_times, self._max_written_log_time))
        topics = self._channel_topics
        for chunk in encoded.chunks:
            self._pause()
            self._writer.write_chunk(chunk)
            self._sink.commit()
            for channel_id, count in chunk.channel_counts.items():
                topics[channel_id - 1].written += count
            self._held -= chunk.message_count
            self._written += chunk.message_count
            if self._max_written_log_time is None or chunk.message_end_time > self._max_written_log_time:
                self._max_written_log_time = chunk.message_end_time

    def _pause(self) -> None:
        """Between pieces of chunk-writing work: sleep ``_SLICE_PAUSE_S`` (handing the GIL to the
        real-time loop, see :meth:`_drain`) once ``_PAUSE_EVERY_S`` of work has passed since the
        last pause, unless stopping or the queue is over half full. Writing one second of the
        simulator's output then holds the GIL ~0.3-1 ms at a stretch instead of ~3 ms."""
        now = time.perf_counter()
        if now - self._last_pause >= self._PAUSE_EVERY_S:
            if not self._stop.is_set() and self.messages_queued <= self._wake_threshold:
                time.sleep(self._SLICE_PAUSE_S)
            self._last_pause = time.perf_counter()

    def _flush(self) -> None:
        self._write_staged(full_chunks_only=False)
        self._next_flush = time.monotonic() + self._flush_period_s

    def _finish(self) -> None:
        if self._open.parts:  # batch() blocks still open at close: written all the same
            self._staged.extend(self._open)
            self._open = _Staging()
        self._flush()
        self._writer.add_metadata(ROSBAG2_METADATA_NAME, {
            "serialized_metadata": self._bag_metadata_yaml()})
        self._sink.commit()
        self._writer.finish()
        self._sink.commit()
        self._sink.fsync()
        self._sink.close()

    def _bag_metadata_yaml(self) -> str:
        """rosbag2 ``BagMetadata`` as ``YAML::convert<rosbag2_storage::BagMetadata>::encode``
        writes it (rosbag2_storage yaml.hpp, version 9), keys in that order."""
        statistics = self._writer.statistics
        start = statistics.message_start_time if statistics.message_count else 0
        duration = statistics.message_end_time - start if statistics.message_count else 0
        file_name = self._path.name
        topics = [{
            "topic_metadata": {
                "name": state.name,
                "type": state.type_name,
                "serialization_format": MESSAGE_ENCODING,
                "offered_qos_profiles": [_qos_profile_dict(state.qos)],
                "type_description_hash": type_description_hash(state.type_name),
            },
            "message_count": state.written,
        } for state in self._channel_topics]
        return _dump_yaml({
            "version": BAG_METADATA_VERSION,
            "storage_identifier": STORAGE_IDENTIFIER,
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self._written,
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [file_name],
            "files": [{
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": self._written,
            }],
            "custom_data": dict(self._custom_data),
            "ros_distro": os.environ.get("ROS_DISTRO") or DEFAULT_ROS_DISTRO,
        })

    def _discard_queue(self) -> None:
        """Empty the queue, counting the messages in it as dropped."""
        queue = self._queue
        lost = taken = 0
        while queue:
            item = queue.popleft()
            kind = item[0]
            if kind is _ROWS:
                lost += item[2].shape[0]
                taken += item[2].shape[0]
            elif kind is _REGISTER or kind is _METADATA:
                taken += 1
            elif kind is not _OPEN and kind is not _CLOSE:
                lost += 1
                taken += 1
        self._taken += taken
        self._count_dropped(lost)

    def _fail(self, exc: BaseException) -> None:
        self._accepting = False
        self._count_dropped(self._held)  # staged, open, or in the chunk that failed: lost
        self._held = 0
        self._staged = _Staging()
        self._open = _Staging()
        self._discard_queue()
        code = getattr(exc, "errno", None)
        reason = (os.strerror(code) if isinstance(code, int) and code
                  else f"{type(exc).__name__}: {exc}")
        error = RecordingError(
            f"recording to {self._path} stopped: {reason}; kept {self._written} messages "
            f"({self._sink.committed} bytes), readable with a streaming MCAP reader",
            self._path, code)
        error.__cause__ = exc
        self._error = error
        try:
            self._sink.rollback()
        except OSError:
            pass
        try:
            self._sink.close()
        except OSError:
            pass
        if self._on_error is not None:
            try:
                self._on_error(error)
            except Exception:  # a failing callback must not hide the recording error
                pass


def _string_dict(data: Mapping[str, str], what: str) -> dict[str, str]:
    result = dict(data)
    for key, value in result.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise TypeError(f"{what}: keys and values must be str, got {key!r}: {value!r}")
    return result


def _create_file(path: Path) -> int:
    """Create ``path`` for writing, failing if it exists (``O_EXCL``); errors name the path."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    try:
        return os.open(path, flags, 0o644)
    except FileExistsError as exc:
        raise FileExistsError(exc.errno, "refusing to overwrite existing file", str(path)) from exc
    except PermissionError as exc:
        raise PermissionError(exc.errno, "cannot create recording file", str(path)) from exc
    except OSError as exc:
        raise OSError(exc.errno, f"cannot create recording file: {exc.strerror}",
                      str(path)) from exc
