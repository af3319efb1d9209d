"""The `sim` node's parameters: one table for names, defaults, units, ranges and when they apply.

The node declares its ROS parameters from this table (with descriptors) and the ROS-free engine
validates against it, so the two cannot disagree; ``config/ftrm.yaml`` holds the same defaults
(a test checks it). ``live`` parameters apply at the next step boundary, atomically; ``reset``
parameters are validated when set and take effect at the next ``reset`` service call;
``start`` parameters are read once at start-up (read-only afterwards).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ftrm_ros.model.errors import ParameterError
from ftrm_ros.model.params import FORCING_CONVENTIONS, LIMITS, MAX_MODES
from ftrm_ros.model.stability import CRITERIA
from ftrm_ros.sim.geometry import AXIS_NAMES, SIGNED_AXES, geometry

PROFILES = ("constant_acceleration", "constant_velocity", "hold", "setpoint")


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    applies: str = "live"  # live | reset | start

    @property
    def kind(self) -> type:
        return type(self.default)

    def allowed(self) -> str:
        if self.kind is list:
            return self._allowed_list()
        if self.choices:
            return "must be one of " + " | ".join(self.choices)
        if self.kind is bool:
            return "must be true or false"
        if self.kind is str:
            return "must be a string"
        what = "an integer" if self.kind is int else "a finite number"
        rng = f" in [{self.low:g}, {self.high:g}]" if self.low is not None else ""
        return f"must be {what}{rng}" + (f" [{self.unit}]" if self.unit else "")

    def _allowed_list(self) -> str:
        if isinstance(self.default[0], str):
            return "must be a list of strings"
        rng = f" in [{self.low:g}, {self.high:g}]" if self.low is not None else ""
        return f"must be a list of {len(self.default)} finite numbers{rng}" + (f" [{self.unit}]" if self.unit else "")

    def _check_list(self, value: Any) -> list:
        """A list parameter: strings (any length) or a fixed number of doubles."""
        if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__iter__"):
            raise ParameterError(self.name, value, self.allowed())
        items = list(value)
        if isinstance(self.default[0], str):
            if any(not isinstance(v, str) for v in items):
                raise ParameterError(self.name, value, self.allowed())
            return items
        if len(items) != len(self.default):
            raise ParameterError(self.name, value, self.allowed())
        out = []
        for v in items:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)) \
                    or not (self.low <= float(v) <= self.high):
                raise ParameterError(self.name, value, self.allowed())
            out.append(float(v))
        return out

    def check(self, value: Any) -> Any:
        """Return the value converted to this parameter's type, or raise ParameterError."""
        kind = self.kind
        if kind is list:
            return self._check_list(value)
        if kind is bool:
            if not isinstance(value, bool):
                raise ParameterError(self.name, value, self.allowed())
            return value
        if kind is str:
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise ParameterError(self.name, value, self.allowed())
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(self.name, value, self.allowed())
        if kind is int:
            if isinstance(value, float):
                if not value.is_integer():
                    raise ParameterError(self.name, value, self.allowed())
                value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise ParameterError(self.name, value, self.allowed())
        if self.low is not None and not (self.low <= value <= self.high):
            raise ParameterError(self.name, value, self.allowed())
        return value


SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("beam.length", 0.575, "Arm length L", *LIMITS["beam.length"], applies="reset"),
    ParamSpec("beam.width", 0.028, "Arm width b", *LIMITS["beam.width"], applies="reset"),
    ParamSpec("beam.thickness", 0.001, "Arm thickness h", *LIMITS["beam.thickness"], applies="reset"),
    ParamSpec("beam.youngs_modulus", 197e9, "Young's modulus E", *LIMITS["beam.youngs_modulus"], applies="reset"),
    ParamSpec("beam.density", 7850.0, "Density rho", *LIMITS["beam.density"], applies="reset"),
    ParamSpec("beam.tip_mass", 0.0, "End-effector (tip) mass M_t", *LIMITS["beam.tip_mass"], applies="reset"),
    ParamSpec("beam.damping_ratio", 0.0, "Modal damping ratio zeta, all modes (the paper: 0)",
              *LIMITS["beam.damping_ratio"], applies="reset"),
    ParamSpec("beam.axis", "+x", "Direction in which the arm leaves the clamp (a signed world axis)",
              choices=SIGNED_AXES, applies="reset"),
    ParamSpec("beam.thickness_axis", "+y", "Direction of the arm's thickness h: its flexible bending direction "
              "(perpendicular to beam.axis; the width plane is beam.axis x beam.thickness_axis)",
              choices=SIGNED_AXES, applies="reset"),
    ParamSpec("model.num_modes", 5, "Number of assumed modes", "", 1, MAX_MODES, applies="reset"),
    ParamSpec("model.forcing", "corrected", "Modal forcing: corrected (Gamma_n) or paper (Eq. 16 as printed)",
              choices=FORCING_CONVENTIONS, applies="reset"),
    ParamSpec("model.planes", "thickness", "Bending planes simulated: thickness (the paper's) or both (also the "
              "stiff width plane; tip/deflection then has both, modes and margins a plane dimension)",
              choices=("thickness", "both"), applies="start"),
    ParamSpec("model.gravity", [0.0, 0.0, -9.81], "Gravity in the world frame (write doubles: [0.0, 0.0, -9.81])",
              "m/s^2", -100.0, 100.0, applies="reset"),
    ParamSpec("disturbance.amplitude", 0.001, "Disturbance amplitude gamma of gamma sin(eps t + phi)", "m", 0.0, 0.1),
    ParamSpec("disturbance.frequency", 15.0, "Disturbance frequency eps", "rad/s", 0.0, 1e4),
    ParamSpec("disturbance.phase", 0.0, "Disturbance phase phi", "rad", -100.0, 100.0),
    ParamSpec("disturbance.axis", "+y", "World axis along which the disturbance moves the carriage "
              "(along beam.axis it is an axial, parametric excitation); signed: -y shakes in antiphase",
              choices=AXIS_NAMES, applies="reset"),
    ParamSpec("stage.joints", ["stage"], "The stage's joints: ['stage'] (the paper's single axis along y) or "
              "distinct world axes, e.g. ['x', 'y', 'z'] (quoted: a bare y is a YAML boolean)", applies="start"),
    ParamSpec("stage.mass", 1.0, "Slider mass m_s (for the drive force)", "kg", 0.0, 1e4),
    ParamSpec("stage.servo_bandwidth", 60.0, "Stage servo bandwidth for velocity/position tracking", "rad/s",
              0.1, 1e4),
    ParamSpec("stage.max_acceleration", 50.0, "Stage acceleration limit of the servo", "m/s^2", 1e-3, 1e4),
    ParamSpec("motion.profile", "constant_acceleration", "Stage motion", choices=PROFILES),
    ParamSpec("motion.axis", "+y", "World axis of the joint that constant_acceleration / constant_velocity "
              "move (the other joints hold); -y moves it backwards", choices=AXIS_NAMES, applies="reset"),
    ParamSpec("motion.acceleration", 0.1, "Stage acceleration a (constant_acceleration)", "m/s^2", -100.0, 100.0),
    ParamSpec("motion.velocity", 0.01, "Stage velocity v (constant_velocity)", "m/s", -10.0, 10.0),
    ParamSpec("initial.tip_deflection", -0.001, "Initial tip deflection w(L,0), first-mode shape", "m", -0.5, 0.5,
              applies="reset"),
    ParamSpec("initial.tip_velocity", 0.001, "Initial tip velocity dw/dt(L,0), first-mode shape", "m/s",
              -100.0, 100.0, applies="reset"),
    ParamSpec("stability.criterion", "amplitude", "Margin criterion: amplitude (sound) or paper_eq30 (Eq. 30)",
              choices=CRITERIA),
    ParamSpec("stability.tolerance", 0.005, "Allowable stationary tip amplitude W*", "m", 1e-9, 10.0),
    ParamSpec("sim.dt", 0.001, "Physics step", "s", 1e-5, 0.01, applies="reset"),
    ParamSpec("sim.publish_rate", 1000.0, "Rate of the high-rate topics (on the simulation clock)", "Hz",
              0.1, 10000.0),
    ParamSpec("sim.realtime_factor", 1.0, "Simulated seconds per wall second; 0 = as fast as possible", "",
              0.0, 1000.0),
    ParamSpec("sim.duration", 0.0, "Simulated time after which the node closes its recording and exits; 0 = run "
              "until stopped", "s", 0.0, 1e7),
    ParamSpec("sim.publish_clock", True, "Publish /clock with the simulation time (consumers run with "
              "use_sim_time:=true); off at start-up: /clock is not advertised"),
    ParamSpec("sim.clock_rate", 100.0, "Rate of /clock (on the simulation clock; its values are step times, "
              "the instants of the stamps)", "Hz", 0.1, 10000.0),
    ParamSpec("sim.realtime_priority", 0, "SCHED_FIFO priority of the physics thread; 0 = off (normal "
              "scheduling); refused by the OS without CAP_SYS_NICE / rtprio: then a warning", "", 0, 99,
              applies="start"),
    ParamSpec("sim.lock_memory", False, "Lock the process's memory (mlockall) so the loop never waits for "
              "a page fault; refused without CAP_IPC_LOCK / memlock limit: then a warning", applies="start"),
    ParamSpec("sim.spin_before_deadline", 0.0, "Busy-wait this long before each publish deadline instead of "
              "sleeping through it (less wake-up latency, more CPU)", "s", 0.0, 0.002, applies="start"),
    ParamSpec("viz.foxglove_port", 0, "Port of a live Foxglove WebSocket server (foxglove-sdk) on 127.0.0.1; "
              "0 = off", "", 0, 65535, applies="start"),
    ParamSpec("record.path", "", "MCAP file or folder to record to; empty = off", applies="start"),
    ParamSpec("record.flush_period", 0.2, "The recording is written (as chunks) at least this often, so a "
              "crash or SIGKILL loses at most about this much", "s", 0.01, 10.0, applies="start"),
    ParamSpec("replay.input", "", "MCAP file of an earlier run to re-simulate (parameters and inputs from it)",
              applies="start"),
)

