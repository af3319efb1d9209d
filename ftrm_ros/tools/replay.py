"""``ros2 run ftrm_ros replay FILE.mcap``: republish a recorded run with its original timing, like
``ros2 bag play``.

Usage (rosbag2's flag names where they apply; docs/replay.md has the table)::

    replay FILE.mcap [-r R | --fast] [--start S | --start-offset S]
                     [--end E | --playback-until-sec E | --playback-until-nsec NS] [--playback-duration D]
                     [--topics T ...] [--exclude-topics T ...] [-x REGEX] [-m OLD:=NEW ...] [-l]
                     [--clock [HZ]] [-d D] [-p] [--wait-for-subscribers] [--ros-args ...]

What is published. Every recorded topic except, by default, the simulator's *inputs*
(``.../stage/setpoint``, ``.../stage/trajectory``: replaying them would drive a live ``sim``) and
``/parameter_events`` (recorded parameter events would look like live changes of a running
``/ftrm_sim``); ``--topics`` names exactly the topics to publish, any of these included.
``--exclude-topics`` (names) and ``-x/--exclude-regex`` (a Python regular expression that must
match the whole topic name, as rosbag2's ``std::regex_match``) leave topics out of either
selection. ``-m/--remap old:=new`` publishes a recorded topic under another name (ROS remapping
rules given to the replay node, as ``ros2 bag play --remap`` does). The recorded CDR bytes are
published as they are (``Publisher.publish(bytes)``, no re-serialisation), by a node named
``ftrm_replay``, each topic with the QoS its recorded publisher offered (``offered_qos_profiles``
of the channel: reliability, durability, history, depth; see
:func:`ftrm_ros.bag.reader.qos_from_offered_profiles`), so the latched ``/stability/margins`` is
transient-local again. Channels whose type is not a ROS 2 message installed here (another
message encoding than ``cdr``, another schema encoding than ``ros2msg``, an unknown package) are
skipped with a warning.

Timing. The replay keeps an anchor (bag time b0, wall time w0): message k is due at wall time
w0 + (log_time_k − b0) / R, log_time being the recorded simulation time, and the playback
position is b(t) = b0 + R (t − w0) while playing. The schedule is absolute, so late wake-ups do
not accumulate; each pass (and each pause, resume, rate change and seek) re-anchors at the
current position, so the schedule stays continuous. ``--fast`` publishes as fast as possible
(a keep-last publisher then overwrites samples that slow subscribers have not taken yet, as DDS
keep-last does). The window: ``--start``/``--end`` (aliases ``--playback-until-sec``,
``--playback-until-nsec``) select S <= log_time <= E in seconds of *recorded simulation time*
(the sim's clock starts at 0); ``--start-offset S`` starts S seconds after the first message of
the file (rosbag2's meaning); ``--playback-duration D`` (> 0) ends the window D seconds of
recorded time after its start (<= 0: no limit, rosbag2's default -1). The replay starts at once
with the first message in the window. ``-l/--loop`` repeats the window until interrupted.
``-d/--delay`` (default 0.5 s) waits after creating the publishers so that subscribers are
discovered before the first message; ``--wait-for-subscribers`` additionally waits until every
publisher has a matched subscription. ``-p/--start-paused`` starts paused.

Control while playing (the node ``ftrm_replay``; rosbag2_interfaces is not available here, so
std_srvs types stand in where they fit, and numbers are ROS parameters):
``~/pause``, ``~/resume``, ``~/toggle_paused`` (std_srvs/srv/Empty, as rosbag2's Pause, Resume,
TogglePaused), ``~/is_paused`` (std_srvs/srv/Trigger: ``success`` is rosbag2 IsPaused's
``paused``), ``~/play_next`` (std_srvs/srv/Trigger: publishes the next message while paused;
``success`` as rosbag2 PlayNext's, ``message`` names what was published); the parameter ``rate``
(rosbag2 SetRate/GetRate: ``ros2 param set /ftrm_replay rate 2.0``, > 0) and the parameter
``seek`` (rosbag2 Seek: setting it to T [s of recorded time] moves the playback to T; every set
seeks, also to the same value). See :class:`PlayerControl`.

``--clock [HZ]`` publishes ``/clock`` (rosgraph_msgs/Clock, reliable, keep-last 10, which
matches rclpy's best-effort time source) carrying recorded simulation times: just before the
first message of the window and then before every message whose log time is at least 1/HZ
(default 100 Hz) of *simulation time* after the last clock value, so every clock value equals a
recorded log time and the clock never runs ahead of the messages. With ``--clock`` a recorded
``/clock`` channel (``sim.publish_clock``) is not replayed, so there is one clock. With ``--loop``
(and after a seek) the clock jumps, as time does.

Progress. When stdout is a terminal, a line ``[RUNNING]  Bag Time ...  Duration .../...`` (or
``[PAUSED]``, ``[DELAYED]``) is updated in place, as rosbag2's player shows it; nothing of it
when stdout is a pipe or a file.

Files. FILE is a ``.mcap`` file or a bag folder holding one recording (its ``metadata.yaml``,
if any, names it; a folder with none, or with a recording split into several files, is an
error naming them). A truncated recording (the sim was killed: no summary, no footer) is
replayed up to the last readable record, with a note saying so; a file whose footer/summary
is damaged but whose data section is complete is replayed entirely, as a stream. A damaged
chunk (a flipped bit: its CRC does not match) is skipped and the replay goes on with the next
one; a warning on stderr and a line on stdout name each one, with the log times it covered and
how many messages of the replayed topics were lost. Those are partial results that say what
is missing: status 0.

Exit status. 0 when the replay ran (also when interrupted); 2, with one line on stderr, for
every error: missing file, not an MCAP file, MCAP without the ``ros2`` profile, nothing
replayable, a bad window (``--start`` after ``--end``, ``--end`` before 0), a window in which the
selected topics have no message (an *empty window*: the message gives the log times the
selected topics do have), unknown ``--topics``, a bad regular expression or remapping rule.
These are found before any ROS set-up. SIGINT/SIGTERM stop the replay cleanly (status 0); at
the end the publishers wait (up to 0.5 s) until reliable subscribers acknowledged everything.
"""
from __future__ import annotations

