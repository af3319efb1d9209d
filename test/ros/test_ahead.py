"""The real-time node serving periods from frames computed ahead (ftrm_ros/ros/ahead.py).

Oracles: re-simulation of the recording (ftrm_ros/tools/resim.py: the engine stepped from the
recorded inputs, changes and resets, independent of the node's blocks) must equal the recorded tip
deflections to the bit; the recording must hold one tip deflection per served step, on the 1 ms
grid without a gap, through a parameter change, a pause and a reset that interrupt blocks; log
times never go back; and the node's own counters say the rows came from blocks computed ahead.
"""
import numpy as np
import pytest
from conftest import call_service as call
from rclpy.parameter import Parameter

from ftrm_ros import testing
from ftrm_ros.ros.ahead import AheadSinks
from ftrm_ros.ros.emit import FrameSinks
from ftrm_ros.tools.resim import read_run, resimulate

TIMEOUT = 30


def test_served_rows_are_recorded_once_in_order_and_resimulate_bit_exact(ros, tmp_path, monkeypatch):
    from rcl_interfaces.srv import SetParameters
    from std_srvs.srv import SetBool, Trigger

    from ftrm_ros.ros.node import SimNode
    served = []
    serve_rows = AheadSinks._serve_rows

    def counting(self, block, lo, hi):
        served.append(hi - lo)
        return serve_rows(self, block, lo, hi)
    monkeypatch.setattr(AheadSinks, "_serve_rows", counting)
    path = tmp_path / "ahead.mcap"
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[Parameter("record.path", value=str(path))]))
    probe = ros.probe()

    def steps(n):
        start = sim.step_index
        ros.wait_for(lambda: sim.step_index >= start + n, timeout=TIMEOUT, what=f"{n} more steps")

    steps(250)
    params = probe.create_client(SetParameters, "/ftrm_sim/set_parameters")
    result = call(params, SetParameters.Request(parameters=[
        Parameter("disturbance.frequency", value=40.0).to_parameter_msg()]), TIMEOUT)
    assert all(r.successful for r in result.results)
    ros.wait_for(lambda: sim.engine.config["disturbance.frequency"] == 40.0, timeout=TIMEOUT, what="40 rad/s")
    steps(150)
    pause = probe.create_client(SetBool, "/pause")
    assert call(pause, SetBool.Request(data=True), TIMEOUT).success
    ros.wait_for(lambda: sim.paused, timeout=TIMEOUT, what="paused")
    paused_step = sim.step_index
    assert sim.engine.step_index == paused_step  # settled: the engine at the served step
    assert call(pause, SetBool.Request(data=False), TIMEOUT).success
    ros.wait_for(lambda: not sim.paused, timeout=TIMEOUT, what="resumed")
    steps(150)
    assert call(probe.create_client(Trigger, "/reset"), Trigger.Request(), TIMEOUT).success
    ros.wait_for(lambda: sim._time_offset_ns > 0, timeout=TIMEOUT, what="the reset applied")
    steps(250)
    sim.close()
    final_ns = sim.now_ns
    assert sim.engine.step_index == sim.step_index  # close() settled
    assert sum(served) > 500, "the periods were not served from blocks computed ahead"
    assert sim.recorder.messages_out_of_order == 0 and sim.recorder.messages_dropped == 0

    messages, ending = testing.stream_messages(path)
    assert ending == "complete"
    times = {}
    last = 0
    for topic, log_time, _ in messages:  # in file order
        assert log_time >= last, f"log time went back on {topic}"
        last = log_time
        times.setdefault(topic, []).append(log_time)
    tip = np.array(times["/tip/deflection"], dtype=np.int64)
    assert tip[-1] == final_ns, "the last served step is not in the file"
    assert np.array_equal(np.diff(tip), np.full(tip.size - 1, 1_000_000)), "a served step missing or repeated"
    for topic in ("/tip/position", "/joint_states", "/modes"):
        assert times[topic] == times["/tip/deflection"], topic
    run = read_run(path)
    assert len(run.resets) == 1 and list(run.changes.values()) == [{"disturbance.frequency": 40.0}]
    result = resimulate(path)
    assert result.identical and result.compared == tip.size and not result.truncated, result
    check_served_markers_and_margins(path)