SPEC_BY_NAME = {spec.name: spec for spec in SPECS}


def defaults() -> dict[str, Any]:
    return {spec.name: list(spec.default) if spec.kind is list else spec.default for spec in SPECS}


def validate(values: dict[str, Any]) -> dict[str, Any]:
    """Check every value and the cross-parameter rules; return a new, complete config or raise.

    Unknown names raise. Cross rules: the publish and clock periods must be no shorter than one step, dt
    must resolve the disturbance (8 steps a period), and the stage servo must be stable on the dt
    grid (ω_s dt ≤ 0.5).
    """
    config = defaults()
    for name, value in values.items():
        spec = SPEC_BY_NAME.get(name)
        if spec is None:
            raise ParameterError(name, value, "is not a parameter of ftrm_sim")
        config[name] = spec.check(value)
    dt = config["sim.dt"]
    for rate in ("sim.publish_rate", "sim.clock_rate"):
        if config[rate] * dt > 1.0 + 1e-9:
            raise ParameterError(rate, config[rate], f"must be <= 1/sim.dt = {1.0 / dt:g} Hz")
    servo = config["stage.servo_bandwidth"]
    if servo * dt > 0.5:
        raise ParameterError("stage.servo_bandwidth", servo,
                             f"must be <= {0.5 / dt:g} rad/s for sim.dt = {dt:g} s (the explicit servo step "
                             "is unstable beyond ω_s dt ~ 1)")
    eps = config["disturbance.frequency"]
    if config["disturbance.amplitude"] > 0 and eps * dt > 2 * math.pi / 8:
        raise ParameterError("disturbance.frequency", eps,
                             f"must be <= {2 * math.pi / (8 * dt):.6g} rad/s to be resolved by sim.dt = {dt:g} s "
                             "(8 steps a period)")
    geometry(config)  # the joints and axes fit together (raises naming the parameter)
    return config
