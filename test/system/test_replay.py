"""`replay`: the installed executable republishes a recording's bytes with its timing and QoS.

Replays run as subprocesses in the test's own ROS domain; a probe node in that domain subscribes
with ``raw=True`` so that it sees the very CDR bytes, compared with the file read by ``mcap``
directly (not through ftrm_ros.bag.reader). Timing is checked on the replay's generated /clock
(recorded simulation time), never on wall-clock arrival times: how closely the wall-clock
schedule follows the log times is bench/bench_tools.py --check.
"""
import importlib
import json
import os
import pty
import re
import signal
import subprocess
import threading

import pytest
from conftest import call_service, next_domain_id, record_short_run
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import Writer
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ftrm_ros.testing import LineReader, executable
from ftrm_ros.testing import child_env as env_for

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     history=HistoryPolicy.KEEP_LAST)
SYNTH_TIP_MS = [0, 100, 150, 400, 410, 420, 700, 1000]  # uneven gaps: 100, 50, 250, 10, 10, 280, 300 ms


def replay(domain_id, *args, timeout=60):
    return subprocess.run([str(executable("replay")), *map(str, args)], env=env_for(domain_id),
                          capture_output=True, text=True, timeout=timeout)


def on_the_wire(data):
    """What a raw subscription receives for published ``data``: Fast DDS pads the serialized
    payload with zeros to a multiple of 4 bytes (the CDR bytes themselves are unchanged)."""
    return data + b"\0" * (-len(data) % 4)


def msg_class(type_name):
    pkg, ns, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


def file_messages(path):
    """[(topic, type, log_time, data)] in file order, read with mcap's own reader."""
    with open(path, "rb") as f:
        return [(c.topic, s.name, m.log_time, m.data) for s, c, m in make_reader(f).iter_messages(log_time_order=False)]


class RawProbe:
    """Raw subscriptions on given topics; keeps the bytes received per topic, in arrival order.

    :meth:`replay` subscribes only once the probe's graph shows the replay's publishers, so both
    sides are matched before the replay (``--wait-for-subscribers``) sends its first message."""

    def __init__(self, ros, topics):
        self.ros = ros
        self.node = ros.probe("replay_probe")
        self.topics = topics
        self.got = {t: [] for t in topics}
        self.event = threading.Event()

    def subscribe(self, topics=None):
        for topic in topics if topics is not None else self.topics:
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                             durability=(DurabilityPolicy.TRANSIENT_LOCAL if topic == "/stability/margins"
                                         else DurabilityPolicy.VOLATILE))
            self.node.create_subscription(msg_class(self.topics[topic]), topic, self._cb(topic), qos, raw=True)

    def _cb(self, topic):
        def on(data):
            self.got[topic].append(bytes(data))
            self.event.set()
        return on

    def data(self, topic):
        return list(self.got[topic])

    def replay(self, *args, published=None, timeout=60):
        """Run the replay executable with ``args``; ``published``: the topics it will publish
        (default: all of this probe's), the others are subscribed at once."""
        published = list(self.topics) if published is None else list(published)
        self.subscribe([t for t in self.topics if t not in published])
        proc = subprocess.Popen([str(executable("replay")), *map(str, args), "--wait-for-subscribers"],
                                env=env_for(self.ros.domain_id), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        try:
            self.ros.wait_for(lambda: proc.poll() is not None or all(self.node.count_publishers(t) for t in published),
                              timeout=30, what="the replay's publishers")
            self.subscribe(published)
            stdout, stderr = proc.communicate(timeout=timeout)
        finally:
            if proc.poll() is None:
                proc.kill()
        return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    """A real recording of the default scenario (``conftest.record_short_run``)."""
    return record_short_run(tmp_path_factory.mktemp("replay") / "run.mcap")


def write_synthetic(path):
    """A small recording written with McapRecorder: known, uneven log times on every kind of topic."""
    from geometry_msgs.msg import Vector3Stamped
    from rcl_interfaces.msg import ParameterEvent
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectoryPoint

    from ftrm_ros.bag.writer import McapRecorder
    with McapRecorder(path) as rec:
        rec.add_topic("/tip/deflection", Vector3Stamped, RELIABLE)
        rec.add_topic("/stability/margins", Float64MultiArray, LATCHED)
        rec.add_topic("/stage/setpoint", JointTrajectoryPoint, QoSProfile(depth=5))
        rec.add_topic("/parameter_events", ParameterEvent, RELIABLE)
        rec.write("/parameter_events", ParameterEvent(node="/ftrm_sim"), 1)
        rec.write("/stability/margins", Float64MultiArray(data=[-1.0, 2.0]), 1)
        for k, ms in enumerate(SYNTH_TIP_MS):
            msg = Vector3Stamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ms * 1_000_000, 1_000_000_000)
            msg.vector.y = 1e-3 * k
            rec.write("/tip/deflection", msg, max(ms * 1_000_000, 1))
            if ms == 150:
                rec.write("/stage/setpoint", JointTrajectoryPoint(positions=[0.3]), 300_000_000)
            if ms == 410:
                rec.write("/stability/margins", Float64MultiArray(data=[-0.5, 2.5]), 500_000_000)
    return path


