"""Real-time benchmark of the `sim` node (issue 10): send timing judged on the DDS source
timestamps, with the real-time options of ``ftrm_ros/ros/realtime.py`` A/B'd against the default
and against the node of an older tree, all in one invocation.

The node runs as a subprocess (its own process group, its own reserved ROS domain, localhost
discovery) in real time with the default scenario (``sim.realtime_factor`` 1, 1 kHz
``tip/deflection``); this process is the subscriber in another process. Its callback takes
``(msg, info)``: rclpy hands it the writer's ``info["source_timestamp"]`` (the node's send time,
system clock, ns) beside the message. Over a window of ``--seconds`` s, starting 2 s after the
first message (warm-up), on the messages whose source time falls in the window:

- received: distinct stamps received over those the stamp span implies (1 ms grid), and the
  loss the writer's publication sequence numbers imply (a second method);
- send interval: p50/p99/max of diff(source timestamps);
- lateness: (source time - header stamp) minus its minimum over the window, p99/max: how late
  each send was against the ideal grid the stamps define;
- RTF: (last stamp - first stamp) / (last source time - first source time);
- node CPU: utime+stime of the node process (/proc/PID/stat) over the window, % of one core; its
  run-queue wait (/proc/PID/task/*/schedstat) says how much it waited for a CPU;
- beside: inter-arrival p50/p99/max of this subscriber's callback times and the delivery latency
  (callback time - source time) p50/p99.

Configurations, interleaved per round (A B C D ... for ``--repeats`` rounds), each without and
with recording (``record.path:=<tmp>/``): default; ``sim.spin_before_deadline`` 0.3 ms;
``sim.realtime_priority`` 50; priority 50 + ``sim.lock_memory`` + spin 0.3 ms; and with
``--baseline-src DIR`` the node of that tree in the default configuration (it does not know the
new parameters). Whether SCHED_FIFO and mlockall were granted is read from outside (the policy of
the node's threads, VmLck) and from the node's warnings. Medians over the repeats with their range.

    .venv/bin/python bench/bench_realtime.py [--seconds 20] [--repeats 3] [--quick] [--json FILE]
        [--check] [--baseline-src DIR [--baseline-module ftrm_ros.tools.sim]]

``--check`` prints each target with the default configuration's median and PASS/MISS, and exits 1
when one is missed. A baseline tree: ``git worktree add /tmp/rt_base <commit>``.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from ftrm_ros.testing import (
    GraphNode,
    LineReader,
    NodeDied,
    child_env,
    cpu_s,
    kill_group,
    runqueue_wait_s,
    sim_command,
    spawn,
)

PERIOD_NS = 1_000_000          # 1 kHz tip/deflection (the default sim.publish_rate)
WARM_UP_S = 2.0
STARTUP_TIMEOUT_S = 90.0
SPIN_S = 0.0003
PRIORITY = 50
CONFIGS = {
    "default": {},
    "spin 0.3 ms": {"sim.spin_before_deadline": SPIN_S},
    "FIFO 50": {"sim.realtime_priority": PRIORITY},
    "FIFO 50 + mlockall + spin 0.3 ms": {"sim.realtime_priority": PRIORITY, "sim.lock_memory": True,
                                         "sim.spin_before_deadline": SPIN_S},
}
BASELINE = "baseline (default)"
#: (metric, comparison, limit without recording, limit with recording), on the default's medians.
TARGETS = [
    ("received_pct", ">=", 99.9, 99.9),
    ("send_interval_p99_ms", "<=", 1.25, 1.5),
    ("lateness_p99_ms", "<=", 0.5, 0.5),
    ("rtf_error", "<=", 0.001, 0.001),
    ("cpu_pct", "<=", 35.0, 35.0),
]
TABLE = ["received_pct", "send_interval_p50_ms", "send_interval_p99_ms", "send_interval_max_ms", "lateness_p99_ms",
         "lateness_max_ms", "rtf", "cpu_pct", "runqueue_wait_pct", "arrival_p50_ms", "arrival_p99_ms",
         "arrival_max_ms", "latency_p99_ms"]


class TipLog(GraphNode):
    """Every ``/tip/deflection`` as (source timestamp, header stamp, publication sequence number,
    callback time on the system clock), all ns; ``matched`` set by the subscription's matched event."""

    def __init__(self, domain_id: int):
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.event_handler import SubscriptionEventCallbacks
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.rows: list[tuple[int, int, int, int]] = []
        self.matched = threading.Event()
        super().__init__(domain_id, "bench_realtime")
        events = SubscriptionEventCallbacks(matched=self._on_matched)
        self.node.create_subscription(Vector3Stamped, "/tip/deflection", self._on_tip,
                                      QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
                                      event_callbacks=events)

    def _on_matched(self, status) -> None:
        if status.current_count > 0:
            self.matched.set()
            self.event.set()

    def _on_tip(self, msg, info) -> None:
        self.rows.append((info["source_timestamp"], msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                          info.get("publication_sequence_number", 0), time.time_ns()))
        self.event.set()


