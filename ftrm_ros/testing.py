"""Test utilities shipped with the package: the `sim` executable as a subprocess, seen from outside.

Used by the tests (``test/system/test_reliability.py``, ``test/ros/test_fuzz_inputs.py``) and by the bench
scripts (``bench/flood.py``, ``bench/soak.py``, ``bench/bench_faults.py``); nothing here asserts
or measures a target, the callers do. Importing this module imports no ROS package: rclpy, the
message types, ``ament_index_python`` and ``mcap`` are imported inside the functions that need them.

- processes: :func:`sim_executable`, :func:`child_env` (a private domain id, localhost discovery),
  :func:`spawn` (a child in its own process group) and :func:`kill_group`; :class:`LineReader`
  reads a child's output lines on a thread so that waiting for a line has a deadline;
  :func:`reserve_domain_id` takes a domain id no other process on this machine holds (the same
  lock files as the tests' ``conftest.next_domain_id``);
- ``/proc`` figures of a process: :func:`cpu_s`, :func:`runqueue_wait_s`, :func:`rss_mb`,
  :class:`RssSampler`;
- :class:`Probe`: an rclpy context of its own that keeps every ``/tip/deflection`` (when the node
  published it, its stamp, when it arrived) and every ``/diagnostics`` simulator status;
  :func:`window_stats`, the loop rate and arrival statistics of a wall-clock window;
  :func:`subscription_matched`, a predicate to wait on before relying on a node's messages;
- :func:`trajectory_cdr`: the CDR bytes of an N-point JointTrajectory, built without rclpy;
  :func:`special_floats` and :func:`hostile_messages`: adversarial numbers and input messages;
- :func:`subscriber_main`: a child that subscribes to the node's streams (``python -m
  ftrm_ros.testing subscriber DOMAIN``; a test SIGKILLs it);
- :func:`stream_messages`: what a streaming reader gets from a possibly truncated MCAP file;
- :func:`run_flood`: the setpoint flood of ``bench/flood.py`` (publisher processes are this
  module run as ``python -m ftrm_ros.testing flood-publisher``).

Discovery: a :class:`Probe` uses the process's environment; callers set
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (the tests' conftest and the bench scripts do), and
children started with :func:`child_env` get it.
"""
from __future__ import annotations

import argparse
import fcntl
import io
import json
import math
import os
import random
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

#: The sim node's default step and publish rate, which :func:`window_stats` measures against.
NOMINAL_RATE_HZ = 1000.0
DT_S = 0.001
#: Domain ids 1..MAX_DOMAIN_ID: above ~101 the DDS ports of a domain can fall in the kernel's
#: ephemeral port range.
MAX_DOMAIN_ID = 101
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / "ftrm_ros-domains"


# ---------------------------------------------------------------------------------------------
# processes
# ---------------------------------------------------------------------------------------------

#: Ids one process holds at most: the oldest is released when a new one is taken. Tests run one
#: after the other, so an id comes back only after 15 newer ones (the participants of the test
#: that used it are long gone), and up to six test runs or bench scripts can share the machine.
MAX_HELD_DOMAINS = 16
_held_domains: dict[int, object] = {}  # id -> open, locked file, oldest first
_domain_mutex = threading.Lock()


def reserve_domain_id() -> int:
    """A ROS domain id in 1..``MAX_DOMAIN_ID`` that no other live process on this machine holds,
    reserved by an exclusive lock on ``DOMAIN_LOCK_DIR/<id>.lock`` until this process has taken
    ``MAX_HELD_DOMAINS`` newer ones (or exits); the tests' ``conftest.next_domain_id``."""
    DOMAIN_LOCK_DIR.mkdir(exist_ok=True)
    with _domain_mutex:
        while len(_held_domains) >= MAX_HELD_DOMAINS:
            oldest = next(iter(_held_domains))
            _held_domains.pop(oldest).close()  # closing the file releases its lock
        start = random.Random().randrange(MAX_DOMAIN_ID)
        for k in range(MAX_DOMAIN_ID):
            domain = 1 + (start + k) % MAX_DOMAIN_ID
            if domain in _held_domains:
                continue
            handle = open(DOMAIN_LOCK_DIR / f"{domain}.lock", "a")  # noqa: SIM115 - held open
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.close()
                continue
            _held_domains[domain] = handle
            return domain
    raise RuntimeError(f"all ROS domain ids 1..{MAX_DOMAIN_ID} are held by running tests or benches "
                       f"(lock files in {DOMAIN_LOCK_DIR})")


