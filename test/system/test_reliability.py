"""Reliability (issue 6): hostile parameters, time under use_sim_time, floods and faults.

- Hostile parameters (in-process node): every parameter set to wrong types, out-of-range, NaN and
  huge values, singly and in atomic batches mixing good and bad; a reset with bad pending values;
  configurations the engine refuses (a servo the step cannot follow, a live value that the
  current sim.dt cannot resolve while a finer dt waits for the reset), each with the reason.
- Time: use_sim_time with a /clock that jumps backwards.
- Flood (subprocesses, ``ftrm_ros.testing.run_flood`` in short): setpoints from two publisher
  processes at 10 kHz against the node at 1 kHz, checked for function only (exit code, increasing
  stamps, a complete recording holding every message the node counted).
- Faults (the installed ``sim`` executable as a subprocess): SIGKILL while recording, the disk
  filling up mid-run (a 512 kB tmpfs in a private mount namespace), the recording file becoming
  unwritable mid-run (its size limit lowered under the running node with prlimit, then SIGINT), a
  subscriber that is SIGKILLed (then SIGTERM); SIGTERM also ends the flood, with a complete file.

No assertion here is on a wall-clock quantity (rate, latency, CPU share, real-time factor): the
speed targets of these scenarios (loop rate under the flood, data lost at SIGKILL, the loop and
the stream while a dead subscriber stays matched, the stall of an oversized message) are checked
by ``bench/flood.py --check`` and ``bench/bench_faults.py --check``; RELIABILITY.md has the figures.

The bugs this issue found are fixed (RELIABILITY.md, "Bugs found"); there is no ``xfail`` test
left: each bug's test here asserts the fixed behaviour, and fails if the bug comes back.

Isolation: every test uses its own domain id (``conftest.next_domain_id``) with localhost
discovery, starts its processes in their own process group and kills that group in ``finally``;
the ``procs`` fixture then checks that none of them is left.
"""
from __future__ import annotations

import math
import os
import random
import re
import resource
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import MAX_DOMAIN_ID, next_domain_id, start_sim

from ftrm_ros import testing
from ftrm_ros.model.errors import ParameterError
from ftrm_ros.sim.engine import Engine
from ftrm_ros.sim.parameters import SPEC_BY_NAME, SPECS
from ftrm_ros.sim.reference import make_setpoint
from ftrm_ros.testing import stream_messages

#: Waits for a subprocess node (start-up, diagnostics) are generous: other jobs load the machine.
WAIT_S = 30.0


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------

def call(client, request, timeout=WAIT_S):
    assert client.wait_for_service(timeout_sec=timeout), f"service {client.srv_name} not available"
    future = client.call_async(request)
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    assert done.wait(timeout), "no answer"
    return future.result()


def set_params(probe, params: dict, timeout=WAIT_S):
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
            proc = testing.spawn(cmd, env, stdout=kwargs.pop("stdout", out), stderr=err, **kwargs)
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
            testing.kill_group(proc)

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


sim_cmd = testing.sim_command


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
    ros.wait_for(lambda: sim.engine.step_index > steps + 50, what="still stepping", timeout=WAIT_S)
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

            def applied(batch=batch):
                eng = sim.engine
                return all((eng.config if SPEC_BY_NAME[n].applies == "live" else eng.pending_reset).get(n) == v
                           for n, v in batch.items())
            ros.wait_for(applied, what=f"batch {batch} applied at a step boundary", timeout=WAIT_S)
        if i % 10 == 9:
            reply = reset(probe)
            assert reply.success, reply.message
            counts["resets"] += 1
            ros.wait_for(lambda: not sim.engine.pending_reset, what="reset applied", timeout=WAIT_S)
            values = parameter_values(sim)
            assert all(sim.engine.config[n] == values[n] for n in GOOD), "engine and parameters disagree"
    assert counts["accepted"] >= 10 and counts["refused"] >= 10, counts
    steps = sim.engine.step_index
    ros.wait_for(lambda: sim.engine.step_index > steps + 20, what="still stepping", timeout=WAIT_S)
    assert sim.loop_error is None and ros.error is None and math.isfinite(sim.engine.tip_deflection)
    print(f"\nbatches: {counts}")