#: ``--params-file`` arguments of every node run (``--params-file``, e.g. config/gantry.yaml).
PARAMS_FILES: list[str] = []


def node_command(params: dict, record_dir: Path | None, baseline: tuple[str, str] | None) -> list:
    """The node's command line: the installed `sim`, or ``python -c`` importing ``module``'s main
    from the ``src`` tree of ``baseline = (src, module)``; every ``PARAMS_FILES`` first."""
    cmd = _node_command(params, record_dir, baseline)
    at = cmd.index("--ros-args") + 1
    return cmd[:at] + sum((["--params-file", f] for f in PARAMS_FILES), []) + cmd[at:]


def _node_command(params: dict, record_dir: Path | None, baseline: tuple[str, str] | None) -> list:
    params = dict(params)
    if record_dir is not None:
        params["record.path"] = f"{record_dir}/"  # a folder: the run gets its own file
    pairs = [f"{k}:={str(v).lower() if isinstance(v, bool) else v}" for k, v in params.items()]
    if baseline is None:
        return sim_command(*pairs)
    src, module = baseline
    code = f"import sys; sys.path.insert(0, {src!r}); from {module} import main; sys.exit(main())"
    return [sys.executable, "-c", code, "--ros-args"] + sum((["-p", p] for p in pairs), [])


def thread_policies(pid: int) -> dict:
    """How many of ``pid``'s threads run SCHED_FIFO (and at which priorities), and VmLck [kB]."""
    fifo = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            if os.sched_getscheduler(int(tid)) == os.SCHED_FIFO:
                fifo.append(os.sched_getparam(int(tid)).sched_priority)
        except OSError:
            continue  # a thread that just ended
    locked_kb = 0
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmLck:"):
            locked_kb = int(line.split()[1])
    return {"fifo_threads": len(fifo), "fifo_priorities": sorted(set(fifo)), "locked_kb": locked_kb}


def window_figures(rows: list, w0_ns: int, w1_ns: int, cpu_pct: float) -> dict:
    """The figures of the messages whose source time lies in [w0_ns, w1_ns] (module docstring)."""
    a = np.array([r for r in rows if w0_ns <= r[0] <= w1_ns], dtype=np.int64)
    if len(a) < 100:
        raise NodeDied(f"only {len(a)} messages in the window")
    src, stamp, seq, recv = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    expected = int(round((stamp.max() - stamp.min()) / PERIOD_NS)) + 1
    send = np.diff(src) * 1e-6
    late = (src - stamp) * 1e-6
    late -= late.min()
    arrival = np.diff(recv) * 1e-6
    latency = (recv - src) * 1e-6
    rtf = (stamp[-1] - stamp[0]) / (src[-1] - src[0])
    pct = lambda x, q: float(np.percentile(x, q))
    out = {"received": int(len(np.unique(stamp))), "expected": expected,
           "received_pct": 100.0 * len(np.unique(stamp)) / expected,
           "send_interval_p50_ms": pct(send, 50), "send_interval_p99_ms": pct(send, 99),
           "send_interval_max_ms": float(send.max()), "lateness_p99_ms": pct(late, 99),
           "lateness_max_ms": float(late.max()), "rtf": float(rtf), "rtf_error": abs(float(rtf) - 1.0),
           "cpu_pct": cpu_pct, "arrival_p50_ms": pct(arrival, 50), "arrival_p99_ms": pct(arrival, 99),
           "arrival_max_ms": float(arrival.max()), "latency_p50_ms": pct(latency, 50),
           "latency_p99_ms": pct(latency, 99)}
    if seq.min() > 0:  # rmw_fastrtps fills publication_sequence_number; 0 where an rmw does not
        out["lost_by_sequence"] = int(seq.max() - seq.min() + 1 - len(np.unique(seq)))
    return out


