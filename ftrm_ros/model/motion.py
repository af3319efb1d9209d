"""Stage motion s(t) = s0(t) + disturbance: the base excitation of the flexible arm.

The slider of the ball-screw stage moves with

    s(t) = s0(t) + γ sin(εt + φ)                                      (paper Eq. 1, φ = 0 there)

where s0 is the commanded motion and the harmonic term the drive's disturbance. The paper's
commanded motions are constant acceleration, s0 = ½at² (Eq. 18), and constant velocity,
s0 = vt; Section 2.1 proposes a Fourier series for a general disturbance. The beam only feels
s̈(t) (docs/model.md: ρA w_tt + EI w_xxxx = −ρA s̈), so every object here returns position,
velocity *and* acceleration.

Common interface (``MotionProfile``)
------------------------------------
``evaluate(t, side="right") -> (position, velocity, acceleration)``
    Vectorised over ``t`` (any array-like, seconds); three float64 arrays of ``t``'s shape.
    ``side`` only matters exactly at a time where the acceleration *jumps* (the ends and phase
    changes of a ``TrapezoidalMove``): ``"right"`` gives the value just after, ``"left"`` the
    value just before. Everywhere else both are the same.
``breakpoints() -> np.ndarray``
    The sorted times at which the acceleration or its slope changes (jumps or kinks); empty for
    smooth profiles. Between two consecutive breakpoints s̈ is a polynomial of degree ≤ 1 for
    every profile here except the disturbances (smooth, not piecewise linear), so a first-order
    hold on s̈ over a grid that contains the breakpoints is exact for the profiles. For a jump,
    evaluate the left end of a step with ``side="right"`` and its right end with ``side="left"``.

Disturbances additionally have ``harmonics``: a tuple of (amplitude γ [m], frequency ε [rad/s],
phase φ [rad]) triples, for a stability analysis to iterate.

Allowed values (checked by every constructor; a bad one raises ``ParameterError`` naming it)
-------------------------------------------------------------------------------------------
All values must be finite real numbers, and

=========================================  ===========================================
positions (start, target, start_position)  |x| ≤ 1e3 m
velocities (velocity, start_velocity)      |v| ≤ 1e3 m/s
acceleration                               |a| ≤ 1e4 m/s²
v_max                                      0 < v_max ≤ 1e3 m/s
a_max                                      0 < a_max ≤ 1e4 m/s²
j_max                                      0 < j_max ≤ 1e7 m/s³
t_start                                    |t_start| ≤ 1e6 s
move duration (derived)                    ≤ 1e9 s (else raise v_max, a_max or j_max)
disturbance amplitude γ                    0 ≤ γ ≤ 1e3 m, and peak acceleration γε² ≤ 1e4 m/s²
disturbance frequency ε                    0 ≤ ε ≤ 1e5 rad/s (ε = 0: no disturbance)
disturbance phase φ                        |φ| ≤ 1e3 rad
number of Fourier harmonics                0 … 1000, Σ γ_k ε_k² ≤ 1e4 m/s²
=========================================  ===========================================

Parameter names in errors are dotted as in the ROS parameters: ``motion.v_max``,
``disturbance.amplitude``, ``disturbance.harmonics[2].frequency``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .errors import ParameterError, check_choice, check_int, check_real

__all__ = [
    "MotionProfile", "Disturbance",
    "ConstantAcceleration", "ConstantVelocity", "Hold",
    "TrapezoidalMove", "SCurveMove",
    "HarmonicDisturbance", "FourierDisturbance",
    "StageMotion",
    "POSITION_MAX", "VELOCITY_MAX", "ACCELERATION_MAX", "JERK_MAX", "TIME_MAX",
    "DURATION_MAX", "AMPLITUDE_MAX", "FREQUENCY_MAX", "PHASE_MAX", "HARMONICS_MAX",
]

POSITION_MAX = 1e3        # m
VELOCITY_MAX = 1e3        # m/s
ACCELERATION_MAX = 1e4    # m/s^2
JERK_MAX = 1e7            # m/s^3
TIME_MAX = 1e6            # s, for t_start
DURATION_MAX = 1e9        # s, for the derived duration of a move
AMPLITUDE_MAX = 1e3       # m
FREQUENCY_MAX = 1e5       # rad/s
PHASE_MAX = 1e3           # rad
HARMONICS_MAX = 1000

_SIDES = ("right", "left")
_EMPTY = np.empty(0, dtype=np.float64)
_EMPTY.flags.writeable = False


@runtime_checkable
class MotionProfile(Protocol):
    """What the integrator needs from a stage motion (see the module docstring)."""

    def evaluate(self, t: Any, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ...

    def breakpoints(self) -> np.ndarray:
        ...


@runtime_checkable
class Disturbance(MotionProfile, Protocol):
    """A motion profile that is a sum of harmonics γ sin(εt + φ)."""

    @property
    def harmonics(self) -> tuple[tuple[float, float, float], ...]:
        ...


def _as_time(t: Any, side: str) -> np.ndarray:
    check_choice("side", side, _SIDES)
    return np.asarray(t, dtype=np.float64)


def _out(shape: tuple[int, ...], *xs: Any) -> tuple[np.ndarray, ...]:
    """Float64 arrays of ``shape`` (also 0-d arrays for scalar t, never numpy scalars)."""
    return tuple(np.asarray(x, dtype=np.float64).reshape(shape) for x in xs)


def _position(name: str, value: Any) -> float:
    return check_real(name, value, low=-POSITION_MAX, high=POSITION_MAX, unit="m")


def _velocity(name: str, value: Any) -> float:
    return check_real(name, value, low=-VELOCITY_MAX, high=VELOCITY_MAX, unit="m/s")


# --------------------------------------------------------------------------------------------
# Simple commanded motions
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ConstantAcceleration:
    """s0(t) = s_0 + v_0 t + ½ a t² for all t (paper Eq. 18 with s_0 = v_0 = 0).

    ``acceleration`` a [m/s²], ``start_position`` s_0 [m] and ``start_velocity`` v_0 [m/s] at
    t = 0. s̈ = a is constant, so there are no breakpoints.
    """

    acceleration: float
    start_position: float = 0.0
    start_velocity: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "acceleration", check_real(
            "motion.acceleration", self.acceleration,
            low=-ACCELERATION_MAX, high=ACCELERATION_MAX, unit="m/s^2"))
        object.__setattr__(self, "start_position",
                           _position("motion.start_position", self.start_position))
        object.__setattr__(self, "start_velocity",
                           _velocity("motion.start_velocity", self.start_velocity))

    def evaluate(self, t: Any, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s0, ṡ0, s̈0) at times ``t`` [s]; ``side`` is irrelevant (no jumps)."""
        t = _as_time(t, side)
        a, v0, s0 = self.acceleration, self.start_velocity, self.start_position
        return _out(t.shape, s0 + t * (v0 + 0.5 * a * t), v0 + a * t, np.full(t.shape, a))

    def breakpoints(self) -> np.ndarray:
        return _EMPTY.copy()