import argparse
import math
import re
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from ftrm_ros.bag.reader import McapRecording, RecordingFileError, message_class, qos_from_offered_profiles
from ftrm_ros.ros import topics

PROG = "replay"
NODE_NAME = "ftrm_replay"
CLOCK_TOPIC = "/clock"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
DEFAULT_CLOCK_HZ = 100.0
DEFAULT_DELAY_S = 0.5
ACK_TIMEOUT_S = 0.5
#: How long ``~/play_next`` waits for the publishing loop to send the next message.
PLAY_NEXT_TIMEOUT_S = 10.0
#: The progress line (terminals only) is rewritten this often [s].
PROGRESS_PERIOD_S = 0.1
#: Suffixes of the topics the sim *subscribes* to; not replayed unless named with --topics.
#: Left out by default: the node's inputs (a replay is not a controller) and its parameter events.
INPUT_TOPIC_SUFFIXES = tuple("/" + t.name for t in topics.inputs())
PARAMETER_EVENTS = topics.BY_ROLE["parameters"].name


class UsageError(Exception):
    """Bad command line or nothing to replay: one line, exit status 2."""


def _number(allowed: str, accept, what: str = "a number"):
    """An argparse type: a finite float for which ``accept(value)`` holds, else a clear error."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
        if not math.isfinite(value) or not accept(value):
            raise argparse.ArgumentTypeError(f"must be {allowed}, got {text}")
        return value
    return parse


_positive = _number("a finite number > 0", lambda v: v > 0)
_non_negative = _number("a finite number >= 0", lambda v: v >= 0)
_seconds = _number("a finite time in seconds", lambda v: True, what="a time in seconds")


def _nanoseconds(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer number of nanoseconds") from None


def _regex(text: str) -> re.Pattern:
    try:
        return re.compile(text)
    except re.error as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not a regular expression ({exc})") from None


def _remap_rule(text: str) -> str:
    """``old:=new`` with two valid ROS topic names (rcl's remapping rule for a topic)."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_topic_name import validate_topic_name
    old, sep, new = text.partition(":=")
    if not sep or not old or not new:
        raise argparse.ArgumentTypeError(f"{text!r} is not a remapping rule old_topic:=new_topic")
    for name in (old, new):
        try:
            validate_topic_name(name)
        except InvalidTopicNameException as exc:
            reason = str(exc).splitlines()[0].rstrip(":")
            raise argparse.ArgumentTypeError(f"{text!r}: {name!r} is not a topic name ({reason})") from None
    return text


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit status 2, no usage dump
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    """The command line: rosbag2 ``ros2 bag play`` names where they apply, today's as aliases."""
    parser = _Parser(prog=PROG, description="Republish a recorded ftrm_ros run (MCAP) with its original "
                     "timing, QoS and CDR bytes, like ros2 bag play.",
                     epilog="Times are recorded simulation times [s]. See docs/replay.md.")
    parser.add_argument("file", help="the .mcap file (or a bag folder holding exactly one recording)")
    speed = parser.add_mutually_exclusive_group()
    speed.add_argument("-r", "--rate", type=_positive, default=1.0, metavar="R",
                       help="playback speed factor (default 1: real time); live: parameter 'rate'")
    speed.add_argument("--fast", action="store_true", help="publish as fast as possible")
    first = parser.add_mutually_exclusive_group()
    first.add_argument("--start", type=_seconds, metavar="S", help="first log time to replay [s]")
    first.add_argument("--start-offset", type=_non_negative, metavar="S",
                       help="start S seconds after the first message of the file (rosbag2)")
    last = parser.add_mutually_exclusive_group()
    last.add_argument("--end", type=_seconds, metavar="E", help="last log time to replay [s]")
    last.add_argument("--playback-until-sec", dest="end", type=_seconds, metavar="E",
                      help="the same as --end (rosbag2's name)")
    last.add_argument("--playback-until-nsec", type=_nanoseconds, metavar="NS",
                      help="--end in nanoseconds (rosbag2)")
    parser.add_argument("--playback-duration", type=_seconds, default=-1.0, metavar="D",
                        help="replay at most D s of recorded time from the start of the window; <= 0: "
                             "no limit (default -1, as rosbag2)")
    parser.add_argument("--topics", nargs="+", metavar="T",
                        help="replay exactly these topics (default: all but the sim's inputs and "
                             "/parameter_events)")
    parser.add_argument("--exclude-topics", nargs="+", metavar="T", default=[],
                        help="do not replay these topics")
    parser.add_argument("-x", "--exclude-regex", type=_regex, metavar="REGEX",
                        help="do not replay the topics this regular expression matches (whole name)")
    parser.add_argument("-m", "--remap", nargs="+", type=_remap_rule, default=[], metavar="OLD:=NEW",
                        help="publish recorded topic OLD as NEW")
    parser.add_argument("-l", "--loop", action="store_true", help="repeat until interrupted")
    parser.add_argument("--clock", nargs="?", const=DEFAULT_CLOCK_HZ, type=_positive, metavar="HZ",
                        help=f"publish /clock with the recorded simulation time, every 1/HZ of it "
                             f"(default {DEFAULT_CLOCK_HZ:g} Hz)")
    parser.add_argument("-d", "--delay", type=_non_negative, default=DEFAULT_DELAY_S, metavar="D",
                        help=f"wait D s after creating the publishers (discovery; default {DEFAULT_DELAY_S:g})")
    parser.add_argument("-p", "--start-paused", action="store_true",
                        help="start paused (~/resume, ~/toggle_paused or ~/play_next go on)")
    parser.add_argument("--wait-for-subscribers", action="store_true",
                        help="before starting, wait until every publisher has a subscriber")
    return parser


class PlayerControl:
    """The playback state that the services and parameters change while :meth:`Replayer.run`
    publishes: paused, rate, seek, play-next, and the playback clock.

    Timing (the module docstring): an anchor (b0 [ns of recorded time], w0 [s, monotonic wall
    clock]); a message of log time L is due at w0 + (L − b0)·1e-9/rate and the position while
    playing is b(t) = b0 + (t − w0)·rate·1e9. While paused the position is frozen. Pause, resume,
    a rate change and a seek re-anchor at the current position. All methods are thread-safe
    (one condition variable); the publishing loop waits in :meth:`wait_turn`.
    """

    def __init__(self, stop: threading.Event, *, rate: float = 1.0, fast: bool = False, paused: bool = False,
                 start_ns: int | None = None, end_ns: int | None = None):
        self.stop_event = stop
        self.rate = rate
        self.fast = fast
        self.paused = paused
        self.start_ns, self.end_ns = start_ns, end_ns
        self.state = "RUNNING"   # "DELAYED" while the start delay runs (progress line)
        self.finished = False
        self.rate_changes: list[tuple[int | None, float]] = []
        self._cond = threading.Condition()
        self._anchor: tuple[int, float] | None = None
        self._position: int | None = None  # while paused, or before the first message
        self._seek: int | None = None
        self._next_requested = self._next_served = 0
        self._next_what = ""

    # -- the publishing loop --------------------------------------------------------------
    def restart(self) -> None:
        """A new pass of the window: the first message is due at once (unless paused)."""
        with self._cond:
            self._anchor, self._position = None, None

    def wait_turn(self, log_time: int) -> str:
        """Block until the message of ``log_time`` may be published: ``"play"`` (its time has come),
        ``"next"`` (paused, a ``play_next`` asked for it), ``"seek"`` or ``"stop"``."""
        with self._cond:
            while True:
                if self.stop_event.is_set():
                    return "stop"
                if self._seek is not None:
                    return "seek"
                now = time.monotonic()
                if self.paused:
                    if self._next_requested > self._next_served:
                        self._position = log_time
                        return "next"
                    self._cond.wait(1.0)
                    continue
                if self._anchor is None:
                    self._anchor = (log_time, now)
                if self.fast:
                    return "play"
                b0, w0 = self._anchor
                delay = w0 + (log_time - b0) * 1e-9 / self.rate - now
                if delay <= 0:
                    return "play"
                self._cond.wait(delay)

    def published(self, log_time: int, what: str, turn: str) -> None:
        """The loop published ``what`` (topic and log time) after :meth:`wait_turn` gave ``turn``."""
        with self._cond:
            if self.fast or self._anchor is None:
                self._position = log_time
            if turn == "next":
                self._next_served += 1
                self._next_what = what
                self._cond.notify_all()

    def take_seek(self) -> int:
        with self._cond:
            target, self._seek = self._seek, None
            return target

    def finish(self) -> None:
        """No more messages: wakes ``play_next`` callers (they answer ``success=False``)."""
        with self._cond:
            self.finished = True
            self._cond.notify_all()

    def request_stop(self) -> None:
        self.stop_event.set()
        with self._cond:
            self._cond.notify_all()

    # -- queries ----------------------------------------------------------------------------
    def _position_locked(self, now: float) -> int | None:
        if self.paused or self.fast or self._anchor is None:
            return self._position
        b0, w0 = self._anchor
        position = b0 + int((now - w0) * self.rate * 1e9)
        return position if self.end_ns is None else min(position, self.end_ns)

    def snapshot(self) -> tuple[str, int | None]:
        """(state for the progress line, playback position [ns])."""
        with self._cond:
            state = "PAUSED" if self.paused else self.state
            return state, self._position_locked(time.monotonic())

    # -- services and parameters ------------------------------------------------------------
    def pause(self) -> None:
        with self._cond:
            if not self.paused:
                self._position = self._position_locked(time.monotonic())
                self.paused, self._anchor = True, None
                self._cond.notify_all()

    def resume(self) -> None:
        with self._cond:
            if self.paused:
                self.paused = False
                self._anchor = None if self._position is None else (self._position, time.monotonic())
                self._cond.notify_all()

    def toggle_paused(self) -> None:
        with self._cond:
            paused = self.paused
        self.resume() if paused else self.pause()

    def set_rate(self, rate: float) -> str | None:
        """Change the rate (> 0) from the current position on; returns why not, or None."""
        why = _check_rate(self, rate)
        if why:
            return why
        with self._cond:
            now = time.monotonic()
            if not self.paused and self._anchor is not None:
                self._anchor = (self._position_locked(now), now)
            self.rate = float(rate)
            self.rate_changes.append((self._position_locked(now), self.rate))
            self._cond.notify_all()
        return None

    def seek(self, seconds: float) -> str | None:
        """Move the playback to log time ``seconds`` (clamped to the window start); returns why
        not (after the window's end, not a number), or None. Paused stays paused."""
        why = _check_seek(self, seconds)
        if why:
            return why
        target = max(int(round(seconds * 1e9)), self.start_ns or 0)
        with self._cond:
            self._seek = self._position = target
            self._anchor = None if self.paused else (target, time.monotonic())
            self._cond.notify_all()
        return None

    def play_next(self) -> tuple[bool, str]:
        """While paused: have the loop publish the next message; (success, what or why not)."""
        with self._cond:
            if not self.paused:
                return False, "not paused: play_next publishes the next message only while paused"
            if self.finished:
                return False, "no more messages"
            self._next_requested += 1
            target = self._next_requested
            self._cond.notify_all()
            done = self._cond.wait_for(lambda: self._next_served >= target or self.finished
                                       or self.stop_event.is_set(), PLAY_NEXT_TIMEOUT_S)
            if done and self._next_served >= target:
                return True, self._next_what
            self._next_requested = self._next_served  # withdrawn
            return False, "no more messages" if self.finished or done else "the replay did not get to it in time"


@dataclass
class _Topic:
    name: str
    type_name: str
    msg_class: type
    qos: object
    publisher: object = None
    count: int = 0


@dataclass
class ReplayStats:
    messages: int = 0
    clock_messages: int = 0
    passes: int = 0
    seeks: int = 0
    first_log_time: int | None = None
    last_log_time: int | None = None
    wall_s: float = 0.0
    per_topic: dict[str, int] = field(default_factory=dict)
    interrupted: bool = False


def _warn(text: str) -> None:
    print(f"{PROG}: warning: {text}", file=sys.stderr, flush=True)


def _note(text: str) -> None:
    print(f"{PROG}: {text}", file=sys.stderr, flush=True)


def _normalise(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def _default_selected(topic: str) -> bool:
    return topic != PARAMETER_EVENTS and not topic.endswith(INPUT_TOPIC_SUFFIXES)


class Replayer:
    """Decides what to publish and how (:meth:`plan`), then publishes it (:meth:`run`).

    Selection: ``topics`` (exactly these) or the default set, minus ``exclude_topics`` and the
    topics ``exclude_regex`` matches as a whole (``re.fullmatch``), minus a recorded ``/clock``
    when ``clock_hz`` is given."""

    def __init__(self, recording: McapRecording, *, topics: Sequence[str] | None = None,
                 clock_hz: float | None = None, exclude_topics: Sequence[str] = (),
                 exclude_regex: re.Pattern | None = None):
        self.rec = recording
        self.explicit = None if topics is None else [_normalise(t) for t in topics]
        self.exclude = {_normalise(t) for t in exclude_topics}
        self.exclude_regex = exclude_regex
        self.clock_hz = clock_hz
        self.topics: dict[str, _Topic] = {}
        self._by_channel: dict[int, _Topic | None] = {}
        self._skipped: dict[str, str] = {}
        self._damage_warned: set = set()
        self._clock_pub = None

    # -- planning -----------------------------------------------------------------------------
    def _wanted(self, topic: str) -> bool:
        if self.clock_hz is not None and topic == CLOCK_TOPIC:
            return False  # replaced by the generated clock
        if topic in self.exclude or (self.exclude_regex is not None and self.exclude_regex.fullmatch(topic)):
            return False
        if self.explicit is not None:
            return topic in self.explicit
        return _default_selected(topic)
    def _check_channel(self, channel) -> _Topic | str:
        """A _Topic for a replayable channel, else the reason it is skipped."""
        if channel.message_encoding != "cdr":
            return f"message encoding {channel.message_encoding!r} is not cdr"
        schema = self.rec.schema_of(channel)
        if schema is None:
            return "no schema"
        if schema.encoding != "ros2msg":
            return f"schema {schema.name!r} has encoding {schema.encoding!r}, not ros2msg"
        try:
            cls = message_class(schema.name)
        except LookupError as exc:
            return f"unknown type {schema.name}: {exc}"
        qos, note = qos_from_offered_profiles(channel.metadata.get("offered_qos_profiles"))
        if note and "no offered_qos_profiles" not in note:
            _warn(f"{channel.topic}: {note}")
        return _Topic(channel.topic, schema.name, cls, qos)

    def _topic_for(self, channel) -> _Topic | None:
        cached = self._by_channel.get(channel.id, False)
        if cached is not False:
            return cached
        result: _Topic | None = None
        if self._wanted(channel.topic):
            existing = self.topics.get(channel.topic)
            checked = self._check_channel(channel)
            if isinstance(checked, str):
                if channel.topic not in self._skipped:
                    self._skipped[channel.topic] = checked
                    _warn(f"skipping {channel.topic}: {checked}")
            elif existing is not None and existing.type_name != checked.type_name:
                _warn(f"skipping a second channel of {channel.topic}: type {checked.type_name} "
                      f"differs from {existing.type_name}")
            else:
                result = existing or checked
                self.topics[channel.topic] = result
        self._by_channel[channel.id] = result
        return result

    def plan(self) -> None:
        """Check the file and the selection; raises RecordingFileError / UsageError."""
        self.rec.require_ros2()
        self.rec.scan()
        available = self.rec.topics()
        if self.explicit is not None:
            missing = [t for t in self.explicit if t not in available]
            if missing and not self.rec.truncated:
                raise UsageError(f"{', '.join(missing)} not in {self.rec.path.name} "
                                 f"(recorded topics: {', '.join(sorted(available)) or 'none'})")
            if missing:
                _warn(f"{', '.join(missing)} not seen yet in the readable part of the truncated file")
        unknown = sorted(self.exclude - set(available))
        if unknown and not self.rec.truncated:
            _warn(f"--exclude-topics: {', '.join(unknown)} not in {self.rec.path.name}")
        for cid in sorted(self.rec.channels):
            self._topic_for(self.rec.channels[cid])
        if not self.topics and not (self.rec.truncated and self.explicit):
            why = "; ".join(f"{t}: {r}" for t, r in sorted(self._skipped.items()))
            raise UsageError(f"nothing to replay in {self.rec.path.name}" + (f" ({why})" if why else
                                                                              " (no selected topics)"))

    def check_window(self, start_ns: int | None, end_ns: int | None) -> None:
        """Raise UsageError when no message of the selected topics lies in the window (read
        until the first one that does)."""
        for channel, _ in self.rec.messages(topics=self.explicit, start_ns=start_ns, end_ns=end_ns,
                                            log_time_order=False, skip_damaged=True):
            if self._topic_for(channel) is not None:
                return
        window = "" if start_ns is None and end_ns is None else \
            f" in the window [{_fmt_t(start_ns)}, {_fmt_t(end_ns)}]"
        first = last = None
        for channel, message in self.rec.messages(topics=self.explicit, log_time_order=False, skip_damaged=True):
            if self._topic_for(channel) is not None:
                first = message.log_time if first is None else min(first, message.log_time)
                last = message.log_time if last is None else max(last, message.log_time)
        have = ("the selected topics have no readable message at all" if first is None else
                f"the selected topics have log times {_fmt_t(first)} to {_fmt_t(last)}")
        lost = self.lost_in(start_ns, end_ns)
        damage = f"; {lost} messages in the window are lost in damaged chunks" if lost else ""
        raise UsageError(f"no messages to replay{window} of {self.rec.path.name} ({have}{damage})")

    def lost_in(self, start_ns: int | None = None, end_ns: int | None = None) -> int | None:
        """Messages of the replayed topics in the window lost in the damaged chunks found so far."""
        counts = [d.lost_count(self.topics, start_ns, end_ns) for d in self.rec.damaged.values()]
        return None if any(c is None for c in counts) else sum(counts)

    def warn_damage(self, start_ns: int | None, end_ns: int | None) -> None:
        for offset, damaged in sorted(self.rec.damaged.items()):
            if offset not in self._damage_warned:
                self._damage_warned.add(offset)
                _warn(f"{self.rec.path.name}: skipped a damaged {damaged.describe(self.topics, start_ns, end_ns)}")

    # -- publishing ---------------------------------------------------------------------------
    def create_publishers(self, node) -> None:
        for topic in self.topics.values():
            if topic.publisher is None:
                topic.publisher = node.create_publisher(topic.msg_class, topic.name, topic.qos)
        self._node = node
        if self.clock_hz is not None and self._clock_pub is None:
            from rclpy.qos import QoSProfile
            from rosgraph_msgs.msg import Clock
            self._clock_cls = Clock
            self._clock_pub = node.create_publisher(Clock, CLOCK_TOPIC, QoSProfile(depth=10))

    def publishers(self) -> list[object]:
        pubs = [t.publisher for t in self.topics.values() if t.publisher is not None]
        if self._clock_pub is not None:
            pubs.append(self._clock_pub)
        return pubs

    def _publish_clock(self, log_time: int) -> None:
        msg = self._clock_cls()
        msg.clock.sec, msg.clock.nanosec = divmod(log_time, 1_000_000_000)
        self._clock_pub.publish(msg)

    def run(self, control: PlayerControl | None = None, *, rate: float = 1.0, fast: bool = False,
            start_ns: int | None = None, end_ns: int | None = None, loop: bool = False,
            stop: threading.Event | None = None) -> ReplayStats:
        """Publish the window once (or, with ``loop``, until stopped), as ``control`` says (default:
        a control playing at ``rate``/``fast`` until ``stop``); returns what was sent. A seek
        restarts the reading at the sought time within the same pass."""
        if control is None:
            control = PlayerControl(stop or threading.Event(), rate=rate, fast=fast, start_ns=start_ns, end_ns=end_ns)
        stats = ReplayStats()
        wall_start = time.monotonic()
        while not control.stop_event.is_set():
            stats.passes += 1
            control.restart()
            outcome, sent = self._play_from(control, start_ns, end_ns, stats)
            while outcome == "seek":
                stats.seeks += 1
                outcome, more = self._play_from(control, control.take_seek(), end_ns, stats)
                sent += more
            self.warn_damage(start_ns, end_ns)
            if outcome == "stop" or not loop or sent == 0:
                break
        control.finish()
        stats.interrupted = control.stop_event.is_set()
        stats.wall_s = time.monotonic() - wall_start
        stats.per_topic = {name: t.count for name, t in self.topics.items()}
        return stats

    def _play_from(self, control: PlayerControl, start_ns: int | None, end_ns: int | None,
                   stats: ReplayStats) -> tuple[str, int]:
        """Publish the messages from ``start_ns`` to ``end_ns`` in log-time order, each when
        ``control`` lets it; returns (``"end"``, ``"seek"`` or ``"stop"``, messages sent)."""
        clock_period = None if self.clock_hz is None else int(round(1e9 / self.clock_hz))
        last_clock = None
        sent = 0
        messages = self.rec.messages(topics=self.explicit, start_ns=start_ns, end_ns=end_ns, skip_damaged=True)
        try:
            for channel, message in messages:
                topic = self._topic_for(channel)
                if topic is None:
                    continue
                if topic.publisher is None:  # a channel that appeared later in a streamed file
                    topic.publisher = self._node.create_publisher(topic.msg_class, topic.name, topic.qos)
                log_time = message.log_time
                turn = control.wait_turn(log_time)
                if turn in ("stop", "seek"):
                    return turn, sent
                if clock_period is not None and (last_clock is None or log_time >= last_clock + clock_period):
                    self._publish_clock(log_time)
                    last_clock = log_time
                    stats.clock_messages += 1
                topic.publisher.publish(message.data)
                topic.count += 1
                sent += 1
                stats.messages += 1
                stats.first_log_time = log_time if stats.first_log_time is None else min(stats.first_log_time, log_time)
                stats.last_log_time = log_time if stats.last_log_time is None else max(stats.last_log_time, log_time)
                control.published(log_time, f"{topic.name} at log time {log_time * 1e-9:.9f} s", turn)
        finally:
            messages.close()
        return "end", sent


def first_log_time(recording: McapRecording) -> int | None:
    """The bag's start (rosbag2 ``starting_time``): the smallest log time of the file [ns], from the
    summary of a complete file, else the first readable message (ftrm_ros files are in log-time
    order); None without any readable message."""
    summary = recording.summary
    if summary is not None:
        if summary.statistics is not None and summary.statistics.message_count:
            return summary.statistics.message_start_time
        if summary.chunk_indexes:
            return min(ci.message_start_time for ci in summary.chunk_indexes)
    messages = recording.messages(log_time_order=False, skip_damaged=True)
    try:
        return next(messages)[1].log_time
    except StopIteration:
        return None
    finally:
        messages.close()


def last_log_time(recording: McapRecording) -> int | None:
    """The bag's end from the summary of a complete file, else None (unknown without reading it)."""
    summary = recording.summary
    if summary is not None and summary.statistics is not None and summary.statistics.message_count:
        return summary.statistics.message_end_time
    return None


def _window(args) -> tuple[int | None, int | None]:
    """The window of --start/--end (absolute log times), checked before the file is opened."""
    start_ns = None if args.start is None else max(0, int(round(args.start * 1e9)))
    end_ns = None if args.end is None else int(round(args.end * 1e9))
    if args.playback_until_nsec is not None:
        end_ns = args.playback_until_nsec
    shown_end = "" if end_ns is None else f"{end_ns * 1e-9:g}"
    if end_ns is not None and end_ns < 0:
        raise UsageError(f"--end {shown_end} is before the start of the recording")
    if start_ns is not None and end_ns is not None and start_ns > end_ns:
        raise UsageError(f"--start {args.start:g} is after --end {shown_end}")
    return start_ns, end_ns


def _relative_window(args, start_ns: int | None, end_ns: int | None,
                     bag_start: int | None) -> tuple[int | None, int | None]:
    """Apply --start-offset and --playback-duration (relative to the bag's first message and to
    the window start, rosbag2's meanings) to the window."""
    if bag_start is None:
        return start_ns, end_ns  # nothing readable: check_window says so
    if args.start_offset is not None:
        start_ns = bag_start + int(round(args.start_offset * 1e9))
    if args.playback_duration > 0:
        limit = (bag_start if start_ns is None else start_ns) + int(round(args.playback_duration * 1e9))
        end_ns = limit if end_ns is None else min(end_ns, limit)
    if start_ns is not None and end_ns is not None and start_ns > end_ns:
        raise UsageError(f"the window starts at {_fmt_t(start_ns)} (--start-offset {args.start_offset:g} s "
                         f"after the first message), after its end {_fmt_t(end_ns)}")
    return start_ns, end_ns


def _fmt_t(ns: int | None) -> str:
    return "-" if ns is None else f"{ns * 1e-9:.3f} s"


# --------------------------------------------------------------------------------------------
# The node's controls (services, parameters) and the progress line
# --------------------------------------------------------------------------------------------

def _create_player_services(node, control: PlayerControl) -> None:
    """``~/pause``, ``~/resume``, ``~/toggle_paused`` (std_srvs/Empty) and ``~/is_paused``,
    ``~/play_next`` (std_srvs/Trigger) on ``node``, acting on ``control``."""
    from std_srvs.srv import Empty, Trigger

    def empty(action):
        def callback(_request, response):
            action()
            return response
        return callback

    def is_paused(_request, response):
        response.success = control.paused
        response.message = "paused" if control.paused else "playing"
        return response

    def play_next(_request, response):
        response.success, response.message = control.play_next()
        return response

    node.create_service(Empty, "~/pause", empty(control.pause))
    node.create_service(Empty, "~/resume", empty(control.resume))
    node.create_service(Empty, "~/toggle_paused", empty(control.toggle_paused))
    node.create_service(Trigger, "~/is_paused", is_paused)
    node.create_service(Trigger, "~/play_next", play_next)


def _apply_player_parameters(control: PlayerControl, parameters):
    """The on-set-parameters callback of ``rate`` and ``seek``: reject the whole set (with the
    reason) if any value is bad, else apply them in order, each noted on stderr."""
    from rcl_interfaces.msg import SetParametersResult
    actions = []
    for parameter in parameters:
        if parameter.name == "rate":
            actions.append(("rate", parameter.value))
            why = _check_rate(control, parameter.value)
        elif parameter.name == "seek":
            actions.append(("seek", parameter.value))
            why = _check_seek(control, parameter.value)
        else:
            why = None
        if why:
            return SetParametersResult(successful=False, reason=why)
    for name, value in actions:
        if name == "rate":
            control.set_rate(value)
            _note(f"rate {float(value):g} from bag time {_fmt_t(control.snapshot()[1])}")
        else:
            control.seek(value)
            _note(f"seek to log time {float(value):.3f} s")
    return SetParametersResult(successful=True)


def _parameters_as_double(parameters):
    """``ros2 param set /ftrm_replay rate 2`` sends an integer: taken as 2.0."""
    from rclpy.parameter import Parameter
    return [Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            if p.name in ("rate", "seek") and p.type_ == Parameter.Type.INTEGER else p for p in parameters]


def create_controls(node, control: PlayerControl) -> None:
    """rosbag2's player services on ``node`` with std_srvs types, ``rate`` and ``seek`` as
    parameters (docs/replay.md has the table of equivalents)."""
    from rcl_interfaces.msg import ParameterDescriptor

    _create_player_services(node, control)
    node.declare_parameter("rate", float(control.rate), ParameterDescriptor(
        description="playback rate (> 0), as rosbag2's ~/set_rate and ~/get_rate"))
    node.declare_parameter("seek", float((control.start_ns or 0) * 1e-9), ParameterDescriptor(
        description="set to T [s of recorded time] to seek there, as rosbag2's ~/seek"))
    node.add_pre_set_parameters_callback(_parameters_as_double)
    node.add_on_set_parameters_callback(lambda parameters: _apply_player_parameters(control, parameters))


def _check_rate(control: PlayerControl, value) -> str | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        return f"rate must be a finite number > 0, got {value!r}"
    if control.fast:
        return "the replay runs with --fast: it has no rate"
    return None


def _check_seek(control: PlayerControl, value) -> str | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return f"seek must be a finite time in seconds, got {value!r}"
    if control.end_ns is not None and int(round(value * 1e9)) > control.end_ns:
        return f"{value:g} s is after the end of the window ({_fmt_t(control.end_ns)})"
    return None


class Progress:
    """The in-place progress line of a terminal (``\\r``, erase to the end of the line), rewritten
    every ``PROGRESS_PERIOD_S`` on a thread: ``[STATE]  Bag Time T  Duration D/TOTAL`` [s]."""

    def __init__(self, control: PlayerControl, stream, start_ns: int | None, total_ns: int | None):
        self.control, self.stream = control, stream
        self.start_ns, self.total_ns = start_ns, total_ns
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="replay-progress", daemon=True)

    def line(self) -> str:
        state, position = self.control.snapshot()
        if position is None:
            position = self.start_ns or 0
        elapsed = position - (self.start_ns if self.start_ns is not None else position)
        total = "?" if self.total_ns is None else f"{self.total_ns * 1e-9:.3f}"
        return f" [{state}]  Bag Time {position * 1e-9:.9f}  Duration {elapsed * 1e-9:.3f}/{total}"

    def _write(self) -> None:
        self.stream.write("\r" + self.line() + "\x1b[K")
        self.stream.flush()

    def _run(self) -> None:
        while not self._done.wait(PROGRESS_PERIOD_S):
            self._write()

    def start(self) -> Progress:
        self._thread.start()
        return self

    def close(self) -> None:
        self._done.set()
        self._thread.join(timeout=5)
        self._write()
        self.stream.write("\n")
        self.stream.flush()


# --------------------------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------------------------

def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run ftrm_ros replay``; ``argv`` without the program name (default:
    ``sys.argv[1:]``); returns the exit status (0 ok, 2 error)."""
    try:
        return _main(argv)
    except KeyboardInterrupt:  # a Ctrl-C before the signal handlers are in place
        return 0


def _prepare(argv: list[str]):
    """Parse, open and plan (no ROS yet): (args, recording, replayer, start_ns, end_ns, bag_start);
    raises UsageError / RecordingFileError."""
    cli, _ros = split_ros_args(argv)
    args = build_parser().parse_args(cli)
    start_ns, end_ns = _window(args)
    recording = McapRecording(args.file)
    replayer = Replayer(recording, topics=args.topics, clock_hz=args.clock, exclude_topics=args.exclude_topics,
                        exclude_regex=args.exclude_regex)
    replayer.plan()
    bag_start = first_log_time(recording)
    start_ns, end_ns = _relative_window(args, start_ns, end_ns, bag_start)
    replayer.check_window(start_ns, end_ns)
    return args, recording, replayer, start_ns, end_ns, bag_start


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(the replay's own arguments, the ``--ros-args ... [--]`` sections) of ``argv`` (program name
    first). Not rclpy's ``remove_ros_args``: it also removes bare ``old:=new`` tokens (rcl's
    deprecated remapping syntax), which here are the values of ``--remap``."""
    cli: list[str] = []
    ros: list[str] = []
    inside = False
    for token in list(argv)[1:]:
        if token == "--ros-args":
            inside = True
            ros.append(token)
        elif inside and token == "--":
            inside = False
            ros.append(token)
        else:
            (ros if inside else cli).append(token)
    return cli, ros


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv if argv is None else [PROG, *argv])
    try:
        args, recording, replayer, start_ns, end_ns, bag_start = _prepare(argv)
    except (UsageError, RecordingFileError) as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    _warn_file_state(recording)
    stop = threading.Event()
    control = PlayerControl(stop, rate=args.rate, fast=args.fast, paused=args.start_paused,
                            start_ns=start_ns, end_ns=end_ns)

    def on_signal(_signum, _frame):
        # Not stop.set() here: the handler runs in the main thread between two bytecodes, possibly
        # while that thread holds the event's (or the control's) lock inside a wait, and would
        # deadlock on it (seen once in ten loaded runs: SIGTERM during --delay never ended the
        # replay). A thread sets it as soon as the main thread lets go of the lock.
        threading.Thread(target=control.request_stop, name="replay-signal", daemon=True).start()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        stats = _play(argv, args, recording, replayer, control, start_ns, end_ns, bag_start)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return _report(args, recording, replayer, control, stats, start_ns, end_ns)


