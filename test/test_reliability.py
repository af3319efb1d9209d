"""Reliability (issue 6): hostile parameters, time under use_sim_time, floods and faults.

- Hostile parameters (in-process node): every parameter set to wrong types, out-of-range, NaN and
  huge values, singly and in atomic batches mixing good and bad; a reset with bad pending values.
- Time: use_sim_time with a /clock that jumps backwards.
- Flood (subprocesses, ``bench/flood.py``'s ``run_flood`` in short): setpoints from two publisher
  processes at 10 kHz against the node at 1 kHz, loose bounds; the figures are in RELIABILITY.md.
- Faults (the installed ``sim`` executable as a subprocess): SIGKILL while recording, the disk
  filling up mid-run (a 512 kB tmpfs in a private mount namespace), the recording file becoming
  unwritable mid-run (its size limit lowered under the running node with prlimit, then SIGINT), a
  subscriber that is SIGKILLed (then SIGTERM); SIGTERM also ends the flood, with a complete file.

Bugs found are ``xfail(strict=True)`` tests whose reason says what is wrong (RELIABILITY.md lists
them with the suggested fixes).

Isolation: every test uses its own domain id (``conftest.next_domain_id``) with localhost
discovery, starts its processes in their own process group and kills that group in ``finally``;
the ``procs`` fixture then checks that none of them is left.
"""
from __future__ import annotations

import io
import math
import os
import random
import re
import resource
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from conftest import next_domain_id

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import flood  # noqa: E402  (bench/flood.py: process helpers, the probe, run_flood)

from ftrm_ros.engine import Engine, make_setpoint  # noqa: E402
from ftrm_ros.model.errors import ParameterError  # noqa: E402
from ftrm_ros.parameters import SPECS, SPEC_BY_NAME  # noqa: E402


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------

def start_sim(ros, **params):
    from rclpy.parameter import Parameter
    from ftrm_ros.node import SimNode
    return ros.add(SimNode(context=ros.context,
                           parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))


def call(client, request, timeout=10.0):
    assert client.wait_for_service(timeout_sec=timeout)
    future = client.call_async(request)
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    assert done.wait(timeout), "no answer"
    return future.result()


def set_params(probe, params: dict, timeout=10.0):
    """One ``set_parameters_atomically`` call with the values as given (their Python types decide
    the parameter types); returns the SetParametersResult."""
    from rcl_interfaces.srv import SetParametersAtomically
    from rclpy.parameter import Parameter
    client = probe.create_client(SetParametersAtomically, "/ftrm_sim/set_parameters_atomically")
    try:
        request = SetParametersAtomically.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in params.items()])
        return call(client, request, timeout).result
    finally:
        probe.destroy_client(client)


def reset(probe):
    from std_srvs.srv import Trigger
    client = probe.create_client(Trigger, "/reset")
    try:
        return call(client, Trigger.Request())
    finally:
        probe.destroy_client(client)


def parameter_values(sim) -> dict:
    return {spec.name: sim.get_parameter(spec.name).value for spec in SPECS}