@dataclass(frozen=True)
class ConstantVelocity:
    """s0(t) = s_0 + v t for all t (the paper's constant-velocity case, Section 3).

    ``velocity`` v [m/s], ``start_position`` s_0 [m] at t = 0. s̈ = 0: by Galilean invariance
    the beam does not feel it at all.
    """

    velocity: float
    start_position: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity", _velocity("motion.velocity", self.velocity))
        object.__setattr__(self, "start_position",
                           _position("motion.start_position", self.start_position))

    def evaluate(self, t: Any, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s0, ṡ0, s̈0) at times ``t`` [s]."""
        t = _as_time(t, side)
        return _out(t.shape, self.start_position + self.velocity * t,
                    np.full(t.shape, self.velocity), np.zeros(t.shape))

    def breakpoints(self) -> np.ndarray:
        return _EMPTY.copy()


@dataclass(frozen=True)
class Hold:
    """s0(t) = ``position`` [m]: the stage stands still."""

    position: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _position("motion.position", self.position))

    def evaluate(self, t: Any, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s0, 0, 0) at times ``t`` [s]."""
        t = _as_time(t, side)
        return np.full(t.shape, self.position), np.zeros(t.shape), np.zeros(t.shape)

    def breakpoints(self) -> np.ndarray:
        return _EMPTY.copy()


# --------------------------------------------------------------------------------------------
# Point-to-point moves
# --------------------------------------------------------------------------------------------

def _freeze(x: list[float] | np.ndarray, dtype: Any = np.float64) -> np.ndarray:
    a = np.array(x, dtype=dtype)
    a.flags.writeable = False
    return a


