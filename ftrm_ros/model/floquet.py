"""Floquet stability of the axially excited arm: multipliers, exponents, tongue edges (docs/axial.md).

Per bending plane the tip contributions obey the Hill system (docs/axial.md Eq. A4)

    η̈ + C η̇ + (W + a_ax(t) Ĝ) η = 0,    a_ax(t) = a0 + a1 cos(εt + φ),    T = 2π/ε,

with W = diag(ω_n²), C = diag(2ζ_nω_n) and Ĝ from ``axial.AxialModel``. Its monodromy matrix
Φ = X(T) (X(0) = I, state x = (η, η̇)) has the Floquet multipliers λ as eigenvalues; the largest
characteristic exponent is μ = max ln|λ| / T [1/s] (> 0: parametric resonance).

Integration: fourth-order Magnus with two Gauss points on ``substeps`` equal sub-steps,
    Ω_j = h A(a_j⁺ + a_j⁻)/2-part + (√3/12) h² (a_j⁻ − a_j⁺)·[B, A0],   A(t) = A0 + a_ax(t) B,
each exponential by scaling and squaring of a degree-14 Taylor polynomial, batched over the
sub-steps; exact when a1 = 0. Measured against DOP853 at rtol 1e-13: docs/axial.md.

Tongue edges (the sign problem): without damping μ is exactly 0 on a plateau outside the tongues,
so μ cannot be root-found. The undamped system is time-reversible about a crest of a_ax; started
there, its monodromy satisfies Φ⁻¹ = RΦR (R = diag(I, −I)), so ½(Φ + Φ⁻¹) = diag(Φ_ηη, Φ_η̇η̇)
and the n "half-traces" ρ_i = eig(Φ_ηη) = (λ + 1/λ)/2 are exact, one per multiplier pair. Stable
iff every ρ_i is real and in [−1, 1]. The signed indicator is the largest of |ρ_i| − 1 (real ρ:
crosses 0 at the edges of the tongues at 2ω_n/k, where λ passes ±1) and −((ρ_i − ρ_j)/2)² over
neighbouring ρ (becomes +(Im ρ)² when two merge into a complex pair: the edges of the combination
tongues at (ω_m + ω_n)/k). With damping (any ζ_n > 0) the indicator is μ itself, < 0 outside.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from .axial import AxialModel
from .errors import ParameterError, check_choice, check_int, check_real

#: How a tongue's amplitude is held fixed while ε varies: "displacement" γ [m] of an axial
#: carriage ripple u = γ sin(εt + φ), so a1 = γε²; or "acceleration" a1 [m/s²] itself.
AMPLITUDE_KINDS = ("displacement", "acceleration")
#: How far a tongue's edge is searched from its center (factor up and down).
EDGE_SEARCH_SPAN = 64.0
_TAYLOR_ORDER = 14
_GAUSS = (0.5 - math.sqrt(3.0) / 6.0, 0.5 + math.sqrt(3.0) / 6.0)


@dataclass(frozen=True)
class HillSystem:
    """η̈ + diag(2ζω) η̇ + (diag ω² + a Ĝ) η = 0: the modal Hill system of one bending plane."""

    omega: np.ndarray       # ω_n unloaded [rad/s]
    zeta: np.ndarray        # ζ_n
    geometric: np.ndarray   # Ĝ [1/m], (n, n)

    def __post_init__(self):
        omega = np.atleast_1d(np.asarray(self.omega, dtype=float))
        zeta = np.broadcast_to(np.asarray(self.zeta, dtype=float), omega.shape).copy()
        g = np.atleast_2d(np.asarray(self.geometric, dtype=float))
        if g.shape != (omega.size, omega.size) or np.any(omega <= 0) or np.any(zeta < 0):
            raise ParameterError("floquet.system", (omega.shape, g.shape),
                                 "needs ω_n > 0, ζ_n ≥ 0 and an n×n geometric matrix")
        object.__setattr__(self, "omega", omega)
        object.__setattr__(self, "zeta", zeta)
        object.__setattr__(self, "geometric", g)

    @classmethod
    def from_axial(cls, axial: AxialModel) -> HillSystem:
        """The Hill system of an ``AxialModel`` (its modal damping, its Ĝ)."""
        return cls(axial.modal.omega, axial.modal.zeta, axial.geometric_tip)

    @property
    def num_modes(self) -> int:
        return self.omega.size

    @property
    def damped(self) -> bool:
        return bool(np.any(self.zeta > 0))

    def static_frequencies(self, mean: float) -> np.ndarray:
        """Ω_n under a constant a_ax = mean: √eig(W + a Ĝ), ascending; NaN past buckling."""
        lam = np.sort(np.linalg.eigvals(np.diag(self.omega**2) + mean * self.geometric).real)
        return np.sqrt(np.where(lam > 0, lam, np.nan))

    def _balanced(self) -> tuple[np.ndarray, np.ndarray]:
        """A0 and B in balanced coordinates y = (η, η̇/ω): A(a) = A0 + a B, norms ~ ω_max."""
        n, om = self.num_modes, self.omega
        a0 = np.zeros((2 * n, 2 * n))
        a0[:n, n:] = np.diag(om)
        a0[n:, :n] = -np.diag(om)
        a0[n:, n:] = -np.diag(2.0 * self.zeta * om)
        b = np.zeros((2 * n, 2 * n))
        b[n:, :n] = -self.geometric / om[:, None]
        return a0, b


def _expm_batch(a: np.ndarray) -> np.ndarray:
    """e^{A_j} for a stack (N, m, m): one common scaling 2^s, degree-14 Taylor, s squarings.

    After scaling ‖A‖₁ ≤ ½, where the Taylor remainder is below e^½ 2^{−15}/15! ≈ 4e−17 (relative).
    scipy.linalg.expm over a stack costs ~2.6 ms a 10×10 matrix; this is ~50× faster.
    """
    norm = np.abs(a).sum(axis=-2).max()
    s = max(0, int(math.ceil(math.log2(norm / 0.5)))) if norm > 0.5 else 0
    x = a / 2.0**s
    eye = np.broadcast_to(np.eye(a.shape[-1]), a.shape)
    out = eye + x / _TAYLOR_ORDER
    for k in range(_TAYLOR_ORDER - 1, 0, -1):  # Horner: I + X/1 (I + X/2 (… (I + X/14)))
        out = eye + (x @ out) / k
    for _ in range(s):
        out = out @ out
    return out


def default_substeps(system: HillSystem, frequency: float, amplitude: float = 0.0) -> int:
    """Magnus sub-steps a period (docs/axial.md, measured): the largest of 256·(1 + 2q̂),
    16 per period of the highest mode, with q̂ = 2|a1|‖Ĝ‖/ε² the Mathieu q of the modulation."""
    periods = system.omega.max() / frequency
    q_hat = 2.0 * abs(amplitude) * np.linalg.norm(system.geometric, 2) / frequency**2
    return int(max(256.0 * (1.0 + 2.0 * q_hat), math.ceil(16.0 * periods)))


def step_maps(system: HillSystem, times: np.ndarray, h: float, acceleration) -> np.ndarray:
    """Balanced Magnus maps e^{Ω_j} of the sub-steps [t_j, t_j + h], (N, 2n, 2n).

    ``acceleration(t)`` is a_ax, vectorised. Ω_j = h A0 + h ā_j B + (√3/12) h² (a_j2 − a_j1)[B, A0]
    with a_j1,2 = a_ax at the two Gauss points; for a constant a_ax it is exactly h A(a).
    """
    a0, b = system._balanced()
    a1 = np.asarray(acceleration(times + _GAUSS[0] * h), dtype=float)
    a2 = np.asarray(acceleration(times + _GAUSS[1] * h), dtype=float)
    comm = b @ a0 - a0 @ b
    omega = (h * a0[None] + (0.5 * h * (a1 + a2))[:, None, None] * b[None]
             + (math.sqrt(3.0) / 12.0 * h * h * (a2 - a1))[:, None, None] * comm[None])
    return _expm_batch(omega)


def _product(maps: np.ndarray) -> np.ndarray:
    """maps[N−1] ⋯ maps[1] maps[0] by pairwise (tree) products."""
    while maps.shape[0] > 1:
        if maps.shape[0] % 2:
            maps = np.concatenate([maps, np.eye(maps.shape[-1])[None]], axis=0)
        maps = maps[1::2] @ maps[0::2]
    return maps[0]


def monodromy(system: HillSystem, mean: float, amplitude: float, frequency: float, phase: float = 0.0,
              substeps: int | None = None) -> np.ndarray:
    """Φ = X(T) from t = 0 for a_ax = mean + amplitude·cos(εt + φ), in (η, η̇) coordinates."""
    eps = check_real("floquet.frequency", frequency, low=0.0, low_inclusive=False, unit="rad/s")
    n = substeps or default_substeps(system, eps, amplitude)
    n = check_int("floquet.substeps", n, low=1, high=10**6)
    period = 2.0 * math.pi / eps
    h = period / n
    maps = step_maps(system, np.arange(n) * h, h, lambda t: mean + amplitude * np.cos(eps * t + phase))
    phi = _product(maps)
    scale = np.concatenate([np.ones(system.num_modes), system.omega])  # x = S⁻¹ y, S = diag(1, 1/ω)
    return phi * scale[:, None] / scale[None, :]


def multipliers(system: HillSystem, mean: float, amplitude: float, frequency: float, **kw) -> np.ndarray:
    """The Floquet multipliers λ (eigenvalues of Φ), 2n complex numbers."""
    return np.linalg.eigvals(monodromy(system, mean, amplitude, frequency, **kw))


def characteristic_exponent(system: HillSystem, mean: float, amplitude: float, frequency: float,
                            **kw) -> float:
    """μ = max ln|λ| / T [1/s]: > 0 the arm's vibration grows like e^{μt} (parametric resonance)."""
    lam = multipliers(system, mean, amplitude, frequency, **kw)
    return float(np.log(np.abs(lam)).max() * frequency / (2.0 * math.pi))


