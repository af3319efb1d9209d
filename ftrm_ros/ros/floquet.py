"""The `sim` node's ``stability/floquet``: Floquet margins computed off the physics thread.

Without a periodic axial load the margins are closed-form (the modes' decay rates, no tongue) and
ready at once. With one (the disturbance shakes the carriage along the arm), the tongue search of
``ftrm_ros.sim.floquet_margins`` takes from a tenth of a second to a few seconds of numpy work
that would hold the GIL against the 1 kHz loop, so it runs in a worker process (spawned: the
node's DDS threads are never forked). The node asks again on every change that can move the
margins (disturbance, stability, reset) and takes the newest answer at a step boundary; an answer
to an older request is dropped.
"""
from __future__ import annotations

import concurrent.futures
import multiprocessing

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from ftrm_ros.ros.messages import multiarray
from ftrm_ros.sim.floquet_margins import QUANTITIES, floquet_of_config, needs_search
from ftrm_ros.sim.geometry import geometry


def floquet_wanted(config: dict) -> bool:
    """Whether a configuration has ``stability/floquet`` and the Floquet statuses: any but the
    paper's (one joint, one plane, no axial load), whose outputs stay exactly as they were."""
    geo = geometry(config)
    return geo.axial_loaded or len(geo.planes) > 1 or geo.joints != ("stage",)


class FloquetMonitor:
    """Requests and results of the Floquet margins of the engine's configuration."""

    def __init__(self):
        self._pool: concurrent.futures.Executor | None = None
        self._future = None
        self._asked = 0          # the number of the newest request
        self._pending = None     # (request number, result) ready, not yet taken
        self.result = None       # the newest result taken (list of PlaneFloquet), None while computing
        self.error: str = ""

    def request(self, engine) -> None:
        """Margins for the engine's current configuration: at once when cheap, else in the worker."""
        self._asked += 1
        self.result = None
        if not needs_search(engine.config, engine.geometry):
            self._pending = (self._asked, engine.floquet())
            return
        if self._pool is None:
            self._pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=1, mp_context=multiprocessing.get_context("spawn"))
        number = self._asked
        future = self._pool.submit(floquet_of_config, dict(engine.config))
        future.add_done_callback(lambda f: self._done(number, f))
        self._future = future

    def _done(self, number: int, future) -> None:
        if future.cancelled():
            return
        err = future.exception()
        if err is not None:
            self.error = f"{type(err).__name__}: {err}"
            return
        self._pending = (number, future.result())

    def take(self):
        """The newest result if one arrived since the last call (else None); older answers are dropped."""
        pending = self._pending
        if pending is None:
            return None
        self._pending = None
        number, result = pending
        if number != self._asked:
            return None
        self.result = result
        return result

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None


def message(result) -> object:
    """``stability/floquet``: per plane (thickness, then width) the largest exponent μ [1/s] and the
    tongue margin [rad/s], dims ``plane`` × ``exponent,tongue_margin``."""
    values = np.array([[p.exponent, p.margin] for p in result], dtype=float)
    dims = (("plane", len(result), 2 * len(result)), (",".join(QUANTITIES), 2, 2))
    return multiarray(values.ravel(), dims=dims)


def statuses(prefix: str, result, error: str) -> list[DiagnosticStatus]:
    """One status per plane: ERROR inside a tongue (μ > 0 or margin < 0), OK outside; while the
    search runs, OK "computing"."""
    if result is None:
        level = DiagnosticStatus.WARN if error else DiagnosticStatus.OK
        text = f"Floquet margins failed: {error}" if error else "Floquet margins: computing"
        return [DiagnosticStatus(level=level, name=f"{prefix}: floquet", message=text, hardware_id="ftrm_ros")]
    out = []
    for p in result:
        inside = p.exponent > 1e-9 or p.margin < 0
        st = DiagnosticStatus(name=f"{prefix}: floquet {p.plane}", hardware_id="ftrm_ros")
        st.level = DiagnosticStatus.ERROR if inside else DiagnosticStatus.OK
        st.message = (f"inside an instability tongue: vibration grows like exp({p.exponent:.4g} t)" if inside
                      else "outside every instability tongue" if p.margin != float("inf")
                      else "no instability tongue near the disturbance frequency")
        st.values = [KeyValue(key="exponent [1/s]", value=f"{p.exponent:.6g}"),
                     KeyValue(key="tongue_margin [rad/s]", value=f"{p.margin:.6g}"),
                     KeyValue(key="modes", value=str(p.modes))]
        out.append(st)
    return out
