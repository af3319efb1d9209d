"""Input flood against the `sim` node: setpoints at 10 kHz from two publisher processes.

The project's issue 6: "Setpoints at 10 kHz from two publishers while the node runs at 1 kHz:
the loop rate stays >= 95 % of nominal, memory bounded (no unbounded queues)."

What it does, all on this machine, in a private ROS domain with localhost discovery:

1. starts the installed ``sim`` executable (``get_package_prefix("ftrm_ros")/lib/ftrm_ros/sim``) as a
   subprocess: ``motion.profile:=setpoint``, 1 kHz physics and 1 kHz publishing in real time,
   optionally recording (``--record DIR``);
2. measures a ``--baseline`` window without inputs;
3. starts ``--publishers`` publisher processes (``python -m ftrm_ros.testing flood-publisher``), each sending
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

The run itself (``run_flood``, the probe, the publisher processes) lives in ``ftrm_ros.testing``,
which ``test/system/test_reliability.py`` also uses for a short flood with functional checks only;
the rate and memory targets are checked here, with ``--check``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # never talk to other graphs

from ftrm_ros.testing import FloodResult, reserve_domain_id, run_flood  # noqa: E402

#: --check targets (issue 6): the loop rate during the flood and after it [% of 1 kHz], the RSS
#: growth over the flood [MB], and the share of --rate each publisher must achieve (else the
#: flood was not the one asked for).
MIN_FLOOD_LOOP_PCT = 95.0
MIN_AFTER_LOOP_PCT = 95.0
MAX_RSS_GROWTH_MB = 10.0
MIN_PUBLISHER_SHARE = 0.8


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


def check(r: FloodResult, args) -> list[str]:
    """The --check targets this run missed (empty: all met)."""
    missed = []
    if r.exit_code != 0:
        missed.append(f"node exit code {r.exit_code} (expected 0 after SIGTERM)")
    windows = [("after the flood", r.after, MIN_AFTER_LOOP_PCT)]
    if args.publishers > 0:
        windows.insert(0, ("during the flood", r.flood, MIN_FLOOD_LOOP_PCT))
    for name, window, target in windows:
        if "loop_rate_pct" not in window:
            missed.append(f"loop rate {name}: fewer than 2 tip deflections arrived in the window ({window})")
        elif window["loop_rate_pct"] < target:
            missed.append(f"loop rate {name} {window['loop_rate_pct']:.1f} % < {target:g} %")
        elif not window["stamps_monotonic"]:
            missed.append(f"stamps not increasing {name}")
    if args.publishers > 0:
        if r.rss_growth_flood_mb is None:
            missed.append("no RSS samples over the flood")
        elif r.rss_growth_flood_mb > MAX_RSS_GROWTH_MB:
            missed.append(f"RSS growth over the flood {r.rss_growth_flood_mb:+.2f} MB > {MAX_RSS_GROWTH_MB:g} MB")
        for i, p in enumerate(r.publishers):
            if p.get("rate_hz", 0.0) < MIN_PUBLISHER_SHARE * args.rate:
                missed.append(f"publisher {i} achieved {p.get('rate_hz', 0.0):.0f} Hz < "
                              f"{MIN_PUBLISHER_SHARE:.0%} of {args.rate:g} Hz: the flood was lighter than asked")
    return missed


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--domain", type=int, default=None,
                        help="ROS domain id (default: a free one in 1..101, reserved like the tests')")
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
                        help=f"exit 1 unless the node exits 0, the loop rate is >= {MIN_FLOOD_LOOP_PCT:g} %% of "
                             f"1 kHz during and >= {MIN_AFTER_LOOP_PCT:g} %% after the flood, the RSS grows "
                             f"<= {MAX_RSS_GROWTH_MB:g} MB over it and each publisher achieves >= "
                             f"{100 * MIN_PUBLISHER_SHARE:.0f} %% of --rate")
    args = parser.parse_args(argv)
    if args.domain is None:
        args.domain = reserve_domain_id()
    r = run_flood(args.domain, seconds=args.seconds, rate=args.rate, publishers=args.publishers,
                  baseline=args.baseline, after=args.after, bad_fraction=args.bad_fraction,
                  record_dir=args.record, huge_trajectory=args.huge_trajectory, executor=args.executor,
                  publisher_nice=args.publisher_nice)
    print_report(r, args)
    if args.json:
        args.json.write_text(json.dumps(r.as_dict(), indent=2))
    if args.check:
        missed = check(r, args)
        for line in missed:
            print(f"CHECK FAILED: {line}")
        print("check: " + ("all targets met" if not missed else f"{len(missed)} target(s) missed"))
        return 1 if missed else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
