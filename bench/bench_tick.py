"""Where a real-time tick of the `sim` node goes: the node in this process, its methods wrapped with
``time.perf_counter`` accumulators, and (``--sleep-loop``) what a bare 1 kHz sleep loop costs and
how late it wakes on this machine, with and without the timer slack the physics thread sets, and
(``--advance``) what one ``Engine.advance`` of N steps and one engine copy cost (the pieces of a
real-time block computed ahead), medians of 50 after a warm-up.

    AMENT_PREFIX_PATH=.venv .venv/bin/python bench/bench_tick.py [--seconds 8] [-p name:=value ...]
        [--params-file config/gantry.yaml]
    .venv/bin/python bench/bench_tick.py --sleep-loop
    .venv/bin/python bench/bench_tick.py --advance [--params-file config/gantry.yaml]

The wrappers add ~1 µs a call, so the per-call figures are upper bounds; the table is sorted by
share of wall time. A tick that returns no sleep ended after the next tick was due: their count is
printed (a real-time tick should end well before the next). ``process CPU`` is this process's (node, executor, DDS threads) over the window.
"""
from __future__ import annotations

import argparse
import collections
import ctypes
import ctypes.util
import os
import sys
import threading
import time

PR_SET_TIMERSLACK = 29


def sleep_loop(seconds: float, slack_ns: int | None) -> str:
    """A 1 kHz loop of ``Event.wait`` to absolute deadlines (as ``realtime.wait_until``) in a new
    thread; its CPU share and how late it woke (p50, p99)."""
    out = {}

    def run():
        if slack_ns is not None:
            libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
            libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(slack_ns), 0, 0, 0)
        stop, late = threading.Event(), []
        t0, c0 = time.monotonic(), time.thread_time()
        deadline = t0
        while deadline - t0 < seconds:
            deadline += 0.001
            rest = deadline - time.monotonic()
            if rest > 0:
                stop.wait(rest)
            late.append(time.monotonic() - deadline)
        late.sort()
        out.update(cpu=(time.thread_time() - c0) / (time.monotonic() - t0), p50=late[len(late) // 2],
                   p99=late[int(len(late) * 0.99)])

    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    label = "default slack (50 us)" if slack_ns is None else f"slack {slack_ns} ns"
    return (f"{label:22s} CPU {out['cpu'] * 100:5.1f} %  late p50 {out['p50'] * 1e6:5.0f} us  "
            f"p99 {out['p99'] * 1e6:5.0f} us")


def wrap(acc, cnt, cls, name, starts=None) -> None:
    function = getattr(cls, name)
    key = f"{cls.__name__}.{name}"

    def timed(*args, **kwargs):
        start = time.perf_counter()
        entry = [time.monotonic(), args[0]._next_deadline() if starts is not None else None, None]
        if starts is not None:
            starts.append(entry)  # this entry, not starts[-1]: the main thread clears the list after the warm-up
        result = None
        try:
            result = function(*args, **kwargs)
            return result
        finally:
            entry[2] = time.monotonic()
            acc[key] += time.perf_counter() - start
            cnt[key] += 1
            if name == "_tick" and result == 0.0:  # no sleep: it ended after the next tick was due
                cnt["late ticks"] += 1
    setattr(cls, name, timed)


def start_lateness(starts: list) -> str:
    """How late each tick started against the wall time of the publish step it runs first (the
    deadline the tick before slept to): p50/p99/max over the window, and the share of ticks more
    than 0.5 ms late split by what the tick before did: ran over (ended after this deadline) or
    not (a late wake-up, or the thread waited for the CPU or the GIL)."""
    late, after_long, after_short = [], 0, 0
    for (t, deadline, _), (_, _, end) in zip(starts[1:], starts[:-1]):
        if deadline is None or end is None:
            continue
        late.append(max(0.0, t - deadline))
        if t - deadline > 5e-4:
            if end > deadline:
                after_long += 1
            else:
                after_short += 1
    if not late:
        return "tick start lateness: no ticks"
    count = len(late)
    late.sort()
    pick = [late[count // 2], late[min(count - 1, int(count * 0.99))], late[-1]]
    return ("tick start lateness p50 / p99 / max: " + " / ".join(f"{x * 1e6:.0f}" for x in pick) + " us; "
            f"> 0.5 ms late: {after_long / count * 100:.2f} % after a tick that ran over, "
            f"{after_short / count * 100:.2f} % after one that did not")


def advance_costs(params: list[str], params_files: list[str]) -> None:
    """Median wall time of ``Engine.advance(N)`` for a few N and of ``copy_engine``, on the
    configuration the node would take from ``params_files`` and ``-p`` (no ROS)."""
    import yaml

    from ftrm_ros.sim.engine import Engine
    from ftrm_ros.sim.lookahead import copy_engine
    config = {}
    for path in params_files:
        with open(path) as f:
            for section in yaml.safe_load(f).values():
                config.update(flat(section.get("ros__parameters", {})))
    for item in params:
        name, _, value = item.partition(":=")
        config[name] = yaml.safe_load(value)
    engine = Engine(config)

    def median_us(call, repeats=50) -> float:
        call()
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            call()
            times.append(time.perf_counter() - start)
        return sorted(times)[repeats // 2] * 1e6
    for steps in (1, 2, 10, 100, 250, 1000):
        print(f"Engine.advance({steps:4d}) {median_us(lambda: engine.advance(steps)):8.0f} us")
    print(f"copy_engine        {median_us(lambda: copy_engine(engine)):8.0f} us")


def flat(section: dict, prefix: str = "") -> dict:
    """A ROS parameters file's nested names as dotted ones."""
    out = {}
    for key, value in section.items():
        if isinstance(value, dict):
            out.update(flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def node_ticks(seconds: float, params: list[str], params_files: list[str] = ()) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from ftrm_ros.ros import ahead, emit
    from ftrm_ros.ros import node as node_module
    from ftrm_ros.sim import engine, lookahead
    sys.setswitchinterval(2e-4)  # as ftrm_ros.tools.sim
    acc, cnt = collections.defaultdict(float), collections.Counter()
    starts = []

    def next_deadline(node):  # the wall time of the next publish step, as _tick computes its wake-up
        rtf = node.engine.config["sim.realtime_factor"]
        if rtf <= 0 or node.paused:
            return None
        every = node._publish_every()
        step = (node.step_index // every + 1) * every
        return node._anchor_wall + (step - node._anchor_step) * node.engine.dt / rtf
    node_module.SimNode._next_deadline = next_deadline
    wrap(acc, cnt, node_module.SimNode, "_tick", starts)
    for cls, names in ((node_module.SimNode, ["_run_block", "_apply_boundary", "_choose_publishing"]),
                       (ahead.AheadSinks, ["_serve_ahead", "_prepare_ahead", "_serve_rows", "_block_payload", "_block_rare",
                                           "_record_block", "_settle"]),
                       (emit.FrameSinks, ["_emit", "_stream_rows", "_send", "_hand_out_rare"]),
                       (engine.Engine, ["advance"]),
                       (lookahead.Lookahead, ["prepare_copy", "prepare_advance", "start"])):
        for name in names:
            wrap(acc, cnt, cls, name)
    args = (["sim", "--ros-args"] + [x for f in params_files for x in ("--params-file", f)]
            + ["-p", "sim.duration:=0.0"] + [x for p in params for x in ("-p", p)])
    rclpy.init(args=args)
    node = node_module.SimNode()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        start = time.monotonic()
        while time.monotonic() - start < 2.0:  # warm-up
            executor.spin_once(timeout_sec=0.1)
        acc.clear()
        cnt.clear()
        starts.clear()
        cpu0, start = time.process_time(), time.monotonic()
        while time.monotonic() - start < seconds:
            executor.spin_once(timeout_sec=0.1)
        wall, cpu = time.monotonic() - start, time.process_time() - cpu0
    finally:
        node.close()
        node.destroy_node()
        rclpy.shutdown()
    print(f"wall {wall:.1f} s, process CPU {cpu / wall * 100:.1f} %, {cnt['SimNode._tick'] / wall:.0f} ticks/s, "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"ticks that ended after the next tick was due: {cnt['late ticks']} of {cnt['SimNode._tick']}")
    print(start_lateness(starts))
    for key, total in sorted(acc.items(), key=lambda kv: -kv[1]):
        print(f"{key:32s} {total / wall * 100:6.2f} % of wall  {total / max(cnt[key], 1) * 1e6:8.1f} us/call  "
              f"{cnt[key] / wall:7.0f} calls/s")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("-p", dest="params", action="append", default=[], help="name:=value for the node")
    parser.add_argument("--params-file", action="append", default=[], help="a ROS parameters file for the node")
    parser.add_argument("--sleep-loop", action="store_true", help="measure a bare 1 kHz sleep loop instead")
    parser.add_argument("--advance", action="store_true", help="time Engine.advance(N) and the engine copy instead")
    args = parser.parse_args(argv)
    if args.sleep_loop:
        for slack in (None, 1, None, 1):
            print(sleep_loop(min(args.seconds, 5.0), slack))
        return 0
    if args.advance:
        advance_costs(args.params, args.params_file)
        return 0
    node_ticks(args.seconds, args.params, args.params_file)
    return 0


if __name__ == "__main__":
    sys.exit(main())
