"""Hostile input messages (issue 6): stage/setpoint and stage/trajectory fuzzed.

Two levels:

- the engine's validation (``make_setpoint``, ``make_trajectory``, ``reference_from_message``,
  which the node calls for every message) under hypothesis at high example counts, with random and
  adversarial values: NaN, ±inf, subnormals, 1e300, limits and their neighbours, empty and
  oversized arrays, wrong joint names, times going backwards; accepted references are tracked
  by the engine and must keep every output finite;
- a live node (in-process, own domain) fed a few hundred such messages through DDS: it never dies,
  never publishes a non-finite value, counts every rejection, and logs rate-limited warnings that
  say why (at most one a second by the node's own log stamps).

A trajectory of 10^6 points: through the engine function here; through a node subprocess in
``bench/flood.py --huge-trajectory 1000000`` (refused on its byte length, see RELIABILITY.md);
a smaller oversized one goes through the in-process node below.

No assertion here is on a wall-clock quantity: whether the node keeps real time under these
inputs, and how long an oversized message holds its executor, is measured by
``bench/bench_faults.py --check`` (scenarios ``hostile_messages`` and ``oversized_trajectory``).
"""
from __future__ import annotations

import copy
import functools
import math
import random
import re
import threading
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import call_service, start_sim
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ftrm_ros.sim.engine import Engine
from ftrm_ros.sim.reference import (
    MAX_ACCELERATION,
    MAX_POSITION,
    MAX_TRAJECTORY_DURATION,
    MAX_TRAJECTORY_POINTS,
    MAX_VELOCITY,
    SETPOINT_HORIZON_S,
    InputError,
    make_trajectory,
    reference_from_message,
)
from ftrm_ros.testing import hostile_messages, special_floats, subscription_matched, trajectory_cdr

#: Generous: other jobs load the machine.
WAIT_S = 30.0

# ---------------------------------------------------------------------------------------------
# adversarial values
# ---------------------------------------------------------------------------------------------

SPECIAL = special_floats()
floats = st.one_of(st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True),
                   st.floats(-2 * MAX_POSITION, 2 * MAX_POSITION))
arrays = st.lists(floats, max_size=4)
NAMES = ["stage", "x", "", "Stage", "stage ", "joint_1", "ステージ", "stage\x00"]
durations = st.tuples(st.one_of(st.integers(-3, 3), st.sampled_from([-2**31, 2**31 - 1, 100_000, 100_001])),
                      st.one_of(st.integers(0, 999_999_999), st.sampled_from([0, 1, 999_999_999, 2**32 - 1])))


def finite(*values) -> bool:
    return all(math.isfinite(v) for v in values)


def setpoint_ok(pos, vel, acc) -> bool:
    """The rule as specified: one position, at most one velocity/acceleration, finite, bounded."""
    return (len(pos) == 1 and len(vel) <= 1 and len(acc) <= 1 and finite(*pos, *vel, *acc)
            and abs(pos[0]) <= MAX_POSITION and all(abs(v) <= MAX_VELOCITY for v in vel)
            and all(abs(a) <= MAX_ACCELERATION for a in acc))


def check_reference(ref, points: int) -> None:
    assert ref.times.shape == ref.positions.shape == (points,)
    assert np.all(np.isfinite(ref.times)) and np.all(np.diff(ref.times) > 0)
    assert np.all(np.isfinite(ref.positions)) and np.abs(ref.positions).max() <= MAX_POSITION
    for extra, limit in ((ref.velocities, MAX_VELOCITY), (ref.accelerations, MAX_ACCELERATION)):
        if extra is not None:
            assert extra.shape == (points,) and np.all(np.isfinite(extra)) and np.abs(extra).max() <= limit
    grid = [ref.times[0] - 1.0, *ref.times, ref.times[-1] + 1.0,
            *((ref.times[:-1] + ref.times[1:]) / 2), *(ref.times[:-1] + 1e-9)]
    for t in grid:
        r, rd, rdd = ref.at(float(t))
        assert finite(r, rd, rdd), (t, r, rd, rdd)
        if points == 1:  # a setpoint's feed-forward is extrapolated for SETPOINT_HORIZON_S only
            v = 0.0 if ref.velocities is None else abs(ref.velocities[0])
            a = 0.0 if ref.accelerations is None else abs(ref.accelerations[0])
            reach = v * SETPOINT_HORIZON_S + 0.5 * a * SETPOINT_HORIZON_S**2
            assert abs(r - ref.positions[0]) <= reach + 1e-9
        elif ref.velocities is None:  # linear interpolation stays between the points
            assert ref.positions.min() - 1e-9 <= r <= ref.positions.max() + 1e-9