def stability_indicator(system: HillSystem, mean: float, amplitude: float, frequency: float,
                        substeps: int | None = None) -> float:
    """Signed and continuous in ε: > 0 inside a tongue, < 0 outside (see the module docstring).

    Damped systems: μ. Undamped: max(|ρ_i| − 1 over real ρ_i, −((ρ_i − ρ_j)/2)² over neighbours),
    ρ_i = eig(Φ_ηη) of the monodromy started at a crest of a_ax (phase 0).
    """
    if system.damped:
        return characteristic_exponent(system, mean, amplitude, frequency, substeps=substeps)
    n = system.num_modes
    rho = np.linalg.eigvals(monodromy(system, mean, amplitude, frequency, 0.0, substeps)[:n, :n])
    rho = rho[np.argsort(rho.real)]
    complex_ = np.abs(rho.imag) > 1e-9 * np.maximum(1.0, np.abs(rho))
    values = [np.abs(rho[~complex_].real) - 1.0]
    if n > 1:
        values.append((-((rho[1:] - rho[:-1]) / 2.0) ** 2).real)
    return float(np.concatenate(values).max())


def _acceleration_amplitude(amplitude: float, frequency: float, kind: str) -> float:
    return amplitude * frequency**2 if kind == "displacement" else amplitude


