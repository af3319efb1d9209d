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

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftrm_ros.model.errors import ParameterError
from ftrm_ros.model.modes import ModalModel, build_modal_model
from ftrm_ros.model.params import BeamParams, Damping, ModelParams
from ftrm_ros.model.simulate import InitialConditions
from ftrm_ros.model.stability import ModeMargins, is_large_deflection, margins
from ftrm_ros.model.stepper import ModalStepper
from ftrm_ros.sim.parameters import SPEC_BY_NAME, validate

#: Inputs beyond these are rejected as absurd (metres, m/s, m/s², points).
MAX_POSITION = 1e3
MAX_VELOCITY = 1e2
MAX_ACCELERATION = 1e4
MAX_TRAJECTORY_POINTS = 10_000
#: A serialised stage/trajectory larger than this is refused before it is decoded (10 000 points
#: of one joint with velocities take ~0.5 MB; decoding 10⁶ points would hold the node ~30 s).
MAX_TRAJECTORY_BYTES = 2_000_000
MAX_TRAJECTORY_DURATION = 1e5
#: How long a setpoint's velocity/acceleration feed-forward is extrapolated [s].
SETPOINT_HORIZON_S = 0.1


class InputError(ValueError):
    """A setpoint or trajectory message that cannot be used; the message says why."""


@dataclass(frozen=True)
class Reference:
    """What the stage servo tracks: r(t) with optional feed-forward ṙ, r̈."""

    times: np.ndarray            # absolute simulation times [s] (one entry for a setpoint)
    positions: np.ndarray        # [m]
    velocities: np.ndarray | None  # [m/s] or None (position-only)
    accelerations: np.ndarray | None  # [m/s²] or None

    def at(self, t: float) -> tuple[float, float, float]:
        """(r, ṙ, r̈) at time t.

        A setpoint (one point) with feed-forward is extrapolated, r = p + vτ + ½aτ², for
        τ = t − t0 up to ``SETPOINT_HORIZON_S`` and then held (no feed-forward): a stream's next
        setpoint supersedes it long before, and a stream that stops leaves the stage at rest
        instead of running away or settling off target. A trajectory holds its first point before
        it and its last after it; between points r is linear in position (ṙ the segment slope), or
        cubic Hermite when velocities are given.
        """
        times, pos = self.times, self.positions
        if times.size == 1:
            v = 0.0 if self.velocities is None else float(self.velocities[0])
            a = 0.0 if self.accelerations is None else float(self.accelerations[0])
            tau = min(max(t - times[0], 0.0), SETPOINT_HORIZON_S)
            moving = t - times[0] < SETPOINT_HORIZON_S
            return (float(pos[0] + v * tau + 0.5 * a * tau * tau),
                    v + a * tau if moving else 0.0, a if moving else 0.0)
        if t < times[0]:
            return float(pos[0]), 0.0, 0.0
        if t >= times[-1]:
            return float(pos[-1]), 0.0, 0.0
        k = int(np.searchsorted(times, t, side="right") - 1)
        h = times[k + 1] - times[k]
        u = (t - times[k]) / h
        if self.velocities is None:
            slope = (pos[k + 1] - pos[k]) / h
            return float(pos[k] + u * (pos[k + 1] - pos[k])), float(slope), 0.0
        v0, v1 = self.velocities[k], self.velocities[k + 1]
        p0, p1 = pos[k], pos[k + 1]
        h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
        d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
        e00, e10, e01, e11 = 12 * u - 6, 6 * u - 4, -12 * u + 6, 6 * u - 2
        r = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1
        rd = (d00 * p0 + d10 * h * v0 + d01 * p1 + d11 * h * v1) / h
        rdd = (e00 * p0 + e10 * h * v0 + e01 * p1 + e11 * h * v1) / h**2
        return float(r), float(rd), float(rdd)

    def shifted(self, offset: float) -> Reference:
        """The same reference with its times moved by ``offset`` [s]."""
        return Reference(self.times + offset, self.positions, self.velocities, self.accelerations)



