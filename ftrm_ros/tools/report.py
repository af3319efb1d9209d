"""``ros2 run ftrm_ros report FILE.mcap``: plots, a CSV and a text summary of a recorded run.

Usage::

    report FILE.mcap [--out DIR] [--settle S]

Needs no ROS graph (no ``rclpy.init``): messages are decoded with ``mcap_ros2``'s
``DecoderFactory`` from the schemas stored in the file, so the file alone is enough. Works on a
truncated recording too (a run killed before it closed its file): it reports what is readable
and says so. Writes, into DIR (default: the recording's folder), for a file ``NAME.mcap``:

- ``NAME_report.png``: tip deflection w(L,t), stage position s(t), the per-mode stability margins
  over time (``/stability/margins``, negative = inside the resonance band) and the amplitude
  spectrum of w with every natural frequency ω_n and the disturbance frequency ε marked;
- ``NAME_series.csv``: one row per recorded stamp of the high-rate streams, columns
  ``t_s`` (the header stamp, exact to the ns), ``tip_deflection_m`` (``/tip/deflection``
  vector.y; in three axes the component along ``beam.thickness_axis``), ``tip_position_m``
  (``/tip/position`` point.y, s + w; likewise), ``stage_position_m`` (the first joint),
  ``stage_velocity_m_s``, ``drive_force_N`` (``/joint_states`` position, velocity, effort);
  values as recorded (shortest round-trip decimal), an empty field where a stream has no sample;
- ``NAME_summary.txt`` (also printed): peak and RMS tip deflection, the peak after the settling
  window (first S seconds left out, ``--settle``, default 1 s), the dominant frequency of w, the
  margins, and the run's metadata: parameters, changes and resets, duration, message counts per
  topic (and recorder drops, from gaps in the per-topic sequence numbers), truncated or not.

The spectrum: w on a uniform grid (the recorded stamps if they are uniform; otherwise linear
interpolation at their median spacing, which the summary mentions), mean removed, periodic Hann
window, amplitude-correct scaling 2|X_k| / Σ w_n (a sinusoid of amplitude A on a bin reads A);
the dominant frequency is the highest bin above 0 Hz refined by parabolic interpolation of the
log amplitude (its uncertainty is well below the bin spacing 1/(N dt), which is also reported).

ω_n are computed from the recorded parameters with :func:`ftrm_ros.model.modes.build_modal_model`
(the parameters in effect at the end of the run: the ``ftrm_ros.sim.parameters`` record, plus the
recorded changes, beam/model ones only after a recorded reset), checked against the values the
node published in ``/diagnostics`` when present (which are used if the parameters are missing).

Damaged files. A chunk that fails its CRC or does not decompress (a flipped bit) is left out and
the report is made of the rest; the summary says DAMAGED and lists every chunk left out with its
log times and the messages lost per topic (from the file's message indexes), the plot's title
says so too, and the per-topic sequence gaps those messages leave are not counted as recorder
drops. A file whose footer or summary is cut off or damaged is read as a stream; when its data
section is complete the summary says so (nothing is lost), else it is TRUNCATED as above. A bag
folder is read when it holds one recording (see ``ftrm_ros.bag.reader.resolve_recording_path``).

Exit status 0, or 2 with one line on stderr (missing/foreign/non-ROS 2 file, a folder without
exactly one recording, no tip deflection in it, output folder not writable).
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftrm_ros.bag.reader import DamagedChunk, McapRecording, RecordingFileError, recorded_parameters
from ftrm_ros.ros.topics import role_of

PROG = "report"
DEFAULT_SETTLE_S = 1.0
CSV_COLUMNS = ("t_s", "tip_deflection_m", "tip_position_m", "stage_position_m", "stage_velocity_m_s",
               "drive_force_N")

_BEAM_KEYS = ("beam.length", "beam.width", "beam.thickness", "beam.youngs_modulus", "beam.density",
              "beam.tip_mass", "beam.damping_ratio", "model.num_modes", "model.forcing")


class ReportError(Exception):
    """Nothing to report, or outputs cannot be written: one line, exit status 2."""


@dataclass
class Spectrum:
    frequency_hz: np.ndarray
    amplitude: np.ndarray
    dt: float
    samples: int
    resampled: bool
    dominant_hz: float
    dominant_amplitude: float

    @property
    def resolution_hz(self) -> float:
        return 1.0 / (self.samples * self.dt)


@dataclass
class RunReport:
    """Everything the outputs are made of (see :func:`analyse`)."""

    path: Path
    truncated: bool
    tail_error: str | None
    library: str
    profile: str
    # high-rate series, one entry per stamp (NaN where a stream has no sample)
    stamps_ns: np.ndarray
    columns: dict[str, np.ndarray]
    # per-topic bookkeeping
    counts: dict[str, int]
    dropped: dict[str, int]
    first_log_ns: int | None
    last_log_ns: int | None
    # margins over time
    margins_t: np.ndarray
    margins: np.ndarray  # (samples, modes), NaN-padded
    # parameters
    parameters: dict[str, Any] | None
    parameters_source: str
    final_parameters: dict[str, Any] | None
    changes: list[tuple[float, str, Any]]
    resets: list[float]
    epsilons: list[float]
    omega: np.ndarray | None
    omega_source: str
    diagnostics_omega: np.ndarray | None
    settle_s: float
    spectrum: Spectrum | None = None
    stats: dict[str, Any] = field(default_factory=dict)
    bag_metadata_count: int | None = None
    damaged: list[DamagedChunk] = field(default_factory=list)  # chunks left out
    summary_error: str | None = None  # what is wrong with the file's end (read as a stream)

    @property
    def lost(self) -> int | None:
        """Messages lost in damaged chunks (None: unknown), 0 without damage."""
        counts = [d.lost_count() for d in self.damaged]
        return None if any(c is None for c in counts) else sum(counts)

    @property
    def t(self) -> np.ndarray:
        return self.stamps_ns * 1e-9

    @property
    def w(self) -> np.ndarray:
        return self.columns["tip_deflection_m"]


# --------------------------------------------------------------------------------------------
# Numbers
# --------------------------------------------------------------------------------------------

def amplitude_spectrum(t: np.ndarray, x: np.ndarray) -> Spectrum:
    """One-sided amplitude spectrum of ``x(t)`` (see the module docstring); NaNs are dropped."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    keep = np.isfinite(t) & np.isfinite(x)
    t, x = t[keep], x[keep]
    if t.size < 4:
        raise ValueError("need at least 4 samples for a spectrum")
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not dt > 0:
        raise ValueError("stamps do not increase")
    uniform = bool(np.all(np.abs(steps - dt) <= 1e-6 * dt + 2e-9))
    if uniform:
        xs = x
    else:
        n = int(math.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
        xs = np.interp(t[0] + dt * np.arange(n), t, x)
    n = xs.size
    window = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)  # periodic Hann
    spectrum = np.fft.rfft((xs - xs.mean()) * window)
    amplitude = 2.0 * np.abs(spectrum) / window.sum()
    amplitude[0] *= 0.5
    if n % 2 == 0:
        amplitude[-1] *= 0.5
    freq = np.fft.rfftfreq(n, dt)
    if amplitude.size < 3:
        k, peak_hz = 0, 0.0
    else:
        k = int(np.argmax(amplitude[1:])) + 1
        peak_hz = float(freq[k])
        if 1 <= k < amplitude.size - 1 and np.all(amplitude[k - 1:k + 2] > 0):
            a, b, c = np.log(amplitude[k - 1:k + 2])
            den = a - 2.0 * b + c
            if den < 0:
                peak_hz += float(0.5 * (a - c) / den) * float(freq[1])
    return Spectrum(freq, amplitude, dt, n, not uniform, peak_hz, float(amplitude[k]))


