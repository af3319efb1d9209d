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
import signal
import threading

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
    """Requests and results of the Floquet margins of the engine's configuration.

    ``request`` and ``take`` run on the physics thread, ``_done`` on the pool's; a lock hands the
    result over. A newer request cancels an older one still waiting for the worker; a worker that
    died is replaced once per request (its failure is reported in ``error`` and on /diagnostics).
    """

    def __init__(self):
        self._pool: concurrent.futures.Executor | None = None
        self._future = None
        self._lock = threading.Lock()
        self._asked = 0          # the number of the newest request
        self._pending = None     # (request number, result) ready, not yet taken
        self.result = None       # the newest result taken (list of PlaneFloquet), None while computing
        self.error: str = ""

    def _submit(self, config: dict):
        if self._pool is None:  # the worker ignores SIGINT: a Ctrl-C to the group stops the node, not it
            self._pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                initializer=signal.signal, initargs=(signal.SIGINT, signal.SIG_IGN))
        return self._pool.submit(floquet_of_config, config)

    def request(self, engine) -> None:
        """Margins for the engine's current configuration: at once when cheap, else in the worker."""
        with self._lock:
            self._asked += 1
            number = self._asked
            self.result, self.error, self._pending = None, "", None
        if self._future is not None:
            self._future.cancel()  # superseded (a no-op once it runs; its answer is dropped)
        if not needs_search(engine.config, engine.geometry):
            with self._lock:
                self._pending = (number, engine.floquet())
            return
        config = dict(engine.config)
        try:
            future = self._submit(config)
        except (concurrent.futures.BrokenExecutor, RuntimeError, OSError):
            self._pool = None  # the worker died (or could not start): a new one, once
            try:
                future = self._submit(config)
            except (concurrent.futures.BrokenExecutor, RuntimeError, OSError) as err:
                self.error = f"cannot start the Floquet worker: {type(err).__name__}: {err}"
                return
        future.add_done_callback(lambda f: self._done(number, f))
        self._future = future

    def _done(self, number: int, future) -> None:
        if future.cancelled():
            return
        err = future.exception()
        with self._lock:
            if number != self._asked:
                return
            if err is not None:
                self.error = f"{type(err).__name__}: {err}"
            else:
                self._pending = (number, future.result())

    @property
    def ready(self) -> bool:
        """Whether ``take`` may have a result (a cheap check without the lock)."""
        return self._pending is not None

    def take(self):
        """The newest result if one arrived since the last call (else None); older answers are dropped."""
        with self._lock:
            pending, self._pending = self._pending, None
            if pending is None or pending[0] != self._asked:
                return None
            self.result = pending[1]
            return self.result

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
