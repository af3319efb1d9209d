"""The engine → frames → sinks pipeline end to end: `sim` as fast as possible, with and without a
recording of every topic at full rate, against a baseline tree in the same run.

For each variant the installed interpreter runs the node's entry point as a subprocess in its own
ROS domain. The real-time factor is simulated time over the node's own wall time from its first
step to its last plus closing the recording (the summary line "wall time of the run, first step
to last, plus closing the recording": it includes writing out the recording, not start-up); for a baseline
that does not print it, over the difference of the process's wall time for ``--sim-seconds`` and
for 1 ms (start-up and shut-down alone: noisier). Runs alternate between variants, medians over
``--runs``. Each recording is then checked: profile ``ros2``, the ``rosbag2`` metadata record,
``offered_qos_profiles`` and ``topic_type_hash`` on every channel, the per-topic counts the
simulated time implies, and decoding with mcap-ros2-support (every message of the high-rate topics
and all others) and rosbags (when installed).

    .venv/bin/python bench/bench_pipeline.py [--sim-seconds 60] [--runs 3] [--check] [--params-file config/gantry.yaml]
        [--baseline-src DIR --baseline-module ftrm_ros.node]   # e.g. a `git worktree` of an older commit

``--check`` exits 1 unless: with recording ≥ 100× real time, without ≥ 1000× (the default scenario's
target, issue 10; not checked with ``--params-file``: issue 12 sets the gantry only the recording
target), and the file checks.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ftrm_ros.testing import child_env

TARGET_RECORDING = 100.0
TARGET_NO_RECORDING = 1000.0
STREAMS = ("/tip/deflection", "/tip/position", "/joint_states", "/modes")


#: Extra ``--params-file`` arguments of every run (``--params-file``, e.g. config/gantry.yaml).
PARAMS_FILES: list[str] = []


def run_once(module: str, src: str | None, sim_s: float, record: Path | None) -> tuple[float, str]:
    params = {"sim.realtime_factor": 0.0, "sim.duration": sim_s}
    if record is not None:
        params["record.path"] = str(record)
    env = child_env()
    if src:
        env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, "-c", f"import sys; from {module} import main; sys.exit(main())", "--ros-args"]
    cmd += sum((["--params-file", f] for f in PARAMS_FILES), [])
    cmd += sum((["-p", f"{k}:={v}"] for k, v in params.items()), [])
    t0 = time.monotonic()
    # cwd elsewhere: `python -c` puts the working directory first on sys.path, ahead of PYTHONPATH
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900, cwd=tempfile.gettempdir())
    wall = time.monotonic() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{module} exited {done.returncode}: {done.stderr[-2000:]}")
    return wall, done.stdout


def check_recording(path: Path, sim_s: float) -> list[str]:
    """What is wrong with the recording of a fast run of ``sim_s`` seconds (empty: nothing)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    problems = []
    steps = int(round(sim_s * 1000))
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        if header.profile != "ros2":
            problems.append(f"profile {header.profile!r}")
        channels = summary.channels
        for channel in channels.values():
            if not {"offered_qos_profiles", "topic_type_hash"} <= set(channel.metadata):
                problems.append(f"{channel.topic}: metadata {sorted(channel.metadata)}")
            if channel.message_encoding != "cdr" or summary.schemas[channel.schema_id].encoding != "ros2msg":
                problems.append(f"{channel.topic}: encodings")
        if "rosbag2" not in {m.name for m in reader.iter_metadata()}:
            problems.append("no rosbag2 metadata record")
        counts = {channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
        for topic in STREAMS:
            if counts.get(topic) != steps:
                problems.append(f"{topic}: {counts.get(topic)} messages, expected {steps}")
        expected_rare = {"/beam/marker": int(sim_s * 30), "/diagnostics": int(sim_s)}
        for topic, n in expected_rare.items():
            if abs(counts.get(topic, 0) - n) > 1:
                problems.append(f"{topic}: {counts.get(topic)} messages, expected ~{n}")
        decoded = 0
        last = None
        for _, channel, message, ros in reader.iter_decoded_messages(log_time_order=False):
            decoded += 1
            if channel.topic == "/tip/deflection":
                t = ros.header.stamp.sec * 10**9 + ros.header.stamp.nanosec
                if t != message.log_time or (last is not None and t != last + 1_000_000):
                    problems.append(f"tip stamp {t} after {last}")
                    break
                last = t
        if decoded != summary.statistics.message_count:
            problems.append(f"decoded {decoded} of {summary.statistics.message_count}")
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        return problems
    with AnyReader([path]) as bag:
        n = sum(1 for _ in bag.messages())
        if n != summary.statistics.message_count:
            problems.append(f"rosbags read {n} of {summary.statistics.message_count}")
    return problems


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-seconds", type=float, default=60.0)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--baseline-src", help="source tree of the baseline (put first on PYTHONPATH)")
    parser.add_argument("--baseline-module", default="ftrm_ros.node", help="module of the baseline's main()")
    parser.add_argument("--check", action="store_true")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--params-file", action="append", default=[],
                        help="a params file for every run (e.g. config/gantry.yaml; repeatable)")
    args = parser.parse_args(argv)
    PARAMS_FILES[:] = [str(Path(f).resolve()) for f in args.params_file]
    variants = [("new", "ftrm_ros.tools.sim", None)]
    if args.baseline_src:
        variants.append(("baseline", args.baseline_module, args.baseline_src))
    walls: dict = {}
    problems: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        for run in range(args.runs):
            for name, module, src in variants:
                for record in (False, True):
                    path = Path(tmp) / f"{name}-{run}.mcap" if record else None
                    full, out = run_once(module, src, args.sim_seconds, path)
                    found = re.search(r"plus closing the recording: ([0-9.]+) s", out)
                    if found:
                        span = float(found.group(1))
                    else:
                        short, _ = run_once(module, src, 0.001, Path(tmp) / "short.mcap" if record else None)
                        span = full - short
                    walls.setdefault((name, record), []).append(args.sim_seconds / max(span, 1e-3))
                    if record and name == "new" and run == 0:
                        problems += check_recording(path, args.sim_seconds)
                    (Path(tmp) / "short.mcap").unlink(missing_ok=True)
    results = {f"{name}, {'recording' if record else 'no recording'}": {
        "realtime_factor_median": round(statistics.median(v), 1), "runs": [round(x, 1) for x in v]}
        for (name, record), v in walls.items()}
    for (name, record), v in walls.items():
        if name == "baseline":
            new = statistics.median(walls[("new", record)])
            results[f"new/baseline, {'recording' if record else 'no recording'}"] = round(new / statistics.median(v), 1)
    results["load_average"] = os.getloadavg()
    results["recording_problems"] = problems
    print(json.dumps(results, indent=2))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    if not args.check:
        return 0
    missed = []
    rec, bare = statistics.median(walls[("new", True)]), statistics.median(walls[("new", False)])
    if rec < TARGET_RECORDING:
        missed.append(f"recording: {rec:.0f}x < {TARGET_RECORDING:g}x")
    if bare < TARGET_NO_RECORDING and not PARAMS_FILES:
        missed.append(f"no recording: {bare:.0f}x < {TARGET_NO_RECORDING:g}x")
    missed += problems
    for line in missed:
        print("missed:", line, file=sys.stderr)
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