def _half_states(half: list[tuple[float, float, float]],
                 peak_velocity: float) -> tuple[list[float], list[float], list[float]]:
    """Local start time, position d and velocity v at the start of each half segment, from rest.

    ``half`` holds non-empty constant-jerk segments (duration τ, s̈ at start a0, jerk j); over
    one, d grows by τ (v + τ (a0/2 + τ j/6)) and v by τ (a0 + τ j/2). The velocity at the start
    of the cruise segment (a0 = j = 0) is set to ``peak_velocity`` exactly. Three lists of
    ``len(half)`` values (times relative to the move's start [s], [m], [m/s]).
    """
    local = [0.0]
    d_k, v_k = [0.0], [0.0]
    for i, (dur, a0, jerk) in enumerate(half):
        if i + 1 < len(half):
            local.append(local[-1] + dur)
            d_k.append(d_k[-1] + dur * (v_k[-1] + dur * (a0 / 2.0 + dur * jerk / 6.0)))
            nxt_v = v_k[-1] + dur * (a0 + dur * jerk / 2.0)
            # the cruise segment (a = j = 0) runs at the peak velocity exactly
            nxt = half[i + 1]
            v_k.append(peak_velocity if nxt[1] == 0.0 and nxt[2] == 0.0 else nxt_v)
    return local, d_k, v_k


def _segment_table(t0: float, t_mid: float, t_end: float, local: list[float],
                   dur_k: list[float]) -> tuple[list[float], list[float], list[int], list[bool]]:
    """The whole move's segment table in absolute time [s]: forward half segments 0..n−1, then
    the mirrored ones n−1..0.

    Returns (lo, anchor, idx, mirror): each segment's start time, the time its local clock is
    measured from (its start, or for a mirrored segment the time t_end − local_k it runs back
    to), the index of its half segment, and whether it is mirrored. ``t_mid`` = t0 + T/2.
    """
    n = len(dur_k)
    lo, anchor, idx, mirror = [], [], [], []
    for k in range(n):
        lo.append(t0 + local[k])
        anchor.append(t0 + local[k])
        idx.append(k)
        mirror.append(False)
    for k in reversed(range(n)):
        lo.append(t_mid if k == n - 1 else t_end - (local[k] + dur_k[k]))
        anchor.append(t_end - local[k])
        idx.append(k)
        mirror.append(True)
    return lo, anchor, idx, mirror


def _move_breakpoints(lo: list[float], t_end: float, idx: list[int], mirror: list[bool],
                      a_k: list[float], j_k: list[float], dur_k: list[float],
                      tol: float) -> list[float]:
    """The knots [s] of the segment table where s̈ jumps (by more than ``tol`` [m/s²]) or its
    slope changes, judged from the segment data with the holds before and after the move.

    Mirrored segment k runs s̈ = −(a_k + j_k (anchor − t)): from −(a_k + j_k dur_k) to −a_k
    with slope +j_k (times the direction sign, common to all segments). Knot i (the segment
    starts ``lo`` and then ``t_end``) joins segment i − 1 and segment i. Unsorted, may repeat.
    """
    segs = [(0.0, 0.0, 0.0)]                     # (s̈ at begin, s̈ at end, slope)
    for k, m in zip(idx, mirror):
        a_far = a_k[k] + j_k[k] * dur_k[k]
        segs.append((-a_far, -a_k[k], j_k[k]) if m else (a_k[k], a_far, j_k[k]))
    segs.append((0.0, 0.0, 0.0))
    knots = lo + [t_end]                         # knot i joins segs[i] and segs[i + 1]
    return [knots[i] for i in range(len(knots))
            if abs(segs[i][1] - segs[i + 1][0]) > tol or segs[i][2] != segs[i + 1][2]]