def _warn_file_state(recording: McapRecording) -> None:
    if recording.summary_error:
        _warn(f"{recording.path.name} has no usable summary/footer ({recording.summary_error}): it is "
              "truncated (the recording did not finish) or its end is damaged; replaying what is readable, "
              "as a stream")
    elif recording.truncated:
        _warn(f"{recording.path.name} is truncated ({recording.tail_error or 'the recording did not finish'}); "
              "replaying the readable part")


def _play(argv, args, recording, replayer, control, start_ns, end_ns, bag_start) -> ReplayStats:
    """The ROS part: node, publishers, controls, executor thread, the replay itself."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    remaps = [a for rule in args.remap for a in ("-r", rule)]
    ros_args = split_ros_args(argv)[1]
    if ros_args and ros_args[-1] != "--":
        ros_args.append("--")
    context = rclpy.Context()
    rclpy.init(args=[argv[0], *ros_args, *(["--ros-args", *remaps] if remaps else [])], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    node = executor = spinner = progress = None
    spinning = threading.Event()
    try:
        node = rclpy.create_node(NODE_NAME, context=context)
        replayer.create_publishers(node)
        create_controls(node, control)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spinning.set()
        spinner = threading.Thread(target=_spin, args=(executor, context, spinning), name="replay-spin", daemon=True)
        spinner.start()
        _note_replaying(args, recording, replayer)
        if sys.stdout.isatty():
            begin = start_ns if start_ns is not None else bag_start
            end = end_ns if end_ns is not None else last_log_time(recording)
            progress = Progress(control, sys.stdout, begin, None if begin is None or end is None else end - begin)
            progress.start()
        _wait_before_start(args, replayer, control)
        stats = replayer.run(control, start_ns=start_ns, end_ns=end_ns, loop=args.loop) \
            if not control.stop_event.is_set() else ReplayStats(interrupted=True)
        control.finish()
        if progress is not None:
            progress.close()
        _wait_for_acks(replayer)
        return stats
    finally:
        control.finish()
        spinning.clear()
        if spinner is not None:
            spinner.join(timeout=5)
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        context.try_shutdown()


def _spin(executor, context, spinning: threading.Event) -> None:
    while spinning.is_set() and context.ok():
        try:
            executor.spin_once(timeout_sec=0.1)
        except Exception:  # noqa: BLE001 - shutdown races end the loop
            return


def _note_replaying(args, recording, replayer) -> None:
    names = []
    for name in sorted(replayer.topics):
        resolved = replayer.topics[name].publisher.topic_name
        names.append(name if resolved == name else f"{name} as {resolved}")
    _note(f"replaying {len(names)} topics from {recording.path.name}: {', '.join(names)}"
          + (f" + generated {CLOCK_TOPIC}" if args.clock else "")
          + (" (paused)" if args.start_paused else ""))
    for rule in args.remap:
        old = _normalise(rule.partition(":=")[0])
        if old not in replayer.topics and not (args.clock and old == CLOCK_TOPIC):
            _warn(f"--remap {rule}: {old} is not a replayed topic")


def _wait_before_start(args, replayer, control: PlayerControl) -> None:
    stop = control.stop_event
    control.state = "DELAYED"
    if args.wait_for_subscribers:
        _note("waiting for a subscriber on every topic ...")
        while not stop.is_set() and any(p.get_subscription_count() == 0 for p in replayer.publishers()):
            stop.wait(0.02)
    if args.delay > 0:
        stop.wait(args.delay)
    control.state = "RUNNING"


def _wait_for_acks(replayer) -> None:
    from rclpy.duration import Duration
    deadline = time.monotonic() + ACK_TIMEOUT_S
    for pub in replayer.publishers():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            break
        pub.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9)))


def _report(args, recording, replayer, control, stats, start_ns, end_ns) -> int:
    """The summary on stdout; 2 when nothing could be replayed after all."""
    if stats.messages == 0 and not stats.interrupted:  # found unreadable only now
        window = "" if start_ns is None and end_ns is None else \
            f" in the window [{_fmt_t(start_ns)}, {_fmt_t(end_ns)}]"
        why = f" ({recording.tail_error})" if recording.tail_error else ""
        print(f"{PROG}: error: no messages to replay{window}{why}", file=sys.stderr)
        return 2
    speed = "as fast as possible" if args.fast else f"at rate {args.rate:g}"
    if control.rate_changes:
        speed += f" (then {', '.join(f'{r:g}' for _, r in control.rate_changes)})"
    seeks = f", {stats.seeks} seek(s)" if stats.seeks else ""
    print(f"{PROG}: published {stats.messages} messages ({stats.clock_messages} /clock) {speed}, log times "
          f"{_fmt_t(stats.first_log_time)} to {_fmt_t(stats.last_log_time)}, {stats.passes} pass(es){seeks}, "
          f"{stats.wall_s:.3f} s wall" + (" (interrupted)" if stats.interrupted else ""), flush=True)
    if recording.truncated:
        print(f"{PROG}: the file is truncated: replayed its readable part (up to log time "
              f"{_fmt_t(stats.last_log_time)})"
              + (f" ({recording.tail_error})" if recording.tail_error else ""), flush=True)
    elif recording.summary_error and not stats.interrupted:
        print(f"{PROG}: the file's end is damaged or missing ({recording.summary_error}), but its data "
              "section is complete: replayed it as a stream", flush=True)
    if recording.damaged:
        lost = replayer.lost_in(start_ns, end_ns)
        print(f"{PROG}: the file is damaged: skipped {len(recording.damaged)} unreadable chunk(s), "
              + ("an unknown number of" if lost is None else str(lost))
              + " messages of the replayed topics lost: "
              + "; ".join(d.describe(replayer.topics, start_ns, end_ns)
                          for _, d in sorted(recording.damaged.items())), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