def stream_messages(path: Path):
    """Every message a streaming reader gets from a possibly truncated MCAP file:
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


def assert_contiguous(messages) -> dict:
    """Per topic, the sequences in the file are 1..n: nothing missing before the end."""
    by_topic: dict[str, list[int]] = {}
    for topic, _log_time, sequence in messages:
        by_topic.setdefault(topic, []).append(sequence)
    for topic, seqs in by_topic.items():
        assert seqs == list(range(1, len(seqs) + 1)), f"{topic}: a gap in the recorded sequence"
    return {t: len(s) for t, s in by_topic.items()}


class Procs:
    """Processes started by a test, each in its own process group; all killed at the end."""

    def __init__(self, tmp_path: Path):
        self.tmp_path = tmp_path
        self.started: list[subprocess.Popen] = []

    def spawn(self, cmd, env, name: str, **kwargs):
        out = open(self.tmp_path / f"{name}.stdout", "w")
        err = open(self.tmp_path / f"{name}.stderr", "w")
        try:
            proc = flood.spawn(cmd, env, stdout=kwargs.pop("stdout", out), stderr=err, **kwargs)
        finally:
            out.close()
            err.close()
        proc.name = name
        self.started.append(proc)
        return proc

    def output(self, proc) -> tuple[str, str]:
        return ((self.tmp_path / f"{proc.name}.stdout").read_text(),
                (self.tmp_path / f"{proc.name}.stderr").read_text())

    def kill_all(self):
        for proc in self.started:
            flood.kill_group(proc)

    def leftovers(self) -> list[int]:
        groups = {p.pid for p in self.started}
        left = []
        for entry in os.listdir("/proc"):
            if entry.isdigit():
                try:
                    with open(f"/proc/{entry}/stat") as f:
                        fields = f.read().rsplit(")", 1)[1].split()
                except OSError:
                    continue
                if int(fields[2]) in groups and fields[0] != "Z":  # field 5: process group
                    left.append(int(entry))
        return left


@pytest.fixture
def procs(tmp_path):
    p = Procs(tmp_path)
    try:
        yield p
    finally:
        p.kill_all()
        assert not p.leftovers(), "processes left behind"


def sim_cmd(*params: str, executor: str = "single"):
    cmd = [flood.sim_executable(), "--executor", executor, "--ros-args"]
    for p in params:
        cmd += ["-p", p]
    return cmd


# ---------------------------------------------------------------------------------------------
# hostile parameters
# ---------------------------------------------------------------------------------------------

def hostile_values(spec) -> list:
    """Values that must be refused for ``spec``: wrong types, out of range, NaN, ±inf, huge."""
    if spec.applies == "start":
        return ["/tmp/ftrm_reliability.mcap", "", 5]
    wrong_types = ["long", True, [1.0, 2.0], None]
    if spec.kind is bool:
        return ["true", 1, 0.0, [True], None]
    if spec.kind is str:
        return ["bogus", "", " " + spec.default, 5, 1.0, True, [spec.default], None]
    if spec.kind is int:
        return [2.5, "5", True, [5], None, int(spec.low) - 1, int(spec.high) + 1, 2**62, -2**62]
    low, high = float(spec.low), float(spec.high)
    # (An integer for a double is accepted on purpose: `ros2 param set … 30` must work.)
    values = wrong_types + [math.nan, math.inf, -math.inf, 1e308, -1e308,
                            low - max(1.0, abs(low)), high + max(1.0, abs(high)), math.nextafter(high, math.inf)]
    if low > 0:
        values += [0.0, 5e-324, -low]
    return values


# Values that also break a rule across parameters at the default configuration (dt = 1 ms).
CROSS_RULE_VIOLATIONS = [("sim.publish_rate", 1000.5), ("disturbance.frequency", 800.0),
                         ("stage.servo_bandwidth", 600.0)]


def test_every_parameter_refuses_hostile_values_with_a_reason(ros):
    probe = ros.probe()
    sim = start_sim(ros, **{"sim.publish_rate": 100.0})
    values0, config0 = parameter_values(sim), dict(sim.engine.config)
    tried = 0
    for spec in SPECS:
        for value in hostile_values(spec):
            result = set_params(probe, {spec.name: value})
            tried += 1
            assert not result.successful, f"{spec.name} = {value!r} was accepted"
            assert result.reason.strip(), f"{spec.name} = {value!r}: refused without a reason"
            assert sim.get_parameter(spec.name).value == values0[spec.name]
    for name, value in CROSS_RULE_VIOLATIONS:
        result = set_params(probe, {name: value})
        tried += 1
        assert not result.successful and name in result.reason, result.reason
    unknown = set_params(probe, {"no.such_parameter": 1.0})
    assert not unknown.successful and unknown.reason
    assert parameter_values(sim) == values0
    assert sim.engine.config == config0 and sim.engine.pending_reset == {}
    steps = sim.engine.step_index
    ros.wait_for(lambda: sim.engine.step_index > steps + 50, what="still stepping")
    assert sim.loop_error is None and ros.error is None
    print(f"\n{tried + 1} hostile parameter values refused, none applied")


#: Values each parameter may take in the batches (the cross rules at dt = 1 ms hold for all of
#: them except model.forcing = paper with a tip mass, which the node must refuse).
GOOD = {
    "beam.length": [0.3, 0.575, 1.2], "beam.width": [0.01, 0.028], "beam.thickness": [0.0008, 0.001, 0.002],
    "beam.youngs_modulus": [70e9, 197e9], "beam.density": [2700.0, 7850.0], "beam.tip_mass": [0.0, 0.05],
    "beam.damping_ratio": [0.0, 0.01, 5e-324], "model.num_modes": [1, 3, 5, 12],
    "model.forcing": ["corrected", "paper"],
    "disturbance.amplitude": [0.0, 0.001, 5e-324, 0.1], "disturbance.frequency": [0.0, 15.0, 60.0, 780.0],
    "disturbance.phase": [0.0, -100.0, 1.5], "stage.mass": [0.0, 1.0, 1e4],
    "stage.servo_bandwidth": [30.0, 60.0, 200.0], "stage.max_acceleration": [1e-3, 50.0, 1e4],
    "motion.profile": ["constant_acceleration", "constant_velocity", "hold", "setpoint"],
    "motion.acceleration": [-100.0, 0.1, 100.0], "motion.velocity": [-10.0, 0.01, 10.0],
    "initial.tip_deflection": [-0.001, 0.5], "initial.tip_velocity": [0.001, -100.0],
    "stability.criterion": ["amplitude", "paper_eq30"], "stability.tolerance": [1e-9, 0.001, 10.0],
    "sim.publish_rate": [100.0, 250.0, 1000.0], "sim.realtime_factor": [0.5, 1.0, 2.0],
    "sim.publish_clock": [False, True],
}
# Not in the batches: sim.duration (ends the node), record.path/replay.input (start-up only,
# refused above), sim.dt (see test_live_change_accepted_beside_a_pending_dt_takes_effect).


def test_atomic_batches_mixing_good_and_bad_values_are_all_or_nothing(ros):
    probe = ros.probe()
    sim = start_sim(ros, **{"sim.publish_rate": 100.0})
    rng = random.Random(6)
    bad = {name: hostile_values(SPEC_BY_NAME[name]) for name in GOOD}
    counts = {"accepted": 0, "refused": 0, "resets": 0}
    for i in range(60):
        names = rng.sample(sorted(GOOD), rng.randint(2, 5))
        batch, has_bad = {}, False
        for name in names:
            if rng.random() < 0.3:
                batch[name], has_bad = rng.choice(bad[name]), True
            else:
                batch[name] = rng.choice(GOOD[name])
        values0, config0, pending0 = parameter_values(sim), dict(sim.engine.config), sim.engine.pending_reset
        result = set_params(probe, batch)
        if has_bad:
            assert not result.successful, f"batch {batch} with a bad value was accepted"
        if not result.successful:
            counts["refused"] += 1
            assert result.reason.strip(), f"batch {batch} refused without a reason"
            if not has_bad:  # only a cross rule may refuse good values
                assert "model.forcing" in result.reason, result.reason
            assert parameter_values(sim) == values0, f"batch {batch} half-applied to the parameters"
            assert sim.engine.config == config0 and sim.engine.pending_reset == pending0, \
                f"batch {batch} half-applied to the engine"
        else:
            counts["accepted"] += 1
            assert {n: sim.get_parameter(n).value for n in batch} == batch

            def applied():
                eng = sim.engine
                return all((eng.config if SPEC_BY_NAME[n].applies == "live" else eng.pending_reset).get(n) == v
                           for n, v in batch.items())
            ros.wait_for(applied, what=f"batch {batch} applied at a step boundary")
        if i % 10 == 9:
            reply = reset(probe)
            assert reply.success, reply.message
            counts["resets"] += 1
            ros.wait_for(lambda: not sim.engine.pending_reset, what="reset applied")
            values = parameter_values(sim)
            assert all(sim.engine.config[n] == values[n] for n in GOOD), "engine and parameters disagree"
    assert counts["accepted"] >= 10 and counts["refused"] >= 10, counts
    steps = sim.engine.step_index
    ros.wait_for(lambda: sim.engine.step_index > steps + 20, what="still stepping")
    assert sim.loop_error is None and ros.error is None and math.isfinite(sim.engine.tip_deflection)
    print(f"\nbatches: {counts}")


def test_reset_with_bad_pending_values_never_crashes_the_node(ros):
    probe = ros.probe()
    sim = start_sim(ros, **{"sim.publish_rate": 100.0})
    assert set_params(probe, {"beam.tip_mass": 0.05}).successful
    paper = set_params(probe, {"model.forcing": "paper"})  # the printed model has no tip mass
    assert not paper.successful and "tip" in paper.reason and "model.forcing" in paper.reason
    assert reset(probe).success
    ros.wait_for(lambda: sim.engine.modal.beam.tip_mass == 0.05, what="reset applied")
    # Pending values that cannot build together cannot be set (above); put them in directly, as a
    # bug elsewhere might: the reset must not crash the node, keeps the state, and says why.
    from rcl_interfaces.msg import Log
    logs, event = [], threading.Event()
    probe.create_subscription(Log, "/rosout", lambda m: (logs.append(m.msg), event.set()), 100)
    config0 = dict(sim.engine.config)
    sim.engine._pending_reset.update({"model.forcing": "paper"})
    try:
        reset(probe)  # the reply: see test_reset_reply_refuses_bad_pending_values
        ros.wait_for(lambda: any("reset" in m and "model.forcing" in m for m in logs), event=event,
                     what="the reset failure reported on /rosout")
        steps = sim.engine.step_index
        ros.wait_for(lambda: sim.engine.step_index > steps + 20, what="still stepping after the failed reset")
        assert sim.engine.config == config0 and sim.loop_error is None and ros.error is None
    finally:
        sim.engine._pending_reset.clear()
    # The engine on its own: reset with bad pending values raises and keeps its state.
    eng = Engine({"beam.tip_mass": 0.05})
    for _ in range(10):
        eng.step()
    before = (dict(eng.config), eng.step_index, eng.state.copy(), eng.modal)
    eng._pending_reset["model.forcing"] = "paper"
    with pytest.raises(ParameterError, match="model.forcing"):
        eng.reset()
    assert eng.config == before[0] and eng.step_index == before[1] and eng.modal is before[3]
    assert (eng.state == before[2]).all()


def test_reset_reply_refuses_bad_pending_values(ros):
    probe = ros.probe()
    sim = start_sim(ros, **{"sim.publish_rate": 100.0, "beam.tip_mass": 0.05})
    sim.engine._pending_reset.update({"model.forcing": "paper"})  # not reachable through set_parameters
    try:
        reply = reset(probe)
        assert not reply.success and "model.forcing" in reply.message, reply.message
    finally:
        sim.engine._pending_reset.clear()


def test_live_change_accepted_beside_a_pending_dt_takes_effect(ros):
    probe = ros.probe()
    sim = start_sim(ros, **{"sim.publish_rate": 100.0})
    assert set_params(probe, {"sim.dt": 0.0005}).successful  # held for the next reset
    result = set_params(probe, {"disturbance.frequency": 1000.0})  # needs dt <= 0.785 ms
    if not result.successful:
        return  # refusing it is one way to fix this
    assert reset(probe).success
    ros.wait_for(lambda: sim.engine.dt == 0.0005 and sim.engine.config["disturbance.frequency"] == 1000.0,
                 timeout=3, what="both accepted values (sim.dt, disturbance.frequency) in the engine after the reset")


@pytest.mark.parametrize("bandwidth, dt", [(2000.0, 0.001), (150.0, 0.01)])
def test_servo_bandwidth_the_step_cannot_follow_is_refused_or_stable(bandwidth, dt):
    config = {"motion.profile": "setpoint", "stage.servo_bandwidth": bandwidth, "sim.dt": dt,
              "stage.max_acceleration": 1e4, "disturbance.amplitude": 0.0, "sim.publish_rate": 10.0}
    try:
        eng = Engine(config)
    except ParameterError:
        return  # refusing it is one way to fix this
    eng.set_reference(make_setpoint(0.0, [0.1]))
    for _ in range(int(round(3.0 / dt))):
        eng.step()
    assert abs(eng.stage_position0 - 0.1) < 1e-3 and abs(eng.stage_velocity0) < 1e-2, \
        f"stage at {eng.stage_position0:.3f} m, {eng.stage_velocity0:.1f} m/s, 3 s after a 0.1 m setpoint"


def test_wrong_type_in_a_batch_is_named_in_the_reason(ros):
    probe = ros.probe()
    start_sim(ros, **{"sim.publish_rate": 100.0})
    result = set_params(probe, {"disturbance.frequency": 20.0, "beam.length": "long"})
    assert not result.successful
    assert "beam.length" in result.reason, result.reason


def test_unattainable_realtime_factor_is_reported_as_lost_real_time(ros):
    probe = ros.probe()
    sim = start_sim(ros, **{"sim.publish_rate": 1000.0})
    assert set_params(probe, {"sim.realtime_factor": 1000.0}).successful
    try:
        ros.wait_for(lambda: sim.lost_real_time_s >= 1.0, timeout=4.0,
                     what=f"lost real time to be counted (achieved rtf {sim.achieved_realtime_factor():.1f} "
                          f"of 1000, lost_real_time {sim.lost_real_time_s:.3f} s)")
    finally:
        set_params(probe, {"sim.realtime_factor": 1.0})  # ends the long tick at the next step


# ---------------------------------------------------------------------------------------------
# time under use_sim_time
# ---------------------------------------------------------------------------------------------

def test_use_sim_time_with_a_clock_jumping_backwards(ros):
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Vector3Stamped
    from rosgraph_msgs.msg import Clock
    probe = ros.probe()
    stamps = []
    event = threading.Event()

    def on_tip(msg):
        stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        event.set()
    from rclpy.qos import QoSProfile
    probe.create_subscription(Vector3Stamped, "/tip/deflection", on_tip, QoSProfile(depth=1000))
    sim = start_sim(ros, **{"use_sim_time": True, "sim.publish_rate": 100.0})
    clock = probe.create_publisher(Clock, "/clock", 10)
    # No /clock yet: the loop runs on the wall clock all the same.
    ros.wait_for(lambda: len(stamps) >= 50, event=event, what="0.5 s of simulation without /clock")
    ros.wait_for(lambda: clock.get_subscription_count() > 0, what="the node's /clock subscription")
    wall0, sim0 = time.monotonic(), sim.now_ns
    t = 100.0
    for i in range(200):  # 2 s of an external clock at 100 Hz that jumps back by 60 s halfway
        t += -60.0 if i == 100 else 0.01
        clock.publish(Clock(clock=Time(sec=int(t), nanosec=int(round((t % 1) * 1e9)) % 10**9)))
        time.sleep(0.01)  # the publisher's pace, not a wait for the node
    ros.wait_for(lambda: sim.get_clock().now().nanoseconds < 50 * 10**9, what="the node saw the jump")
    count = len(stamps)
    ros.wait_for(lambda: len(stamps) > count + 20, event=event, what="still publishing after the jump")
    wall, simulated = time.monotonic() - wall0, (sim.now_ns - sim0) * 1e-9
    assert all(b > a for a, b in zip(stamps, stamps[1:])), "the simulation clock went backwards"
    assert simulated >= 0.9 * wall
    assert sim.loop_error is None and ros.error is None and not sim.done


# ---------------------------------------------------------------------------------------------
# floods (subprocesses; the 20 s figures come from bench/flood.py)
# ---------------------------------------------------------------------------------------------

def test_setpoint_flood_from_two_publishers_short(tmp_path):
    from mcap.reader import make_reader
    record = tmp_path / "rec"
    record.mkdir()
    result = flood.run_flood(next_domain_id(), seconds=4.0, rate=10_000.0, publishers=2, baseline=1.5,
                             after=1.5, bad_fraction=0.01, record_dir=record, work_dir=tmp_path,
                             stop_signal=signal.SIGTERM)
    print("\n", {k: result.flood.get(k) for k in ("loop_rate_pct", "max_gap_ms", "node_cpu_pct",
                                                   "node_runqueue_wait_pct", "load_1min")},
          "RSS growth", result.rss_growth_flood_mb, "publishers", [p.get("rate_hz") for p in result.publishers])
    assert result.exit_code == 0, result.node_stderr[-2000:]
    assert all(p.get("sent", 0) >= 8_000 for p in result.publishers), result.publishers  # >= 2 kHz each
    # Loose bounds: the machine is shared; RELIABILITY.md has the measured figures.
    assert result.flood["loop_rate_pct"] >= 50.0, result.flood
    assert result.after["loop_rate_pct"] >= 80.0, result.after
    assert result.flood["stamps_monotonic"] and result.after["stamps_monotonic"]
    assert result.rss_growth_flood_mb is not None and result.rss_growth_flood_mb < 20.0
    assert "Traceback" not in result.node_stderr
    # SIGTERM closed the recording: complete, nothing dropped, nothing missing.
    assert "dropped" not in result.node_stdout and "recording error" not in result.node_stdout
    with open(result.recording, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and any(m.name == "rosbag2" for m in reader.iter_metadata())
    messages, ending = stream_messages(Path(result.recording))
    assert ending == "complete"
    counts = assert_contiguous(messages)
    assert counts["/stage/setpoint"] > 100 and counts["/tip/deflection"] > 5000


# ---------------------------------------------------------------------------------------------
# faults (the installed executable as a subprocess)
# ---------------------------------------------------------------------------------------------

def test_sigkill_while_recording_loses_at_most_the_last_second(tmp_path, procs):
    domain = next_domain_id()
    out = tmp_path / "killed.mcap"
    sim = procs.spawn(sim_cmd(f"record.path:={out}"), flood.child_env(domain), "sim")
    probe = flood.Probe(domain)
    try:
        alive = lambda: sim.poll() is None  # noqa: E731
        probe.wait_for(lambda: probe.arrivals and probe.arrivals[-1][1] >= 2_700_000_000, 60,
                       "2.7 s of simulation", alive)
        last_seen = probe.arrivals[-1][1]
        sim.send_signal(signal.SIGKILL)
        sim.wait(timeout=10)
    finally:
        probe.close()
    assert sim.returncode == -signal.SIGKILL
    messages, ending = stream_messages(out)
    assert ending != "complete"  # never closed: no summary, the reader stops at the cut
    counts = assert_contiguous(messages)
    last_recorded = max(t for topic, t, _ in messages if topic == "/tip/deflection")
    lost_s = (last_seen - last_recorded) * 1e-9
    print(f"\nSIGKILL: {sum(counts.values())} messages readable, the last {lost_s:.3f} s lost")
    assert counts["/tip/deflection"] >= 1000
    assert lost_s <= 1.5, f"lost the last {lost_s:.2f} s (flush period 1 s)"


def _private_tmpfs_or_skip(mount_point: Path):
    if shutil.which("unshare") is None:
        pytest.skip("needs unshare(1) to mount a private tmpfs")
    probe = subprocess.run(["unshare", "-m", "sh", "-c", f"mount -t tmpfs -o size=64k tmpfs '{mount_point}'"],
                           capture_output=True, text=True, timeout=30)
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a private tmpfs here: {probe.stderr.strip()}")


def test_disk_full_mid_run_is_reported_and_earlier_data_kept(tmp_path, procs):
    mount_point = tmp_path / "tiny"
    mount_point.mkdir()
    _private_tmpfs_or_skip(mount_point)
    inner, copy = mount_point / "full.mcap", tmp_path / "full.mcap"
    command = " ".join(f"'{c}'" for c in sim_cmd("sim.duration:=6.0", f"record.path:={inner}"))
    script = (f"mount -t tmpfs -o size=512k tmpfs '{mount_point}' || exit 99; {command}; rc=$?; "
              f"cp '{inner}' '{copy}'; exit $rc")
    proc = procs.spawn(["unshare", "-m", "sh", "-c", script], flood.child_env(next_domain_id()), "sim")
    proc.wait(timeout=120)
    stdout, stderr = procs.output(proc)
    assert proc.returncode == 0, stderr[-2000:]
    assert "simulated 6.000 s" in stdout, stdout  # it ran to the end, publishing all along
    assert "recording stopped" in stderr and "No space left on device" in stderr, stderr[-2000:]
    assert "recording error" in stdout and "No space left on device" in stdout
    kept = int(re.search(r"kept (\d+) messages", stdout).group(1))
    messages, ending = stream_messages(copy)
    assert isinstance(ending, Exception) and type(ending).__name__ == "EndOfFile", ending  # a record boundary
    counts = assert_contiguous(messages)
    assert sum(counts.values()) == kept > 1000
    last = max(t for _, t, _ in messages) * 1e-9
    print(f"\ndisk full after {last:.2f} s of simulation: {kept} messages kept, file {copy.stat().st_size} bytes")
    assert 0.5 < last < 6.0


def test_recording_becoming_unwritable_mid_run_then_sigint(tmp_path, procs):
    domain = next_domain_id()
    out = tmp_path / "limited.mcap"
    sim = procs.spawn(sim_cmd(f"record.path:={out}"), flood.child_env(domain), "sim")
    probe = flood.Probe(domain)
    rss = flood.RssSampler(sim.pid)
    try:
        alive = lambda: sim.poll() is None  # noqa: E731
        probe.wait_for(lambda: len(probe.diagnostics) >= 2 and out.stat().st_size > 100_000, 60,
                       "the node's diagnostics and 100 kB of recording", alive)
        # The file cannot grow any more: its size limit is lowered under the running node (EFBIG).
        limit = out.stat().st_size + 64 * 1024
        resource.prlimit(sim.pid, resource.RLIMIT_FSIZE, (limit, limit))
        probe.wait_for(lambda: probe.diagnostics[-1][1].get("recording_error"), 60,
                       "the recording error in /diagnostics", alive)
        t_error = time.monotonic()
        error_text = probe.diagnostics[-1][1]["recording_error"]
        n = len(probe.diagnostics)
        probe.wait_for(lambda: len(probe.diagnostics) >= n + 2, 30, "diagnostics after the error", alive)
        after = flood.window_stats(probe, rss, t_error, time.monotonic())
        assert after["loop_rate_pct"] >= 80.0, after  # the simulation goes on without its recording
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=30)
    finally:
        rss.stop()
        probe.close()
    stdout, stderr = procs.output(sim)
    assert sim.returncode == 0, stderr[-2000:]
    assert "File too large" in error_text and str(out) in error_text, error_text
    assert "recording stopped" in stderr and "recording error" in stdout, stdout
    kept = int(re.search(r"kept (\d+) messages", stdout).group(1))
    messages, ending = stream_messages(out)
    assert type(ending).__name__ == "EndOfFile", ending  # cut back to a record boundary
    counts = assert_contiguous(messages)
    assert sum(counts.values()) == kept and out.stat().st_size <= limit
    print(f"\nsize limit hit: {kept} messages kept ({out.stat().st_size} bytes), "
          f"loop afterwards {after['loop_rate_pct']:.1f} % of real time")


SUBSCRIBER_CHILD = """
    import sys, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from visualization_msgs.msg import Marker
    rclpy.init(domain_id=int(sys.argv[1]))
    node = rclpy.create_node("vanishing_subscriber")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    got = [0]
    def on(msg):
        got[0] += 1
        if got[0] == 100:
            print("ready", flush=True)
    for cls, topic in ((Vector3Stamped, "/tip/deflection"), (PointStamped, "/tip/position"),
                       (JointState, "/joint_states"), (Float64MultiArray, "/modes"), (Marker, "/beam/marker")):
        node.create_subscription(cls, topic, on, qos)
    rclpy.spin(node)
