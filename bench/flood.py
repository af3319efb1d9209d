"""Input flood against the `sim` node: setpoints at 10 kHz from two publisher processes.

The project's issue 6: "Setpoints at 10 kHz from two publishers while the node runs at 1 kHz:
the loop rate stays >= 95 % of nominal, memory bounded (no unbounded queues)."

What it does, all on this machine, in a private ROS domain with localhost discovery:

1. starts the installed ``sim`` executable (``get_package_prefix("ftrm_ros")/lib/ftrm_ros/sim``) as a
   subprocess: ``motion.profile:=setpoint``, 1 kHz physics and 1 kHz publishing in real time,
   optionally recording (``--record DIR``);
2. measures a ``--baseline`` window without inputs;
3. starts ``--publishers`` publisher processes (this script with ``--publisher``), each sending
   ``stage/setpoint`` (JointTrajectoryPoint, a slow 1 cm sine; ``--bad-fraction`` of them NaN) at
   ``--rate`` Hz for ``--seconds`` s, paced in 1 ms bursts;
4. measures the flood window and an ``--after`` window, then stops the node with SIGTERM.

Measured in each window:

- loop rate: simulation steps per wall second, from the ``/tip/deflection`` messages a probe in
  this process receives (stamp span / dt over the span of their DDS source timestamps), in % of
  nominal (1 kHz);
- the messages published per wall second, the longest gap between two of them and the p99
  lateness of their publication against the simulation clock (how bursty the loop became), all
  from the DDS source timestamps (when the node published), so the probe's own lag does not count;
- ``achieved_realtime_factor``, ``step_overruns``, ``lost_real_time``, ``rejected_inputs`` from the
  node's own ``/diagnostics`` (1 Hz on the simulation clock);
- the node's RSS (``VmRSS`` of ``/proc/PID/status``, every 0.25 s): at the start and end of each
  window and its maximum; the growth over the flood is what "memory bounded" is about.

``--huge-trajectory N`` adds a last phase: one ``stage/trajectory`` of N points (N = 1000000 for the
issue's "a trajectory with 10^6 points"; ~32 MB of CDR, built directly as bytes) is published and
the stall it causes in the node is measured (the longest arrival gap, lost real time, time until
the node counted the rejection, the RSS peak).

Run from the repository root (each bench process uses its own domain id)::

    export AMENT_PREFIX_PATH=$PWD/.venv ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
    .venv/bin/python bench/flood.py                       # 20 s at 2 x 10 kHz
    .venv/bin/python bench/flood.py --huge-trajectory 1000000 --json flood.json

``run_flood`` is also used by ``test/test_reliability.py`` (a short flood with loose bounds).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # never talk to other graphs

NOMINAL_RATE_HZ = 1000.0
DT_S = 0.001


# ---------------------------------------------------------------------------------------------
# processes
# ---------------------------------------------------------------------------------------------

def sim_executable() -> Path:
    from ament_index_python.packages import get_package_prefix
    return Path(get_package_prefix("ftrm_ros")) / "lib" / "ftrm_ros" / "sim"


def child_env(domain_id: int) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def spawn(cmd: list, env: dict, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **kwargs) -> subprocess.Popen:
    """A child in its own session (process group), so that ``kill_group`` ends it and its children."""
    return subprocess.Popen([str(c) for c in cmd], env=env, stdout=stdout, stderr=stderr,
                            start_new_session=True, **kwargs)


def kill_group(proc: subprocess.Popen, sig=signal.SIGKILL, wait: float = 10.0) -> None:
    """Signal the child's process group (never anything else) and reap it."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
    try:
        proc.wait(timeout=wait)
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=wait)


