"""How the `sim` node takes its ROS parameters (the table itself is :mod:`ftrm_ros.sim.parameters`).

- Start-up overrides (params files, ``-p name:=value``) are checked before anything starts: a name
  under one of the node's own prefixes (``beam.``, ``sim.``, …) that is not one of its parameters
  is refused, naming it and the closest valid name (a misspelled ``sim.dtt`` must not be ignored
  silently); other unknown names (a shared ``/**:`` params file carries other nodes' settings)
  get one warning.
- Integer values given for a double parameter (``ros2 param set … 30``, ``-p sim.duration:=10``)
  become doubles (``coerce``), so ``ros2 param describe`` keeps saying double.
- A refusal names the parameter that was set, also when a cross-parameter rule names another
  (``reword``).
"""
from __future__ import annotations

import difflib
from typing import Any

from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter

from ftrm_ros.model.errors import ParameterError
from ftrm_ros.sim.parameters import SPEC_BY_NAME, SPECS

#: The first components of the node's own parameter names.
OWN_PREFIXES = tuple(sorted({spec.name.split(".")[0] for spec in SPECS}))
#: Parameters every rclpy node has; the node accepts changes of these (rclpy applies them).
ROS_PARAMETERS = ("use_sim_time", "start_type_description_service")


def closest(name: str) -> str | None:
    """The valid parameter name closest to ``name`` (difflib), or None if none is close."""
    match = difflib.get_close_matches(name, list(SPEC_BY_NAME) + list(ROS_PARAMETERS), n=1, cutoff=0.6)
    return match[0] if match else None


def unknown(name: str, value: Any) -> ParameterError:
    """The refusal of a name that is not a parameter of the node, with a suggestion."""
    guess = closest(name)
    hint = f" (did you mean {guess}?)" if guess else f"; its parameters are under {', '.join(OWN_PREFIXES)}"
    return ParameterError(name, value, "is not a parameter of ftrm_sim" + hint)


class UndeclaredParameter(ParameterNotDeclaredException):
    """rclpy's exception for setting an undeclared parameter, whose text (the reason the
    parameter services return) is :func:`unknown`'s."""

    def __init__(self, name: str, value: Any):
        super().__init__([name])
        self.args = (str(unknown(name, value)),)

    def __str__(self) -> str:
        return self.args[0]


def check_overrides(overrides: dict[str, Any]) -> list[str]:
    """Raise :class:`ParameterError` for an override under an own prefix that is not a parameter;
    return the other unknown names (not the node's: to be warned about once)."""
    foreign = []
    for name, value in sorted(overrides.items()):
        if name in SPEC_BY_NAME or name in ROS_PARAMETERS:
            continue
        if name.split(".")[0] in OWN_PREFIXES:
            raise unknown(name, value)
        foreign.append(name)
    return foreign


def coerce(params: list[Parameter]) -> list[Parameter]:
    """rclpy pre-set callback: an integer for a double parameter becomes that double."""
    out = []
    for p in params:
        spec = SPEC_BY_NAME.get(p.name)
        if spec is not None and spec.kind is float and p.type_ == Parameter.Type.INTEGER:
            p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
        out.append(p)
    return out


def reword(err: ParameterError, changes: dict[str, Any]) -> ParameterError:
    """``err`` if it names one of ``changes``; else the same refusal, named after the change that
    caused it (e.g. ``sim.dt = 0.005 is not allowed: with it, sim.publish_rate = 1000.0 …``)."""
    if err.name in changes:
        return err
    culprits = [n for n in changes if n in str(err.allowed)] or list(changes)
    name = culprits[0]
    return ParameterError(name, changes[name], f"with it, {err}")