def _finite_array(name: str, values: Sequence[float], limit: float, expected_length: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} is not a list of numbers") from None
    if arr.ndim != 1:
        raise InputError(f"{name} must be one-dimensional")
    if expected_length is not None and arr.size != expected_length:
        raise InputError(f"{name} has {arr.size} values, expected {expected_length}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} contains NaN or infinity")
    if arr.size and np.abs(arr).max() > limit:
        raise InputError(f"{name} has a magnitude above {limit:g}")
    return arr


def make_setpoint(t: float, positions: Sequence[float], velocities: Sequence[float] = (),
                  accelerations: Sequence[float] = ()) -> Reference:
    """A setpoint (JointTrajectoryPoint's arrays) applied at time t; raises InputError."""
    pos = _finite_array("positions", positions, MAX_POSITION)
    if pos.size != 1:
        raise InputError(f"positions must hold exactly one value (the stage), got {pos.size}")
    vel = _finite_array("velocities", velocities, MAX_VELOCITY)
    acc = _finite_array("accelerations", accelerations, MAX_ACCELERATION)
    for name, arr in (("velocities", vel), ("accelerations", acc)):
        if arr.size not in (0, 1):
            raise InputError(f"{name} must be empty or hold one value, got {arr.size}")
    return Reference(np.array([t]), pos, vel if vel.size else None, acc if acc.size else None)


def make_trajectory(t: float, joint_names: Sequence[str], times_from_start: Sequence[float],
                    positions: Sequence[Sequence[float]], velocities: Sequence[Sequence[float]] = ()) -> Reference:
    """A JointTrajectory for joint ``stage`` starting at time t; raises InputError with the reason."""
    names = list(joint_names)
    if names and "stage" not in names:
        raise InputError(f"joint_names {names[:5]} do not include 'stage'")
    column = names.index("stage") if names else 0
    count = len(times_from_start)
    if count == 0:
        raise InputError("trajectory has no points")
    if count > MAX_TRAJECTORY_POINTS:
        raise InputError(f"trajectory has {count} points, more than {MAX_TRAJECTORY_POINTS}")
    rel = _finite_array("time_from_start", times_from_start, MAX_TRAJECTORY_DURATION)
    if np.any(rel < 0):
        raise InputError("time_from_start must not be negative")
    if np.any(np.diff(rel) <= 0):
        raise InputError("time_from_start must increase strictly from point to point")
    width = max(len(names), 1)
    if len(positions) != count:
        raise InputError(f"positions has {len(positions)} rows for {count} points")
    given = [len(v) for v in velocities]
    have_velocity = any(given)
    if have_velocity and (len(given) != count or any(g != width for g in given)):
        raise InputError(f"velocities must hold {width} value(s) on every point, or be empty on all")
    pos = np.empty(count)
    vel = np.empty(count)
    for i in range(count):
        point = positions[i]
        if len(point) != width:
            raise InputError(f"point {i} has {len(point)} positions for {width} joints")
        pos[i] = point[column]
        if have_velocity:
            vel[i] = velocities[i][column]
    pos = _finite_array("positions", pos, MAX_POSITION)
    vel_arr = _finite_array("velocities", vel, MAX_VELOCITY) if have_velocity else None
    return Reference(t + rel, pos, vel_arr, None)


def reference_from_message(kind: str, msg: Any) -> Reference:
    """A Reference starting at t = 0 from a JointTrajectoryPoint (``setpoint``) or a
    JointTrajectory (``trajectory``) message (duck-typed: only its fields are read).

    Raises InputError with the reason when the message cannot be used. The node and the
    re-simulation both go through here, then hand the result to ``Engine.set_reference``, which
    places it at the step it is applied at.
    """
    if kind == "setpoint":
        return make_setpoint(0.0, msg.positions, msg.velocities, msg.accelerations)
    if kind == "trajectory":
        rel = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]
        return make_trajectory(0.0, msg.joint_names, rel, [p.positions for p in msg.points],
                               [p.velocities for p in msg.points])
    raise ValueError(f"unknown reference kind {kind!r}")


