"""The simulation engine of the `sim` node, ROS-free: the node drives it, re-simulation reuses it.

One ``Engine`` holds a validated configuration (``ftrm_ros.sim.parameters``), the modal model, the
exact stepper and the state: modal tip contributions (η_n, η̇_n), the stage's commanded motion
(s0, ṡ0) and the step index k (time t = k dt, so long runs never drift).

Stage motion per ``motion.profile`` (docs/model.md; s = s0 + γ sin(εt + φ), Eq. 1):

- ``constant_acceleration``: s̈0 = a (Eq. 18); after ``reset`` the stage starts at rest.
- ``constant_velocity``: after ``reset`` the stage moves at v; s̈0 = servo(v − ṡ0), i.e. 0 once at
  speed, and a live change of v is reached through the stage servo instead of a velocity jump.
- ``hold``: the stage servo holds the position it had when hold was selected.
- ``setpoint``: the stage servo tracks the latest ``stage/setpoint`` or the active
  ``stage/trajectory``. The servo is a critically damped second-order loop of bandwidth
  ω_s = ``stage.servo_bandwidth``: s̈0 = r̈ + 2ω_s(ṙ − ṡ0) + ω_s²(r − s0), clipped to
  ±``stage.max_acceleration``. A position-only stream therefore never produces differentiation
  spikes; given velocities and accelerations feed forward.

s̈0 is held over each step: exact for constant_acceleration; for the servo profiles the feedback
law held over a step is the stage model's discretisation (stable for ω_s dt ≤ 0.5, a parameter
rule). The harmonic disturbance is integrated exactly (``ModalStepper``); a live change of ε keeps
its phase continuous. Inputs (setpoints, trajectories, live
parameter changes) take effect at step boundaries only, which makes a run reproducible from the
step indices at which its inputs were applied (re-simulation).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ftrm_ros.model.axial_stream import AxialStreams
from ftrm_ros.model.errors import ParameterError
from ftrm_ros.model.recurrence import warm_up
from ftrm_ros.model.stability import is_large_deflection
from ftrm_ros.sim.frames import Boundary, Frame
from ftrm_ros.sim.geometry import Geometry, geometry
from ftrm_ros.sim.parameters import SPEC_BY_NAME, validate
from ftrm_ros.sim.planes import (
    acceleration_of,
    build_plane,
    check_buckling,
    initial_state,
    make_stream,
    set_harmonics,
    transverse_input,
    with_margins,
)
from ftrm_ros.sim.reference import Reference


def _columns(arrays: list) -> np.ndarray:
    """(N, J) from J arrays of (N,) (``np.stack(axis=1)`` without its per-call overhead)."""
    out = np.empty((arrays[0].size, len(arrays)))
    for j, a in enumerate(arrays):
        out[:, j] = a
    return out


class Engine:
    """Steps the FTRM on a fixed dt grid; all physics from ``ftrm_ros.model``.

    Joint j of ``stage.joints`` has its commanded motion (s0_j, ṡ0_j); the carriage moves by their
    sum along the joints' axes plus the disturbance along ``disturbance.axis``
    (``ftrm_ros.sim.geometry``). Each bending plane is stepped by ``ftrm_ros.sim.planes``. The
    single-joint names (``stage_position0``, ``stepper``, ``modal``, ``margins``, ``state``) are the
    first joint's and the thickness plane's: the paper's engine in the default configuration.
    """

    def __init__(self, config: dict[str, Any] | None = None):
        self.config = validate(config or {})
        self._pending_reset: dict[str, Any] = {}
        self.reset()

    # -- configuration -------------------------------------------------------------------------
    def _build(self, config: dict[str, Any]) -> tuple:
        """Geometry and planes for ``config`` (no state is touched); refuses a buckled arm. The
        compiled step recurrences (``ftrm_ros.model.recurrence``) are made ready here, in the
        thread that asks (the node's parameter and reset callbacks check a pending change with
        this), so that applying it at a step boundary never compiles on the physics thread."""
        geo = geometry(config)
        warm_up()
        load = self._constant_axial(config, geo)
        built = [build_plane(config, geo, plane, axial_load=load) for plane in geo.planes]
        check_buckling(built, config, geo.static_axial, load)
        return geo, built

    @staticmethod
    def _constant_axial(config: dict[str, Any], geo: Geometry) -> float:
        """a_ax while the stage follows a constant acceleration (or rests): g·e_a − a·(e_j·e_a)."""
        axial = geo.static_axial
        if config["motion.profile"] == "constant_acceleration":
            for j, sign in geo.joints_along(geo.axis):
                if j == geo.motion_joint:
                    axial -= sign * geo.motion_sign * config["motion.acceleration"]
        return axial

    def _rebuild_harmonics(self, config: dict[str, Any]) -> None:
        """A live change of the disturbance: new harmonics and margins per plane, same models."""
        load = self._constant_axial(config, self.geometry)
        self.planes = [build_plane(config, self.geometry, p.name, self._phase_offset, p.modal, p.axial, load)
                       for p in self.planes]
        for plane, stream in zip(self.planes, self._streams):
            set_harmonics(stream, plane)
        self._legacy()
        self.margins_version += 1

    def _legacy(self) -> None:
        """The single-plane names: the thickness plane's model, stepper, margins, harmonics."""
        first = self.planes[0]
        self.modal, self.stepper, self.margins, self.harmonics = first.modal, first.stepper, first.margins, \
            first.harmonics
        self._stream = self._streams[0]
        g, eps, phi = first.harmonics[0]
        self.disturbance_harmonic = (self.config["disturbance.amplitude"], eps, phi)

    def check(self, changes: dict[str, Any], build: bool = False) -> dict[str, Any]:
        """Validate ``changes`` (raises ParameterError); returns the config they lead to at reset.

        Both configurations that can result must be valid: the current one with the live part of
        ``changes`` (applied at the next step) and the one after the next ``reset`` (current plus
        pending plus all of ``changes``). With ``build`` (or when a reset parameter changes) the
        model of the latter is built too, e.g. ``forcing: paper`` with a tip mass is refused.
        """
        live = {n: v for n, v in changes.items() if SPEC_BY_NAME.get(n) and SPEC_BY_NAME[n].applies == "live"}
        try:
            now = validate({**self.config, **live})
        except ParameterError as err:
            # Refused only because of the running dt while another waits for the reset: say so.
            dt = {**self._pending_reset, **changes}.get("sim.dt", self.config["sim.dt"])
            try:
                validate({**self.config, **live, "sim.dt": dt})
            except ParameterError:
                raise err from None
            raise ParameterError(err.name, err.value, f"{err.allowed}; the live value applies now, "
                                                      f"sim.dt = {dt!r} only at the next reset") from None
        motion = {"motion.profile", "motion.acceleration", "motion.axis"} & set(live)
        if self.geometry.axial_loaded and motion:
            check_buckling(self.planes, now, self.geometry.static_axial, self._constant_axial(now, self.geometry))
        candidate = validate({**self.config, **self._pending_reset, **changes})
        if build or any(SPEC_BY_NAME[n].applies == "reset" for n in changes) or (motion and self._pending_reset):
            self._build(candidate)  # what the next reset builds, pending values included
        return candidate

    def apply(self, changes: dict[str, Any]) -> list[str]:
        """Validate all ``changes`` together, then apply them (live) or keep them for ``reset``.

        Nothing is applied unless everything is valid. Returns the names held for reset.
        """
        self.check(changes)
        live = {n: v for n, v in changes.items() if SPEC_BY_NAME[n].applies == "live"}
        held = {n: v for n, v in changes.items() if SPEC_BY_NAME[n].applies != "live"}
        if live:
            merged = dict(self.config)
            merged.update(live)
            config = validate(merged)
            old_profile = self.config["motion.profile"]
            load = self._constant_axial(config, self.geometry)
            new_load = self.geometry.axial_loaded and load != self._constant_axial(self.config, self.geometry)
            if any(n.startswith(("disturbance.", "stability.")) for n in live):
                # A new ε keeps the disturbance's phase εt + φ continuous (s does not jump; ṡ changes by
                # γ(ε_new − ε_old) cos θ):
                # the engine adds (ε_old − ε_new) t to φ. γ or φ themselves change at once.
                self._phase_offset += (self.config["disturbance.frequency"] - config["disturbance.frequency"]) * self.time
                self.config = config
                self._rebuild_harmonics(config)
            elif new_load:  # the margins' axial load only (a constant acceleration along the arm)
                self.planes = [with_margins(p, config, load) for p in self.planes]
                self._legacy()
                self.margins_version += 1
            self.config = config
            if config["motion.profile"] != old_profile:
                self._enter_profile(config["motion.profile"])
        self._pending_reset.update(held)
        return sorted(held)

    @property
    def pending_reset(self) -> dict[str, Any]:
        return dict(self._pending_reset)

    def reset(self) -> None:
        """Back to t = 0 and the initial conditions; pending beam/model/dt values take effect."""
        merged = dict(self.config)
        merged.update(self._pending_reset)
        c = validate(merged)
        geo, planes = self._build(c)  # raises before anything changes
        self.config, self._pending_reset = c, {}
        self.geometry, self.planes = geo, planes
        self.margins_version = getattr(self, "margins_version", 0) + 1
        self.dt = c["sim.dt"]
        static = geo.static_axial
        self._streams = [make_stream(p, c, static, initial_state(p, c, static)) for p in planes]
        axial = len(planes) > 1 and all(p.axial is not None for p in planes)
        self._fused = AxialStreams(self._streams) if axial else None
        self._legacy()
        self.step_index = 0
        joints = len(geo.joints)
        self.joint_position0 = [0.0] * joints
        self.joint_velocity0 = [0.0] * joints
        if c["motion.profile"] == "constant_velocity":
            self.joint_velocity0[geo.motion_joint] = c["motion.velocity"] * geo.motion_sign
        self.references: list[Reference | None] = [None] * joints
        self._hold = [0.0] * joints
        self._phase_offset = 0.0
        self.peak_tip_deflection = 0.0
        # Compression along the arm: its smallest buckling load over the planes [m/s²] (inf without
        # an axial load), the largest compression since the reset and, over the engine's life, the
        # steps that ended at or past buckling (a servo move along the arm can get there).
        self.buckling_load = min((p.axial.buckling_acceleration() for p in planes if p.axial is not None),
                                 default=math.inf)
        self.peak_compression = 0.0
        self.buckled_steps = getattr(self, "buckled_steps", 0)

    # The first joint's names (the paper's stage).
    @property
    def stage_position0(self) -> float:
        return self.joint_position0[0]

    @stage_position0.setter
    def stage_position0(self, value: float) -> None:
        self.joint_position0[0] = value

    @property
    def stage_velocity0(self) -> float:
        return self.joint_velocity0[0]

    @stage_velocity0.setter
    def stage_velocity0(self, value: float) -> None:
        self.joint_velocity0[0] = value

    @property
    def reference(self) -> Reference | None:
        return self.references[0]

    def _enter_profile(self, profile: str) -> None:
        # Every joint holds where it is (the constant profiles' other joints, and hold itself).
        self._hold = list(self.joint_position0)
        if profile == "setpoint":  # start from where the stage is, not from an input seen earlier
            self.references = [Reference(np.array([self.time]), np.array([p]), None, None)
                               for p in self.joint_position0]

    # -- inputs -------------------------------------------------------------------------------
    def set_reference(self, reference: Reference | dict[int, Reference]) -> None:
        """Track ``reference`` (times relative to now) from the next step; only used while
        motion.profile is setpoint (selecting setpoint later starts from the current position).

        ``reference`` is one joint's (the first: the paper's stage) or a ``{joint index:
        Reference}`` of a multi-joint setpoint or trajectory (``reference_from_message``); joints
        it does not name keep what they track. A trajectory whose first point lies in the future is
        started from the joint's current position (and velocity, when the trajectory has
        velocities), so the stage moves to it along the trajectory's own interpolation instead of
        jumping.
        """
        per_joint = reference if isinstance(reference, dict) else {0: reference}
        for j, one in per_joint.items():
            ref = one.shifted(self.time)
            if ref.times.size > 1 and ref.times[0] > self.time:
                vel = None if ref.velocities is None else np.concatenate([[self.joint_velocity0[j]], ref.velocities])
                ref = Reference(np.concatenate([[self.time], ref.times]),
                                np.concatenate([[self.joint_position0[j]], ref.positions]), vel, None)
            self.references[j] = ref

    # -- stepping -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.step_index * self.dt

    def _servo(self, j: int, r: float, rd: float, rdd: float) -> float:
        ws = self.config["stage.servo_bandwidth"]
        return rdd + 2.0 * ws * (rd - self.joint_velocity0[j]) + ws * ws * (r - self.joint_position0[j])

    def _profile_acceleration(self, j: int = 0) -> float:
        """s̈0 of joint ``j`` for the next step (the motion joint follows motion.profile, the others
        hold under the constant profiles)."""
        c = self.config
        profile = c["motion.profile"]
        moving = j == self.geometry.motion_joint
        if profile == "constant_acceleration" and moving:
            return self._signed("motion.acceleration")
        if profile == "constant_velocity" and moving:
            acc = 2.0 * c["stage.servo_bandwidth"] * (self._signed("motion.velocity") - self.joint_velocity0[j])
        elif profile == "setpoint":
            ref = self.references[j]
            acc = self._servo(j, self.joint_position0[j], 0.0, 0.0) if ref is None else self._servo(j, *ref.at(self.time))
        else:
            acc = self._servo(j, self._hold[j], 0.0, 0.0)
        limit = c["stage.max_acceleration"]
        return min(max(acc, -limit), limit)

    def _signed(self, name: str) -> float:
        """motion.acceleration / motion.velocity along the motion joint (negated for ``-`` axes)."""
        value = self.config[name]
        return value if self.geometry.motion_sign > 0 else -value

    def step(self) -> None:
        """Advance one dt (a block of one step: the same numbers as any other cut, see ``advance``)."""
        self.advance(1)

    def _at_rest(self, j: int) -> bool:
        """Joint ``j`` holds exactly where it is, at rest: its servo commands exactly 0."""
        return self.joint_velocity0[j] == 0.0 and self.joint_position0[j] == self._hold[j]

    def _target_reached(self, j: int) -> bool:
        """Joint ``j`` rests exactly on a setpoint without feed-forward (or on none): its servo
        commands exactly 0 for any number of steps."""
        ref = self.references[j]
        if self.joint_velocity0[j] != 0.0:
            return False
        return ref is None or (ref.times.size == 1 and ref.velocities is None and ref.accelerations is None
                               and float(ref.positions[0]) == self.joint_position0[j])

    def _joint_block(self, j: int, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """s̈0, s0, ṡ0 after each step and s̈0 after the block's last step, for joint ``j``."""
        dt, c = self.dt, self.config
        profile, moving = c["motion.profile"], j == self.geometry.motion_joint
        holds = profile == "hold" or (profile in ("constant_acceleration", "constant_velocity") and not moving)
        if (profile == "constant_acceleration" and moving) or (holds and self._at_rest(j)) \
                or (profile == "setpoint" and self._target_reached(j)):
            # s̈0 = a (or 0 at rest), no servo: no call per step. v += a dt and s += v dt + ½ a dt²
            # step after step, as running sums (np.cumsum adds in order, so these are the loop's
            # own roundings, whatever the block).
            a = float(self._signed("motion.acceleration")) if moving and profile == "constant_acceleration" else 0.0
            if steps == 1:  # the running sums below for one step, in Python floats (the same roundings)
                v0, p0 = self.joint_velocity0[j], self.joint_position0[j]
                v1, p1 = v0 + a * dt, p0 + (v0 * dt + 0.5 * a * dt * dt)
                self.joint_position0[j], self.joint_velocity0[j] = p1, v1
                acc = np.array([a])
                return acc, np.array([p1]), np.array([v1]), acc
            if a == 0.0 and self.joint_velocity0[j] == 0.0:  # at rest: what the running sums below give
                p = self.joint_position0[j] + 0.0
                self.joint_position0[j], self.joint_velocity0[j] = p, 0.0
                zeros = np.zeros(steps)
                return zeros, np.full(steps, p), zeros, zeros
            acc = np.full(steps, a)
            velocities = np.cumsum(np.concatenate(([self.joint_velocity0[j]], np.full(steps, a * dt))))
            increments = velocities[:-1] * dt + 0.5 * a * dt * dt
            positions = np.cumsum(np.concatenate(([self.joint_position0[j]], increments)))[1:]
            velocities = velocities[1:]
            self.joint_position0[j], self.joint_velocity0[j] = float(positions[-1]), float(velocities[-1])
            return acc, positions, velocities, acc
        return self._servo_block(j, steps, profile, moving)

    def _servo_block(self, j: int, steps: int, profile: str, moving: bool) -> tuple:
        """``_joint_block`` through the servo, step after step: ``_profile_acceleration``'s and
        ``_servo``'s arithmetic, the operations in the same order, with the configuration read once."""
        c, dt, first = self.config, self.dt, self.step_index
        ws = c["stage.servo_bandwidth"]
        two_ws, ws2 = 2.0 * ws, ws * ws
        limit = c["stage.max_acceleration"]
        low = -limit
        p, v = self.joint_position0[j], self.joint_velocity0[j]
        ref = self.references[j] if profile == "setpoint" else None
        target_v = self._signed("motion.velocity") if profile == "constant_velocity" and moving else None
        hold = self._hold[j]
        acc, positions, velocities = [], [], []
        for i in range(steps):
            if target_v is not None:
                a = two_ws * (target_v - v)
            elif ref is not None:
                r, rd, rdd = ref.at((first + i) * dt)
                a = rdd + two_ws * (rd - v) + ws2 * (r - p)
            elif profile == "setpoint":
                a = 0.0 + two_ws * (0.0 - v) + ws2 * (p - p)
            else:
                a = 0.0 + two_ws * (0.0 - v) + ws2 * (hold - p)
            a = min(max(a, low), limit)
            p += v * dt + 0.5 * a * dt * dt
            v += a * dt
            acc.append(a)
            positions.append(p)
            velocities.append(v)
        self.joint_position0[j], self.joint_velocity0[j] = p, v
        return np.array(acc), np.array(positions), np.array(velocities), None

    def advance(self, steps: int) -> Frame:
        """Advance ``steps`` steps of dt and return every published quantity after each of them.

        The modal state follows the exact recurrence of ``ModalStream`` (or ``AxialStream``) and
        each joint its servo law with s̈0 held over each step; both are computed so that the
        result does not depend on how a run is cut into blocks (a run advanced 1 + 999 steps
        equals one advanced 1000, to the bit), which keeps re-simulation bit-exact whatever blocks
        the node ran. Inputs and parameter changes apply only between blocks (``apply_boundary``).
        """
        if steps < 1:
            raise ValueError(f"steps must be at least 1, got {steps}")
        first = self.step_index
        joints = [self._joint_block(j, steps) for j in range(len(self.geometry.joints))]
        self.step_index = first + steps
        acc = [block[0] for block in joints]
        after = []
        for j, block in enumerate(joints):
            if block[3] is not None:
                after.append(block[3])
            else:  # what the servo commands after each step: the next step's s̈0
                after.append(np.concatenate([block[0][1:], [self._profile_acceleration(j)]]))
        kick = self._axial_kicks(first, steps, acc)
        inputs = [transverse_input(plane, acc, steps) for plane in self.planes]
        if self._fused is not None:  # every plane under the axial load: one product a step
            modal = self._fused.advance(first, inputs, kick)
        else:
            modal = [stream.advance(first, u) if plane.axial is None else stream.advance(first, u, kick)
                     for plane, stream, u in zip(self.planes, self._streams, inputs)]
        frame = self._frame(first, modal, [b[1] for b in joints], [b[2] for b in joints], after)
        peak = float(np.abs(frame.tip).max())
        if peak > self.peak_tip_deflection:
            self.peak_tip_deflection = peak
        if frame.axial is not None:  # the counters as of each row, and after the block
            peaks = np.maximum.accumulate(np.maximum(-frame.axial, self.peak_compression))
            buckled = self.buckled_steps + np.cumsum(frame.axial <= -self.buckling_load, dtype=np.int64)
            self.peak_compression, self.buckled_steps = float(peaks[-1]), int(buckled[-1])
            frame = dataclasses.replace(frame, buckled_steps=buckled, peak_compression=peaks)
        return frame

    def _axial_kicks(self, first: int, steps: int, acc: list[np.ndarray]) -> np.ndarray | None:
        """∫ (a_ax − g·e_a) dt over each step [m/s]: −Σ ±s̈0_j dt of the joints along the arm,
        plus the disturbance's axial part ±γε [cos θ_k − cos θ_{k+1}] (its exact integral)."""
        geo = self.geometry
        if not geo.axial_loaded:
            return None
        dt = self.dt
        kick = np.zeros(steps)
        for j, sign in geo.joints_along(geo.axis):
            kick = kick - sign * acc[j] * dt
        sign = geo.disturbance_sign(geo.axis)
        if sign:
            g, eps, phi = self.disturbance_harmonic
            theta = eps * (np.arange(first, first + steps + 1, dtype=np.int64) * dt) + phi
            cos = np.cos(theta)
            kick = kick + sign * g * eps * (cos[:-1] - cos[1:])
        return kick

    def _paper_frame(self, first: int, modal: list, positions: list, velocities: list, after: list) -> Frame:
        """``_frame`` of the paper's layout (``Geometry.is_paper``) with the single-plane engine's
        operations: the same numbers as the general path, in fewer numpy calls (the real-time loop
        builds one a millisecond)."""
        (eta, eta_dot), = modal
        steps = np.arange(first + 1, first + 1 + eta.shape[0], dtype=np.int64)
        g, eps, phi = self.disturbance_harmonic
        theta = eps * (steps * self.dt) + phi
        sin, cos = np.sin(theta), np.cos(theta)
        acc = after[0] - g * eps * eps * sin
        m = self.modal
        eta_ddot = -2.0 * m.zeta * m.omega * eta_dot - m.omega**2 * eta - m.tip_participation * acc[:, None]
        force = (self.config["stage.mass"] + m.beam.beam_mass + m.beam.tip_mass) * acc
        for i in range(m.omega.size):
            force = force + m.mass_participation[i] * eta_ddot[:, i]
        position, velocity = positions[0] + g * sin, velocities[0] + g * eps * cos
        tip = eta.sum(axis=1)
        count = steps.size
        carriage, deflection, tip_position = np.zeros((count, 3)), np.zeros((count, 3)), np.zeros((count, 3))
        carriage[:, 1] = position
        deflection[:, 1] = tip
        tip_position[:, 0] = m.beam.length
        tip_position[:, 1] = position + tip
        return Frame(steps=steps, stage_position=position, stage_velocity=velocity, stage_acceleration=acc,
                     drive_force=force, eta=eta, eta_dot=eta_dot, tip=tip, joint_position=position[:, None],
                     joint_velocity=velocity[:, None], joint_effort=force[:, None], carriage=carriage,
                     deflection=deflection, tip_position=tip_position, plane_eta=(eta,), axial=None)

    def _frame(self, first: int, modal: list, positions: list, velocities: list, after: list) -> Frame:
        """Every published quantity after each step of a block (``Frame``), from the joints' commanded
        motion and the planes' modal states; the disturbance is added where it moves the carriage."""
        if self.geometry.is_paper:
            return self._paper_frame(first, modal, positions, velocities, after)
        steps = np.arange(first + 1, first + 1 + positions[0].size, dtype=np.int64)
        g, eps, phi = self.disturbance_harmonic
        geo = self.geometry
        if geo.disturbance_direction < 0:  # the carriage moves by −γ sin(εt + φ) along the axis
            g = -g
        theta = eps * (steps * self.dt) + phi
        sin, cos = np.sin(theta), np.cos(theta)
        along = [axis == geo.disturbance_axis for axis in geo.joint_axis]
        acc = [a - g * eps * eps * sin if on else a for a, on in zip(after, along)]
        pos = [p + g * sin if on else p for p, on in zip(positions, along)]
        vel = [v + g * eps * cos if on else v for v, on in zip(velocities, along)]
        dist_acc = g * eps * eps * sin  # −(the disturbance's acceleration along +its axis), g signed

        def along_axis(d) -> int:  # ±1 when d is ± the disturbance's world axis (g carries its sign)
            return d.sign if d.index == geo.disturbance_axis else 0
        axial = None
        if geo.axial_loaded:
            axial = np.full(steps.size, geo.static_axial)
            for j, sign in geo.joints_along(geo.axis):
                axial = axial - sign * after[j]
            sign = along_axis(geo.axis)
            if sign:
                axial = axial + sign * dist_acc
        eta_ddot = []
        for plane, (eta, eta_dot) in zip(self.planes, modal):
            u = transverse_input(plane, after, steps.size)
            sign = along_axis(plane.direction)
            u = u - dist_acc if sign > 0 else (u + dist_acc if sign < 0 else u)
            eta_ddot.append(acceleration_of(plane, eta, eta_dot, u, axial))
        effort = [self._effort(j, acc[j], eta_ddot) for j in range(len(geo.joints))]
        tips = [eta.sum(axis=1) for eta, _ in modal]
        carriage = self._carriage(pos, sin, g, steps.size)
        deflection = np.zeros((steps.size, 3))
        for plane, tip in zip(self.planes, tips):
            deflection[:, plane.direction.index] = tip if plane.direction.sign > 0 else -tip
        tip_position = carriage.copy()
        tip_position[:, geo.axis.index] += self.modal.beam.length * geo.axis.sign
        tip_position += deflection
        return Frame(steps=steps, stage_position=pos[0], stage_velocity=vel[0], stage_acceleration=acc[0],
                     drive_force=effort[0], eta=modal[0][0], eta_dot=modal[0][1], tip=tips[0],
                     joint_position=_columns(pos), joint_velocity=_columns(vel),
                     joint_effort=_columns(effort), carriage=carriage, deflection=deflection,
                     tip_position=tip_position, plane_eta=tuple(m[0] for m in modal), axial=axial)

    def _effort(self, j: int, acc: np.ndarray, eta_ddot: list) -> np.ndarray:
        """Joint j's drive force: (m_s + ρAL + M_t)(s̈_j − g·e_j) + Σ_p ±Σ_n (L_n/φ_n(L)) η̈_pn over
        the planes that bend along the joint's axis (``Trajectory.drive_force`` per joint)."""
        geo = self.geometry
        m = self.modal
        gravity = geo.gravity[geo.joint_axis[j]]
        force = (self.config["stage.mass"] + m.beam.beam_mass + m.beam.tip_mass) * (acc if gravity == 0.0 else acc - gravity)
        for plane, ddot in zip(self.planes, eta_ddot):
            if plane.direction.index != geo.joint_axis[j]:
                continue
            mp = plane.modal.mass_participation
            for i in range(mp.size):
                force = force + mp[i] * ddot[:, i] if plane.direction.sign > 0 else force - mp[i] * ddot[:, i]
        return force

    def _carriage(self, positions: list, sin: np.ndarray, g: float, count: int) -> np.ndarray:
        """The carriage's world position (N, 3): the joints along their axes, and the disturbance
        along its axis when no joint moves along it."""
        geo = self.geometry
        out = np.zeros((count, 3))
        for axis in range(3):
            parts = [p for p, a in zip(positions, geo.joint_axis) if a == axis]
            if parts:
                out[:, axis] = parts[0]
            elif axis == geo.disturbance_axis and g != 0.0:
                out[:, axis] = g * sin
        return out

    def apply_boundary(self, changes: dict[str, Any] | None = None, reset: bool = False,
                       reference: Reference | None = None) -> Boundary:
        """Everything that takes effect between two blocks, in the one order the node and
        re-simulation share: parameter changes, then a reset, then the newest input.

        A change that fails validation (refused when it was set; defensive here) or a reset whose
        pending values do not build is reported in the result, with nothing of it applied; the
        rest still applies.
        """
        result = Boundary()
        if changes:
            try:
                result.held = self.apply(changes)
                result.applied = dict(changes)
            except ParameterError as err:
                result.change_error = err
        if reset:
            try:
                self.reset()
                result.reset = True
            except ParameterError as err:
                result.reset_error = err
        if reference is not None:
            self.set_reference(reference)
        return result

    # -- outputs ------------------------------------------------------------------------------
    def floquet(self) -> list:
        """Floquet exponent and tongue margin of each plane (``ftrm_ros.sim.floquet_margins``; the
        tongue search takes about a second when the disturbance shakes the arm along its axis)."""
        from ftrm_ros.sim.floquet_margins import configuration_floquet
        return configuration_floquet(self.config, self.geometry, self.planes,
                                     self._constant_axial(self.config, self.geometry))

    @property
    def state(self) -> np.ndarray:
        """(η_n, η̇_n) after the last step, (num_modes, 2) [m, m/s]."""
        return self._stream.state

    @property
    def tip_deflection(self) -> float:
        """w(L, t) [m]."""
        return float(self.state[:, 0].sum())

    @property
    def tip_velocity(self) -> float:
        return float(self.state[:, 1].sum())

    def disturbance(self) -> tuple[float, float, float]:
        """(position, velocity, acceleration) of the harmonic disturbance along +disturbance.axis at
        the current time."""
        g, eps, phi = self.disturbance_harmonic
        if self.geometry.disturbance_direction < 0:
            g = -g
        theta = eps * self.time + phi
        return g * math.sin(theta), g * eps * math.cos(theta), -g * eps * eps * math.sin(theta)

    def stage(self) -> tuple[float, float, float]:
        """s, ṡ, s̈ of the first joint [m, m/s, m/s²] (commanded motion plus the disturbance when
        it shakes this joint's axis)."""
        dp, dv, da = self.disturbance()
        if self.geometry.joint_axis[0] != self.geometry.disturbance_axis:
            dp = dv = da = 0.0
        return self.stage_position0 + dp, self.stage_velocity0 + dv, self._profile_acceleration() + da

    def drive_force(self) -> float:
        """(m_s + ρAL + M_t) s̈ + Σ (L_n/φ_n(L)) η̈_n [N] (see ``Trajectory.drive_force``)."""
        m = self.modal
        _, _, acc = self.stage()
        eta, eta_dot = self.state[:, 0], self.state[:, 1]
        eta_ddot = -2.0 * m.zeta * m.omega * eta_dot - m.omega**2 * eta - m.tip_participation * acc
        rigid = (self.config["stage.mass"] + m.beam.beam_mass + m.beam.tip_mass) * acc
        return float(rigid + m.mass_participation @ eta_ddot)

    @property
    def large_deflection(self) -> bool:
        return is_large_deflection(self.tip_deflection, self.modal.beam.length)
