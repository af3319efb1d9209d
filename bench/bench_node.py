"""Real-time benchmark of the `sim` node, measured from another process.

For each configuration the node runs as a subprocess (the installed executable, found the way
`ros2 run` finds it) in its own ROS domain; this process subscribes to `tip/deflection` and logs
every arrival. Reported: messages received vs expected over the window, inter-arrival p50/p99/max,
the achieved real-time factor (simulated time over wall time, from the stamps of the first and last
message and their arrival times), the node's CPU (utime+stime from /proc over the window, % of
one core) and its RSS; then the as-fast-as-possible mode (realtime_factor 0) with all topics.

    .venv/bin/python bench/bench_node.py [--seconds 30] [--quick] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ftrm_ros.testing import reserve_domain_id, sim_executable

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def measure(label: str, params: dict, seconds: float, domain: int, extra_args=()) -> dict:
    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    args = [sim_executable(), *extra_args, "--ros-args"]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("bench_subscriber", context=context)
    arrivals, stamps = [], []

    def on_msg(msg):
        arrivals.append(time.perf_counter())
        stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
    node.create_subscription(Vector3Stamped, "/tip/deflection", on_msg, QoSProfile(depth=1000))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 60
        while not arrivals:  # wait for the first message (start-up and discovery excluded)
            executor.spin_once(timeout_sec=0.1)
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError(f"{label}: no message from the sim")
        warm = time.monotonic() + 2.0
        while time.monotonic() < warm:
            executor.spin_once(timeout_sec=0.05)
        start_index = len(arrivals)
        cpu0, wall0 = cpu_seconds(proc.pid), time.monotonic()
        rss0 = rss_mb(proc.pid)
        end = wall0 + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        cpu1, wall1 = cpu_seconds(proc.pid), time.monotonic()
        rss1 = rss_mb(proc.pid)
        stop_index = len(arrivals)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out = ""
        context.try_shutdown()
    a = np.array(arrivals[start_index:stop_index])
    s = np.array(stamps[start_index:stop_index])
    period = 1.0 / params.get("sim.publish_rate", 1000.0)
    expected = round((s[-1] - s[0]) / period) + 1
    gaps = np.diff(a) * 1e3
    return {
        "config": label, "window_s": round(wall1 - wall0, 2), "received": int(a.size), "expected": int(expected),
        "received_pct": 100.0 * a.size / expected,
        "interarrival_p50_ms": float(np.percentile(gaps, 50)), "interarrival_p99_ms": float(np.percentile(gaps, 99)),
        "interarrival_max_ms": float(gaps.max()),
        "realtime_factor": float((s[-1] - s[0]) / (a[-1] - a[0])),
        "cpu_pct_of_one_core": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
        "rss_mb_start": rss0, "rss_mb_end": rss1,
        "summary": [line for line in out.splitlines() if "overruns" in line or "recorded" in line],
    }


def fast_mode(duration: float, domain: int, record: bool, publish_rate: float = 1000.0) -> dict:
    params = {"sim.realtime_factor": 0.0, "sim.duration": duration, "sim.publish_rate": publish_rate}
    with tempfile.TemporaryDirectory() as tmp:
        if record:
            params["record.path"] = f"{tmp}/"  # a folder: each run gets its own file
        args = [str(sim_executable()), "--ros-args"] + sum((["-p", f"{k}:={v}"] for k, v in params.items()), [])
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        walls = []
        for sim_s in (0.001, duration):  # start-up and shutdown alone, then the whole run
            run_args = [a if not a.startswith("sim.duration:=") else f"sim.duration:={sim_s}" for a in args]
            t0 = time.monotonic()
            subprocess.run(run_args, env=env, capture_output=True, text=True, timeout=600, check=True)
            walls.append(time.monotonic() - t0)
    return {"config": f"fast, all topics, streams at {publish_rate:g} Hz{' + recording' if record else ''}",
            "sim_s": duration, "process_wall_s": round(walls[1], 2), "startup_and_shutdown_s": round(walls[0], 2),
            "realtime_factor": round(duration / (walls[1] - walls[0]), 2)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--quick", action="store_true", help="5 s windows")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--fast-only", action="store_true", help="only the as-fast-as-possible runs")
    args = parser.parse_args(argv)
    seconds = 5.0 if args.quick else args.seconds
    domain = reserve_domain_id()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        configs = [
            ("1 kHz, 5 modes, no recording", {"sim.publish_rate": 1000.0}, ()),
            ("1 kHz, 5 modes, recording", {"sim.publish_rate": 1000.0, "record.path": f"{tmp}/rt.mcap"}, ()),
            ("1 kHz, 5 modes, EventsExecutor", {"sim.publish_rate": 1000.0}, ("--executor", "events")),
        ]
        for label, params, extra in ([] if args.fast_only else configs):
            try:
                results.append(measure(label, params, seconds, domain, extra))
            except RuntimeError as err:
                results.append({"config": label, "error": str(err)})
            domain = reserve_domain_id()
    fast_s = 5.0 if args.quick else 20.0
    for record, rate in ((False, 1000.0), (True, 1000.0), (False, 100.0), (True, 100.0)):
        results.append(fast_mode(fast_s, reserve_domain_id(), record=record, publish_rate=rate))
    for r in results:
        print(json.dumps(r))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
