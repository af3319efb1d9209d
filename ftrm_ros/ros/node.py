"""The `sim` node: ``ros2 run ftrm_ros sim`` (node name ``ftrm_sim``).

A thin rclpy layer over :class:`ftrm_ros.sim.engine.Engine`: parameters (declared from
``ftrm_ros.sim.parameters``), topics, services, the real-time loop and the recording. README.md lists
the interface; the physics is all in ``ftrm_ros.model``.

Real-time loop. A dedicated physics thread wakes at the wall time of each publish step (at least
every 20 ms), works out how many steps of the fixed dt grid are due (simulated time =
realtime_factor × wall time since the last anchor) and runs them in blocks of one publish period,
handing each block's outputs to the sinks (``ftrm_ros.ros.emit``: DDS publishers, the recording,
a Foxglove client); so the run is deterministic whatever the wake-up jitter, and a late wake-up
catches up instead of drifting. While no input publisher is matched, a period's rows are served
from frames computed ``AHEAD_S`` ahead on a copy of the engine (``ftrm_ros.sim.lookahead``; their
messages built once a block, the next block prepared a piece a tick), and anything queued settles
the engine at exactly the served step before it applies: the same steps, inputs and bits as one
``Engine.advance`` a period, for a fraction of its Python overhead (BENCHMARKS.md). A wake-up that
had to catch up more than one publish period counts as an overrun; if the loop ever falls more than 0.25 s behind, the anchor is moved (real time is lost, counted,
and reported) rather than bursting. With realtime_factor 0 it runs flat out, in blocks of
``FAST_BLOCK_S`` of simulated time while no input can arrive. The rclpy executor (main thread)
serves parameters, services and input topics; their callbacks only validate and queue, under a
lock. This split was measured (BENCHMARKS.md): a 1 kHz executor timer costs more CPU than the
physics and publishing together.

Block boundary order (``Engine.apply_boundary``, which re-simulation calls too): a queued
pause/resume, queued parameter changes, then a queued ``reset``, then the newest
setpoint/trajectory, then the next block. Every stamped message carries the simulation time of
its step; the simulation clock keeps running across ``reset`` (the physics' own t of Eq. 1
restarts at 0).
"""
from __future__ import annotations

import contextlib
import json
import math
import threading
import time
import traceback
from typing import Any

from rcl_interfaces.msg import ParameterEvent, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter as RclpyParameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ftrm_ros.bag.reader import message_class
from ftrm_ros.model.errors import ParameterError
from ftrm_ros.ros import diagnostics, params, realtime
from ftrm_ros.ros.ahead import AheadSinks
from ftrm_ros.ros.emit import DIAGNOSTICS_RATE_HZ, RARE_RATES_HZ, FrameSinks
from ftrm_ros.ros.floquet import FloquetMonitor, floquet_wanted
from ftrm_ros.ros.floquet import message as floquet_message
from ftrm_ros.ros.messages import BeamMarker, descriptor, stamp
from ftrm_ros.ros.outbox import Outbox
from ftrm_ros.ros.topics import BY_ROLE, TOPICS
from ftrm_ros.sim.engine import Engine
from ftrm_ros.sim.parameters import SPEC_BY_NAME, SPECS
from ftrm_ros.sim.reference import MAX_TRAJECTORY_BYTES, MAX_TRAJECTORY_POINTS, InputError, reference_from_message

NODE_NAME = "ftrm_sim"