def check_served_markers_and_margins(path):
    """The markers and margins served from prepared rows: each marker is the arm at the step it is
    stamped with (its last point the recorded tip position of that step, its first the carriage:
    the recorded joint position, to rounding: the mode shapes are ~1e-17, not 0, at the clamp), on the 30 Hz grid of the simulation clock; each margins message
    is the model's margins for the disturbance frequency in force at its step."""
    from geometry_msgs.msg import PointStamped
    from mcap.reader import SeekingReader
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from visualization_msgs.msg import Marker

    from ftrm_ros.sim.engine import Engine
    tips, joints, markers, margins, change_ns = {}, {}, [], [], None
    with open(path, "rb") as f:
        for _, channel, message in SeekingReader(f).iter_messages():
            topic = channel.topic
            if topic == "/tip/position":
                tips[message.log_time] = deserialize_message(message.data, PointStamped).point
            elif topic == "/joint_states":
                joints[message.log_time] = deserialize_message(message.data, JointState).position[0]
            elif topic == "/beam/marker":
                markers.append((message.log_time, deserialize_message(message.data, Marker)))
            elif topic == "/stability/margins":
                margins.append((message.log_time, list(deserialize_message(message.data, Float64MultiArray).data)))
            elif topic == "/parameter_events" and change_ns is None and message.sequence > 1:
                change_ns = message.log_time
    assert len(markers) >= 20 and change_ns is not None
    for log_time, marker in markers:
        stamp = marker.header.stamp.sec * 1_000_000_000 + marker.header.stamp.nanosec
        assert stamp == log_time and stamp in tips
        k = stamp // 33_333_333  # the first step at or after a multiple of 1/30 s
        assert stamp == -(-k * 33_333_333 // 1_000_000) * 1_000_000
        tip, first = tips[stamp], marker.points[0]
        assert (marker.points[-1].x, marker.points[-1].y, marker.points[-1].z) == (tip.x, tip.y, tip.z)
        assert np.allclose((first.x, first.y, first.z), (0.0, joints[stamp], 0.0), rtol=0, atol=1e-15)
    before, after = Engine({}).margins.margin.tolist(), Engine({"disturbance.frequency": 40.0}).margins.margin.tolist()
    assert before != after
    # At the boundary's own log time a margins step can come just before the change (old values)
    # or with it (new values): both are right.
    assert all(values == before for log_time, values in margins if log_time < change_ns)
    assert all(values == after for log_time, values in margins if log_time > change_ns)
    assert all(values in (before, after) for log_time, values in margins if log_time == change_ns)
    assert any(t < change_ns for t, _ in margins) and any(t > change_ns for t, _ in margins)


class _Publisher:
    def __init__(self, topic):
        self.topic_name = topic

    def get_subscription_count(self):
        return 1


class _Sinks(AheadSinks, FrameSinks):
    """The node's two sink mixins on an engine, without ROS: what they send, in order."""

    def __init__(self, engine):
        self.engine, self._dt_ns, self._time_offset_ns = engine, int(round(engine.dt * 1e9)), 0
        self.recorder = self.viz = self._deferred = None
        self._realtime = True
        names = ["/tip/deflection", "/tip/position", "/joint_states", "/modes", "/clock"]
        self.pub_deflection, self.pub_position, self.pub_joints, self.pub_modes, self.pub_clock = map(_Publisher, names)
        self.topic_deflection, self.topic_position, self.topic_joints, self.topic_modes = names[:4]
        self.topics = {"clock": "/clock"}
        self.sent = []

    def _send(self, pub, data):
        self.sent.append((pub.topic_name, bytes(data)))

    def _rare_steps(self, now):
        return []  # markers, margins and diagnostics: check_served_markers_and_margins


@pytest.mark.parametrize("every", [1, 7, 300, 1000])
def test_a_block_built_in_parts_sends_what_emit_sends_in_its_order(every):
    """A 1000-step block advanced and encoded 250 steps a part, then served, sends the messages of
    one ``_emit`` of the same steps, byte for byte and in the same order: at each step the streams
    in table order, then /clock (at publish periods past a part's length a part has /clock rows
    but no stream row)."""
    from ftrm_ros.sim.engine import Engine
    from ftrm_ros.sim.lookahead import Lookahead
    config = {"sim.publish_clock": True, "sim.clock_rate": 100.0}
    first = 251  # a block starts where the block before it ended: here after one step served from it
    reference = Engine(config)
    reference.advance(first)
    oracle = _Sinks(reference)
    oracle._emit(reference.advance(1000), every)
    engine = Engine(config)
    engine.advance(first - 1)
    sinks, ahead = _Sinks(engine), Lookahead(engine)
    ahead.start(1)
    ahead.serve(1)
    assert ahead.prepare_copy()
    while (block := ahead.prepare_advance(1000, 250)) is None:
        pass
    assert [len(part) for part in block.parts] == [250, 250, 250, 250] and block.first == first
    while not sinks._payload_piece(block, every):
        pass
    sinks._serve_rows(block, 0, 600)
    sinks._serve_rows(block, 600, 1000)
    assert {topic for topic, _ in oracle.sent} == {"/tip/deflection", "/tip/position", "/joint_states", "/modes", "/clock"}
    assert sinks.sent == oracle.sent
