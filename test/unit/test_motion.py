"""Stage motion s(t) = s0(t) + disturbance (ftrm_ros.model.motion), checked against numbers
computed here independently: closed forms, textbook move-time formulas per regime, numerical
integration and finite differences."""
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftrm_ros.model.errors import ParameterError
from ftrm_ros.model.motion import (
    ConstantAcceleration,
    ConstantVelocity,
    Disturbance,
    FourierDisturbance,
    HarmonicDisturbance,
    Hold,
    MotionProfile,
    SCurveMove,
    StageMotion,
    TrapezoidalMove,
)

REL = 1e-12


# ----------------------------------------------------------------------------- helpers

def cumtrapz(y, t):
    """Cumulative trapezoid integral of samples y(t), starting at 0 (numpy only)."""
    return np.concatenate(([0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))))


def split_grid(profile, t0, t1, per_interval=200):
    """Samples on [t0, t1] that contain every breakpoint twice: once with its left limit, once
    with its right limit (zero-width step between them), so jumps of s̈ are integrated exactly.
    Returns t, p, v, a and the step width dt_max."""
    bps = profile.breakpoints()
    edges = np.unique(np.concatenate(([t0, t1], bps[(bps > t0) & (bps < t1)])))
    ts, ps, vs, as_ = [], [], [], []
    dt_max = 0.0
    for lo, hi in zip(edges[:-1], edges[1:]):
        t = np.linspace(lo, hi, per_interval + 1)
        dt_max = max(dt_max, (hi - lo) / per_interval)
        p, v, a = profile.evaluate(t, side="right")
        pl, vl, al = profile.evaluate(t[-1:], side="left")
        p[-1], v[-1], a[-1] = pl[0], vl[0], al[0]
        ts.append(t), ps.append(p), vs.append(v), as_.append(a)
    return (np.concatenate(ts), np.concatenate(ps), np.concatenate(vs), np.concatenate(as_),
            dt_max)


def trapezoid_time(dist, v, a):
    """Bang-coast-bang move time: triangular if the peak velocity √(aD) stays below v."""
    if math.sqrt(a * dist) <= v:
        return 2.0 * math.sqrt(dist / a), "triangular"
    return dist / v + v / a, "trapezoidal"


def scurve_time(dist, v, a, j):
    """Time-optimal jerk-limited rest-to-rest time, chosen by checking each regime's own peak
    values (Biagiotti & Melchiorri, Trajectory Planning for Automatic Machines, Sec. 3.4)."""
    # neither bound reached: four jerk pulses of length T/4
    t4 = (32.0 * dist / j) ** (1.0 / 3.0)
    a4, v4 = j * t4 / 4.0, j * (t4 / 4.0) ** 2
    if a4 <= a and v4 <= v:
        return t4, "neither", v4, a4
    # a_max reached, no cruise: velocity at mid-time is a (T/2 - a/j)
    t3 = a / j + math.sqrt((a / j) ** 2 + 4.0 * dist / a)
    v3 = a * (t3 / 2.0 - a / j)
    if a4 > a and v3 <= v:
        return t3, "a_max", v3, a
    # v_max reached: either with a_max (v j >= a²) or with peak acceleration √(v j) < a
    if math.sqrt(v * j) < a:
        return dist / v + 2.0 * math.sqrt(v / j), "v_max", v, math.sqrt(v * j)
    return dist / v + v / a + a / j, "v_max and a_max", v, a


def tolerances(m, dist_scale, jerk=None):
    """Times are absolute, so a time carries a rounding error t_eps of about eps·|t|: position,
    velocity and acceleration comparisons allow for v_max, a_max resp. j_max times that."""
    t_eps = 4.0 * np.finfo(float).eps * max(abs(m.t_start), abs(m.t_end))
    x_tol = 1e-12 * dist_scale + m.v_max * t_eps
    v_tol = 1e-12 * m.v_max + m.a_max * t_eps
    a_tol = 1e-12 * m.a_max + (0.0 if jerk is None else jerk) * t_eps
    return t_eps, x_tol, v_tol, a_tol


