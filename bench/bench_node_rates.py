"""Wall-clock rates of the `sim` node in real time, in-process (node and subscriber in one process).

The node runs at ``sim.realtime_factor`` 1 with the high-rate streams at ``--rate`` Hz; a
subscriber in the same process counts ``/tip/deflection`` and ``/stability/margins`` over a window
of ``--seconds`` of wall time after 1 s of warm-up. Reported: messages received per wall second
against the configured rates, and the real-time factor seen by the subscriber (simulation time
spanned by the stamps over the wall time spanned by their arrivals). The functional counterpart
(rates on the simulation clock, no timing) is test/ros/test_node.py::test_rates_on_the_simulation_clock.

    .venv/bin/python bench/bench_node_rates.py [--rate 200] [--seconds 10] [--json out.json] [--check]

``--check`` exits 1 unless: tip deflections received in the window within [99 %, 101 %] of
window × rate (± 2 messages), margins at >= 99 % of 10 Hz, and the real-time factor 1.000 ± 0.002
(the node's real-time targets, BENCHMARKS.md). Needs a machine that is not oversubscribed.
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

from ftrm_ros.testing import reserve_domain_id

MARGINS_HZ = 10.0


def measure(rate: float, seconds: float, domain: int) -> dict:
    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    from ftrm_ros.ros.node import SimNode

    context = Context()
    rclpy.init(context=context, domain_id=domain)
    executor = SingleThreadedExecutor(context=context)
    probe = rclpy.create_node("rates_probe", context=context)
    tip, margins = [], []  # (arrival [s, monotonic], stamp [s]) / arrival
    probe.create_subscription(Vector3Stamped, "/tip/deflection",
                              lambda m: tip.append((time.monotonic(), m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)),
                              QoSProfile(depth=1000))
    probe.create_subscription(Float64MultiArray, "/stability/margins", lambda m: margins.append(time.monotonic()),
                              QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                         reliability=ReliabilityPolicy.RELIABLE))
    sim = SimNode(context=context, parameter_overrides=[Parameter("sim.realtime_factor", value=1.0),
                                                        Parameter("sim.publish_rate", value=float(rate))])
    executor.add_node(probe)
    executor.add_node(sim)
    stop = threading.Event()

    def spin():
        while not stop.is_set() and context.ok():
            executor.spin_once(timeout_sec=0.05)
    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        deadline = time.monotonic() + 30
        while not tip:
            if time.monotonic() > deadline:
                raise RuntimeError("no tip deflection within 30 s")
            time.sleep(0.05)
        time.sleep(1.0)  # warm-up
        start = time.monotonic()
        time.sleep(seconds)
        end = time.monotonic()
    finally:
        stop.set()
        spinner.join(timeout=5)
        sim.destroy_node()
        probe.destroy_node()
        executor.shutdown()
        context.try_shutdown()
    window = [(a, s) for a, s in tip if start <= a < end]
    wall = end - start
    expected = wall * rate
    in_margins = sum(1 for a in margins if start <= a < end)
    (a0, s0), (a1, s1) = window[0], window[-1]
    return {"config": f"in-process, streams at {rate:g} Hz, realtime_factor 1", "window_s": round(wall, 3),
            "tip_received": len(window), "tip_expected": round(expected, 1),
            "tip_received_pct": round(100.0 * len(window) / expected, 2),
            "margins_per_s": round(in_margins / wall, 3),
            "realtime_factor": round((s1 - s0) / (a1 - a0), 5),
            "step_overruns": sim.overruns, "lost_real_time_s": round(sim.lost_real_time_s, 3)}


def failures(result: dict) -> list[str]:
    out = []
    expected, received = result["tip_expected"], result["tip_received"]
    if not 0.99 * expected - 2 <= received <= 1.01 * expected + 2:
        out.append(f"tip deflections {received} outside [99 %, 101 %] of {expected}")
    if result["margins_per_s"] < 0.99 * MARGINS_HZ:
        out.append(f"margins at {result['margins_per_s']} Hz < 99 % of {MARGINS_HZ:g} Hz")
    if abs(result["realtime_factor"] - 1.0) > 0.002:
        out.append(f"real-time factor {result['realtime_factor']} outside 1.000 +- 0.002")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=200.0, help="sim.publish_rate [Hz]")
    parser.add_argument("--seconds", type=float, default=10.0, help="measuring window [s of wall time]")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--check", action="store_true", help="exit 1 when a target is missed")
    args = parser.parse_args(argv)
    domain = reserve_domain_id()
    result = measure(args.rate, args.seconds, domain)
    print(json.dumps(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    missed = failures(result)
    for text in missed:
        print(f"target missed: {text}", file=sys.stderr)
    return 1 if args.check and missed else 0


if __name__ == "__main__":
    sys.exit(main())
