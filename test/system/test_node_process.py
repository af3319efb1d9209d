"""The installed `sim` executable as a separate process, found the way `ros2 run` finds it."""
import re
import signal
import subprocess
import threading
from pathlib import Path

import pytest
from mcap.reader import SeekingReader

from ftrm_ros.testing import child_env as run_env
from ftrm_ros.testing import sim_executable

MCAP_MAGIC = b"\x89MCAP0\r\n"
DT_NS = 1_000_000  # sim.dt default
#: The high-rate streams at the default sim.publish_rate of 1 kHz: one message every step.
STREAMS = ("/tip/deflection", "/tip/position", "/joint_states", "/modes")
#: Every topic the node declares in its recording (node.py ``_register_recording``).
RECORDED_TOPICS = {*STREAMS, "/stability/margins", "/diagnostics", "/beam/marker", "/clock",
                   "/stage/setpoint", "/stage/trajectory", "/parameter_events", "/ftrm_sim/events"}


def simulated_steps(stdout: str) -> int:
    """The step count of the node's closing summary ("simulated T s (N steps since the last reset)")."""
    found = re.search(r"simulated (\d+\.\d{3}) s \((\d+) steps since the last reset\)", stdout)
    assert found, f"no summary line in the node's output:\n{stdout}"
    seconds, steps = float(found.group(1)), int(found.group(2))
    assert seconds == pytest.approx(steps * DT_NS * 1e-9, abs=5e-4)
    return steps


def expected_counts(steps: int) -> dict:
    """Messages per topic after ``steps`` steps of 1 ms (no reset, no inputs).

    Streams every step (1 kHz); /clock every 10 ms of simulation time (its default 100 Hz); margins once at start-up and every 100 ms; diagnostics every
    1 s; the marker on the first step at or after each multiple of 1/30 s (33 333 333 ns):
    one per multiple within the run. One parameter event (the initial set), nothing else.
    """
    end_ns = steps * DT_NS
    counts = {topic: steps for topic in STREAMS}
    counts.update({"/stability/margins": 1 + end_ns // 100_000_000, "/diagnostics": end_ns // 1_000_000_000,
                   "/beam/marker": end_ns // 33_333_333, "/parameter_events": 1, "/clock": end_ns // 10_000_000,
                   "/stage/setpoint": 0, "/stage/trajectory": 0, "/ftrm_sim/events": 0})
    return counts


#: What one step publishes (and records), in the node's order (``_one_step``), at 1 kHz.


def check_complete_recording(path: Path, stdout: str) -> int:
    """The recording of a run without inputs is complete and consistent with its summary line;
    returns the number of steps simulated.

    """
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import deserialize_message
    steps = simulated_steps(stdout)
    data = path.read_bytes()
    assert data.startswith(MCAP_MAGIC) and data.endswith(MCAP_MAGIC), "MCAP magic missing at the start or the end"
    with open(path, "rb") as f:
        reader = SeekingReader(f)  # reads the footer, then the summary section it points to
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None and summary.chunk_indexes
        stats = summary.statistics
        assert {m.name for m in reader.iter_metadata()} >= {"rosbag2", "ftrm_ros.sim.parameters"}
        topic_of = {cid: channel.topic for cid, channel in summary.channels.items()}
        assert sorted(topic_of.values()) == sorted(RECORDED_TOPICS)  # each once
        counts = {topic_of[cid]: stats.channel_message_counts.get(cid, 0) for cid in topic_of}
        expected = expected_counts(steps)
        assert counts == expected, f"after {steps} steps"
        total = sum(expected.values())
        assert stats.message_count == total
        recorded = re.search(r"recorded (\d+) messages to (\S+)(.*)", stdout)
        assert recorded and int(recorded.group(1)) == total and "dropped" not in recorded.group(3), stdout
        # In file order: log times never decrease; per topic the sequence counts every write (no
        # gap: nothing dropped); the tip deflection is stamped at every step, 1 ms apart.
        last_log, sequences, tip_stamps = 0, {}, []
        for _, channel, message in reader.iter_messages(log_time_order=False):
            assert message.log_time >= last_log, f"log time goes back on {channel.topic}"
            last_log = message.log_time
            sequences.setdefault(channel.topic, []).append(message.sequence)
            if channel.topic == "/tip/deflection":
                stamp = deserialize_message(message.data, Vector3Stamped).header.stamp
                tip_stamps.append(stamp.sec * 1_000_000_000 + stamp.nanosec)
                assert tip_stamps[-1] == message.log_time
        assert sum(map(len, sequences.values())) == total
        assert sequences == {t: list(range(1, n + 1)) for t, n in expected.items() if n}
        assert tip_stamps == [k * DT_NS for k in range(1, expected["/tip/deflection"] + 1)]
        # The last message is logged at the end of the run (the last recorded step's time).
        end_ns = expected["/tip/deflection"] * DT_NS  # published first at every step
        assert last_log == stats.message_end_time == max(end_ns, 1)
        assert stats.message_start_time == 1  # start-up records at node time 0 are logged at 1 ns
    return steps


