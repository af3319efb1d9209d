"""The `sim` node's ``/diagnostics``: one status per mode (the resonance margins) and one for the
simulator (loop health), named after the node's fully qualified name so that two namespaced sims
never collide (``/arm1/ftrm_sim: mode 1``, ``/arm1/ftrm_sim: simulator``).

The simulator status must not flap on a healthy loop. A wake-up a few milliseconds late on a busy
machine is caught up by the next block (deterministic stepping), so late wake-ups are counted
(``step_overruns``) but are not a warning by themselves; "falling behind real time" means real
time was actually lost (the loop fell more than ``MAX_CATCH_UP_S`` behind and re-anchored) or the
loop is more than ``BEHIND_S`` behind its schedule at the report (wall time against the wall time
at which the reported step was due). A
condition, once seen, holds its warning for ``HOLD_REPORTS`` reports in all, the one it was seen
in included (hysteresis), so an intermittent fault shows as one steady WARN instead of alternating
OK/WARN. While paused the loop cannot be late: a held "falling behind" ends with the pause.
"""
from __future__ import annotations

from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ftrm_ros.ros.messages import stamp

LEVEL = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN, "ERROR": DiagnosticStatus.ERROR}
#: Behind schedule by more than this at a report [s]: falling behind (a fifth of the catch-up limit).
BEHIND_S = 0.05
#: A condition keeps its warning for this many reports, the one it was last seen in included.
HOLD_REPORTS = 3
_MODE_TEXT = {"OK": "outside the resonance band", "WARN": "near the resonance band",
              "ERROR": "inside the resonance band"}


@dataclass
class Sample:
    """The node's counters at one report (cumulative since start-up)."""
    lag_s: float             # wall time past the reported step's due time (0 as fast as possible)
    paused: bool
    lost_real_time_s: float
    dropped_publications: int
    failed_publications: int
    large_deflection: bool
    last_error: str = ""
    buckled_steps: int = 0   # steps that ended with the arm compressed at or past its buckling load
    buckling_load: float = float("inf")  # [m/s²]


class Health:
    """Reasons for a WARN of the simulator status, with a hold of ``HOLD_REPORTS`` reports.

    ``update`` is called once a report with the node's cumulative counters and returns the
    reasons to show now (empty: OK)."""

    def __init__(self):
        # Counters start at zero: what happened before the first report is reported in it.
        self._last = Sample(lag_s=0.0, paused=False, lost_real_time_s=0.0, dropped_publications=0,
                            failed_publications=0, large_deflection=False)
        self._hold: dict[str, int] = {}  # reason key -> reports left
        self._texts: dict[str, str] = {}  # reason key -> its latest wording

    def _seen(self, sample: Sample) -> dict[str, str]:
        last = self._last
        seen = {}
        if sample.large_deflection:
            seen["large"] = "tip deflection above 3 % of L: past linear theory"
        if sample.buckled_steps > last.buckled_steps:
            seen["buckled"] = (f"arm compressed at or past its buckling load ({sample.buckling_load:.4g} m/s^2 along it) "
                               f"for {sample.buckled_steps - last.buckled_steps} steps: the linear model diverges there")
        behind = sample.lost_real_time_s > last.lost_real_time_s or (not sample.paused and sample.lag_s > BEHIND_S)
        if behind:
            seen["late"] = "falling behind real time"
        if sample.dropped_publications > last.dropped_publications:
            seen["shed"] = "publishing slower than the loop (middleware stalled): oldest messages dropped"
        if sample.failed_publications > last.failed_publications:
            seen["failed"] = f"publishing failed: {sample.last_error}"
        return seen

    def update(self, sample: Sample) -> list[str]:
        seen = self._seen(sample)
        self._last = sample
        if sample.paused:
            self._hold.pop("late", None)
        for key, text in seen.items():
            self._hold[key] = HOLD_REPORTS if key != "large" else 1  # a deflection is a state, not an event
            self._texts[key] = text
        reasons = [self._texts[key] for key in ("large", "buckled", "late", "shed", "failed")
                   if self._hold.get(key, 0) > 0]
        for key in list(self._hold):
            self._hold[key] -= 1
        return reasons


def mode_statuses(prefix: str, margins, tolerance: float) -> list[DiagnosticStatus]:
    """One status per mode: OK outside the band, WARN near it, ERROR inside (``Margins.status``)."""
    statuses = []
    for n, level in enumerate(margins.status(tolerance)):
        st = DiagnosticStatus(level=LEVEL[level], name=f"{prefix}: mode {n + 1}", hardware_id=prefix,
                              message=_MODE_TEXT[level])
        st.values = [KeyValue(key=k, value=f"{v:.6g}") for k, v in (
            ("omega_n [rad/s]", margins.omega[n]), ("detuning [rad/s]", margins.detuning[n]),
            ("band_half_width [rad/s]", margins.half_width[n]), ("margin [rad/s]", margins.margin[n]),
            ("amplification", margins.amplification[n]),
            ("predicted_amplitude [m]", margins.predicted_amplitude[n]))]
        st.values.append(KeyValue(key="criterion", value=margins.criterion))
        statuses.append(st)
    return statuses


def simulator_status(prefix: str, reasons: list[str], paused: bool, values: dict[str, str]) -> DiagnosticStatus:
    """The loop's status: WARN with the reasons, else OK ("paused" or "running")."""
    st = DiagnosticStatus(name=f"{prefix}: simulator", hardware_id=prefix,
                          level=DiagnosticStatus.WARN if reasons else DiagnosticStatus.OK)
    st.message = "; ".join(reasons) or ("paused" if paused else "running")
    st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
    return st


def array(now_ns: int, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
    msg = DiagnosticArray(status=statuses)
    msg.header.stamp = stamp(now_ns)
    return msg
