"""The one way from a configuration (the node's parameter names) to the physics objects.

Used by the engine, re-simulation and the report, so that a recorded parameter set always builds
the same model as the node that recorded it.
"""
from __future__ import annotations

from typing import Any

from ftrm_ros.model.modes import ModalModel, build_modal_model
from ftrm_ros.model.params import BeamParams, Damping, ModelParams
from ftrm_ros.sim.parameters import validate


def beam_params(config: dict[str, Any]) -> BeamParams:
    """The beam of ``config`` (a complete, validated configuration)."""
    c = config
    return BeamParams(c["beam.length"], c["beam.width"], c["beam.thickness"], c["beam.youngs_modulus"],
                      c["beam.density"], c["beam.tip_mass"])


def modal_model(config: dict[str, Any]) -> ModalModel:
    """The modal model of ``config``: any subset of the parameters, the rest at their defaults.

    Raises ParameterError naming the parameter when a value or combination is refused (e.g. the
    paper's forcing with a tip mass).
    """
    c = validate(config)
    model = ModelParams(c["model.num_modes"], c["model.forcing"], Damping(c["beam.damping_ratio"]))
    return build_modal_model(beam_params(c), model)