# ---------------------------------------------------------------------------------------------
# the engine's validation, fuzzed
# ---------------------------------------------------------------------------------------------

@settings(max_examples=1000, deadline=None)
@given(arrays, arrays, arrays)
def test_setpoint_validation_accepts_exactly_the_finite_bounded_ones(pos, vel, acc):
    msg = SimpleNamespace(positions=pos, velocities=vel, accelerations=acc)
    try:
        ref = reference_from_message("setpoint", msg)
    except InputError as err:
        assert str(err), "a rejection must say why"
        assert not setpoint_ok(pos, vel, acc), f"a good setpoint was rejected: {err}"
        return
    assert setpoint_ok(pos, vel, acc), f"a bad setpoint was accepted: {pos} {vel} {acc}"
    check_reference(ref, 1)


def trajectory_messages(max_points: int = 12):
    """JointTrajectory-like messages: joint names, points with positions/velocities/durations."""
    point = st.builds(lambda p, v, d: SimpleNamespace(positions=p, velocities=v,
                                                      time_from_start=SimpleNamespace(sec=d[0], nanosec=d[1])),
                      arrays, st.one_of(st.just([]), arrays), durations)
    increasing = st.lists(st.tuples(st.integers(1, 2_000_000_000), arrays), min_size=1, max_size=max_points).map(
        lambda steps: [SimpleNamespace(positions=p, velocities=[], time_from_start=SimpleNamespace(
            sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)) for t, p in _cumulative(steps)])
    points = st.one_of(st.lists(point, max_size=max_points), increasing)
    names = st.one_of(st.just(["stage"]), st.just([]), st.lists(st.sampled_from(NAMES), max_size=3))
    return st.builds(lambda n, p: SimpleNamespace(joint_names=n, points=p), names, points)


def _cumulative(steps):
    t = 0
    for dt, p in steps:
        t += dt
        yield t, p


def trajectory_ok(msg) -> bool:
    """The rule as specified (README.md, stage/trajectory)."""
    names = list(msg.joint_names)
    if names and "stage" not in names:
        return False
    width, column = max(len(names), 1), (names.index("stage") if names else 0)
    pts = msg.points
    if not 1 <= len(pts) <= MAX_TRAJECTORY_POINTS:
        return False
    rel = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in pts]
    if any(r < 0 or r > MAX_TRAJECTORY_DURATION for r in rel) or any(b <= a for a, b in zip(rel, rel[1:])):
        return False
    if any(len(p.positions) != width for p in pts):
        return False
    if not all(math.isfinite(p.positions[column]) and abs(p.positions[column]) <= MAX_POSITION for p in pts):
        return False
    # Velocities: none at all, or one per joint on every point, each finite and plausible.
    if all(len(p.velocities) == 0 for p in pts):
        return True
    if any(len(p.velocities) != width for p in pts):
        return False
    return all(math.isfinite(p.velocities[column]) and abs(p.velocities[column]) <= MAX_VELOCITY for p in pts)


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(trajectory_messages())
def test_trajectory_validation_rejects_every_bad_message_with_a_reason(msg):
    try:
        ref = reference_from_message("trajectory", msg)
    except InputError as err:
        assert str(err)
        assert not trajectory_ok(msg), f"a good trajectory was rejected: {err}"
        return
    assert trajectory_ok(msg), "a bad trajectory was accepted"
    check_reference(ref, len(msg.points))