def test_reset_with_bad_pending_values_never_crashes_the_node(ros):
    from rcl_interfaces.msg import Log

    from ftrm_ros.ros.node import NODE_NAME
    probe = ros.probe()
    sim = start_sim(ros, **{"sim.publish_rate": 100.0})
    assert set_params(probe, {"beam.tip_mass": 0.05}).successful
    paper = set_params(probe, {"model.forcing": "paper"})  # the printed model has no tip mass
    assert not paper.successful and "tip" in paper.reason and "model.forcing" in paper.reason
    assert reset(probe).success
    ros.wait_for(lambda: sim.engine.modal.beam.tip_mass == 0.05, timeout=WAIT_S, what="reset applied")
    # Pending values that cannot build together cannot be set (above); put them in directly, as a
    # bug elsewhere might: the reset must not crash the node, keeps the state, and says why.
    logs, event = [], threading.Event()
    rosout = probe.create_subscription(Log, "/rosout", lambda m: (logs.append(m.msg), event.set()), 100)
    ros.wait_for(lambda: testing.subscription_matched(probe, rosout, NODE_NAME), timeout=WAIT_S,
                 what=f"the probe's /rosout subscription to match every /rosout publisher, {NODE_NAME}'s among them")
    config0 = dict(sim.engine.config)
    sim.engine._pending_reset.update({"model.forcing": "paper"})
    try:
        reset(probe)  # the reply: see test_reset_reply_refuses_bad_pending_values
        ros.wait_for(lambda: any("reset" in m and "model.forcing" in m for m in logs), timeout=WAIT_S, event=event,
                     what="the reset failure reported on /rosout")
        steps = sim.engine.step_index
        ros.wait_for(lambda: sim.engine.step_index > steps + 20, timeout=WAIT_S,
                     what="still stepping after the failed reset")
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


#: ε = 1000 rad/s needs dt <= 2π / (8 · 1000) = 0.785 ms; 1 ms runs now, 0.5 ms waits for a reset.
FINE_DT, FAST_EPS = 0.0005, 1000.0
RESOLVE_RULE = (rf"disturbance\.frequency = 1000\.0 is not allowed: must be <= {re.escape(f'{math.pi / 4e-3:.6g}')} "
                r"rad/s to be resolved by sim\.dt = 0\.001 s \(8 steps a period\); the live value applies now, "
                r"sim\.dt = 0\.0005 only at the next reset")


def test_live_change_beside_a_pending_dt_is_refused_until_the_reset(ros):
    """Bug 2 (a live value accepted beside a pending sim.dt, then dropped at the step boundary) was
    fixed by refusing it: a live value applies at once, so the *running* dt must resolve it. The
    refusal names the parameter, the rule, the running dt and the pending one. After the reset the
    same value is accepted and the disturbance runs at it."""
    probe = ros.probe()
    sim = start_sim(ros, **{"sim.publish_rate": 100.0})
    assert set_params(probe, {"sim.dt": FINE_DT}).successful  # held for the next reset
    result = set_params(probe, {"disturbance.frequency": FAST_EPS})
    assert not result.successful, "accepted a frequency that the running sim.dt = 1 ms cannot resolve"
    assert re.search(RESOLVE_RULE, result.reason), result.reason
    ros.wait_for(lambda: sim.engine.pending_reset == {"sim.dt": FINE_DT}, timeout=WAIT_S,
                 what="sim.dt = 0.5 ms pending in the engine (applied at a step boundary)")
    assert sim.get_parameter("disturbance.frequency").value == 15.0
    assert sim.engine.config["disturbance.frequency"] == 15.0
    assert reset(probe).success
    ros.wait_for(lambda: sim.engine.dt == FINE_DT and not sim.engine.pending_reset, timeout=WAIT_S,
                 what="sim.dt = 0.5 ms in the engine after the reset")
    # The accepted configuration behaves: the value is taken, applied at a step boundary, and the
    # disturbance's stepper and margins are built for it.
    assert set_params(probe, {"disturbance.frequency": FAST_EPS}).successful
    ros.wait_for(lambda: sim.engine.harmonics[0][1] == FAST_EPS, timeout=WAIT_S,
                 what="ε = 1000 rad/s in the engine's disturbance")
    assert sim.engine.config["disturbance.frequency"] == FAST_EPS == sim.get_parameter("disturbance.frequency").value
    steps = sim.engine.step_index
    ros.wait_for(lambda: sim.engine.step_index > steps + 50, timeout=WAIT_S, what="stepping at ε = 1000 rad/s")
    assert sim.loop_error is None and ros.error is None and math.isfinite(sim.engine.tip_deflection)


