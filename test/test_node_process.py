"""The installed `sim` executable as a separate process, found the way `ros2 run` finds it."""
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix
from mcap.reader import make_reader

from conftest import next_domain_id


def sim_executable() -> Path:
    """`ros2 run ftrm_ros sim` resolves <prefix of ftrm_ros in the ament index>/lib/ftrm_ros/sim."""
    return Path(get_package_prefix("ftrm_ros")) / "lib" / "ftrm_ros" / "sim"


def run_env():
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(next_domain_id())
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def read_summary(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return summary, metadata


def test_runs_for_duration_records_and_exits_zero(tmp_path):
    out = tmp_path / "run.mcap"
    proc = subprocess.run([str(sim_executable()), "--ros-args", "-p", "sim.duration:=1.0",
                           "-p", "sim.realtime_factor:=0.0", "-p", f"record.path:={out}"],
                          env=run_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "simulated 1.000 s" in proc.stdout and "peak |w(L)|" in proc.stdout
    summary, metadata = read_summary(out)
    topics = {c.topic: summary.statistics.channel_message_counts.get(c.id, 0) for c in summary.channels.values()}
    assert topics["/tip/deflection"] == 1000
    assert "rosbag2" in metadata and "ftrm_ros.parameters" in metadata


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_cleanly_with_a_complete_recording(tmp_path, sig):
    import rclpy
    from rclpy.context import Context
    env = run_env()
    out = tmp_path / "run.mcap"
    proc = subprocess.Popen([str(sim_executable()), "--ros-args", "-p", f"record.path:={out}"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    context = Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        probe = rclpy.create_node("probe", context=context)
        # Wait on graph events until the sim node is in our graph cache, then for its reset
        # service; the signal may still land while it finishes its set-up, which must be clean too.
        deadline = time.monotonic() + 30
        while not probe.wait_for_node("/ftrm_sim", 1.0):
            assert time.monotonic() < deadline and proc.poll() is None, "sim did not come up"
        from std_srvs.srv import Trigger
        assert probe.create_client(Trigger, "/reset").wait_for_service(timeout_sec=30)
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        context.try_shutdown()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert "simulated" in stdout
    summary, metadata = read_summary(out)
    assert summary is not None and "rosbag2" in metadata


def test_bad_parameter_fails_fast_with_a_clear_message(tmp_path):
    proc = subprocess.run([str(sim_executable()), "--ros-args", "-p", "beam.length:=-1.0"],
                          env=run_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "beam.length" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run([str(sim_executable()), "--ros-args", "-p", f"record.path:={tmp_path}/missing/x.mcap"],
                          env=run_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "missing" in proc.stderr and "Traceback" not in proc.stderr