def _parameter_value(value: Any) -> Any:
    """A decoded rcl_interfaces/ParameterValue as a Python value (None when not set or unknown)."""
    from rclpy.parameter import parameter_value_to_python
    try:
        return parameter_value_to_python(value)
    except RuntimeError:  # a type this rclpy does not know
        return None


def natural_frequencies(params: dict[str, Any]) -> np.ndarray:
    """ω_n [rad/s] of the configuration ``params`` (the sim's parameter names; others ignored), as
    its margins and ``/diagnostics`` take them: the thickness plane's modes, under the constant
    axial load of an arm that carries one (docs/axial.md "Transverse margins under an axial load")."""
    from ftrm_ros.sim.engine import Engine
    from ftrm_ros.sim.parameters import SPEC_BY_NAME
    return Engine({k: v for k, v in params.items() if k in SPEC_BY_NAME}).margins.omega


def _applies(name: str) -> str:
    from ftrm_ros.sim.parameters import SPEC_BY_NAME
    spec = SPEC_BY_NAME.get(name)
    return spec.applies if spec is not None else "live"


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------

class _Decoders:
    def __init__(self, recording: McapRecording):
        from mcap_ros2.decoder import DecoderFactory
        self._factory = DecoderFactory()
        self._rec = recording
        self._by_schema: dict[int, Any] = {}

    def decode(self, channel, data: bytes):
        decoder = self._by_schema.get(channel.schema_id)
        if decoder is None:
            decoder = self._factory.decoder_for(channel.message_encoding, self._rec.schema_of(channel))
            if decoder is None:
                raise ValueError(f"cannot decode {channel.topic}")
            self._by_schema[channel.schema_id] = decoder
        return decoder(data)


def _role(recording: McapRecording, channel) -> str | None:
    """The channel's role in the node's topic table (``ftrm_ros.ros.topics``), any namespace."""
    if channel.message_encoding != "cdr":
        return None
    return role_of(channel.topic, recording.type_name(channel))


def _ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _first(values) -> float:
    """The first element of a sequence as a float, NaN for an empty one."""
    return float(values[0]) if len(values) else math.nan


def _diagnostics_omega(msg) -> dict[int, float]:
    """ω_n [rad/s] by mode number from a diagnostic_msgs/DiagnosticArray: the ``omega_n
    [rad/s]`` value of every status named ``...: mode N`` (unparsable ones skipped)."""
    found = {}
    for status in msg.status:
        name = str(status.name)
        if ": mode " in name:
            for kv in status.values:
                if kv.key == "omega_n [rad/s]":
                    try:
                        found[int(name.rsplit(" ", 1)[1])] = float(kv.value)
                    except ValueError:
                        pass
    return found