@dataclass(frozen=True)
class Tongue:
    """One instability tongue near ε = (Ω_m + Ω_n)/k at a fixed amplitude (modes 1-based)."""

    modes: tuple[int, int]
    order: int               # k
    center: float            # (Ω_m + Ω_n)/k with Ω the static frequencies under a0 [rad/s]
    lower: float             # ε where the indicator crosses 0 from below [rad/s]
    upper: float             # … and back [rad/s]
    peak_frequency: float    # ε of the largest indicator found [rad/s]
    peak_exponent: float     # μ there [1/s]


def _check_tongue_request(system: HillSystem, modes, order: int, kind: str) -> tuple[tuple[int, int], int]:
    check_choice("floquet.amplitude_kind", kind, AMPLITUDE_KINDS)
    order = check_int("floquet.order", order, low=1, high=8)
    m, n = (check_int("floquet.modes", i, low=1, high=system.num_modes) for i in modes)
    return (min(m, n), max(m, n)), order


def _edge(indicator, peak: float, step: float, center: float, tol: float) -> float:
    """The crossing of 0 from ``peak`` (indicator > 0) in the direction of ``step`` (±).

    The step doubles until the indicator is ≤ 0, then brentq. A band reaching past 64·center
    upwards returns inf, past center/64 downwards 0.0 (e.g. the first tongue at q ≳ 0.9, which
    merges with the a < a_0(q) region of the Mathieu chart).
    """
    inside, low, high = peak, center / EDGE_SEARCH_SPAN, center * EDGE_SEARCH_SPAN
    while True:
        probe = min(max(inside + step, low), high)
        value = indicator(probe)
        if value > 0.0 and probe in (low, high):
            return 0.0 if probe == low else math.inf
        if value <= 0.0:
            lo, hi = sorted((inside, probe))
            return brentq(indicator, lo, hi, xtol=tol, rtol=4 * np.finfo(float).eps)
        inside, step = probe, 2.0 * step


