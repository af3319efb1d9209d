"""Clamped-free modes of the FTRM arm, with an optional tip mass, evaluated stably.

docs/model.md "Correct equations". With w(x,t) = Σ φ_n(x) q_n(t) every mode obeys

    q̈_n + 2ζ_n ω_n q̇_n + ω_n² q_n = −Γ_n s̈(t),     Γ_n = L_n / M_n,

with modal mass M_n = ∫ρAφ_n² dx + M_t φ_n(L)² + J_t φ_n'(L)², participation
L_n = ∫ρAφ_n dx + M_t φ_n(L), ω_n = β_n² √(EI/ρA). The core works in the tip contributions
η_n = φ_n(L) q_n (so w(L) = Σ η_n), which obey the same equation with the normalisation-free tip
participation p_n = Γ_n φ_n(L); Σ p_n → 1.

The paper's convention (``forcing="paper"``, Eqs. 4, 16, 19 as printed) keeps the printed shapes
φ_n^paper = sin βx − sinh βx − (sin βL + sinh βL)/(cos βL + cosh βL) (cos βx − cosh βx) in SI units
and the forcing factor m_n/ρA = ∫φ_n^paper dx without dividing by ∫φ_n^paper² dx, so its tip
participation is p_n^paper = φ_n^paper(L) ∫φ_n^paper dx = p_n · ∫φ_n^paper² dx [m].

Stable evaluation: the textbook shape cosh βx − cos βx − σ(sinh βx − sin βx) cancels two numbers of
size e^{βL}/2 and has no digits left past n ≈ 10. Here cosh − σ sinh is written as
½(1−σ)e^{βx} + ½(1+σ)e^{−βx} with (1−σ)e^{βx} formed from O(1) quantities and e^{β(x−L)}.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.polynomial.legendre import leggauss

from .errors import ParameterError
from .params import BeamParams, ModelParams

#: Composite Gauss–Legendre for the modal integrals: 50 panels of 12 points, i.e. ≥ 12 points per
#: half wave of mode 40 (machine precision for every mode the core builds).
_QUAD_PANELS, _QUAD_ORDER = 50, 12


@lru_cache(maxsize=1)
def _gauss_legendre() -> tuple[np.ndarray, np.ndarray]:
    """Composite nodes and weights on [−1, 1], computed once.

    A single 400-point ``leggauss`` solves a 400×400 eigenproblem, which took 1.6–2.7 s with
    multi-threaded OpenBLAS on two cores: most of the node's start-up. Panels of a 12-point rule
    cost nothing and integrate the shapes just as exactly.
    """
    nodes, weights = leggauss(_QUAD_ORDER)
    edges = np.linspace(-1.0, 1.0, _QUAD_PANELS + 1)
    half = 0.5 * (edges[1:] - edges[:-1])
    mid = 0.5 * (edges[1:] + edges[:-1])
    return (mid[:, None] + half[:, None] * nodes[None, :]).ravel(), (half[:, None] * weights[None, :]).ravel()


def frequency_function(lam: np.ndarray | float, mass_ratio: float = 0.0, inertia_ratio: float = 0.0):
    """e^{−λ}/2 · det of the tip boundary conditions, zero at the wavenumbers λ = βL.

    The determinant is 2[(1 + cos λ cosh λ) + μλ(cos λ sinh λ − sin λ cosh λ)
    − jλ³(sin λ cosh λ + cos λ sinh λ) + μjλ⁴(1 − cos λ cosh λ)] (docs/model.md's tip-mass equation,
    plus the rotary inertia terms); scaled by e^{−λ}/2 it is O(1) for all λ and so root-finds
    cleanly for high modes.
    """
    lam = np.asarray(lam, dtype=float)
    em = np.exp(-lam)
    c, s = np.cos(lam), np.sin(lam)
    ch_e = 0.5 * (1.0 + em * em)  # cosh λ · e^{−λ}
    sh_e = 0.5 * (1.0 - em * em)  # sinh λ · e^{−λ}
    mu, j = mass_ratio, inertia_ratio
    return (em + c * ch_e) + mu * lam * (c * sh_e - s * ch_e) \
        - j * lam**3 * (s * ch_e + c * sh_e) + mu * j * lam**4 * (em - c * ch_e)


def wavenumbers(num_modes: int, mass_ratio: float = 0.0, inertia_ratio: float = 0.0) -> np.ndarray:
    """The first ``num_modes`` roots λ_n = β_n L of the clamped-free frequency equation.

    Without tip mass: 1.875104, 4.694091, 7.854757, 10.995541, 14.137168, … A fine scan
    brackets every sign change; all brackets are then bisected together (vectorised) down to
    adjacent floating-point numbers, so each root is exact to rounding (no scipy.optimize import,
    which would add a second to the node's start-up).
    """
    upper = (num_modes + 2) * np.pi
    grid = np.linspace(1e-6, upper, int(400 * (num_modes + 2)))
    values = frequency_function(grid, mass_ratio, inertia_ratio)
    brackets = np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0][:num_modes]
    if brackets.size < num_modes:  # pragma: no cover - the scan reaches past the n-th root
        raise RuntimeError(f"found {brackets.size} of {num_modes} wavenumbers")
    lo, hi = grid[brackets].copy(), grid[brackets + 1].copy()
    f_lo = values[brackets]
    for _ in range(80):  # halves an interval of < 0.01 to below one ulp
        mid = 0.5 * (lo + hi)
        f_mid = frequency_function(mid, mass_ratio, inertia_ratio)
        same = np.sign(f_mid) == np.sign(f_lo)
        lo = np.where(same, mid, lo)
        f_lo = np.where(same, f_mid, f_lo)
        hi = np.where(same, hi, mid)
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class _ShapeCoefficients:
    beta: np.ndarray        # β_n [1/m]
    sigma: np.ndarray       # σ_n
    one_minus_sigma_scaled: np.ndarray  # (1 − σ_n) e^{β_n L}, an O(1) number


def _shape_coefficients(lam: np.ndarray, length: float, mass_ratio: float) -> _ShapeCoefficients:
    """σ_n of φ = cosh βx − cos βx − σ(sinh βx − sin βx) from the shear condition at the tip.

    The shear row of the tip conditions, [(sinh−sin) + m̂(cosh−cos)] − σ[(cosh+cos) + m̂(sinh−sin)] = 0
    with m̂ = μλ, has a denominator > 0 for every λ > 0, so σ is always well defined (the moment row
    gives the same σ at a root).
    """
    em = np.exp(-lam)
    c, s = np.cos(lam), np.sin(lam)
    m_hat = mass_ratio * lam
    # (1 − σ) = N / D with N, D written without cancellation; D scaled by 2e^{−λ}.
    numerator = em + c + s + m_hat * (c - s - em)
    denominator_scaled = (1.0 + em * em) + 2.0 * c * em + m_hat * (1.0 - em * em - 2.0 * s * em)
    one_minus_sigma_scaled = 2.0 * numerator / denominator_scaled  # (1 − σ) e^{λ}
    sigma = 1.0 - one_minus_sigma_scaled * em
    return _ShapeCoefficients(beta=lam / length, sigma=sigma, one_minus_sigma_scaled=one_minus_sigma_scaled)


def _shape(coeff: _ShapeCoefficients, length: float, x: np.ndarray, derivative: int = 0) -> np.ndarray:
    """φ_n^{(derivative)}(x) for all modes, shape (num_modes, len(x)); max |φ| ≈ 2."""
    x = np.atleast_1d(np.asarray(x, dtype=float))
    beta = coeff.beta[:, None]
    bx = beta * x[None, :]
    grow = 0.5 * coeff.one_minus_sigma_scaled[:, None] * np.exp(beta * (x[None, :] - length))
    decay = 0.5 * (1.0 + coeff.sigma[:, None]) * np.exp(-bx)
    sig = coeff.sigma[:, None]
    if derivative == 0:
        return grow + decay - np.cos(bx) + sig * np.sin(bx)
    if derivative == 1:
        return beta * (grow - decay + np.sin(bx) + sig * np.cos(bx))
    if derivative == 2:
        return beta**2 * (grow + decay + np.cos(bx) - sig * np.sin(bx))
    raise ValueError("derivative must be 0, 1 or 2")


@dataclass(frozen=True)
class ModalModel:
    """The modal properties of one beam under one forcing convention.

    All arrays have one entry per mode. The state of the simulator is the tip contribution
    η_n = φ_n(L) q_n; ``shape_ratio(x)`` = φ_n(x)/φ_n(L) maps it back onto the beam.
    """

    beam: BeamParams
    forcing: str
    wavenumber_L: np.ndarray        # λ_n = β_n L (Eq. 4's "ω_i L")
    omega: np.ndarray               # ω_n [rad/s]
    zeta: np.ndarray                # ζ_n
    tip_participation: np.ndarray   # p_n (corrected) or p_n^paper [m] (paper), used as forcing
    participation_corrected: np.ndarray  # p_n = Γ_n φ_n(L), whatever the forcing
    shape_integral_paper: np.ndarray     # ∫φ_n^paper² dx [m], the paper's error factor
    mass_participation: np.ndarray  # L_n / φ_n(L) [kg]: base-reaction weight of η̈_n
    _coeff: _ShapeCoefficients

    @property
    def num_modes(self) -> int:
        return self.omega.size

    @property
    def frequency_hz(self) -> np.ndarray:
        return self.omega / (2.0 * np.pi)

    def shape(self, x: np.ndarray, derivative: int = 0) -> np.ndarray:
        """Stable shapes φ_n(x) (normalised so ∫φ² dx = L without tip mass), (num_modes, len(x))."""
        return _shape(self._coeff, self.beam.length, x, derivative)

    def shape_ratio(self, x: np.ndarray) -> np.ndarray:
        """φ_n(x)/φ_n(L): w(x) = Σ shape_ratio_n(x) η_n. Shape (num_modes, len(x))."""
        return self.shape(x) / self.shape(np.array([self.beam.length]))

    def static_tip_deflection(self, acceleration: float) -> float:
        """Σ −p_n a/ω_n² of this truncated model (→ −ρA a L⁴/(8EI) as modes grow, no tip mass)."""
        return float(np.sum(-self.tip_participation * acceleration / self.omega**2))


def exact_static_tip_deflection(beam: BeamParams, acceleration: float) -> float:
    """Closed form under constant stage acceleration a: −(ρA L⁴/8 + M_t L³/3) a / EI."""
    return -(beam.mass_per_length * beam.length**4 / 8.0 + beam.tip_mass * beam.length**3 / 3.0) \
        * acceleration / beam.flexural_rigidity


def build_modal_model(beam: BeamParams, model: ModelParams | None = None) -> ModalModel:
    """Wavenumbers, frequencies, participations and damping for ``beam`` under ``model``."""
    model = ModelParams() if model is None else model
    if model.forcing == "paper" and (beam.tip_mass > 0 or beam.tip_rotary_inertia > 0):
        raise ParameterError("model.forcing", model.forcing,
                             "'paper' is the printed model, which has no tip mass: "
                             "set beam.tip_mass = beam.tip_rotary_inertia = 0 or use 'corrected'")
    n = model.num_modes
    length, rho_a = beam.length, beam.mass_per_length
    lam = wavenumbers(n, beam.mass_ratio, beam.inertia_ratio)
    omega = (lam / length) ** 2 * np.sqrt(beam.flexural_rigidity / rho_a)
    coeff = _shape_coefficients(lam, length, beam.mass_ratio)

    nodes, weights = _gauss_legendre()
    x = 0.5 * length * (nodes + 1.0)
    w = 0.5 * length * weights
    phi = _shape(coeff, length, x)
    phi_tip = _shape(coeff, length, np.array([length]))[:, 0]
    dphi_tip = _shape(coeff, length, np.array([length]), 1)[:, 0]
    integral_phi = phi @ w
    integral_phi_sq = (phi**2) @ w
    modal_mass = rho_a * integral_phi_sq + beam.tip_mass * phi_tip**2 + beam.tip_rotary_inertia * dphi_tip**2
    participation_mass = rho_a * integral_phi + beam.tip_mass * phi_tip      # L_n [kg m]
    gamma = participation_mass / modal_mass                                   # Γ_n
    p_corrected = gamma * phi_tip

    # The printed shapes are φ_n / σ_n (Eq. 4: its ratio (sin+sinh)/(cos+cosh) is 1/σ_n).
    shape_integral_paper = integral_phi_sq / coeff.sigma**2
    if model.forcing == "paper":
        # p^paper = φ^paper(L) ∫φ^paper dx (Eq. 16 with m_n/ρA = ∫φ^paper dx = 2/β_n).
        tip_participation = (phi_tip / coeff.sigma) * (integral_phi / coeff.sigma)
    else:
        tip_participation = p_corrected
    return ModalModel(
        beam=beam,
        forcing=model.forcing,
        wavenumber_L=lam,
        omega=omega,
        zeta=model.damping.ratios(omega),
        tip_participation=tip_participation,
        participation_corrected=p_corrected,
        shape_integral_paper=shape_integral_paper,
        mass_participation=participation_mass / phi_tip,
        _coeff=coeff,
    )
