"""The installed batch tools end to end: `sweep`, `figures`, `sim -p replay.input:=...`, and
`replay --fast` / an empty replay window.

Every tool runs as the launcher in ``<prefix>/lib/ftrm_ros/`` (what ``ros2 run`` starts, found as
test_replay.py and test_report.py find it) in a subprocess. Oracles are independent of the code
under test where there are numbers: the sweep CSV against the serial backend and the closed-form
modal solution, `figures` against the clamped-free wavenumbers and the static cantilever formula,
re-simulation against the recording read with mcap itself, replayed bytes against the file.
"""
import csv
import importlib
import io
import json
import math
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.optimize import brentq

from ftrm_ros.model.closed_form import mode_response
from ftrm_ros.model.modes import build_modal_model
from ftrm_ros.model.params import BeamParams, ModelParams
from ftrm_ros.model.simulate import InitialConditions
from ftrm_ros.testing import child_env as env_for
from ftrm_ros.testing import executable

SIM_DURATION_S = 3.0  # 1000 Hz streams: 3 /diagnostics, 90 /beam/marker, 3000 /tip/deflection


# --------------------------------------------------------------------------------------------
# Helpers (test_damaged_bags.py uses them too)
# --------------------------------------------------------------------------------------------

def run(name, *args, timeout=120, domain_id=None, cwd=None):
    return subprocess.run([str(executable(name)), *map(str, args)], env=env_for(domain_id), cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def record_sim(path, duration):
    """A real recording: the installed sim, default scenario, as fast as possible, 1000 Hz streams."""
    proc = run("sim", "--ros-args", "-p", f"sim.duration:={duration}", "-p", "sim.realtime_factor:=0.0",
               "-p", f"record.path:={path}")
    assert proc.returncode == 0, proc.stderr
    assert Path(path).is_file(), proc.stdout
    return Path(path)


def file_messages(path):
    """[(topic, type, log_time, data)] in file order, read with mcap's own reader."""
    with open(path, "rb") as f:
        return [(c.topic, s.name, m.log_time, m.data)
                for s, c, m in make_reader(f).iter_messages(log_time_order=False)]


def msg_class(type_name):
    pkg, ns, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


def on_the_wire(data):
    """What a raw subscription receives: Fast DDS pads the payload to a multiple of 4 bytes."""
    return data + b"\0" * (-len(data) % 4)


def is_subsequence(part, whole):
    it = iter(whole)
    return all(any(x == y for y in it) for x in part)


class RawProbe:
    """Raw, reliable subscriptions (depth 1000) on the topics a replay publishes.

    :meth:`replay` starts the installed replay with ``--wait-for-subscribers`` and subscribes only
    once this node's graph shows the replay's publishers, so both sides are matched before the
    first message (the pattern of test_replay.py)."""

    def __init__(self, ros, topics):
        self.ros = ros
        self.node = ros.probe("tools_probe")
        self.topics = dict(topics)  # topic -> type name
        self.got = {t: [] for t in topics}
        self.event = threading.Event()

    def _cb(self, topic):
        def on(data):
            self.got[topic].append(bytes(data))
            self.event.set()
        return on

    def replay(self, *args, timeout=60):
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        proc = subprocess.Popen([str(executable("replay")), *map(str, args), "--topics", *self.topics,
                                 "--wait-for-subscribers"], env=env_for(self.ros.domain_id),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            self.ros.wait_for(lambda: proc.poll() is not None
                              or all(self.node.count_publishers(t) for t in self.topics),
                              timeout=30, what="the replay's publishers")
            for topic, type_name in self.topics.items():
                qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)
                self.node.create_subscription(msg_class(type_name), topic, self._cb(topic), qos, raw=True)
            stdout, stderr = proc.communicate(timeout=timeout)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


# --------------------------------------------------------------------------------------------
# sweep
# --------------------------------------------------------------------------------------------

SWEEP_ARGS = ["--grid", "epsilon=5,15", "--grid", "gamma=0.001:0.003:2", "--set", "acceleration=0.5",
              "--duration", "1.5", "--dt", "0.001"]


@pytest.fixture(scope="module")
def serial_csv(tmp_path_factory):
    """The serial backend's CSV, from the installed executable."""
    out = tmp_path_factory.mktemp("sweep") / "serial.csv"
    proc = run("sweep", *SWEEP_ARGS, "--backend", "serial", "--out", out, "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and proc.stderr == ""  # --quiet, CSV to the file only
    return out.read_text(encoding="utf-8")


def closed_form_tip(epsilon, gamma, acceleration, t):
    """w(L, t) of the default beam and initial values from the closed-form modal solution."""
    model = build_modal_model(BeamParams(), ModelParams(num_modes=5))
    x0 = InitialConditions().modal_state(model)
    return sum(mode_response(model.omega[i], 0.0, model.tip_participation[i], t, acceleration=acceleration,
                             amplitude=gamma, frequency=epsilon, eta0=x0[i, 0], eta_dot0=x0[i, 1])
               for i in range(model.num_modes))


def test_sweep_cli_rows_equal_the_library_and_the_closed_form(serial_csv):
    from ftrm_ros.tools.sweep import sweep
    # The installed program's CSV is the library's table, to the last digit.
    table = sweep({"epsilon": [5.0, 15.0], "gamma": [0.001, 0.003]}, duration=1.5, dt=1e-3,
                  fixed={"acceleration": 0.5}, backend="serial")
    assert serial_csv == table.to_csv()
    rows = list(csv.DictReader(io.StringIO(serial_csv)))
    assert [(float(r["disturbance.frequency"]), float(r["disturbance.amplitude"])) for r in rows] == [
        (5.0, 0.001), (5.0, 0.003), (15.0, 0.001), (15.0, 0.003)]
    assert [int(r["run"]) for r in rows] == [0, 1, 2, 3]
    t = np.arange(1501) * 1e-3
    for r in rows:
        assert r["error"] == "" and float(r["motion.acceleration"]) == 0.5 and float(r["duration"]) == 1.5
        w = closed_form_tip(float(r["disturbance.frequency"]), float(r["disturbance.amplitude"]), 0.5, t)
        peak = np.abs(w).max()
        assert float(r["peak"]) == pytest.approx(peak, rel=1e-9, abs=0)
        assert float(r["rms"]) == pytest.approx(np.sqrt(np.mean(w**2)), rel=1e-9, abs=0)
        assert float(r["settled_peak"]) == pytest.approx(np.abs(w[t >= 0.75]).max(), rel=1e-9, abs=0)
        assert float(r["peak_fraction_of_length"]) == pytest.approx(peak / 0.575, rel=1e-9, abs=0)


def test_sweep_cli_processes_backend_equals_serial(tmp_path, serial_csv):
    out = tmp_path / "processes.csv"
    proc = run("sweep", *SWEEP_ARGS, "--backend", "processes", "--workers", "2", "--chunk-size", "1",
               "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "sweep: 4 runs in" in proc.stderr and "(processes, 4 chunks)" in proc.stderr
    assert out.read_text(encoding="utf-8") == serial_csv


@pytest.mark.timeout(240)
def test_sweep_cli_dask_local_cluster_of_worker_processes_equals_serial(tmp_path, serial_csv):
    """Fails before the fix: the installed launcher has no __main__ guard, every spawned Dask worker
    re-ran it, and the program died with "RuntimeError: Nanny failed to start"."""
    pytest.importorskip("dask.distributed", reason="backend='dask' needs dask.distributed (optional)")
    out = tmp_path / "dask.csv"
    proc = run("sweep", *SWEEP_ARGS, "--backend", "dask", "--chunk-size", "1", "--out", out, timeout=180)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "Nanny failed" not in proc.stderr
    assert "sweep: 4 runs in" in proc.stderr and "(dask, 4 chunks)" in proc.stderr
    assert out.read_text(encoding="utf-8") == serial_csv


def test_sweep_cli_out_dash_writes_the_csv_to_stdout(serial_csv):
    proc = run("sweep", *SWEEP_ARGS, "--backend", "serial", "--out", "-")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == serial_csv
    assert "run," not in proc.stderr and "sweep: 4 runs in" in proc.stderr  # the summary goes to stderr
    quiet = run("sweep", *SWEEP_ARGS, "--backend", "serial", "--quiet")  # "-" is the default
    assert quiet.returncode == 0 and quiet.stdout == serial_csv and quiet.stderr == ""


SWEEP_ERRORS = [
    (["--grid", "epsilon=abc"], "--grid epsilon=abc: 'abc' is not a number"),
    (["--grid", "epsilonn=5"], "unknown sweep parameter 'epsilonn'"),
    (["--set", "dampingratio=0.1"], "unknown sweep parameter 'dampingratio'"),
    (["--grid", "epsilon=0:20:x"], "'x' is not a whole number of values"),
    (["--grid", "epsilon=0:20:0"], "number of values must be a whole number >= 1"),
    (["--grid", "epsilon=1:2"], "start:stop:num"),
    (["--grid", "epsilon="], "'disturbance.frequency' has no values"),
    (["--grid", "gamma=1", "--grid", "gamma=2"], "--grid gamma is given twice"),
    (["--set", "gamma=0.001,0.002"], "--set gamma=0.001,0.002: a fixed parameter takes one value"),
    (["--set", "gamma=0.001", "--grid", "gamma=0.002"], "both swept and fixed: ['disturbance.amplitude']"),
    (["--grid", "forcing=corrected,bogus"], "swept parameter model.forcing: model.forcing = 'bogus'"),
    (["--set", "num_modes=2.5"], "fixed parameter model.num_modes: model.num_modes = 2.5"),
    (["--grid", "beam.length=0.5,-1"], "swept parameter beam.length: beam.length = -1.0"),
    (["--grid", "gamma=inf"], "swept parameter disturbance.amplitude: disturbance.amplitude = inf"),
    (["--grid", "epsilon=5", "--grid", "disturbance.frequency=6"],
     "--grid disturbance.frequency is given twice"),
    (["--set", "sim.dt=0.001"], "'sim.dt' is a setting of the whole sweep: use --dt"),
    (["--set", "stage.mass=2"], "unknown sweep parameter 'stage.mass'"),
    (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler runs on a Dask cluster: it cannot go with --backend serial"),
    (["--duration", "-1"], "--duration -1.0: must be a finite real number >= 0"),
    (["--duration", "nan"], "--duration nan"),
    (["--dt", "0"], "--dt 0.0: must be a finite real number >= 1e-07"),
    (["--settle-time", "5"], "--settle-time 5.0: must be a finite real number >= 0 and <= 1"),
    (["--allowable-amplitude", "0"], "--allowable-amplitude 0.0"),
    (["--workers", "0"], "--workers must be >= 1, got 0"),
    (["--chunk-size", "0"], "chunk_size must be a positive integer, got 0"),
]


@pytest.mark.parametrize("args, message", SWEEP_ERRORS, ids=[" ".join(a) for a, _ in SWEEP_ERRORS])
def test_sweep_cli_bad_values_and_names_exit_2_naming_them(tmp_path, capsys, args, message):
    """In-process main() (nothing runs: every one fails before the sweep); the out file is not left."""
    from ftrm_ros.tools.sweep import main
    out = tmp_path / "never.csv"
    assert main(["--duration", "1", *args, "--backend", "serial", "--quiet", "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sweep: error: ") and message in lines[0], captured.err
    assert not out.exists()


def test_sweep_cli_errors_from_the_installed_program(tmp_path, capsys):
    from ftrm_ros.tools.sweep import main
    bad = run("sweep", "--grid", "forcing=corrected,typo", "--duration", "0.5", "--backend", "serial",
              "--out", tmp_path / "x.csv")
    assert bad.returncode == 2 and bad.stdout == "" and "Traceback" not in bad.stderr
    assert bad.stderr.strip() == ("sweep: error: swept parameter model.forcing: model.forcing = 'typo' is not "
                                  "allowed: must be one of corrected | paper")
    assert not (tmp_path / "x.csv").exists()
    # The output is checked before anything runs; a refused run leaves an existing file alone.
    assert main(["--duration", "0.5", "--backend", "serial", "--out", str(tmp_path / "no" / "x.csv")]) == 2
    assert capsys.readouterr().err == f"sweep: error: cannot write {tmp_path / 'no' / 'x.csv'}: No such file or directory\n"
    existing = tmp_path / "keep.csv"
    existing.write_text("old")
    assert main(["--duration", "0.5", "--dt", "1", "--backend", "serial", "--out", str(existing)]) == 2
    assert "sweep: error: --dt 1.0: must be a finite real number >= 1e-07 and <= 0.1 [s]" in capsys.readouterr().err
    assert existing.read_text() == "old"
    with pytest.raises(SystemExit, match="^2$"):  # argparse's own errors: exit 2 too
        main(["--grid", "epsilon"])
    assert "expected NAME=VALUES, got 'epsilon'" in capsys.readouterr().err
    # Combinations that cannot run stay rows with an error (documented): exit 0.
    combo = run("sweep", "--grid", "tip_mass=0,0.02", "--set", "forcing=paper", "--duration", "0.5",
                "--backend", "serial", "--quiet")
    assert combo.returncode == 0, combo.stderr
    rows = list(csv.DictReader(io.StringIO(combo.stdout)))
    assert [r["error"] == "" for r in rows] == [True, False] and "tip_mass" in rows[1]["error"]
    assert math.isnan(float(rows[1]["peak"])) and float(rows[0]["peak"]) > 0


# --------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------

LENGTH, WIDTH, THICKNESS, E, RHO = 0.575, 0.028, 0.001, 197e9, 7850.0
AREA, SECOND_MOMENT = WIDTH * THICKNESS, WIDTH * THICKNESS**3 / 12.0
BETA_L = np.array([brentq(lambda u: np.cos(u) + 1 / np.cosh(u), g - 0.4, g + 0.4, xtol=1e-15)
                   for g in (1.875, 4.694, 7.855, 10.996, 14.137)])  # 1 + cos βL cosh βL = 0
OMEGA = (BETA_L / LENGTH) ** 2 * np.sqrt(E * SECOND_MOMENT / (RHO * AREA))
FIGURE_FILES = {"fig3_tip_response.png", "fig3_tip_response.csv", "fig3_summary.csv", "fig4_amplitude.png",
                "fig4_amplitude_epsilon.csv", "fig4_amplitude_gamma.csv", "fig5_sigma_gamma.png",
                "fig5_sigma_gamma.csv", "fig6_combinations.png", "fig6_combinations.csv", "fig6_summary.csv",
                "fig7_drive_effect.png", "fig7_drive_effect.csv", "fig7_histories.csv", "fig8_ince_strutt.png",
                "fig8_ince_strutt.csv", "summary.json"}


@pytest.mark.timeout(240)
def test_figures_executable_writes_the_files_it_says_with_right_numbers(figures_serial_run):
    """The installed ``figures --out DIR --forcing corrected --serial`` in a subprocess, run once
    for the test run by conftest.figures_serial_run (test_figures.py compares its Fig. 8 with
    the worker processes' run byte for byte)."""
    proc, out = figures_serial_run, figures_serial_run.out
    assert proc.returncode == 0, proc.stderr
    written = sorted(p.name for p in out.iterdir())
    said = [line for line in proc.stderr.splitlines() if line.startswith("figures: wrote ")]
    assert len(said) == 1 and said[0].startswith(f"figures: wrote {len(written)} files to {out}/ in "), proc.stderr
    assert set(written) == FIGURE_FILES
    for name in written:
        data = (out / name).read_bytes()
        if name.endswith(".png"):
            assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["forcings"] == ["corrected"]
    np.testing.assert_allclose(summary["omega"], OMEGA, rtol=1e-9, atol=0)
    static = -RHO * AREA * 0.1 * LENGTH**4 / (8 * E * SECOND_MOMENT)  # uniform load ρA a on a cantilever
    assert summary["exact_static_tip_deflection_a0.1"] == pytest.approx(static, rel=1e-12)
    # Fig. 3's disturbed acceleration-drive history against the closed-form modal solution.
    with open(out / "fig3_tip_response.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    column = "a=0.1|gamma=0.001|eps=5|corrected"
    t = np.array([float(r["t"]) for r in rows])
    w = np.array([float(r[column]) for r in rows])
    assert t[0] == 0.0 and t[-1] == pytest.approx(10.0) and len(t) == 2501
    reference = closed_form_tip(5.0, 0.001, 0.1, t)
    assert np.abs(w - reference).max() < 1e-8 * np.abs(reference).max()
    with open(out / "fig3_summary.csv", newline="") as f:
        peaks = {(r["drive"], float(r["gamma"]), float(r["epsilon"])): float(r["peak"]) for r in csv.DictReader(f)}
    dense = closed_form_tip(5.0, 0.001, 0.1, np.arange(10001) * 1e-3)  # the 1 ms simulation grid
    assert peaks[("a=0.1", 0.001, 5.0)] == pytest.approx(np.abs(dense).max(), rel=1e-9)


# --------------------------------------------------------------------------------------------
# sim -p replay.input:=FILE, replay --fast, an empty window
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return record_sim(tmp_path_factory.mktemp("tools") / "run.mcap", SIM_DURATION_S)


def rewrite(src, dst, change):
    """Copy an MCAP recording message by message (same schemas, channels, metadata, times),
    ``change(topic, type_name, index_on_topic, data)`` giving each message's new bytes."""
    from mcap.writer import CompressionType, Writer
    seen = {}
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        header, summary = reader.get_header(), reader.get_summary()
        writer = Writer(out, compression=CompressionType.ZSTD)
        writer.start(profile=header.profile, library=header.library)
        schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channel_ids = {cid: writer.register_channel(c.topic, c.message_encoding, schema_ids[c.schema_id], c.metadata)
                       for cid, c in summary.channels.items()}
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, record.metadata)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            k = seen[channel.topic] = seen.get(channel.topic, -1) + 1
            writer.add_message(channel_ids[channel.id], message.log_time,
                               change(channel.topic, schema.name, k, message.data), message.publish_time,
                               message.sequence)
        writer.finish()
    return dst


def test_replay_input_resimulates_a_good_file_bit_for_bit_and_catches_a_changed_one(recording, tmp_path):
    tips = [(lt, d) for t, _, lt, d in file_messages(recording) if t == "/tip/deflection"]
    assert len(tips) == SIM_DURATION_S * 1000
    proc = run("sim", "--ros-args", "-p", f"replay.input:={recording}")
    assert proc.returncode == 0, proc.stderr
    n = len(tips)
    also = f"(and {n} tip/position, {n} joint_states, {n} modes)"
    assert proc.stdout.strip().splitlines()[-1] == (
        f"re-simulated {recording}: {n} tip deflections compared {also}, max |difference| = 0 (bit-exact)")
    # The check can fail: one recorded tip value moved by 1 µm is found, and by how much; so is one
    # joint effort moved by 1 mN.
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    def nudge(topic, _type, k, data):
        if topic != "/tip/deflection" or k != 1234:
            return data
        msg = deserialize_message(data, Vector3Stamped)
        msg.vector.y += 1e-6
        return serialize_message(msg)

    def push(topic, _type, k, data):
        if topic != "/joint_states" or k != 777:
            return data
        msg = deserialize_message(data, JointState)
        msg.effort = [msg.effort[0] + 1e-3]
        return serialize_message(msg)
    def shift(topic, _type, k, data):  # a stamp 1 ns off the step grid: compared with nothing
        if topic != "/tip/position" or k != 99:
            return data
        from geometry_msgs.msg import PointStamped
        msg = deserialize_message(data, PointStamped)
        msg.header.stamp.nanosec += 1
        return serialize_message(msg)
    for change, moved in ((nudge, "1e-06 (tip/deflection)"), (push, "0.001 (joint_states)")):
        changed = rewrite(recording, tmp_path / f"changed_{change.__name__}.mcap", change)
        proc = run("sim", "--ros-args", "-p", f"replay.input:={changed}")
        assert proc.returncode == 1, proc.stderr
        assert f"{n} tip deflections compared {also}, max |difference| = {moved} (DIFFERENT)" in proc.stdout
    proc = run("sim", "--ros-args", "-p", f"replay.input:={rewrite(recording, tmp_path / 'shifted.mcap', shift)}")
    assert proc.returncode == 1, proc.stderr
    assert (f"{n} tip deflections compared (and {n - 1} tip/position, {n} joint_states, {n} modes), max |difference| "
            "= 0 (DIFFERENT) [1 recorded messages at no simulated step]") in proc.stdout


def test_replay_fast_publishes_every_message_in_order(ros, recording):
    messages = file_messages(recording)
    diagnostics = [d for t, _, _, d in messages if t == "/diagnostics"]
    markers = [d for t, _, _, d in messages if t == "/beam/marker"]
    assert len(diagnostics) == 3 and len(markers) == 90
    probe = RawProbe(ros, {"/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
                           "/beam/marker": "visualization_msgs/msg/Marker"})
    proc = probe.replay(recording, "--fast", "--delay", "0.2")
    assert proc.returncode == 0, proc.stderr
    first = min(lt for t, _, lt, _ in messages if t in probe.topics)
    last = max(lt for t, _, lt, _ in messages if t in probe.topics)
    assert (f"published {len(diagnostics) + len(markers)} messages (0 /clock) as fast as possible, "
            f"log times {first * 1e-9:.3f} s to {last * 1e-9:.3f} s, 1 pass(es)") in proc.stdout
    # Fewer messages than the recorded keep-last depth (10): every one arrives, bytes and order.
    ros.wait_for(lambda: len(probe.got["/diagnostics"]) == len(diagnostics), event=probe.event,
                 what="every /diagnostics message")
    assert probe.got["/diagnostics"] == [on_the_wire(d) for d in diagnostics]
    # 90 in a burst into a keep-last 10 writer: DDS may overwrite some a slow reader has not taken
    # yet (documented), but what arrives is in file order, unaltered, and includes the last one.
    wire = [on_the_wire(d) for d in markers]
    ros.wait_for(lambda: probe.got["/beam/marker"][-1:] == wire[-1:], event=probe.event,
                 what="the last /beam/marker message")
    assert is_subsequence(probe.got["/beam/marker"], wire)


def test_replay_empty_window_is_a_clear_error_with_status_2(recording, capsys):
    messages = file_messages(recording)
    default = [lt for t, _, lt, _ in messages if t not in ("/parameter_events",)]
    span = f"{min(default) * 1e-9:.3f} s to {max(default) * 1e-9:.3f} s"
    proc = run("replay", recording, "--start", "100", "--end", "200")
    assert proc.returncode == 2 and proc.stdout == "", proc.stderr
    assert proc.stderr.strip() == (f"replay: error: no messages to replay in the window [100.000 s, 200.000 s] "
                                   f"of {recording.name} (the selected topics have log times {span})")
    # A window between two messages of the selected topic (diagnostics at 1, 2, 3 s), in-process:
    # refused before any ROS set-up, one line.
    from ftrm_ros.tools.replay import main
    diag = [lt for t, _, lt, _ in messages if t == "/diagnostics"]
    assert [round(x * 1e-9, 3) for x in diag] == [1.0, 2.0, 3.0]
    assert main([str(recording), "--topics", "/diagnostics", "--start", "1.2", "--end", "1.8"]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        f"replay: error: no messages to replay in the window [1.200 s, 1.800 s] of {recording.name} "
        "(the selected topics have log times 1.000 s to 3.000 s)"]
    # The same window widened to hold one message is not empty (it only gets as far as ROS).
    from ftrm_ros.bag.reader import McapRecording
    from ftrm_ros.tools.replay import Replayer
    replayer = Replayer(McapRecording(recording), topics=["/diagnostics"])
    replayer.plan()
    replayer.check_window(1_200_000_000, 2_000_000_000)  # no error
