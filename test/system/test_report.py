"""`report`: PNG, CSV and summary of a recording, checked against numbers computed independently.

The real recording (default scenario: a = 0.1 m/s², γ = 1 mm, ε = 15 rad/s, ω_1 ≈ 15.379 rad/s)
is decoded here with rclpy's own deserializer (the report uses mcap_ros2's), and the tip
deflection is compared with the closed-form modal solution; the spectrum is checked on a
synthetic recording whose amplitude and frequency are known exactly.
"""
import csv
import importlib
import math
import os
import re
import subprocess

import numpy as np
import pytest
from mcap.reader import make_reader
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message

from ftrm_ros.model.closed_form import mode_response
from ftrm_ros.model.modes import build_modal_model
from ftrm_ros.model.params import BeamParams, ModelParams
from ftrm_ros.model.simulate import InitialConditions
from ftrm_ros.testing import child_env as env
from ftrm_ros.testing import executable

DURATION_S = 12.0  # spectral resolution 1/12 Hz at 100 Hz samples


def decoded(path, topic):
    """[(log_time, message)] of one topic, deserialised with rclpy (independent of the report)."""
    out = []
    with open(path, "rb") as f:
        for schema, _channel, message in make_reader(f).iter_messages(topics=[topic]):
            pkg, ns, name = schema.name.split("/")
            cls = getattr(importlib.import_module(f"{pkg}.{ns}"), name)
            out.append((message.log_time, deserialize_message(message.data, cls)))
    return out


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    return header, {name: [row[i] for row in body] for i, name in enumerate(header)}