def check_move_invariants(m, dist_scale, jerk=None, per_interval=200):
    """The properties every rest-to-rest move must have."""
    T = m.duration
    t_eps, x_tol, v_tol, a_tol = tolerances(m, dist_scale, jerk)
    pad = 0.1 * T + 1e-3
    t, p, v, a, dt = split_grid(m, m.t_start - pad, m.t_end + pad, per_interval)
    # rest before, arrival exactly at rest after
    for side in ("left", "right"):
        pe, ve, ae = m.evaluate([m.t_end, m.t_end + pad, m.t_end + 1e6], side=side)
        assert np.all(pe == m.target) and np.all(ve == 0.0) and np.all(ae[1:] == 0.0)
        pb, vb, ab = m.evaluate([m.t_start, m.t_start - pad, m.t_start - 1e6], side=side)
        assert np.all(pb == m.start) and np.all(vb == 0.0) and np.all(ab[1:] == 0.0)
    # s̈ at the very ends: rest on the outer side (the inner side jumps for a trapezoid)
    assert m.evaluate(m.t_start, side="left")[2] == 0.0
    assert m.evaluate(m.t_end, side="right")[2] == 0.0
    # bounds
    assert np.max(np.abs(v)) <= m.v_max * (1 + REL)
    assert np.max(np.abs(a)) <= m.a_max * (1 + REL)
    assert np.max(np.abs(v)) == pytest.approx(m.peak_velocity, rel=1e-9, abs=v_tol)
    assert np.max(np.abs(a)) == pytest.approx(m.peak_acceleration, rel=1e-9, abs=a_tol)
    # monotone in the direction of the move, never overshooting
    sgn = np.sign(m.target - m.start)
    assert np.all(sgn * v >= -1e-15 * m.v_max)
    lo, hi = min(m.start, m.target), max(m.start, m.target)
    assert np.all(p >= lo - x_tol) and np.all(p <= hi + x_tol)
    # position and velocity continuous at every breakpoint
    bps = m.breakpoints()
    pL, vL, aL = m.evaluate(bps, side="left")
    pR, vR, aR = m.evaluate(bps, side="right")
    np.testing.assert_allclose(pL, pR, rtol=0, atol=x_tol)
    np.testing.assert_allclose(vL, vR, rtol=0, atol=v_tol)
    # v = ∫a exactly (a piecewise linear), p = ∫v up to the trapezoid rule's error for v'' = jerk
    np.testing.assert_allclose(v[0] + cumtrapz(a, t), v, rtol=0, atol=1e-9 * m.v_max + 1e3 * v_tol)
    jmax = 0.0 if jerk is None else jerk
    p_tol = jmax * T * dt ** 2 / 12.0 * 1.01 + 1e-9 * dist_scale + 1e3 * x_tol
    np.testing.assert_allclose(p[0] + cumtrapz(v, t), p, rtol=0, atol=p_tol)
    # time-reversal symmetry of rest-to-rest moves: v(t0 + τ) = v(t_end − τ)
    tau = np.linspace(0.0, T, 101)[1:-1]
    local_bps = m.breakpoints() - m.t_start      # keep off the jumps of s̈ (trapezoid)
    tau = tau[np.min(np.abs(tau[:, None] - local_bps[None, :]), axis=1) > 1e-9 * T + 4 * t_eps]
    _, v1, a1 = m.evaluate(m.t_start + tau)
    _, v2, a2 = m.evaluate(m.t_end - tau, side="left")
    np.testing.assert_allclose(v1, v2, rtol=0, atol=1e-9 * m.v_max + v_tol)
    np.testing.assert_allclose(a1, -a2, rtol=0, atol=1e-9 * m.a_max + 4 * a_tol)
    return t, p, v, a


def assert_raises_named(name, fn, *args, **kwargs):
    with pytest.raises(ParameterError) as e:
        fn(*args, **kwargs)
    assert e.value.name == name, str(e.value)
    assert str(e.value).startswith(name + " = ")
    return e.value


# ----------------------------------------------------------------------------- simple motions