def test_engine_refuses_a_live_value_the_running_dt_cannot_resolve():
    eng = Engine({"disturbance.amplitude": 0.001})
    assert eng.apply({"sim.dt": FINE_DT}) == ["sim.dt"]
    for batch in ({"disturbance.frequency": FAST_EPS}, {"sim.dt": FINE_DT, "disturbance.frequency": FAST_EPS}):
        with pytest.raises(ParameterError, match=RESOLVE_RULE) as info:
            eng.apply(batch)
        assert info.value.name == "disturbance.frequency" and info.value.value == FAST_EPS
        assert eng.config["disturbance.frequency"] == 15.0 and eng.pending_reset == {"sim.dt": FINE_DT}
    eng.reset()
    assert eng.dt == FINE_DT and eng.apply({"disturbance.frequency": FAST_EPS}) == []
    assert eng.harmonics[0][1] == FAST_EPS
    # Without a pending dt the refusal says no more than the rule.
    with pytest.raises(ParameterError, match=r"resolved by sim\.dt = 0\.001 s \(8 steps a period\)$"):
        Engine().apply({"disturbance.frequency": FAST_EPS})


def servo_spectral_radius(x: float) -> float:
    """Spectral radius of the stage servo's step map for ω_s dt = x: error e and velocity v under
    s̈ = −ω_s² e − 2ω_s v held over a step (the engine's law, docs/model.md), in units dt = 1."""
    m = np.array([[1.0 - 0.5 * x * x, 1.0 - x], [-x * x, 1.0 - 2.0 * x]])
    return float(max(abs(np.linalg.eigvals(m))))


def servo_config(bandwidth: float, dt: float) -> dict:
    return {"motion.profile": "setpoint", "stage.servo_bandwidth": bandwidth, "sim.dt": dt,
            "stage.max_acceleration": 1e4, "disturbance.amplitude": 0.0, "sim.publish_rate": 10.0}


@pytest.mark.parametrize("bandwidth, dt", [(2000.0, 0.001), (150.0, 0.01)])
def test_servo_bandwidth_the_step_cannot_follow_is_refused_with_the_reason(bandwidth, dt):
    """Bug 3: ω_s dt >= 1 made the servo diverge. The cross rule ω_s dt <= 0.5 refuses these (whose
    step maps have a spectral radius above 1, computed here independently) at construction and
    as a live change, naming the parameter, the limit for this dt and why."""
    assert servo_spectral_radius(bandwidth * dt) > 1.0  # the configuration would indeed diverge
    rule = (rf"^stage\.servo_bandwidth = {re.escape(repr(bandwidth))} is not allowed: must be <= "
            rf"{re.escape(f'{0.5 / dt:g}')} rad/s for sim\.dt = {re.escape(f'{dt:g}')} s \(the explicit servo "
            r"step is unstable beyond ω_s dt ~ 1\)")
    with pytest.raises(ParameterError, match=rule) as info:
        Engine(servo_config(bandwidth, dt))
    assert info.value.name == "stage.servo_bandwidth"
    eng = Engine(servo_config(0.5 / dt, dt))
    with pytest.raises(ParameterError, match=rule):
        eng.apply({"stage.servo_bandwidth": bandwidth})
    assert eng.config["stage.servo_bandwidth"] == 0.5 / dt
    with pytest.raises(ParameterError, match=r"^stage\.servo_bandwidth = .* must be <= "):
        Engine(servo_config(math.nextafter(0.5 / dt, math.inf), dt))  # the limit is sharp