def cpu_s(pid: int) -> float | None:
    """CPU time (user + system, all threads) of ``pid`` so far [s], or None once it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def runqueue_wait_s(pid: int) -> float | None:
    """Time the process's threads have spent runnable but waiting for a CPU, summed over its
    threads [s] (``/proc/PID/task/*/schedstat``, second field): CPU starvation. Divided by the
    wall time it can exceed 100 % (several threads waiting at once)."""
    total, found = 0, False
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except (FileNotFoundError, ProcessLookupError):
        return None
    for tid in tasks:
        try:
            with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
                total += int(f.read().split()[1])
                found = True
        except (OSError, IndexError, ValueError):
            continue  # a thread that just ended
    return total * 1e-9 if found else None


def rss_mb(pid: int) -> float | None:
    """Resident set size of ``pid`` [MB] from /proc, or None once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


class RssSampler:
    """Samples the RSS [MB] and CPU time [s] of one process every ``period`` s on a thread."""

    def __init__(self, pid: int, period: float = 0.25):
        self.pid, self.period = pid, period
        self.samples: list[tuple[float, float]] = []
        self.cpu: list[tuple[float, float]] = []
        self.wait: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            value = rss_mb(self.pid)
            if value is None:
                return
            now = time.monotonic()
            self.samples.append((now, value))
            cpu, wait = cpu_s(self.pid), runqueue_wait_s(self.pid)
            if cpu is not None:
                self.cpu.append((now, cpu))
            if wait is not None:
                self.wait.append((now, wait))
            self._stop.wait(self.period)

    def between(self, t0: float, t1: float) -> list[float]:
        return [v for t, v in self.samples if t0 <= t <= t1]

    def cpu_pct(self, t0: float, t1: float, series=None) -> float | None:
        """CPU used over [t0, t1] in % of one core (or, for ``series=self.wait``, the time its
        threads waited for a CPU, summed, in % of the window)."""
        inside = [(t, c) for t, c in (self.cpu if series is None else series) if t0 <= t <= t1]
        if len(inside) < 2 or inside[-1][0] <= inside[0][0]:
            return None
        return 100.0 * (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=2)


# ---------------------------------------------------------------------------------------------
# the probe: what the node publishes, seen from outside
# ---------------------------------------------------------------------------------------------

class NodeDied(RuntimeError):
    """The node under test exited; ``run_flood`` adds the end of its stderr."""


class Probe:
    """An rclpy context of its own in ``domain_id`` with an executor thread; keeps every
    ``/tip/deflection`` (when the node published it, its stamp, when it arrived) and every
    ``/diagnostics`` simulator status."""

    def __init__(self, domain_id: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Vector3Stamped
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("flood_probe", context=self.context)
        self.arrivals: list[tuple[float, int, float]] = []  # (published, stamp [ns], received), monotonic s
        self._wall_minus_monotonic = time.time() - time.monotonic()
        self.diagnostics: list[tuple[float, dict]] = []
        self.event = threading.Event()
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(Vector3Stamped, "/tip/deflection", self._on_tip, qos)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutdown races
                return

    def _on_tip(self, msg, info):
        # The writer's source timestamp (system clock) on the monotonic scale: when the node
        # published, whatever the lag of this probe's own executor.
        published = info["source_timestamp"] * 1e-9 - self._wall_minus_monotonic
        self.arrivals.append((published, msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                              time.monotonic()))
        self.event.set()

    def _on_diag(self, msg):
        for status in msg.status:
            if status.name.endswith("simulator"):
                values = {kv.key: kv.value for kv in status.values}
                values["_message"] = status.message
                self.diagnostics.append((time.monotonic(), values))
                self.event.set()

    def wait_for(self, predicate, timeout: float, what: str, alive=None):
        deadline = time.monotonic() + timeout
        while not predicate():
            if alive is not None and not alive():
                raise NodeDied(f"the node exited while waiting for {what}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
            self.event.wait(0.05)
            self.event.clear()

    def close(self):
        self._stop.set()
        self._thread.join(timeout=5)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def window_stats(probe: Probe, rss: RssSampler | None, t0: float, t1: float) -> dict:
    """Loop rate, arrival statistics, diagnostics and RSS over the wall window [t0, t1]."""
    arr = [(t, s, r) for t, s, r in list(probe.arrivals) if t0 <= t <= t1]
    out: dict = {"wall_s": round(t1 - t0, 3), "received": len(arr)}
    if len(arr) >= 2:
        (ta, sa, _), (tb, sb, _) = arr[0], arr[-1]
        span = tb - ta
        steps = (sb - sa) * 1e-9 / DT_S
        out["loop_rate_hz"] = steps / span if span > 0 else 0.0
        out["loop_rate_pct"] = 100.0 * out["loop_rate_hz"] / NOMINAL_RATE_HZ
        out["published_per_s"] = (len(arr) - 1) / span if span > 0 else 0.0
        out["missed_by_probe"] = int(round(steps)) + 1 - len(arr)
        gaps = [b[0] - a[0] for a, b in zip(arr, arr[1:])]
        out["max_gap_ms"] = 1e3 * max(gaps)
        late = sorted((t - ta) - (s - sa) * 1e-9 for t, s, _ in arr)
        base = late[len(late) // 2]
        out["lateness_p99_ms"] = 1e3 * (late[min(len(late) - 1, int(0.99 * len(late)))] - base)
        lag = sorted(r - t for t, _, r in arr)
        out["probe_lag_p99_ms"] = 1e3 * lag[min(len(lag) - 1, int(0.99 * len(lag)))]
        stamps = [s for _, s, _ in arr]
        out["stamps_monotonic"] = all(b > a for a, b in zip(stamps, stamps[1:]))
    diags = [d for t, d in probe.diagnostics if t0 <= t <= t1]
    if diags:
        rtf = [float(d["achieved_realtime_factor"]) for d in diags]
        out["diag_rtf_min"], out["diag_rtf_last"] = min(rtf), rtf[-1]
        out["diag_overruns"] = int(diags[-1]["step_overruns"])
        out["diag_lost_real_time_s"] = float(diags[-1]["lost_real_time [s]"])
        out["diag_rejected_inputs"] = int(diags[-1]["rejected_inputs"])
        if "dropped_messages" in diags[-1]:
            out["diag_recorded"] = int(diags[-1]["recorded_messages"])
            out["diag_dropped"] = int(diags[-1]["dropped_messages"])
            out["diag_recording_error"] = diags[-1]["recording_error"]
    if rss is not None:
        values = rss.between(t0, t1)
        if values:
            out["rss_start_mb"], out["rss_end_mb"], out["rss_max_mb"] = values[0], values[-1], max(values)
        out["node_cpu_pct"] = rss.cpu_pct(t0, t1)
        out["node_runqueue_wait_pct"] = rss.cpu_pct(t0, t1, rss.wait)
    try:
        out["load_1min"] = os.getloadavg()[0]
    except OSError:
        pass
    return out


# ---------------------------------------------------------------------------------------------
# publisher processes
# ---------------------------------------------------------------------------------------------

def publisher_main(args) -> int:
    """One flooding publisher: ``--rate`` setpoints/s for ``--seconds`` s, paced in 1 ms bursts."""
    if args.publisher_nice:
        os.nice(args.publisher_nice)
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectoryPoint
    rclpy.init(domain_id=args.domain)
    node = rclpy.create_node(f"flood_publisher_{os.getpid()}")
    pub = node.create_publisher(JointTrajectoryPoint, "/stage/setpoint",
                                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() == 0:  # the graph cache is filled by discovery events
        if time.monotonic() > deadline:
            print(json.dumps({"error": "no subscriber"}), flush=True)
            return 1
        rclpy.spin_once(node, timeout_sec=0.05)
    rng = random.Random(os.getpid())
    msg = JointTrajectoryPoint(positions=[0.0])
    start = time.monotonic()
    print(json.dumps({"started": start}), flush=True)
    sent = bad = 0
    end = start + args.seconds
    while True:
        now = time.monotonic()
        if now >= end:
            break
        due = int((now - start) * args.rate)
        while sent < due:
            if rng.random() < args.bad_fraction:
                msg.positions = [math.nan]
                bad += 1
            else:
                msg.positions = [0.01 * math.sin(2.0 * math.pi * 0.5 * (now - start))]
            pub.publish(msg)
            sent += 1
        time.sleep(0.001)
    elapsed = time.monotonic() - start
    print(json.dumps({"sent": sent, "bad": bad, "seconds": elapsed, "rate_hz": sent / elapsed,
                      "cpu_pct": 100.0 * time.process_time() / elapsed}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


# ---------------------------------------------------------------------------------------------
# a trajectory of N points as CDR bytes
# ---------------------------------------------------------------------------------------------

def trajectory_cdr(n: int, joint: str = "stage", step_ns: int = 1_000_000) -> bytes:
    """The CDR bytes (little endian, as ``serialize_message``) of a JointTrajectory for ``joint``
    with ``n`` points: positions [i * 1e-6], time_from_start i * ``step_ns``, nothing else.

    Building 10^6 JointTrajectoryPoint objects in Python takes tens of seconds; this takes ~0.1 s.
    With one joint named as here, every point starts at an offset of 4 modulo 8 and so is exactly
    32 bytes (u32 1, f64 position, three empty sequences, Duration); ``test_fuzz_inputs`` checks
    the bytes against ``deserialize_message``.
    """
    import numpy as np
    body = bytearray()
    body += struct.pack("<iI", 0, 0)                     # header.stamp
    body += struct.pack("<I", 1) + b"\x00"                # header.frame_id = ""
    body += b"\x00" * (-len(body) % 4)
    name = joint.encode() + b"\x00"
    body += struct.pack("<II", 1, len(name)) + name       # joint_names = [joint]
    body += b"\x00" * (-len(body) % 4)
    body += struct.pack("<I", n)                          # points
    if n and len(body) % 8 != 4:
        raise ValueError("this layout needs the first point at an offset of 4 modulo 8: use another joint name")
    rec = np.zeros(n, dtype=np.dtype([("len", "<u4"), ("pos", "<f8"), ("v", "<u4"), ("a", "<u4"),
                                      ("e", "<u4"), ("sec", "<i4"), ("ns", "<u4")]))
    rec["len"] = 1
    rec["pos"] = np.arange(n) * 1e-6
    t = np.arange(n, dtype=np.int64) * step_ns
    rec["sec"], rec["ns"] = t // 1_000_000_000, t % 1_000_000_000
    return b"\x00\x01\x00\x00" + bytes(body) + rec.tobytes()


# ---------------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------------

@dataclass
class FloodResult:
    baseline: dict = field(default_factory=dict)
    flood: dict = field(default_factory=dict)
    after: dict = field(default_factory=dict)
    huge: dict = field(default_factory=dict)
    publishers: list = field(default_factory=list)
    rss_growth_flood_mb: float | None = None
    exit_code: int | None = None
    node_stdout: str = ""
    node_stderr: str = ""
    recording: str | None = None

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in ("node_stdout", "node_stderr")} | {
            "node_summary": self.node_stdout.strip().splitlines()[-6:]}


def run_flood(domain_id: int, seconds: float = 20.0, rate: float = 10_000.0, publishers: int = 2,
              baseline: float = 5.0, after: float = 3.0, bad_fraction: float = 0.01,
              record_dir: Path | None = None, huge_trajectory: int = 0, work_dir: Path | None = None,
              stop_signal=signal.SIGTERM, executor: str = "single", publisher_nice: int = 0) -> FloodResult:
    """Run the whole flood; every process started here is ended before returning."""
    import tempfile
    work = Path(work_dir or tempfile.mkdtemp(prefix="ftrm_flood_"))
    env = child_env(domain_id)
    cmd = [sim_executable(), "--executor", executor, "--ros-args", "-p", "motion.profile:=setpoint", "-p", "disturbance.amplitude:=0.0",
           "-p", "sim.dt:=0.001", "-p", "sim.publish_rate:=1000.0", "-p", "sim.realtime_factor:=1.0"]
    if record_dir is not None:
        cmd += ["-p", f"record.path:={Path(record_dir)}/"]
    result = FloodResult()
    out_path, err_path = work / "sim.stdout", work / "sim.stderr"
    probe = rss = None
    pubs: list[subprocess.Popen] = []
    with open(out_path, "w") as out, open(err_path, "w") as err:
        sim = spawn(cmd, env, stdout=out, stderr=err)
    try:
        probe = Probe(domain_id)
        rss = RssSampler(sim.pid)
        alive = lambda: sim.poll() is None  # noqa: E731
        probe.wait_for(lambda: len(probe.arrivals) > 100, 60, "the node's first 100 tip deflections", alive)
        # Warm-up: past the node's start-up catch-up, until its first diagnostics are out.
        probe.wait_for(lambda: len(probe.diagnostics) >= 2, 60, "two diagnostics", alive)
        t0 = time.monotonic()
        time.sleep(baseline)  # a measurement window of fixed length, not a wait for an event
        result.baseline = window_stats(probe, rss, t0, time.monotonic())
        if publishers > 0:
            pub_cmd = [sys.executable, Path(__file__).resolve(), "--publisher", "--domain", str(domain_id),
                       "--rate", str(rate), "--seconds", str(seconds), "--bad-fraction", str(bad_fraction),
                       "--publisher-nice", str(publisher_nice)]
            pubs = [spawn(pub_cmd, env, stdout=subprocess.PIPE, text=True) for _ in range(publishers)]
            starts = []
            for p in pubs:
                line = p.stdout.readline()
                if not line:
                    raise RuntimeError("a publisher exited before starting")
                starts.append(json.loads(line).get("started", time.monotonic()))
            t1 = max(starts)
            reports = [json.loads(p.stdout.readline() or "{}") for p in pubs]  # each returns after its seconds
            t2 = min(s + r.get("seconds", seconds) for s, r in zip(starts, reports))
            for p in pubs:
                p.wait(timeout=30)
            result.publishers = reports
            result.flood = window_stats(probe, rss, t1, t2)
            rss_values = rss.between(t1 - 0.5, t2 + 0.5)
            if rss_values:
                result.rss_growth_flood_mb = rss_values[-1] - rss_values[0]
        t3 = time.monotonic()
        time.sleep(after)
        result.after = window_stats(probe, rss, t3, time.monotonic())
        if not alive():
            raise NodeDied("the node died during the flood")
        if huge_trajectory:
            result.huge = huge_trajectory_phase(probe, rss, huge_trajectory, alive)
        kill_group(sim, stop_signal, wait=60)
        result.exit_code = sim.returncode
    except NodeDied as exc:
        kill_group(sim)
        raise NodeDied(f"{exc} (exit code {sim.returncode}); its stderr ends with:\n"
                       + err_path.read_text()[-3000:]) from None
    finally:
        for p in pubs:
            kill_group(p)
        kill_group(sim)
        if rss is not None:
            rss.stop()
        if probe is not None:
            probe.close()
    result.node_stdout, result.node_stderr = out_path.read_text(), err_path.read_text()
    if record_dir is not None:
        files = sorted(Path(record_dir).glob("*.mcap"))
        result.recording = str(files[-1]) if files else None
    return result


def huge_trajectory_phase(probe: Probe, rss: RssSampler, points: int, alive) -> dict:
    """Publish one ``points``-point trajectory and measure the stall it causes."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectory
    data = trajectory_cdr(points)
    pub = probe.node.create_publisher(JointTrajectory, "/stage/trajectory",
                                      QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
    probe.wait_for(lambda: pub.get_subscription_count() > 0, 30, "the node's trajectory subscription", alive)
    rejected_before = int(probe.diagnostics[-1][1]["rejected_inputs"]) if probe.diagnostics else 0
    lost_before = float(probe.diagnostics[-1][1]["lost_real_time [s]"]) if probe.diagnostics else 0.0
    t0 = time.monotonic()
    pub.publish(data)
    published = time.monotonic()
    probe.wait_for(lambda: probe.diagnostics and int(probe.diagnostics[-1][1]["rejected_inputs"]) > rejected_before,
                   300, "the node to count the rejection", alive)
    t_rejected = probe.diagnostics[-1][0]
    # Two more diagnostics after the rejection, so that the loop's recovery is in the window.
    n = len(probe.diagnostics)
    probe.wait_for(lambda: len(probe.diagnostics) >= n + 2, 60, "diagnostics after the rejection", alive)
    t1 = time.monotonic()
    stats = window_stats(probe, rss, t0 - 1.0, t1)
    last = probe.diagnostics[-1][1]
    return {"points": points, "cdr_mb": round(len(data) / 1e6, 1), "publish_s": round(published - t0, 3),
            "rejected_within_s": round(t_rejected - t0, 2),
            "lost_real_time_s": round(float(last["lost_real_time [s]"]) - lost_before, 3),
            "max_gap_ms": stats.get("max_gap_ms"), "rss_before_mb": stats.get("rss_start_mb"),
            "rss_peak_mb": stats.get("rss_max_mb"), "rss_after_mb": rss_mb(rss.pid)}


def print_report(r: FloodResult, args) -> None:
    def row(name, w):
        if not w:
            return
        print(f"  {name:9s} loop {w.get('loop_rate_pct', float('nan')):6.2f} % of 1 kHz | published "
              f"{w.get('published_per_s', 0):7.1f}/s | max gap {w.get('max_gap_ms', float('nan')):7.1f} ms | p99 late "
              f"{w.get('lateness_p99_ms', float('nan')):6.1f} ms | diag rtf min {w.get('diag_rtf_min', float('nan')):.4f} | "
              f"RSS {w.get('rss_start_mb', float('nan')):.1f} -> {w.get('rss_end_mb', float('nan')):.1f} "
              f"(max {w.get('rss_max_mb', float('nan')):.1f}) MB | overruns {w.get('diag_overruns', '?')} | "
              f"rejected {w.get('diag_rejected_inputs', '?')} | node CPU {w.get('node_cpu_pct') or float('nan'):.0f} %, "
              f"threads waited for a CPU {w.get('node_runqueue_wait_pct') or float('nan'):.0f} % | "
              f"load {w.get('load_1min', float('nan')):.2f}")
    print(f"flood: {args.publishers} publishers x {args.rate:g} Hz for {args.seconds:g} s, "
          f"bad fraction {args.bad_fraction:g}, recording {'on' if args.record else 'off'}, "
          f"node executor {args.executor}, publishers at nice {args.publisher_nice}, {os.cpu_count()} CPUs")
    for p in r.publishers:
        print(f"  publisher sent {p.get('sent')} ({p.get('rate_hz', 0):.0f} Hz achieved, {p.get('bad')} NaN, "
              f"CPU {p.get('cpu_pct', float('nan')):.0f} % of a core)")
    row("baseline", r.baseline)
    row("flood", r.flood)
    row("after", r.after)
    if r.rss_growth_flood_mb is not None:
        print(f"  RSS growth over the flood: {r.rss_growth_flood_mb:+.2f} MB")
    if r.huge:
        h = r.huge
        print(f"  huge trajectory: {h['points']} points ({h['cdr_mb']} MB CDR): rejected within "
              f"{h['rejected_within_s']} s, lost real time {h['lost_real_time_s']} s, longest gap "
              f"{h['max_gap_ms']:.0f} ms, RSS {h['rss_before_mb']:.0f} -> peak {h['rss_peak_mb']:.0f} -> "
              f"{h['rss_after_mb'] or float('nan'):.0f} MB")
    print(f"  node exit code {r.exit_code}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--publisher", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--domain", type=int, default=None, help="ROS domain id (default: random 1..200)")
    parser.add_argument("--seconds", type=float, default=20.0, help="flood length [s]")
    parser.add_argument("--rate", type=float, default=10_000.0, help="setpoints/s per publisher")
    parser.add_argument("--publishers", type=int, default=2)
    parser.add_argument("--bad-fraction", type=float, default=0.01, help="fraction of NaN setpoints")
    parser.add_argument("--baseline", type=float, default=5.0, help="window before the flood [s]")
    parser.add_argument("--after", type=float, default=3.0, help="window after the flood [s]")
    parser.add_argument("--record", type=Path, default=None, help="record to this folder during the run")
    parser.add_argument("--huge-trajectory", type=int, default=0, metavar="N",
                        help="afterwards publish one N-point trajectory and measure the stall")
    parser.add_argument("--executor", choices=("single", "events"), default="single",
                        help="the node's rclpy executor (its --executor option)")
    parser.add_argument("--publisher-nice", type=int, default=0, metavar="N",
                        help="run the publishers at nice N (19: they get only the CPU the node leaves)")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 unless the flood loop rate >= 95 %% and RSS growth <= 10 MB")
    args = parser.parse_args(argv)
    if args.domain is None:
        args.domain = random.Random().randint(1, 200)
    if args.publisher:
        return publisher_main(args)
    r = run_flood(args.domain, seconds=args.seconds, rate=args.rate, publishers=args.publishers,
                  baseline=args.baseline, after=args.after, bad_fraction=args.bad_fraction,
                  record_dir=args.record, huge_trajectory=args.huge_trajectory, executor=args.executor,
                  publisher_nice=args.publisher_nice)
    print_report(r, args)
    if args.json:
        args.json.write_text(json.dumps(r.as_dict(), indent=2))
    if args.check:
        ok = r.flood.get("loop_rate_pct", 0) >= 95.0 and (r.rss_growth_flood_mb or 0) <= 10.0 and r.exit_code == 0
        return 0 if ok else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
