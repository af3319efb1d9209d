"""Closed-form modal responses: Eq. 20 done right (docs/model.md "Correct equations").

For one mode, η̈ + 2ζωη̇ + ω²η = −p (a − γε² sin(εt + φ)) with η(0) = η0, η̇(0) = η̇0. Undamped:

    η = η0 cos ωt + (η̇0/ω) sin ωt − p a (1 − cos ωt)/ω²
        + p γ ε² [cos φ · S(t) + sin φ · C(t)],
    S = (ω sin εt − ε sin ωt) / (ω (ω² − ε²)),   C = (cos εt − cos ωt) / (ω² − ε²),

written with sinc so that it is exact and finite as ε → ω (at ε = ω, φ = 0 it is
p γ (sin ωt − ωt cos ωt)/2, the linear growth of resonance). Damped (ζ > 0): particular solution
p γ ε² Im(e^{i(εt+φ)} / (ω² − ε² + 2iζωε)) − p a/ω² plus the free decay of the remaining initial
values (under-, critically and over-damped). These are the test oracles of the stepper and the
instant evaluation used by the figures.
"""
from __future__ import annotations

import numpy as np


def _sin_over(delta: np.ndarray | float, t: np.ndarray) -> np.ndarray:
    """sin(δ t / 2) / δ, finite at δ = 0 (= t/2)."""
    return 0.5 * t * np.sinc(delta * t / (2.0 * np.pi))


def undamped_harmonic_from_rest(omega: float, frequency: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Responses S, C of ẍ + ω²x = sin εt (resp. cos εt) from rest, stable for every ε ≥ 0.

    With δ = ε − ω: ω sin εt − ε sin ωt = 2ω cos((ε+ω)t/2) sin(δt/2) − δ sin ωt and
    cos εt − cos ωt = −2 sin((ε+ω)t/2) sin(δt/2), and ω² − ε² = −δ(ω + ε); the δ cancels
    analytically into sin(δt/2)/δ.
    """
    t = np.asarray(t, dtype=float)
    delta = frequency - omega
    total = frequency + omega
    q = _sin_over(delta, t)
    s_resp = -(2.0 * omega * np.cos(0.5 * total * t) * q - np.sin(omega * t)) / (omega * total)
    c_resp = 2.0 * np.sin(0.5 * total * t) * q / total
    return s_resp, c_resp


def mode_response(omega: float, zeta: float, participation: float, t: np.ndarray, *,
                  acceleration: float = 0.0, amplitude: float = 0.0, frequency: float = 0.0,
                  phase: float = 0.0, eta0: float = 0.0, eta_dot0: float = 0.0) -> np.ndarray:
    """η(t) of one mode under s̈ = a − γε² sin(εt + φ) (Eqs. 18–20) from (η0, η̇0)."""
    t = np.asarray(t, dtype=float)
    p, a, g, eps = participation, acceleration, amplitude, frequency
    if zeta == 0.0:
        s_resp, c_resp = undamped_harmonic_from_rest(omega, eps, t)
        wt = omega * t
        return (eta0 * np.cos(wt) + eta_dot0 / omega * np.sin(wt) - p * a * (1.0 - np.cos(wt)) / omega**2
                + p * g * eps**2 * (np.cos(phase) * s_resp + np.sin(phase) * c_resp))
    # Particular solution (constant + stationary harmonic), then free decay of the rest.
    h = 1.0 / (omega**2 - eps**2 + 2j * zeta * omega * eps)
    force = p * g * eps**2
    rot = np.exp(1j * (eps * t + phase))
    particular = -p * a / omega**2 + force * np.imag(h * rot)
    part0 = -p * a / omega**2 + force * np.imag(h * np.exp(1j * phase))
    part_dot0 = force * np.imag(1j * eps * h * np.exp(1j * phase))
    x0, v0 = eta0 - part0, eta_dot0 - part_dot0
    return particular + free_response(omega, zeta, x0, v0, t)


def free_response(omega: float, zeta: float, x0: float, v0: float, t: np.ndarray) -> np.ndarray:
    """ẍ + 2ζωẋ + ω²x = 0 from (x0, v0), for every ζ ≥ 0."""
    t = np.asarray(t, dtype=float)
    if zeta < 1.0:
        wd = omega * np.sqrt(1.0 - zeta**2)
        return np.exp(-zeta * omega * t) * (x0 * np.cos(wd * t) + (v0 + zeta * omega * x0) / wd * np.sin(wd * t))
    if zeta == 1.0:
        return np.exp(-omega * t) * (x0 + (v0 + omega * x0) * t)
    root = omega * np.sqrt(zeta**2 - 1.0)
    r1, r2 = -zeta * omega + root, -zeta * omega - root
    c1 = (v0 - r2 * x0) / (r1 - r2)
    c2 = x0 - c1
    return c1 * np.exp(r1 * t) + c2 * np.exp(r2 * t)


def stationary_amplitude(omega, zeta, participation, amplitude, frequency):
    """W_n = |p| γ ε² / √((ω² − ε²)² + (2ζωε)²), the stationary tip amplitude of a harmonic [m]."""
    omega = np.asarray(omega, dtype=float)
    den = np.sqrt((omega**2 - frequency**2) ** 2 + (2.0 * np.asarray(zeta) * omega * frequency) ** 2)
    with np.errstate(divide="ignore"):
        return np.abs(participation) * amplitude * frequency**2 / den
