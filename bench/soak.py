"""Soak: the `sim` node at 1 kHz with recording for ``--minutes`` (default 10).

The project's issue 6: "A benchmark that runs the node at 1 kHz with recording for 10 minutes and
reports RSS growth (target <= 10 MB after warm-up), overruns and the achieved real-time factor."

It starts the installed ``sim`` executable (default scenario, dt = 1 ms, 1 kHz publishing, real
time, recording to ``--record`` or a temporary folder) in a private ROS domain with localhost
discovery, and watches it from a probe in this process (``ftrm_ros.testing.Probe``):

- RSS (``VmRSS``) and CPU of the node every second; the growth is measured from the end of the
  warm-up (``--warmup`` s, default 60 s or a tenth of the run, whichever is shorter) to the end,
  plus the least-squares slope after warm-up [MB/min];
- the loop rate (simulation steps per wall second, from the ``/tip/deflection`` stamps over their
  DDS source timestamps) per minute and over the whole run after warm-up = the achieved real-time
  factor seen from outside;
- the node's own diagnostics: ``achieved_realtime_factor`` (min / last), ``step_overruns``,
  ``lost_real_time``, recorded and dropped messages, recording errors;
- at the end SIGINT, the exit code, and the recording: complete (summary + ``rosbag2`` metadata),
  its size, its message count against the node's count.

Run from the repository root::

    export AMENT_PREFIX_PATH=$PWD/.venv ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
    .venv/bin/python bench/soak.py                 # 10 minutes
    .venv/bin/python bench/soak.py --minutes 2 --json soak.json
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import sys
import tempfile
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # never talk to other graphs

from ftrm_ros import testing  # noqa: E402  (the probe, process helpers, window_stats)


def slope_mb_per_min(samples: list[tuple[float, float]]) -> float | None:
    if len(samples) < 3:
        return None
    n = len(samples)
    mt = sum(t for t, _ in samples) / n
    mv = sum(v for _, v in samples) / n
    den = sum((t - mt) ** 2 for t, _ in samples)
    return 60.0 * sum((t - mt) * (v - mv) for t, v in samples) / den if den > 0 else None


def run_soak(minutes: float, domain_id: int, record_dir: Path, warmup_s: float | None = None,
             executor: str = "single", progress=print) -> dict:
    duration = 60.0 * minutes
    warmup = min(60.0, duration / 10.0) if warmup_s is None else warmup_s
    env = testing.child_env(domain_id)
    cmd = [testing.sim_executable(), "--executor", executor, "--ros-args", "-p", "sim.dt:=0.001",
           "-p", "sim.publish_rate:=1000.0", "-p", "sim.realtime_factor:=1.0", "-p", f"record.path:={record_dir}/"]
    work = Path(tempfile.mkdtemp(prefix="ftrm_soak_"))
    out_path, err_path = work / "sim.stdout", work / "sim.stderr"
    with open(out_path, "w") as out, open(err_path, "w") as err:
        sim = testing.spawn(cmd, env, stdout=out, stderr=err)
    probe = rss = None
    result: dict = {"minutes": minutes, "warmup_s": warmup, "executor": executor}
    try:
        probe = testing.Probe(domain_id)
        rss = testing.RssSampler(sim.pid, period=1.0)
        alive = lambda: sim.poll() is None  # noqa: E731
        probe.wait_for(lambda: len(probe.diagnostics) >= 2, 60, "the node's first diagnostics", alive)
        t_start = time.monotonic()
        t_warm = t_start + warmup
        t_end = t_start + duration
        minute_rows = []
        next_report = t_start + 60.0
        while time.monotonic() < t_end:
            if not alive():
                raise testing.NodeDied("the node exited during the soak")
            time.sleep(min(1.0, max(0.0, t_end - time.monotonic())))  # sampling period of this monitor
            if time.monotonic() >= next_report or time.monotonic() >= t_end:
                w = testing.window_stats(probe, rss, next_report - 60.0, time.monotonic())
                row = {"minute": len(minute_rows) + 1, "loop_rate_pct": w.get("loop_rate_pct"),
                       "rss_mb": w.get("rss_end_mb"), "overruns": w.get("diag_overruns"),
                       "lost_real_time_s": w.get("diag_lost_real_time_s"), "node_cpu_pct": w.get("node_cpu_pct"),
                       "runqueue_wait_pct": w.get("node_runqueue_wait_pct"), "load_1min": w.get("load_1min"),
                       "max_gap_ms": w.get("max_gap_ms"), "recorded": w.get("diag_recorded"),
                       "dropped": w.get("diag_dropped")}
                minute_rows.append(row)
                progress(f"  minute {row['minute']:3d}: loop {row['loop_rate_pct'] or float('nan'):6.2f} % | RSS "
                         f"{row['rss_mb'] or float('nan'):6.1f} MB | overruns {row['overruns']} | lost "
                         f"{row['lost_real_time_s']} s | CPU {row['node_cpu_pct'] or float('nan'):.0f} % (waited "
                         f"{row['runqueue_wait_pct'] or float('nan'):.0f} %) | load {row['load_1min']:.2f} | "
                         f"recorded {row['recorded']} dropped {row['dropped']}")
                next_report += 60.0
        t_stop = time.monotonic()
        whole = testing.window_stats(probe, rss, t_warm, t_stop)
        after_warm = [(t, v) for t, v in rss.samples if t >= t_warm]
        diag = probe.diagnostics[-1][1]
        diag_rtf = [float(d["achieved_realtime_factor"]) for t, d in probe.diagnostics if t >= t_warm]
        result.update({
            "rss_at_warmup_mb": after_warm[0][1] if after_warm else None,
            "rss_final_mb": after_warm[-1][1] if after_warm else None,
            "rss_max_mb": max(v for _, v in after_warm) if after_warm else None,
            "rss_growth_mb": (after_warm[-1][1] - after_warm[0][1]) if after_warm else None,
            "rss_slope_mb_per_min": slope_mb_per_min(after_warm),
            "achieved_rtf_outside": whole.get("loop_rate_pct", 0.0) / 100.0,
            "achieved_rtf_diag_min": min(diag_rtf) if diag_rtf else None,
            "achieved_rtf_diag_last": diag_rtf[-1] if diag_rtf else None,
            "overruns": int(diag["step_overruns"]), "lost_real_time_s": float(diag["lost_real_time [s]"]),
            "simulation_time_s": float(diag["simulation_time [s]"]), "wall_s": t_stop - t_start,
            "max_gap_ms": whole.get("max_gap_ms"), "lateness_p99_ms": whole.get("lateness_p99_ms"),
            "node_cpu_pct": whole.get("node_cpu_pct"), "runqueue_wait_pct": whole.get("node_runqueue_wait_pct"),
            "recorded_messages": int(diag.get("recorded_messages", 0)),
            "dropped_messages": int(diag.get("dropped_messages", 0)),
            "recording_error": diag.get("recording_error", ""), "per_minute": minute_rows})
        probe.close()
        probe = None
        testing.kill_group(sim, signal.SIGINT, wait=120)
        result["exit_code"] = sim.returncode
    finally:
        if rss is not None:
            rss.stop()
        if probe is not None:
            probe.close()
        testing.kill_group(sim)
    stdout = out_path.read_text()
    result["node_summary"] = stdout.strip().splitlines()[-6:]
    files = sorted(Path(record_dir).glob("*.mcap"))
    if files:
        from mcap.reader import make_reader
        path = files[-1]
        result["recording"] = str(path)
        result["recording_mb"] = path.stat().st_size / 1e6
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            result["recording_complete"] = summary is not None and any(
                m.name == "rosbag2" for m in reader.iter_metadata())
            if summary is not None and summary.statistics is not None:
                result["recording_message_count"] = summary.statistics.message_count
        match = re.search(r"recorded (\d+) messages", stdout)
        result["node_says_recorded"] = int(match.group(1)) if match else None
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--warmup", type=float, default=None, help="warm-up [s] (default min(60, run/10))")
    parser.add_argument("--record", type=Path, default=None, help="recording folder (default: a temporary one)")
    parser.add_argument("--keep", action="store_true", help="keep the recording of a temporary folder")
    parser.add_argument("--domain", type=int, default=None,
                        help="ROS domain id (default: a free one in 1..101, reserved like the tests')")
    parser.add_argument("--executor", choices=("single", "events"), default="single")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--check", action="store_true", help="exit 1 unless RSS growth <= 10 MB and exit code 0")
    args = parser.parse_args(argv)
    domain = args.domain if args.domain is not None else testing.reserve_domain_id()
    record = args.record or Path(tempfile.mkdtemp(prefix="ftrm_soak_rec_"))
    record.mkdir(parents=True, exist_ok=True)
    print(f"soak: {args.minutes:g} min at 1 kHz with recording to {record}/, domain {domain}, "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}")
    r = run_soak(args.minutes, domain, record, args.warmup, args.executor)
    print(f"RSS after warm-up {r['rss_at_warmup_mb']:.1f} MB -> final {r['rss_final_mb']:.1f} MB "
          f"(growth {r['rss_growth_mb']:+.2f} MB, slope {r['rss_slope_mb_per_min'] or 0:+.3f} MB/min, "
          f"max {r['rss_max_mb']:.1f} MB; target growth <= 10 MB)")
    print(f"achieved real-time factor {r['achieved_rtf_outside']:.4f} (from outside), diagnostics min "
          f"{r['achieved_rtf_diag_min']:.4f} last {r['achieved_rtf_diag_last']:.4f}; simulated "
          f"{r['simulation_time_s']:.1f} s in {r['wall_s']:.1f} s")
    print(f"overruns {r['overruns']}, lost real time {r['lost_real_time_s']:.3f} s, longest publish gap "
          f"{r['max_gap_ms']:.1f} ms, p99 lateness {r['lateness_p99_ms']:.1f} ms, node CPU "
          f"{r['node_cpu_pct']:.0f} % of a core (its threads waited for a CPU {r['runqueue_wait_pct']:.0f} %)")
    print(f"recording: {r.get('recording_mb', 0):.1f} MB, complete {r.get('recording_complete')}, "
          f"{r.get('recording_message_count')} messages in the file, node says {r.get('node_says_recorded')}, "
          f"dropped {r['dropped_messages']}, error {r['recording_error'] or 'none'}; exit code {r['exit_code']}")
    if args.json:
        args.json.write_text(json.dumps(r, indent=2))
    if args.record is None and not args.keep and r.get("recording"):
        Path(r["recording"]).unlink(missing_ok=True)
    if args.check:
        return 0 if (r["rss_growth_mb"] is not None and r["rss_growth_mb"] <= 10.0 and r["exit_code"] == 0) else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