@pytest.mark.parametrize("bandwidth, dt", [(500.0, 0.001), (50.0, 0.01), (60.0, 0.001)])
def test_accepted_servo_bandwidth_tracks_a_setpoint_step(bandwidth, dt):
    """At and below the limit ω_s dt = 0.5 the servo converges: the engine's stage follows an
    independent iteration of the held-acceleration law (with the acceleration limit) step by step
    and settles on a 0.1 m setpoint."""
    assert servo_spectral_radius(bandwidth * dt) < 1.0
    cfg = servo_config(bandwidth, dt)
    eng = Engine(cfg)
    eng.set_reference(make_setpoint(0.0, [0.1]))
    s = v = 0.0
    for k in range(int(round(3.0 / dt))):
        eng.step()
        acc = min(max(2.0 * bandwidth * (0.0 - v) + bandwidth**2 * (0.1 - s), -1e4), 1e4)
        s, v = s + v * dt + 0.5 * acc * dt * dt, v + acc * dt
        assert eng.stage_position0 == pytest.approx(s, rel=1e-9, abs=1e-12), f"step {k + 1}"
        assert eng.stage_velocity0 == pytest.approx(v, rel=1e-9, abs=1e-12), f"step {k + 1}"
    assert abs(eng.stage_position0 - 0.1) < 1e-6 and abs(eng.stage_velocity0) < 1e-5, \
        f"stage at {eng.stage_position0:.6f} m, {eng.stage_velocity0:.2e} m/s, 3 s after a 0.1 m setpoint"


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
        ros.wait_for(lambda: sim.lost_real_time_s >= 1.0, timeout=WAIT_S,
                     what=f"lost real time to be counted (achieved rtf {sim.achieved_realtime_factor():.1f} "
                          f"of 1000, lost_real_time {sim.lost_real_time_s:.3f} s)")
    finally:
        set_params(probe, {"sim.realtime_factor": 1.0})  # ends the long tick at the next step


# ---------------------------------------------------------------------------------------------
# time under use_sim_time
# ---------------------------------------------------------------------------------------------

def test_use_sim_time_with_a_clock_jumping_backwards(ros):
    """The node's loop runs on the wall clock whatever /clock says: with /clock jumping back by
    60 s its stamps keep increasing and it keeps publishing (its real-time factor meanwhile:
    ``bench/bench_faults.py clock_jump``)."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    probe = ros.probe()
    stamps = []
    event = threading.Event()

    def on_tip(msg):
        stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        event.set()
    probe.create_subscription(Vector3Stamped, "/tip/deflection", on_tip, QoSProfile(depth=1000))
    sim = start_sim(ros, **{"use_sim_time": True, "sim.publish_rate": 100.0})
    clock = probe.create_publisher(Clock, "/clock", 10)
    # No /clock yet: the loop runs on the wall clock all the same.
    ros.wait_for(lambda: len(stamps) >= 50, timeout=WAIT_S, event=event, what="0.5 s of simulation without /clock")
    ros.wait_for(lambda: clock.get_subscription_count() > 0 and sim.count_publishers("/clock") > 0,
                 timeout=WAIT_S, what="the node's /clock subscription matched")
    t = 100.0
    for i in range(200):  # 2 s of an external clock at 100 Hz that jumps back by 60 s halfway
        t += -60.0 if i == 100 else 0.01
        clock.publish(Clock(clock=Time(sec=int(t), nanosec=int(round((t % 1) * 1e9)) % 10**9)))
        time.sleep(0.01)  # the publisher's pace, not a wait for the node
    ros.wait_for(lambda: sim.get_clock().now().nanoseconds < 50 * 10**9, timeout=WAIT_S, what="the node saw the jump")
    count = len(stamps)
    ros.wait_for(lambda: len(stamps) > count + 20, timeout=WAIT_S, event=event, what="still publishing after the jump")
    assert all(b > a for a, b in zip(stamps, stamps[1:])), "the simulation clock went backwards"
    assert sim.loop_error is None and ros.error is None and not sim.done


# ---------------------------------------------------------------------------------------------
# floods (subprocesses; the rate and memory targets: bench/flood.py --check)
# ---------------------------------------------------------------------------------------------

def recorded_count(stdout: str) -> int:
    """The node's own count of recorded messages, from its summary."""
    match = re.search(r"recorded (\d+) messages", stdout)
    assert match, f"no 'recorded N messages' in the node's summary:\n{stdout[-2000:]}"
    return int(match.group(1))