def test_constant_acceleration_closed_form():
    m = ConstantAcceleration(0.1, start_position=0.2, start_velocity=-0.05)
    t = np.linspace(0.0, 5.0, 11)
    p, v, a = m.evaluate(t)
    np.testing.assert_allclose(p, 0.2 - 0.05 * t + 0.05 * t ** 2, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(v, -0.05 + 0.1 * t, rtol=1e-15, atol=1e-16)
    assert np.all(a == 0.1)
    assert m.breakpoints().size == 0
    assert all(x.dtype == np.float64 for x in (p, v, a))


def test_paper_eq18_defaults():
    p, v, a = ConstantAcceleration(0.1).evaluate([0.0, 1.0, 2.0])
    np.testing.assert_allclose(p, [0.0, 0.05, 0.2])
    np.testing.assert_allclose(v, [0.0, 0.1, 0.2])


def test_constant_velocity_and_hold():
    p, v, a = ConstantVelocity(0.01, start_position=1.0).evaluate(np.array([0.0, 3.0]))
    np.testing.assert_allclose(p, [1.0, 1.03])
    assert np.all(v == 0.01) and np.all(a == 0.0)
    p, v, a = Hold(0.3).evaluate([[0.0, 1.0], [2.0, 3.0]])
    assert p.shape == (2, 2) and np.all(p == 0.3) and np.all(v == 0) and np.all(a == 0)
    assert ConstantVelocity(1.0).breakpoints().size == 0 and Hold().breakpoints().size == 0


@pytest.mark.parametrize("m", [
    ConstantAcceleration(1.0), ConstantVelocity(1.0), Hold(1.0),
    TrapezoidalMove(0, 1, 1, 1), SCurveMove(0, 1, 1, 1, 1),
    HarmonicDisturbance(0.001, 15.0), FourierDisturbance([(0.001, 15.0)]),
    StageMotion(Hold(), HarmonicDisturbance(0.001, 5.0))])
def test_shapes_and_interface(m):
    assert isinstance(m, MotionProfile)
    for t in (0.5, np.zeros((3, 4)), [0.0, 1.0], np.empty(0)):
        out = m.evaluate(t)
        assert len(out) == 3
        for x in out:
            assert isinstance(x, np.ndarray) and x.dtype == np.float64
            assert x.shape == np.shape(t)
    bp = m.breakpoints()
    assert isinstance(bp, np.ndarray) and bp.ndim == 1 and np.all(np.diff(bp) > 0)


def test_profiles_are_frozen_and_hashable():
    m = SCurveMove(0, 1, 1, 1, 1)
    with pytest.raises(dataclasses.FrozenInstanceError, match="cannot assign to field 'v_max'"):
        m.v_max = 2.0
    assert m.v_max == 1.0
    assert m == SCurveMove(0.0, 1.0, 1.0, 1.0, 1.0)
    assert hash(m) == hash(SCurveMove(0.0, 1.0, 1.0, 1.0, 1.0))
    bp = m.breakpoints()
    bp[0] = 99.0                                # a copy: the profile is unaffected
    assert m.breakpoints()[0] == 0.0


# ----------------------------------------------------------------------------- trapezoidal

@pytest.mark.parametrize("start,target,v,a,regime", [
    (0.0, 1.0, 0.5, 1.0, "trapezoidal"),       # D a = 1 > v² = 0.25
    (0.0, 0.1, 0.5, 1.0, "triangular"),        # √(aD) = 0.316 < 0.5
    (0.2, -0.3, 0.5, 2.0, "trapezoidal"),
    (-1.0, -1.02, 1.0, 0.5, "triangular"),
])
def test_trapezoid_time_and_invariants(start, target, v, a, regime):
    m = TrapezoidalMove(start, target, v, a, t_start=0.3)
    T, reg = trapezoid_time(abs(target - start), v, a)
    assert reg == regime
    assert m.duration == pytest.approx(T, rel=REL)
    assert m.t_end == pytest.approx(0.3 + T, rel=REL)
    t, p, vel, acc = check_move_invariants(m, 1.0)
    # bang-coast-bang: wherever the stage moves, |a| = a_max or |v| = v_max
    moving = (t > m.t_start) & (t < m.t_end)
    assert np.all(np.isclose(np.abs(acc[moving]), a, rtol=1e-12)
                  | np.isclose(np.abs(vel[moving]), v, rtol=1e-9))


def test_trapezoid_known_points():
    m = TrapezoidalMove(0.0, 1.0, 0.5, 1.0)    # accel 0.5 s, cruise 1.5 s, decel 0.5 s
    p, v, a = m.evaluate([0.25, 0.5, 1.25, 2.0, 2.25, 2.5])
    np.testing.assert_allclose(p, [0.03125, 0.125, 0.5, 0.875, 0.96875, 1.0], atol=1e-15)
    np.testing.assert_allclose(v, [0.25, 0.5, 0.5, 0.5, 0.25, 0.0], atol=1e-15)
    np.testing.assert_allclose(m.breakpoints(), [0.0, 0.5, 2.0, 2.5])
    # jumps: left and right limits of s̈ at each breakpoint
    _, _, aL = m.evaluate(m.breakpoints(), side="left")
    _, _, aR = m.evaluate(m.breakpoints(), side="right")
    np.testing.assert_array_equal(aL, [0.0, 1.0, 0.0, -1.0])
    np.testing.assert_array_equal(aR, [1.0, 0.0, -1.0, 0.0])


def test_trapezoid_triangular_breakpoints():
    m = TrapezoidalMove(0.0, 0.25, 1.0, 1.0)   # triangular, 0.5 s up, 0.5 s down
    np.testing.assert_allclose(m.breakpoints(), [0.0, 0.5, 1.0])
    _, _, aL = m.evaluate(0.5, side="left")
    _, _, aR = m.evaluate(0.5, side="right")
    assert aL == 1.0 and aR == -1.0
    assert m.peak_velocity == pytest.approx(0.5)


def test_negative_moves_mirror_positive_ones():
    for cls, extra in ((TrapezoidalMove, ()), (SCurveMove, (7.0,))):
        up = cls(0.25, 1.0, 0.6, 2.0, *extra, t_start=0.2)       # |D| = 0.75 both ways
        down = cls(0.25, -0.5, 0.6, 2.0, *extra, t_start=0.2)
        assert up.duration == down.duration
        np.testing.assert_array_equal(up.breakpoints(), down.breakpoints())
        t = np.linspace(0.0, up.t_end + 0.5, 777)
        pu, vu, au = up.evaluate(t)
        pd, vd, ad = down.evaluate(t)
        np.testing.assert_allclose(pd - 0.25, -(pu - 0.25), atol=1e-15)
        np.testing.assert_allclose(vd, -vu, atol=1e-15)
        np.testing.assert_allclose(ad, -au, atol=1e-15)


@pytest.mark.parametrize("cls,extra", [(TrapezoidalMove, ()), (SCurveMove, (3.0,))])
def test_zero_length_move_is_a_hold(cls, extra):
    m = cls(0.4, 0.4, 1.0, 1.0, *extra, t_start=1.0)
    assert m.duration == 0.0 and m.breakpoints().size == 0
    p, v, a = m.evaluate([0.0, 1.0, 2.0])
    assert np.all(p == 0.4) and np.all(v == 0) and np.all(a == 0)


# ----------------------------------------------------------------------------- S-curve

@pytest.mark.parametrize("dist,v,a,j,regime", [
    (1.0, 0.5, 1.0, 5.0, "v_max and a_max"),   # v j = 2.5 >= a² = 1, long move
    (1.0, 0.5, 2.0, 2.0, "v_max"),             # v j = 1 < a² = 4
    (0.5, 2.0, 1.0, 10.0, "a_max"),            # 2a³/j² = 0.02 <= D, v not reached
    (0.01, 2.0, 1.0, 10.0, "neither"),         # D < 2a³/j² = 0.02
    (0.02, 2.0, 1.0, 10.0, None),              # a_max reached just at the peak: both formulas
    (0.7, 0.5, 1.0, 2.0, None),                # v_max reached just at the end of acceleration
    (0.575, 0.2, 0.5, 2.5, "v_max and a_max"),
])
def test_scurve_time_per_regime(dist, v, a, j, regime):
    T, reg, vp, ap = scurve_time(dist, v, a, j)
    if regime is None:                         # on a regime boundary the neighbours agree
        assert reg in ("a_max", "neither", "v_max and a_max")
    else:
        assert reg == regime
    for sign in (1.0, -1.0):
        m = SCurveMove(0.1, 0.1 + sign * dist, v, a, j, t_start=0.25)
        assert m.duration == pytest.approx(T, rel=1e-12)
        assert m.peak_velocity == pytest.approx(vp, rel=1e-12)
        assert m.peak_acceleration == pytest.approx(ap, rel=1e-12)
        check_move_invariants(m, 1.0, jerk=j)


def test_scurve_known_profile():
    # D = 1, v = 0.5, a = 1, j = 5: Tj = 0.2, constant accel 0.3, Ta = 0.7, cruise 1.3, T = 2.7
    m = SCurveMove(0.0, 1.0, 0.5, 1.0, 5.0)
    np.testing.assert_allclose(m.breakpoints(), [0, 0.2, 0.5, 0.7, 2.0, 2.2, 2.5, 2.7],
                               atol=1e-15)
    p, v, a = m.evaluate([0.1, 0.2, 0.7, 1.35, 2.7])
    np.testing.assert_allclose(a, [0.5, 1.0, 0.0, 0.0, 0.0], atol=1e-14)
    np.testing.assert_allclose(v, [0.025, 0.1, 0.5, 0.5, 0.0], atol=1e-14)
    # p(0.1) = j t³/6; p(T/2) = D/2
    np.testing.assert_allclose(p, [5 * 0.1 ** 3 / 6, 5 * 0.2 ** 3 / 6, 0.175, 0.5, 1.0],
                               atol=1e-14)


def test_scurve_neither_regime_has_no_cruise_kink():
    m = SCurveMove(0.0, 0.02, 2.0, 2.0, 10.0)  # T = 4 (D/2j)^(1/3) = 0.4, jerk +,-,-,+
    np.testing.assert_allclose(m.breakpoints(), [0.0, 0.1, 0.3, 0.4], atol=1e-15)


def scurve_checks(m, j, per_interval=150):
    scale = max(abs(m.start), abs(m.target), 1.0)
    t, p, v, a = check_move_invariants(m, scale, jerk=j, per_interval=per_interval)
    t_eps, _, v_tol, a_tol = tolerances(m, scale, j)
    # acceleration continuous at every breakpoint
    bps = m.breakpoints()
    _, _, aL = m.evaluate(bps, side="left")
    _, _, aR = m.evaluate(bps, side="right")
    np.testing.assert_allclose(aL, aR, rtol=0, atol=1e-9 * m.a_max + a_tol)
    # per interval between breakpoints: a is linear (zero second difference), |jerk| <= j_max,
    # and a bound is active everywhere (time-optimal bang-bang structure)
    edges = np.concatenate(([m.t_start], bps, [m.t_end]))
    for lo, hi in zip(edges[:-1], edges[1:]):
        if hi - lo < 1e-9 * m.duration:
            continue
        tt = np.linspace(lo, hi, 21)
        _, vv, aa = m.evaluate(tt)
        d2 = np.diff(aa, 2)
        assert np.max(np.abs(d2)) <= 1e-8 * m.a_max + 4 * a_tol
        slope = (aa[-1] - aa[0]) / (hi - lo)
        s_rel = 1e-6 + 4 * t_eps / (hi - lo)
        assert abs(slope) <= j * (1 + s_rel)
        mid = slice(1, -1)
        active = (np.isclose(abs(slope), j, rtol=s_rel)
                  | np.isclose(np.abs(aa[mid]), m.a_max, rtol=1e-9, atol=a_tol).all()
                  | np.isclose(np.abs(vv[mid]), m.v_max, rtol=1e-9, atol=v_tol).all())
        assert active, (lo, hi, slope)
    # the time can not beat any single-bound lower limit
    dist = abs(m.target - m.start)
    assert m.duration >= dist / m.v_max * (1 - REL)
    assert m.duration >= 2 * math.sqrt(dist / m.a_max) * (1 - REL)
    assert m.duration >= (32 * dist / j) ** (1 / 3) * (1 - REL)


def log_uniform(lo, hi):
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda x: 10.0 ** x)