def executable(name: str) -> Path:
    """An installed executable of the package, found as ``ros2 run ftrm_ros NAME`` finds it:
    ``get_package_prefix("ftrm_ros")/lib/ftrm_ros/NAME``."""
    from ament_index_python.packages import get_package_prefix
    return Path(get_package_prefix("ftrm_ros")) / "lib" / "ftrm_ros" / name


def sim_executable() -> Path:
    """The installed ``sim`` executable."""
    return executable("sim")


def sim_command(*params: str, executor: str = "single") -> list:
    """The ``sim`` command line with ``-p`` for each ``name:=value`` in ``params``."""
    cmd = [sim_executable(), "--executor", executor, "--ros-args"]
    for p in params:
        cmd += ["-p", p]
    return cmd


def child_env(domain_id: int | None = None) -> dict:
    """This process's environment with ``ROS_DOMAIN_ID`` = ``domain_id`` (a newly reserved one when
    None) and localhost discovery."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(reserve_domain_id() if domain_id is None else domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def spawn(cmd: list, env: dict, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **kwargs) -> subprocess.Popen:
    """A child in its own session (process group), so that ``kill_group`` ends it and its children."""
    return subprocess.Popen([str(c) for c in cmd], env=env, stdout=stdout, stderr=stderr,
                            start_new_session=True, **kwargs)


def kill_group(proc: subprocess.Popen, sig=signal.SIGKILL, wait: float = 10.0) -> None:
    """Signal the child's process group (never anything else) and reap it; SIGKILL if it does not
    end within ``wait`` s."""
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


class LineReader:
    """Collects the lines of a text stream (a child's ``stdout=PIPE``) on a daemon thread, so that
    no caller ever blocks on ``readline()``.

    ``wait_for(predicate, timeout, what)`` returns the first line (in the order read, newline
    stripped) for which the predicate holds, searching every line read so far and then new ones
    until the deadline; it raises ``AssertionError`` listing the lines seen at the deadline or when
    the stream ends without such a line. ``wait_closed`` waits for the end of the stream.
    """

    def __init__(self, stream, name: str = "stream"):
        self.name = name
        self._stream = stream
        self._lines: list[str] = []
        self._closed = False
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._read, name=f"reader-{name}", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for line in iter(self._stream.readline, ""):
                with self._cond:
                    self._lines.append(line.rstrip("\n"))
                    self._cond.notify_all()
        except (OSError, ValueError):  # the pipe was closed under us
            pass
        finally:
            with self._cond:
                self._closed = True
                self._cond.notify_all()

    @property
    def lines(self) -> list[str]:
        with self._cond:
            return list(self._lines)

    @property
    def closed(self) -> bool:
        """True once the stream ended (the process closed it or exited)."""
        with self._cond:
            return self._closed

    def wait_for(self, predicate, timeout: float = 30.0, what: str = "the expected line") -> str:
        def found() -> str | None:
            return next((line for line in self._lines if predicate(line)), None)

        with self._cond:
            self._cond.wait_for(lambda: self._closed or found() is not None, timeout)
            line = found()
            if line is not None:
                return line
            why = "the stream ended" if self._closed else f"timed out after {timeout} s"
            raise AssertionError(f"{why} waiting for {what} on {self.name}; lines: {self._lines[-20:]!r}")

    def wait_for_json(self, key: str, timeout: float) -> dict:
        """The first line that is a JSON object holding ``key``, decoded."""
        def has_key(line):
            try:
                return key in json.loads(line)
            except (ValueError, TypeError):
                return False
        return json.loads(self.wait_for(has_key, timeout, f"a JSON line with {key!r}"))

    def wait_closed(self, timeout: float = 30.0) -> list[str]:
        """Wait until the stream ends; return all its lines."""
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise AssertionError(f"{self.name} still open after {timeout} s; lines: {self.lines[-20:]!r}")
        return self.lines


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
    """The node under test exited while something waited for it."""


class GraphNode:
    """An rclpy context of its own in ``domain_id``, one node in it and an executor thread that
    spins it; ``event`` is set by callbacks (``wait_for`` wakes on it). The base of the probes
    that tests and bench scripts put beside a node under test."""

    def __init__(self, domain_id: int, name: str):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.event = threading.Event()
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutdown races end the loop
                return

    def wait_for(self, predicate, timeout: float, what: str, alive=None):
        """Wait until ``predicate()``, woken by each message; ``NodeDied`` when ``alive()`` turns
        false, ``TimeoutError`` (naming ``what``) at the deadline."""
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


class Probe(GraphNode):
    """A ``GraphNode`` that keeps every ``/tip/deflection`` (when the node published it, its stamp,
    when it arrived) and every ``/diagnostics`` simulator status. ``node`` may be used to create
    more publishers, clients and subscriptions (their callbacks run on the probe's executor thread)."""

    def __init__(self, domain_id: int, name: str = "flood_probe"):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.arrivals: list[tuple[float, int, float]] = []  # (published, stamp [ns], received), monotonic s
        self._wall_minus_monotonic = time.time() - time.monotonic()
        self.diagnostics: list[tuple[float, dict]] = []
        super().__init__(domain_id, name)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(Vector3Stamped, "/tip/deflection", self._on_tip, qos)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)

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

    def last_diagnostic(self, key: str, what: str = "") -> str:
        """``key`` of the latest simulator status; a clear error when none came yet."""
        if not self.diagnostics:
            raise AssertionError(f"no /diagnostics from the node yet{' (' + what + ')' if what else ''}")
        return self.diagnostics[-1][1][key]


def subscription_matched(node, subscription, publisher_node: str) -> bool:
    """True once ``node``'s graph shows a publisher of ``subscription``'s topic from the node named
    ``publisher_node`` and the subscription is matched with every publisher the graph shows (a
    predicate to wait on before relying on that node's messages, e.g. on ``/rosout``)."""
    publishers = node.get_publishers_info_by_topic(subscription.topic_name)
    return (any(p.node_name == publisher_node for p in publishers)
            and subscription.get_publisher_count() >= len(publishers))


def window_stats(probe: Probe, rss: RssSampler | None, t0: float, t1: float) -> dict:
    """Loop rate, arrival statistics, diagnostics and RSS over the wall window [t0, t1].

    The arrival figures (``loop_rate_pct`` and the others computed from ``/tip/deflection``) are
    present only when at least two messages were published in the window; ``received`` says how
    many were.
    """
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
# messages and files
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


def stream_messages(path: Path):
    """Every message a streaming (non-seeking) reader gets from a possibly truncated MCAP file:
    ``([(topic, log_time, sequence)], ending)``, ending "complete" or the exception at the tail."""
    from mcap.reader import make_reader

    class NonSeekable(io.RawIOBase):
        def __init__(self, f):
            self._f = f

        def readable(self):
            return True

        def readinto(self, b):
            return self._f.readinto(b)

    out = []
    with open(path, "rb") as f, io.BufferedReader(NonSeekable(f)) as stream:
        reader = make_reader(stream)
        try:
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                out.append((channel.topic, message.log_time, message.sequence))
        except Exception as exc:  # noqa: BLE001 - the tail of a file that was never closed
            return out, exc
    return out, "complete"


def special_floats() -> list[float]:
    """Adversarial numbers for input fields: NaN, ±inf, ±0, subnormals, the smallest normal,
    ±1e300, ±max float, the engine's limits and the next float past them, and a few plain values."""
    from ftrm_ros.sim.reference import MAX_ACCELERATION, MAX_POSITION, MAX_VELOCITY
    return [math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308,
            1e-300, 1e300, -1e300, 1.7976931348623157e308, -1.7976931348623157e308,
            MAX_POSITION, -MAX_POSITION, math.nextafter(MAX_POSITION, math.inf), MAX_VELOCITY,
            math.nextafter(MAX_VELOCITY, math.inf), MAX_ACCELERATION, math.nextafter(MAX_ACCELERATION, math.inf),
            0.05, -0.05, 1.0]


def hostile_messages(rng: random.Random, count: int):
    """``count`` adversarial ``("setpoint", JointTrajectoryPoint)`` and ``("trajectory",
    JointTrajectory)`` messages from ``rng``: special numbers, wrong widths and joint names, times
    that stand still or go backwards, empty trajectories. Some are valid; classify each with
    ``engine.reference_from_message``."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    special = special_floats()

    def value():
        return rng.choice(special) if rng.random() < 0.6 else rng.uniform(-0.2, 0.2)

    def values(n=None):
        return [value() for _ in range(rng.choice([0, 1, 1, 1, 2, 5]) if n is None else n)]

    for _ in range(count):
        if rng.random() < 0.5:
            yield "setpoint", JointTrajectoryPoint(positions=values(), velocities=values() if rng.random() < 0.3 else [],
                                                   accelerations=values() if rng.random() < 0.2 else [])
            continue
        names = rng.choice([["stage"], [], ["x"], ["x", "stage"], ["stage", "stage"], [""]])
        width = max(len(names), 1)
        t, points = 0, []
        for _ in range(rng.choice([0, 1, 2, 5, 20])):
            step = rng.choice([1_000_000, 250_000_000, 0, -1_000_000_000, 1])  # some go backwards
            t = max(t + step, rng.choice([t + step, 0]))
            width_here = width if rng.random() < 0.9 else width + 1
            points.append(JointTrajectoryPoint(
                positions=[value() if rng.random() < 0.3 else rng.uniform(-0.1, 0.1) for _ in range(width_here)],
                time_from_start=Duration(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)))
        yield "trajectory", JointTrajectory(joint_names=names, points=points)


def subscriber_main(argv=None) -> int:
    """A reliable subscriber to the node's five streams (``python -m ftrm_ros.testing subscriber
    DOMAIN``): prints ``ready`` after its 100th message, then spins until it is killed."""
    import rclpy
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from visualization_msgs.msg import Marker
    argv = sys.argv[2:] if argv is None else argv
    rclpy.init(domain_id=int(argv[0]))
    node = rclpy.create_node("vanishing_subscriber")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    got = [0]

    def on(_msg):
        got[0] += 1
        if got[0] == 100:
            print("ready", flush=True)
    for cls, topic in ((Vector3Stamped, "/tip/deflection"), (PointStamped, "/tip/position"),
                       (JointState, "/joint_states"), (Float64MultiArray, "/modes"), (Marker, "/beam/marker")):
        node.create_subscription(cls, topic, on, qos)
    rclpy.spin(node)
    return 0


# ---------------------------------------------------------------------------------------------
# the setpoint flood
# ---------------------------------------------------------------------------------------------

def flood_publisher_main(argv=None) -> int:
    """One flooding publisher: ``--rate`` setpoints/s for ``--seconds`` s, paced in 1 ms bursts.

    Prints a JSON line ``{"started": t}`` (monotonic) once matched, and ``{"sent": …}`` at the end.
    """
    parser = argparse.ArgumentParser(prog="python -m ftrm_ros.testing flood-publisher")
    parser.add_argument("--domain", type=int, required=True)
    parser.add_argument("--rate", type=float, default=10_000.0)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--bad-fraction", type=float, default=0.01)
    parser.add_argument("--nice", type=int, default=0)
    args = parser.parse_args(argv)
    if args.nice:
        os.nice(args.nice)
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectoryPoint
    rclpy.init(domain_id=args.domain)
    node = rclpy.create_node(f"flood_publisher_{os.getpid()}")
    pub = node.create_publisher(JointTrajectoryPoint, "/stage/setpoint",
                                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + 60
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
        time.sleep(0.001)  # the publisher's pace
    elapsed = time.monotonic() - start
    print(json.dumps({"sent": sent, "bad": bad, "seconds": elapsed, "rate_hz": sent / elapsed,
                      "cpu_pct": 100.0 * time.process_time() / elapsed}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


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


def _flood_sim_command(executor: str, record_dir: Path | None) -> list[str]:
    """The ``sim`` command line of the flood: setpoint profile, no disturbance, 1 kHz physics and
    publishing in real time, recording into ``record_dir`` when given."""
    cmd = [sim_executable(), "--executor", executor, "--ros-args", "-p", "motion.profile:=setpoint",
           "-p", "disturbance.amplitude:=0.0", "-p", "sim.dt:=0.001", "-p", "sim.publish_rate:=1000.0",
           "-p", "sim.realtime_factor:=1.0"]
    if record_dir is not None:
        cmd += ["-p", f"record.path:={Path(record_dir)}/"]
    return cmd


def _caught_up(probe: Probe, t: float, timeout: float, alive=None) -> None:
    """Wait until the probe got a tip deflection the node published after ``t`` (monotonic s):
    each writer's messages arrive in order, so what was published up to ``t`` and will arrive has
    then arrived, however far a loaded machine left the probe's executor behind."""
    probe.wait_for(lambda: bool(probe.arrivals) and probe.arrivals[-1][0] > t, timeout,
                   "a tip deflection published after the window (the probe catching up)", alive)


