"""What the stage servo tracks: setpoints and trajectories, validated, as references r(t).

Both the node and re-simulation turn a ``stage/setpoint`` (JointTrajectoryPoint) or
``stage/trajectory`` (JointTrajectory) message into a :class:`Reference` through
:func:`reference_from_message`; every bad message raises :class:`InputError` with the reason.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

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


def make_setpoints(t: float, joints: Sequence[str], positions: Sequence[float], velocities: Sequence[float] = (),
                   accelerations: Sequence[float] = ()) -> dict[int, Reference]:
    """A setpoint of several joints (one position per joint, in ``stage.joints`` order; velocities
    and accelerations empty or one per joint): ``{joint index: Reference}``; raises InputError."""
    count = len(joints)
    what = f"{count} values (joints {', '.join(joints)})"
    pos = _finite_array("positions", positions, MAX_POSITION)
    if pos.size != count:
        raise InputError(f"positions must hold {what}, got {pos.size}")
    vel = _finite_array("velocities", velocities, MAX_VELOCITY)
    acc = _finite_array("accelerations", accelerations, MAX_ACCELERATION)
    for name, arr in (("velocities", vel), ("accelerations", acc)):
        if arr.size not in (0, count):
            raise InputError(f"{name} must be empty or hold {what}, got {arr.size}")
    return {j: Reference(np.array([t]), pos[j:j + 1], vel[j:j + 1] if vel.size else None,
                         acc[j:j + 1] if acc.size else None) for j in range(count)}


def make_trajectories(t: float, joints: Sequence[str], joint_names: Sequence[str], times_from_start: Sequence[float],
                      positions: Sequence[Sequence[float]], velocities: Sequence[Sequence[float]] = ()
                      ) -> dict[int, Reference]:
    """A JointTrajectory for some of ``joints`` (matched by name; other names are ignored, joints
    it does not name keep what they track): ``{joint index: Reference}``; raises InputError."""
    names = list(joint_names)
    named = [j for j, joint in enumerate(joints) if joint in names]
    if not named:
        raise InputError(f"joint_names {names[:5]} name none of the stage's joints {list(joints)}")
    width = len(names)
    for i, point in enumerate(positions):
        if len(point) != width:
            raise InputError(f"point {i} has {len(point)} positions for {width} joints")
    given = [len(v) for v in velocities]
    if any(given) and (len(given) != len(positions) or any(g != width for g in given)):
        raise InputError(f"velocities must hold {width} value(s) on every point, or be empty on all")
    out = {}
    for j in named:  # each joint's column, checked as a one-joint trajectory
        column = names.index(joints[j])
        out[j] = make_trajectory(t, ["stage"], times_from_start, [[p[column]] for p in positions],
                                 [[v[column]] for v in velocities] if any(given) else [])
    return out


def reference_from_message(kind: str, msg: Any, joints: Sequence[str] = ("stage",)) -> Reference | dict[int, Reference]:
    """A Reference starting at t = 0 from a JointTrajectoryPoint (``setpoint``) or a
    JointTrajectory (``trajectory``) message (duck-typed: only its fields are read).

    With the paper's single ``stage`` joint the result is one Reference; with several joints
    (``stage.joints``) a ``{joint index: Reference}``. Raises InputError with the reason when the
    message cannot be used. The node and the re-simulation both go through here, then hand the
    result to ``Engine.set_reference``, which places it at the step it is applied at.
    """
    if list(joints) != ["stage"]:
        if kind == "setpoint":
            return make_setpoints(0.0, joints, msg.positions, msg.velocities, msg.accelerations)
        if kind == "trajectory":
            rel = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]
            return make_trajectories(0.0, joints, msg.joint_names, rel, [p.positions for p in msg.points],
                                     [p.velocities for p in msg.points])
        raise ValueError(f"unknown reference kind {kind!r}")
    if kind == "setpoint":
        return make_setpoint(0.0, msg.positions, msg.velocities, msg.accelerations)
    if kind == "trajectory":
        rel = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]
        return make_trajectory(0.0, msg.joint_names, rel, [p.positions for p in msg.points],
                               [p.velocities for p in msg.points])
    raise ValueError(f"unknown reference kind {kind!r}")