@settings(max_examples=60, deadline=None)
@given(start=st.floats(-2.0, 2.0), dist=log_uniform(1e-4, 10.0), sign=st.sampled_from([1, -1]),
       v=log_uniform(1e-3, 3.0), a=log_uniform(1e-2, 50.0), j=log_uniform(1e-1, 1e3),
       t0=st.floats(-5.0, 5.0))
def test_scurve_invariants_random(start, dist, sign, v, a, j, t0):
    m = SCurveMove(start, start + sign * dist, v, a, j, t_start=t0)
    T, reg, vp, ap = scurve_time(abs(m.target - m.start), v, a, j)
    assert m.duration == pytest.approx(T, rel=1e-9)
    assert m.peak_velocity == pytest.approx(vp, rel=1e-9)
    assert m.peak_acceleration == pytest.approx(ap, rel=1e-9)
    scurve_checks(m, j)


@settings(max_examples=40, deadline=None)
@given(start=st.floats(-2.0, 2.0), dist=log_uniform(1e-4, 10.0), sign=st.sampled_from([1, -1]),
       v=log_uniform(1e-3, 3.0), a=log_uniform(1e-2, 50.0), t0=st.floats(-5.0, 5.0))
def test_trapezoid_invariants_random(start, dist, sign, v, a, t0):
    m = TrapezoidalMove(start, start + sign * dist, v, a, t_start=t0)
    T, _ = trapezoid_time(abs(m.target - m.start), v, a)
    assert m.duration == pytest.approx(T, rel=1e-9)
    check_move_invariants(m, max(abs(start), abs(m.target), 1.0), per_interval=100)


