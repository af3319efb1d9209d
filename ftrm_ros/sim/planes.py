"""The arm's bending planes as the engine steps them (docs/model.md "Three axes", docs/axial.md).

Each simulated plane p (``thickness``, and ``width`` with ``model.planes: both``) has its own modes
(EI = E b h³/12, resp. E h b³/12), its transverse input u_p = (r̈ − g)·e_p (``ftrm_ros.sim.geometry``)
and the part of the harmonic disturbance that moves the carriage along e_p. Without any axial load
(no gravity, joint or disturbance along the arm) a plane is the paper's model, stepped by the exact
``ModalStream``: the default configuration's numbers are the single-plane engine's, bit for bit.
With an axial load both planes carry the geometric stiffness a_ax(t) Ĝ and take the
``AxialStream`` (exact for the constant part g·e_a, Strang-split for the varying part).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftrm_ros.model.axial import AxialModel, build_axial_model, plane_beam
from ftrm_ros.model.axial_stream import AxialStream
from ftrm_ros.model.errors import ParameterError
from ftrm_ros.model.modes import ModalModel, build_modal_model
from ftrm_ros.model.params import Damping, ModelParams
from ftrm_ros.model.simulate import InitialConditions
from ftrm_ros.model.stability import ModeMargins, margins
from ftrm_ros.model.stepper import ModalStepper
from ftrm_ros.model.streaming import ModalStream
from ftrm_ros.sim.factory import beam_params, modal_model
from ftrm_ros.sim.geometry import Direction, Geometry


@dataclass(frozen=True)
class PlaneModel:
    """What a configuration builds for one plane (no state)."""

    name: str
    direction: Direction          # e_p, the direction of this plane's deflection
    modal: ModalModel
    axial: AxialModel | None      # with its geometric stiffness, when the arm carries an axial load
    harmonics: tuple              # the disturbance seen by this plane: ((±γ, ε, φ),) or ((0, ε, φ),)
    stepper: ModalStepper | None  # the exact stepper (no axial load)
    margins: ModeMargins
    inputs: tuple[tuple[int, int], ...]  # (joint, sign) of the joints moving the carriage along ±e_p
    gravity: float                # g·e_p [m/s²]


def plane_harmonics(config: dict[str, Any], geo: Geometry, direction: Direction, phase_offset: float) -> tuple:
    """The disturbance in one plane: its displacement ±γ sin(εt + φ) along e_p, or amplitude 0."""
    sign = geo.disturbance_sign(direction)
    gamma = config["disturbance.amplitude"]
    amplitude = gamma if sign > 0 else (-gamma if sign < 0 else 0.0)
    return ((amplitude, config["disturbance.frequency"], config["disturbance.phase"] + phase_offset),)


def _modal(config: dict[str, Any], plane: str) -> ModalModel:
    if plane == "thickness":
        return modal_model(config)
    model = ModelParams(config["model.num_modes"], config["model.forcing"], Damping(config["beam.damping_ratio"]))
    return build_modal_model(plane_beam(beam_params(config), "width"), model)


def build_plane(config: dict[str, Any], geo: Geometry, plane: str, phase_offset: float = 0.0,
                modal: ModalModel | None = None, axial: AxialModel | None = None,
                axial_load: float = 0.0) -> PlaneModel:
    """One plane of ``config`` (a validated configuration); ``modal``/``axial`` reuse a built model
    (a live change of the disturbance rebuilds the harmonics only). The margins of a plane under
    an axial load take its modes under the constant part of it, ``axial_load`` [m/s²]
    (``AxialModel.loaded_modes``: a hanging arm's first mode 16.23 rad/s, not the unloaded 15.38),
    unless the arm is at or past buckling there (refused by ``check_buckling``) or the criterion
    is the paper's Eq. 30 (which knows no axial load)."""
    direction = geo.plane_direction(plane)
    if modal is None:
        modal = _modal(config, plane)
        if geo.axial_loaded:
            if config["model.forcing"] != "corrected":
                raise ParameterError("model.forcing", config["model.forcing"],
                                     "must be 'corrected' when the arm carries an axial load (gravity, a joint or "
                                     "the disturbance along beam.axis)")
            model = ModelParams(config["model.num_modes"], "corrected", Damping(config["beam.damping_ratio"]))
            axial = build_axial_model(beam_params(config), model, plane)
    harmonics = plane_harmonics(config, geo, direction, phase_offset)
    stepper = None
    if axial is None:
        stepper = ModalStepper(modal.omega, modal.zeta, modal.tip_participation, config["sim.dt"], harmonics)
    return PlaneModel(name=plane, direction=direction, modal=modal, axial=axial, harmonics=harmonics,
                      stepper=stepper, margins=_margins(config, modal, axial, harmonics, axial_load),
                      inputs=tuple(geo.joints_along(direction)), gravity=geo.gravity_along(direction))


def _margins(config: dict[str, Any], modal: ModalModel, axial: AxialModel | None, harmonics: tuple,
             axial_load: float) -> ModeMargins:
    """The plane's margins (``build_plane``): of its loaded modes under ``axial_load`` if it has
    an axial model, the criterion is ``amplitude`` and the arm is not buckled there."""
    (gamma, eps, phi), = harmonics
    modes = modal
    if axial is not None and config["stability.criterion"] == "amplitude":
        try:
            modes = axial.loaded_modes(axial_load)
        except ParameterError:
            pass  # at or past buckling: check_buckling refuses it
    return margins(modes, ((abs(gamma), eps, phi),), config["stability.criterion"], config["stability.tolerance"])


def with_margins(plane: PlaneModel, config: dict[str, Any], axial_load: float) -> PlaneModel:
    """``plane`` with its margins under a new constant axial load (models, harmonics and stepper kept)."""
    return dataclasses.replace(plane, margins=_margins(config, plane.modal, plane.axial, plane.harmonics, axial_load))


def check_buckling(planes: list[PlaneModel], config: dict[str, Any], static_axial: float,
                   constant_axial: float) -> None:
    """Refuse a constant axial load at or past the buckling load of any plane: ``beam.axis`` when
    gravity alone buckles the standing arm, else ``motion.acceleration`` (a constant acceleration
    along the arm on top of it)."""
    for plane in planes:
        if plane.axial is None:
            continue
        critical = plane.axial.buckling_acceleration()
        if static_axial <= -critical:
            raise ParameterError("beam.axis", config["beam.axis"],
                                 f"stands the arm up under {-static_axial:.6g} m/s^2 of gravity, at or past its "
                                 f"self-weight buckling load {critical:.6g} m/s^2 ({plane.name} plane): "
                                 "hang it, or shorten it")
        if constant_axial <= -critical:
            raise ParameterError("motion.acceleration", config["motion.acceleration"],
                                 f"would load the arm in compression with {-constant_axial:.6g} m/s^2 along its axis, "
                                 f"at or past its buckling load {critical:.6g} m/s^2 ({plane.name} plane)")


def initial_state(plane: PlaneModel, config: dict[str, Any], static_axial: float) -> np.ndarray:
    """(η, η̇) at t = 0: the static equilibrium under gravity (the arm hung at rest before the run),
    plus, in the thickness plane, ``initial.*`` in the first-mode shape."""
    state = np.zeros((plane.modal.num_modes, 2))
    if plane.name == "thickness":
        state = InitialConditions(config["initial.tip_deflection"], config["initial.tip_velocity"]).modal_state(plane.modal)
    load = -plane.gravity  # u_p = (r̈ − g)·e_p with the carriage at rest
    if load != 0.0:
        if plane.axial is not None:
            rest = AxialStream.equilibrium(plane.axial, static_axial, load)
        else:
            rest = np.stack([-plane.modal.tip_participation * load / plane.modal.omega**2,
                             np.zeros(plane.modal.num_modes)], axis=1)
        state = state + rest
    return state


def make_stream(plane: PlaneModel, config: dict[str, Any], static_axial: float, state: np.ndarray):
    """The plane's stepper with its state: ``ModalStream`` (exact) or ``AxialStream``."""
    if plane.axial is None:
        return ModalStream(plane.stepper, state)
    return AxialStream(plane.axial, config["sim.dt"], static_axial, plane.harmonics, state)


def set_harmonics(stream, plane: PlaneModel) -> None:
    """Hand a live change of the disturbance to a running stream (its state untouched)."""
    if isinstance(stream, ModalStream):
        stream.set_stepper(plane.stepper)
    else:
        stream.set_harmonics(plane.harmonics)


def transverse_input(plane: PlaneModel, joint_acc: list[np.ndarray], steps: int) -> np.ndarray:
    """u_p (N,) = Σ ±s̈0_j over the joints along e_p, minus g·e_p (no operation on the default's
    single + joint without gravity: its numbers stay the paper engine's)."""
    u = None
    for j, sign in plane.inputs:
        term = joint_acc[j] if sign > 0 else -joint_acc[j]
        u = term if u is None else u + term
    if u is None:
        u = np.zeros(steps)
    if plane.gravity != 0.0:
        u = u - plane.gravity
    return u


def acceleration_of(plane: PlaneModel, eta: np.ndarray, eta_dot: np.ndarray, u: np.ndarray,
                    axial: np.ndarray | None) -> np.ndarray:
    """η̈ (N, n) = −2ζΩη̇ − Ω²η − a_ax Ĝη − p u (the last term's u includes the disturbance)."""
    m = plane.modal
    eta_ddot = -2.0 * m.zeta * m.omega * eta_dot - m.omega**2 * eta - m.tip_participation * u[:, None]
    if plane.axial is not None and axial is not None:
        # Ĝη term by term in a fixed order (a BLAS product's rounding depends on the number of
        # rows: the drive force would then depend on how the run was cut into blocks).
        g_hat = plane.axial.geometric_tip
        coupling = eta[:, 0:1] * g_hat[:, 0][None, :]
        for k in range(1, g_hat.shape[1]):
            coupling = coupling + eta[:, k:k + 1] * g_hat[:, k][None, :]
        eta_ddot = eta_ddot - axial[:, None] * coupling
    return eta_ddot