def valid_references():
    """Messages that pass validation by construction, at the edges of what is allowed: positions to
    ±MAX_POSITION, velocities to ±MAX_VELOCITY, subnormals, points 1 ns apart."""
    pos = st.one_of(st.floats(-MAX_POSITION, MAX_POSITION), st.sampled_from([MAX_POSITION, -MAX_POSITION, 5e-324]))
    vel = st.floats(-MAX_VELOCITY, MAX_VELOCITY)
    setpoint = st.builds(lambda p, v, a: ("setpoint", SimpleNamespace(positions=[p], velocities=v, accelerations=a)),
                         pos, st.lists(vel, max_size=1), st.lists(st.floats(-MAX_ACCELERATION, MAX_ACCELERATION),
                                                                  max_size=1))

    def trajectory(steps, with_velocity):
        t, points = 0, []
        for dt_ns, p, v in steps:
            t += dt_ns
            points.append(SimpleNamespace(positions=[p], velocities=[v] if with_velocity else [],
                                          time_from_start=SimpleNamespace(sec=t // 10**9, nanosec=t % 10**9)))
        return "trajectory", SimpleNamespace(joint_names=["stage"], points=points)

    steps = st.lists(st.tuples(st.one_of(st.integers(1, 10**9), st.sampled_from([1, 1000, 10**6])), pos, vel),
                     min_size=1, max_size=8)
    return st.one_of(setpoint, st.builds(trajectory, steps, st.booleans()))


@functools.cache
def _engine(bandwidth: float, max_acc: float) -> Engine:
    return Engine({"motion.profile": "setpoint", "stage.servo_bandwidth": bandwidth,
                   "stage.max_acceleration": max_acc})


@settings(max_examples=100, deadline=None)
@given(valid_references(), st.sampled_from([60.0, 500.0]), st.sampled_from([50.0, 1e4]))
def test_any_accepted_reference_keeps_the_engine_finite(kind_msg, bandwidth, max_acc):
    kind, msg = kind_msg
    ref = reference_from_message(kind, msg)  # accepted by construction
    eng = copy.deepcopy(_engine(bandwidth, max_acc))  # building one takes ~0.1 s
    for _ in range(3):
        eng.step()
    eng.set_reference(ref)
    for _ in range(200):
        eng.step()
        s, sd, sdd = eng.stage()
        assert finite(eng.tip_deflection, eng.tip_velocity, s, sd, sdd, eng.drive_force())
        assert abs(sdd - eng.disturbance()[2]) <= max_acc * (1 + 1e-12)  # the servo limit holds


def test_a_trajectory_of_a_million_points_is_rejected_by_the_engine():
    n = 1_000_000
    positions = [[0.0]] * n
    with pytest.raises(InputError, match=r"1000000 points, more than"):
        make_trajectory(0.0, ["stage"], np.arange(n) * 1e-3, positions)
    # ftrm_ros.testing's CDR builder (used below and by the bench), checked against rclpy here.
    from rclpy.serialization import deserialize_message
    from trajectory_msgs.msg import JointTrajectory
    for count in (1, 2, 7):
        msg = deserialize_message(trajectory_cdr(count), JointTrajectory)
        assert msg.joint_names == ["stage"] and len(msg.points) == count
        assert [p.positions[0] for p in msg.points] == pytest.approx([i * 1e-6 for i in range(count)])
        assert [p.time_from_start.sec * 10**9 + p.time_from_start.nanosec for p in msg.points] == \
            [i * 1_000_000 for i in range(count)]
        assert all(len(p.velocities) == len(p.accelerations) == len(p.effort) == 0 for p in msg.points)


def test_malformed_trajectory_velocities_are_rejected_with_a_reason():
    with pytest.raises(InputError, match="velocit"):
        make_trajectory(0.0, ["stage"], [0.0, 1.0], [[0.0], [0.1]], [[0.1], [0.2, 0.3]])
    with pytest.raises(InputError, match="velocit"):
        make_trajectory(0.0, ["stage"], [0.0, 1.0], [[0.0], [0.1]], [[math.nan], []])


def test_make_trajectory_reports_mismatched_lengths_as_input_errors():
    with pytest.raises(InputError):
        make_trajectory(0.0, ["stage"], [0.0, 1.0], [[0.0]])


# ---------------------------------------------------------------------------------------------
# a live node
# ---------------------------------------------------------------------------------------------

class Sink:
    """Keeps every message of a topic; ``event`` wakes waiters."""

    def __init__(self, node, msg_type, topic, depth=1000, **qos):
        from rclpy.qos import QoSProfile
        self.messages = []
        self.event = threading.Event()
        self.subscription = node.create_subscription(msg_type, topic, self._on, QoSProfile(depth=depth, **qos))

    def _on(self, msg):
        self.messages.append(msg)
        self.event.set()


def test_live_node_survives_hostile_messages_and_warns_with_reasons(ros):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from rcl_interfaces.msg import Log
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from visualization_msgs.msg import Marker

    from ftrm_ros.ros.node import NODE_NAME
    probe = ros.probe()
    rosout = Sink(probe, Log, "/rosout", reliability=ReliabilityPolicy.RELIABLE)
    streams = {"tip": Sink(probe, Vector3Stamped, "/tip/deflection"),
               "pos": Sink(probe, PointStamped, "/tip/position"),
               "joints": Sink(probe, JointState, "/joint_states"),
               "modes": Sink(probe, Float64MultiArray, "/modes"),
               "margins": Sink(probe, Float64MultiArray, "/stability/margins", depth=100,
                               reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL),
               "marker": Sink(probe, Marker, "/beam/marker"),
               "diag": Sink(probe, DiagnosticArray, "/diagnostics")}
    sim = start_sim(ros, **{"motion.profile": "setpoint", "sim.publish_rate": 200.0,
                            "stage.max_acceleration": 1e4, "stage.servo_bandwidth": 200.0})
    pubs = {"setpoint": probe.create_publisher(JointTrajectoryPoint, "/stage/setpoint", 10),
            "trajectory": probe.create_publisher(JointTrajectory, "/stage/trajectory", 10)}
    ros.wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs.values())
                 and sim.count_publishers("/stage/setpoint") > 0 and sim.count_publishers("/stage/trajectory") > 0
                 and subscription_matched(probe, rosout.subscription, NODE_NAME) and streams["tip"].messages,
                 timeout=WAIT_S, event=streams["tip"].event, what="inputs, /rosout and the tip stream matched both ways")
    rejected = accepted = 0
    for kind, msg in hostile_messages(random.Random(20260606), 250):
        try:
            reference_from_message(kind, msg)
            good = True
        except InputError:
            good = False
        before_rejected, before_ref = sim.rejected_inputs, sim.engine.reference
        pubs[kind].publish(msg)
        if good:
            accepted += 1
            ros.wait_for(lambda: sim.engine.reference is not before_ref, timeout=WAIT_S,  # noqa: B023
                         what=f"{kind} applied")
        else:
            rejected += 1
            ros.wait_for(lambda: sim.rejected_inputs == before_rejected + 1, timeout=WAIT_S,  # noqa: B023
                         what=f"{kind} rejected")
    assert accepted > 20 and rejected > 100, (accepted, rejected)
    assert sim.rejected_inputs == rejected, "every rejection counted once, and only rejections"
    # A burst of bad setpoints as fast as possible: the warnings stay rate-limited.
    for _ in range(500):
        pubs["setpoint"].publish(JointTrajectoryPoint(positions=[math.nan]))
    ros.wait_for(lambda: sim.rejected_inputs > rejected, timeout=WAIT_S, what="the burst's rejections counted")
    count = len(streams["tip"].messages)
    ros.wait_for(lambda: len(streams["tip"].messages) > count + 100, timeout=WAIT_S, event=streams["tip"].event,
                 what="still publishing after the burst")
    ros.wait_for(lambda: all(s.messages for s in streams.values()), timeout=WAIT_S,
                 what="a message on every stream: " + ", ".join(f"{k} {len(s.messages)}" for k, s in streams.items()))
    assert ros.error is None and not sim.done and sim.loop_error is None
    # Never a non-finite value out.
    assert all(finite(m.vector.x, m.vector.y, m.vector.z) for m in streams["tip"].messages)
    assert all(finite(m.point.x, m.point.y, m.point.z) for m in streams["pos"].messages)
    assert all(finite(*m.position, *m.velocity, *m.effort) for m in streams["joints"].messages)
    assert all(m.data for m in streams["modes"].messages + streams["margins"].messages), "an empty array"
    assert all(finite(*m.data) for m in streams["modes"].messages + streams["margins"].messages)
    assert any(m.points for m in streams["marker"].messages), "no marker with points"
    assert all(finite(p.x, p.y, p.z) for m in streams["marker"].messages for p in m.points)
    statuses = [kv.value for m in streams["diag"].messages for status in m.status for kv in status.values]
    assert statuses, "no diagnostic values"
    assert not any(v.lower() in ("nan", "inf", "-inf") for v in statuses)
    # Warnings that say why, rate-limited: consecutive ones at least ~1 s apart by the node's own
    # log stamps (the throttle period; a burst of 500 would otherwise log within milliseconds).
    warnings = sorted((m.stamp.sec + 1e-9 * m.stamp.nanosec, m.msg) for m in rosout.messages
                       if m.name == NODE_NAME and "rejected stage/" in m.msg)
    assert warnings, "no warning for rejected inputs"
    assert all(text.split(" message: ", 1)[1].strip() for _, text in warnings), warnings
    gaps = [b[0] - a[0] for a, b in zip(warnings, warnings[1:])]
    assert all(g >= 0.5 for g in gaps), \
        f"{len(warnings)} warnings, the closest {min(gaps):.4f} s apart: not rate-limited to one a second"
    assert len(warnings) < sim.rejected_inputs
    print(f"\n{accepted} accepted, {rejected} rejected through DDS, then {sim.rejected_inputs - rejected} of a "
          f"burst of 500; {len(warnings)} warnings")


#: Every point of ``trajectory_cdr`` is 32 bytes: 30 000 points (0.96 MB) are decoded and refused
#: on their count; 70 000 (2.24 MB) are over MAX_TRAJECTORY_BYTES and refused on their length.
OVERSIZED = [(MAX_TRAJECTORY_POINTS + 20_000, rf"trajectory has {MAX_TRAJECTORY_POINTS + 20_000} points, more than "
                                              rf"{MAX_TRAJECTORY_POINTS}$"),
             (70_000, r"message of 2240040 bytes is larger than 2000000 \(about 10000 points\): refused without "
                      r"decoding it$")]


@pytest.mark.parametrize("points, reason", OVERSIZED, ids=["too-many-points", "too-many-bytes"])
def test_oversized_trajectory_is_rejected_with_the_reason(ros, points, reason):
    """A trajectory over MAX_TRAJECTORY_POINTS is refused (bug 1: one of 10^6 points held the
    executor for half a minute; now one over MAX_TRAJECTORY_BYTES is refused on its byte length,
    before decoding); the reference is unchanged, and afterwards the node answers a service and
    follows a setpoint. How long the executor was held: ``bench/bench_faults.py oversized_trajectory``."""
    from rcl_interfaces.msg import Log
    from rcl_interfaces.srv import GetParameters
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from ftrm_ros.ros.node import NODE_NAME
    from ftrm_ros.sim.reference import MAX_TRAJECTORY_BYTES
    probe = ros.probe()
    rosout = Sink(probe, Log, "/rosout")
    sim = start_sim(ros, **{"motion.profile": "setpoint", "sim.publish_rate": 100.0})
    pub = probe.create_publisher(JointTrajectory, "/stage/trajectory", 1)
    setpoint = probe.create_publisher(JointTrajectoryPoint, "/stage/setpoint", 1)
    ros.wait_for(lambda: pub.get_subscription_count() > 0 and setpoint.get_subscription_count() > 0
                 and sim.count_publishers("/stage/trajectory") > 0
                 and subscription_matched(probe, rosout.subscription, NODE_NAME),
                 timeout=WAIT_S, what="the inputs and /rosout matched both ways")
    data = trajectory_cdr(points)
    assert (len(data) > MAX_TRAJECTORY_BYTES) == ("bytes" in reason), len(data)
    steps0, ref0 = sim.engine.step_index, sim.engine.reference
    pub.publish(data)
    ros.wait_for(lambda: sim.rejected_inputs == 1, timeout=WAIT_S, what="the rejection")
    prefix = "rejected stage/trajectory message: "
    ros.wait_for(lambda: any(m.msg.startswith(prefix) for m in rosout.messages), timeout=WAIT_S,
                 event=rosout.event, what="the rejection's warning on /rosout")
    warning = next(m.msg for m in rosout.messages if m.msg.startswith(prefix))
    assert re.fullmatch(re.escape(prefix) + reason, warning), warning
    assert ros.error is None and not sim.done
    assert sim.engine.reference is ref0, "the refused trajectory became the reference"
    # The executor is free again: a service answers, a setpoint is applied, the physics steps on.
    client = probe.create_client(GetParameters, f"/{NODE_NAME}/get_parameters")
    reply = call_service(client, GetParameters.Request(names=["motion.profile"]), timeout=WAIT_S)
    assert reply.values[0].string_value == "setpoint"
    before = sim.engine.reference
    setpoint.publish(JointTrajectoryPoint(positions=[0.01]))
    ros.wait_for(lambda: sim.engine.reference is not before, timeout=WAIT_S, what="a setpoint after the refusal")
    assert sim.engine.reference.positions.tolist() == [0.01]
    assert sim.engine.step_index > steps0 and sim.rejected_inputs == 1 and sim.loop_error is None
