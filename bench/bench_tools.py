"""Wall-clock targets of the command-line tools (replay, figures), measured on this machine.

The tests check what these tools do (test/system/test_replay.py: bytes, order, stamps and the generated
/clock; test/system/test_figures.py: the numbers in the figures); how fast and how punctually they do it
is measured here, because wall-clock figures depend on the machine and its load:

- replay pacing, rate 1: a real 1 s recording of the default scenario (100 Hz streams) replayed
  at rate 1; the arrival times of /tip/deflection at a raw subscriber of this process against
  the recorded log times, up to a constant latency: the median absolute deviation (target
  <= ``TYPICAL_S``, 20 ms) and the largest (target <= ``WORST_S``, 100 ms);
- replay pacing, rate 2: a small recording with uneven gaps (10 to 300 ms) replayed at rate 2:
  each message on its log_time / 2 (median deviation <= ``TYPICAL_RATE2_S``, 15 ms; largest <=
  ``WORST_S``), and the first-to-last span within 20 % of the recorded span / 2 (so not rate 1);
- replay SIGTERM: the replay is in a 60 s start delay; seconds from SIGTERM to its exit
  (target < ``SIGTERM_EXIT_S``, 5 s);
- figures: all figures in a fresh interpreter: the run time of the paper's Figs. 3–7 that
  ``figures --timing`` reports (target < ``FIGURE_BUDGET_S``, 60 s, issue 5), that of the axial
  Ince–Strutt chart, Fig. 8 (target < ``FIG8_BUDGET_S``, 30 s, issue 12), and the wall time
  including interpreter start and imports (target < both budgets + 15 s).

``--check`` exits with status 1 when a target is missed. Each ROS measurement runs in a domain
reserved like the tests' (lock files in ``$TMPDIR/ftrm_ros-domains``, ids 1..101).

Run: ``AMENT_PREFIX_PATH=.venv .venv/bin/python bench/bench_tools.py [--check] [--skip-figures]``.
"""
from __future__ import annotations

import argparse
import importlib
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ftrm_ros.testing import GraphNode, LineReader, executable, reserve_domain_id
from ftrm_ros.testing import child_env as env_for

TYPICAL_S = 0.020
TYPICAL_RATE2_S = 0.015
WORST_S = 0.100
SPAN_TOLERANCE = 0.2
SIGTERM_EXIT_S = 5.0
FIGURE_BUDGET_S = 60.0
FIG8_BUDGET_S = 30.0
FIGURE_STARTUP_S = 15.0
SYNTH_TIP_MS = [0, 100, 150, 400, 410, 420, 700, 1000]  # uneven gaps: 100, 50, 250, 10, 10, 280, 300 ms

_DOMAIN_held = []


def msg_class(type_name: str):
    pkg, ns, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


class Probe(GraphNode):
    """A ``GraphNode`` whose raw subscriptions keep (monotonic time, bytes)."""

    def __init__(self, domain_id: int):
        self.got: dict[str, list] = {}
        super().__init__(domain_id, "bench_tools_probe")

    def subscribe(self, topic: str, type_name: str, transient_local: bool = False):
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        self.got[topic] = []
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE)

        def on(data, topic=topic):
            self.got[topic].append((time.monotonic(), bytes(data)))
            self.event.set()
        self.node.create_subscription(msg_class(type_name), topic, on, qos, raw=True)


def write_synthetic(path: Path) -> Path:
    """Tip deflection at the uneven SYNTH_TIP_MS log times (as test/system/test_replay.py writes it)."""
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.qos import QoSProfile

    from ftrm_ros.bag.writer import McapRecorder
    with McapRecorder(path) as rec:
        rec.add_topic("/tip/deflection", Vector3Stamped, QoSProfile(depth=10))
        for k, ms in enumerate(SYNTH_TIP_MS):
            msg = Vector3Stamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ms * 1_000_000, 1_000_000_000)
            msg.vector.y = 1e-3 * k
            rec.write("/tip/deflection", msg, max(ms * 1_000_000, 1))
    return path