class _PointToPoint:
    """Shared machinery of the rest-to-rest moves.

    A move is described by the first half of its time-symmetric profile, a list of segments of
    constant jerk (duration, acceleration at segment start, jerk) from rest at ``start``. The
    second half is its point reflection: with T the duration and D = target − start,
    d(T − τ) = D − d(τ), so ṡ(T − τ) = ṡ(τ) and s̈(T − τ) = −s̈(τ). The second half is evaluated
    from ``target`` backwards, so s(t_end) == target exactly, with ṡ = s̈ = 0.
    Derived attributes are set by ``_build`` and are not dataclass fields.
    """

    start: float
    target: float
    t_start: float

    def _build(self, half: list[tuple[float, float, float]], peak_velocity: float,
               peak_acceleration: float) -> None:
        """Tabulate the whole move in absolute time from its first half.

        ``half``: the first half's constant-jerk segments (duration [s], s̈ at its start [m/s²],
        jerk [m/s³]); empty ones are dropped. Sets the derived attributes (``_sign``,
        ``_duration``, ``_t_end``, the peaks, the per-segment tables ``_lo``, ``_anchor``,
        ``_mirror``, ``_d``, ``_v``, ``_a``, ``_j`` and ``_breakpoints``). A move longer than
        ``DURATION_MAX`` raises :class:`ParameterError` (``motion.duration``).
        """
        half = [s for s in half if s[0] > 0.0]          # drop empty segments
        th = sum(s[0] for s in half)                    # half duration
        duration = 2.0 * th
        if not duration <= DURATION_MAX:
            raise ParameterError(
                "motion.duration", duration,
                f"a move must take <= {DURATION_MAX:g} s: raise motion.v_max, motion.a_max or "
                "motion.j_max")
        local, d_k, v_k = _half_states(half, peak_velocity)
        a_k = [s[1] for s in half]
        j_k = [s[2] for s in half]
        dur_k = [s[0] for s in half]
        t0 = self.t_start
        t_end = t0 + duration
        lo, anchor, idx, mirror = _segment_table(t0, t0 + th, t_end, local, dur_k)
        bps = _move_breakpoints(lo, t_end, idx, mirror, a_k, j_k, dur_k,
                                1e-9 * peak_acceleration)
        sets = object.__setattr__
        sets(self, "_sign", 1.0 if self.target >= self.start else -1.0)
        sets(self, "_duration", duration)
        sets(self, "_t_end", t_end)
        sets(self, "_peak_velocity", peak_velocity)
        sets(self, "_peak_acceleration", peak_acceleration)
        sets(self, "_lo", _freeze(lo))
        sets(self, "_anchor", _freeze(anchor))
        sets(self, "_mirror", _freeze(mirror, bool))
        sets(self, "_d", _freeze([d_k[k] for k in idx]))
        sets(self, "_v", _freeze([v_k[k] for k in idx]))
        sets(self, "_a", _freeze([a_k[k] for k in idx]))
        sets(self, "_j", _freeze([j_k[k] for k in idx]))
        sets(self, "_breakpoints", _freeze(np.unique(bps)))

    def _build_hold(self) -> None:
        sets = object.__setattr__
        sets(self, "_sign", 1.0)
        sets(self, "_duration", 0.0)
        sets(self, "_t_end", self.t_start)
        sets(self, "_peak_velocity", 0.0)
        sets(self, "_peak_acceleration", 0.0)
        sets(self, "_breakpoints", _EMPTY)

    @property
    def duration(self) -> float:
        """Move time T [s] from ``t_start`` to rest at ``target``."""
        return self._duration

    @property
    def t_end(self) -> float:
        """Time [s] at which the move arrives at rest at ``target`` (t_start + T)."""
        return self._t_end

    @property
    def peak_velocity(self) -> float:
        """Largest |ṡ| [m/s] of the move (≤ v_max)."""
        return self._peak_velocity

    @property
    def peak_acceleration(self) -> float:
        """Largest |s̈| [m/s²] of the move (≤ a_max)."""
        return self._peak_acceleration

    def breakpoints(self) -> np.ndarray:
        """Times [s] where s̈ jumps or its slope changes (includes the start and end)."""
        return self._breakpoints.copy()

    def evaluate(self, t: Any, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s0, ṡ0, s̈0) at times ``t`` [s]; held at ``start`` before and ``target`` after."""
        t = _as_time(t, side)
        shape = t.shape
        t = t.ravel()
        if self._duration == 0.0:
            return (np.full(shape, self.target), np.zeros(shape), np.zeros(shape))
        i = np.searchsorted(self._lo, t, side=side) - 1
        np.clip(i, 0, len(self._lo) - 1, out=i)
        mirror = self._mirror[i]
        dt = np.where(mirror, self._anchor[i] - t, t - self._anchor[i])
        a, j = self._a[i], self._j[i]
        d = self._d[i] + dt * (self._v[i] + dt * (a / 2.0 + dt * j / 6.0))
        v = self._v[i] + dt * (a + dt * j / 2.0)
        acc = a + dt * j
        # t is absolute, so dt carries a rounding error of order eps |t|; clip the few samples
        # that it would push past the peak values (by ~ a_max eps |t|) back onto the bounds
        np.clip(v, -self._peak_velocity, self._peak_velocity, out=v)
        np.clip(acc, -self._peak_acceleration, self._peak_acceleration, out=acc)
        sg = self._sign
        pos = np.where(mirror, self.target - sg * d, self.start + sg * d)
        vel = sg * v
        acc = np.where(mirror, -sg, sg) * acc
        if side == "right":
            before, after = t < self.t_start, t >= self._t_end
        else:
            before, after = t <= self.t_start, t > self._t_end
        pos[before] = self.start
        pos[after] = self.target
        rest = before | after
        vel[rest] = 0.0
        acc[rest] = 0.0
        return pos.reshape(shape), vel.reshape(shape), acc.reshape(shape)


def _check_move(obj: Any) -> None:
    sets = object.__setattr__
    sets(obj, "start", _position("motion.start", obj.start))
    sets(obj, "target", _position("motion.target", obj.target))
    sets(obj, "v_max", check_real("motion.v_max", obj.v_max, low=0.0, low_inclusive=False,
                                  high=VELOCITY_MAX, unit="m/s"))
    sets(obj, "a_max", check_real("motion.a_max", obj.a_max, low=0.0, low_inclusive=False,
                                  high=ACCELERATION_MAX, unit="m/s^2"))
    sets(obj, "t_start", check_real("motion.t_start", obj.t_start, low=-TIME_MAX, high=TIME_MAX,
                                    unit="s"))


@dataclass(frozen=True)
class TrapezoidalMove(_PointToPoint):
    """Rest-to-rest move from ``start`` to ``target`` [m] with |ṡ| ≤ v_max, |s̈| ≤ a_max.

    The time-optimal bang-coast-bang profile: accelerate at a_max, cruise at v_max, decelerate
    at a_max. With D = |target − start|:

    - D ≥ v_max²/a_max: T = D/v_max + v_max/a_max (trapezoidal velocity);
    - otherwise v_max is not reached: T = 2√(D/a_max), peak velocity √(D a_max) (triangular).

    The stage holds at ``start`` before ``t_start`` [s] and at ``target`` after t_start + T.
    s̈ is piecewise constant and jumps at the breakpoints t_start, t_start + T_a,
    t_end − T_a, t_end (T_a = acceleration time); use ``evaluate(..., side=)`` there.
    Negative moves (target < start) are the mirror image.
    """

    start: float
    target: float
    v_max: float
    a_max: float
    t_start: float = 0.0

    def __post_init__(self) -> None:
        _check_move(self)
        dist = abs(self.target - self.start)
        v, a = self.v_max, self.a_max
        if dist == 0.0:
            self._build_hold()
            return
        if dist >= v * v / a:
            ta, vp, tv = v / a, v, dist / v - v / a
        else:
            ta = math.sqrt(dist / a)
            vp, tv = a * ta, 0.0
        self._build([(ta, a, 0.0), (tv / 2.0, 0.0, 0.0)], vp, a)


@dataclass(frozen=True)
class SCurveMove(_PointToPoint):
    """Jerk-limited rest-to-rest move: |ṡ| ≤ v_max, |s̈| ≤ a_max, |s⃛| ≤ j_max.

    The time-optimal 7-segment ("S-curve") profile for these symmetric bounds: jerk +j, 0, −j
    (acceleration phase, duration T_a), cruise (T_v), then −j, 0, +j (deceleration, the point
    reflection of the acceleration phase). s̈ is continuous and piecewise linear. With
    D = |target − start|, the regimes and move time T are

    1. v_max and a_max reached (v_max j_max ≥ a_max², D ≥ v_max (v_max/a_max + a_max/j_max)):
       T = D/v_max + v_max/a_max + a_max/j_max;
    2. v_max reached, a_max not (v_max j_max < a_max², D ≥ 2 v_max √(v_max/j_max)):
       T = D/v_max + 2√(v_max/j_max), peak acceleration √(v_max j_max);
    3. a_max reached, v_max not (D ≥ 2 a_max³/j_max², below the cruise limit of 1.):
       T = a_max/j_max + √(a_max²/j_max² + 4D/a_max);
    4. neither reached: T = 4 (D/(2 j_max))^⅓, peak acceleration (D j_max²/2)^⅓.

    The stage holds at ``start`` before ``t_start`` [s] and at ``target`` after t_start + T,
    reached exactly, at rest. Negative moves are the mirror image.
    """

    start: float
    target: float
    v_max: float
    a_max: float
    j_max: float
    t_start: float = 0.0

    def __post_init__(self) -> None:
        _check_move(self)
        object.__setattr__(self, "j_max", check_real(
            "motion.j_max", self.j_max, low=0.0, low_inclusive=False, high=JERK_MAX,
            unit="m/s^3"))
        dist = abs(self.target - self.start)
        v, a, j = self.v_max, self.a_max, self.j_max
        if dist == 0.0:
            self._build_hold()
            return
        # acceleration phase up to v_max: does it reach a_max?
        if v * j >= a * a:
            tj, tc, ap = a / j, v / a - a / j, a
        else:
            tj = math.sqrt(v / j)
            tc, ap = 0.0, j * tj
        ta = 2.0 * tj + tc
        if dist >= v * ta:                      # cruise at v_max
            vp, tv = v, (dist - v * ta) / v
        elif dist >= 2.0 * a ** 3 / j ** 2:     # a_max reached, v_max not
            tj, ap = a / j, a
            vp = 0.5 * (-a * a / j + math.sqrt((a * a / j) ** 2 + 4.0 * dist * a))
            tc, tv = max(0.0, vp / a - a / j), 0.0
        else:                                   # neither reached
            tj = (dist / (2.0 * j)) ** (1.0 / 3.0)
            ap, vp, tc, tv = j * tj, j * tj * tj, 0.0, 0.0
        self._build([(tj, 0.0, j), (tc, ap, 0.0), (tj, ap, -j), (tv / 2.0, 0.0, 0.0)],
                    min(vp, v), min(ap, a))


# --------------------------------------------------------------------------------------------
# Disturbances
# --------------------------------------------------------------------------------------------

def _check_harmonic(prefix: str, amplitude: Any, frequency: Any, phase: Any = 0.0
                    ) -> tuple[float, float, float]:
    g = check_real(f"{prefix}.amplitude", amplitude, low=0.0, high=AMPLITUDE_MAX, unit="m")
    e = check_real(f"{prefix}.frequency", frequency, low=0.0, high=FREQUENCY_MAX, unit="rad/s")
    p = check_real(f"{prefix}.phase", phase, low=-PHASE_MAX, high=PHASE_MAX, unit="rad")
    if g * e * e > ACCELERATION_MAX:
        raise ParameterError(
            f"{prefix}.amplitude", g,
            f"the peak disturbance acceleration amplitude*frequency^2 must be <= "
            f"{ACCELERATION_MAX:g} m/s^2 (frequency = {e:g} rad/s)")
    return g, e, p


def _harmonics_evaluate(harmonics: tuple[tuple[float, float, float], ...], t: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos, vel, acc = np.zeros(t.shape), np.zeros(t.shape), np.zeros(t.shape)
    for g, e, p in harmonics:
        if g == 0.0:
            continue
        arg = e * t + p
        s, c = np.sin(arg), np.cos(arg)
        pos += g * s
        vel += (g * e) * c
        acc -= (g * e * e) * s
    return pos, vel, acc


@dataclass(frozen=True)
class HarmonicDisturbance:
    """γ sin(εt + φ): the paper's disturbance term of Eq. 1 (φ = 0 there).

    Velocity γε cos(εt + φ), acceleration −γε² sin(εt + φ). ``amplitude`` γ ≥ 0 [m],
    ``frequency`` ε ≥ 0 [rad/s], ``phase`` φ [rad]. ε = 0 means no disturbance: the term is
    then the constant γ sin φ (zero for φ = 0) and contributes no acceleration.
    """

    amplitude: float
    frequency: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        g, e, p = _check_harmonic("disturbance", self.amplitude, self.frequency, self.phase)
        object.__setattr__(self, "amplitude", g)
        object.__setattr__(self, "frequency", e)
        object.__setattr__(self, "phase", p)

    @property
    def harmonics(self) -> tuple[tuple[float, float, float], ...]:
        """((γ, ε, φ),)."""
        return ((self.amplitude, self.frequency, self.phase),)

    def evaluate(self, t: Any, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(γ sin(εt+φ), γε cos(εt+φ), −γε² sin(εt+φ)) at times ``t`` [s]."""
        return _harmonics_evaluate(self.harmonics, _as_time(t, side))

    def breakpoints(self) -> np.ndarray:
        return _EMPTY.copy()