def test_setpoint_flood_from_two_publishers_short(tmp_path):
    from mcap.reader import make_reader
    record = tmp_path / "rec"
    record.mkdir()
    result = testing.run_flood(next_domain_id(), seconds=4.0, rate=10_000.0, publishers=2, baseline=1.5,
                               after=1.5, bad_fraction=0.01, record_dir=record, work_dir=tmp_path,
                               stop_signal=signal.SIGTERM, startup_timeout=2 * WAIT_S)
    print("\n", {k: result.flood.get(k) for k in ("loop_rate_pct", "max_gap_ms", "node_cpu_pct",
                                                   "node_runqueue_wait_pct", "load_1min")},
          "RSS growth", result.rss_growth_flood_mb, "publishers", [p.get("rate_hz") for p in result.publishers])
    assert result.exit_code == 0, result.node_stderr[-2000:]
    assert "Traceback" not in result.node_stderr, result.node_stderr[-2000:]
    assert len(result.publishers) == 2 and all(p.get("sent", 0) > 0 for p in result.publishers), result.publishers
    for name, window in (("during", result.flood), ("after", result.after)):
        assert window.get("received", 0) >= 2, f"fewer than 2 tip deflections arrived {name} the flood: {window}"
        assert window["stamps_monotonic"], f"the stamps went backwards {name} the flood"
    # SIGTERM closed the recording: complete, nothing dropped, nothing missing, every message counted.
    assert "dropped" not in result.node_stdout and "recording error" not in result.node_stdout, result.node_stdout
    recorded = recorded_count(result.node_stdout)
    assert result.recording is not None, f"no .mcap file in {record}"
    with open(result.recording, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and any(m.name == "rosbag2" for m in reader.iter_metadata())
        assert summary.statistics.message_count == recorded
    messages, ending = stream_messages(Path(result.recording))
    assert ending == "complete", ending
    counts = assert_contiguous(messages)
    assert sum(counts.values()) == recorded, (counts, recorded)
    assert counts.get("/stage/setpoint", 0) > 0 and counts.get("/tip/deflection", 0) > 0, counts


# ---------------------------------------------------------------------------------------------
# faults (the installed executable as a subprocess; the timing targets: bench/bench_faults.py)
# ---------------------------------------------------------------------------------------------

class GrowingFile:
    """What a streaming reader gets from a file being written, re-read only when its size changed."""

    def __init__(self, path: Path):
        self.path, self._size, self.messages = path, -1, []

    def count(self, topic: str) -> int:
        try:
            size = self.path.stat().st_size
        except FileNotFoundError:
            return 0
        if size != self._size:
            self._size = size
            self.messages, _ = stream_messages(self.path)
        return sum(1 for t, _, _ in self.messages if t == topic)


def test_sigkill_while_recording_keeps_what_was_flushed(tmp_path, procs):
    """SIGKILL leaves a file without its summary; a streaming reader still gets every message that
    had been flushed before the kill, with no gap (how much of the end is lost: ``bench_faults.py
    sigkill``)."""
    domain = next_domain_id()
    out = tmp_path / "killed.mcap"
    sim = procs.spawn(sim_cmd(f"record.path:={out}"), testing.child_env(domain), "sim")
    probe = testing.Probe(domain)
    watch = GrowingFile(out)
    try:
        alive = lambda: sim.poll() is None  # noqa: E731
        probe.wait_for(lambda: watch.count("/tip/deflection") >= 100, 2 * WAIT_S,
                       "100 tip deflections flushed to the file", alive)
        flushed = watch.count("/tip/deflection")
        sim.send_signal(signal.SIGKILL)
        sim.wait(timeout=WAIT_S)
    finally:
        probe.close()
    assert sim.returncode == -signal.SIGKILL
    messages, ending = stream_messages(out)
    assert ending != "complete"  # never closed: no summary, the reader stops at the cut
    counts = assert_contiguous(messages)
    assert counts["/tip/deflection"] >= flushed, "messages flushed before the kill are no longer readable"
    print(f"\nSIGKILL: {sum(counts.values())} messages readable ({flushed} tip deflections flushed before the kill)")


def _private_tmpfs_or_skip(mount_point: Path):
    if shutil.which("unshare") is None:
        pytest.skip("needs unshare(1) to mount a private tmpfs")
    probe = subprocess.run(["unshare", "-m", "sh", "-c", f"mount -t tmpfs -o size=64k tmpfs '{mount_point}'"],
                           capture_output=True, text=True, timeout=WAIT_S)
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
    proc = procs.spawn(["unshare", "-m", "sh", "-c", script], testing.child_env(next_domain_id()), "sim")
    proc.wait(timeout=120)
    stdout, stderr = procs.output(proc)
    assert proc.returncode == 0, stderr[-2000:]
    assert "simulated 6.000 s" in stdout, stdout  # it ran to the end, publishing all along
    assert "recording stopped" in stderr and "No space left on device" in stderr, stderr[-2000:]
    assert "recording error" in stdout and "No space left on device" in stdout
    match = re.search(r"kept (\d+) messages", stdout)
    assert match, stdout
    kept = int(match.group(1))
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
    sim = procs.spawn(sim_cmd(f"record.path:={out}"), testing.child_env(domain), "sim")
    probe = testing.Probe(domain)
    try:
        alive = lambda: sim.poll() is None  # noqa: E731
        probe.wait_for(lambda: len(probe.diagnostics) >= 2 and out.stat().st_size > 100_000, 2 * WAIT_S,
                       "the node's diagnostics and 100 kB of recording", alive)
        # The file cannot grow any more: its size limit is lowered under the running node (EFBIG).
        limit = out.stat().st_size + 64 * 1024
        resource.prlimit(sim.pid, resource.RLIMIT_FSIZE, (limit, limit))
        probe.wait_for(lambda: probe.last_diagnostic("recording_error"), 2 * WAIT_S,
                       "the recording error in /diagnostics", alive)
        error_text = probe.last_diagnostic("recording_error")
        # The simulation goes on without its recording: more diagnostics, more tip deflections.
        n, arrived = len(probe.diagnostics), len(probe.arrivals)
        probe.wait_for(lambda: len(probe.diagnostics) >= n + 2 and len(probe.arrivals) >= arrived + 200, WAIT_S,
                       "diagnostics and 200 tip deflections after the error", alive)
        stamps = [s for _, s, _ in probe.arrivals[arrived:]]
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=WAIT_S)
    finally:
        probe.close()
    assert all(b > a for a, b in zip(stamps, stamps[1:])), "the stamps went backwards after the error"
    stdout, stderr = procs.output(sim)
    assert sim.returncode == 0, stderr[-2000:]
    assert "File too large" in error_text and str(out) in error_text, error_text
    assert "recording stopped" in stderr and "recording error" in stdout, stdout
    match = re.search(r"kept (\d+) messages", stdout)
    assert match, stdout
    kept = int(match.group(1))
    messages, ending = stream_messages(out)
    assert type(ending).__name__ == "EndOfFile", ending  # cut back to a record boundary
    counts = assert_contiguous(messages)
    assert sum(counts.values()) == kept and out.stat().st_size <= limit
    print(f"\nsize limit hit: {kept} messages kept ({out.stat().st_size} bytes)")