def test_scurve_plain_uniform_grid_integrals():
    """Without the breakpoint-aware grid: integrals still agree to the grid's accuracy."""
    m = SCurveMove(0.0, 0.3, 0.4, 1.5, 20.0, t_start=0.05)
    t = np.linspace(0.0, m.t_end + 0.1, 20001)
    p, v, a = m.evaluate(t)
    dt = t[1] - t[0]
    np.testing.assert_allclose(cumtrapz(a, t), v, atol=20.0 * dt ** 2 * 10)
    np.testing.assert_allclose(cumtrapz(v, t), p, atol=1e-7)
    # s̈ continuous: no step between samples bigger than j_max dt
    assert np.max(np.abs(np.diff(a))) <= 20.0 * dt * (1 + 1e-9)


# ----------------------------------------------------------------------------- disturbances

def test_harmonic_disturbance_values_and_derivatives():
    d = HarmonicDisturbance(0.003, 15.0, phase=0.4)
    t = np.linspace(0.0, 2.0, 401)
    p, v, a = d.evaluate(t)
    np.testing.assert_allclose(p, 0.003 * np.sin(15.0 * t + 0.4), atol=1e-18)
    np.testing.assert_allclose(a, -0.003 * 225.0 * np.sin(15.0 * t + 0.4), atol=1e-15)
    h = 1e-5
    pp, vp, _ = d.evaluate(t + h)
    pm, vm, _ = d.evaluate(t - h)
    np.testing.assert_allclose((pp - pm) / (2 * h), v, rtol=0, atol=1e-8 * 0.003 * 15)
    np.testing.assert_allclose((vp - vm) / (2 * h), a, rtol=0, atol=1e-7 * 0.003 * 225)
    assert d.harmonics == ((0.003, 15.0, 0.4),)
    assert d.breakpoints().size == 0
    assert isinstance(d, Disturbance)