def measure(params: dict, seconds: float, record_dir: Path | None, baseline=None) -> dict:
    """One run of the node: start it, wait for the subscription to match and the first message,
    skip the warm-up, measure the window, stop it with SIGINT (closing a recording)."""
    env = child_env()
    proc = spawn(node_command(params, record_dir, baseline), env, stdout=subprocess.PIPE,
                 stderr=subprocess.STDOUT, text=True, cwd=tempfile.gettempdir())
    out = LineReader(proc.stdout, "node")
    log = None
    try:
        log = TipLog(int(env["ROS_DOMAIN_ID"]))
        alive = lambda: proc.poll() is None
        log.wait_for(log.matched.is_set, STARTUP_TIMEOUT_S, "the tip subscription to match the node", alive)
        log.wait_for(lambda: bool(log.rows), STARTUP_TIMEOUT_S, "the first tip deflection", alive)
        time.sleep(WARM_UP_S)  # warm-up: a fixed stretch of wall time, not a wait for an event
        w0_ns, cpu0, wait0 = time.time_ns(), cpu_s(proc.pid), runqueue_wait_s(proc.pid)
        time.sleep(seconds)  # the measurement window: fixed wall length
        w1_ns, cpu1, wait1 = time.time_ns(), cpu_s(proc.pid), runqueue_wait_s(proc.pid)
        policies = thread_policies(proc.pid)
        # Reliable and in order: once a later message is in, every one of the window is.
        log.wait_for(lambda: log.rows[-1][0] > w1_ns, 30.0, "a message after the window", alive)
        wall_s = (w1_ns - w0_ns) * 1e-9
        result = window_figures(list(log.rows), w0_ns, w1_ns, 100.0 * (cpu1 - cpu0) / wall_s)
        result["runqueue_wait_pct"] = 100.0 * (wait1 - wait0) / wall_s
        result |= policies | {"window_s": round(wall_s, 2), "load_1min": os.getloadavg()[0]}
    except (NodeDied, TimeoutError, AssertionError) as err:
        kill_group(proc, signal.SIGINT, wait=30.0)
        tail = " | ".join(out.wait_closed(10.0)[-8:])
        raise NodeDied(f"{err} (exit code {proc.returncode}); the node's output ends: {tail}") from None
    finally:
        if log is not None:
            log.close()
        kill_group(proc, signal.SIGINT, wait=30.0)
    lines = out.wait_closed(10.0)
    result["warnings"] = [line for line in lines if "realtime_priority" in line or "lock_memory" in line]
    result["summary"] = [line for line in lines if "overruns" in line or "recorded" in line][-2:]
    return result


def run_all(args) -> dict:
    """Every configuration (and the baseline) without and with recording, interleaved per round."""
    variants = [(name, params, None) for name, params in CONFIGS.items() if not args.only or name in args.only]
    if args.baseline_src:
        variants.append((BASELINE, {}, (str(Path(args.baseline_src).resolve()), args.baseline_module)))
    runs: dict = {}
    for rnd in range(args.repeats):
        for name, params, baseline in variants:
            for record in (False, True):
                key = f"{name} | {'recording' if record else 'no recording'}"
                rec_dir = Path(tempfile.mkdtemp(prefix="ftrm_rt_rec_")) if record else None
                try:
                    result = measure(params, args.seconds, rec_dir, baseline)
                except (NodeDied, TimeoutError, AssertionError) as err:
                    result = {"error": str(err)[-1000:]}
                finally:
                    if rec_dir is not None:
                        shutil.rmtree(rec_dir, ignore_errors=True)
                runs.setdefault(key, []).append(result)
                brief = {k: round(result[k], 3) for k in ("send_interval_p99_ms", "lateness_p99_ms", "cpu_pct")
                         if k in result}
                print(f"round {rnd + 1}/{args.repeats} {key}: {brief or result.get('error')}", file=sys.stderr,
                      flush=True)
    return runs


def medians(runs: dict) -> dict:
    """Per variant and figure: median over the repeats and the range (min, max)."""
    table = {}
    for key, results in runs.items():
        ok = [r for r in results if "error" not in r]
        row = {"runs_ok": len(ok), "runs": len(results)}
        for metric in TABLE + ["rtf_error", "fifo_threads", "locked_kb"]:
            values = [r[metric] for r in ok if metric in r]
            if values:
                row[metric] = {"median": statistics.median(values), "min": min(values), "max": max(values)}
        table[key] = row
    return table