#: High-rate streams: reliable + volatile + keep-last 10 match every default subscriber
#: (``ros2 topic echo``/``hz``, Foxglove, rosbag2), best-effort ones included.
STREAM_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: Margins are latched: a late joiner gets the current ones at once.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
#: Inputs: keep only a few; the newest setpoint wins at each step boundary anyway.
INPUT_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: Setpoints: best effort, so that both reliable publishers and best-effort ones (the sensor-data
#: QoS many controllers use) match; a lost setpoint is superseded by the next one anyway.
SETPOINT_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: The profiles the topic table names.
_QOS = {"stream": STREAM_QOS, "latched": LATCHED_QOS, "input": INPUT_QOS, "setpoint": SETPOINT_QOS}

MAX_CATCH_UP_S = 0.25
#: A wake-up later than one publish period plus this counts as a step overrun.
OVERRUN_S = 0.002
#: Valid inputs kept between two step boundaries (a 10 kHz flood brings ~10 per 1 ms step).
MAX_INPUTS_PER_STEP = 1000
FAST_BUDGET_S = 0.02
#: Simulated time of one block as fast as possible while no input can arrive (each block has a
#: fixed cost; the length was chosen by measurement: BENCHMARKS.md) ...
FAST_BLOCK_S = 4.0
#: ... and while a DDS subscriber or a Foxglove client takes the high-rate topics message by
#: message: then the block's sends take most of its wall time, which a parameter change or a
#: service call waits for, and a Foxglove client's backlog (1024 messages) must hold a block.
FAST_BLOCK_WATCHED_S = 1.0
#: ... and at most this many mode-steps (5 modes: 20 000 steps), so memory and latency stay bounded.
FAST_BLOCK_MODE_STEPS = 100_000
#: Publishing goes to the outbox for ``DIVERT_S`` when the loop is more than ``LATE_S`` behind real
#: time and direct publishing took more than ``PUBLISH_SHARE`` of the last tick's real time
#: (it is then what holds the loop up); afterwards direct publishing is tried again. Timing
#: publishes alone cannot tell a stall from a busy machine: with a live Python subscriber on
#: every topic a healthy publish took 80–100 µs (mean, 2 cores shared), ~45 % of each tick,
#: and thresholds on publish times diverted every second although the loop kept real time.
LATE_S = 0.005
PUBLISH_SHARE = 0.3
DIVERT_S = 1.0


class SimNode(AheadSinks, FrameSinks, Node):
    """The FTRM simulator node. Build, then spin; ``done`` turns true when sim.duration is reached."""

    def __init__(self, *, context=None, recorder_factory=None, before_loop=None, **kwargs):
        """``before_loop``, if given, is called once everything is built, just before the physics
        thread starts (``sim`` quiets the garbage collector there: ``realtime.quiet_collector``)."""
        super().__init__(NODE_NAME, context=context, **kwargs)
        self.viz = self.recorder = self.outbox = None
        try:
            self._start(recorder_factory)
        except BaseException:  # a bad parameter, an unwritable recording, a port in use: nothing left running
            self._abort_start()
            raise
        self._stop = threading.Event()
        self.loop_error: BaseException | None = None
        self._loop = threading.Thread(target=self._run_loop, name="ftrm-physics", daemon=True)
        if before_loop is not None:
            before_loop()
        self._loop.start()

    def _start(self, recorder_factory) -> None:
        """Everything before the physics thread starts; raises for a bad start-up configuration."""
        initial = self._declare_parameters()
        self.engine = Engine(initial)  # raises ParameterError for a bad params file: fail at start
        self.viz = self._start_foxglove(initial["viz.foxglove_port"])
        self._dt_ns = int(round(self.engine.dt * 1e9))
        self.done = False
        # Queued by the executor's callbacks, taken by the physics thread at a step boundary.
        self._queue_lock = threading.Lock()
        self._queued_params: dict[str, Any] = {}
        self._queued_reset = False
        self._queued_references: list = []  # every valid input since the last boundary, in order
        self.dropped_inputs = 0
        self.accepted_inputs = 0
        self._time_offset_ns = 0  # simulation time before the last reset
        self.paused = False
        self._queued_pause: bool | None = None
        self.overruns = 0
        self.lost_real_time_s = 0.0
        self.health = diagnostics.Health()
        self._paused_report_wall = 0.0  # monotonic time of the last diagnostics while paused
        self.rejected_inputs = 0
        self._rtf_window: list[tuple[float, int]] = []
        self._last_tick: float | None = None
        self._active_wall_s = 0.0
        self._ahead = None  # real time: a Lookahead while frames are computed ahead (``ftrm_ros.ros.ahead``)
        self._deferred: list | None = None  # records held for the block being served
        self._inputs_checked_wall = -math.inf
        self._setup_interfaces()
        self._marker = BeamMarker()
        self._first_step_wall: float | None = None  # monotonic time of the first and last block
        self._last_step_wall: float | None = None
        self._close_recording_s = 0.0
        path = initial["record.path"]
        if path:
            self.recorder = (recorder_factory or self._default_recorder)(path)
            self._register_recording()
            self._record_parameters(new=initial)
        self._realtime_setup(initial)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.outbox = Outbox(self.get_logger(), self.context)
        # The high-rate streams: the outbox may shed these (never diagnostics, margins, markers).
        self._stream_publishers = {pub for role, pub in self.publishers_by_role.items() if BY_ROLE[role].droppable}
        self._divert_until = 0.0  # monotonic time until which publishing goes through the outbox
        self._publish_share = 0.0  # share of the last tick's real time spent publishing directly
        self.diverted = 0  # times publishing went to the outbox (loop late while publishing dominated)
        self._choose_publishing()
        self._anchor()
        self._last_tick = self._anchor_wall  # the run's wall time counts from the anchor
        self._publish_margins()
        self.floquet = FloquetMonitor()
        self._request_floquet()
        self.get_logger().info(self._banner())

    def _abort_start(self) -> None:
        """Undo a failed start: the Foxglove server, the recording, the publisher thread, the node."""
        for part in (self.viz, self.recorder, self.outbox):
            if part is not None:
                with contextlib.suppress(Exception):
                    part.close()
        Node.destroy_node(self)

    # -- set-up -------------------------------------------------------------------------------
    def _declare_parameters(self) -> dict[str, Any]:
        """Check the start-up overrides (``ftrm_ros.ros.params``), declare the table's parameters,
        and return their initial values. Raises :class:`ParameterError` for a misspelled own name."""
        # rclpy keeps the overrides meant for this node (params files, -p) here; no public getter.
        overrides = {name: p.value for name, p in getattr(self, "_parameter_overrides", {}).items()}
        foreign = params.check_overrides(overrides)
        if foreign:
            self.get_logger().warning(f"ignoring parameters that are not ftrm_sim's: {', '.join(foreign)}")
        for spec in SPECS:
            self.declare_parameter(spec.name, spec.default, descriptor(spec))
        doubles = params.coerce([self.get_parameter(spec.name) for spec in SPECS if spec.kind is float])
        retyped = [p for p in doubles if type(self.get_parameter(p.name).value) is not float]
        if retyped:  # e.g. -p sim.duration:=10: stored as the double the descriptor says
            self.set_parameters(retyped)
        self.add_pre_set_parameters_callback(params.coerce)
        return {spec.name: self.get_parameter(spec.name).value for spec in SPECS}

    def _start_foxglove(self, port: int):
        """The live Foxglove server of ``viz.foxglove_port`` (None when 0), advertising every
        published topic; a port in use or a missing foxglove-sdk refuses the parameter."""
        if not port:
            return None
        try:
            from ftrm_ros.ros.foxglove_live import FoxgloveLive, FoxgloveLiveError
        except ImportError as err:
            raise ParameterError("viz.foxglove_port", port, f"needs foxglove-sdk (pip install foxglove-sdk): {err}") from None
        try:
            viz = FoxgloveLive(port, name=self.get_fully_qualified_name())
        except FoxgloveLiveError as err:
            raise ParameterError("viz.foxglove_port", port, str(err)) from None
        for t in TOPICS:
            if t.direction == "out":
                viz.add_topic(self.resolve_topic_name(t.name), message_class(t.type))
        self.get_logger().info(f"Foxglove: open {viz.url} (Open connection → Foxglove WebSocket)")
        return viz

    def _check_undeclared_parameters(self, parameter_list: list) -> None:
        """rclpy's check, with a reason that names the parameter and the closest valid name (rclpy
        6-7 lists none: ``Invalid access to undeclared parameter(s): []``)."""
        for p in parameter_list:
            if isinstance(p, RclpyParameter) and not self.has_parameter(p.name) \
                    and not getattr(self, "_allow_undeclared_parameters", False):
                raise params.UndeclaredParameter(p.name, p.value)
        super()._check_undeclared_parameters(parameter_list)

    def _realtime_setup(self, initial: dict[str, Any]) -> None:
        """Memory locking now (``sim.lock_memory``); the physics thread's priority when it starts."""
        self._spin_s = initial["sim.spin_before_deadline"]
        self._priority = initial["sim.realtime_priority"]
        if initial["sim.lock_memory"]:
            refused = realtime.lock_memory()
            if refused:
                self.get_logger().warning(f"sim.lock_memory: {refused}")

    def _setup_interfaces(self) -> None:
        """Publishers and subscriptions from the topic table (``ftrm_ros.ros.topics``)."""
        self.topics: dict[str, str] = {}  # role -> resolved name
        self.publishers_by_role = {}
        for t in TOPICS:
            if t.direction == "out" and t.role not in ("clock", "floquet"):
                pub = self.create_publisher(message_class(t.type), t.name, _QOS[t.qos])
                self.publishers_by_role[t.role] = pub
                self.topics[t.role] = pub.topic_name
        p = self.publishers_by_role
        self.pub_deflection, self.pub_position, self.pub_joints = p["deflection"], p["position"], p["joints"]
        self.pub_modes, self.pub_margins, self.pub_diagnostics = p["modes"], p["margins"], p["diagnostics"]
        self.pub_marker = p["marker"]
        # stability/floquet exists once the arm is in three axes (below); /clock once it is on.
        self.pub_floquet = None
        self.topics["floquet"] = self.resolve_topic_name(BY_ROLE["floquet"].name)
        if floquet_wanted(self.engine.config):
            self._floquet_publisher()
        # /clock is advertised once it is on (sim.publish_clock, default on), then kept.
        self.pub_clock = None
        self.topics["clock"] = self.resolve_topic_name(BY_ROLE["clock"].name)
        if self.engine.config["sim.publish_clock"]:
            self._clock_publisher()
        self.topic_deflection, self.topic_position = self.topics["deflection"], self.topics["position"]
        self.topic_joints, self.topic_modes = self.topics["joints"], self.topics["modes"]
        setpoint, trajectory = BY_ROLE["setpoint"], BY_ROLE["trajectory"]
        self.sub_setpoint = self.create_subscription(message_class(setpoint.type), setpoint.name, self._on_setpoint,
                                                     _QOS[setpoint.qos])
        # Raw: a trajectory's size is checked on its bytes before anything is decoded.
        self.sub_trajectory = self.create_subscription(message_class(trajectory.type), trajectory.name,
                                                       self._on_trajectory, _QOS[trajectory.qos], raw=True)
        self.topic_setpoint = self.topics["setpoint"] = self.sub_setpoint.topic_name
        self.topic_trajectory = self.topics["trajectory"] = self.sub_trajectory.topic_name
        for t in TOPICS:
            if t.direction == "record":  # recorded only: parameter events, and resets for re-simulation
                self.topics[t.role] = self.resolve_topic_name(t.name)
        self.topic_events = self.topics["events"]
        self.create_service(Trigger, "reset", self._on_reset)
        self.create_service(SetBool, "pause", self._on_pause)

    def _clock_publisher(self):
        """The /clock publisher, created the first time /clock is on (then kept)."""
        if self.pub_clock is None:
            clock = BY_ROLE["clock"]
            self.pub_clock = self.create_publisher(message_class(clock.type), clock.name, _QOS[clock.qos])
            self.publishers_by_role["clock"] = self.pub_clock
            if hasattr(self, "_stream_publishers"):
                self._stream_publishers.add(self.pub_clock)
        return self.pub_clock

    def _floquet_publisher(self):
        """The stability/floquet publisher (and its recorded channel), created the first time the
        configuration leaves the paper's single plane without axial load (then kept): the paper's
        configuration keeps exactly its outputs."""
        if self.pub_floquet is None:
            t = BY_ROLE["floquet"]
            pub = self.create_publisher(message_class(t.type), t.name, _QOS[t.qos])
            if getattr(self, "recorder", None) is not None:  # recordable before the physics thread sees it
                self.recorder.add_topic(self.topics["floquet"], message_class(t.type), _QOS[t.qos])
            self.publishers_by_role["floquet"] = pub
            self.pub_floquet = pub
        return self.pub_floquet

    def _default_recorder(self, path: str):
        from ftrm_ros.bag.writer import McapRecorder
        return McapRecorder(path, on_error=lambda err: self.get_logger().error(f"recording stopped: {err}"),
                            custom_data={"ftrm_ros.ros.node": NODE_NAME},
                            flush_period_s=self.engine.config["record.flush_period"])

    def _register_recording(self) -> None:
        rec = self.recorder
        for t in TOPICS:  # every topic of the table, in its order (stability/floquet once it exists)
            if t.role != "floquet" or self.pub_floquet is not None:
                rec.add_topic(self.topics[t.role], message_class(t.type), _QOS[t.qos])
        rec.write_metadata("ftrm_ros.sim.parameters", {k: json.dumps(v) for k, v in self.engine.config.items()})

    def _record(self, topic: str, msg) -> None:
        """Record a received or internal message at the current simulation time.

        Log times are at least 1 ns: some rosbags versions skip chunks that start at 0.
        """
        if self.recorder is not None:
            self.recorder.write(topic, msg, max(self.now_ns, 1))

    def _record_parameters(self, new: dict | None = None, changed: dict | None = None) -> None:
        if self.recorder is None:
            return
        event = ParameterEvent(stamp=stamp(self.now_ns), node=self.get_fully_qualified_name())
        event.new_parameters = [RclpyParameter(k, value=v).to_parameter_msg() for k, v in (new or {}).items()]
        event.changed_parameters = [RclpyParameter(k, value=v).to_parameter_msg() for k, v in (changed or {}).items()]
        self._record(self.topics["parameters"], event)

    def _banner(self) -> str:
        c, m = self.engine.config, self.engine.margins  # omega_1 under the constant axial load, if any
        return (f"FTRM sim: {m.omega.size} modes ({c['model.forcing']} forcing), omega_1 = {m.omega[0]:.4f} rad/s, "
                f"disturbance {c['disturbance.amplitude']:g} m at {c['disturbance.frequency']:g} rad/s, "
                f"{c['motion.profile']}, dt = {c['sim.dt']:g} s, realtime_factor {c['sim.realtime_factor']:g}"
                + (f", recording to {self.recorder.path}" if self.recorder else ""))

    # -- time -----------------------------------------------------------------------------------
    @property
    def dt_ns(self) -> int:
        return self._dt_ns

    @property
    def step_index(self) -> int:
        """Steps run since the last reset: the last step whose outputs went out. The engine
        lags it by up to a block while frames computed ahead are served (``_serve_ahead``)."""
        ahead = self._ahead
        return self.engine.step_index if ahead is None else ahead.served

    @property
    def now_ns(self) -> int:
        """Simulation time of the current step [ns], continuous across resets."""
        return self._time_offset_ns + self.step_index * self._dt_ns

    def _anchor(self) -> None:
        self._dt_ns = int(round(self.engine.dt * 1e9))
        self._anchor_wall = time.monotonic()
        self._anchor_step = self.step_index

    def _publish_every(self) -> int:
        return max(1, int(round(1.0 / (self.engine.config["sim.publish_rate"] * self.engine.dt))))

    # -- callbacks ------------------------------------------------------------------------------
    def _on_set_parameters(self, parameters: list) -> SetParametersResult:
        """Validate now, apply at the next step boundary. rclpy's own parameters (``use_sim_time``)
        pass through to rclpy: the loop keeps its wall-clock pacing whatever they say."""
        changes = {p.name: p.value for p in parameters if p.name not in params.ROS_PARAMETERS}
        try:
            for name in changes:
                if name not in SPEC_BY_NAME:
                    raise params.unknown(name, changes[name])
                if SPEC_BY_NAME[name].applies == "start":
                    raise ParameterError(name, changes[name], "is read only once at start-up")
            if changes.get("sim.publish_clock") is True:
                # Here, on the executor's thread, before the change can apply: a block built
                # before the publisher existed would go out (and be recorded) without /clock.
                self._clock_publisher()
            if changes:
                with self._queue_lock:
                    try:
                        candidate = self.engine.check({**self._queued_params, **changes})
                    except ParameterError as err:
                        raise params.reword(err, changes) from None
                    self._queued_params.update(changes)
                if floquet_wanted(candidate):
                    self._floquet_publisher()  # before a reset makes the arm carry an axial load
        except ParameterError as err:
            self.get_logger().warning(f"rejected parameters: {err}", throttle_duration_sec=1.0)
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _on_setpoint(self, msg: JointTrajectoryPoint) -> None:
        self._queue_reference("setpoint", msg)

    def _on_trajectory(self, data: bytes) -> None:
        if len(data) > MAX_TRAJECTORY_BYTES:
            self._reject("stage/trajectory", InputError(
                f"message of {len(data)} bytes is larger than {MAX_TRAJECTORY_BYTES} (about "
                f"{MAX_TRAJECTORY_POINTS} points): refused without decoding it"))
            return
        try:
            msg = deserialize_message(data, JointTrajectory)
        except Exception as err:  # noqa: BLE001 - malformed CDR from a foreign publisher
            self._reject("stage/trajectory", InputError(f"cannot be decoded: {err}"))
            return
        self._queue_reference("trajectory", msg)

    def _queue_reference(self, kind: str, msg) -> None:
        """Validate now (reject with a reason), apply at the next step boundary (newest wins)."""
        try:
            ref = reference_from_message(kind, msg, self.engine.geometry.joints)
        except InputError as err:
            self._reject(f"stage/{kind}", err)
            return
        with self._queue_lock:
            self.accepted_inputs += 1
            queue = self._queued_references
            queue.append((kind, msg, ref))
            if len(queue) > MAX_INPUTS_PER_STEP:  # a flood: keep the newest, count the rest
                del queue[0]
                self.dropped_inputs += 1

    def _reject(self, topic: str, err: Exception) -> None:
        self.rejected_inputs += 1
        self.get_logger().warning(f"rejected {topic} message: {err}", throttle_duration_sec=1.0)

    def _on_reset(self, request, response):
        with self._queue_lock:
            try:
                self.engine.check(self._queued_params, build=True)  # pending values must build together
            except ParameterError as err:
                response.success, response.message = False, f"reset refused: {err}"
                self.get_logger().warning(response.message)
                return response
            self._queued_reset = True
        response.success = True
        pending = sorted({**self.engine.pending_reset,
                          **{k: v for k, v in self._queued_params.items() if SPEC_BY_NAME[k].applies == "reset"}})
        response.message = "reset at the next step boundary" + (f"; applying {pending}" if pending else "")
        return response

    def _on_pause(self, request, response):
        with self._queue_lock:
            self._queued_pause = bool(request.data)
        response.success = True
        response.message = ("pausing" if request.data else "resuming") + " at the next step boundary"
        return response

    # -- the loop -------------------------------------------------------------------------------
    def _apply_boundary(self) -> bool:
        """Everything that takes effect between two steps, in the documented order.

        Returns True when the real-time anchor moved (reset, realtime_factor or publish rate
        changed): the caller must recompute which steps are due."""
        if self._ahead is not None:  # the engine at exactly the served step before anything applies
            self._settle()
        eng = self.engine
        moved = False
        with self._queue_lock:
            changes, self._queued_params = self._queued_params, {}
            reset, self._queued_reset = self._queued_reset, False
            references, self._queued_references = self._queued_references, []
            pause, self._queued_pause = self._queued_pause, None
            before_ns = self.now_ns
            margins_version = eng.margins_version
            # Under the lock: a parameter callback checking a new value must see these either
            # still queued or already in the engine (its pending reset values), never neither.
            done = eng.apply_boundary(changes)
        # Then the reset and the newest input: ``apply_boundary``'s order (changes, reset, input),
        # which re-simulation replays; the reset builds a model, outside the lock.
        after = eng.apply_boundary(reset=reset, reference=references[-1][2] if references else None)
        if after.reset:
            self._time_offset_ns = before_ns  # before anything is recorded at this boundary
        if pause is not None and pause != self.paused:
            self.paused = pause
            self._anchor()
            self._rtf_window.clear()  # the recent real-time factor must not span the pause
            moved = True
        if changes:
            if done.change_error is not None:
                self.get_logger().error(f"could not apply parameters: {done.change_error}")
            else:
                self._record_parameters(changed=changes)
                if done.held:
                    self.get_logger().info(f"{done.held} take effect at the next reset")
                if "sim.realtime_factor" in changes or "sim.publish_rate" in changes:
                    self._anchor()
                    moved = True
                if self.engine.margins_version != margins_version:  # also a new axial load (motion.*)
                    self._publish_margins()
                if any(n.startswith(("disturbance.", "stability.", "motion.")) for n in changes):
                    self._request_floquet()  # a constant acceleration along the arm moves the tongues

        if after.reset_error is not None:
            self.get_logger().error(f"reset failed, state kept: {after.reset_error} (the pending value stays "
                                    "pending: set it again to a value that builds)")
        elif after.reset:
            self._record(self.topic_events, String(data="reset"))
            self._anchor()
            self._publish_margins()
            self._request_floquet()
            moved = True
        if self.floquet.take() is not None:
            self._publish_floquet()
        if references:
            # Every input received since the last boundary is recorded here (so the file holds
            # all of them); the newest takes effect, as re-simulation replays it.
            for kind, msg, _ in references:
                self._record(self.topic_setpoint if kind == "setpoint" else self.topic_trajectory, msg)
        return moved

    def _request_floquet(self) -> None:
        """Ask for the Floquet margins of the current configuration (``ftrm_ros.ros.floquet``);
        published at the boundary where they are ready."""
        self.floquet.request(self.engine)
        if self.floquet.take() is not None:
            self._publish_floquet()

    def _publish_floquet(self) -> None:
        if self.pub_floquet is None:
            return
        self._publish(self.pub_floquet, self.pub_floquet.topic_name, floquet_message(self.floquet.result))

    def _run_loop(self) -> None:
        """The physics thread: step on the dt grid, sleep until the next publish time.

        It runs beside the executor (which only handles parameters, services and inputs, and
        queues them), so the 1 kHz loop pays no executor overhead. A failure stops the loop,
        is logged, and ends the node (``done``) rather than leaving it running half-dead.
        """
        try:
            realtime.set_timer_slack(1)  # sleeps end when asked, not up to 50 µs later (measured: BENCHMARKS.md)
            refused = realtime.set_fifo_priority(self._priority)
            if refused:
                self.get_logger().warning(f"sim.realtime_priority: {refused}; running with normal scheduling")
            while not self._stop.is_set() and not self.done and self.context.ok():
                wait = self._tick()
                if wait > 0:
                    realtime.wait_until(time.monotonic() + wait, self._stop, self._spin_s)
        except BaseException as exc:  # noqa: BLE001 - reported, then the node ends
            if self.context.ok() and not self._stop.is_set():
                self.loop_error = exc
                self.get_logger().error(f"physics loop stopped: {exc!r}\n{traceback.format_exc().rstrip()}")
        finally:
            self.done = True

    def _tick(self) -> float:
        """Run what is due now; return how long to sleep [s] before the next tick."""
        now = time.monotonic()
        if not self.paused:
            self._active_wall_s += now - self._last_tick  # wall time spent running (not paused)
        self._last_tick = now
        if self.paused:
            self._apply_boundary()  # parameters, reset and resume still apply while paused
            if self.paused and now - self._paused_report_wall >= 1.0 / DIAGNOSTICS_RATE_HZ:
                self._paused_report_wall = now  # diagnostics go on at 1 Hz of wall time, "paused"
                self._publish_diagnostics(self.now_ns, self.engine.tip_deflection, record=False)
            if self.outbox.pending:
                self.outbox.kick()
            return 0.01
        eng = self.engine
        rtf = eng.config["sim.realtime_factor"]
        every = self._publish_every()
        self._choose_publishing()
        first_step = self.step_index
        start = time.monotonic()
        if rtf > 0:
            due = self._anchor_step + int(math.floor((start - self._anchor_wall) * rtf / eng.dt + 1e-9))
            behind = due - self.step_index
            if self._publish_direct and behind * eng.dt / rtf > LATE_S and self._publish_share > PUBLISH_SHARE:
                self._divert_until = start + DIVERT_S  # publishing holds the loop up: hand it over
                self._publish_direct = False
                self.diverted += 1
            if behind * eng.dt / rtf > MAX_CATCH_UP_S:
                self.lost_real_time_s += behind * eng.dt / rtf - MAX_CATCH_UP_S
                self.overruns += 1
                due = self.step_index + int(MAX_CATCH_UP_S * rtf / eng.dt)
                self._anchor_wall = start - (due - self._anchor_step) * eng.dt / rtf
            elif behind > every and (behind - every) * eng.dt / rtf > OVERRUN_S:
                self.overruns += 1  # woke more than a publish period and OVERRUN_S late
            # Bounded by wall time too: a realtime_factor the machine cannot reach shows up as lost
            # real time at the next tick, instead of one tick computing for minutes.
            while self.step_index < due and not self.done and not self._stop.is_set() \
                    and time.monotonic() - start < FAST_BUDGET_S:
                if not self._run_block(due - self.step_index, every, one_period=True):
                    break
        else:
            while time.monotonic() - start < FAST_BUDGET_S and not self.done and not self._stop.is_set():
                if not self._run_block(self._fast_block_steps(), every, one_period=False):
                    break
        if rtf > 0:  # the share of this tick's real time spent publishing directly
            span = (self.step_index - first_step) * eng.dt / rtf
            self._publish_share = self._tick_publish_s / span if span > 0 else 0.0
            if self._ahead is not None and not self.done:
                self._prepare_ahead(every)  # one piece of the next block, after this tick's sends
        if self.outbox.pending:
            self.outbox.kick()
        self._rtf_window.append((time.monotonic(), self.now_ns))
        if len(self._rtf_window) > 200:
            del self._rtf_window[:100]
        if rtf <= 0:
            return 0.0
        # Wake at the wall time of the next publish step (or every 20 ms at low rates).
        next_step = (self.step_index // every + 1) * every
        wake = self._anchor_wall + (next_step - self._anchor_step) * eng.dt / rtf
        return min(max(wake - time.monotonic(), 0.0), 0.02)

    def _fast_block_steps(self) -> int:
        """Steps of the next block as fast as possible: ``FAST_BLOCK_S`` of simulated time while no
        input can arrive (no publisher matched on the input topics, nothing queued;
        ``FAST_BLOCK_WATCHED_S`` while someone takes the high-rate topics), else one.

        Capped so that one block's work stays bounded (``FAST_BLOCK_MODE_STEPS`` mode-steps) and
        its messages fit in half the recorder's queue (the loop waits for room before a block)."""
        with self._queue_lock:
            queued = self._queued()
        if queued or self._inputs_matched():
            return 1
        eng = self.engine
        seconds = FAST_BLOCK_WATCHED_S if self._streams_watched() else FAST_BLOCK_S
        steps = min(int(seconds / eng.dt), FAST_BLOCK_MODE_STEPS // eng.modal.num_modes)
        room = getattr(self.recorder, "max_queue", None)
        if room is not None:
            every = self._publish_every()
            clock_hz = eng.config["sim.clock_rate"] if eng.config["sim.publish_clock"] else 0.0
            rare_per_step = (sum(RARE_RATES_HZ.values()) + clock_hz) * eng.dt
            steps = min(steps, int((room // 2) / (4 / every + rare_per_step)))
        return max(1, steps)

    def _streams_watched(self) -> bool:
        """Whether a DDS subscriber or a Foxglove client takes a high-rate topic (``/clock`` too)."""
        pubs = self._stream_publishers
        return any(pub.get_subscription_count() for pub in pubs) or (
            self.viz is not None and any(self.viz.has_subscribers(pub.topic_name) for pub in pubs))

    def _run_block(self, limit: int, every: int, one_period: bool) -> int:
        """Apply what is due at this boundary, then advance one block of at most ``limit`` steps
        (ending at the next publish step when ``one_period``, and at ``sim.duration``) and emit
        its outputs; returns the steps run (0, and no step, if re-anchored).

        In real time with no input publisher matched the block's rows come from frames computed
        ahead (``_serve_ahead``); the boundary is the same: anything queued settles the engine
        at the served step first (``_apply_boundary``)."""
        if self._boundary_pending() and self._apply_boundary():
            return 0
        eng = self.engine
        steps = max(1, limit)
        if one_period:
            steps = min(steps, every - self.step_index % every)
        duration_ns = int(round(eng.config["sim.duration"] * 1e9))
        if duration_ns > 0:
            steps = max(1, min(steps, self._steps_left(self.step_index, duration_ns)))
        if self._first_step_wall is None:
            self._first_step_wall = time.monotonic()
        if one_period and self._ahead_wanted():
            self._serve_ahead(steps, every, duration_ns)
        else:
            if self._ahead is not None:
                self._settle()
            self._emit(self.engine.advance(steps), every)
        self._last_step_wall = time.monotonic()
        if duration_ns > 0 and self.now_ns >= duration_ns:
            self.done = True
        return steps

    def _steps_left(self, first: int, duration_ns: int) -> int:
        """Steps from step ``first`` (since the last reset) to ``sim.duration`` = ``duration_ns``."""
        return -(-(duration_ns - self._time_offset_ns - first * self._dt_ns) // self._dt_ns)

    def _queued(self) -> bool:
        """Whether a callback queued anything for the next boundary."""
        return bool(self._queued_params or self._queued_reset or self._queued_references
                    or self._queued_pause is not None)

    def _boundary_pending(self) -> bool:
        """Whether ``_apply_boundary`` has anything to do (a cheap look at the queues without
        the lock: what a callback queues just after it is taken at the next boundary)."""
        return self._queued() or self.floquet.ready

    def run_realtime_factor(self) -> float:
        """Simulated time over the wall time spent running (pauses excluded), since start-up."""
        return self.now_ns * 1e-9 / self._active_wall_s if self._active_wall_s > 0 else 0.0

    def achieved_realtime_factor(self) -> float:
        """Simulated time over wall time across the last ~100 ticks (what /diagnostics shows)."""
        if len(self._rtf_window) < 2:
            return 0.0
        (w0, s0), (w1, s1) = self._rtf_window[max(0, len(self._rtf_window) - 100)], self._rtf_window[-1]
        return (s1 - s0) * 1e-9 / (w1 - w0) if w1 > w0 else 0.0

    # -- shutdown -------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the physics thread and close the recording (idempotent)."""
        self._stop.set()
        if self._loop.is_alive() and threading.current_thread() is not self._loop:
            self._loop.join(timeout=5)
        if getattr(self, "outbox", None) is not None:
            self.outbox.close()
        if getattr(self, "viz", None) is not None:
            self.viz.close()
        if getattr(self, "floquet", None) is not None:
            self.floquet.close()
        if getattr(self, "_ahead", None) is not None and not self._loop.is_alive():
            try:  # what was served is recorded, and the engine is at the last step sent
                self._settle()
            except Exception as exc:  # noqa: BLE001 - the recording must still be closed
                self.get_logger().error(f"could not record the last served rows: {exc!r}")
        if self.recorder is not None:
            start = time.monotonic()
            self.recorder.close()
            self._close_recording_s = time.monotonic() - start

    def destroy_node(self):
        self.close()
        return super().destroy_node()

    def summary(self) -> str:
        eng = self.engine
        lines = [f"simulated {self.now_ns * 1e-9:.3f} s ({eng.step_index} steps since the last reset)",
                 f"tip deflection: final {eng.tip_deflection * 1e3:+.4f} mm, peak |w(L)| "
                 f"{eng.peak_tip_deflection * 1e3:.4f} mm ({100 * eng.peak_tip_deflection / eng.modal.beam.length:.2f} % of L)",
                 "margins [rad/s]: " + ", ".join(f"{m:+.3f}" for m in eng.margins.margin),
                 f"achieved real-time factor {self.run_realtime_factor():.4f} over the run "
                 f"({self.achieved_realtime_factor():.4f} lately), step overruns {self.overruns}, "
                 f"lost real time {self.lost_real_time_s:.3f} s"]
        if eng.peak_tip_deflection > 0.03 * eng.modal.beam.length:
            lines.append("warning: the tip deflection exceeded 3 % of L, the edge of linear beam theory")
        if eng.buckled_steps:
            lines.append(f"warning: the arm was compressed at or past its buckling load ({eng.buckling_load:.4g} m/s^2) "
                         f"in {eng.buckled_steps} steps, where the linear model diverges")
        parts = [text for count, text in (
            (self.diverted, f"{self.diverted} slow stretches (publishing moved to its thread for {DIVERT_S:g} s each)"),
            (self.outbox.dropped, f"{self.outbox.dropped} live messages shed"),
            (self.outbox.errors, f"{self.outbox.errors} failed ({self.outbox.last_error})")) if count]
        if parts:
            lines.append("publishing: " + ", ".join(parts))
        if self._first_step_wall is not None and self._last_step_wall is not None:
            wall = self._last_step_wall - self._first_step_wall + self._close_recording_s
            lines.append(f"wall time of the run, first step to last, plus closing the recording: {wall:.3f} s"
                         + (f" ({self.now_ns * 1e-9 / wall:.1f}x real time)" if wall > 0 else ""))
        if self.recorder is not None:
            r = self.recorder
            lines.append(f"recorded {r.messages_written} messages to {r.path}"
                         + (f" ({r.messages_dropped} dropped)" if r.messages_dropped else "")
                         + (f"; recording error: {r.error}" if r.error else ""))
        return "\n".join(lines)
