"""``ros2 run ftrm_ros replay FILE.mcap``: republish a recorded run with its original timing.

Usage::

    replay FILE.mcap [--rate R | --fast] [--start S] [--end E] [--topics T [T ...]] [--loop]
                     [--clock [HZ]] [--delay D] [--wait-for-subscribers] [--ros-args ...]

What is published. Every recorded topic except, by default, the simulator's *inputs*
(``.../stage/setpoint``, ``.../stage/trajectory``: replaying them would drive a live ``sim``) and
``/parameter_events`` (recorded parameter events would look like live changes of a running
``/ftrm_sim``); ``--topics`` names exactly the topics to publish, any of these included. The
recorded CDR bytes are published as they are (``Publisher.publish(bytes)``, no re-serialisation),
by a node named ``ftrm_replay``, each topic with the QoS its recorded publisher offered
(``offered_qos_profiles`` of the channel: reliability, durability, history, depth; see
:func:`ftrm_ros.bag.reader.qos_from_offered_profiles`), so the latched ``/stability/margins`` is
transient-local again. Channels whose type is not a ROS 2 message installed here (another
message encoding than ``cdr``, another schema encoding than ``ros2msg``, an unknown package) are
skipped with a warning.

Timing. Message k is published at wall time t0 + (log_time_k − log_time_0) / R, log_time being
the recorded simulation time; the schedule is absolute, so late wake-ups do not accumulate.
``--fast`` publishes as fast as possible (note: a keep-last publisher then overwrites samples
that slow subscribers have not taken yet, as DDS keep-last does). ``--start``/``--end`` select
the window S <= log_time <= E in seconds of *recorded simulation time* (the sim's clock starts at
0); the replay starts at once with the first message in the window. ``--loop`` repeats the window
until interrupted. ``--delay`` (default 0.5 s) waits after creating the publishers so that
subscribers are discovered before the first message; ``--wait-for-subscribers`` additionally
waits until every publisher has a matched subscription.

``--clock [HZ]`` publishes ``/clock`` (rosgraph_msgs/Clock, reliable, keep-last 10, which
matches rclpy's best-effort time source) carrying recorded simulation times: just before the
first message of the window and then before every message whose log time is at least 1/HZ
(default 100 Hz) of *simulation time* after the last clock value, so every clock value equals a
recorded log time and the clock never runs ahead of the messages. With ``--clock`` a recorded
``/clock`` channel (``sim.publish_clock``) is not replayed, so there is one clock. With ``--loop``
the clock jumps back at every repetition, as time does.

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
selected topics do have), unknown ``--topics``. These are found before any ROS set-up.
SIGINT/SIGTERM stop the replay cleanly (status 0); at the end the publishers wait (up to 0.5 s)
until reliable subscribers acknowledged everything.
"""
from __future__ import annotations

import argparse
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
        if value != value or abs(value) == float("inf") or not accept(value):
            raise argparse.ArgumentTypeError(f"must be {allowed}, got {text}")
        return value
    return parse