@dataclass
class _Scan:
    """What one pass over a recording's messages collected (see :func:`_scan`): per-topic
    counts and sequence numbers, log-time range [ns], the series by header stamp [ns], margins
    by log time [s], the last /diagnostics ω_n, parameter events and resets."""

    counts: dict[str, int] = field(default_factory=dict)
    first_sequence: dict[str, int] = field(default_factory=dict)
    last_sequence: dict[str, int] = field(default_factory=dict)
    deflection: dict[int, float] = field(default_factory=dict)
    position: dict[int, float] = field(default_factory=dict)
    joints: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    margins_t: list[float] = field(default_factory=list)
    margins: list[list[float]] = field(default_factory=list)
    diag_omega: dict[int, float] = field(default_factory=dict)
    param_events: list[tuple[int, Any]] = field(default_factory=list)
    resets: list[float] = field(default_factory=list)
    first_log: int | None = None
    last_log: int | None = None
    undecodable: dict[str, str] = field(default_factory=dict)

    def count(self, topic: str, message) -> None:
        """Book one message of ``topic``: its count, sequence number (if set) and log time."""
        self.counts[topic] = self.counts.get(topic, 0) + 1
        if message.sequence:
            self.first_sequence.setdefault(topic, message.sequence)
            self.last_sequence[topic] = message.sequence
        log_time = message.log_time
        self.first_log = log_time if self.first_log is None else min(self.first_log, log_time)
        self.last_log = log_time if self.last_log is None else max(self.last_log, log_time)

    def take(self, role: str, msg, log_time: int) -> None:
        """Keep what the report needs of the decoded message ``msg`` of topic role ``role``
        (``ftrm_ros.ros.topics``), logged at ``log_time`` [ns]; other roles are ignored."""
        if role == "deflection":
            v = msg.vector
            self.deflection[_ns(msg.header.stamp)] = (float(v.x), float(v.y), float(v.z))
        elif role == "position":
            p = msg.point
            self.position[_ns(msg.header.stamp)] = (float(p.x), float(p.y), float(p.z))
        elif role == "joints":
            self.joints[_ns(msg.header.stamp)] = (_first(msg.position), _first(msg.velocity),
                                                  _first(msg.effort))
        elif role == "margins":
            self.margins_t.append(log_time * 1e-9)
            self.margins.append([float(v) for v in msg.data])
        elif role == "diagnostics":
            found = _diagnostics_omega(msg)
            if found:
                self.diag_omega = found
        elif role == "parameters":
            self.param_events.append((log_time, msg))
        elif role == "events":
            if str(msg.data) == "reset":
                self.resets.append(log_time * 1e-9)
                self.param_events.append((log_time, "reset"))


def _scan(rec: McapRecording) -> _Scan:
    """Read every readable message of ``rec`` once, in file order (= causal order), damaged
    chunks skipped. Messages of the node's topics are decoded; one that does not decode is
    noted per topic in ``undecodable`` (first error) and skipped."""
    decoders = _Decoders(rec)
    roles: dict[int, str | None] = {}
    scan = _Scan()
    for channel, message in rec.messages(log_time_order=False, skip_damaged=True):  # file order = causal order
        topic = channel.topic
        scan.count(topic, message)
        role = roles.get(channel.id, False)
        if role is False:
            role = roles[channel.id] = _role(rec, channel)
        if role is None:
            continue
        try:
            msg = decoders.decode(channel, message.data)
        except Exception as exc:  # noqa: BLE001 - a bad message must not end the report
            scan.undecodable.setdefault(topic, f"{type(exc).__name__}: {exc}")
            continue
        scan.take(role, msg, message.log_time)
    return scan


def _no_deflection_error(rec: McapRecording) -> ReportError:
    """The error for a recording without a readable tip deflection (names truncation/damage)."""
    where = "in the readable part of this truncated file" if rec.truncated else \
        (f"in the readable part of this damaged file ({len(rec.damaged)} damaged chunk(s) left out)"
         if rec.damaged else "in the file")
    return ReportError(f"{rec.path}: no tip deflection (geometry_msgs/msg/Vector3Stamped on .../tip/deflection) "
                       f"{where}; nothing to report")


def _thickness_component(params: dict[str, Any] | None) -> tuple[int, float]:
    """(index, sign) of the arm's thickness direction in the recorded vectors: y in the paper's
    configuration, ``beam.thickness_axis`` of a three-axis run (the plane the report shows)."""
    axis = str((params or {}).get("beam.thickness_axis", "+y"))
    axis = axis if axis[:1] in "+-" else "+" + axis
    return ("xyz".index(axis[1]) if len(axis) == 2 and axis[1] in "xyz" else 1), (-1.0 if axis[0] == "-" else 1.0)


