"""Per-mode stability margins of the disturbance (docs/model.md "What is wrong in the paper", item 4).

Two criteria, both per mode n and per disturbance harmonic (γ, ε):

``amplitude`` (default, physically sound): the stationary disturbance-induced tip amplitude
    W_n = |p_n| γ ε² / √((ω_n² − ε²)² + (2ζ_n ω_n ε)²)
exceeds an allowable amplitude W* inside a resonance band [ε_lo, ε_hi] around ω_n. docs/model.md
gives its small-detuning half-width σ*_n ≈ √((|p_n| ω_n γ / (2W*))² − (ζ_n ω_n)²) (no band where
that is imaginary) and margin_n = |ε − ω_n| − σ*_n. That approximation needs σ*_n ≪ ω_n; at the
paper's own numbers (γ = W* = 1 mm) σ*_1 = 12 rad/s against ω_1 = 15.4 rad/s, and it would put
ε = 5 rad/s, whose stationary amplitude is 0.19 mm, inside the band. So the edges are solved
exactly instead: W_n(ε) = W* is a quadratic in E = ε²,
    (W*² − p²γ²) E² + W*² ω² (4ζ² − 2) E + W*² ω⁴ = 0,
whose roots bound the band (above |p_n|γ ≥ W* the band has no upper edge: high-frequency shaking
moves mode n by |p_n|γ). The margin is the signed distance to the nearest edge [rad/s]: positive
outside, negative inside, and |ε − ω_n| where there is no band. For a narrow band it equals
docs/model.md's |ε − ω_n| − σ*_n to first order; ``half_width`` reports (ε_hi − ε_lo)/2.

``paper_eq30`` (the paper's Eq. 30 as printed, in SI with ω_n the natural frequency):
    σ_n = ±¼ (m_n/ρA) |ω_n| γ,  m_n/ρA = ∫φ_n^paper dx = 2/β_n [m],
so the "boundary" is ¼ (2/β_n) ω_n γ and the margin |ε − ω_n| minus it. It is not in rad/s and is
no stability boundary (the system is linear and directly forced); it is kept to reproduce Fig. 5.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .closed_form import stationary_amplitude
from .errors import check_choice, check_real
from .modes import ModalModel

CRITERIA = ("amplitude", "paper_eq30")
#: |w(L)| above this fraction of L is past what linear beam theory can be trusted for.
LARGE_DEFLECTION_FRACTION = 0.03
#: A mode is reported WARN when its predicted amplitude exceeds this fraction of W*.
WARN_FRACTION = 0.5


@dataclass(frozen=True)
class ModeMargins:
    """Per-mode figures for the worst harmonic of each mode (arrays of length num_modes)."""

    criterion: str
    omega: np.ndarray          # ω_n [rad/s]
    detuning: np.ndarray       # σ_n = ε − ω_n of the worst harmonic [rad/s]
    half_width: np.ndarray     # σ*_n (amplitude) or the Eq. 30 value (paper_eq30)
    margin: np.ndarray         # signed distance to the nearest band edge [rad/s]; < 0 inside
    amplification: np.ndarray  # ε²/√((ω² − ε²)² + (2ζωε)²), the base-to-tip amplification / |p|
    predicted_amplitude: np.ndarray  # W_n [m]
    worst_harmonic: np.ndarray  # index of the harmonic that gives each mode's margin
    per_harmonic_margin: np.ndarray  # (num_harmonics, num_modes): every harmonic's margin
    per_harmonic_amplitude: np.ndarray  # (num_harmonics, num_modes): every harmonic's W_n [m]

    def status(self, tolerance: float) -> list[str]:
        """OK, WARN (W_n > half the allowable amplitude) or ERROR (inside the band) per mode."""
        out = []
        for margin, amp in zip(self.margin, self.predicted_amplitude):
            if margin < 0:
                out.append("ERROR")
            elif amp > WARN_FRACTION * tolerance:
                out.append("WARN")
            else:
                out.append("OK")
        return out


def band_half_width(model: ModalModel, amplitude: float, tolerance: float) -> np.ndarray:
    """docs/model.md's small-detuning σ*_n of the ``amplitude`` criterion [rad/s] (narrow bands only)."""
    p = np.abs(model.tip_participation)
    raw = (p * model.omega * amplitude / (2.0 * tolerance)) ** 2 - (model.zeta * model.omega) ** 2
    return np.sqrt(np.maximum(raw, 0.0))


