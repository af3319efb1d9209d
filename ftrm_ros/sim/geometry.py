"""Where the arm points and how the stage moves it: joints, beam axes, gravity (docs/model.md
"Three axes").

The carriage frame is aligned with the world (REP 103: x forward, y left, z up); the stage's
joints translate it along world axes. ``stage.joints`` names them: ``x``, ``y`` and ``z`` (any
subset, each once, in the order of ``joint_states`` and of a setpoint's positions), or the paper's
single ``stage`` joint, which moves along y. The arm leaves the clamp along ``beam.axis`` (e_a) and
its thickness lies along ``beam.thickness_axis`` (e_t, the flexible bending direction, EI = E b h³/12);
the width direction is e_w = e_a × e_t (the stiff plane, EI = E h b³/12). Both axes are signed
world axes (``+x`` … ``-z``) and must be perpendicular.

The carriage's acceleration r̈ and gravity g give the load the arm feels in the carriage frame,
split into (docs/model.md, docs/axial.md)

- a_ax = (g − r̈)·e_a, the axial acceleration (> 0: tension, the arm hangs), whose variation is the
  parametric excitation;
- u_p = (r̈ − g)·e_p for each bending plane p ∈ {thickness, width}: the transverse "stage
  acceleration" of that plane's modal equations (the paper's s̈ in the default configuration).

Everything here is a signed permutation: each joint, the disturbance and each beam direction is
± one world axis, so every projection is a choice of one component and a sign, computed without a
multiplication when the sign is + (the default configuration keeps its exact numbers).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ftrm_ros.model.errors import ParameterError

AXES = ("x", "y", "z")
SIGNED_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
#: What ``disturbance.axis`` and ``motion.axis`` take: a signed axis (the defaults are written
#: ``+y``: a bare ``y`` in a params file or on the command line is YAML's boolean true) or x, y, z.
AXIS_NAMES = SIGNED_AXES + AXES
#: The paper's single stage joint moves along this world axis.
PAPER_JOINT = "stage"
PAPER_JOINT_AXIS = "y"
PLANES = ("thickness", "width")


@dataclass(frozen=True)
class Direction:
    """± one world axis: ``index`` 0, 1, 2 for x, y, z and ``sign`` ±1."""

    index: int
    sign: int

    @classmethod
    def parse(cls, name: str, value: str) -> Direction:
        """``+x`` … ``-z`` (a bare ``x`` is ``+x``); ParameterError naming ``name`` otherwise."""
        if not isinstance(value, str):
            raise ParameterError(name, value, "must be one of " + " | ".join(SIGNED_AXES))
        text = value if value[:1] in "+-" else "+" + value
        if text not in SIGNED_AXES:
            raise ParameterError(name, value, "must be one of " + " | ".join(SIGNED_AXES))
        return cls(AXES.index(text[1]), 1 if text[0] == "+" else -1)

    @property
    def vector(self) -> np.ndarray:
        v = np.zeros(3)
        v[self.index] = float(self.sign)
        return v

    def cross(self, other: Direction) -> Direction:
        """self × other (perpendicular axes only)."""
        c = np.cross(self.vector, other.vector)
        i = int(np.flatnonzero(c)[0])
        return Direction(i, int(c[i]))

    def label(self) -> str:
        return ("+" if self.sign > 0 else "-") + AXES[self.index]


def joint_axes(joints) -> tuple[int, ...]:
    """The world axis index of each joint of ``stage.joints`` (ParameterError when they are not
    x/y/z once each, or the paper's ``stage`` alone)."""
    names = list(joints)
    allowed = ("must be a non-empty list of distinct joints from x, y, z (e.g. ['x', 'y', 'z']; quote "
               "them: a bare y is a YAML boolean), or ['stage'] (the paper's single axis along y)")
    if not names or any(not isinstance(n, str) for n in names) or len(set(names)) != len(names):
        raise ParameterError("stage.joints", names, allowed)
    if names == [PAPER_JOINT]:
        return (AXES.index(PAPER_JOINT_AXIS),)
    if any(n not in AXES for n in names):
        raise ParameterError("stage.joints", names, allowed)
    return tuple(AXES.index(n) for n in names)


@dataclass(frozen=True)
class Geometry:
    """The directions of one configuration (module docstring)."""

    joints: tuple[str, ...]
    joint_axis: tuple[int, ...]     # world axis index of each joint
    axis: Direction                 # e_a
    thickness: Direction            # e_t
    width: Direction                # e_w = e_a × e_t
    gravity: tuple[float, float, float]
    disturbance_axis: int           # world axis index of the harmonic disturbance
    disturbance_direction: int      # its sign: the carriage moves by ±γ sin(εt + φ) along the axis
    motion_joint: int               # the joint the constant profiles move (index into joints)
    motion_sign: int                # +1, or −1: the constant profiles move it backwards
    planes: tuple[str, ...]         # the bending planes simulated

    @cached_property
    def is_paper(self) -> bool:
        """The paper's layout: one joint along y, the arm along +x bending along +y, the
        disturbance along +y, one plane, no gravity along y or x (the single-plane engine's frame)."""
        return (self.joint_axis == (1,) and self.axis == Direction(0, 1) and self.thickness == Direction(1, 1)
                and self.disturbance_axis == 1 and self.disturbance_direction == 1 and self.planes == ("thickness",)
                and self.gravity[0] == 0.0 and self.gravity[1] == 0.0)

    def plane_direction(self, plane: str) -> Direction:
        return self.thickness if plane == "thickness" else self.width

    def joints_along(self, direction: Direction) -> list[tuple[int, int]]:
        """(joint index, sign) of the joints that move the carriage along ± ``direction``."""
        return [(j, direction.sign) for j, axis in enumerate(self.joint_axis) if axis == direction.index]

    def gravity_along(self, direction: Direction) -> float:
        """g·e [m/s²]."""
        g = self.gravity[direction.index]
        return g if direction.sign > 0 else -g

    def disturbance_sign(self, direction: Direction) -> int:
        """+1 / −1 when the disturbance moves the carriage along ± ``direction``, else 0."""
        return direction.sign * self.disturbance_direction if self.disturbance_axis == direction.index else 0

    @cached_property
    def static_axial(self) -> float:
        """The constant part of a_ax: g·e_a [m/s²] (> 0: the arm hangs)."""
        return self.gravity_along(self.axis)

    @cached_property
    def axial_varies(self) -> bool:
        """Whether a_ax(t) can change during a run: a joint or the disturbance moves along e_a."""
        return bool(self.joints_along(self.axis)) or self.disturbance_sign(self.axis) != 0

    @cached_property
    def axial_loaded(self) -> bool:
        """Whether the arm carries any axial load (then its planes take the axial stepper)."""
        return self.axial_varies or self.static_axial != 0.0


def geometry(config: dict) -> Geometry:
    """The directions of a complete configuration; ParameterError names the parameter at fault."""
    joints = tuple(config["stage.joints"])
    axes = joint_axes(joints)
    axis = Direction.parse("beam.axis", config["beam.axis"])
    thickness = Direction.parse("beam.thickness_axis", config["beam.thickness_axis"])
    if thickness.index == axis.index:
        raise ParameterError("beam.thickness_axis", config["beam.thickness_axis"],
                             f"must be perpendicular to beam.axis = {config['beam.axis']!r}")
    motion = Direction.parse("motion.axis", config["motion.axis"])
    disturbance = Direction.parse("disturbance.axis", config["disturbance.axis"])
    motion_axis = motion.index
    if motion_axis not in axes:
        raise ParameterError("motion.axis", config["motion.axis"],
                             f"no joint of stage.joints = {list(joints)} moves along {config['motion.axis']}")
    planes = ("thickness", "width") if config["model.planes"] == "both" else ("thickness",)
    return Geometry(joints=joints, joint_axis=axes, axis=axis, thickness=thickness, width=axis.cross(thickness),
                    gravity=tuple(float(g) for g in config["model.gravity"]),
                    disturbance_axis=disturbance.index, disturbance_direction=disturbance.sign,
                    motion_joint=axes.index(motion_axis), motion_sign=motion.sign, planes=planes)
