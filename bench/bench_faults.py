"""Timing under faults and hostile input: the speed targets of the reliability tests, measured.

The tests (``test/system/test_reliability.py``, ``test/ros/test_fuzz_inputs.py``) check these scenarios for
function only (nothing crashes, every message is counted, files are complete, errors are clear,
recovery happens); how fast the node stays while they happen is measured here, against the
installed ``sim`` executable as a subprocess, each scenario in a private ROS domain with localhost
discovery, watched by a probe in this process (``ftrm_ros.testing.Probe``):

``sigkill``
    Recording at 1 kHz; SIGKILL at 2.7 s of simulation. Target: the readable file lacks at most
    the last 0.5 s of what the probe saw published (the recorder flushes every
    ``record.flush_period``, 0.2 s; negative: the file holds more than the probe had seen).
``unwritable``
    Recording; the file's size limit is lowered under the running node (prlimit, EFBIG). Target:
    over the two diagnostics after the error the loop runs at >= 80 % of real time.
``vanishing_subscriber``
    A reliable subscriber to the five streams is SIGKILLed; it stays matched until its lease
    expires (~20 s). Targets over the window from 1 s after the kill to 6 diagnostics later: the
    node loses <= 0.1 s of real time and its windowed real-time factor stays >= 0.9; the tip stream
    keeps >= 200 messages/s with p99 lateness <= 250 ms; once the dead subscriber has left the
    graph (its lease), within 20 s a 2 s window with no shed message, the loop >= 95 % and the
    node's CPU <= 1.5 x before + 5 points.
``clock_jump``
    ``use_sim_time``; an external /clock at 100 Hz for 2 s that jumps back by 60 s halfway.
    Target: the loop (on the wall clock) keeps >= 90 % of real time over those 2 s.
``hostile_messages``
    Motion profile ``setpoint``; 250 seeded adversarial setpoints and trajectories
    (``ftrm_ros.testing.hostile_messages``) 2 ms apart, then a burst of 500 NaN setpoints.
    Targets: the loop keeps >= 90 % of real time over the window, and loses <= 0.25 s.
``oversized_trajectory``
    A trajectory of MAX_TRAJECTORY_POINTS + 20 000 points (0.96 MB: decoded, refused on its
    count), then one of 70 000 (2.24 MB, over MAX_TRAJECTORY_BYTES: refused on its length), each
    followed at once by a ``get_parameters`` service call. Targets, for each: the node logs the
    rejection (its /rosout stamp) within 1 s of the publish, the reply comes within 1 s (the
    executor was not held by the message), and the loop keeps >= 90 % of real time around it.

Run from the repository root::

    export AMENT_PREFIX_PATH=$PWD/.venv ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
    .venv/bin/python bench/bench_faults.py --check              # all scenarios (~2 min)
    .venv/bin/python bench/bench_faults.py sigkill clock_jump --json faults.json

``--check`` exits 1 when a scenario misses a target (each miss is printed).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # never talk to other graphs

from ftrm_ros import testing  # noqa: E402

WAIT_S = 60.0


class Scenario:
    """A node subprocess (``params``), its probe and RSS/CPU sampler; ends them on exit."""

    def __init__(self, name: str, *params: str, work: Path):
        self.name = name
        self.domain = testing.reserve_domain_id()
        self.env = testing.child_env(self.domain)
        self.work = work
        self.out_path, self.err_path = work / f"{name}.stdout", work / f"{name}.stderr"
        with open(self.out_path, "w") as out, open(self.err_path, "w") as err:
            self.sim = testing.spawn(testing.sim_command(*params), self.env, stdout=out, stderr=err)
        self.children: list[subprocess.Popen] = []
        self.probe = self.rss = None
        try:
            self.probe = testing.Probe(self.domain, name=f"bench_{name}")
            self.rss = testing.RssSampler(self.sim.pid)
        except BaseException:
            self.close()
            raise

    def alive(self) -> bool:
        return self.sim.poll() is None

    def wait(self, predicate, what: str, timeout: float = WAIT_S):
        self.probe.wait_for(predicate, timeout, what, self.alive)

    def wait_diagnostics(self, count: int, what: str = "diagnostics"):
        n = len(self.probe.diagnostics)
        self.wait(lambda: len(self.probe.diagnostics) >= n + count, f"{count} {what}")

    def window(self, t0: float, t1: float | None = None) -> dict:
        return testing.window_stats(self.probe, self.rss, t0, time.monotonic() if t1 is None else t1)

    def diag(self, key: str) -> str:
        return self.probe.last_diagnostic(key)

    def __enter__(self):
        try:
            self.wait(lambda: len(self.probe.diagnostics) >= 2 and len(self.probe.arrivals) > 100,
                      "the node's first diagnostics and tip deflections")
        except BaseException:
            self.close()
            raise
        return self

    def close(self):
        for child in self.children:
            testing.kill_group(child)
        testing.kill_group(self.sim)
        if self.rss is not None:
            self.rss.stop()
        if self.probe is not None:
            self.probe.close()

    def __exit__(self, *exc):
        self.close()
        return False


def need(window: dict, key: str, missed: list, what: str):
    """``window[key]``, or None with a clear miss when the window had too few arrivals."""
    if key not in window:
        missed.append(f"{what}: fewer than 2 tip deflections arrived in the window ({window})")
        return None
    return window[key]


def at_least(value, target, label: str, missed: list):
    if value is not None and not value >= target:
        missed.append(f"{label} {value:.4g} < {target:g}")


def at_most(value, target, label: str, missed: list):
    if value is not None and not value <= target:
        missed.append(f"{label} {value:.4g} > {target:g}")


# ---------------------------------------------------------------------------------------------
# scenarios: each returns (figures, missed targets)
# ---------------------------------------------------------------------------------------------

def sigkill(work: Path):
    out = work / "killed.mcap"
    missed: list[str] = []
    with Scenario("sigkill", f"record.path:={out}", work=work) as sc:
        sc.wait(lambda: sc.probe.arrivals[-1][1] >= 2_700_000_000, "2.7 s of simulation")
        last_seen = sc.probe.arrivals[-1][1]
        sc.sim.send_signal(signal.SIGKILL)
        sc.sim.wait(timeout=WAIT_S)
    messages, ending = testing.stream_messages(out)
    tips = [t for topic, t, _ in messages if topic == "/tip/deflection"]
    if not tips:
        missed.append("no tip deflection readable in the killed file")
        return {"ending": str(ending)}, missed
    lost = (last_seen - max(tips)) * 1e-9
    at_most(lost, 0.5, "seconds lost at the end of the file", missed)
    return {"readable_messages": len(messages), "last_seen_s": last_seen * 1e-9, "lost_s": round(lost, 3)}, missed


def unwritable(work: Path):
    out = work / "limited.mcap"
    missed: list[str] = []
    with Scenario("unwritable", f"record.path:={out}", work=work) as sc:
        sc.wait(lambda: out.stat().st_size > 100_000, "100 kB of recording")
        limit = out.stat().st_size + 64 * 1024
        resource.prlimit(sc.sim.pid, resource.RLIMIT_FSIZE, (limit, limit))
        sc.wait(lambda: sc.diag("recording_error"), "the recording error in /diagnostics")
        t_error = time.monotonic()
        sc.wait_diagnostics(2, "diagnostics after the error")
        after = sc.window(t_error)
    loop = need(after, "loop_rate_pct", missed, "loop after the error")
    at_least(loop, 80.0, "loop after the error [% of real time]", missed)
    return {"loop_after_error_pct": loop, "node_cpu_pct": after.get("node_cpu_pct"),
            "error": after.get("diag_recording_error")}, missed


def vanishing_subscriber(work: Path):
    missed: list[str] = []
    with Scenario("vanishing", work=work) as sc:
        sub = testing.spawn([sys.executable, "-m", "ftrm_ros.testing", "subscriber", str(sc.domain)], sc.env,
                            stdout=subprocess.PIPE, text=True)
        sc.children.append(sub)
        testing.LineReader(sub.stdout).wait_for(lambda line: line == "ready", WAIT_S, "the subscriber's 'ready'")
        sc.wait(lambda: sc.probe.node.count_subscribers("/tip/deflection") == 2, "both tip subscriptions in the graph")
        t0 = time.monotonic()
        sc.wait_diagnostics(2, "diagnostics with the subscriber")
        before = sc.window(t0)
        dropped0 = int(sc.diag("dropped_publications"))
        sub.send_signal(signal.SIGKILL)
        sub.wait(timeout=WAIT_S)
        t_kill = time.monotonic()
        lost0 = float(sc.diag("lost_real_time [s]"))
        sc.wait_diagnostics(6, "diagnostics after the kill")
        after = sc.window(t_kill + 1.0)
        shed = int(sc.diag("dropped_publications")) - dropped0
        # Recovery: the dead participant leaves the graph when its lease expires; then a 2 s window
        # with nothing shed, the loop >= 95 % and the node's CPU back near where it was.
        sc.wait(lambda: sc.probe.node.count_subscribers("/tip/deflection") == 1,
                "the dead subscriber to leave the graph (its lease)")
        t_left = time.monotonic() - t_kill
        cpu_target = 1.5 * (before.get("node_cpu_pct") or 0.0) + 5.0
        recovered, t_recovered, window = None, None, {}
        deadline = time.monotonic() + 20.0
        while recovered is None and time.monotonic() < deadline:
            d0, t1 = int(sc.diag("dropped_publications")), time.monotonic()
            sc.wait_diagnostics(2, "diagnostics while recovering")
            window = sc.window(t1)
            if (int(sc.diag("dropped_publications")) == d0 and window.get("loop_rate_pct", 0.0) >= 95.0
                    and (window.get("node_cpu_pct") or math.inf) <= cpu_target):
                recovered, t_recovered = window, time.monotonic() - t_kill
        sc.sim.send_signal(signal.SIGTERM)
        sc.sim.wait(timeout=WAIT_S)
    lost = after["diag_lost_real_time_s"] - lost0 if "diag_lost_real_time_s" in after else None
    if lost is None:
        missed.append("no diagnostics in the window after the kill")
    at_most(lost, 0.1, "real time lost after the kill [s]", missed)
    at_least(after.get("diag_rtf_min"), 0.9, "windowed real-time factor after the kill (min)", missed)
    at_least(need(after, "published_per_s", missed, "stream after the kill"), 200.0, "tip messages/s", missed)
    at_most(after.get("lateness_p99_ms"), 250.0, "p99 lateness [ms]", missed)
    if recovered is None:
        missed.append(f"no 2 s window within 20 s of the dead subscriber leaving the graph with nothing shed, the "
                      f"loop >= 95 % and the node's CPU <= {cpu_target:.0f} % (1.5 x before + 5); last window: "
                      f"loop {window.get('loop_rate_pct')}, CPU {window.get('node_cpu_pct')}")
    return {"node_cpu_before_pct": before.get("node_cpu_pct"), "node_cpu_after_pct": after.get("node_cpu_pct"),
            "lost_s": lost, "rtf_min": after.get("diag_rtf_min"), "published_per_s": after.get("published_per_s"),
            "lateness_p99_ms": after.get("lateness_p99_ms"), "shed": shed,
            "missed_by_probe": after.get("missed_by_probe"),
            "left_graph_after_s": round(t_left, 1),
            "recovered_after_s": None if t_recovered is None else round(t_recovered, 1),
            "node_cpu_recovered_pct": None if recovered is None else recovered.get("node_cpu_pct")}, missed


def clock_jump(work: Path):
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    missed: list[str] = []
    with Scenario("clock", "use_sim_time:=true", work=work) as sc:
        clock = sc.probe.node.create_publisher(Clock, "/clock", 10)
        sc.wait(lambda: clock.get_subscription_count() > 0, "the node's /clock subscription")
        t0, t = time.monotonic(), 100.0
        for i in range(200):  # 2 s of an external clock at 100 Hz that jumps back by 60 s halfway
            t += -60.0 if i == 100 else 0.01
            clock.publish(Clock(clock=Time(sec=int(t), nanosec=int(round((t % 1) * 1e9)) % 10**9)))
            time.sleep(0.01)  # the publisher's pace
        w = sc.window(t0)
    loop = need(w, "loop_rate_pct", missed, "loop while /clock jumps")
    at_least(loop, 90.0, "loop while /clock jumps [% of real time]", missed)
    if w.get("stamps_monotonic") is False:
        missed.append("stamps went backwards")
    return {"loop_pct": loop, "max_gap_ms": w.get("max_gap_ms")}, missed


def hostile_messages(work: Path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from ftrm_ros.sim.reference import InputError, reference_from_message
    missed: list[str] = []
    with Scenario("hostile", "motion.profile:=setpoint", "stage.max_acceleration:=10000.0",
                  "stage.servo_bandwidth:=200.0", work=work) as sc:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        pubs = {"setpoint": sc.probe.node.create_publisher(JointTrajectoryPoint, "/stage/setpoint", qos),
                "trajectory": sc.probe.node.create_publisher(JointTrajectory, "/stage/trajectory", qos)}
        sc.wait(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), "the node's input subscriptions")
        rejected0, lost0 = int(sc.diag("rejected_inputs")), float(sc.diag("lost_real_time [s]"))
        t0, bad = time.monotonic(), 0
        for kind, msg in testing.hostile_messages(random.Random(20260606), 250):
            try:
                reference_from_message(kind, msg)
            except InputError:
                bad += 1
            pubs[kind].publish(msg)
            time.sleep(0.002)  # the publisher's pace
        for _ in range(500):
            pubs["setpoint"].publish(JointTrajectoryPoint(positions=[math.nan]))
        sc.wait_diagnostics(2, "diagnostics after the burst")
        w = sc.window(t0)
        rejected = int(sc.diag("rejected_inputs")) - rejected0
        lost = float(sc.diag("lost_real_time [s]")) - lost0
    loop = need(w, "loop_rate_pct", missed, "loop under hostile input")
    at_least(loop, 90.0, "loop under hostile input [% of real time]", missed)
    at_most(lost, 0.25, "real time lost [s]", missed)
    return {"bad_sent": bad, "rejected_incl_burst": rejected, "loop_pct": loop, "lost_s": round(lost, 3),
            "max_gap_ms": w.get("max_gap_ms")}, missed


def oversized_trajectory(work: Path):
    import threading

    from rcl_interfaces.msg import Log
    from rcl_interfaces.srv import GetParameters
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectory

    from ftrm_ros.ros.node import NODE_NAME
    from ftrm_ros.sim.reference import MAX_TRAJECTORY_BYTES, MAX_TRAJECTORY_POINTS
    missed: list[str] = []
    figures: dict = {}
    # Decoded, then refused on the count; and refused on the byte length without decoding.
    sizes = {"decoded": MAX_TRAJECTORY_POINTS + 20_000, "by_length": MAX_TRAJECTORY_BYTES // 32 + 7_500}
    with Scenario("oversized", "motion.profile:=setpoint", work=work) as sc:
        pub = sc.probe.node.create_publisher(JointTrajectory, "/stage/trajectory",
                                             QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        client = sc.probe.node.create_client(GetParameters, f"/{NODE_NAME}/get_parameters")
        warnings: list[tuple[float, str]] = []  # (the node's log stamp [s, system clock], text)
        rosout = sc.probe.node.create_subscription(
            Log, "/rosout", lambda m: warnings.append((m.stamp.sec + 1e-9 * m.stamp.nanosec, m.msg))
            if m.msg.startswith("rejected stage/trajectory") else None,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        sc.wait(lambda: pub.get_subscription_count() > 0 and client.service_is_ready()
                and testing.subscription_matched(sc.probe.node, rosout, NODE_NAME),
                "the node's trajectory subscription, parameter service and /rosout")
        for label, points in sizes.items():
            data = testing.trajectory_cdr(points)
            rejected0, warned0 = int(sc.diag("rejected_inputs")), len(warnings)
            done = threading.Event()
            t0, t0_wall = time.monotonic(), time.time()
            pub.publish(data)
            future = client.call_async(GetParameters.Request(names=["motion.profile"]))
            future.add_done_callback(lambda _, done=done: done.set())
            if not done.wait(WAIT_S):
                raise TimeoutError(f"no reply from get_parameters after the {label} trajectory")
            reply_s = time.monotonic() - t0
            sc.wait(lambda rejected0=rejected0: int(sc.diag("rejected_inputs")) > rejected0,
                    f"the {label} trajectory's rejection in /diagnostics")
            sc.wait(lambda warned0=warned0: len(warnings) > warned0, f"the {label} trajectory's warning on /rosout")
            rejected_s = warnings[warned0][0] - t0_wall  # when the node logged the rejection
            sc.wait_diagnostics(2, "diagnostics after the rejection")
            w = sc.window(t0 - 1.0)
            loop = need(w, "loop_rate_pct", missed, f"loop around the {label} trajectory")
            at_most(rejected_s, 1.0, f"rejection of the {label} trajectory ({points} points) after [s]", missed)
            at_most(reply_s, 1.0, f"service reply after the {label} trajectory [s]", missed)
            at_least(loop, 90.0, f"loop around the {label} trajectory [% of real time]", missed)
            figures.update({f"{label}_points": points, f"{label}_mb": round(len(data) / 1e6, 2),
                            f"{label}_rejected_after_s": round(rejected_s, 3),
                            f"{label}_reply_s": round(reply_s, 3), f"{label}_loop_pct": loop,
                            f"{label}_max_gap_ms": w.get("max_gap_ms")})
    return figures, missed


SCENARIOS = {f.__name__: f for f in (sigkill, unwritable, vanishing_subscriber, clock_jump, hostile_messages,
                                     oversized_trajectory)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                        help=f"which to run (default all): {', '.join(SCENARIOS)}")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    parser.add_argument("--check", action="store_true", help="exit 1 when a scenario misses a target")
    args = parser.parse_args(argv)
    names = args.scenarios or list(SCENARIOS)
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        parser.error(f"unknown scenario(s) {', '.join(unknown)}; choose from {', '.join(SCENARIOS)}")
    print(f"bench_faults: {', '.join(names)}; {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}")
    results, all_missed = {}, []
    with tempfile.TemporaryDirectory(prefix="ftrm_faults_") as tmp:
        for name in names:
            work = Path(tmp) / name
            work.mkdir()
            try:
                figures, missed = SCENARIOS[name](work)
            except (testing.NodeDied, TimeoutError) as exc:
                tail = "".join(f.read_text()[-1500:] for f in work.glob("*.stderr"))
                figures, missed = {"error": str(exc)}, [f"{exc}\n{tail}"]
            figures["load_1min"] = round(os.getloadavg()[0], 2)
            results[name] = {"figures": figures, "missed": missed}
            shown = ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in figures.items())
            print(f"  {name}: {shown}")
            for line in missed:
                print(f"    MISSED: {line}")
            all_missed += [f"{name}: {m}" for m in missed]
    if args.json:
        args.json.write_text(json.dumps(results, indent=2, default=str))
    if args.check:
        print("check: " + ("all targets met" if not all_missed else f"{len(all_missed)} target(s) missed"))
        return 1 if all_missed else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
