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
from typing import Any

import numpy as np

from ftrm_ros.model.errors import ParameterError
from ftrm_ros.model.modes import ModalModel
from ftrm_ros.model.simulate import InitialConditions
from ftrm_ros.model.stability import ModeMargins, is_large_deflection, margins
from ftrm_ros.model.stepper import ModalStepper
from ftrm_ros.model.streaming import ModalStream
from ftrm_ros.sim.factory import modal_model
from ftrm_ros.sim.frames import Boundary, Frame
from ftrm_ros.sim.parameters import SPEC_BY_NAME, validate
from ftrm_ros.sim.reference import Reference


class Engine:
    """Steps the FTRM on a fixed dt grid; all physics from ``ftrm_ros.model``."""

    def __init__(self, config: dict[str, Any] | None = None):
        self.config = validate(config or {})
        self._pending_reset: dict[str, Any] = {}
        self.reset()

    # -- configuration -------------------------------------------------------------------------
    def _build(self, config: dict[str, Any]) -> tuple[ModalModel, ModalStepper, ModeMargins, tuple]:
        """Model, stepper, margins and harmonics for ``config`` (no state is touched)."""
        modal = modal_model(config)
        return (modal, *self._build_stepper(modal, config))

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
                self._stream.set_stepper(self.stepper)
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
        self._stream = ModalStream(self.stepper, initial.modal_state(self.modal))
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
        """Advance one dt (a block of one step: the same numbers as any other cut, see ``advance``)."""
        self.advance(1)

    def advance(self, steps: int) -> Frame:
        """Advance ``steps`` steps of dt and return every published quantity after each of them.

        The modal state follows the exact recurrence of ``ModalStream`` and the stage its servo
        law with s̈0 held over each step; both are computed so that the result does not depend on
        how a run is cut into blocks (a run advanced 1 + 999 steps equals one advanced 1000, to
        the bit), which keeps re-simulation bit-exact whatever blocks the node ran. Inputs and
        parameter changes apply only between blocks (``apply_boundary``).
        """
        if steps < 1:
            raise ValueError(f"steps must be at least 1, got {steps}")
        dt, first = self.dt, self.step_index
        c = self.config
        if c["motion.profile"] == "constant_acceleration":  # s̈0 = a, no servo: no call per step
            # v += a dt and s += v dt + ½ a dt² step after step, as running sums (np.cumsum adds in
            # order, so these are the loop's own roundings, whatever the block).
            a = float(c["motion.acceleration"])
            acc = np.full(steps, a)
            velocities = np.cumsum(np.concatenate(([self.stage_velocity0], np.full(steps, a * dt))))
            increments = velocities[:-1] * dt + 0.5 * a * dt * dt
            positions = np.cumsum(np.concatenate(([self.stage_position0], increments)))[1:]
            velocities = velocities[1:]
            self.stage_position0, self.stage_velocity0 = float(positions[-1]), float(velocities[-1])
            self.step_index = first + steps
            after = acc
        else:
            acc, positions, velocities, after = [], [], [], []
            for _ in range(steps):
                a = self._profile_acceleration()
                self.stage_position0 += self.stage_velocity0 * dt + 0.5 * a * dt * dt
                self.stage_velocity0 += a * dt
                self.step_index += 1
                acc.append(a)
                positions.append(self.stage_position0)
                velocities.append(self.stage_velocity0)
            after = acc[1:] + [self._profile_acceleration()]
        eta, eta_dot = self._stream.advance(first, np.array(acc))
        frame = self._frame(first, eta, eta_dot, np.array(positions), np.array(velocities), np.array(after))
        peak = float(np.abs(frame.tip).max())
        if peak > self.peak_tip_deflection:
            self.peak_tip_deflection = peak
        return frame

    def _frame(self, first: int, eta, eta_dot, position0, velocity0, acc0) -> Frame:
        steps = np.arange(first + 1, first + 1 + eta.shape[0], dtype=np.int64)
        g, eps, phi = self.harmonics[0]
        theta = eps * (steps * self.dt) + phi
        sin, cos = np.sin(theta), np.cos(theta)
        acc = acc0 - g * eps * eps * sin
        m = self.modal
        eta_ddot = -2.0 * m.zeta * m.omega * eta_dot - m.omega**2 * eta - m.tip_participation * acc[:, None]
        force = (self.config["stage.mass"] + m.beam.beam_mass + m.beam.tip_mass) * acc
        for i in range(m.omega.size):
            force = force + m.mass_participation[i] * eta_ddot[:, i]
        return Frame(steps=steps, stage_position=position0 + g * sin, stage_velocity=velocity0 + g * eps * cos,
                     stage_acceleration=acc, drive_force=force, eta=eta, eta_dot=eta_dot, tip=eta.sum(axis=1))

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