def ns_of(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    """The default scenario for 12 s, recorded by the installed sim, then reported by the
    installed report executable into its own folder."""
    folder = tmp_path_factory.mktemp("report")
    path = folder / "default.mcap"
    proc = subprocess.run([str(executable("sim")), "--ros-args", "-p", f"sim.duration:={DURATION_S}", "-p",
                           "sim.realtime_factor:=0.0", "-p", "sim.publish_rate:=100.0", "-p", f"record.path:={path}"],
                          env=env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = folder / "out"
    report = subprocess.run([str(executable("report")), str(path), "--out", str(out), "--settle", "2"],
                            env=env(), capture_output=True, text=True, timeout=120)
    assert report.returncode == 0, report.stderr
    return path, out, report.stdout


def test_outputs_exist_and_the_csv_is_the_recording(default_run):
    path, out, stdout = default_run
    png, table, summary = out / "default_report.png", out / "default_series.csv", out / "default_summary.txt"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert summary.read_text() == stdout  # the summary file is what was printed
    header, cols = read_csv(table)
    assert header == ["t_s", "tip_deflection_m", "tip_position_m", "stage_position_m", "stage_velocity_m_s",
                      "drive_force_N"]
    tips = decoded(path, "/tip/deflection")
    positions = decoded(path, "/tip/position")
    joints = decoded(path, "/joint_states")
    assert len(tips) == len(cols["t_s"]) == int(DURATION_S * 100)
    # Exact: stamps to the ns, values to the last bit.
    assert cols["t_s"] == [f"{m.header.stamp.sec}.{m.header.stamp.nanosec:09d}" for _, m in tips]
    assert [float(v) for v in cols["tip_deflection_m"]] == [m.vector.y for _, m in tips]
    assert [float(v) for v in cols["tip_position_m"]] == [m.point.y for _, m in positions]
    assert [float(v) for v in cols["stage_position_m"]] == [m.position[0] for _, m in joints]
    assert [float(v) for v in cols["stage_velocity_m_s"]] == [m.velocity[0] for _, m in joints]
    assert [float(v) for v in cols["drive_force_N"]] == [m.effort[0] for _, m in joints]
    assert [ns_of(m.header.stamp) for _, m in joints] == [ns_of(m.header.stamp) for _, m in tips]


def test_default_scenario_numbers(default_run):
    path, out, stdout = default_run
    _, cols = read_csv(out / "default_series.csv")
    t = np.array([float(v) for v in cols["t_s"]])
    w = np.array([float(v) for v in cols["tip_deflection_m"]])
    stage = np.array([float(v) for v in cols["stage_position_m"]])
    # Independent: the closed-form modal solution of the default case (Eq. 20 done right).
    m = build_modal_model(BeamParams(), ModelParams(num_modes=5))
    x0 = InitialConditions().modal_state(m)
    ref = sum(mode_response(m.omega[i], 0.0, m.tip_participation[i], t, acceleration=0.1, amplitude=0.001,
                            frequency=15.0, eta0=x0[i, 0], eta_dot0=x0[i, 1]) for i in range(5))
    assert np.abs(w - ref).max() < 1e-9 * np.abs(ref).max()
    # Stage: s0 = a t²/2 plus the disturbance γ sin εt.
    np.testing.assert_allclose(stage, 0.05 * t**2 + 0.001 * np.sin(15.0 * t), rtol=0, atol=1e-9)

    def number(pattern):
        found = re.search(pattern, stdout)
        assert found, (pattern, stdout)
        return float(found.group(1))

    peak = np.abs(w).max()
    assert number(r"peak \|w\|: ([0-9.]+) mm") == pytest.approx(peak * 1e3, abs=5e-5)
    assert number(r"RMS w: ([0-9.]+) mm") == pytest.approx(np.sqrt(np.mean(w**2)) * 1e3, abs=5e-5)
    settled = np.abs(w[t >= t[0] + 2.0]).max()
    assert number(r"after the 2 s settling window: ([0-9.]+) mm") == pytest.approx(settled * 1e3, abs=5e-5)
    # The dominant frequency is the near-resonant pair ε = 15 and ω_1 = 15.379 rad/s (2.39 / 2.45 Hz):
    # within one bin (1/12 Hz) of that pair.
    resolution = number(r"resolution ([0-9.]+) Hz")
    assert resolution == pytest.approx(1.0 / DURATION_S, rel=1e-3)
    dominant = number(r"dominant frequency: ([0-9.]+) Hz")
    assert 15.0 / (2 * math.pi) - resolution <= dominant <= m.omega[0] / (2 * math.pi) + resolution
    # ω_n from the recorded parameters, and the last recorded margins.
    omegas = [float(v) for v in re.search(r"omega_n \[rad/s\]: ([0-9., ]+)", stdout).group(1).split(", ")]
    np.testing.assert_allclose(omegas, m.omega, rtol=0, atol=5e-5)
    assert omegas[0] == pytest.approx(15.379, abs=1e-3)
    assert "(agree)" in stdout
    margins = decoded(path, "/stability/margins")[-1][1].data
    assert number(r"mode 1: ([-+0-9.]+) \(INSIDE the band\)") == pytest.approx(margins[0], abs=5e-5)
    assert number(r"mode 2: ([-+0-9.]+) \(outside\)") == pytest.approx(margins[1], abs=5e-5)
    # Run metadata.
    assert "(complete)" in stdout and "TRUNCATED" not in stdout
    assert re.search(r"/tip/deflection +1200\n", stdout)
    assert "disturbance.frequency = 15.0" in stdout and "motion.acceleration = 0.1" in stdout
    assert "recorder drops (gaps in sequence numbers): none" in stdout
    assert f"duration {DURATION_S:.3f} s" in stdout


def write_sine(path, amplitude=0.002, frequency_hz=2.0, dt=0.01, n=1000, offset=0.003, spike_at=20,
               chunk_size_bytes=1024 * 1024):
    """Only /tip/deflection: offset + A sin(2π f t) on t = (k + 1) dt, one 7 mm spike sample."""
    from geometry_msgs.msg import Vector3Stamped

    from ftrm_ros.bag.writer import McapRecorder
    t = (np.arange(n) + 1) * dt
    w = offset + amplitude * np.sin(2 * np.pi * frequency_hz * t)
    if spike_at is not None:
        w[spike_at] = 0.007
    with McapRecorder(path, chunk_size_bytes=chunk_size_bytes) as rec:
        rec.add_topic("/tip/deflection", Vector3Stamped, QoSProfile(depth=10))
        for ti, wi in zip(t, w):
            msg = Vector3Stamped()
            ns = int(round(ti * 1e9))
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            msg.vector.y = float(wi)
            rec.write("/tip/deflection", msg, ns)
    return t, w


def test_spectrum_is_amplitude_correct_and_settling_window_works(tmp_path):
    from ftrm_ros.tools.report import amplitude_spectrum, analyse, summary_text
    path = tmp_path / "sine.mcap"
    t, w = write_sine(path)
    report = analyse(path, settle_s=1.0)
    sp = report.spectrum
    assert sp.samples == 1000 and not sp.resampled and sp.resolution_hz == pytest.approx(0.1)
    assert sp.dominant_hz == pytest.approx(2.0, abs=1e-3)
    assert sp.dominant_amplitude == pytest.approx(0.002, rel=1e-3)  # on a bin: the amplitude itself
    assert report.stats["peak"] == 0.007 and report.stats["peak_t"] == pytest.approx(0.21)
    assert report.stats["settled_peak"] == np.abs(w[t >= t[0] + 1.0]).max()
    text = summary_text(report)
    assert "natural frequencies: unknown" in text and "parameters at start (from not recorded)" in text
    # Off a bin: the interpolated peak is well within a bin; the amplitude shows Hann's scalloping (<= 15 %).
    off = amplitude_spectrum(t, 0.002 * np.sin(2 * np.pi * 2.037 * t))
    assert off.dominant_hz == pytest.approx(2.037, abs=0.02)
    assert 0.85 * 0.002 <= off.dominant_amplitude <= 0.002
    # Non-uniform stamps are resampled (a dropped sample).
    keep = np.ones(t.size, bool)
    keep[500] = False
    gap = amplitude_spectrum(t[keep], 0.002 * np.sin(2 * np.pi * 2.0 * t[keep]))
    assert gap.resampled and gap.samples == 1000 and gap.dominant_amplitude == pytest.approx(0.002, rel=2e-3)


def test_truncated_recording_is_reported_and_says_so(tmp_path):
    """A recording cut in the middle of a chunk, as a SIGKILL leaves it (small chunks: many of them)."""
    from mcap.stream_reader import StreamReader

    from ftrm_ros.tools.report import analyse, summary_text, write_outputs
    path = tmp_path / "full.mcap"
    write_sine(path, chunk_size_bytes=4096)
    with open(path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 4
    middle = chunks[len(chunks) // 2]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: middle.chunk_start_offset + middle.chunk_length // 2])
    readable = []
    with open(cut, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if type(record).__name__ == "Message":
                    readable.append(record)
        except Exception:  # noqa: BLE001 - the cut
            pass
    assert 0 < len(readable) < 1000
    report = analyse(cut, settle_s=1.0)
    assert report.truncated and report.stats["samples"] == len(readable)
    assert report.last_log_ns == readable[-1].log_time
    text = summary_text(report, write_outputs(report, tmp_path / "out"))
    assert "TRUNCATED" in text and "readable part" in text
    _, cols = read_csv(tmp_path / "out" / "cut_series.csv")
    assert len(cols["t_s"]) == len(readable) and set(cols["drive_force_N"]) == {""}  # no joint_states: empty


def test_bad_files_exit_2_with_one_line(tmp_path, capsys):
    from ftrm_ros.tools.report import main
    (tmp_path / "data.json").write_text('{"not": "mcap"}')
    (tmp_path / "noise.mcap").write_bytes(os.urandom(1000))
    write_sine(tmp_path / "ok.mcap", n=10, spike_at=None)
    from mcap.writer import Writer
    with open(tmp_path / "other.mcap", "wb") as f:  # ros2 profile, but no tip deflection in it
        writer = Writer(f)
        writer.start(profile="ros2", library="test")
        writer.register_channel("/x", "cdr", writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data"))
        writer.finish()
    cases = {"data.json": "looks like JSON", "noise.mcap": "not an MCAP file", "missing.mcap": "no such file",
             "other.mcap": "no tip deflection"}
    for name, text in cases.items():
        assert main([str(tmp_path / name), "--out", str(tmp_path / "out")]) == 2, name
        err = capsys.readouterr().err
        assert text in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, (name, err)
    assert main([str(tmp_path / "ok.mcap"), "--settle", "-1"]) == 2
    assert "--settle" in capsys.readouterr().err
    blocked = tmp_path / "file_not_dir"
    blocked.write_text("")
    assert main([str(tmp_path / "ok.mcap"), "--out", str(blocked / "sub")]) == 2
    assert "cannot write the report" in capsys.readouterr().err