def _series(scan: _Scan, params: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The sorted union of the high-rate stamps [ns] and the CSV columns on them (NaN where a
    stream has no sample at a stamp): the tip deflection and position along the arm's thickness
    direction (``_thickness_component``; vector.y and point.y by default)."""
    deflection, position, joints = scan.deflection, scan.position, scan.joints
    stamps = np.array(sorted(set(deflection) | set(position) | set(joints)), dtype=np.int64)
    nan = math.nan
    index, sign = _thickness_component(params)
    none = (nan, nan, nan)
    columns = {
        "tip_deflection_m": np.array([sign * deflection.get(s, none)[index] for s in stamps]),
        "tip_position_m": np.array([position.get(s, none)[index] for s in stamps]),
        "stage_position_m": np.array([joints.get(s, (nan, nan, nan))[0] for s in stamps]),
        "stage_velocity_m_s": np.array([joints.get(s, (nan, nan, nan))[1] for s in stamps]),
        "drive_force_N": np.array([joints.get(s, (nan, nan, nan))[2] for s in stamps]),
    }
    return stamps, columns


def _margin_table(margins_t: list[float], margins: list[list[float]]) -> tuple[np.ndarray, np.ndarray]:
    """Margin times [s] sorted (stable) and the margins as a (samples, modes) array, NaN-padded
    to the longest row."""
    order = np.argsort(np.array(margins_t), kind="stable")
    margins_t = [margins_t[i] for i in order]
    margins = [margins[i] for i in order]
    width = max((len(m) for m in margins), default=0)
    margin_array = np.full((len(margins), width), math.nan)
    for i, row in enumerate(margins):
        margin_array[i, :len(row)] = row
    return np.array(margins_t), margin_array


def _initial_parameters(rec: McapRecording,
                        param_events: list[tuple[int, Any]]) -> tuple[dict[str, Any] | None, str]:
    """The parameters at the start and where they came from: the metadata record, else the
    first /parameter_events message with new_parameters, else (None, "not recorded")."""
    params = recorded_parameters(rec.metadata)
    source = "the ftrm_ros.sim.parameters metadata record"
    if params is None:
        for _, event in param_events:
            if event != "reset" and len(event.new_parameters):
                params = {str(p.name): _parameter_value(p.value) for p in event.new_parameters}
                source = "the first /parameter_events message (new_parameters)"
                break
    if params is None:
        source = "not recorded"
    return params, source


def _parameter_history(params: dict[str, Any] | None, param_events: list[tuple[int, Any]]
                       ) -> tuple[dict[str, Any] | None, list[tuple[float, str, Any]], list[float]]:
    """Replay the parameter changes and resets on ``params``: the final parameters (None when
    the start is unknown; changes that apply at reset wait for the next reset), every change
    (t [s], name, value) and the distinct disturbance frequencies ε [rad/s] in effect over the
    run (with a non-zero amplitude), in order of appearance."""
    changes: list[tuple[float, str, Any]] = []
    final = dict(params) if params is not None else None
    pending: dict[str, Any] = {}
    epsilons: list[float] = []

    def note_epsilon(p):
        if p and p.get("disturbance.amplitude", 0) and p.get("disturbance.frequency") is not None:
            eps = float(p["disturbance.frequency"])
            if eps > 0 and eps not in epsilons:
                epsilons.append(eps)

    note_epsilon(final)
    for log_time, event in param_events:
        if event == "reset":
            if final is not None:
                final.update(pending)
            pending = {}
            continue
        for p in event.changed_parameters:
            name, value = str(p.name), _parameter_value(p.value)
            changes.append((log_time * 1e-9, name, value))
            if final is None:
                continue
            if _applies(name) == "live":
                final[name] = value
            else:
                pending[name] = value
        note_epsilon(final)
    return final, changes, epsilons


def _omegas(params: dict[str, Any] | None, final: dict[str, Any] | None, diag_omega: dict[int, float]
            ) -> tuple[np.ndarray | None, str, np.ndarray | None, np.ndarray | None]:
    """(ω_n, its source, the /diagnostics ω_n, ω_n at the start): ω_n [rad/s] computed from the
    final parameters, else read from /diagnostics; the start's ω_n only when a reset changed
    the beam or model (else None)."""
    omega = None
    omega_source = "unknown (no parameters, no /diagnostics)"
    diagnostics_omega = np.array([diag_omega[k] for k in sorted(diag_omega)]) if diag_omega else None
    if final is not None and all(k in final for k in _BEAM_KEYS[:5]):
        try:
            omega = natural_frequencies(final)
            omega_source = "computed from the recorded parameters (the engine's margins)"
        except Exception as exc:  # noqa: BLE001 - odd parameters: fall back to diagnostics
            omega_source = f"parameters did not build a model ({exc})"
    initial_omega = None
    if omega is not None and params is not None and any(params.get(k) != final.get(k) for k in _BEAM_KEYS):
        try:
            initial_omega = natural_frequencies(params)
        except Exception:  # noqa: BLE001 - informative only
            initial_omega = None
    if omega is None and diagnostics_omega is not None:
        omega, omega_source = diagnostics_omega, "read from /diagnostics (6 significant digits)"
    return omega, omega_source, diagnostics_omega, initial_omega


def _bag_message_count(rec: McapRecording) -> int | None:
    """``message_count`` of the rosbag2 serialized metadata, None when absent or unreadable."""
    bag_count = None
    bag = rec.metadata.get("rosbag2", {}).get("serialized_metadata")
    if bag:
        try:
            import yaml
            bag_count = int(yaml.safe_load(bag).get("message_count"))
        except Exception:  # noqa: BLE001 - informative only
            bag_count = None
    return bag_count


def _recorder_drops(rec: McapRecording, scan: _Scan) -> dict[str, int]:
    """Messages per topic missing from the sequence numbers (last − first + 1 − read − lost in
    damaged chunks), only topics with a gap."""
    lost_per_topic: dict[str, int] = {}
    for damaged in rec.damaged.values():
        for topic, times in (damaged.lost or {}).items():
            lost_per_topic[topic] = lost_per_topic.get(topic, 0) + len(times)
    gaps = {t: scan.last_sequence[t] - scan.first_sequence[t] + 1 - scan.counts[t] - lost_per_topic.get(t, 0)
            for t in scan.last_sequence}
    return {t: n for t, n in gaps.items() if n > 0}


def analyse(path: str | os.PathLike[str], settle_s: float = DEFAULT_SETTLE_S) -> RunReport:
    """Read ``path`` once and compute everything the report shows. Raises RecordingFileError /
    ReportError (one-line messages)."""
    rec = McapRecording(path)
    rec.require_ros2()
    scan = _scan(rec)
    if not scan.deflection:
        raise _no_deflection_error(rec)
    # Parameters: the metadata record, else the first event's new_parameters; then changes.
    params, source = _initial_parameters(rec, scan.param_events)
    stamps, columns = _series(scan, params)
    margins_t, margin_array = _margin_table(scan.margins_t, scan.margins)
    final, changes, epsilons = _parameter_history(params, scan.param_events)
    omega, omega_source, diagnostics_omega, initial_omega = _omegas(params, final, scan.diag_omega)
    bag_count = _bag_message_count(rec)
    report = RunReport(
        path=rec.path, truncated=rec.truncated, tail_error=rec.tail_error, library=rec.header.library,
        profile=rec.header.profile, stamps_ns=stamps, columns=columns, counts=scan.counts,
        dropped=_recorder_drops(rec, scan),
        first_log_ns=scan.first_log, last_log_ns=scan.last_log, margins_t=margins_t, margins=margin_array,
        parameters=params, parameters_source=source, final_parameters=final, changes=changes,
        resets=scan.resets, epsilons=epsilons, omega=omega, omega_source=omega_source,
        diagnostics_omega=diagnostics_omega, settle_s=float(settle_s), bag_metadata_count=bag_count,
        damaged=sorted(rec.damaged.values(), key=lambda d: d.offset), summary_error=rec.summary_error)
    report.stats["undecodable"] = scan.undecodable
    report.stats["initial_omega"] = initial_omega
    _statistics(report)
    return report


def _statistics(r: RunReport) -> None:
    t, w = r.t, r.w
    ok = np.isfinite(w)
    tw, ww = t[ok], w[ok]
    k = int(np.argmax(np.abs(ww)))
    r.stats.update(peak=float(abs(ww[k])), peak_t=float(tw[k]), rms=float(np.sqrt(np.mean(ww**2))),
                   final=float(ww[-1]), samples=int(ww.size), t0=float(tw[0]), t1=float(tw[-1]))
    after = tw >= tw[0] + r.settle_s
    if np.any(after):
        j = int(np.argmax(np.abs(ww[after])))
        r.stats.update(settled_peak=float(abs(ww[after][j])), settled_peak_t=float(tw[after][j]))
    try:
        r.spectrum = amplitude_spectrum(tw, ww)
    except ValueError as exc:
        r.stats["spectrum_error"] = str(exc)
    force = r.columns["drive_force_N"]
    if np.any(np.isfinite(force)):
        r.stats["peak_force"] = float(np.nanmax(np.abs(force)))
    stage = r.columns["stage_position_m"]
    if np.any(np.isfinite(stage)):
        r.stats["stage_final"] = float(stage[np.isfinite(stage)][-1])
        r.stats["stage_travel"] = float(np.nanmax(stage) - np.nanmin(stage))
        r.stats["stage_peak_speed"] = float(np.nanmax(np.abs(r.columns["stage_velocity_m_s"])))


# --------------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------------

def _mm(x: float) -> str:
    return f"{x * 1e3:.4f} mm"


def _file_state_lines(r: RunReport) -> list[str]:
    """The summary's lines on the file itself: complete, truncated, damaged (each damaged chunk
    described) or with a damaged end, and a note on a tail error."""
    lines = []
    if r.truncated:
        lines.append(f"file: {r.path} -- TRUNCATED (the recording did not finish: no summary/footer); "
                     f"reported its readable part, up to log time {r.last_log_ns * 1e-9:.3f} s"
                     + (f"; reading stopped: {r.tail_error}" if r.tail_error else ""))
    elif r.damaged:
        lost = r.lost
        lines.append(f"file: {r.path} -- DAMAGED: {len(r.damaged)} chunk(s) unreadable and left out, "
                     + ("an unknown number of" if lost is None else str(lost))
                     + " messages lost; reported the rest")
    elif r.summary_error:
        lines.append(f"file: {r.path} (data section complete, nothing lost; the end of the file is "
                     f"damaged or missing: {r.summary_error}; read as a stream)")
    else:
        lines.append(f"file: {r.path} (complete)")
    for damaged in r.damaged:
        lines.append(f"  damaged {damaged.describe()}")
    if r.damaged and r.truncated:
        lines.append("  (and the file is truncated: see above)")
    elif r.damaged and r.summary_error:
        lines.append(f"  the end of the file is damaged or missing too ({r.summary_error}): read as a "
                     "stream, the data section is complete apart from the chunks above")
    if r.tail_error and not r.truncated:
        lines.append(f"note: {r.tail_error}")
    return lines


def _contents_lines(r: RunReport) -> list[str]:
    """The summary's lines on what was recorded: writer, log-time range, messages per topic,
    recorder drops and topics that did not decode."""
    lines = [f"recorded by: {r.library or '?'} (profile {r.profile})"]
    total = sum(r.counts.values())
    duration = (r.last_log_ns - r.first_log_ns) * 1e-9 if r.first_log_ns is not None else 0.0
    lines.append(f"simulation time: {r.first_log_ns * 1e-9:.3f} to {r.last_log_ns * 1e-9:.3f} s "
                 f"(duration {duration:.3f} s); {total} messages read"
                 + (f" (bag metadata: {r.bag_metadata_count})" if r.bag_metadata_count is not None else ""))
    lines.append("messages per topic:")
    width = max(len(t) for t in r.counts) if r.counts else 0
    for topic in sorted(r.counts):
        lines.append(f"  {topic:<{width}}  {r.counts[topic]}")
    lines.append("recorder drops (gaps in sequence numbers): " + (
        ", ".join(f"{t}: {n}" for t, n in sorted(r.dropped.items())) if r.dropped else "none"))
    if r.stats.get("undecodable"):
        lines.append("could not decode: " + "; ".join(f"{t} ({e})" for t, e in r.stats["undecodable"].items()))
    return lines


def _deflection_lines(r: RunReport) -> list[str]:
    """The summary's lines on the tip deflection: peak (also as % of L when known), RMS, final
    value and the peak after the settling window."""
    s = r.stats
    length = (r.final_parameters or {}).get("beam.length")
    lines = [f"tip deflection w(L) ({s['samples']} samples, t = {s['t0']:.3f} to {s['t1']:.3f} s):"]
    lines.append(f"  peak |w|: {_mm(s['peak'])} at t = {s['peak_t']:.3f} s"
                 + (f" ({100 * s['peak'] / length:.2f} % of L = {length:g} m)" if length else ""))
    lines.append(f"  RMS w: {_mm(s['rms'])}; final w: {s['final'] * 1e3:+.4f} mm")
    if "settled_peak" in s:
        lines.append(f"  peak |w| after the {r.settle_s:g} s settling window: {_mm(s['settled_peak'])} "
                     f"at t = {s['settled_peak_t']:.3f} s")
    else:
        lines.append(f"  peak |w| after the {r.settle_s:g} s settling window: n/a (the run is shorter)")
    return lines


def _spectrum_lines(r: RunReport) -> list[str]:
    """The summary's lines on the spectrum of w and the disturbance frequencies ε."""
    sp = r.spectrum
    if sp is not None:
        lines = [f"spectrum of w (Hann window, {sp.samples} samples at dt = {sp.dt:g} s"
                 + (", resampled to a uniform grid" if sp.resampled else "")
                 + f"; resolution {sp.resolution_hz:.4f} Hz = {2 * math.pi * sp.resolution_hz:.4f} rad/s):"]
        lines.append(f"  dominant frequency: {sp.dominant_hz:.4f} Hz = {2 * math.pi * sp.dominant_hz:.4f} rad/s "
                     f"(amplitude {_mm(sp.dominant_amplitude)})")
    else:
        lines = [f"spectrum of w: n/a ({r.stats.get('spectrum_error', 'too few samples')})"]
    if r.epsilons:
        lines.append("  disturbance frequency eps: " + ", ".join(
            f"{e:g} rad/s ({e / (2 * math.pi):.4f} Hz)" for e in r.epsilons))
    return lines