def _timed_window(probe: Probe, rss: RssSampler, seconds: float, timeout: float = 60.0, alive=None) -> dict:
    """``window_stats`` over a window of fixed wall length ``seconds`` starting now (a
    measurement, not a wait for an event), once the probe has caught up with it."""
    t0 = time.monotonic()
    time.sleep(seconds)  # a measurement window of fixed length, not a wait for an event
    t1 = time.monotonic()
    _caught_up(probe, t1, timeout, alive)
    return window_stats(probe, rss, t0, t1)


def _publisher_flood(result: FloodResult, probe: Probe, rss: RssSampler, pubs: list[subprocess.Popen],
                     env: dict, domain_id: int, publishers: int, rate: float, seconds: float,
                     bad_fraction: float, publisher_nice: int, startup_timeout: float, alive=None) -> None:
    """Run ``publishers`` flood-publisher processes (appended to ``pubs``, which the caller
    ends) and wait for them; fill ``result.publishers``, ``result.flood`` (the window from the
    last start to the first end) and ``result.rss_growth_flood_mb``."""
    pub_cmd = [sys.executable, "-m", "ftrm_ros.testing", "flood-publisher", "--domain", str(domain_id),
               "--rate", str(rate), "--seconds", str(seconds), "--bad-fraction", str(bad_fraction),
               "--nice", str(publisher_nice)]
    pubs.extend([spawn(pub_cmd, env, stdout=subprocess.PIPE, text=True) for _ in range(publishers)])
    readers = [LineReader(p.stdout) for p in pubs]
    starts = [r.wait_for_json("started", startup_timeout)["started"] for r in readers]
    t1 = max(starts)
    reports = [r.wait_for_json("sent", seconds + startup_timeout) for r in readers]
    t2 = min(s + r.get("seconds", seconds) for s, r in zip(starts, reports))
    for p in pubs:
        p.wait(timeout=30)
    result.publishers = reports
    _caught_up(probe, t2, startup_timeout, alive)
    result.flood = window_stats(probe, rss, t1, t2)
    rss_values = rss.between(t1 - 0.5, t2 + 0.5)
    if rss_values:
        result.rss_growth_flood_mb = rss_values[-1] - rss_values[0]


