"""What the engine hands out: a block's outputs as arrays (``Frame``), and what a block boundary did."""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from ftrm_ros.model.errors import ParameterError


@dataclass(frozen=True)
class Frame:
    """Every published quantity after each step of one block (row j: after step ``steps[j]``).

    ``steps`` counts steps since the last reset (the physics time is steps · dt); the stage
    values are the commanded motion plus the disturbance; ``drive_force`` is
    (m_s + ρAL + M_t) s̈ + Σ (L_n/φ_n(L)) η̈_n; ``tip`` = w(L) = Σ η_n. SI units.
    """

    steps: np.ndarray               # (N,) int64
    stage_position: np.ndarray      # s [m]
    stage_velocity: np.ndarray      # ṡ [m/s]
    stage_acceleration: np.ndarray  # s̈ [m/s²] (what the servo commands after the step)
    drive_force: np.ndarray         # [N]
    eta: np.ndarray                 # (N, num_modes) η_n [m]
    eta_dot: np.ndarray             # (N, num_modes) η̇_n [m/s]
    tip: np.ndarray                 # (N,) w(L) [m]
    # Every joint and both planes (the fields above are the first joint's and the thickness plane's):
    joint_position: np.ndarray = None   # (N, J) s_j [m], the disturbance included on its axis's joint
    joint_velocity: np.ndarray = None   # (N, J) [m/s]
    joint_effort: np.ndarray = None     # (N, J) drive force of each joint [N]
    carriage: np.ndarray = None         # (N, 3) the carriage's position in the world [m]
    deflection: np.ndarray = None       # (N, 3) the tip's deflection in the carriage frame [m]
    tip_position: np.ndarray = None     # (N, 3) carriage + L e_a + deflection, world [m]
    plane_eta: tuple = ()               # η_n of each simulated plane, (N, num_modes) each [m]
    axial: np.ndarray | None = None     # (N,) a_ax [m/s²] (> 0 tension), None without axial load
    # With an axial load, the engine's counters as of each row (``Engine.buckled_steps``, all steps
    # with a_ax at or past −(buckling load); ``Engine.peak_compression``, the largest −a_ax since
    # the last reset [m/s²]); None without one:
    buckled_steps: np.ndarray | None = None     # (N,) int64
    peak_compression: np.ndarray | None = None  # (N,)

    def __len__(self) -> int:
        return int(self.steps.size)


def concat_frames(frames: list[Frame]) -> Frame:
    """The frame of consecutive blocks' frames, row after row (``Engine.advance`` does not depend
    on how a run is cut, so this is the frame of one advance over all of them, to the bit)."""
    if len(frames) == 1:
        return frames[0]
    values = {}
    for f in fields(Frame):
        parts = [getattr(frame, f.name) for frame in frames]
        if parts[0] is None:
            values[f.name] = None
        elif isinstance(parts[0], tuple):
            values[f.name] = tuple(np.concatenate(column) for column in zip(*parts))
        else:
            values[f.name] = np.concatenate(parts)
    return Frame(**values)


@dataclass
class Boundary:
    """What ``Engine.apply_boundary`` did."""

    applied: dict[str, Any] = field(default_factory=dict)  # the changes that took effect or wait for reset
    held: list[str] = field(default_factory=list)           # names held for the next reset
    change_error: ParameterError | None = None
    reset: bool = False
    reset_error: ParameterError | None = None