def _omega_lines(r: RunReport) -> list[str]:
    """The summary's lines on the natural frequencies ω_n: their source, those before a reset
    that changed them, those above the samples' Nyquist frequency, and whether /diagnostics
    agrees (rtol 1e-5)."""
    if r.omega is None:
        return [f"  natural frequencies: {r.omega_source}"]
    sp = r.spectrum
    lines = ["  natural frequencies omega_n [rad/s]: " + ", ".join(f"{o:.4f}" for o in r.omega)
             + f" ({r.omega_source})"]
    if r.stats.get("initial_omega") is not None:
        lines.append("  before the reset that changed the beam/model: " + ", ".join(
            f"{o:.4f}" for o in r.stats["initial_omega"]))
    if sp is not None:
        nyquist = math.pi / sp.dt
        above = [f"omega_{n} = {o:.4g}" for n, o in enumerate(r.omega, start=1) if o > nyquist]
        if above:
            lines.append(f"  above the Nyquist frequency {nyquist:.4g} rad/s of the samples (seen aliased): "
                         + ", ".join(above))
    if r.diagnostics_omega is not None and r.omega is not r.diagnostics_omega:
        n = min(r.omega.size, r.diagnostics_omega.size)
        agree = np.allclose(r.omega[:n], r.diagnostics_omega[:n], rtol=1e-5, atol=0)
        lines.append("  /diagnostics omega_n: " + ", ".join(f"{o:g}" for o in r.diagnostics_omega)
                     + (" (agree)" if agree and n == r.omega.size else " (DIFFER)"))
    return lines