def pays(table: dict, name: str, record: bool) -> dict:
    """Whether configuration ``name`` beats the default: for send-interval p99 and lateness p99,
    its worst repeat is better than the default's best (an improvement beyond the spread), and its
    median CPU is within the target or, where the default itself is over it, not above the
    default's worst repeat (no CPU raised beyond the spread)."""
    tag = "recording" if record else "no recording"
    new, ref = table.get(f"{name} | {tag}", {}), table.get(f"default | {tag}", {})
    cpu_limit = max(TARGETS[-1][2], ref.get("cpu_pct", {}).get("max", 0.0))
    cpu_ok = new.get("cpu_pct", {}).get("median", float("inf")) <= cpu_limit
    out = {}
    for metric in ("send_interval_p99_ms", "lateness_p99_ms"):
        if metric in new and metric in ref:
            out[metric] = bool(new[metric]["max"] < ref[metric]["min"] and cpu_ok)
    return out


def check(table: dict) -> list[str]:
    """Each target against the default configuration's median: lines ending PASS or MISS."""
    lines = []
    for record in (False, True):
        row = table.get(f"default | {'recording' if record else 'no recording'}", {})
        for metric, op, bare, rec in TARGETS:
            limit = rec if record else bare
            value = row.get(metric, {}).get("median")
            ok = value is not None and (value >= limit if op == ">=" else value <= limit)
            shown = "no figure" if value is None else f"{value:.4g}"
            lines.append(f"default, {'recording' if record else 'no recording'}: {metric} {shown} {op} {limit:g}: "
                         f"{'PASS' if ok else 'MISS'}")
    return lines


def print_table(table: dict) -> None:
    cols = ["received_pct", "send_interval_p99_ms", "lateness_p99_ms", "rtf", "cpu_pct", "runqueue_wait_pct",
            "arrival_p50_ms", "arrival_p99_ms", "arrival_max_ms"]
    short = ["recv%", "send p99", "late p99", "RTF", "CPU%", "rq-wait%", "arr p50", "arr p99", "arr max"]
    print(f"{'configuration':<52}" + "".join(f"{c:>24}" for c in short))
    for key, row in table.items():
        cells = []
        for c in cols:
            m = row.get(c)
            digits = 5 if c == "rtf" else 2
            cells.append(f"{m['median']:.{digits}f} [{m['min']:.{digits}f},{m['max']:.{digits}f}]" if m else "-")
        print(f"{key:<52}" + "".join(f"{c:>24}" for c in cells) + f"  ({row['runs_ok']}/{row['runs']} ok)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="measurement window [s]")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved rounds")
    parser.add_argument("--quick", action="store_true", help="5 s windows, one round")
    parser.add_argument("--json", type=Path, help="write the runs, medians and verdicts here")
    parser.add_argument("--check", action="store_true", help="exit 1 when the default misses a target")
    parser.add_argument("--baseline-src", help="source tree of an older node (put first on sys.path)")
    parser.add_argument("--baseline-module", default="ftrm_ros.tools.sim", help="module of the baseline's main()")
    parser.add_argument("--only", action="append", default=[], choices=list(CONFIGS),
                        help="measure only these configurations (repeatable; default: all)")
    parser.add_argument("--params-file", action="append", default=[],
                        help="a params file for every node run (e.g. config/gantry.yaml; repeatable)")
    args = parser.parse_args(argv)
    PARAMS_FILES[:] = [str(Path(f).resolve()) for f in args.params_file]
    if args.quick:
        args.seconds, args.repeats = 5.0, 1
    if args.seconds <= 0 or args.repeats < 1:
        parser.error("--seconds must be > 0 and --repeats >= 1")
    if args.baseline_src and not (Path(args.baseline_src) / "ftrm_ros").is_dir():
        parser.error(f"--baseline-src {args.baseline_src}: no ftrm_ros package in it")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run the finally blocks: children go too
    load_before = os.getloadavg()
    runs = run_all(args)
    table = medians(runs)
    verdicts = {f"{name} | {'recording' if rec else 'no recording'}": pays(table, name, rec)
                for name in list(CONFIGS)[1:] for rec in (False, True)}
    report = {"command": sys.argv, "seconds": args.seconds, "repeats": args.repeats, "cpus": os.cpu_count(),
              "load_before": load_before, "load_after": os.getloadavg(), "medians": table, "pays": verdicts,
              "checks": check(table), "runs": runs}
    print_table(table)
    print("pays (beyond the spread, CPU within target):", json.dumps(verdicts, indent=1))
    print(f"load average before {load_before}, after {report['load_after']} ({os.cpu_count()} CPUs)")
    for line in report["checks"]:
        print(line)
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))
    return 1 if args.check and any(line.endswith("MISS") for line in report["checks"]) else 0


if __name__ == "__main__":
    sys.exit(main())
