"""Whole-run simulation on the batch path, and the quantities users read off a run.

``simulate`` builds the modal model, the initial modal state and the exact stepper, and runs the
whole trajectory through ``ModalStepper.run``. ``Trajectory`` carries the stage motion and the
modal state and derives from them the tip deflection w(L,t), the tip absolute position s + w(L),
the tip velocity, the deflected shape, and the stage drive force.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ParameterError, check_choice, check_real
from .modes import ModalModel, build_modal_model
from .motion import StageMotion
from .params import BeamParams, ModelParams
from .stability import LARGE_DEFLECTION_FRACTION
from .stepper import ModalStepper

#: How the paper's tip-only initial values are spread over the beam (docs/model.md).
INITIAL_SHAPES = ("first_mode", "static_load", "tip_load")


@dataclass(frozen=True)
class InitialConditions:
    """Initial tip deflection w(L,0) [m] and tip velocity ẇ(L,0) [m/s], spread in ``shape``.

    ``first_mode`` (default): w(x,0) = w_L0 φ_1(x)/φ_1(L), so only mode 1 starts non-zero.
    ``static_load``: the static shape under a uniform load (η_n ∝ p_n/ω_n²), scaled to the tip value.
    ``tip_load``: the static shape under a tip point force (η_n ∝ φ_n(L)²/(M_n ω_n²)).
    The paper (Section 3) gives w(L,0) = −0.001 m, ẇ(L,0) = 0.001 m/s and no shape.
    """

    tip_deflection: float = -0.001
    tip_velocity: float = 0.001
    shape: str = "first_mode"

    def __post_init__(self):
        object.__setattr__(self, "tip_deflection", check_real(
            "initial.tip_deflection", self.tip_deflection, low=-10.0, high=10.0, unit="m"))
        object.__setattr__(self, "tip_velocity", check_real(
            "initial.tip_velocity", self.tip_velocity, low=-1e3, high=1e3, unit="m/s"))
        check_choice("initial.shape", self.shape, INITIAL_SHAPES)

    def modal_state(self, model: ModalModel) -> np.ndarray:
        """(η_n, η̇_n) at t = 0, shape (num_modes, 2); Σ η_n = w(L,0) exactly."""
        if self.shape == "first_mode":
            weights = np.zeros(model.num_modes)
            weights[0] = 1.0
        elif self.shape == "static_load":
            weights = model.participation_corrected / model.omega**2
        else:
            # Tip force F: q_n = F φ_n(L)/(M_n ω_n²), η_n = φ_n(L) q_n ∝ φ_n(L)²/(M_n ω_n²),
            # and φ_n(L)²/M_n = p_n φ_n(L)/L_n = p_n / mass_participation_n.
            weights = model.participation_corrected / model.mass_participation / model.omega**2
        weights = weights / weights.sum()
        return np.stack([weights * self.tip_deflection, weights * self.tip_velocity], axis=1)


@dataclass(frozen=True)
class Trajectory:
    """A simulated run on the grid ``t`` [s]."""

    model: ModalModel
    t: np.ndarray
    stage_position: np.ndarray      # s(t) [m]
    stage_velocity: np.ndarray      # ṡ(t) [m/s]
    stage_acceleration: np.ndarray  # s̈(t) [m/s²]
    mode_tip: np.ndarray            # η_n(t) = φ_n(L) q_n(t), (num_modes, N) [m]
    mode_tip_velocity: np.ndarray   # η̇_n(t), (num_modes, N) [m/s]

    @property
    def tip_deflection(self) -> np.ndarray:
        """w(L,t) = Σ η_n [m], relative to the slider."""
        return self.mode_tip.sum(axis=0)

    @property
    def tip_velocity(self) -> np.ndarray:
        """ẇ(L,t) [m/s], relative to the slider."""
        return self.mode_tip_velocity.sum(axis=0)

    @property
    def tip_position(self) -> np.ndarray:
        """Absolute tip position y(L,t) = s + w(L) (Eq. 2) [m]."""
        return self.stage_position + self.tip_deflection

    @property
    def large_deflection(self) -> bool:
        """True when |w(L)| ever exceeds 3 % of L: past linear beam theory (docs/model.md item 6)."""
        return bool(np.abs(self.tip_deflection).max() > LARGE_DEFLECTION_FRACTION * self.model.beam.length)

    def shape(self, x: np.ndarray) -> np.ndarray:
        """Deflected shape w(x_i, t_k) at the points x [m], shape (len(x), N)."""
        return self.model.shape_ratio(np.asarray(x, dtype=float)).T @ self.mode_tip

    def mode_tip_acceleration(self) -> np.ndarray:
        """η̈_n from the modal equation: −2ζωη̇ − ω²η − p s̈, (num_modes, N) [m/s²]."""
        m = self.model
        return (-2.0 * (m.zeta * m.omega)[:, None] * self.mode_tip_velocity
                - (m.omega**2)[:, None] * self.mode_tip
                - m.tip_participation[:, None] * self.stage_acceleration[None, :])

    def drive_force(self, stage_mass: float) -> np.ndarray:
        """Force the stage drive exerts: (m_s + ρAL + M_t) s̈ + Σ (L_n/φ_n(L)) η̈_n [N].

        This is the base reaction of the beam plus the slider's own inertia (Eq. 5's kinetic
        energy differentiated along s).
        """
        beam = self.model.beam
        rigid = (stage_mass + beam.beam_mass + beam.tip_mass) * self.stage_acceleration
        return rigid + self.model.mass_participation @ self.mode_tip_acceleration()


def time_grid(duration: float, dt: float) -> np.ndarray:
    """0, dt, 2dt, … up to and including ``duration`` (rounded to whole steps)."""
    duration = check_real("sim.duration", duration, low=0.0, high=1e7, unit="s")
    steps = int(round(duration / dt))
    return np.arange(steps + 1) * dt


def simulate(motion: StageMotion, duration: float, dt: float = 1e-3, beam: BeamParams | None = None,
             model: ModelParams | None = None, initial: InitialConditions | None = None,
             modal_model: ModalModel | None = None) -> Trajectory:
    """Simulate ``duration`` seconds on the batch path.

    Exact to rounding when s̈0 is linear between grid points (jumps and kinks on grid points are
    fine: put ``motion.breakpoints()`` on the dt grid), plus any harmonics.
    """
    if not isinstance(motion, StageMotion):
        raise ParameterError("motion", motion, "must be a StageMotion")
    if modal_model is None:
        modal_model = build_modal_model(BeamParams() if beam is None else beam, model)
    initial = InitialConditions() if initial is None else initial
    stepper = ModalStepper(modal_model.omega, modal_model.zeta, modal_model.tip_participation, dt,
                           motion.harmonics)
    t = time_grid(duration, stepper.dt)
    # s̈0 just after each grid point starts a step, just before it ends one (exact across jumps
    # of a trapezoidal move that fall on the grid; docs/model.md "Numerics").
    _, _, acc_start = motion.profile.evaluate(t, "right")
    _, _, acc_end = motion.profile.evaluate(t, "left")
    eta, eta_dot = stepper.run(initial.modal_state(modal_model), t, acc_start, profile_acc_end=acc_end)
    pos, vel, acc = motion.evaluate(t)
    return Trajectory(model=modal_model, t=t, stage_position=pos, stage_velocity=vel, stage_acceleration=acc,
                      mode_tip=eta, mode_tip_velocity=eta_dot)
