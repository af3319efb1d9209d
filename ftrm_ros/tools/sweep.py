"""Parameter sweeps of the batch simulator: a full grid in, a tidy table out.

One row per grid point (the Cartesian product of the value lists, last name varying fastest),
each row carrying *all* parameters of its run plus what was measured on it::

    from ftrm_ros.tools.sweep import sweep
    table = sweep({"disturbance.frequency": [5.0, 10.0, 15.0], "disturbance.amplitude": [0.001, 0.003],
                   "motion.acceleration": [0.1, 1.0], "beam.damping_ratio": [0.0, 0.01]},
                  duration=10.0, dt=1e-3)
    table.to_csv("sweep.csv")
    frame = table.to_pandas()          # needs pandas (an optional extra)

Parameters (``SWEEP_PARAMETERS``; anything not in the grid takes the value of ``fixed`` or its
default) carry the ``sim`` node's names and defaults (``ftrm_ros.sim.parameters.SPECS``:
``disturbance.frequency`` ε = 15 rad/s, ``disturbance.amplitude`` γ = 1 mm, ``beam.length`` …),
so a row can be replayed on the node with the same ``-p name:=value``; the few the node lacks
(Rayleigh damping, tip rotary inertia, the stage's start velocity, the initial shape) are named
in the same style. The sweep's former names (``epsilon``, ``gamma``, ``acceleration``,
``tip_deflection0`` …, ``ALIASES``) are accepted wherever a name is (grid, fixed,
``SweepTable.where``/``column``, the CLI); the table's columns use the canonical names. They
cover the disturbance γ sin(εt + φ) (Eq. 1), the stage drive s0 = v t + ½ a t² (Eq. 18; a = 0 is
the paper's constant-velocity drive), the beam (Section 3's steel strip, optionally with a tip
mass, docs/model.md), the model (modes, forcing convention, damping) and the initial tip values
(Section 3), spread in the first-mode shape (docs/model.md). docs/sweep.md has the table.

Measured columns (``METRIC_COLUMNS``), all on w(L, t), the tip deflection relative to the slider
(Eq. 2), sampled every ``dt`` on 0 ≤ t ≤ duration:

- ``peak``: max |w(L, t)| [m]; ``peak_fraction_of_length``: peak / L; ``large_deflection``: peak
  above ``LARGE_DEFLECTION_FRACTION`` (3 %) of L, where linear theory is at its edge (docs/model.md 6);
- ``rms``: √(mean w(L, t)²) [m];
- ``settled_peak``: max |w(L, t)| for t ≥ ``settle_time`` (default duration/2) [m], and
  ``settled_amplitude``: half the peak-to-peak of w(L, t) there [m] (the vibration about the
  static offset −Σ p_n a/ω_n²). Undamped runs never settle: these are "after the start-up
  transient", not steady state;
- ``static_deflection``: Σ −p_n a/ω_n² of the model [m];
- ``omega_1`` [rad/s]; ``stationary_amplitude_1`` W_1 [m]; ``band_half_width_1`` σ*_1 and
  ``margin_1`` [rad/s] of the amplitude criterion for the allowable amplitude W*
  (``allowable_amplitude``, default the node's ``stability.tolerance`` = 5 mm, docs/model.md
  item 4); ``margin_paper_eq30_1``: the paper's Eq. 30 margin;
  ``min_margin`` and ``min_margin_mode`` (1-based): the worst mode of the amplitude criterion;
- ``error``: empty, or why the row could not run (e.g. ``forcing="paper"`` with a tip mass, or a
  dt too coarse for ε); its metrics are then NaN.

Execution: rows are grouped by modal model (each worker builds a model once and reuses it), cut
into chunks of ``chunk_size`` rows and run on a ``concurrent.futures.ProcessPoolExecutor`` with
one worker per core (``backend="processes"``, the default), in this process
(``backend="serial"``) or on a Dask cluster (``backend="dask"``, needs ``dask.distributed``: pass
a ``client``, e.g. ``connect("tcp://host:8786")`` of a running ``dask scheduler``, which the CLI
does for ``--scheduler ADDRESS``; else the current default client is used, or a local cluster of
worker processes is started for the call; it works from the installed ``sweep`` launcher and from scripts without an
``if __name__ == "__main__":`` guard, see ``_workers_skip_main_script``).

The settings (duration, dt, settle_time, allowable_amplitude, chunk_size, max_workers) are
checked before anything runs (``ValueError`` naming the setting). The CLI also refuses, with exit
status 2 and one line naming the option and value, any value that is out of range on its own
(``check_values``), a ``--set`` with several values, a parameter given twice and an output file
it cannot write, and a ``--scheduler`` it cannot reach within ``--connect-timeout`` (naming the
address); ``--out -`` (the default) writes the CSV to stdout and the summary to stderr. Every run is one whole-trajectory, vectorised pass of the exact stepper
(``ftrm_ros.model.simulate``: the blocked scan of ``ModalStepper.run``), and all three backends give
bit-identical tables.
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import io
import itertools
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from functools import lru_cache, partial
from typing import Any

import numpy as np

from ftrm_ros.model.errors import ParameterError, check_real
from ftrm_ros.model.modes import ModalModel, build_modal_model
from ftrm_ros.model.motion import ConstantAcceleration, HarmonicDisturbance, StageMotion
from ftrm_ros.model.params import BeamParams, Damping, ModelParams
from ftrm_ros.model.simulate import InitialConditions, simulate
from ftrm_ros.model.stability import LARGE_DEFLECTION_FRACTION, margins
from ftrm_ros.sim.parameters import SPEC_BY_NAME

#: Every parameter a sweep can vary, with its default, under the `sim` node's name (``SPECS`` of
#: ``ftrm_ros.sim.parameters``: same names, same defaults). Names marked "sweep only" have no node
#: parameter; they follow the node's naming. a = 0.1 m/s², γ = 1 mm, ε = 15 rad/s (the node's
#: default, Fig. 6's near-resonant case), w(L,0) = −1 mm, ẇ(L,0) = 1 mm/s, no damping, 5 modes.
_SWEEP_ONLY: dict[str, Any] = {
    "motion.start_velocity": 0.0,     # v [m/s] of s0 = v t + ½ a t² (Eq. 18); the node starts at rest
    "beam.rayleigh_mass": 0.0,        # α [1/s] of C = αM + βK
    "beam.rayleigh_stiffness": 0.0,   # β [s]
    "beam.tip_rotary_inertia": 0.0,   # J_t [kg m²] of the end effector at x = L
    "initial.shape": "first_mode",    # shape the initial tip values are spread in (docs/model.md)
}
_ORDER = ("disturbance.frequency", "disturbance.amplitude", "disturbance.phase", "motion.acceleration",
          "motion.start_velocity", "beam.damping_ratio", "beam.rayleigh_mass", "beam.rayleigh_stiffness",
          "model.num_modes", "model.forcing", "beam.tip_mass", "beam.tip_rotary_inertia", "beam.length",
          "beam.width", "beam.thickness", "beam.youngs_modulus", "beam.density", "initial.tip_deflection",
          "initial.tip_velocity", "initial.shape")
SWEEP_PARAMETERS: dict[str, Any] = {
    name: _SWEEP_ONLY[name] if name in _SWEEP_ONLY else SPEC_BY_NAME[name].default for name in _ORDER}
#: The sweep's former names (``sweep({"epsilon": ...})``, ``--grid gamma=...``), still accepted.
ALIASES: dict[str, str] = {
    "epsilon": "disturbance.frequency", "gamma": "disturbance.amplitude", "phase": "disturbance.phase",
    "acceleration": "motion.acceleration", "velocity": "motion.start_velocity",
    "damping_ratio": "beam.damping_ratio", "rayleigh_mass": "beam.rayleigh_mass",
    "rayleigh_stiffness": "beam.rayleigh_stiffness", "num_modes": "model.num_modes", "forcing": "model.forcing",
    "tip_mass": "beam.tip_mass", "tip_rotary_inertia": "beam.tip_rotary_inertia", "length": "beam.length",
    "width": "beam.width", "thickness": "beam.thickness", "youngs_modulus": "beam.youngs_modulus",
    "density": "beam.density", "tip_deflection0": "initial.tip_deflection",
    "tip_velocity0": "initial.tip_velocity", "initial_shape": "initial.shape",
}
#: Node parameters that are settings of the whole sweep here, not grid parameters.
_SETTING_OPTIONS = {"sim.dt": "--dt (dt=)", "sim.duration": "--duration (duration=)",
                    "stability.tolerance": "--allowable-amplitude (allowable_amplitude=)"}
_INTEGER_PARAMETERS = {"model.num_modes"}
_STRING_PARAMETERS = {"model.forcing", "initial.shape"}

#: Settings of the whole sweep, repeated in every row so that a CSV describes itself.
SETTING_COLUMNS = ("duration", "dt", "settle_time", "allowable_amplitude")
METRIC_COLUMNS = (
    "peak", "peak_fraction_of_length", "large_deflection", "rms", "settled_peak",
    "settled_amplitude", "static_deflection", "omega_1", "stationary_amplitude_1",
    "band_half_width_1", "margin_1", "margin_paper_eq30_1", "min_margin", "min_margin_mode",
    "error",
)
#: Default allowable stationary tip amplitude W* of the margin columns [m]: the node's
#: ``stability.tolerance`` (5 mm, ≈ 0.9 % of L).
DEFAULT_ALLOWABLE_AMPLITUDE = SPEC_BY_NAME["stability.tolerance"].default
#: Default time step [s]: the node's ``sim.dt``.
DEFAULT_DT = SPEC_BY_NAME["sim.dt"].default
BACKENDS = ("processes", "serial", "dask")


# --------------------------------------------------------------------------------------------
# The table
# --------------------------------------------------------------------------------------------

@dataclass
class SweepTable:
    """A tidy table: ``rows`` (one dict per run, keys ``columns``) in grid order."""

    rows: list[dict[str, Any]]
    columns: list[str]
    elapsed: float = 0.0  # wall-clock seconds of the sweep
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.rows)

    def __iter__(self):
        return iter(self.rows)

    def _key(self, name: str) -> str:
        return name if name in self.columns else ALIASES.get(name, name)

    def column(self, name: str) -> np.ndarray:
        """One column as an array (float where the values are numbers); aliases accepted."""
        values = [row[self._key(name)] for row in self.rows]
        try:
            return np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            return np.asarray(values, dtype=object)

    def where(self, conditions: Mapping[str, Any] | None = None, /, **more: Any) -> SweepTable:
        """The rows whose columns equal ``conditions`` and ``more`` (floats compared exactly):
        ``where({"model.forcing": "paper"})`` or, with an alias, ``where(forcing="paper")``."""
        wanted = {self._key(k): v for k, v in {**(conditions or {}), **more}.items()}
        rows = [r for r in self.rows if all(r[k] == v for k, v in wanted.items())]
        return SweepTable(rows, list(self.columns), self.elapsed, dict(self.meta))

    def to_csv(self, path: str | os.PathLike | io.TextIOBase | None = None) -> str | None:
        """Write the table as CSV (floats round-trip exactly); returns the text if ``path`` is None."""
        if path is None:
            buffer = io.StringIO()
            write_csv(buffer, self.rows, self.columns)
            return buffer.getvalue()
        write_csv(path, self.rows, self.columns)
        return None

    def to_pandas(self):
        """The table as a ``pandas.DataFrame`` (pandas is an optional extra)."""
        try:
            import pandas
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("SweepTable.to_pandas needs pandas (pip install pandas); "
                              "use .rows or .to_csv() without it") from exc
        return pandas.DataFrame(self.rows, columns=self.columns)


def _format(value: Any, float_format: str | None) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (float, np.floating)):
        return repr(float(value)) if float_format is None else format(float(value), float_format)
    return str(value)


def write_csv(path: str | os.PathLike | io.TextIOBase, rows: Iterable[Mapping[str, Any]],
              columns: Sequence[str], float_format: str | None = None) -> None:
    """Write ``rows`` as CSV with a header; floats as ``repr`` (exact) or ``float_format``."""
    def emit(handle):
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_format(row[c], float_format) for c in columns])
    if hasattr(path, "write"):
        emit(path)
    else:
        with open(path, "w", newline="", encoding="utf-8") as handle:
            emit(handle)


# --------------------------------------------------------------------------------------------
# One run
# --------------------------------------------------------------------------------------------

def _coerce(name: str, value: Any) -> Any:
    if name in _STRING_PARAMETERS:
        return str(value)
    if name in _INTEGER_PARAMETERS:
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            return int(value)
        return int(value) if isinstance(value, np.integer) else value
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return float(value)
    return value


def _build_objects(p: Mapping[str, Any]) -> tuple[BeamParams, ModelParams, StageMotion, InitialConditions]:
    beam = BeamParams(length=p["beam.length"], width=p["beam.width"], thickness=p["beam.thickness"],
                      youngs_modulus=p["beam.youngs_modulus"], density=p["beam.density"],
                      tip_mass=p["beam.tip_mass"], tip_rotary_inertia=p["beam.tip_rotary_inertia"])
    model = ModelParams(num_modes=p["model.num_modes"], forcing=p["model.forcing"],
                        damping=Damping(ratio=p["beam.damping_ratio"], rayleigh_mass=p["beam.rayleigh_mass"],
                                        rayleigh_stiffness=p["beam.rayleigh_stiffness"]))
    disturbance = HarmonicDisturbance(p["disturbance.amplitude"], p["disturbance.frequency"],
                                      p["disturbance.phase"])
    motion = StageMotion(ConstantAcceleration(p["motion.acceleration"], start_velocity=p["motion.start_velocity"]),
                         disturbance)
    initial = InitialConditions(p["initial.tip_deflection"], p["initial.tip_velocity"], p["initial.shape"])
    return beam, model, motion, initial


@lru_cache(maxsize=128)
def _modal_model(beam: BeamParams, model: ModelParams) -> ModalModel:
    """Modal models are cached per worker: rows sharing beam and model reuse one."""
    return build_modal_model(beam, model)


def tip_metrics(t: np.ndarray, tip: np.ndarray, settle_time: float, length: float) -> dict[str, float]:
    """The time-history columns of a row from w(L, t) on the grid t (see the module docstring)."""
    settled = tip[t >= settle_time - 1e-12 * max(1.0, abs(settle_time))]
    if settled.size == 0:
        settled = tip[-1:]
    peak = float(np.max(np.abs(tip)))
    return {
        "peak": peak,
        "peak_fraction_of_length": peak / length,
        "large_deflection": bool(peak > LARGE_DEFLECTION_FRACTION * length),
        "rms": float(np.sqrt(np.mean(tip * tip))),
        "settled_peak": float(np.max(np.abs(settled))),
        "settled_amplitude": float(0.5 * (np.max(settled) - np.min(settled))),
    }


def run_row(params: Mapping[str, Any], duration: float, dt: float, settle_time: float,
            allowable_amplitude: float) -> dict[str, Any]:
    """Simulate one parameter set and measure it; a bad parameter gives an ``error`` row."""
    row: dict[str, Any] = dict(params)
    row.update(duration=duration, dt=dt, settle_time=settle_time,
               allowable_amplitude=allowable_amplitude)
    try:
        beam, model, motion, initial = _build_objects(params)
        modal = _modal_model(beam, model)
        trajectory = simulate(motion, duration, dt, initial=initial, modal_model=modal)
    except ParameterError as exc:
        row.update({name: math.nan for name in METRIC_COLUMNS})
        row.update(large_deflection=False, min_margin_mode=0, error=str(exc))
        return row
    row.update(tip_metrics(trajectory.t, trajectory.tip_deflection, settle_time, beam.length))
    harmonics = motion.harmonics
    amplitude = margins(modal, harmonics, "amplitude", tolerance=allowable_amplitude)
    paper = margins(modal, harmonics, "paper_eq30", tolerance=allowable_amplitude)
    worst = int(np.argmin(amplitude.margin))
    row.update(
        static_deflection=modal.static_tip_deflection(params["motion.acceleration"]),
        omega_1=float(modal.omega[0]),
        stationary_amplitude_1=float(amplitude.predicted_amplitude[0]),
        band_half_width_1=float(amplitude.half_width[0]),
        margin_1=float(amplitude.margin[0]),
        margin_paper_eq30_1=float(paper.margin[0]),
        min_margin=float(amplitude.margin[worst]),
        min_margin_mode=worst + 1,
        error="",
    )
    return row


def _run_chunk(chunk: Sequence[tuple[int, dict[str, Any]]], duration: float, dt: float,
               settle_time: float, allowable_amplitude: float) -> list[tuple[int, dict[str, Any]]]:
    """Run a chunk of (row index, parameters) in order; module-level so that it pickles."""
    return [(index, run_row(params, duration, dt, settle_time, allowable_amplitude))
            for index, params in chunk]


# --------------------------------------------------------------------------------------------
# The grid
# --------------------------------------------------------------------------------------------

def canonical_name(name: str) -> str:
    """The canonical (the node's) spelling of a sweep parameter: ``"epsilon"`` → ``"disturbance.frequency"``.

    Raises ``ValueError`` naming ``name`` (and the option to use for a node parameter that is a
    setting of the whole sweep, like ``sim.dt``)."""
    if name in SWEEP_PARAMETERS:
        return name
    if name in ALIASES:
        return ALIASES[name]
    if name in _SETTING_OPTIONS:
        raise ValueError(f"{name!r} is a setting of the whole sweep: use {_SETTING_OPTIONS[name]}")
    raise ValueError(f"unknown sweep parameter {name!r}; choose from " + ", ".join(SWEEP_PARAMETERS)
                     + " (or their aliases " + ", ".join(ALIASES) + ")")


def resolve_names(values: Mapping[str, Any], what: str = "parameters") -> dict[str, Any]:
    """``values`` keyed by canonical names; ``ValueError`` for an unknown name or one given twice."""
    out: dict[str, Any] = {}
    spelled: dict[str, str] = {}
    for name, value in values.items():
        key = canonical_name(name)
        if key in out:
            raise ValueError(f"{what}: {key} is given twice (as {spelled[key]!r} and {name!r})")
        out[key], spelled[key] = value, name
    return out


def expand_grid(grid: Mapping[str, Sequence[Any]], fixed: Mapping[str, Any] | None = None
                ) -> list[dict[str, Any]]:
    """All parameter sets of the full grid, in ``itertools.product`` order (last name fastest),
    keyed by the canonical names (``SWEEP_PARAMETERS``; ``ALIASES`` are accepted on input).

    Raises ``ValueError`` for a name not in ``SWEEP_PARAMETERS`` or ``ALIASES``, a name given
    twice (under two spellings), a name both in ``grid`` and ``fixed``, or an empty value list.
    """
    grid, fixed = resolve_names(grid, "grid"), resolve_names(fixed or {}, "fixed")
    both = set(grid) & set(fixed)
    if both:
        raise ValueError(f"parameters both swept and fixed: {sorted(both)}")
    names = list(grid)
    values = []
    for name in names:
        v = grid[name]
        if isinstance(v, (str, bytes)) or np.ndim(v) == 0:
            v = [v]
        elif isinstance(v, np.ndarray):
            v = v.ravel().tolist()
        else:
            v = list(v)
        if not v:
            raise ValueError(f"sweep parameter {name!r} has no values")
        values.append([_coerce(name, x) for x in v])
    base = {name: _coerce(name, fixed.get(name, default)) for name, default in SWEEP_PARAMETERS.items()}
    rows = []
    for combination in itertools.product(*values):
        p = dict(base)
        p.update(zip(names, combination))
        rows.append(p)
    return rows


def check_settings(duration: float, dt: float, settle_time: float | None,
                   allowable_amplitude: float) -> tuple[float, float, float, float]:
    """The settings of a whole sweep as floats (settle_time None: duration/2); raises
    ``ParameterError`` (a ``ValueError``) naming the setting. They are the same for every row,
    so a bad one is refused here rather than turned into an ``error`` in every row."""
    duration = check_real("duration", duration, low=0.0, high=1e7, unit="s")  # simulate's limits
    dt = check_real("dt", dt, low=1e-7, high=0.1, unit="s")                     # the stepper's
    settle = 0.5 * duration if settle_time is None else check_real(
        "settle_time", settle_time, low=0.0, high=duration, unit="s")
    allowable = check_real("allowable_amplitude", allowable_amplitude, low=1e-9, high=10.0, unit="m")
    return duration, dt, settle, allowable


def check_values(grid: Mapping[str, Sequence[Any]], fixed: Mapping[str, Any] | None = None) -> None:
    """Check every value of ``grid`` and ``fixed`` on its own (all other parameters at their
    defaults); raises ``ValueError`` naming the parameter and the value.

    ``sweep`` itself turns a parameter set that cannot run into an ``error`` row, which is right
    for combinations (``forcing="paper"`` with a tip mass, a dt too coarse for one ε); a value
    that is out of its range whatever the others are (a negative length, ``forcing="bogus"``) is a
    typo, which the CLI refuses with this before running anything.
    """
    grid, fixed = resolve_names(grid, "grid"), resolve_names(fixed or {}, "fixed")
    expand_grid(grid)
    items = [(name, v, "swept") for name, values in grid.items()
             for v in [row[name] for row in expand_grid({name: values})]]
    items += [(name, value, "fixed") for name, value in (fixed or {}).items()]
    for name, value, how in items:
        params = {n: _coerce(n, d) for n, d in SWEEP_PARAMETERS.items()}
        params[name] = _coerce(name, value)
        try:
            _build_objects(params)
        except ParameterError as exc:
            raise ValueError(f"{how} parameter {name}: {exc}") from None
        except (TypeError, ValueError) as exc:  # e.g. a string where a number belongs
            raise ValueError(f"{how} parameter {name} = {value!r} is not allowed: {exc}") from None


def _model_key(p: Mapping[str, Any]) -> tuple:
    return tuple(str(p[k]) for k in ("beam.length", "beam.width", "beam.thickness", "beam.youngs_modulus",
                                     "beam.density", "beam.tip_mass", "beam.tip_rotary_inertia",
                                     "model.num_modes", "model.forcing", "beam.damping_ratio",
                                     "beam.rayleigh_mass", "beam.rayleigh_stiffness"))


def _chunks(rows: list[dict[str, Any]], chunk_size: int) -> list[list[tuple[int, dict[str, Any]]]]:
    """Rows grouped by modal model (stable), then cut into chunks of ``chunk_size``."""
    order = sorted(range(len(rows)), key=lambda i: _model_key(rows[i]))
    indexed = [(i, rows[i]) for i in order]
    return [indexed[k:k + chunk_size] for k in range(0, len(indexed), chunk_size)]


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


_BLAS_THREAD_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                        "openblas_set_num_threads64_", "openblas_set_num_threads")


def single_threaded_blas() -> None:
    """Worker initializer: one BLAS thread per worker process.

    Each run does many 4×4 matrix exponentials; with the default OpenBLAS thread pool in every
    forked worker, the idle BLAS threads spin and two workers on two cores run several times
    *slower* than one process. ``threadpoolctl`` is used if installed, else the OpenBLAS
    libraries already loaded (numpy's and scipy's) are told directly, through their C API.
    """
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[name] = "1"
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        pass
    else:  # pragma: no cover - depends on the environment
        threadpool_limits(1)
        return
    try:
        with open("/proc/self/maps", encoding="utf-8") as maps:
            paths = {line.split()[-1] for line in maps if "openblas" in line.lower() and "/" in line}
    except OSError:  # pragma: no cover - not Linux
        return
    import ctypes
    for path in paths:
        try:
            library = ctypes.CDLL(path)
        except OSError:  # pragma: no cover
            continue
        for symbol in _BLAS_THREAD_SETTERS:
            setter = getattr(library, symbol, None)
            if setter is not None:
                setter(1)
                break


def _progress_bar(progress: Any, total: int):
    """(update(n), close()) for ``progress``: False, True (own tqdm bar) or a tqdm-like object."""
    if progress is True:
        from tqdm import tqdm
        bar = tqdm(total=total, unit="run", desc="sweep")
        return bar.update, bar.close
    if progress:
        return progress.update, (lambda: None)
    return (lambda n: None), (lambda: None)


def _worker_count(max_workers: int | None) -> int:
    """``max_workers`` as an int (default: usable cores); ValueError unless a positive integer."""
    if max_workers is not None and (isinstance(max_workers, bool) or int(max_workers) != max_workers
                                    or max_workers < 1):
        raise ValueError(f"max_workers must be a positive integer, got {max_workers!r}")
    return int(max_workers) if max_workers is not None else _default_workers()


def _rows_per_chunk(chunk_size: int | None, n_rows: int, workers: int) -> int:
    """``chunk_size`` as an int, default ≈ rows / (4 × workers) and at least 1; ValueError
    unless a positive integer."""
    if chunk_size is None:
        chunk_size = max(1, math.ceil(n_rows / (4 * workers)))
    if int(chunk_size) != chunk_size or chunk_size < 1:
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    return int(chunk_size)


def _run_chunks(backend: str, workers: int, task: Callable, chunks: list, client: Any,
                collect: Callable) -> None:
    """Run ``task`` on every chunk and pass each result to ``collect``: in this process for
    "serial" (and for "processes" with one worker or one chunk), in a process pool of up to
    ``workers`` single-threaded-BLAS processes for "processes", on dask otherwise."""
    if backend == "serial" or (backend == "processes" and (workers == 1 or len(chunks) == 1)):
        for chunk in chunks:
            collect(task(chunk))
    elif backend == "processes":
        with _workers_skip_main_script(), \
                ProcessPoolExecutor(max_workers=min(workers, len(chunks)),
                                    initializer=single_threaded_blas) as pool:
            for future in as_completed([pool.submit(task, c) for c in chunks]):
                collect(future.result())
    else:
        _run_dask(task, chunks, client, collect)


def sweep(grid: Mapping[str, Sequence[Any]], duration: float = 10.0, dt: float = DEFAULT_DT, *,
          fixed: Mapping[str, Any] | None = None, settle_time: float | None = None,
          allowable_amplitude: float = DEFAULT_ALLOWABLE_AMPLITUDE, backend: str = "processes",
          chunk_size: int | None = None, max_workers: int | None = None, client: Any = None,
          progress: Any = False) -> SweepTable:
    """Run the full grid ``grid`` (name → values) and return a tidy ``SweepTable``.

    Args:
        grid: parameter name (``SWEEP_PARAMETERS``, or an alias of ``ALIASES``) → sequence of
            values; the grid is their Cartesian product. A scalar is a one-value list.
        duration: simulated time per run [s] (0 ≤ t ≤ duration, both ends sampled).
        dt: time step [s] (default: the node's ``sim.dt``); must resolve every ε with 8 steps a
            period (else an ``error`` row).
        fixed: values for parameters not swept (defaults: ``SWEEP_PARAMETERS``).
        settle_time: start of the "settled" window [s]; default duration/2.
        allowable_amplitude: W* [m] of the margin columns (default: the node's ``stability.tolerance``).
        backend: "processes" (default; one worker process per core), "serial" or "dask".
        chunk_size: rows per task; default ≈ rows / (4 × workers), at least 1.
        max_workers: worker processes of the "processes" backend (default: usable cores).
        client: a ``dask.distributed.Client`` for the "dask" backend, e.g. ``connect(address)``
            of a running cluster (default: the current client, or a temporary ``LocalCluster``).
        progress: False, True (a tqdm bar) or any object with ``update(n)``.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    duration, dt, settle, allowable_amplitude = check_settings(duration, dt, settle_time,
                                                               allowable_amplitude)
    rows = expand_grid(grid, fixed)
    workers = _worker_count(max_workers)
    chunk_size = _rows_per_chunk(chunk_size, len(rows), workers)
    chunks = _chunks(rows, chunk_size)
    task = partial(_run_chunk, duration=float(duration), dt=float(dt), settle_time=settle,
                   allowable_amplitude=float(allowable_amplitude))
    update, close = _progress_bar(progress, len(rows))
    results: list[dict[str, Any] | None] = [None] * len(rows)

    def collect(done: list[tuple[int, dict[str, Any]]]) -> None:
        for index, row in done:
            results[index] = row
        update(len(done))

    start = time.perf_counter()
    try:
        _run_chunks(backend, workers, task, chunks, client, collect)
    finally:
        close()
    elapsed = time.perf_counter() - start
    columns = ["run", *SWEEP_PARAMETERS, *SETTING_COLUMNS, *METRIC_COLUMNS]
    table_rows = []
    for index, row in enumerate(results):
        assert row is not None
        table_rows.append({"run": index, **row})
    return SweepTable(table_rows, columns, elapsed,
                      meta={"backend": backend, "chunks": len(chunks), "chunk_size": chunk_size,
                            "swept": list(resolve_names(grid, "grid"))})


def _run_dask(task: Callable, chunks: list, client: Any, collect: Callable) -> None:
    """Run the chunks as Dask futures on ``client`` (or the default client, or a local cluster)."""
    try:
        from dask.distributed import Client, LocalCluster, get_client
        from dask.distributed import as_completed as dask_as_completed
    except ImportError as exc:
        raise ImportError("backend='dask' needs dask.distributed (pip install 'dask[distributed]')") from exc
    with contextlib.ExitStack() as stack:  # closes what it started: client, cluster, then the guard
        if client is None:
            try:
                client = get_client()
            except ValueError:
                # Worker processes are spawned: keep them from re-running the launcher script. No
                # dashboard (nobody looks at it, and port 8787 may be taken).
                stack.enter_context(_workers_skip_main_script())
                cluster = stack.enter_context(LocalCluster(
                    n_workers=_default_workers(), threads_per_worker=1, processes=True,
                    dashboard_address=None))
                client = stack.enter_context(Client(cluster))
        futures = client.map(task, chunks, pure=False)
        for future in dask_as_completed(futures):
            collect(future.result())


@contextlib.contextmanager
def _workers_skip_main_script():
    """While active, processes started with multiprocessing's "spawn" (or "forkserver") method do
    not import this program's ``__main__`` script in the child.

    A spawned child first re-imports the parent's main module, from ``__main__.__spec__`` or else
    from ``__main__.__file__``. The launchers of the installed executables (``lib/ftrm_ros/sweep``,
    and a user's script without an ``if __name__ == "__main__":`` guard) call ``main()`` at import
    time: every worker would run the whole sweep again, and start processes of its own during its
    bootstrap, which multiprocessing refuses ("An attempt has been made to start a new process
    before the current process has finished its bootstrapping phase"; dask reports it as
    "Nanny failed to start"). The sweep's workers need nothing from ``__main__`` (the tasks are
    this module's functions, the rows plain numbers and strings), so a script's ``__file__`` is
    hidden from the preparation data meanwhile, as for ``python -c``. A main module run with
    ``python -m`` (it has a ``__spec__``) is imported by name, under ``__mp_main__``, which does
    not run its guarded ``main()``: it is left alone.
    """
    main = sys.modules.get("__main__")
    hide = (main is not None and getattr(getattr(main, "__spec__", None), "name", None) is None
            and "__file__" in vars(main))
    if not hide:
        yield
        return
    saved = main.__file__
    del main.__file__
    try:
        yield
    finally:
        main.__file__ = saved


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------

def parse_values(name: str, text: str) -> list[Any]:
    """``"0.001,0.003"`` → [0.001, 0.003]; ``"0:20:41"`` → 41 evenly spaced values 0 … 20.

    Raises ``ValueError`` naming the parameter and the text that is not a number."""
    if canonical_name(name) in _STRING_PARAMETERS:
        return [s.strip() for s in text.split(",") if s.strip()]

    def number(part: str, what: str = "a number") -> float:
        try:
            return float(part)
        except ValueError:
            raise ValueError(f"{name}={text}: {part.strip()!r} is not {what}") from None

    if text.count(":") == 2:
        start, stop, num = text.split(":")
        count = number(num, "a whole number of values")
        if not count.is_integer() or count < 1:
            raise ValueError(f"{name}={text}: the number of values must be a whole number >= 1, "
                             f"got {num.strip()!r}")
        return list(np.linspace(number(start), number(stop), int(count)))
    if ":" in text:
        raise ValueError(f"{name}={text}: a range is start:stop:num (three fields)")
    return [number(s) for s in text.split(",") if s.strip()]


def _name_value(text: str) -> tuple[str, str]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUES, got {text!r}")
    name, value = text.split("=", 1)
    return name.strip(), value.strip()


def _names_help() -> str:
    spelled = {name: [a for a, c in ALIASES.items() if c == name] for name in SWEEP_PARAMETERS}
    return "; ".join(f"{name} (default {SWEEP_PARAMETERS[name]!r}"
                     + (f", alias {', '.join(spelled[name])}" if spelled[name] else "")
                     + (", sweep only" if name in _SWEEP_ONLY else "") + ")" for name in SWEEP_PARAMETERS)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sweep", description="Full-grid parameter sweep of the FTRM batch simulator; writes a "
        "tidy CSV (one row per run: all parameters, peak, RMS, settled peak, margins). Parameters, "
        "named and defaulted as the sim node's (docs/sweep.md): " + _names_help() + ".")
    parser.add_argument("--grid", action="append", type=_name_value, default=[], metavar="NAME=VALUES",
                        help="a swept parameter: comma list (model.forcing=corrected,paper) or "
                        "start:stop:num (disturbance.frequency=0:20:41); repeat for a full grid")
    parser.add_argument("--set", action="append", type=_name_value, default=[], metavar="NAME=VALUE",
                        help="a fixed parameter value (default: the node's default)")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated time per run [s]")
    parser.add_argument("--dt", type=float, default=DEFAULT_DT, help="time step [s] (default: sim.dt)")
    parser.add_argument("--settle-time", type=float, default=None,
                        help="start of the settled window [s] (default duration/2)")
    parser.add_argument("--allowable-amplitude", type=float, default=DEFAULT_ALLOWABLE_AMPLITUDE,
                        help="W* of the margin columns [m] (default: stability.tolerance, "
                        f"{DEFAULT_ALLOWABLE_AMPLITUDE:g} m)")
    parser.add_argument("--backend", choices=BACKENDS, default=None,
                        help="processes (default), serial, or dask (a local cluster unless --scheduler)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run on the Dask cluster of this scheduler, e.g. tcp://127.0.0.1:8786 "
                        "(implies --backend dask)")
    parser.add_argument("--connect-timeout", type=float, default=5.0, metavar="SECONDS",
                        help="how long to try to reach --scheduler (default 5 s)")
    parser.add_argument("--chunk-size", type=int, default=None)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--out", default="-", help="CSV file, or - for stdout")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def _grid_and_fixed(args: argparse.Namespace) -> tuple[dict[str, list[Any]], dict[str, Any]]:
    """--grid and --set as canonical name → values / value; ``ValueError`` naming the option."""
    grid: dict[str, list[Any]] = {}
    fixed: dict[str, Any] = {}
    for option, pairs, target in (("--grid", args.grid, grid), ("--set", args.set, fixed)):
        for name, value in pairs:
            key = canonical_name(name)
            if key in target:
                raise ValueError(f"{option} {name} is given twice" + ("" if key == name else f" (as {key})"))
            try:
                values = parse_values(name, value)
            except ValueError as exc:
                raise ValueError(f"{option} {exc}") from None
            if option == "--set" and len(values) != 1:
                raise ValueError(f"--set {name}={value}: a fixed parameter takes one value, got "
                                 f"{len(values)} (use --grid to sweep it)")
            target[key] = values if option == "--grid" else values[0]
    return grid, fixed


def connect(address: str, timeout: float = 5.0):
    """A ``dask.distributed.Client`` of the running scheduler at ``address``; ``ValueError`` (one
    line naming the address) when it cannot be reached within ``timeout`` seconds."""
    try:
        from dask.distributed import Client
    except ImportError as exc:
        raise ImportError("--scheduler needs dask.distributed (pip install 'dask[distributed]')") from exc
    try:
        return Client(address, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise ValueError(f"cannot reach the Dask scheduler at {address} within {timeout:g} s: {reason}") from None


def _check_cli(args: argparse.Namespace) -> str:
    """The options' own errors (``ValueError`` naming the option); returns the backend."""
    try:
        check_settings(args.duration, args.dt, args.settle_time, args.allowable_amplitude)
    except ParameterError as exc:
        raise ValueError(f"--{exc.name.replace('_', '-')} {exc.value!r}: {exc.allowed}") from None
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.scheduler is not None:
        if args.backend not in (None, "dask"):
            raise ValueError(f"--scheduler runs on a Dask cluster: it cannot go with --backend {args.backend}")
        if not args.connect_timeout > 0:
            raise ValueError(f"--connect-timeout must be > 0 s, got {args.connect_timeout}")
        return "dask"
    return args.backend or "processes"


def main(argv: Sequence[str] | None = None) -> int:
    """``sweep --grid disturbance.frequency=0:20:41 --grid disturbance.amplitude=0.001,0.003 --out sweep.csv``."""
    args = _parser().parse_args(argv)
    single_threaded_blas()  # a program of its own: one BLAS thread, as in the workers
    created = False  # the output file did not exist before: remove it when nothing is written
    try:
        grid, fixed = _grid_and_fixed(args)
        check_values(grid, fixed)
        backend = _check_cli(args)
        if args.out != "-":  # fail before the runs, not after them (and truncate nothing yet)
            exists = os.path.lexists(args.out)
            try:
                with open(args.out, "a", encoding="utf-8"):
                    created = not exists
            except OSError as exc:
                raise ValueError(f"cannot write {args.out}: {exc.strerror or exc}") from None
        with contextlib.ExitStack() as stack:
            client = None
            if args.scheduler is not None:
                client = stack.enter_context(connect(args.scheduler, args.connect_timeout))
            table = sweep(grid, args.duration, args.dt, fixed=fixed, settle_time=args.settle_time,
                          allowable_amplitude=args.allowable_amplitude, backend=backend,
                          chunk_size=args.chunk_size, max_workers=args.workers, client=client,
                          progress=not args.quiet)
        if args.out == "-":
            table.to_csv(sys.stdout)
        else:
            try:
                table.to_csv(args.out)
            except OSError as exc:
                raise ValueError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    except (ValueError, ImportError) as exc:
        if created:
            os.unlink(args.out)
        print(f"sweep: error: {exc}", file=sys.stderr)
        return 2
    if not args.quiet:
        failed = sum(1 for r in table.rows if r["error"])
        where = f" on {args.scheduler}" if args.scheduler else ""
        print(f"sweep: {len(table)} runs in {table.elapsed:.2f} s ({table.meta['backend']}{where}, "
              f"{table.meta['chunks']} chunks){f', {failed} failed' if failed else ''}",
              file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