def test_zero_frequency_is_no_disturbance():
    p, v, a = HarmonicDisturbance(0.001, 0.0).evaluate(np.linspace(0, 3, 7))
    assert np.all(p == 0) and np.all(v == 0) and np.all(a == 0)
    p, v, a = HarmonicDisturbance(0.001, 0.0, phase=0.5).evaluate([0.0, 9.0])
    np.testing.assert_allclose(p, 0.001 * math.sin(0.5))
    assert np.all(v == 0) and np.all(a == 0)


def test_fourier_is_the_sum_of_its_harmonics():
    hs = [(0.001, 5.0, 0.0), (0.0005, 15.0, 1.0), HarmonicDisturbance(0.0002, 45.0, -0.3)]
    f = FourierDisturbance(hs + [(0.0001, 7.0)])
    assert f.harmonics == ((0.001, 5.0, 0.0), (0.0005, 15.0, 1.0), (0.0002, 45.0, -0.3),
                           (0.0001, 7.0, 0.0))
    t = np.linspace(-1.0, 3.0, 513)
    total = [np.zeros_like(t) for _ in range(3)]
    for g, e, ph in f.harmonics:
        for acc, x in zip(total, HarmonicDisturbance(g, e, ph).evaluate(t)):
            acc += x
    for got, want in zip(f.evaluate(t), total):
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-18)
    # derivatives by finite differences
    h = 1e-5
    p, v, a = f.evaluate(t)
    np.testing.assert_allclose((f.evaluate(t + h)[0] - f.evaluate(t - h)[0]) / (2 * h), v,
                               atol=1e-9)
    np.testing.assert_allclose((f.evaluate(t + h)[1] - f.evaluate(t - h)[1]) / (2 * h), a,
                               atol=1e-7)
    assert FourierDisturbance([]).harmonics == ()
    assert np.all(FourierDisturbance(()).evaluate(t)[2] == 0)
    assert f.breakpoints().size == 0