def tongue(system: HillSystem, mean: float, amplitude: float, modes: tuple[int, int] = (1, 1), order: int = 1,
           kind: str = "displacement", window: float = 0.05, substeps: int | None = None) -> Tongue | None:
    """The tongue near ε = (Ω_m + Ω_n)/k at a fixed ``amplitude`` (γ [m] or a1 [m/s²], ``kind``).

    The signed ``stability_indicator`` is scanned on 33 points of center·(1 ± window), the window
    clipped to half the distance to the nearest other center of order ≤ k; if none is
    > 0 its peak is refined (bounded Brent), and None returned if the tongue is still closed (e.g.
    a difference or a high-order tongue at small amplitude). Each edge is then bracketed outwards
    from the peak and solved by brentq to 1e-13·center: the connected unstable band of the peak.
    """
    (m, n), k = _check_tongue_request(system, modes, order, kind)
    amplitude = check_real("floquet.amplitude", amplitude, low=0.0, unit="m" if kind == "displacement" else "m/s^2")
    window = check_real("floquet.window", window, low=1e-9, high=0.9)
    static = system.static_frequencies(mean)
    if np.isnan(static[0]):
        raise ParameterError("axial.mean", mean, "is at or beyond the buckling load")
    center = (static[m - 1] + static[n - 1]) / k

    def indicator(eps: float) -> float:
        return stability_indicator(system, mean, _acceleration_amplitude(amplitude, eps, kind), eps, substeps)

    others = [(static[i] + static[j]) / kk for kk in range(1, k + 1) for i in range(system.num_modes)
              for j in range(i, system.num_modes) if (i, j, kk) != (m - 1, n - 1, k)]
    half = min([window * center] + [0.5 * abs(c - center) for c in others if c != center])
    grid = center + half * np.linspace(-1.0, 1.0, 33)
    values = np.array([indicator(e) for e in grid])
    i = int(np.argmax(values))
    peak, peak_value = grid[i], values[i]
    if peak_value <= 0.0:
        res = minimize_scalar(lambda e: -indicator(e), bounds=(grid[max(i - 1, 0)], grid[min(i + 1, 32)]),
                              method="bounded", options={"xatol": 1e-12 * center})
        peak, peak_value = float(res.x), -float(res.fun)
        if peak_value <= 0.0:
            return None
    tol = 1e-13 * center
    spacing = grid[1] - grid[0]
    lower = _edge(indicator, peak, -spacing, center, tol)
    upper = _edge(indicator, peak, spacing, center, tol)
    exponent = characteristic_exponent(system, mean, _acceleration_amplitude(amplitude, peak, kind), peak,
                                       substeps=substeps)
    return Tongue(modes=(m, n), order=k, center=float(center), lower=float(lower), upper=float(upper),
                  peak_frequency=float(peak), peak_exponent=exponent)


@dataclass(frozen=True)
class FloquetMargin:
    """Where ε stands against the tongues: signed distance to the nearest edge [rad/s], > 0 stable."""

    frequency: float
    margin: float
    exponent: float               # μ at ε [1/s]
    nearest: Tongue | None        # the tongue whose edge is nearest (None: no open tongue)
    tongues: tuple[Tongue, ...]   # every open tongue examined


def floquet_margin(system: HillSystem, mean: float, amplitude: float, frequency: float,
                   kind: str = "displacement", max_order: int = 2, num_modes: int | None = None,
                   substeps: int | None = None) -> FloquetMargin:
    """Margin of ε against every open tongue (m ≤ n ≤ num_modes, k ≤ max_order).

    margin = −min(ε − lower, upper − ε) inside a tongue, else the distance to the nearest edge;
    +inf when no tongue is open. ``exponent`` is μ at ε itself.
    """
    eps = check_real("floquet.frequency", frequency, low=0.0, low_inclusive=False, unit="rad/s")
    top = check_int("floquet.num_modes", num_modes or system.num_modes, low=1, high=system.num_modes)
    found = []
    for k in range(1, check_int("floquet.max_order", max_order, low=1, high=8) + 1):
        for m in range(1, top + 1):
            for n in range(m, top + 1):
                t = tongue(system, mean, amplitude, (m, n), k, kind, substeps=substeps)
                if t is not None and all((t.lower, t.upper) != (u.lower, u.upper) for u in found):
                    found.append(t)  # a band reached from two centers is listed once
    best, best_margin = None, math.inf
    for t in found:
        inside = t.lower <= eps <= t.upper
        margin = -min(eps - t.lower, t.upper - eps) if inside else min(abs(eps - t.lower), abs(eps - t.upper))
        if margin < best_margin:
            best, best_margin = t, margin
    mu = characteristic_exponent(system, mean, _acceleration_amplitude(amplitude, eps, kind), eps,
                                 substeps=substeps)
    return FloquetMargin(frequency=eps, margin=best_margin, exponent=mu, nearest=best, tongues=tuple(found))


def ince_strutt(system: HillSystem, mean: float, frequencies, amplitudes, kind: str = "displacement",
                substeps: int | None = None) -> np.ndarray:
    """μ [1/s] on the grid: shape (len(amplitudes), len(frequencies)) (the Ince–Strutt chart)."""
    check_choice("floquet.amplitude_kind", kind, AMPLITUDE_KINDS)
    eps = np.asarray(frequencies, dtype=float)
    amp = np.asarray(amplitudes, dtype=float)
    out = np.empty((amp.size, eps.size))
    for i, a in enumerate(amp):
        for j, e in enumerate(eps):
            out[i, j] = characteristic_exponent(system, mean, _acceleration_amplitude(a, e, kind), e,
                                                substeps=substeps)
    return out