def test_runs_for_duration_records_and_exits_zero(tmp_path):
    out = tmp_path / "run.mcap"
    proc = subprocess.run([str(sim_executable()), "--ros-args", "-p", "sim.duration:=1.0",
                           "-p", "sim.realtime_factor:=0.0", "-p", f"record.path:={out}"],
                          env=run_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "simulated 1.000 s" in proc.stdout and "peak |w(L)|" in proc.stdout
    assert check_complete_recording(out, proc.stdout) == 1000
    check_markers_and_margins(out, 1000)


def check_markers_and_margins(path: Path, steps: int) -> None:
    """The markers and margins recorded as fast as possible (built a block at a time) against the
    engine run alone: each marker the clamp-to-tip line of the step it is stamped with
    (carriage + x e_a + sum_n phi_n(x)/phi_n(L) eta_n along the bending direction), each margins
    message the model's margins."""
    import numpy as np
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray
    from visualization_msgs.msg import Marker

    from ftrm_ros.sim.engine import Engine
    engine = Engine({})
    frame = engine.advance(steps)
    plane = engine.planes[0]
    x = np.linspace(0.0, engine.modal.beam.length, 21)
    markers, margins = [], []
    with open(path, "rb") as f:
        for _, channel, message in SeekingReader(f).iter_messages(topics=["/beam/marker", "/stability/margins"]):
            if channel.topic == "/beam/marker":
                markers.append(deserialize_message(message.data, Marker))
            else:
                margins.append(deserialize_message(message.data, Float64MultiArray))
    assert len(markers) == steps * DT_NS // 33_333_333 and len(margins) == 1 + steps * DT_NS // 100_000_000
    for marker in markers:
        k = (marker.header.stamp.sec * 1_000_000_000 + marker.header.stamp.nanosec) // DT_NS - 1  # frame row
        expected = x[:, None] * engine.geometry.axis.vector + frame.carriage[k]
        expected[:, plane.direction.index] += plane.direction.sign * (frame.eta[k] @ plane.modal.shape_ratio(x))
        got = np.array([[p.x, p.y, p.z] for p in marker.points])
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)
    for msg in margins:
        assert list(msg.data) == engine.margins.margin.tolist() and msg.layout.dim[0].label == "mode"


def _drain(stream, sink):
    for line in stream:
        sink.append(line)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_cleanly_with_a_complete_recording(ros, tmp_path, sig):
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger
    out = tmp_path / "run.mcap"
    proc = subprocess.Popen([str(sim_executable()), "--ros-args", "-p", f"record.path:={out}"],
                            env=run_env(ros.domain_id), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stdout, stderr = [], []
    readers = [threading.Thread(target=_drain, args=(proc.stdout, stdout), daemon=True),
               threading.Thread(target=_drain, args=(proc.stderr, stderr), daemon=True)]
    for reader in readers:
        reader.start()
    try:
        probe = ros.probe()
        diagnostics = []
        got = threading.Event()
        probe.create_subscription(DiagnosticArray, "/diagnostics", lambda m: (diagnostics.append(m), got.set()), 10)
        # Up and running: its reset service answers and it has simulated 1 s (first diagnostics),
        # so that the recording holds every kind of message before the signal lands.
        assert probe.create_client(Trigger, "/reset").wait_for_service(timeout_sec=30), "sim did not come up"
        ros.wait_for(lambda: diagnostics or proc.poll() is not None, timeout=30, event=got,
                     what="the sim's first diagnostics (1 s simulated)")
        assert proc.poll() is None, "".join(stderr)
        proc.send_signal(sig)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        for reader in readers:
            reader.join(timeout=10)
    stdout, stderr = "".join(stdout), "".join(stderr)
    assert proc.returncode == 0, stderr
    assert check_complete_recording(out, stdout) >= 1000


def test_bad_parameter_fails_fast_with_a_clear_message(tmp_path):
    proc = subprocess.run([str(sim_executable()), "--ros-args", "-p", "beam.length:=-1.0"],
                          env=run_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "beam.length" in proc.stderr and "Traceback" not in proc.stderr
    (tmp_path / "plain").write_text("a file, not a folder")
    proc = subprocess.run([str(sim_executable()), "--ros-args", "-p", f"record.path:={tmp_path}/plain/sub/x.mcap"],
                          env=run_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "cannot create the recording folder" in proc.stderr and "plain" in proc.stderr
    assert "Traceback" not in proc.stderr
    # A misspelled parameter of the node's own is refused before anything starts, with a suggestion.
    proc = subprocess.run([str(sim_executable()), "--ros-args", "-p", "sim.dtt:=0.002",
                           "-p", f"record.path:={tmp_path}/never/"],
                          env=run_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "sim.dtt = 0.002 is not allowed: is not a parameter of ftrm_sim (did you mean sim.dt?)" in proc.stderr
    assert not (tmp_path / "never").exists(), "a refused start created the recording folder"