def _dropped_publications(probe: testing.Probe) -> int:
    return int(probe.last_diagnostic("dropped_publications"))


#: A participant that announces a 5 s lease (Fast DDS's default: 20 s): a SIGKILLed one leaves
#: the graph after ~5 s (measured here: 3.0 s with a 3 s lease).
SHORT_LEASE_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="short_lease" is_default_profile="true">
    <rtps><builtin><discovery_config>
      <leaseDuration><sec>5</sec></leaseDuration>
      <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
    </discovery_config></builtin></rtps>
  </participant>
</profiles>
"""


def test_vanishing_subscriber_is_counted_and_recovered_from(tmp_path, procs):
    """A SIGKILLed subscriber stays matched until its lease expires (20 s); meanwhile Fast DDS
    rebuilds its dead shared-memory port on every send and a publish takes ~6× longer
    (RELIABILITY.md, bug 6). Slow publishes divert publishing to its own thread (``ftrm_ros.ros.outbox.Outbox``),
    whose live streams shed their oldest messages. Here, for function: the node keeps running and
    publishing, every tip deflection the probe missed was counted as shed, the shedding is
    reported in diagnostics, and once the dead subscriber has left the graph (its lease, waited
    for) the streams recover (two diagnostics with nothing shed, waited for). The subscriber
    announces a 5 s lease (a Fast DDS XML profile for that child only: ``SHORT_LEASE_XML``), so
    the stall lasts 5 s instead of 20; the node runs with the defaults. The loop's real-time
    factor, the stream's rate and lateness and the CPU after recovery, with the 20 s default:
    ``bench/bench_faults.py vanishing_subscriber --check``."""
    domain = next_domain_id()
    env = testing.child_env(domain)
    sim = procs.spawn(sim_cmd(), env, "sim")
    probe = testing.Probe(domain)
    profile = tmp_path / "short_lease.xml"
    profile.write_text(SHORT_LEASE_XML)
    sub_env = {**env, "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile), "FASTDDS_DEFAULT_PROFILES_FILE": str(profile)}
    try:
        alive = lambda: sim.poll() is None  # noqa: E731
        sub = procs.spawn([sys.executable, "-m", "ftrm_ros.testing", "subscriber", str(domain)], sub_env, "sub",
                          stdout=subprocess.PIPE, text=True)
        testing.LineReader(sub.stdout).wait_for(lambda line: line == "ready", 2 * WAIT_S,
                                                "the subscriber's 'ready' (its 100th message)")
        probe.wait_for(lambda: probe.node.count_subscribers("/tip/deflection") == 2, WAIT_S,
                       "the probe to see both /tip/deflection subscriptions (its own, the child's)", alive)
        n = len(probe.diagnostics)
        probe.wait_for(lambda: len(probe.diagnostics) >= n + 2, WAIT_S, "2 diagnostics with the subscriber", alive)
        dropped0 = _dropped_publications(probe)
        sub.send_signal(signal.SIGKILL)
        sub.wait(timeout=WAIT_S)
        t_kill = time.monotonic()
        n = len(probe.diagnostics)
        probe.wait_for(lambda: len(probe.diagnostics) >= n + 6, 2 * WAIT_S, "6 diagnostics after the kill", alive)
        after = testing.window_stats(probe, None, t_kill + 1.0, time.monotonic())
        shed = _dropped_publications(probe) - dropped0
        warned = any("dropped" in d.get("_message", "") for _, d in probe.diagnostics[n:])
        # Recovery: the dead participant leaves the graph when its lease expires (waited for);
        # after that, two diagnostics with nothing new shed.
        probe.wait_for(lambda: probe.node.count_subscribers("/tip/deflection") == 1, 3 * WAIT_S,
                       "the dead subscriber to leave the graph (its lease expiring)", alive)
        t_left = time.monotonic() - t_kill
        recovered = False
        deadline = time.monotonic() + WAIT_S
        while not recovered and time.monotonic() < deadline:
            n, d0 = len(probe.diagnostics), _dropped_publications(probe)
            probe.wait_for(lambda n=n: len(probe.diagnostics) >= n + 2, WAIT_S, "diagnostics while recovering", alive)
            recovered = _dropped_publications(probe) == d0
        sim.send_signal(signal.SIGTERM)
        sim.wait(timeout=WAIT_S)
    finally:
        probe.close()
    assert sim.returncode == 0
    print(f"\nsubscriber SIGKILLed: {shed} publications shed, probe missed {after.get('missed_by_probe')} "
          f"tip deflections; it left the graph after {t_left:.1f} s; recovered {recovered}")
    assert after["received"] >= 2, f"fewer than 2 tip deflections arrived after the kill: {after}"
    assert after["stamps_monotonic"], "the stamps went backwards after the kill"
    assert after["missed_by_probe"] <= shed, "messages missed that the node did not count as dropped"
    assert warned or shed == 0, f"{shed} publications shed but no diagnostics said 'dropped'"
    assert recovered, f"still shedding {WAIT_S:g} s after the dead subscriber left the graph: no recovery"


def test_children_use_private_domains_and_localhost_discovery(ros):
    env = testing.child_env(next_domain_id())
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" == os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]
    assert 1 <= int(env["ROS_DOMAIN_ID"]) <= MAX_DOMAIN_ID and 1 <= ros.domain_id <= MAX_DOMAIN_ID  # never 0
    assert ros.context.get_domain_id() == ros.domain_id


def test_integer_for_a_double_parameter_is_accepted_as_its_value(ros):
    """`ros2 param set /ftrm_sim disturbance.frequency 30` sends an integer: it must work."""
    probe = ros.probe()
    sim = start_sim(ros, **{"sim.publish_rate": 100.0})
    assert set_params(probe, {"disturbance.frequency": 30}).successful
    ros.wait_for(lambda: sim.engine.config["disturbance.frequency"] == 30.0, timeout=WAIT_S, what="applied")
    assert isinstance(sim.engine.config["disturbance.frequency"], float)