def record_default_run(path: Path) -> Path:
    """1 s of the default scenario at 100 Hz, run at 0.4 x real time (several chunks)."""
    proc = subprocess.run([str(executable("sim")), "--ros-args", "-p", "sim.duration:=1.0", "-p",
                           "sim.realtime_factor:=0.4", "-p", "sim.publish_rate:=100.0", "-p", f"record.path:={path}"],
                          env=env_for(reserve_domain_id()), capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        raise RuntimeError(f"sim failed: {proc.stderr}")
    return path


def tip_log_times(path: Path) -> np.ndarray:
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        return np.array([m.log_time for _s, c, m in make_reader(f).iter_messages(log_time_order=False)
                         if c.topic == "/tip/deflection"], dtype=float)


def replay_arrivals(path: Path, *args) -> np.ndarray:
    """Replay /tip/deflection from ``path`` with ``args``; arrival times [s] at a raw subscriber."""
    domain = reserve_domain_id()
    probe = Probe(domain)
    try:
        proc = subprocess.Popen([str(executable("replay")), str(path), "--topics", "/tip/deflection",
                                 "--wait-for-subscribers", *map(str, args)], env=env_for(domain),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            probe.wait_for(lambda: proc.poll() is not None or probe.node.count_publishers("/tip/deflection") > 0,
                           60, "the replay's publisher")
            probe.subscribe("/tip/deflection", "geometry_msgs/msg/Vector3Stamped")
            _out, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        if proc.returncode != 0:
            raise RuntimeError(f"replay failed: {err}")
        expected = len(tip_log_times(path))
        probe.wait_for(lambda: len(probe.got["/tip/deflection"]) >= expected, 60, "every replayed message")
        return np.array([a for a, _ in probe.got["/tip/deflection"]])
    finally:
        probe.close()


def schedule_deviation(arrivals: np.ndarray, expected_s: np.ndarray) -> dict:
    """Deviation of the arrivals from the expected schedule up to a constant latency."""
    deviation = (arrivals - arrivals[0]) - (expected_s - expected_s[0])
    deviation -= np.median(deviation)
    return {"typical_s": float(np.median(np.abs(deviation))), "worst_s": float(np.abs(deviation).max()),
            "span_s": float(arrivals[-1] - arrivals[0]), "expected_span_s": float(expected_s[-1] - expected_s[0])}


def sigterm_exit_seconds(path: Path) -> float:
    """Seconds from SIGTERM to the exit of a replay waiting in a 60 s start delay."""
    proc = subprocess.Popen([str(executable("replay")), str(path), "--delay", "60"], env=env_for(reserve_domain_id()),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        stdout = LineReader(proc.stdout, "replay stdout")
        stderr = LineReader(proc.stderr, "replay stderr")
        stderr.wait_for(lambda line: line.startswith("replay: replaying "), timeout=60, what="'replaying ...'")
        started = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        elapsed = time.monotonic() - started
        stdout.wait_closed()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if proc.returncode != 0 or not any("(interrupted)" in line for line in stdout.lines):
        raise RuntimeError(f"replay did not stop cleanly: {proc.returncode}, {stdout.lines}, {stderr.lines}")
    return elapsed


def figures_times(folder: Path) -> tuple[float, float, float]:
    """(run time of Figs. 3-7 and of Fig. 8 that `figures --timing` reports, wall time of the
    whole process) of `figures` [s]."""
    script = ("import sys; from ftrm_ros.paper.figures import main; "
              "sys.exit(main(['--out', sys.argv[1], '--quiet', '--timing', sys.argv[1] + '/timing.json']))")
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", script, str(folder)], capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        raise RuntimeError(f"figures failed: {done.stderr}")
    timing = json.loads((folder / "timing.json").read_text())
    fig8 = timing["seconds_per_figure"].get("fig8", 0.0)
    return timing["run_time_seconds"] - fig8, fig8, wall


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit with status 1 when a target is missed")
    parser.add_argument("--skip-figures", action="store_true", help="leave out the figures run (about a minute)")
    args = parser.parse_args(argv)

    checks = []
    with tempfile.TemporaryDirectory(prefix="bench_tools_") as tmp:
        folder = Path(tmp)
        real = record_default_run(folder / "run.mcap")
        rate1 = schedule_deviation(replay_arrivals(real, "--delay", 0.2), tip_log_times(real) * 1e-9)
        checks.append((f"replay rate 1, real recording ({len(tip_log_times(real))} messages): median deviation "
                       f"{rate1['typical_s'] * 1e3:.2f} ms (target <= {TYPICAL_S * 1e3:.0f} ms)",
                       rate1["typical_s"] <= TYPICAL_S))
        checks.append((f"replay rate 1: largest deviation {rate1['worst_s'] * 1e3:.2f} ms "
                       f"(target <= {WORST_S * 1e3:.0f} ms)", rate1["worst_s"] <= WORST_S))
        synthetic = write_synthetic(folder / "synthetic.mcap")
        rate = 2.0
        rate2 = schedule_deviation(replay_arrivals(synthetic, "--rate", rate, "--delay", 0.2),
                                   np.array(SYNTH_TIP_MS) * 1e-3 / rate)
        checks.append((f"replay rate 2, uneven gaps: median deviation {rate2['typical_s'] * 1e3:.2f} ms "
                       f"(target <= {TYPICAL_RATE2_S * 1e3:.0f} ms)", rate2["typical_s"] <= TYPICAL_RATE2_S))
        checks.append((f"replay rate 2: largest deviation {rate2['worst_s'] * 1e3:.2f} ms "
                       f"(target <= {WORST_S * 1e3:.0f} ms)", rate2["worst_s"] <= WORST_S))
        low, high = (1 - SPAN_TOLERANCE) * rate2["expected_span_s"], (1 + SPAN_TOLERANCE) * rate2["expected_span_s"]
        checks.append((f"replay rate 2: span {rate2['span_s']:.3f} s (target {low:.3f}..{high:.3f} s)",
                       low < rate2["span_s"] < high))
        exit_s = sigterm_exit_seconds(synthetic)
        checks.append((f"replay SIGTERM in a 60 s start delay: exit {exit_s:.3f} s after the signal "
                       f"(target < {SIGTERM_EXIT_S:g} s)", exit_s < SIGTERM_EXIT_S))
        if not args.skip_figures:
            (folder / "figures").mkdir()
            run_time, fig8, wall = figures_times(folder / "figures")
            budget = FIGURE_BUDGET_S + FIG8_BUDGET_S + FIGURE_STARTUP_S
            checks.append((f"figures: Figs. 3-7 run time {run_time:.1f} s (--timing; target < {FIGURE_BUDGET_S:g} s)",
                           run_time < FIGURE_BUDGET_S))
            checks.append((f"figures: Fig. 8 run time {fig8:.1f} s (target < {FIG8_BUDGET_S:g} s)", fig8 < FIG8_BUDGET_S))
            checks.append((f"figures: wall time {wall:.1f} s with interpreter start and imports (target < {budget:g} s)",
                           wall < budget))
    print("Targets:")
    for text, ok in checks:
        print(f"  [{'ok' if ok else 'MISSED'}] {text}")
    return 1 if args.check and not all(ok for _text, ok in checks) else 0


if __name__ == "__main__":
    sys.exit(main())
