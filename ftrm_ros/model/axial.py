"""Axial load on the cantilever: geometric stiffness, loaded frequencies, buckling (docs/axial.md).

When the carriage accelerates along the arm's own axis, or gravity acts along it, every element
of the arm carries an axial body force. With x from the clamp (x = 0) to the tip (x = L) and the
*axial acceleration* a_ax defined as the body acceleration along +x (from the clamp towards the
tip) felt in the carriage frame,

    a_ax(t) = g·e_x − ü_c(t)        (ü_c: the carriage's acceleration along +x),

the axial force is N(x,t) = (ρA(L − x) + M_t)·a_ax(t): tension for a_ax > 0 (a beam hanging
from the carriage, g pointing from the clamp to the tip), compression for a_ax < 0 (standing up,
or the carriage pushing the arm tip-first). Its potential ½∫N w_x² dx adds, per bending plane,
the geometric stiffness to the modal equations (docs/axial.md Eq. A2)

    M q̈ + C q̇ + (K + a_ax(t) G) q = f(t),     G_mn = ∫_0^L (ρA(L − x) + M_t) φ_m′ φ_n′ dx,

with M = diag(M_n), K = diag(M_n ω_n²) of the clamped-free (tip-mass) modes of modes.py. The
issue's "K − a G" is the same equation with a the *compressive* acceleration (a = −a_ax). In the
tip contributions η_n = φ_n(L) q_n of the simulator, η̈ + 2ζωη̇ + (Ω² + a_ax Ĝ) η = −p s̈ with
Ĝ = D M⁻¹ G D⁻¹, D = diag(φ_n(L)) [1/m].

Both bending planes use the same code: ``plane_beam(beam, "width")`` swaps b and h, so that
EI = E h b³/12 (the stiff plane), while ``"thickness"`` is the beam as given (EI = E b h³/12).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh

from .errors import ParameterError, check_choice, check_real
from .modes import ModalModel, _gauss_legendre, build_modal_model
from .params import BeamParams, ModelParams

#: The two bending planes of the strip: "thickness" bends about the width (EI = E b h³/12, the
#: plane of docs/model.md), "width" bends about the thickness (EI = E h b³/12).
PLANES = ("thickness", "width")
#: Self-weight buckling of a uniform cantilever, (ρA a L³/EI)_cr (Greenhill 1881; the first zero
#: of J_{−1/3}(2/3 √(ρA a L³/EI))): for documentation and tests, not used by the code.
GREENHILL_BUCKLING = 7.837347


def plane_beam(beam: BeamParams, plane: str = "thickness") -> BeamParams:
    """The beam as seen by one bending plane: unchanged for "thickness", b and h swapped for "width"."""
    check_choice("axial.plane", plane, PLANES)
    if plane == "thickness":
        return beam
    return BeamParams(length=beam.length, width=beam.thickness, thickness=beam.width,
                      youngs_modulus=beam.youngs_modulus, density=beam.density, tip_mass=beam.tip_mass,
                      tip_rotary_inertia=beam.tip_rotary_inertia)


def _quadrature(length: float) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of modes.py's composite Gauss–Legendre rule on [0, L] (600 nodes)."""
    nodes, weights = _gauss_legendre()
    return 0.5 * length * (nodes + 1.0), 0.5 * length * weights


def modal_masses(modal: ModalModel) -> np.ndarray:
    """M_n = ∫ρAφ_n² dx + M_t φ_n(L)² + J_t φ_n′(L)² [kg] for modes.py's shapes."""
    beam = modal.beam
    x, w = _quadrature(beam.length)
    tip = np.array([beam.length])
    return (beam.mass_per_length * (modal.shape(x) ** 2 @ w) + beam.tip_mass * modal.shape(tip)[:, 0] ** 2
            + beam.tip_rotary_inertia * modal.shape(tip, 1)[:, 0] ** 2)


def geometric_stiffness(modal: ModalModel) -> np.ndarray:
    """G_mn = ∫_0^L (ρA(L − x) + M_t) φ_m′ φ_n′ dx [kg], symmetric positive definite (Eq. A2).

    The integrand is smooth (exponentials, sines and a linear weight), so the 600-node composite
    Gauss–Legendre rule of modes.py integrates it to rounding for all 40 modes.
    """
    beam = modal.beam
    x, w = _quadrature(beam.length)
    weight = (beam.mass_per_length * (beam.length - x) + beam.tip_mass) * w
    slope = modal.shape(x, 1)
    g = (slope * weight) @ slope.T
    return 0.5 * (g + g.T)


@dataclass(frozen=True)
class LoadedModes:
    """Small transverse vibration of one plane about a constant axial load a_ax: the modes of
    (K + a_ax G) v = Ω² M v, with what the stability margins of the plane take from a modal model
    (``ftrm_ros.model.stability.margins``). ``tip_participation`` is, per loaded mode, its share of
    the tip deflection times its share of the base excitation, (φ(L)ᵀ v_n)(v_nᵀ M Γ) [m], so that
    the stationary tip amplitude of mode n is |p_n| γ ε² / √((Ω_n² − ε²)² + (2ζ_n Ω_n ε)²) as for
    the unloaded modes; ``zeta`` is the modal damping's diagonal in the loaded modes over 2Ω_n (the
    off-diagonal coupling it leaves out is second order in the damping; docs/axial.md)."""

    axial_acceleration: float  # a_ax [m/s²] (> 0 tension)
    omega: np.ndarray          # Ω_n [rad/s], ascending
    zeta: np.ndarray           # ζ_n of the loaded modes
    tip_participation: np.ndarray  # p_n of the loaded modes [m]

    @property
    def num_modes(self) -> int:
        return self.omega.size