def _flood_outputs(result: FloodResult, out_path: Path, err_path: Path, record_dir: Path | None) -> None:
    """Fill ``result`` with the node's stdout and stderr and the newest recording in
    ``record_dir`` (None when there is none)."""
    result.node_stdout, result.node_stderr = out_path.read_text(), err_path.read_text()
    if record_dir is not None:
        files = sorted(Path(record_dir).glob("*.mcap"))
        result.recording = str(files[-1]) if files else None


def run_flood(domain_id: int, seconds: float = 20.0, rate: float = 10_000.0, publishers: int = 2,
              baseline: float = 5.0, after: float = 3.0, bad_fraction: float = 0.01,
              record_dir: Path | None = None, huge_trajectory: int = 0, work_dir: Path | None = None,
              stop_signal=signal.SIGTERM, executor: str = "single", publisher_nice: int = 0,
              startup_timeout: float = 60.0) -> FloodResult:
    """The setpoint flood against the ``sim`` executable (``motion.profile:=setpoint``, 1 kHz
    physics and publishing in real time): a ``baseline`` window, ``publishers`` processes each
    sending ``rate`` setpoints/s (``bad_fraction`` of them NaN) for ``seconds`` s, an ``after``
    window, optionally one ``huge_trajectory``-point trajectory, then ``stop_signal``.

    The windows are of fixed wall length (they are measurements, not waits). Every process
    started here is ended before returning; ``NodeDied`` (with the end of the node's stderr) if
    the node exits early.
    """
    work = Path(work_dir or tempfile.mkdtemp(prefix="ftrm_flood_"))
    env = child_env(domain_id)
    cmd = _flood_sim_command(executor, record_dir)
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
        probe.wait_for(lambda: len(probe.arrivals) > 100, startup_timeout, "the node's first 100 tip deflections",
                       alive)
        # Warm-up: past the node's start-up catch-up, until its first diagnostics are out.
        probe.wait_for(lambda: len(probe.diagnostics) >= 2, startup_timeout, "two diagnostics", alive)
        result.baseline = _timed_window(probe, rss, baseline, startup_timeout, alive)
        if publishers > 0:
            _publisher_flood(result, probe, rss, pubs, env, domain_id, publishers, rate, seconds,
                             bad_fraction, publisher_nice, startup_timeout, alive)
        result.after = _timed_window(probe, rss, after, startup_timeout, alive)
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
    _flood_outputs(result, out_path, err_path, record_dir)
    return result


def huge_trajectory_phase(probe: Probe, rss: RssSampler, points: int, alive) -> dict:
    """Publish one ``points``-point trajectory and measure the stall it causes."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import JointTrajectory
    data = trajectory_cdr(points)
    pub = probe.node.create_publisher(JointTrajectory, "/stage/trajectory",
                                      QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
    probe.wait_for(lambda: pub.get_subscription_count() > 0, 30, "the node's trajectory subscription", alive)
    rejected_before = int(probe.last_diagnostic("rejected_inputs"))
    lost_before = float(probe.last_diagnostic("lost_real_time [s]"))
    t0 = time.monotonic()
    pub.publish(data)
    published = time.monotonic()
    probe.wait_for(lambda: int(probe.last_diagnostic("rejected_inputs")) > rejected_before,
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


def _main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["flood-publisher"]:
        return flood_publisher_main(argv[1:])
    if argv[:1] == ["subscriber"] and len(argv) == 2:
        return subscriber_main(argv[1:])
    print("usage: python -m ftrm_ros.testing flood-publisher --domain N [--rate HZ] [--seconds S] "
          "[--bad-fraction F] [--nice N]\n       python -m ftrm_ros.testing subscriber DOMAIN", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(_main())
