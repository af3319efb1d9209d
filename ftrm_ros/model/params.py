"""Validated physical parameters of the FTRM (docs/model.md "The system"). SI units throughout."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ParameterError, check_choice, check_int, check_real

#: The modal forcing conventions (docs/model.md "What is wrong in the paper", item 1).
FORCING_CONVENTIONS = ("corrected", "paper")
#: Largest number of modes the core computes (the stable shapes hold well past this).
MAX_MODES = 40
#: The one table of physical bounds (unit, low, high): ``BeamParams`` and ``Damping`` check against
#: it, and the node's parameter table (``ftrm_ros.sim.parameters``) declares the same ranges.
LIMITS: dict[str, tuple[str, float, float]] = {
    "beam.length": ("m", 0.01, 10.0),
    "beam.width": ("m", 1e-4, 1.0),
    "beam.thickness": ("m", 1e-5, 0.1),
    "beam.youngs_modulus": ("Pa", 1e6, 1e12),
    "beam.density": ("kg/m^3", 10.0, 1e5),
    "beam.tip_mass": ("kg", 0.0, 100.0),
    "beam.tip_rotary_inertia": ("kg m^2", 0.0, 1e3),
    "beam.damping_ratio": ("", 0.0, 2.0),
    "damping.rayleigh_mass": ("1/s", 0.0, 1e4),
    "damping.rayleigh_stiffness": ("s", 0.0, 1.0),
}


def check_limit(name: str, value, label: str | None = None) -> float:
    """``value`` as a float within ``LIMITS[name]``; ParameterError naming ``label`` (or ``name``)."""
    unit, low, high = LIMITS[name]
    return check_real(label or name, value, low=low, high=high, unit=unit)


@dataclass(frozen=True)
class BeamParams:
    """A uniform Euler–Bernoulli cantilever with an optional end-effector at x = L.

    Defaults are the paper's (Section 3): L = 575 mm, b = 28 mm, h = 1 mm, E = 197 GPa,
    ρ = 7850 kg/m³. The tip mass M_t and its rotary inertia J_t (about the neutral axis, at x = L)
    are absent from the paper's equations; docs/model.md gives the frequency equation with them.
    """

    length: float = 0.575
    width: float = 0.028
    thickness: float = 0.001
    youngs_modulus: float = 197e9
    density: float = 7850.0
    tip_mass: float = 0.0
    tip_rotary_inertia: float = 0.0

    def __post_init__(self):
        set_ = object.__setattr__
        for name in ("length", "width", "thickness", "youngs_modulus", "density", "tip_mass", "tip_rotary_inertia"):
            set_(self, name, check_limit(f"beam.{name}", getattr(self, name)))

    @property
    def area(self) -> float:
        """Cross-section A = b h [m²]."""
        return self.width * self.thickness

    @property
    def second_moment(self) -> float:
        """Second moment of area I = b h³ / 12 [m⁴]."""
        return self.width * self.thickness**3 / 12.0

    @property
    def mass_per_length(self) -> float:
        """ρA [kg/m]."""
        return self.density * self.area

    @property
    def flexural_rigidity(self) -> float:
        """EI [N m²]."""
        return self.youngs_modulus * self.second_moment

    @property
    def beam_mass(self) -> float:
        """ρAL [kg]."""
        return self.mass_per_length * self.length

    @property
    def mass_ratio(self) -> float:
        """μ = M_t / (ρAL), the tip-mass ratio of the frequency equation."""
        return self.tip_mass / self.beam_mass

    @property
    def inertia_ratio(self) -> float:
        """j = J_t / (ρAL³), the tip rotary-inertia ratio of the frequency equation."""
        return self.tip_rotary_inertia / (self.beam_mass * self.length**2)


@dataclass(frozen=True)
class Damping:
    """Modal damping: ζ_n = ratio_n + α/(2ω_n) + β ω_n/2.

    ``ratio`` is one value for all modes or one per mode; ``rayleigh_mass`` α [1/s] and
    ``rayleigh_stiffness`` β [s] are the Rayleigh coefficients of C = αM + βK. The paper has
    no damping at all (all zero, the default). ζ_n ≥ 1 (over-damped modes) is allowed.
    """

    ratio: float | tuple[float, ...] = 0.0
    rayleigh_mass: float = 0.0
    rayleigh_stiffness: float = 0.0

    def __post_init__(self):
        if np.ndim(self.ratio) == 0:
            ratio = check_limit("beam.damping_ratio", self.ratio)
        else:
            ratio = tuple(check_limit("beam.damping_ratio", r, f"beam.damping_ratio[{i}]")
                          for i, r in enumerate(self.ratio))
            if not ratio:
                raise ParameterError("beam.damping_ratio", self.ratio, "must be one value or one per mode")
        object.__setattr__(self, "ratio", ratio)
        object.__setattr__(self, "rayleigh_mass", check_limit("damping.rayleigh_mass", self.rayleigh_mass))
        object.__setattr__(self, "rayleigh_stiffness", check_limit("damping.rayleigh_stiffness",
                                                                   self.rayleigh_stiffness))

    def ratios(self, omega: np.ndarray) -> np.ndarray:
        """ζ_n for natural frequencies ``omega`` [rad/s]."""
        omega = np.asarray(omega, dtype=float)
        if np.ndim(self.ratio) == 0:
            base = np.full(omega.shape, float(self.ratio))
        else:
            if len(self.ratio) != omega.size:
                raise ParameterError("beam.damping_ratio", self.ratio,
                                     f"must have one value per mode ({omega.size})")
            base = np.asarray(self.ratio, dtype=float)
        return base + self.rayleigh_mass / (2.0 * omega) + self.rayleigh_stiffness * omega / 2.0


@dataclass(frozen=True)
class ModelParams:
    """Which model: how many modes, which forcing convention, what damping."""

    num_modes: int = 5
    forcing: str = "corrected"
    damping: Damping = field(default_factory=Damping)

    def __post_init__(self):
        object.__setattr__(self, "num_modes", check_int("model.num_modes", self.num_modes, low=1, high=MAX_MODES))
        check_choice("model.forcing", self.forcing, FORCING_CONVENTIONS)
        if not isinstance(self.damping, Damping):
            raise ParameterError("model.damping", self.damping, "must be a Damping")
        if np.ndim(self.damping.ratio) == 1 and len(self.damping.ratio) != self.num_modes:
            raise ParameterError("beam.damping_ratio", self.damping.ratio,
                                 f"must have one value per mode ({self.num_modes})")