@dataclass(frozen=True)
class AxialModel:
    """The modal model of one bending plane together with its geometric stiffness.

    ``mass``, ``stiffness`` and ``geometric`` are M, K, G in the modal coordinates q of modes.py;
    ``geometric_tip`` is Ĝ = D M⁻¹ G D⁻¹ in the simulator's tip contributions η (docs/axial.md).
    """

    modal: ModalModel
    plane: str
    mass: np.ndarray        # diag M_n [kg], shape (n,)
    stiffness: np.ndarray   # diag K_n = M_n ω_n² [N/m], shape (n,)
    geometric: np.ndarray   # G [kg], (n, n)
    geometric_tip: np.ndarray  # Ĝ [1/m], (n, n)

    @property
    def num_modes(self) -> int:
        return self.mass.size

    def frequency_squared(self, axial_acceleration: float) -> np.ndarray:
        """Ω_n² of (K + a_ax G) v = Ω² M v, ascending [rad²/s²]; negative past buckling."""
        a = check_real("axial.acceleration", axial_acceleration, low=-1e6, high=1e6, unit="m/s^2")
        k = np.diag(self.stiffness) + a * self.geometric
        return eigh(k, np.diag(self.mass), eigvals_only=True)

    def frequencies(self, axial_acceleration: float) -> np.ndarray:
        """Static natural frequencies Ω_n [rad/s] under a constant a_ax (> 0 tension stiffens).

        Raises ParameterError when a_ax is at or beyond the buckling load (−a_ax ≥ a_cr).
        """
        squared = self.frequency_squared(axial_acceleration)
        if squared[0] <= 0.0:
            raise ParameterError("axial.acceleration", axial_acceleration,
                                 f"must be > {-self.buckling_acceleration():.6g} m/s^2 (the buckling load)")
        return np.sqrt(squared)

    def loaded_modes(self, axial_acceleration: float) -> LoadedModes:
        """The modes of the plane under a constant a_ax (:class:`LoadedModes`); equal to the
        unloaded ones to rounding at a_ax = 0. Raises ParameterError at or past buckling."""
        a = check_real("axial.acceleration", axial_acceleration, low=-1e6, high=1e6, unit="m/s^2")
        squared, v = eigh(np.diag(self.stiffness) + a * self.geometric, np.diag(self.mass))  # vᵀ M v = I
        if squared[0] <= 0.0:
            raise ParameterError("axial.acceleration", axial_acceleration,
                                 f"must be > {-self.buckling_acceleration():.6g} m/s^2 (the buckling load)")
        modal = self.modal
        tip = modal.shape(np.array([modal.beam.length]))[:, 0]        # φ_n(L): η_n = φ_n(L) q_n
        excitation = self.mass * modal.tip_participation / tip          # M Γ (p_n = Γ_n φ_n(L))
        omega = np.sqrt(squared)
        damping = (v * (2.0 * modal.zeta * modal.omega * self.mass)[:, None]).T @ v  # vᵀ C v
        return LoadedModes(axial_acceleration=a, omega=omega, zeta=np.diag(damping) / (2.0 * omega),
                           tip_participation=(tip @ v) * (v.T @ excitation))

    def buckling_acceleration(self) -> float:
        """a_cr > 0 [m/s²]: the smallest compression (a_ax = −a_cr) with det(K − a_cr G) = 0.

        From the generalized eigenproblem G v = ν K v: a_cr = 1/ν_max. The assumed modes make this
        a Rayleigh–Ritz bound: it converges from above as modes are added (docs/axial.md).
        """
        nu = eigh(self.geometric, np.diag(self.stiffness), eigvals_only=True)
        return float(1.0 / nu[-1])

    def buckling_parameter(self) -> float:
        """The dimensionless buckling load ρA a_cr L³/EI (7.837 without tip mass, Greenhill)."""
        beam = self.modal.beam
        return self.buckling_acceleration() * beam.mass_per_length * beam.length**3 / beam.flexural_rigidity


def build_axial_model(beam: BeamParams | None = None, model: ModelParams | None = None,
                      plane: str = "thickness") -> AxialModel:
    """Modal model, M, K, G and Ĝ of ``beam`` in ``plane`` (corrected forcing only)."""
    model = ModelParams() if model is None else model
    if model.forcing != "corrected":
        raise ParameterError("model.forcing", model.forcing, "the axial model needs 'corrected'")
    modal = build_modal_model(plane_beam(BeamParams() if beam is None else beam, plane), model)
    mass = modal_masses(modal)
    g = geometric_stiffness(modal)
    tip = modal.shape(np.array([modal.beam.length]))[:, 0]
    g_tip = (tip[:, None] / mass[:, None]) * g / tip[None, :]
    return AxialModel(modal=modal, plane=plane, mass=mass, stiffness=mass * modal.omega**2, geometric=g,
                      geometric_tip=g_tip)