def band_edges(model: ModalModel, amplitude: float, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact (ε_lo, ε_hi) per mode where W_n = W* [rad/s]; NaN where there is no band, ε_hi = inf
    where the band has no upper edge."""
    p = np.abs(model.tip_participation)
    w2 = tolerance**2
    om2 = model.omega**2
    a = w2 - (p * amplitude) ** 2
    b = w2 * om2 * (4.0 * model.zeta**2 - 2.0)
    c = w2 * om2**2
    lo = np.full(p.shape, np.nan)
    hi = np.full(p.shape, np.nan)
    disc = b * b - 4.0 * a * c
    for i in range(p.size):
        if a[i] > 0:
            if disc[i] <= 0 or b[i] >= 0:
                continue  # the quadratic never goes negative for E > 0: no band
            q = -0.5 * (b[i] - np.sqrt(disc[i]))  # stable roots q/a and c/q
            e1, e2 = sorted((c[i] / q, q / a[i]))
            lo[i], hi[i] = np.sqrt(e1), np.sqrt(e2)
        elif a[i] == 0:
            if b[i] < 0:
                lo[i], hi[i] = np.sqrt(-c[i] / b[i]), np.inf
        else:  # one positive root: the band runs from it to infinity
            root = (-b[i] - np.sqrt(disc[i])) / (2.0 * a[i])
            lo[i], hi[i] = np.sqrt(root), np.inf
    return lo, hi


def paper_eq30_half_width(model: ModalModel, amplitude: float) -> np.ndarray:
    """¼ (m_n/ρA) |ω_n| γ with m_n/ρA = 2/β_n (Eq. 30 as printed, SI)."""
    beta = model.wavenumber_L / model.beam.length
    return 0.25 * (2.0 / beta) * np.abs(model.omega) * amplitude


def margins(model: ModalModel, harmonics, criterion: str = "amplitude", tolerance: float = 1e-3) -> ModeMargins:
    """Margins of every mode against every harmonic; each mode keeps its worst (smallest) margin.

    ``model`` is a ``ModalModel``, or for the ``amplitude`` criterion anything with its ``omega``,
    ``zeta``, ``tip_participation`` and ``num_modes`` (``ftrm_ros.model.axial.LoadedModes``: the
    modes of a plane under a constant axial load).

    ``harmonics`` is a sequence of (γ, ε, φ). With no active harmonic (γ = 0 or ε = 0 everywhere)
    the margin is |ε − ω_n| with zero half-width and zero predicted amplitude.
    """
    check_choice("stability.criterion", criterion, CRITERIA)
    tolerance = check_real("stability.tolerance", tolerance, low=1e-9, high=10.0, low_inclusive=True, unit="m")
    harmonics = list(harmonics) or [(0.0, 0.0, 0.0)]
    p = model.tip_participation
    rows = []
    for amplitude, frequency, _phase in harmonics:
        detuning = frequency - model.omega
        if criterion == "amplitude":
            if amplitude > 0 and frequency > 0:
                lo, hi = band_edges(model, amplitude, tolerance)
            else:
                lo = hi = np.full(model.omega.shape, np.nan)
            banded = ~np.isnan(lo)
            half = np.where(banded, 0.5 * (hi - lo), 0.0)
            inside = banded & (frequency >= lo) & (frequency <= hi)
            outside_distance = np.where(frequency < lo, lo - frequency, frequency - hi)
            margin = np.where(~banded, np.abs(detuning),
                              np.where(inside, -np.minimum(frequency - lo, hi - frequency), outside_distance))
        else:
            half = paper_eq30_half_width(model, amplitude)
            margin = np.abs(detuning) - half
        amplification = stationary_amplitude(model.omega, model.zeta, 1.0, 1.0, frequency)
        predicted = stationary_amplitude(model.omega, model.zeta, p, amplitude, frequency)
        rows.append((detuning, half, margin, amplification, predicted))
    stacked = [np.array([r[k] for r in rows]) for k in range(5)]  # (J, n) each
    worst = np.argmin(stacked[2], axis=0)
    pick = lambda a: a[worst, np.arange(model.num_modes)]  # noqa: E731
    # Infinite amplification (undamped, exactly at resonance) is reported as the largest float.
    amplification = np.nan_to_num(pick(stacked[3]), posinf=np.finfo(float).max)
    predicted = np.nan_to_num(pick(stacked[4]), posinf=np.finfo(float).max)
    return ModeMargins(criterion=criterion, omega=model.omega.copy(), detuning=pick(stacked[0]),
                       half_width=np.nan_to_num(pick(stacked[1]), posinf=np.finfo(float).max),
                       margin=pick(stacked[2]), amplification=amplification,
                       predicted_amplitude=predicted, worst_harmonic=worst,
                       per_harmonic_margin=stacked[2],
                       per_harmonic_amplitude=np.nan_to_num(stacked[4], posinf=np.finfo(float).max))


def is_large_deflection(tip_deflection: float, length: float) -> bool:
    """True when |w(L)| exceeds LARGE_DEFLECTION_FRACTION of L (docs/model.md item 6)."""
    return abs(tip_deflection) > LARGE_DEFLECTION_FRACTION * length