@pytest.fixture
def synthetic(tmp_path):
    return write_synthetic(tmp_path / "synthetic.mcap")


def clock_values(probe):
    """The /clock values the probe received [ns of recorded simulation time], in arrival order."""
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    return [c.clock.sec * 1_000_000_000 + c.clock.nanosec
            for c in (deserialize_message(d, Clock) for d in probe.data("/clock"))]


def expected_clock(log_times, hz):
    """The documented /clock of ``--clock HZ``: the first log time of the window, then each log time
    at least 1/HZ of simulation time after the last clock value (``log_times`` in replay order)."""
    period = int(round(1e9 / hz))
    clock = []
    for log_time in log_times:
        if not clock or log_time >= clock[-1] + period:
            clock.append(log_time)
    return clock


def test_real_recording_bytes_order_stamps_and_clock(ros, sim_run):
    """Every replayed topic: the same messages, bytes and order as the file; the stamps keep the
    recorded 10 ms pace, and the generated /clock steps through the recorded time line."""
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import deserialize_message
    messages = file_messages(sim_run)
    types = {t: ty for t, ty, _, _ in messages}
    with open(sim_run, "rb") as f:
        summary = make_reader(f).get_summary()
    for channel in summary.channels.values():
        types.setdefault(channel.topic, summary.schemas[channel.schema_id].name)
    # Not replayed: the sim's inputs, parameter events and, with --clock, a recorded /clock.
    replayed = {t: ty for t, ty in types.items()
                if t not in ("/stage/setpoint", "/stage/trajectory", "/parameter_events", "/clock")}
    probe = RawProbe(ros, {**replayed, "/clock": "rosgraph_msgs/msg/Clock"})
    hz = 20.0
    proc = probe.replay(sim_run, "--delay", 0.2, "--clock", hz)
    assert proc.returncode == 0, proc.stderr
    expected_total = sum(1 for t, *_ in messages if t in replayed)
    # Replay order: log-time order, ties in file order (the recording's log times never decrease).
    replay_log_times = sorted(lt for t, _, lt, _ in messages if t in replayed)
    clock = expected_clock(replay_log_times, hz)
    assert f"published {expected_total} messages ({len(clock)} /clock) at rate 1" in proc.stdout
    ros.wait_for(lambda: sum(len(probe.got[t]) for t in replayed) >= expected_total
                 and len(probe.got["/clock"]) >= len(clock), event=probe.event, timeout=30,
                 what="all replayed messages and clock values")
    for topic in replayed:
        assert probe.data(topic) == [on_the_wire(d) for t, _, _, d in messages if t == topic], topic
    assert len(probe.data("/tip/deflection")) == 100 and len(probe.data("/beam/marker")) == 30
    # The recorded pace: tip deflection stamped every 10 ms of simulation time, in order, each
    # stamp its log time.
    stamps = [(lambda h: h.stamp.sec * 1_000_000_000 + h.stamp.nanosec)(deserialize_message(d, Vector3Stamped).header)
              for d in probe.data("/tip/deflection")]
    assert stamps == [10_000_000 * k for k in range(1, 101)]
    assert stamps == [lt for t, _, lt, _ in messages if t == "/tip/deflection"]
    # On the replay's clock: one value per 1/HZ = 50 ms of recorded time, each a recorded log time.
    assert clock_values(probe) == clock
    assert clock[0] == 1 and clock[1:] == [50_000_000 * k + 10_000_000 for k in range(1, 20)], clock