_positive = _number("a finite number > 0", lambda v: v > 0)
_non_negative = _number("a finite number >= 0", lambda v: v >= 0)
_seconds = _number("a finite time in seconds", lambda v: True, what="a time in seconds")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit status 2, no usage dump
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Republish a recorded ftrm_ros run (MCAP) with its original "
                     "timing, QoS and CDR bytes.", epilog="Times are recorded simulation times [s].")
    parser.add_argument("file", help="the .mcap file (or a bag folder holding exactly one recording)")
    speed = parser.add_mutually_exclusive_group()
    speed.add_argument("--rate", type=_positive, default=1.0, metavar="R",
                       help="playback speed factor (default 1: real time)")
    speed.add_argument("--fast", action="store_true", help="publish as fast as possible")
    parser.add_argument("--start", type=_seconds, metavar="S", help="first log time to replay [s]")
    parser.add_argument("--end", type=_seconds, metavar="E", help="last log time to replay [s]")
    parser.add_argument("--topics", nargs="+", metavar="T",
                        help="replay exactly these topics (default: all but the sim's inputs and "
                             "/parameter_events)")
    parser.add_argument("--loop", action="store_true", help="repeat until interrupted")
    parser.add_argument("--clock", nargs="?", const=DEFAULT_CLOCK_HZ, type=_positive, metavar="HZ",
                        help=f"publish /clock with the recorded simulation time, every 1/HZ of it "
                             f"(default {DEFAULT_CLOCK_HZ:g} Hz)")
    parser.add_argument("--delay", type=_non_negative, default=DEFAULT_DELAY_S, metavar="D",
                        help=f"wait D s after creating the publishers (discovery; default {DEFAULT_DELAY_S:g})")
    parser.add_argument("--wait-for-subscribers", action="store_true",
                        help="before starting, wait until every publisher has a subscriber")
    return parser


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
    """Decides what to publish and how (:meth:`plan`), then publishes it (:meth:`run`)."""

    def __init__(self, recording: McapRecording, *, topics: Sequence[str] | None = None,
                 clock_hz: float | None = None):
        self.rec = recording
        self.explicit = None if topics is None else [_normalise(t) for t in topics]
        self.clock_hz = clock_hz
        self.topics: dict[str, _Topic] = {}
        self._by_channel: dict[int, _Topic | None] = {}
        self._skipped: dict[str, str] = {}
        self._damage_warned: set = set()

    # -- planning -----------------------------------------------------------------------------
    def _wanted(self, topic: str) -> bool:
        if self.clock_hz is not None and topic == CLOCK_TOPIC:
            return False  # replaced by the generated clock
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
        if self.clock_hz is not None and getattr(self, "_clock_pub", None) is None:
            from rclpy.qos import QoSProfile
            from rosgraph_msgs.msg import Clock
            self._clock_cls = Clock
            self._clock_pub = node.create_publisher(Clock, CLOCK_TOPIC, QoSProfile(depth=10))

    def publishers(self) -> list[object]:
        pubs = [t.publisher for t in self.topics.values() if t.publisher is not None]
        if getattr(self, "_clock_pub", None) is not None:
            pubs.append(self._clock_pub)
        return pubs

    def _publish_clock(self, log_time: int) -> None:
        msg = self._clock_cls()
        msg.clock.sec, msg.clock.nanosec = divmod(log_time, 1_000_000_000)
        self._clock_pub.publish(msg)

    def run(self, *, rate: float = 1.0, fast: bool = False, start_ns: int | None = None,
            end_ns: int | None = None, loop: bool = False,
            stop: threading.Event | None = None) -> ReplayStats:
        """Publish the window once (or until ``stop`` with ``loop``); returns what was sent."""
        stop = stop or threading.Event()
        stats = ReplayStats()
        clock_period = None if self.clock_hz is None else int(round(1e9 / self.clock_hz))
        topics_filter = self.explicit
        wall_start = time.monotonic()
        while not stop.is_set():
            stats.passes += 1
            base_log = base_wall = None
            last_clock = None
            sent_this_pass = 0
            for channel, message in self.rec.messages(topics=topics_filter, start_ns=start_ns, end_ns=end_ns,
                                                      skip_damaged=True):
                topic = self._topic_for(channel)
                if topic is None:
                    continue
                if topic.publisher is None:  # a channel that appeared later in a streamed file
                    topic.publisher = self._node.create_publisher(topic.msg_class, topic.name, topic.qos)
                log_time = message.log_time
                if base_log is None:
                    base_log, base_wall = log_time, time.monotonic()
                elif not fast:
                    delay = base_wall + (log_time - base_log) * 1e-9 / rate - time.monotonic()
                    if delay > 0 and stop.wait(delay):
                        break
                if stop.is_set():
                    break
                if clock_period is not None and (last_clock is None or log_time >= last_clock + clock_period):
                    self._publish_clock(log_time)
                    last_clock = log_time
                    stats.clock_messages += 1
                topic.publisher.publish(message.data)
                topic.count += 1
                sent_this_pass += 1
                stats.messages += 1
                if stats.first_log_time is None or log_time < stats.first_log_time:
                    stats.first_log_time = log_time
                if stats.last_log_time is None or log_time > stats.last_log_time:
                    stats.last_log_time = log_time
            self.warn_damage(start_ns, end_ns)
            if not loop or sent_this_pass == 0:
                break
        stats.interrupted = stop.is_set()
        stats.wall_s = time.monotonic() - wall_start
        stats.per_topic = {name: t.count for name, t in self.topics.items()}
        return stats