"""


def _dropped_publications(probe: flood.Probe) -> int:
    return int(probe.diagnostics[-1][1]["dropped_publications"])


def test_vanishing_subscriber_does_not_slow_the_loop(tmp_path, procs):
    """A SIGKILLed subscriber stays matched until its lease expires (20 s); meanwhile Fast DDS
    rebuilds its dead shared-memory port on every send and a publish takes ~6× longer
    (RELIABILITY.md). Slow publishes divert publishing to its own thread (``node.Outbox``; rclpy
    releases the GIL while publishing), so the physics loop keeps real time; the live streams shed
    their oldest messages (counted, WARN in diagnostics) with bounded latency, and recover after
    the lease."""
    domain = next_domain_id()
    env = flood.child_env(domain)
    sim = procs.spawn(sim_cmd(), env, "sim")
    probe = flood.Probe(domain)
    rss = flood.RssSampler(sim.pid)
    try:
        alive = lambda: sim.poll() is None  # noqa: E731
        sub = procs.spawn([sys.executable, "-c", textwrap.dedent(SUBSCRIBER_CHILD), str(domain)], env, "sub",
                          stdout=subprocess.PIPE, text=True)
        assert sub.stdout.readline().strip() == "ready"
        n = len(probe.diagnostics)
        t0 = time.monotonic()
        probe.wait_for(lambda: len(probe.diagnostics) >= n + 2, 60, "2 s with the subscriber", alive)
        before = flood.window_stats(probe, rss, t0, time.monotonic())
        dropped0 = _dropped_publications(probe)
        sub.send_signal(signal.SIGKILL)
        sub.wait(timeout=10)
        t_kill = time.monotonic()
        lost0 = float(probe.diagnostics[-1][1]["lost_real_time [s]"])
        n = len(probe.diagnostics)
        probe.wait_for(lambda: len(probe.diagnostics) >= n + 6, 60, "6 diagnostics after the kill", alive)
        after = flood.window_stats(probe, rss, t_kill + 1.0, time.monotonic())
        shed = _dropped_publications(probe) - dropped0
        warned = any("dropped" in d.get("_message", "") for _, d in probe.diagnostics[n:]) if shed else True
        # Recovery: once the dead participant's lease expires, a 2 s window with no new drops.
        recovered, t_recovered = None, None
        deadline = time.monotonic() + 45.0
        while recovered is None and time.monotonic() < deadline:
            n, d0, t1 = len(probe.diagnostics), _dropped_publications(probe), time.monotonic()
            probe.wait_for(lambda: len(probe.diagnostics) >= n + 2, 30, "diagnostics while recovering", alive)
            window = flood.window_stats(probe, rss, t1, time.monotonic())
            if _dropped_publications(probe) == d0 and window.get("loop_rate_pct", 0.0) >= 95.0:
                recovered, t_recovered = window, time.monotonic() - t_kill
        sim.send_signal(signal.SIGTERM)
        sim.wait(timeout=30)
    finally:
        rss.stop()
        probe.close()
    assert sim.returncode == 0
    lost = after["diag_lost_real_time_s"] - lost0
    print(f"\nsubscriber SIGKILLed: node CPU {before['node_cpu_pct']:.0f} % -> {after['node_cpu_pct']:.0f} %, "
          f"simulated/real {after['diag_rtf_min']:.4f} (min), {lost:.2f} s lost; stream {after['published_per_s']:.0f}/s "
          f"(of 1000), p99 lateness {after['lateness_p99_ms']:.1f} ms, {shed} publications dropped; "
          f"recovered after {t_recovered and round(t_recovered, 1)} s "
          f"(CPU {recovered and round(recovered['node_cpu_pct'])} %)")
    # Before the fix: the loop at 59–83 % of real time, 0.4–6.7 s lost (RELIABILITY.md, bug 6).
    assert lost <= 0.1 and after["diag_rtf_min"] >= 0.9, "the physics loop fell behind real time"
    assert after["published_per_s"] >= 200.0 and after["lateness_p99_ms"] <= 250.0, "the live stream stalled"
    assert after["missed_by_probe"] <= shed, "messages missed that the node did not count as dropped"
    assert warned, "drops not reported in diagnostics"
    assert recovered is not None, "the streams did not recover after the dead subscriber's lease"
    assert recovered["node_cpu_pct"] <= 1.5 * before["node_cpu_pct"] + 5.0


def test_children_use_private_domains_and_localhost_discovery(ros):
    env = flood.child_env(next_domain_id())
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" == os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]
    assert 1 <= int(env["ROS_DOMAIN_ID"]) <= 200 and 1 <= ros.domain_id <= 200  # never the default 0
    assert ros.context.get_domain_id() == ros.domain_id


def test_integer_for_a_double_parameter_is_accepted_as_its_value(ros):
    """`ros2 param set /ftrm_sim disturbance.frequency 30` sends an integer: it must work."""
    probe = ros.probe()
    sim = start_sim(ros, **{"sim.publish_rate": 100.0})
    assert set_params(probe, {"disturbance.frequency": 30}).successful
    ros.wait_for(lambda: sim.engine.config["disturbance.frequency"] == 30.0, what="applied")
    assert isinstance(sim.engine.config["disturbance.frequency"], float)
