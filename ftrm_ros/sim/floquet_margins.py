"""Floquet stability margins of a configuration, per bending plane (docs/axial.md "Floquet margins").

For each simulated plane: the largest characteristic exponent μ [1/s] of the arm's modal Hill
system under the configuration's axial load a_ax(t) = ā + a1 sin(εt + φ) (> 0: the vibration grows
like e^{μt}, parametric resonance), and the signed distance of ε to the nearest edge of an open
instability tongue at the current amplitude [rad/s] (> 0 outside every tongue, < 0 inside).

- ā is the constant axial load (gravity along the arm, and a constant acceleration along it);
  a1 = ±γε² when the disturbance shakes the carriage along the arm, else 0.
- Without a periodic part there is no tongue: the margin is +inf and μ the static system's
  largest decay rate (0 undamped).
- The tongues examined are those of order k ≤ 2 centred at (Ω_m + Ω_n)/k ≤ 2ε (a tongue centred
  farther lies more than ε away). They involve only the modes with Ω_n ≤ 2kε = 4ε, so the Hill
  system is truncated to those (Rayleigh–Ritz: the lower modes' tongues barely depend on the
  upper modes) and a margin costs about a second, not minutes.

Pure numpy/scipy (``ftrm_ros.model.floquet``); the node runs it off its physics thread.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ftrm_ros.model.floquet import HillSystem, floquet_margin

#: Tongues of order up to this are examined (k = 1: ε ≈ 2Ω_n, the principal ones; k = 2: ε ≈ Ω_n).
MAX_ORDER = 2
#: The quantities of one plane in ``stability/floquet``, in order.
QUANTITIES = ("exponent", "tongue_margin")


@dataclass(frozen=True)
class PlaneFloquet:
    plane: str
    exponent: float       # μ [1/s], > 0 unstable
    margin: float         # [rad/s], > 0 outside every tongue; inf without a periodic axial load
    modes: int            # modes of the truncated Hill system (0: no tongue can be near ε)


def _static_exponent(system: HillSystem, mean: float) -> float:
    """The largest real part of the eigenvalues of the static (constant-load) system [1/s]."""
    n = system.num_modes
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -(np.diag(system.omega**2) + mean * system.geometric)
    a[n:, n:] = -np.diag(2.0 * system.zeta * system.omega)
    return float(np.linalg.eigvals(a).real.max())


def plane_floquet(plane: str, system: HillSystem, mean: float, amplitude: float, frequency: float) -> PlaneFloquet:
    """One plane: ``amplitude`` is the displacement amplitude γ [m] of the carriage's shake along
    the arm at ``frequency`` ε [rad/s] (0: none): a1 = γε², and the tongue edges are those at this
    γ (the drive's error keeps its amplitude while ε moves)."""
    if amplitude == 0.0 or frequency <= 0.0:
        return PlaneFloquet(plane, _static_exponent(system, mean) + 0.0, math.inf, 0)
    static = system.static_frequencies(mean)
    keep = int(np.count_nonzero(static <= 2.0 * MAX_ORDER * frequency))
    if keep == 0:
        return PlaneFloquet(plane, _static_exponent(system, mean), math.inf, 0)
    sub = HillSystem(system.omega[:keep], system.zeta[:keep], system.geometric[:keep, :keep])
    result = floquet_margin(sub, mean, abs(amplitude), frequency, kind="displacement", max_order=MAX_ORDER)
    return PlaneFloquet(plane, result.exponent, result.margin, keep)


def configuration_floquet(config: dict, geometry, planes, constant_axial: float) -> list[PlaneFloquet]:
    """Every simulated plane of an engine configuration (``Engine.floquet`` gives the arguments)."""
    sign = geometry.disturbance_sign(geometry.axis)
    gamma, eps = config["disturbance.amplitude"], config["disturbance.frequency"]
    amplitude = gamma if sign else 0.0
    out = []
    for plane in planes:
        if plane.axial is None:  # no axial load at all: the modes' own decay, no tongue
            m = plane.modal
            out.append(PlaneFloquet(plane.name, float((-m.zeta * m.omega).max()) + 0.0, math.inf, 0))
            continue
        out.append(plane_floquet(plane.name, HillSystem.from_axial(plane.axial), constant_axial, amplitude, eps))
    return out


def needs_search(config: dict, geometry) -> bool:
    """Whether the margins need the tongue search (seconds): a periodic axial load."""
    return bool(geometry.disturbance_sign(geometry.axis)) and config["disturbance.amplitude"] > 0 \
        and config["disturbance.frequency"] > 0


def floquet_of_config(config: dict) -> list[PlaneFloquet]:
    """``configuration_floquet`` of a complete configuration, building what it needs (for a worker
    process: takes and returns plain picklable values)."""
    from ftrm_ros.sim.engine import Engine  # the one config → planes path

    engine = Engine(config)
    return engine.floquet()