def _window(args) -> tuple[int | None, int | None]:
    start_ns = None if args.start is None else max(0, int(round(args.start * 1e9)))
    end_ns = None if args.end is None else int(round(args.end * 1e9))
    if end_ns is not None and end_ns < 0:
        raise UsageError(f"--end {args.end:g} is before the start of the recording")
    if start_ns is not None and end_ns is not None and start_ns > end_ns:
        raise UsageError(f"--start {args.start:g} is after --end {args.end:g}")
    return start_ns, end_ns


def _fmt_t(ns: int | None) -> str:
    return "-" if ns is None else f"{ns * 1e-9:.3f} s"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run ftrm_ros replay``; ``argv`` without the program name (default:
    ``sys.argv[1:]``); returns the exit status (0 ok, 2 error)."""
    try:
        return _main(argv)
    except KeyboardInterrupt:  # a Ctrl-C before the signal handlers are in place
        return 0


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv if argv is None else [PROG, *argv])
    stop = threading.Event()

    def on_signal(_signum, _frame):
        # Not stop.set() here: the handler runs in the main thread between two bytecodes, possibly
        # while that thread holds the event's own lock inside stop.wait(), and would deadlock on it
        # (seen once in ten loaded runs: SIGTERM during --delay never ended the replay). A thread
        # sets it as soon as the main thread lets go of the lock.
        threading.Thread(target=stop.set, name="replay-signal", daemon=True).start()

    try:
        from rclpy.utilities import remove_ros_args
        args = build_parser().parse_args(remove_ros_args(argv)[1:])
        start_ns, end_ns = _window(args)
        recording = McapRecording(args.file)
        replayer = Replayer(recording, topics=args.topics, clock_hz=args.clock)
        replayer.plan()
        replayer.check_window(start_ns, end_ns)
    except (UsageError, RecordingFileError) as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    if recording.summary_error:
        _warn(f"{recording.path.name} has no usable summary/footer ({recording.summary_error}): it is "
              "truncated (the recording did not finish) or its end is damaged; replaying what is readable, "
              "as a stream")
    elif recording.truncated:
        _warn(f"{recording.path.name} is truncated ({recording.tail_error or 'the recording did not finish'}); "
              "replaying the readable part")

    import rclpy
    from rclpy.duration import Duration
    from rclpy.signals import SignalHandlerOptions

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    context = rclpy.Context()
    rclpy.init(args=argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = rclpy.create_node(NODE_NAME, context=context)
        replayer.create_publishers(node)
        names = sorted(replayer.topics)
        _note(f"replaying {len(names)} topics from {recording.path.name}: {', '.join(names)}"
              + (f" + generated {CLOCK_TOPIC}" if args.clock else ""))
        if args.wait_for_subscribers:
            _note("waiting for a subscriber on every topic ...")
            while not stop.is_set() and any(p.get_subscription_count() == 0 for p in replayer.publishers()):
                stop.wait(0.02)
        if args.delay > 0:
            stop.wait(args.delay)
        stats = replayer.run(rate=args.rate, fast=args.fast, start_ns=start_ns, end_ns=end_ns,
                             loop=args.loop, stop=stop) if not stop.is_set() else ReplayStats(interrupted=True)
        deadline = time.monotonic() + ACK_TIMEOUT_S
        for pub in replayer.publishers():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            pub.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9)))
    finally:
        if node is not None:
            node.destroy_node()
        context.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    if stats.messages == 0 and not stats.interrupted:  # found unreadable only now
        window = "" if start_ns is None and end_ns is None else \
            f" in the window [{_fmt_t(start_ns)}, {_fmt_t(end_ns)}]"
        why = f" ({recording.tail_error})" if recording.tail_error else ""
        print(f"{PROG}: error: no messages to replay{window}{why}", file=sys.stderr)
        return 2
    speed = "as fast as possible" if args.fast else f"at rate {args.rate:g}"
    print(f"{PROG}: published {stats.messages} messages ({stats.clock_messages} /clock) {speed}, log times "
          f"{_fmt_t(stats.first_log_time)} to {_fmt_t(stats.last_log_time)}, {stats.passes} pass(es), "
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