@dataclass(frozen=True)
class FourierDisturbance:
    """Σ_k γ_k sin(ε_k t + φ_k): a general periodic disturbance as a Fourier series (Sec. 2.1).

    ``harmonics`` is a sequence whose items are (γ, ε) or (γ, ε, φ) tuples or
    ``HarmonicDisturbance`` objects; it is stored as a tuple of (γ, ε, φ) float triples. Each
    harmonic obeys the bounds of ``HarmonicDisturbance``; at most 1000 harmonics, and the sum of
    their peak accelerations Σ γ_k ε_k² ≤ 1e4 m/s². An empty series is no disturbance.
    """

    harmonics: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        items = self.harmonics
        allowed = "must be a sequence of (amplitude, frequency[, phase]) tuples"
        if isinstance(items, (str, bytes)) or not hasattr(items, "__iter__"):
            raise ParameterError("disturbance.harmonics", items, allowed)
        items = list(items)
        check_int("disturbance.harmonics.count", len(items), low=0, high=HARMONICS_MAX)
        out = []
        for k, h in enumerate(items):
            name = f"disturbance.harmonics[{k}]"
            if isinstance(h, HarmonicDisturbance):
                h = h.harmonics[0]
            if isinstance(h, (str, bytes)) or not hasattr(h, "__len__") or len(h) not in (2, 3):
                raise ParameterError(name, h, "must be an (amplitude, frequency[, phase]) tuple")
            out.append(_check_harmonic(name, *h))
        total = sum(g * e * e for g, e, _ in out)
        if total > ACCELERATION_MAX:
            raise ParameterError("disturbance.harmonics", tuple(out),
                                 f"the sum of amplitude*frequency^2 must be <= "
                                 f"{ACCELERATION_MAX:g} m/s^2")
        object.__setattr__(self, "harmonics", tuple(out))

    def evaluate(self, t: Any, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sum of the harmonics' (position, velocity, acceleration) at times ``t`` [s]."""
        return _harmonics_evaluate(self.harmonics, _as_time(t, side))

    def breakpoints(self) -> np.ndarray:
        return _EMPTY.copy()


# --------------------------------------------------------------------------------------------
# The sum
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class StageMotion:
    """s(t) = s0(t) + disturbance(t) (paper Eq. 1): the stage motion the beam is driven by.

    ``profile`` is the commanded motion (any ``MotionProfile``), ``disturbance`` a
    ``HarmonicDisturbance``, ``FourierDisturbance`` (or any ``Disturbance``) or None.
    """

    profile: MotionProfile
    disturbance: Disturbance | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.profile, MotionProfile):
            raise ParameterError("motion.profile", self.profile,
                                 "must be a motion profile (ConstantAcceleration, "
                                 "ConstantVelocity, Hold, TrapezoidalMove, SCurveMove, ...)")
        if self.disturbance is not None and not isinstance(self.disturbance, Disturbance):
            raise ParameterError("disturbance", self.disturbance,
                                 "must be None, a HarmonicDisturbance or a FourierDisturbance")

    @property
    def harmonics(self) -> tuple[tuple[float, float, float], ...]:
        """The disturbance's (γ, ε, φ) triples; empty without a disturbance."""
        return () if self.disturbance is None else tuple(self.disturbance.harmonics)

    def evaluate(self, t: Any, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, ṡ, s̈) at times ``t`` [s]: profile plus disturbance."""
        shape = np.shape(_as_time(t, side))
        p, v, a = self.profile.evaluate(t, side)
        if self.disturbance is None:
            return _out(shape, p, v, a)
        dp, dv, da = self.disturbance.evaluate(t, side)
        return _out(shape, np.add(p, dp), np.add(v, dv), np.add(a, da))

    def breakpoints(self) -> np.ndarray:
        """Sorted union of the profile's and the disturbance's breakpoints."""
        parts = [np.asarray(self.profile.breakpoints(), np.float64)]
        if self.disturbance is not None:
            parts.append(np.asarray(self.disturbance.breakpoints(), np.float64))
        return np.unique(np.concatenate(parts))