def _stage_and_margin_lines(r: RunReport) -> list[str]:
    """The summary's lines on the stage (when recorded) and the stability margins: the last
    recorded ones and the minimum over the run, per mode."""
    s = r.stats
    lines = []
    if "stage_final" in s:
        lines.append(f"stage: final position {s['stage_final']:.6g} m, travel {s['stage_travel']:.6g} m, "
                     f"peak speed {s['stage_peak_speed']:.6g} m/s"
                     + (f"; peak drive force {s['peak_force']:.6g} N" if "peak_force" in s else ""))
    if r.margins.size:
        last = r.margins[-1]
        worst = np.nanmin(r.margins, axis=0)
        lines.append(f"stability margins [rad/s] (last recorded, t = {r.margins_t[-1]:.3f} s; "
                     "negative = inside the resonance band):")
        for n, (m, lo) in enumerate(zip(last, worst), start=1):
            state = "INSIDE the band" if m < 0 else "outside"
            lines.append(f"  mode {n}: {m:+.4f} ({state}); minimum over the run {lo:+.4f}")
    else:
        lines.append("stability margins: none recorded")
    return lines


def _parameter_lines(r: RunReport, outputs: dict[str, Path] | None) -> list[str]:
    """The summary's lines on the parameters at start, their changes, the resets and (when
    given) the output files."""
    lines = [f"parameters at start (from {r.parameters_source}):"]
    for name, value in (r.parameters or {}).items():
        lines.append(f"  {name} = {value!r}" if isinstance(value, str) else f"  {name} = {value}")
    lines.append("parameter changes:" + (" none" if not r.changes else ""))
    for t, name, value in r.changes:
        lines.append(f"  t = {t:.3f} s: {name} := {value!r}")
    lines.append("resets: " + (", ".join(f"t = {t:.3f} s" for t in r.resets) if r.resets else "none"))
    if outputs:
        lines.append("outputs: " + ", ".join(str(p) for p in outputs.values()))
    return lines