# ----------------------------------------------------------------------------- stage motion

def test_stage_motion_is_paper_eq1():
    a, g, e = 0.1, 0.001, 15.0
    sm = StageMotion(ConstantAcceleration(a), HarmonicDisturbance(g, e))
    t = np.linspace(0.0, 10.0, 1001)
    p, v, acc = sm.evaluate(t)
    np.testing.assert_allclose(p, 0.5 * a * t ** 2 + g * np.sin(e * t), rtol=1e-14, atol=1e-17)
    np.testing.assert_allclose(v, a * t + g * e * np.cos(e * t), rtol=1e-14, atol=1e-17)
    np.testing.assert_allclose(acc, a - g * e ** 2 * np.sin(e * t), rtol=1e-14, atol=1e-15)
    assert sm.harmonics == ((g, e, 0.0),)
    assert sm.breakpoints().size == 0


def test_stage_motion_combines_breakpoints_and_sides():
    mv = TrapezoidalMove(0.0, 1.0, 0.5, 1.0)
    sm = StageMotion(mv, FourierDisturbance([(0.001, 5.0), (0.001, 15.0)]))
    np.testing.assert_array_equal(sm.breakpoints(), mv.breakpoints())
    _, _, aL = sm.evaluate(0.5, side="left")
    _, _, aR = sm.evaluate(0.5, side="right")
    assert aL - aR == pytest.approx(1.0)
    assert len(sm.harmonics) == 2
    plain = StageMotion(mv)
    assert plain.harmonics == ()
    for x, y in zip(plain.evaluate([0.1, 1.0]), mv.evaluate([0.1, 1.0])):
        np.testing.assert_array_equal(x, y)


# ----------------------------------------------------------------------------- validation