def test_rate_2_keeps_order_content_and_the_recorded_clock(ros, synthetic):
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray
    probe = RawProbe(ros, {"/tip/deflection": "geometry_msgs/msg/Vector3Stamped",
                           "/stability/margins": "std_msgs/msg/Float64MultiArray",
                           "/clock": "rosgraph_msgs/msg/Clock"})
    proc = probe.replay(synthetic, "--rate", 2, "--delay", 0.2, "--clock", 10)
    assert proc.returncode == 0, proc.stderr
    # Replayed (log times [ms]): margins 0+, tip 0+, 100, 150, 400, 410, 420, margins 500, tip 700,
    # 1000. A 10 Hz clock: the first, then the first at least 100 ms after the last clock value.
    clock = [1, 150_000_000, 400_000_000, 500_000_000, 700_000_000, 1_000_000_000]
    assert f"published 10 messages ({len(clock)} /clock) at rate 2" in proc.stdout
    ros.wait_for(lambda: len(probe.got["/tip/deflection"]) == len(SYNTH_TIP_MS) and len(probe.got["/clock"]) == len(clock)
                 and len(probe.got["/stability/margins"]) == 2, event=probe.event, timeout=30,
                 what="the replayed messages and clock values")
    tips = [deserialize_message(d, Vector3Stamped) for d in probe.data("/tip/deflection")]
    assert [t.header.stamp.sec * 1000 + t.header.stamp.nanosec // 1_000_000 for t in tips] == SYNTH_TIP_MS
    assert [t.vector.y for t in tips] == [1e-3 * k for k in range(len(SYNTH_TIP_MS))]
    assert clock_values(probe) == clock
    # The latched topic is replayed with its recorded transient-local QoS, both values in order.
    assert [list(deserialize_message(d, Float64MultiArray).data) for d in probe.data("/stability/margins")] == \
        [[-1.0, 2.0], [-0.5, 2.5]]


def test_topic_filter_window_and_clock(ros, synthetic):
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    topics = {"/tip/deflection": "geometry_msgs/msg/Vector3Stamped",
              "/stability/margins": "std_msgs/msg/Float64MultiArray",
              "/stage/setpoint": "trajectory_msgs/msg/JointTrajectoryPoint", "/clock": "rosgraph_msgs/msg/Clock"}
    probe = RawProbe(ros, topics)
    proc = probe.replay(synthetic, "--topics", "/tip/deflection", "stage/setpoint", "--start", 0.12, "--end", 0.65,
                        "--clock", 10, "--rate", 4, "--delay", 0.2,
                        published=["/tip/deflection", "/stage/setpoint", "/clock"])
    assert proc.returncode == 0, proc.stderr
    assert "published 5 messages (3 /clock)" in proc.stdout
    ros.wait_for(lambda: len(probe.got["/tip/deflection"]) == 4 and len(probe.got["/clock"]) == 3
                 and len(probe.got["/stage/setpoint"]) == 1, event=probe.event, timeout=30, what="the window")
    stamps = [deserialize_message(d, Vector3Stamped).header.stamp.nanosec // 1_000_000 for d in probe.data("/tip/deflection")]
    assert stamps == [150, 400, 410, 420]
    # One clock value at the first message, then whenever 0.1 s of simulation time has passed;
    # every value is a recorded log time.
    clocks = [deserialize_message(d, Clock).clock for d in probe.data("/clock")]
    assert [(c.sec, c.nanosec) for c in clocks] == [(0, 150_000_000), (0, 300_000_000), (0, 400_000_000)]
    assert probe.got["/stability/margins"] == []  # not selected (and latched: would have arrived)


def test_truncated_recording_replays_the_readable_part(ros, sim_run, tmp_path):
    """A copy of the recording cut in the middle of its last chunk, as a SIGKILL leaves it."""
    with open(sim_run, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 2
    cut = tmp_path / "cut.mcap"
    data = sim_run.read_bytes()
    cut.write_bytes(data[: chunks[-1].chunk_start_offset + chunks[-1].chunk_length // 2])
    readable = []  # what a streaming reader gets before the error at the cut
    with open(cut, "rb") as f:
        try:
            channels = {}
            for record in StreamReader(f).records:
                if type(record).__name__ == "Channel":
                    channels[record.id] = record.topic
                elif type(record).__name__ == "Message":
                    readable.append((channels[record.channel_id], record.data))
        except Exception:  # noqa: BLE001 - the tail is cut
            pass
    tips = [on_the_wire(d) for t, d in readable if t == "/tip/deflection"]
    assert 0 < len(tips) < 100
    probe = RawProbe(ros, {"/tip/deflection": "geometry_msgs/msg/Vector3Stamped"})
    proc = probe.replay(cut, "--topics", "/tip/deflection", "--rate", 5, "--delay", 0.2)
    assert proc.returncode == 0, proc.stderr
    assert "truncated" in proc.stderr and "truncated" in proc.stdout and "Traceback" not in proc.stderr
    ros.wait_for(lambda: len(probe.got["/tip/deflection"]) == len(tips), event=probe.event, timeout=30,
                 what="the readable tip messages")
    assert probe.data("/tip/deflection") == tips


def test_foreign_and_broken_files_exit_2_with_one_line(tmp_path, capsys):
    from ftrm_ros.tools.replay import main
    (tmp_path / "random.mcap").write_bytes(os.urandom(4096))
    (tmp_path / "data.json").write_text(json.dumps({"topics": ["/tip/deflection"]}))
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "magic_only.mcap").write_bytes(b"\x89MCAP0\r\n")
    with open(tmp_path / "json_profile.mcap", "wb") as f:  # valid MCAP, but not a ROS 2 recording
        writer = Writer(f)
        writer.start(profile="", library="test")
        sid = writer.register_schema("pose", "jsonschema", b"{}")
        cid = writer.register_channel("/pose", "json", sid)
        writer.add_message(cid, 1, b"{}", 1)
        writer.finish()
    # Once through the installed executable ...
    proc = subprocess.run([str(executable("replay")), str(tmp_path / "random.mcap")], env=env_for(next_domain_id()),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "not an MCAP file" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and proc.stdout == ""
    # ... and every case through main(), in-process (these fail before any ROS set-up).
    cases = {"random.mcap": "not an MCAP file", "data.json": "looks like JSON", "empty.mcap": "empty file",
             "missing.mcap": "no such file", "magic_only.mcap": "header", "json_profile.mcap": "not 'ros2'"}
    for name, text in cases.items():
        assert main([str(tmp_path / name)]) == 2, name
        err = capsys.readouterr().err
        assert text in err and len(err.strip().splitlines()) == 1 and err.startswith("replay: error:"), (name, err)
    assert main([str(tmp_path / "json_profile.mcap"), "--start", "2", "--end", "1"]) == 2
    assert "after --end" in capsys.readouterr().err


def test_unknown_schema_channel_is_skipped_with_a_warning(ros, tmp_path):
    path = tmp_path / "mixed.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2", library="test")
        good = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        bad = writer.register_schema("no_such_msgs/msg/Thing", "ros2msg", b"int32 x")
        c_good = writer.register_channel("/events", "cdr", good, {"offered_qos_profiles": ""})
        c_bad = writer.register_channel("/thing", "cdr", bad)
        from rclpy.serialization import serialize_message
        from std_msgs.msg import String
        for k in range(3):
            writer.add_message(c_good, 1 + k * 10_000_000, serialize_message(String(data=f"m{k}")), 0)
            writer.add_message(c_bad, 1 + k * 10_000_000, b"\x00\x01\x00\x00\x07\x00\x00\x00", 0)
        writer.finish()
    probe = RawProbe(ros, {"/events": "std_msgs/msg/String"})
    proc = probe.replay(path, "--delay", 0.2)
    assert proc.returncode == 0, proc.stderr
    assert "skipping /thing" in proc.stderr and "no_such_msgs" in proc.stderr
    ros.wait_for(lambda: len(probe.got["/events"]) == 3, event=probe.event, timeout=30, what="the three /events")
    only_bad = tmp_path / "only_bad.mcap"
    with open(only_bad, "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2", library="test")
        cid = writer.register_channel("/thing", "cdr", writer.register_schema("no_such_msgs/msg/Thing", "ros2msg", b""))
        writer.add_message(cid, 1, b"\x00\x01\x00\x00", 0)
        writer.finish()
    proc = replay(ros.domain_id, only_bad)
    assert proc.returncode == 2 and "nothing to replay" in proc.stderr and "Traceback" not in proc.stderr


def test_sigint_ends_a_looping_replay_cleanly(ros, synthetic):
    probe = RawProbe(ros, {"/tip/deflection": "geometry_msgs/msg/Vector3Stamped"})
    probe.subscribe()
    proc = subprocess.Popen([str(executable("replay")), str(synthetic), "--loop", "--rate", "4", "--delay", "0"],
                            env=env_for(ros.domain_id), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # Looping: more tip messages than one pass holds.
        ros.wait_for(lambda: len(probe.got["/tip/deflection"]) > len(SYNTH_TIP_MS), event=probe.event, timeout=30,
                     what="a second pass")
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert "(interrupted)" in stdout and "Traceback" not in stderr


def test_sigterm_interrupts_the_start_delay_cleanly(synthetic):
    """SIGTERM during a 60 s start delay: a clean exit (status 0) before anything was published.
    (How soon after the signal it exits is bench/bench_tools.py --check.)"""
    proc = subprocess.Popen([str(executable("replay")), str(synthetic), "--delay", "60"], env=env_for(next_domain_id()),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        stdout = LineReader(proc.stdout, "replay stdout")
        stderr = LineReader(proc.stderr, "replay stderr")
        # The publishers exist: the replay is now in its 60 s delay.
        stderr.wait_for(lambda line: line.startswith("replay: replaying "), timeout=30, what="'replaying ...'")
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)  # well inside the delay: only the signal can end it this soon
        out, err = "\n".join(stdout.wait_closed()), "\n".join(stderr.wait_closed())
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "published 0 messages (0 /clock)" in out and "(interrupted)" in out, out
    assert "Traceback" not in err, err


# --------------------------------------------------------------------------------------------
# rosbag2's flags and the player's controls (services, parameters)
# --------------------------------------------------------------------------------------------

def tip_ms(probe, topic="/tip/deflection"):
    """The header stamps [ms] of the tip messages the probe received, in arrival order."""
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import deserialize_message
    return [(lambda s: s.sec * 1000 + s.nanosec // 1_000_000)(deserialize_message(d, Vector3Stamped).header.stamp)
            for d in probe.data(topic)]


def test_rosbag2_window_exclusion_remap_and_short_flags(ros, synthetic):
    """--start-offset from the first message (log time 1 ns), --playback-duration from there, -x
    (a whole-name regex), -m old:=new, -r, -d: the tips at 150..420 ms under the new name, the
    latched margins (one at 500 ms is inside the window) not at all."""
    probe = RawProbe(ros, {"/replayed/tip": "geometry_msgs/msg/Vector3Stamped",
                           "/stability/margins": "std_msgs/msg/Float64MultiArray", "/clock": "rosgraph_msgs/msg/Clock"})
    proc = probe.replay(synthetic, "--start-offset", 0.12, "--playback-duration", 0.4, "-x", "/stab.*",
                        "-m", "/tip/deflection:=/replayed/tip", "-r", 4, "-d", 0.2, "--clock", 10,
                        published=["/replayed/tip", "/clock"])
    assert proc.returncode == 0, proc.stderr
    # Window [1 ns + 0.12 s, that + 0.4 s] = [120 ms + 1 ns, 520 ms + 1 ns].
    tips = [ms for ms in SYNTH_TIP_MS if 120 < ms <= 520]
    clock = expected_clock([ms * 1_000_000 for ms in tips], 10)
    assert f"published {len(tips)} messages ({len(clock)} /clock) at rate 4" in proc.stdout
    assert "/tip/deflection as /replayed/tip" in proc.stderr
    ros.wait_for(lambda: len(probe.got["/replayed/tip"]) == len(tips) and len(probe.got["/clock"]) == len(clock),
                 event=probe.event, timeout=30, what="the window under the remapped name")
    assert tip_ms(probe, "/replayed/tip") == tips and clock_values(probe) == clock
    assert probe.got["/stability/margins"] == []
    # Piped stdout: the summary lines only, no progress line.
    assert "[RUNNING]" not in proc.stdout and "\r" not in proc.stdout


def test_exclusion_selects_by_whole_names(synthetic):
    from ftrm_ros.bag.reader import McapRecording
    from ftrm_ros.tools.replay import Replayer
    default = {"/tip/deflection", "/stability/margins"}  # the file's topics but the input and parameter events
    cases = [({"exclude_topics": ["stability/margins"]}, {"/tip/deflection"}),
             ({"exclude_regex": re.compile("/tip.*")}, {"/stability/margins"}),
             ({"exclude_regex": re.compile("/tip")}, default),  # a part of the name does not match
             ({"topics": ["/tip/deflection", "/stage/setpoint"], "exclude_topics": ["/stage/setpoint"]},
              {"/tip/deflection"})]
    for kwargs, expected in cases:
        replayer = Replayer(McapRecording(synthetic), **kwargs)
        replayer.plan()
        assert set(replayer.topics) == expected, kwargs


def test_bad_rosbag2_flags_exit_2_with_one_line(synthetic, capsys):
    from ftrm_ros.tools.replay import main
    cases = {("-x", "("): "is not a regular expression", ("-m", "/tip/deflection"): "is not a remapping rule",
             ("-m", "/tip/deflection:=bad name"): "is not a topic name",
             ("--start", "0.1", "--start-offset", "0.1"): "not allowed with argument",
             ("--end", "1", "--playback-until-nsec", "5"): "not allowed with argument",
             ("--start", "0.5", "--playback-until-nsec", "100000000"): "--start 0.5 is after --end 0.1",
             ("--start-offset", "5"): "no messages to replay in the window [5.000 s, -]",
             ("-r", "0"): "must be a finite number > 0"}
    for args, text in cases.items():
        assert main([str(synthetic), *args]) == 2, args
        err = capsys.readouterr().err
        assert text in err and len(err.strip().splitlines()) == 1 and err.startswith("replay: error:"), (args, err)


class PlayerClient:
    """Clients of the replay node's services and parameters."""

    def __init__(self, node, name="/ftrm_replay"):
        from rcl_interfaces.srv import GetParameters, SetParameters
        from std_srvs.srv import Empty, Trigger
        self.empty = {s: node.create_client(Empty, f"{name}/{s}") for s in ("pause", "resume", "toggle_paused")}
        self.trigger = {s: node.create_client(Trigger, f"{name}/{s}") for s in ("is_paused", "play_next")}
        self.set = node.create_client(SetParameters, f"{name}/set_parameters")
        self.get = node.create_client(GetParameters, f"{name}/get_parameters")

    def call(self, service):
        from std_srvs.srv import Empty, Trigger
        if service in self.empty:
            return call_service(self.empty[service], Empty.Request(), timeout=30)
        # is_paused is a query: repeated until the first reply (a fresh client's discovery).
        return call_service(self.trigger[service], Trigger.Request(), timeout=30, idempotent=service == "is_paused")

    def set_param(self, name, value):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return call_service(self.set, request, timeout=30).results[0]

    def get_param(self, name):
        from rcl_interfaces.srv import GetParameters
        return call_service(self.get, GetParameters.Request(names=[name]), timeout=30).values[0].double_value


def test_paused_play_next_seek_rate_and_resume_through_the_services(ros, synthetic):
    """Started paused: nothing until play_next, which sends exactly the next message; seek moves
    the next one; the rate parameter takes numbers > 0 only; toggle/pause/resume switch the state."""
    probe = RawProbe(ros, {"/tip/deflection": "geometry_msgs/msg/Vector3Stamped"})
    probe.subscribe()
    player = PlayerClient(probe.node)
    proc = subprocess.Popen([str(executable("replay")), str(synthetic), "--topics", "/tip/deflection", "-p", "-l",
                             "-d", "0", "--wait-for-subscribers"], env=env_for(ros.domain_id),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert player.call("is_paused").success is True

        def next_is(ms):
            reply = player.call("play_next")
            assert reply.success, reply.message
            assert f"/tip/deflection at log time {max(ms * 1_000_000, 1) * 1e-9:.9f} s" == reply.message
            ros.wait_for(lambda: len(probe.got["/tip/deflection"]) == count + 1, event=probe.event, timeout=30,
                         what=f"the tip message at {ms} ms")
            assert tip_ms(probe)[-1] == ms

        count = 0
        next_is(0)
        count = 1
        next_is(100)
        assert player.call("is_paused").success is True and len(probe.got["/tip/deflection"]) == 2
        assert player.set_param("seek", 0.4).successful
        count = 2
        next_is(400)
        assert player.set_param("seek", 0.12).successful  # between two messages: the next one after
        count = 3
        next_is(150)
        rejected = player.set_param("rate", -1.0)
        assert not rejected.successful and "rate must be a finite number > 0" in rejected.reason
        assert player.set_param("rate", 2).successful and player.get_param("rate") == 2.0  # an integer is taken
        player.call("toggle_paused")
        assert player.call("is_paused").success is False
        assert not player.call("play_next").success  # only while paused
        ros.wait_for(lambda: len(probe.got["/tip/deflection"]) > 4 + len(SYNTH_TIP_MS), event=probe.event,
                     timeout=30, what="the rest of the pass and the next one (--loop)")
        player.call("pause")
        assert player.call("is_paused").success is True and player.call("play_next").success
        player.call("resume")
        assert player.call("is_paused").success is False
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    sent = int(re.search(r"published (\d+) messages", stdout).group(1))
    ros.wait_for(lambda: len(probe.got["/tip/deflection"]) == sent, event=probe.event, timeout=30, what="all sent")
    # After the seek to 0.12 s: the rest of that pass from 150 ms, then whole passes, in order.
    got = tip_ms(probe)
    rest = [ms for ms in SYNTH_TIP_MS if ms > 150]
    assert got[:4 + len(rest)] == [0, 100, 400, 150] + rest
    assert got[4 + len(rest):] == (SYNTH_TIP_MS * 100)[:sent - 4 - len(rest)]
    assert "at rate 1 (then 2)" in stdout and "2 seek(s)" in stdout and "(interrupted)" in stdout


def test_progress_line_only_on_a_terminal(synthetic):
    """stdout a terminal: the rosbag2-style progress line, rewritten in place (\r); the piped case
    is checked in the tests above (no such line)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([str(executable("replay")), str(synthetic), "--fast", "-d", "0"],
                            env=env_for(next_domain_id()), stdout=slave, stderr=subprocess.PIPE)
    os.close(slave)
    try:
        out = LineReader(open(master, encoding="utf-8", errors="replace", closefd=True), "replay tty")
        proc.wait(timeout=60)
        lines = out.wait_closed()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0
    text = "\n".join(lines)
    # The bag's duration: first message at 1 ns, last at 1 s.
    # (The text-mode pipe turns the line's \r into a line break.)
    assert re.search(r"^ \[RUNNING\]  Bag Time \d+\.\d{9}  Duration \d+\.\d{3}/1\.000", text, flags=re.M), text
    assert "published 10 messages" in text
