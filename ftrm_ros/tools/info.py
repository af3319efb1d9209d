"""``ros2 run ftrm_ros info FILE.mcap``: what ``ros2 bag info`` prints for a recording, in its layout.

Usage::

    info FILE.mcap [--json] [-v/--verbose] [-t/--topic-name]

The text is rosbag2's (``rosbag2_py`` ``format_bag_meta_data``, which ``ros2bag/verb/info.py``
prints): a blank line, then ``Files``, ``Bag size`` (1024-based units, one decimal above bytes),
``Storage id`` (``mcap``), ``ROS Distro`` (from the ``rosbag2`` metadata record the recorder writes
at the end; ``unknown`` without it), ``Duration`` (``S.NNNNNNNNNs``), ``Start`` and ``End`` (local
time, ``%b %e %Y %H:%M:%S.NNNNNNNNN (S.NNNNNNNNN)``: for an ftrm_ros run the recorded simulation
time, so they read as seconds after 1970-01-01 00:00:00 UTC), ``Messages``, then one ``Topic
information`` line per topic, sorted by name (rosbag2's default ``--sort name``): ``Topic: T | Type:
pkg/msg/Type | Count: N | Serialization Format: cdr``, with ``| Size Contribution: X`` before the
format under ``-v`` as rosbag2's verbose mode, and, an ftrm_ros addition at the end of the line so
that rosbag2's fields keep their places, ``| QoS: reliability, durability, history depth`` of the
recorded publisher(s) (``offered_qos_profiles``). Service event topics (``.../_service_event``)
are listed as ``Service`` lines as rosbag2 does; ftrm_ros records none. ``--json`` prints the same
facts as one JSON object (times in ns, sizes in bytes).

Where the numbers come from. The file is read with :class:`ftrm_ros.bag.reader.McapRecording`,
every chunk's CRC checked. A complete file (summary and footer intact): the counts, start and end
of its summary statistics, as rosbag2 reads them. A file without a usable summary (the recording
was killed: truncated; or its end is damaged): counted by reading the readable part, and a
``Warning:`` line after the table says so. A damaged chunk (CRC mismatch): the summary's numbers
still say what was recorded, and a ``Damaged:`` line per chunk says where it is, which log times
it covered and how many messages of which topic cannot be read. These are partial results that
say what is missing: exit status 0.

Exit status 0, or 2 with one line on stderr (missing file, not an MCAP file, a folder without
exactly one recording, a bad command line).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import yaml

from ftrm_ros.bag.reader import McapRecording, RecordingFileError

PROG = "info"
ROSBAG2_METADATA = "rosbag2"
STORAGE_ID = "mcap"
#: rosbag2's column: the longest field name ("Topic information:") plus one space.
INDENT = 19
SERVICE_EVENT_SUFFIX = "/_service_event"


@dataclass
class TopicInfo:
    name: str
    type: str
    count: int
    serialization_format: str
    offered_qos_profiles: list[dict] | None
    size: int = 0  # bytes of message data read (rosbag2's "Size Contribution")
    readable: int = 0  # messages actually readable (differs from count in a damaged file)


@dataclass
class BagInfo:
    files: list[str]
    bag_size: int
    storage_id: str
    ros_distro: str
    start_ns: int
    end_ns: int
    message_count: int
    topics: list[TopicInfo]
    counts_from: str  # "summary" (complete file) or "read" (counted from the readable part)
    truncated: bool = False
    summary_error: str | None = None
    tail_error: str | None = None
    damaged: list[dict] = field(default_factory=list)

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns


def _ros_distro(recording: McapRecording) -> str:
    record = recording.metadata.get(ROSBAG2_METADATA) or {}
    if record.get("ROS_DISTRO"):
        return record["ROS_DISTRO"]
    try:
        distro = (yaml.safe_load(record.get("serialized_metadata", "")) or {}).get("ros_distro")
    except (yaml.YAMLError, AttributeError):
        distro = None
    return str(distro) if distro else "unknown"


def _qos_profiles(channel) -> list[dict] | None:
    text = channel.metadata.get("offered_qos_profiles")
    if not text:
        return None
    try:
        profiles = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    if isinstance(profiles, dict):
        profiles = [profiles]
    return profiles if isinstance(profiles, list) and all(isinstance(p, dict) for p in profiles) else None


def _read(recording: McapRecording) -> tuple[dict[str, int], dict[str, int], int | None, int | None]:
    """One pass over every readable message: per-topic counts and data bytes, first and last log time."""
    counts: dict[str, int] = {}
    sizes: dict[str, int] = {}
    first = last = None
    for channel, message in recording.messages(log_time_order=False, skip_damaged=True):
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        sizes[channel.topic] = sizes.get(channel.topic, 0) + len(message.data)
        first = message.log_time if first is None else min(first, message.log_time)
        last = message.log_time if last is None else max(last, message.log_time)
    return counts, sizes, first, last


def gather(path) -> BagInfo:
    """What ``ros2 bag info`` reports for ``path`` (see the module docstring); raises
    :class:`RecordingFileError` for an unusable file."""
    recording = McapRecording(path)
    recording.scan()
    read_counts, sizes, first, last = _read(recording)
    summary_counts = recording.message_counts()
    statistics = recording.summary.statistics if recording.summary is not None else None
    if summary_counts is not None and statistics is not None:
        counts, counts_from = summary_counts, "summary"
        start, end, total = statistics.message_start_time, statistics.message_end_time, statistics.message_count
        if not total:
            start = end = 0
    else:
        counts, counts_from = read_counts, "read"
        start, end, total = first or 0, last or 0, sum(read_counts.values())
    topics = []
    for name, channel in sorted(recording.topics().items()):
        topics.append(TopicInfo(name, recording.type_name(channel), counts.get(name, 0), channel.message_encoding,
                                _qos_profiles(channel), sizes.get(name, 0), read_counts.get(name, 0)))
    damaged = [{"offset": d.offset, "start_ns": d.start_ns, "end_ns": d.end_ns, "error": d.error,
                "lost": None if d.lost is None else {t: len(v) for t, v in sorted(d.lost.items())},
                "description": d.describe()} for _, d in sorted(recording.damaged.items())]
    return BagInfo(files=[recording.path.name], bag_size=recording.path.stat().st_size, storage_id=STORAGE_ID,
                   ros_distro=_ros_distro(recording), start_ns=start, end_ns=end, message_count=total,
                   topics=topics, counts_from=counts_from, truncated=recording.truncated,
                   summary_error=recording.summary_error, tail_error=recording.tail_error, damaged=damaged)


# --------------------------------------------------------------------------------------------
# rosbag2's layout
# --------------------------------------------------------------------------------------------

def format_seconds(ns: int) -> str:
    """``S.NNNNNNNNN``: whole seconds and the nanoseconds, nine digits (rosbag2's time_in_sec)."""
    seconds, nanoseconds = divmod(ns, 1_000_000_000)
    return f"{seconds}.{nanoseconds:09d}"


def format_time_point(ns: int) -> str:
    """``%b %e %Y %H:%M:%S.NNNNNNNNN (S.NNNNNNNNN)`` in local time, as rosbag2's format_time_point."""
    seconds, nanoseconds = divmod(ns, 1_000_000_000)
    local = time.localtime(seconds)
    return (f"{time.strftime('%b %e %Y', local)} {time.strftime('%H:%M:%S', local)}.{nanoseconds:09d} "
            f"({format_seconds(ns)})")


def format_file_size(size: int) -> str:
    """Bytes as rosbag2 prints them: B, KiB, MiB, GiB, TiB (1024), one decimal above bytes."""
    value, index = float(size), 0
    units = ("B", "KiB", "MiB", "GiB", "TiB")
    while value >= 1024 and index < 4:
        value /= 1024
        index += 1
    return f"{value:.{0 if index == 0 else 1}f} {units[index]}"


def format_qos(profiles: list[dict] | None) -> str:
    """``reliable, transient_local, keep_last 1`` per recorded offer, ``; `` between offers."""
    if not profiles:
        return "unknown"
    out = []
    for p in profiles:
        history = str(p.get("history", "?"))
        depth = f" {p.get('depth')}" if history == "keep_last" else ""
        out.append(f"{p.get('reliability', '?')}, {p.get('durability', '?')}, {history}{depth}")
    return "; ".join(out)


def _topic_line(t: TopicInfo, verbose: bool) -> str:
    size = f"Size Contribution: {format_file_size(t.size)} | " if verbose else ""
    return (f"Topic: {t.name} | Type: {t.type} | Count: {t.count} | {size}"
            f"Serialization Format: {t.serialization_format} | QoS: {format_qos(t.offered_qos_profiles)}")


def _service_line(t: TopicInfo, verbose: bool) -> str:
    size = f"Size Contribution: {format_file_size(t.size)} | " if verbose else ""
    name = t.name[: -len(SERVICE_EVENT_SUFFIX)]
    return (f"Service: {name} | Type: {t.type.removesuffix('_Event')} | Event Count: {t.count} | {size}"
            f"Serialization Format: {t.serialization_format}")


def _block(label: str, lines: list[str], indent: int = INDENT) -> list[str]:
    if not lines:
        return [label]
    return [label + lines[0]] + [" " * indent + line for line in lines[1:]]


def format_text(info: BagInfo, verbose: bool = False) -> str:
    """rosbag2's ``ros2 bag info`` text for ``info``, then ftrm_ros's warnings on the file's state."""
    services = [t for t in info.topics if t.name.endswith(SERVICE_EVENT_SUFFIX)]
    topics = [t for t in info.topics if t not in services]
    lines = ["", *_block("Files:             ", info.files),
             f"Bag size:          {format_file_size(info.bag_size)}",
             f"Storage id:        {info.storage_id}",
             f"ROS Distro:        {info.ros_distro}",
             f"Duration:          {format_seconds(info.duration_ns)}s",
             f"Start:             {format_time_point(info.start_ns)}",
             f"End:               {format_time_point(info.end_ns)}",
             f"Messages:          {info.message_count - sum(t.count for t in services)}",
             *_block("Topic information: ", [_topic_line(t, verbose) for t in topics]),
             f"Service:           {len(services)}",
             *_block("Service information: ", [_service_line(t, verbose) for t in services], INDENT + 2)]
    lines.extend(_warnings(info))
    return "\n".join(lines) + "\n"


def _warnings(info: BagInfo) -> list[str]:
    out = []
    if info.counts_from == "read":
        state = ("truncated (the recording did not finish)" if info.truncated
                 else "complete up to its end, but without a usable summary")
        why = "; ".join(x for x in (info.summary_error, info.tail_error if info.truncated else None) if x)
        out.append(f"Warning:           no summary section ({why}): the file is {state}; the numbers above "
                   "are counted from its readable part")
    for d in info.damaged:
        out.append(f"Damaged:           {d['description']}")
    if info.damaged and info.counts_from == "summary":
        readable = sum(t.readable for t in info.topics)
        out.append(f"Warning:           {len(info.damaged)} damaged chunk(s): {readable} of the "
                   f"{info.message_count} recorded messages are readable")
    return out


def as_json(info: BagInfo) -> dict:
    out = asdict(info)
    out["duration_ns"] = info.duration_ns
    return out


# --------------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------------

class UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit status 2, no usage dump
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="What ros2 bag info prints for a recorded ftrm_ros run (MCAP).")
    parser.add_argument("file", help="the .mcap file (or a bag folder holding exactly one recording)")
    parser.add_argument("--json", action="store_true", help="one JSON object instead of the text")
    parser.add_argument("-v", "--verbose", action="store_true", help="add each topic's size contribution")
    parser.add_argument("-t", "--topic-name", action="store_true", help="only the topic names, one a line")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run ftrm_ros info``; returns the exit status (0, or 2 on an error)."""
    try:
        args = build_parser().parse_args(sys.argv[1:] if argv is None else list(argv))
        info = gather(args.file)
    except (UsageError, RecordingFileError) as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(as_json(info), indent=2))
    elif args.topic_name:
        print("\n".join(t.name for t in info.topics if not t.name.endswith(SERVICE_EVENT_SUFFIX)))
    else:
        sys.stdout.write(format_text(info, args.verbose))
    return 0


if __name__ == "__main__":
    sys.exit(main())