BAD = [
    ("motion.acceleration", ConstantAcceleration, (float("nan"),), {}),
    ("motion.acceleration", ConstantAcceleration, (2e4,), {}),
    ("motion.acceleration", ConstantAcceleration, (True,), {}),
    ("motion.start_position", ConstantAcceleration, (0.1,), {"start_position": 1e4}),
    ("motion.start_velocity", ConstantAcceleration, (0.1,), {"start_velocity": float("inf")}),
    ("motion.velocity", ConstantVelocity, ("fast",), {}),
    ("motion.velocity", ConstantVelocity, (-2e3,), {}),
    ("motion.position", Hold, (None,), {}),
    ("motion.start", TrapezoidalMove, (2e3, 0.0, 1.0, 1.0), {}),
    ("motion.target", TrapezoidalMove, (0.0, float("nan"), 1.0, 1.0), {}),
    ("motion.v_max", TrapezoidalMove, (0.0, 1.0, 0.0, 1.0), {}),
    ("motion.v_max", TrapezoidalMove, (0.0, 1.0, -1.0, 1.0), {}),
    ("motion.a_max", TrapezoidalMove, (0.0, 1.0, 1.0, 0.0), {}),
    ("motion.a_max", TrapezoidalMove, (0.0, 1.0, 1.0, 1e5), {}),
    ("motion.t_start", TrapezoidalMove, (0.0, 1.0, 1.0, 1.0), {"t_start": 1e7}),
    ("motion.duration", TrapezoidalMove, (0.0, 1.0, 1e-12, 1.0), {}),
    ("motion.j_max", SCurveMove, (0.0, 1.0, 1.0, 1.0, 0.0), {}),
    ("motion.j_max", SCurveMove, (0.0, 1.0, 1.0, 1.0, float("inf")), {}),
    ("motion.v_max", SCurveMove, (0.0, 1.0, float("nan"), 1.0, 1.0), {}),
    ("disturbance.amplitude", HarmonicDisturbance, (-0.001, 15.0), {}),
    ("disturbance.amplitude", HarmonicDisturbance, (1.0, 1e3), {}),      # γε² = 1e6 m/s²
    ("disturbance.frequency", HarmonicDisturbance, (0.001, -1.0), {}),
    ("disturbance.frequency", HarmonicDisturbance, (0.001, 1e6), {}),
    ("disturbance.phase", HarmonicDisturbance, (0.001, 1.0), {"phase": float("nan")}),
    ("disturbance.harmonics", FourierDisturbance, (5.0,), {}),
    ("disturbance.harmonics[1]", FourierDisturbance, ([(0.001, 1.0), (0.001,)],), {}),
    ("disturbance.harmonics[0].frequency", FourierDisturbance, ([(0.001, "x")],), {}),
    ("disturbance.harmonics", FourierDisturbance, ([(0.9, 100.0), (0.9, 100.0)],), {}),
    ("disturbance.harmonics.count", FourierDisturbance, ([(0.0, 1.0)] * 1001,), {}),
    ("motion.profile", StageMotion, (0.1,), {}),
    ("disturbance", StageMotion, (Hold(), 0.001), {}),
]


@pytest.mark.parametrize("name,cls,args,kwargs", BAD, ids=[f"{b[0]}-{i}" for i, b in enumerate(BAD)])
def test_bad_values_raise_naming_the_parameter(name, cls, args, kwargs):
    err = assert_raises_named(name, cls, *args, **kwargs)
    assert "allowed" in str(err)
    assert isinstance(err, ValueError)


def test_error_message_states_value_and_range():
    err = assert_raises_named("motion.v_max", SCurveMove, 0.0, 1.0, -2.5, 1.0, 1.0)
    assert "-2.5" in str(err) and "> 0" in str(err) and "m/s" in str(err)


def test_bad_side_is_refused():
    assert_raises_named("side", SCurveMove(0, 1, 1, 1, 1).evaluate, 0.5, side="middle")
    assert_raises_named("side", Hold().evaluate, 0.5, side=None)


def test_limits_are_inclusive():
    ConstantAcceleration(1e4, start_position=-1e3, start_velocity=1e3)
    SCurveMove(-1e3, 1e3, 1e3, 1e4, 1e7)
    HarmonicDisturbance(1e-6, 1e5)
    HarmonicDisturbance(1e3, 0.0)
    assert HarmonicDisturbance(0, 5).amplitude == 0.0