class Engine:
    """Steps the FTRM on a fixed dt grid; all physics from ``ftrm_ros.model``."""

    def __init__(self, config: dict[str, Any] | None = None):
        self.config = validate(config or {})
        self._pending_reset: dict[str, Any] = {}
        self.reset()

    # -- configuration -------------------------------------------------------------------------
    def _build(self, config: dict[str, Any]) -> tuple[ModalModel, ModalStepper, ModeMargins, tuple]:
        """Model, stepper, margins and harmonics for ``config`` (no state is touched)."""
        c = config
        beam = BeamParams(c["beam.length"], c["beam.width"], c["beam.thickness"], c["beam.youngs_modulus"],
                          c["beam.density"], c["beam.tip_mass"])
        modal = build_modal_model(
            beam, ModelParams(c["model.num_modes"], c["model.forcing"], Damping(c["beam.damping_ratio"])))
        return (modal, *self._build_stepper(modal, c))

    @staticmethod
    def _build_stepper(modal: ModalModel, c: dict[str, Any], phase_offset: float = 0.0
                       ) -> tuple[ModalStepper, ModeMargins, tuple]:
        harmonics = ((c["disturbance.amplitude"], c["disturbance.frequency"], c["disturbance.phase"] + phase_offset),)
        stepper = ModalStepper(modal.omega, modal.zeta, modal.tip_participation, c["sim.dt"], harmonics)
        return stepper, margins(modal, harmonics, c["stability.criterion"], c["stability.tolerance"]), harmonics

    def check(self, changes: dict[str, Any], build: bool = False) -> dict[str, Any]:
        """Validate ``changes`` (raises ParameterError); returns the config they lead to at reset.

        Both configurations that can result must be valid: the current one with the live part of
        ``changes`` (applied at the next step) and the one after the next ``reset`` (current plus
        pending plus all of ``changes``). With ``build`` (or when a reset parameter changes) the
        model of the latter is built too, e.g. ``forcing: paper`` with a tip mass is refused.
        """
        live = {n: v for n, v in changes.items() if SPEC_BY_NAME.get(n) and SPEC_BY_NAME[n].applies == "live"}
        try:
            validate({**self.config, **live})
        except ParameterError as err:
            # Refused only because of the running dt while another waits for the reset: say so.
            dt = {**self._pending_reset, **changes}.get("sim.dt", self.config["sim.dt"])
            try:
                validate({**self.config, **live, "sim.dt": dt})
            except ParameterError:
                raise err from None
            raise ParameterError(err.name, err.value, f"{err.allowed}; the live value applies now, "
                                                      f"sim.dt = {dt!r} only at the next reset") from None
        candidate = validate({**self.config, **self._pending_reset, **changes})
        if build or any(SPEC_BY_NAME[n].applies == "reset" for n in changes):
            self._build(candidate)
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
            if any(n.startswith(("disturbance.", "stability.")) for n in live):
                # A new ε keeps the disturbance's phase εt + φ continuous (s does not jump; ṡ changes by
                # γ(ε_new − ε_old) cos θ):
                # the engine adds (ε_old − ε_new) t to φ. γ or φ themselves change at once.
                self._phase_offset += (self.config["disturbance.frequency"] - config["disturbance.frequency"]) * self.time
                self.stepper, self.margins, self.harmonics = self._build_stepper(self.modal, config, self._phase_offset)
                self.margins_version += 1
            old_profile = self.config["motion.profile"]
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
        built = self._build(c)  # raises before anything changes
        initial = InitialConditions(c["initial.tip_deflection"], c["initial.tip_velocity"])
        self.config, self._pending_reset = c, {}
        self.modal, self.stepper, self.margins, self.harmonics = built
        self.margins_version = getattr(self, "margins_version", 0) + 1
        self.dt = c["sim.dt"]
        self.state = initial.modal_state(self.modal)
        self.step_index = 0
        self.stage_position0 = 0.0
        self.stage_velocity0 = c["motion.velocity"] if c["motion.profile"] == "constant_velocity" else 0.0
        self.reference: Reference | None = None
        self._hold_position = 0.0
        self._phase_offset = 0.0
        self.peak_tip_deflection = 0.0

    def _enter_profile(self, profile: str) -> None:
        if profile == "hold":
            self._hold_position = self.stage_position0
        if profile == "setpoint":  # start from where the stage is, not from an input seen earlier
            self.reference = Reference(np.array([self.time]), np.array([self.stage_position0]), None, None)

    # -- inputs -------------------------------------------------------------------------------
    def set_reference(self, reference: Reference) -> None:
        """Track ``reference`` (times relative to now) from the next step; only used while
        motion.profile is setpoint (selecting setpoint later starts from the current position).

        A trajectory whose first point lies in the future is started from the stage's current
        position (and velocity, when the trajectory has velocities), so the stage moves to it
        along the trajectory's own interpolation instead of jumping.
        """
        ref = reference.shifted(self.time)
        if ref.times.size > 1 and ref.times[0] > self.time:
            vel = None if ref.velocities is None else np.concatenate([[self.stage_velocity0], ref.velocities])
            ref = Reference(np.concatenate([[self.time], ref.times]),
                            np.concatenate([[self.stage_position0], ref.positions]), vel, None)
        self.reference = ref

    # -- stepping -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.step_index * self.dt

    def _servo(self, r: float, rd: float, rdd: float) -> float:
        ws = self.config["stage.servo_bandwidth"]
        return rdd + 2.0 * ws * (rd - self.stage_velocity0) + ws * ws * (r - self.stage_position0)

    def _profile_acceleration(self) -> float:
        c = self.config
        profile = c["motion.profile"]
        if profile == "constant_acceleration":
            return c["motion.acceleration"]
        if profile == "constant_velocity":
            acc = 2.0 * c["stage.servo_bandwidth"] * (c["motion.velocity"] - self.stage_velocity0)
        elif profile == "hold":
            acc = self._servo(self._hold_position, 0.0, 0.0)
        else:
            if self.reference is None:
                acc = self._servo(self.stage_position0, 0.0, 0.0)
            else:
                acc = self._servo(*self.reference.at(self.time))
        limit = c["stage.max_acceleration"]
        return min(max(acc, -limit), limit)

    def step(self) -> None:
        """Advance one dt: modal state exactly, stage with s̈0 held over the step."""
        acc = self._profile_acceleration()
        self.state = self.stepper.step(self.state, self.time, acc, acc)
        dt = self.dt
        self.stage_position0 += self.stage_velocity0 * dt + 0.5 * acc * dt * dt
        self.stage_velocity0 += acc * dt
        self.step_index += 1
        tip = abs(self.tip_deflection)
        if tip > self.peak_tip_deflection:
            self.peak_tip_deflection = tip

    # -- outputs ------------------------------------------------------------------------------
    @property
    def tip_deflection(self) -> float:
        """w(L, t) [m]."""
        return float(self.state[:, 0].sum())

    @property
    def tip_velocity(self) -> float:
        return float(self.state[:, 1].sum())

    def disturbance(self) -> tuple[float, float, float]:
        """(position, velocity, acceleration) of the harmonic disturbance at the current time."""
        g, eps, phi = self.harmonics[0]
        theta = eps * self.time + phi
        return g * math.sin(theta), g * eps * math.cos(theta), -g * eps * eps * math.sin(theta)

    def stage(self) -> tuple[float, float, float]:
        """s, ṡ, s̈ of the stage [m, m/s, m/s²] (commanded motion plus disturbance)."""
        dp, dv, da = self.disturbance()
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