def summary_text(r: RunReport, outputs: dict[str, Path] | None = None) -> str:
    """The plain-text summary of ``r`` (what ``report`` prints and writes to ``*_summary.txt``),
    newline-terminated; ``outputs`` (the written files) are listed last when given."""
    return "\n".join([
        f"ftrm_ros report: {r.path.name}",
        *_file_state_lines(r),
        *_contents_lines(r),
        *_deflection_lines(r),
        *_spectrum_lines(r),
        *_omega_lines(r),
        *_stage_and_margin_lines(r),
        *_parameter_lines(r, outputs),
    ]) + "\n"


def write_csv(r: RunReport, path: Path) -> None:
    cols = [r.columns[c] for c in CSV_COLUMNS[1:]]
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(CSV_COLUMNS)
        for i, ns in enumerate(r.stamps_ns.tolist()):
            row = [f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"]
            for col in cols:
                v = float(col[i])
                row.append(repr(v) if math.isfinite(v) else "")
            writer.writerow(row)


def _plot_title(r: RunReport) -> str:
    """The figure title: the file name, flagged when truncated or damaged."""
    title = f"{r.path.name}" + ("  [TRUNCATED: readable part only]" if r.truncated else "")
    if r.damaged:
        lost = r.lost
        title += (f"  [DAMAGED: {len(r.damaged)} chunk(s) left out, "
                  f"{'?' if lost is None else lost} messages lost]")
    return title


def _plot_deflection(ax, r: RunReport) -> None:
    """Panel 1: tip deflection w(L) [mm] over t [s], peak and RMS in the title."""
    ax.plot(r.t, r.w * 1e3, lw=0.8, color="tab:blue")
    ax.set_ylabel("tip deflection w(L) [mm]")
    ax.set_xlabel("t [s]")
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.grid(alpha=0.3)
    ax.set_title(f"peak |w| {r.stats['peak'] * 1e3:.3f} mm, RMS {r.stats['rms'] * 1e3:.3f} mm", fontsize=9)


def _plot_stage(ax, r: RunReport) -> None:
    """Panel 2: stage position s [m] over t [s]."""
    ax.plot(r.t, r.columns["stage_position_m"], lw=0.8, color="tab:green")
    ax.set_ylabel("stage position s [m]")
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)


def _plot_margins(ax, r: RunReport) -> None:
    """Panel 3: the stability margins per mode as steps over t (symlog), or a note that none
    were recorded."""
    if r.margins.size:
        for n in range(r.margins.shape[1]):
            ax.step(r.margins_t, r.margins[:, n], where="post", lw=1.0, label=f"mode {n + 1}")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_yscale("symlog", linthresh=1.0)
        finite = r.margins[np.isfinite(r.margins)]
        if finite.size:
            ax.set_ylim(min(finite.min(), -1.0) * 2.0, max(finite.max(), 1.0) * 2.0)
        ax.legend(fontsize=8, ncol=min(5, r.margins.shape[1]), loc="best")
    else:
        ax.text(0.5, 0.5, "no /stability/margins recorded", ha="center", va="center", transform=ax.transAxes)
    ax.set_ylabel("margin [rad/s] (< 0: in band)")
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)


