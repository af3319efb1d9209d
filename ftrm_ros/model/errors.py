"""The one error type of the physics core: a parameter with a bad value."""
from __future__ import annotations

import math
from typing import Any


class ParameterError(ValueError):
    """A parameter value is not allowed.

    The message always names the parameter, the value given and the allowed range, e.g.
    ``beam.length = -1.0 is not allowed: must be finite and > 0 [m]``.
    """

    def __init__(self, name: str, value: Any, allowed: str):
        self.name = name
        self.value = value
        self.allowed = allowed
        super().__init__(f"{name} = {value!r} is not allowed: {allowed}")


def check_real(name: str, value: Any, *, low: float | None = None, high: float | None = None,
               low_inclusive: bool = True, high_inclusive: bool = True, unit: str = "") -> float:
    """Return ``value`` as a float if it is a finite real number within the bounds, else raise.

    ``bool`` is refused (``True`` is not a length). Bounds of ``None`` are open.
    """
    lo = "" if low is None else (f">= {low:g}" if low_inclusive else f"> {low:g}")
    hi = "" if high is None else (f"<= {high:g}" if high_inclusive else f"< {high:g}")
    rng = " and ".join(x for x in (lo, hi) if x)
    allowed = "must be a finite real number" + (f" {rng}" if rng else "") + (f" [{unit}]" if unit else "")
    if isinstance(value, bool) or not isinstance(value, (int, float)) and not hasattr(value, "__float__"):
        raise ParameterError(name, value, allowed)
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, allowed) from None
    if not math.isfinite(x):
        raise ParameterError(name, value, allowed)
    if low is not None and (x < low or (x == low and not low_inclusive)):
        raise ParameterError(name, value, allowed)
    if high is not None and (x > high or (x == high and not high_inclusive)):
        raise ParameterError(name, value, allowed)
    return x


def check_int(name: str, value: Any, *, low: int, high: int) -> int:
    """Return ``value`` as an int if it is an integer in [low, high], else raise."""
    allowed = f"must be an integer from {low} to {high}"
    if isinstance(value, bool):
        raise ParameterError(name, value, allowed)
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if not isinstance(value, int) and not (hasattr(value, "__index__")):
        raise ParameterError(name, value, allowed)
    x = int(value)
    if not low <= x <= high:
        raise ParameterError(name, value, allowed)
    return x


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``choices``, else raise."""
    if not isinstance(value, str) or value not in choices:
        raise ParameterError(name, value, "must be one of " + " | ".join(choices))
    return value