def _mark_resets(axes, r: RunReport) -> None:
    """A dashed line at every reset on the three time panels, labelled once on the first."""
    for ax in axes[:3]:
        for k, t_reset in enumerate(r.resets):
            ax.axvline(t_reset, color="0.4", ls="--", lw=0.8, label="reset" if k == 0 and ax is axes[0] else None)
    if r.resets:
        axes[0].legend(fontsize=8, loc="best")


def _plot_spectrum(ax, r: RunReport) -> None:
    """Panel 4: the amplitude spectrum of w [mm] over ω [rad/s] (semilog), with ω_n, the aliases
    of those above Nyquist and ε marked; axes only when there is no spectrum."""
    sp = r.spectrum
    if sp is not None:
        omega_axis = 2 * math.pi * sp.frequency_hz
        marks = [o for o in (r.omega if r.omega is not None else []) if o <= omega_axis[-1]]
        top = max([*marks, *r.epsilons, 2 * math.pi * sp.dominant_hz, 1.0])
        shown = omega_axis <= min(omega_axis[-1], 1.15 * top)
        amplitude = np.maximum(sp.amplitude[shown] * 1e3, 1e-12)
        ax.semilogy(omega_axis[shown], amplitude, lw=0.8, color="tab:blue")
        for n, o in enumerate(marks, start=1):
            ax.axvline(o, color="tab:orange", ls="--", lw=0.9)
            ax.text(o, 1.0, f" ω{n}", color="tab:orange", transform=ax.get_xaxis_transform(), va="top", fontsize=8)
        nyquist = omega_axis[-1]
        for n, o in enumerate(r.omega if r.omega is not None else [], start=1):
            alias = abs(o - 2 * nyquist * round(o / (2 * nyquist)))
            if o > nyquist and alias <= omega_axis[shown][-1]:
                ax.axvline(alias, color="tab:orange", ls=":", lw=0.7)
                ax.text(alias, 0.93, f" ω{n} alias", color="tab:orange", transform=ax.get_xaxis_transform(),
                        va="top", fontsize=7)
        for e in r.epsilons:
            ax.axvline(e, color="tab:red", ls=":", lw=1.2)
            ax.text(e, 0.9, " ε", color="tab:red", transform=ax.get_xaxis_transform(), va="top", fontsize=9)
        ax.set_title(f"dominant {2 * math.pi * sp.dominant_hz:.3f} rad/s ({sp.dominant_hz:.4f} Hz), "
                     f"resolution {sp.resolution_hz:.4f} Hz", fontsize=9)
    ax.set_xlabel("angular frequency [rad/s]")
    ax.set_ylabel("amplitude of w [mm]")
    ax.grid(alpha=0.3, which="both")


def write_plot(r: RunReport, path: Path) -> None:
    """Write the four-panel report figure of ``r`` (deflection, stage, margins, spectrum; resets
    marked) as a PNG to ``path`` (Agg backend, 110 dpi)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(10, 12), constrained_layout=True)
    fig.suptitle(_plot_title(r))
    _plot_deflection(axes[0], r)
    _plot_stage(axes[1], r)
    _plot_margins(axes[2], r)
    _mark_resets(axes, r)
    _plot_spectrum(axes[3], r)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(r: RunReport, out_dir: Path) -> dict[str, Path]:
    """Write the PNG, CSV and summary into ``out_dir`` (created); returns their paths."""
    stem = r.path.stem
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        paths = {"png": out_dir / f"{stem}_report.png", "csv": out_dir / f"{stem}_series.csv",
                 "summary": out_dir / f"{stem}_summary.txt"}
        write_csv(r, paths["csv"])
        write_plot(r, paths["png"])
        paths["summary"].write_text(summary_text(r, paths), encoding="utf-8")
    except OSError as exc:
        raise ReportError(f"cannot write the report to {out_dir}: {exc.strerror or exc}") from None
    return paths


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        raise ReportError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Plots, CSV and summary of a recorded ftrm_ros run (MCAP).")
    parser.add_argument("file", help="the .mcap file (or a bag folder holding exactly one)")
    parser.add_argument("--out", metavar="DIR", help="output folder (default: the recording's folder)")
    parser.add_argument("--settle", type=float, default=DEFAULT_SETTLE_S, metavar="S",
                        help=f"settling window left out of the 'peak after settling' [s] (default {DEFAULT_SETTLE_S:g})")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run ftrm_ros report``; ``argv`` without the program name."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in args_in:  # `ros2 run` users may pass ROS arguments: they mean nothing here
        args_in = args_in[:args_in.index("--ros-args")]
    try:
        args = build_parser().parse_args(args_in)
        if not (math.isfinite(args.settle) and args.settle >= 0):
            raise ReportError(f"--settle must be a time >= 0, got {args.settle}")
        report = analyse(args.file, settle_s=args.settle)
        out_dir = Path(args.out).expanduser() if args.out else report.path.parent
        outputs = write_outputs(report, out_dir)
    except (ReportError, RecordingFileError) as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    sys.stdout.write(summary_text(report, outputs))
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
