"""Behaviours of the `sim` node not covered elsewhere, each against an independent number.

Oracles: hand-computed stage kinematics (constant velocity, the hold servo's discrete response in
closed form and its continuous limit), the modal closed form, Euler–Bernoulli frequencies and the
printed Eq. 30 shape integrated by quadrature (scipy, not ``ftrm_ros.model``), and re-simulation
from the recording. The installed executable is run as a subprocess in the harness's own domain.
"""
import math
import signal
import subprocess

import numpy as np
import pytest
from conftest import Collector, call_service, next_domain_id, start_sim
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from ftrm_ros.testing import child_env, sim_executable

TIMEOUT = 30.0
DT_NS = 1_000_000  # sim.dt default, 1 ms
LATCHED = QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
DEEP = QoSProfile(depth=2000)


# -- helpers ------------------------------------------------------------------------------------
def ns_of(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def set_params(probe, params, node="/ftrm_sim"):
    from rcl_interfaces.srv import SetParametersAtomically
    client = probe.create_client(SetParametersAtomically, f"{node}/set_parameters_atomically")
    request = SetParametersAtomically.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                          for k, v in params.items()])
    result = call_service(client, request, TIMEOUT).result
    assert result.successful, result.reason


def pause(ros, probe, sim, paused: bool):
    from std_srvs.srv import SetBool
    reply = call_service(probe.create_client(SetBool, "/pause"), SetBool.Request(data=paused), TIMEOUT)
    assert reply.success, reply.message
    ros.wait_for(lambda: sim.paused == paused, TIMEOUT, what=f"paused == {paused}")


class SimProcess:
    """The installed `sim` executable in the harness's domain; output goes to files (no pipe to fill)."""

    def __init__(self, ros, tmp_path, args):
        self.out_path, self.err_path = tmp_path / "stdout.txt", tmp_path / "stderr.txt"
        with open(self.out_path, "w") as out, open(self.err_path, "w") as err:
            self.proc = subprocess.Popen([sim_executable(), *args], env=child_env(ros.domain_id),
                                         stdout=out, stderr=err, text=True)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> tuple[str, str]:
        return self.out_path.read_text(), self.err_path.read_text()

    def interrupt(self) -> int:
        """SIGINT, then the exit code (waited for with a deadline)."""
        self.proc.send_signal(signal.SIGINT)
        return self.proc.wait(timeout=TIMEOUT)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=TIMEOUT)


def wait_for_topics(ros, probe, sim, expected: dict):
    def present():
        assert sim.alive(), f"sim exited early ({sim.proc.returncode}): {sim.output()[1][-2000:]}"
        return expected.items() <= {n: t[0] for n, t in probe.get_topic_names_and_types()}.items()
    ros.wait_for(present, TIMEOUT, what=f"topics {sorted(expected)}")


# -- independent physics ---------------------------------------------------------------------------
BEAM = dict(E=197e9, b=0.028, h=0.001, rho=7850.0, L=0.575)


def cantilever_wavenumbers(count: int) -> np.ndarray:
    """β_n L: roots of 1 + cos λ cosh λ = 0 (clamped-free, no tip mass), by brentq near (n − ½)π."""
    from scipy.optimize import brentq
    f = lambda lam: math.cos(lam) + 1.0 / math.cosh(lam)  # noqa: E731 - (1 + cos cosh)/cosh
    return np.array([brentq(f, (n - 0.5) * math.pi - 0.6, (n - 0.5) * math.pi + 0.6, xtol=1e-15, rtol=1e-15)
                     for n in range(1, count + 1)])


def _paper_shape(x, beta, sigma):
    """φ_n^paper(x) as printed (Eq. 4): sin βx − sinh βx − σ (cos βx − cosh βx)."""
    return math.sin(beta * x) - math.sinh(beta * x) - sigma * (math.cos(beta * x) - math.cosh(beta * x))


def eq30_margins(frequency: float, amplitude: float, count: int = 5) -> np.ndarray:
    """|ε − ω_n| − ¼ (m_n/ρA) ω_n γ, m_n/ρA = ∫₀ᴸ φ_n^paper dx by quadrature (the printed shape)."""
    from scipy.integrate import quad
    E, b, h, rho, L = BEAM["E"], BEAM["b"], BEAM["h"], BEAM["rho"], BEAM["L"]
    lam = cantilever_wavenumbers(count)
    omega = lam**2 / L**2 * math.sqrt(E * (b * h**3 / 12.0) / (rho * b * h))
    out = []
    for lam_n, om in zip(lam, omega):
        beta = lam_n / L
        sigma = (math.sin(lam_n) + math.sinh(lam_n)) / (math.cos(lam_n) + math.cosh(lam_n))
        integral, _ = quad(_paper_shape, 0.0, L, args=(beta, sigma), epsabs=0.0, epsrel=1e-12, limit=200)
        out.append(abs(frequency - om) - 0.25 * abs(integral) * om * amplitude)
    return np.array(out)


# -- the installed executable --------------------------------------------------------------------
def test_events_executor_serves_topics_parameters_and_exits_zero_on_sigint(ros, tmp_path):
    from geometry_msgs.msg import Vector3Stamped
    from std_msgs.msg import Float64MultiArray
    probe = ros.probe()
    tip = Collector(probe, Vector3Stamped, "/tip/deflection", DEEP)
    margins = Collector(probe, Float64MultiArray, "/stability/margins", LATCHED)
    sim = SimProcess(ros, tmp_path, ["--executor", "events", "--ros-args", "-p", "sim.publish_rate:=100.0"])
    try:
        wait_for_topics(ros, probe, sim, {"/tip/deflection": "geometry_msgs/msg/Vector3Stamped",
                                          "/stability/margins": "std_msgs/msg/Float64MultiArray",
                                          "/stage/setpoint": "trajectory_msgs/msg/JointTrajectoryPoint"})
        ros.wait_for(lambda: len(tip.messages) >= 30, TIMEOUT, tip.event, "30 tip deflections")
        stamps = np.array([ns_of(m.header.stamp) for m in tip.messages])
        assert np.all(np.diff(stamps) == 10 * DT_NS), np.unique(np.diff(stamps))  # 100 Hz, simulation clock
        ros.wait_for(lambda: margins.messages, TIMEOUT, margins.event, "latched margins")
        assert margins.messages[-1].data[0] < 0  # 15 rad/s: inside mode 1's band
        # Parameters are served by the events executor: 60 rad/s is outside every band.
        set_params(probe, {"disturbance.frequency": 60.0})
        ros.wait_for(lambda: margins.messages[-1].data[0] > 0, TIMEOUT, margins.event, "margins after the change")
        assert sim.alive()
        code = sim.interrupt()
    finally:
        sim.kill()
    stdout, stderr = sim.output()
    assert code == 0, stderr
    assert "spinning with the EventsExecutor" in stderr, stderr  # the flag really chose it
    assert "simulated" in stdout and "Traceback" not in stderr


def test_namespace_remap_puts_topics_services_and_node_under_it(ros, tmp_path):
    from geometry_msgs.msg import PointStamped
    from std_srvs.srv import SetBool, Trigger
    probe = ros.probe()
    pos = Collector(probe, PointStamped, "/arm1/tip/position", DEEP)
    sim = SimProcess(ros, tmp_path, ["--ros-args", "-r", "__ns:=/arm1", "-p", "sim.publish_rate:=100.0"])
    try:
        expected = {"/arm1/tip/deflection": "geometry_msgs/msg/Vector3Stamped",
                    "/arm1/tip/position": "geometry_msgs/msg/PointStamped",
                    "/arm1/joint_states": "sensor_msgs/msg/JointState",
                    "/arm1/modes": "std_msgs/msg/Float64MultiArray",
                    "/arm1/stability/margins": "std_msgs/msg/Float64MultiArray",
                    "/arm1/beam/marker": "visualization_msgs/msg/Marker",
                    "/arm1/stage/setpoint": "trajectory_msgs/msg/JointTrajectoryPoint",
                    "/arm1/stage/trajectory": "trajectory_msgs/msg/JointTrajectory",
                    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}  # absolute by design
        wait_for_topics(ros, probe, sim, expected)
        topics = {n for n, _ in probe.get_topic_names_and_types()}
        assert not {"/tip/deflection", "/tip/position", "/joint_states", "/stage/setpoint"} & topics
        ros.wait_for(lambda: ("ftrm_sim", "/arm1") in probe.get_node_names_and_namespaces(), TIMEOUT,
                     what="node /arm1/ftrm_sim")
        ros.wait_for(lambda: {"/arm1/reset", "/arm1/pause", "/arm1/ftrm_sim/set_parameters"}
                     <= {n for n, _ in probe.get_service_names_and_types()}, TIMEOUT, what="namespaced services")
        services = {n for n, _ in probe.get_service_names_and_types()}
        assert "/reset" not in services and "/pause" not in services
        assert call_service(probe.create_client(Trigger, "/arm1/reset"), Trigger.Request(), TIMEOUT).success
        assert call_service(probe.create_client(SetBool, "/arm1/pause"), SetBool.Request(data=False),
                            TIMEOUT).success
        ros.wait_for(lambda: len(pos.messages) >= 10, TIMEOUT, pos.event, "10 namespaced tip positions")
        assert all(m.header.frame_id == "world" and m.point.x == 0.575 for m in pos.messages)
        code = sim.interrupt()
    finally:
        sim.kill()
    stderr = sim.output()[1]
    assert code == 0, stderr
    assert "spinning with the SingleThreadedExecutor" in stderr, stderr  # the default


@pytest.mark.parametrize("rtf", [1.0, 5.0])
def test_duration_in_real_time_stops_by_itself_at_the_duration(tmp_path, rtf):
    from ftrm_ros.tools.resim import read_run
    path = tmp_path / "run.mcap"
    proc = subprocess.run([sim_executable(), "--ros-args", "-p", "sim.duration:=0.5",
                           "-p", f"sim.realtime_factor:={rtf}", "-p", "sim.publish_rate:=200.0",
                           "-p", f"record.path:={path}"],
                          env=child_env(next_domain_id()), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "simulated 0.500 s (500 steps" in proc.stdout, proc.stdout
    stamps = [ns for ns, _ in read_run(path).tip]
    # Every 5 ms from the first published step to exactly the duration, nothing after it.
    assert stamps == list(range(5 * DT_NS, 500 * DT_NS + 1, 5 * DT_NS)), (stamps[:3], stamps[-3:], len(stamps))


# -- in-process ------------------------------------------------------------------------------------
def test_tip_position_is_stage_plus_arm_plus_deflection(ros):
    """tip/position = (L, s + w(L), 0) in `world` (README, Eq. 2), with s = ½at² + γ sin εt."""
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from sensor_msgs.msg import JointState

    from ftrm_ros.model.closed_form import mode_response
    from ftrm_ros.model.modes import build_modal_model
    from ftrm_ros.model.params import BeamParams, ModelParams
    from ftrm_ros.model.simulate import InitialConditions
    length, duration_ns = 0.5, 500 * DT_NS
    probe = ros.probe()
    pos = Collector(probe, PointStamped, "/tip/position", DEEP)
    defl = Collector(probe, Vector3Stamped, "/tip/deflection", DEEP)
    joints = Collector(probe, JointState, "/joint_states", DEEP)
    start_sim(ros, **{"beam.length": length, "sim.realtime_factor": 1.0, "sim.publish_rate": 100.0,
                      "sim.duration": duration_ns * 1e-9})
    for c in (pos, defl, joints):
        ros.wait_for(lambda c=c: c.messages and ns_of(c.messages[-1].header.stamp) == duration_ns,
                     TIMEOUT, c.event, "the last message of the run")
    by_stamp = [{ns_of(m.header.stamp): m for m in c.messages} for c in (pos, defl, joints)]
    common = sorted(set(by_stamp[0]) & set(by_stamp[1]) & set(by_stamp[2]))
    assert len(common) >= 30 and common[-1] == duration_ns
    m = build_modal_model(BeamParams(length=length), ModelParams(num_modes=5))
    x0 = InitialConditions().modal_state(m)
    t = np.array(common) * 1e-9
    w_ref = sum(mode_response(m.omega[i], 0.0, m.tip_participation[i], t, acceleration=0.1, amplitude=0.001,
                              frequency=15.0, eta0=x0[i, 0], eta_dot0=x0[i, 1]) for i in range(5))
    s_ref = 0.5 * 0.1 * t**2 + 0.001 * np.sin(15.0 * t)
    p = [by_stamp[0][k] for k in common]
    w = np.array([by_stamp[1][k].vector.y for k in common])
    s = np.array([by_stamp[2][k].position[0] for k in common])
    assert {q.header.frame_id for q in p} == {"world"}
    assert [q.point.x for q in p] == [length] * len(p)  # the arm reaches from the clamp to x = L
    assert [q.point.z for q in p] == [0.0] * len(p)
    np.testing.assert_array_equal([q.point.y for q in p], s + w)  # the same stamp's s and w(L)
    np.testing.assert_allclose(s, s_ref, rtol=0, atol=1e-12)
    assert np.abs(w - w_ref).max() < 1e-9 * np.abs(w_ref).max()
    y = np.array([q.point.y for q in p])
    assert np.abs(y - (s_ref + w_ref)).max() < 1e-9 * np.abs(s_ref + w_ref).max()


def test_constant_velocity_then_hold_follow_the_hand_kinematics(ros):
    """constant_velocity: s = vt + γ sin(εt + φ); hold from t_h: s0 − vt_h decays as the servo's
    discrete critically damped response x_{k+1} = A x_k from (0, v), ≈ vτ e^{−ω_s τ}."""
    from sensor_msgs.msg import JointState
    v, gamma, eps, phi, ws, dt = 0.02, 0.001, 15.0, 0.3, 60.0, 1e-3
    probe = ros.probe()
    joints = Collector(probe, JointState, "/joint_states", DEEP)
    sim = start_sim(ros, **{"motion.profile": "constant_velocity", "motion.velocity": v,
                            "disturbance.phase": phi, "sim.realtime_factor": 2.0, "sim.publish_rate": 200.0})
    ros.wait_for(lambda: len(joints.messages) >= 40, TIMEOUT, joints.event, "40 joint states")
    pause(ros, probe, sim, True)
    hold_ns = sim.now_ns
    set_params(probe, {"motion.profile": "hold"})  # applied while paused: hold selected at hold_ns
    ros.wait_for(lambda: sim.engine.config["motion.profile"] == "hold", TIMEOUT, what="hold applied")
    assert sim.now_ns == hold_ns
    before = [m for m in joints.messages]
    pause(ros, probe, sim, False)
    end_ns = hold_ns + 400 * DT_NS
    ros.wait_for(lambda: ns_of(joints.messages[-1].header.stamp) >= end_ns, TIMEOUT, joints.event,
                 "0.4 s of hold")

    def disturbance(t):
        return gamma * np.sin(eps * t + phi), gamma * eps * np.cos(eps * t + phi)

    t = np.array([ns_of(m.header.stamp) for m in before]) * 1e-9
    assert len(t) >= 40 and t.max() <= hold_ns * 1e-9
    dp, dv = disturbance(t)
    np.testing.assert_allclose([m.position[0] for m in before], v * t + dp, rtol=0, atol=1e-12)
    np.testing.assert_allclose([m.velocity[0] for m in before], v + dv, rtol=0, atol=1e-12)

    after = [m for m in joints.messages if ns_of(m.header.stamp) > hold_ns]
    assert len(after) >= 60
    steps = np.array([(ns_of(m.header.stamp) - hold_ns) // DT_NS for m in after])
    t = (hold_ns + steps * DT_NS) * 1e-9
    dp, dv = disturbance(t)
    hold_position = v * hold_ns * 1e-9
    # s̈0 = −ω_s²e − 2ω_s ė held over each step (engine docstring): e, ė after k steps = A^k (0, v).
    a = np.array([[1 - 0.5 * ws**2 * dt**2, dt - ws * dt**2], [-ws**2 * dt, 1 - 2 * ws * dt]])
    exact = np.array([np.linalg.matrix_power(a, int(k)) @ np.array([0.0, v]) for k in steps])
    e = np.array([m.position[0] for m in after]) - dp - hold_position
    e_dot = np.array([m.velocity[0] for m in after]) - dv
    np.testing.assert_allclose(e, exact[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(e_dot, exact[:, 1], rtol=0, atol=1e-12)
    # The continuous critically damped limit, to a few per cent of the overshoot v/(e ω_s).
    tau = steps * dt
    peak = v / (math.e * ws)
    assert np.abs(e - v * tau * np.exp(-ws * tau)).max() < 0.08 * peak
    assert e.max() == pytest.approx(peak, rel=0.1)  # sampled every 5 ms near the peak
    assert abs(e[-1]) < 1e-7 and abs(e_dot[-1]) < 1e-5  # held at the position it had at hold_ns


def test_live_publish_rate_change_changes_the_stamp_spacing(ros):
    from geometry_msgs.msg import Vector3Stamped
    probe = ros.probe()
    tip = Collector(probe, Vector3Stamped, "/tip/deflection", DEEP)
    sim = start_sim(ros, **{"sim.realtime_factor": 2.0, "sim.publish_rate": 100.0})
    ros.wait_for(lambda: len(tip.messages) >= 20, TIMEOUT, tip.event, "20 tip deflections at 100 Hz")
    set_params(probe, {"sim.publish_rate": 250.0})  # while running
    ros.wait_for(lambda: sim.engine.config["sim.publish_rate"] == 250.0, TIMEOUT, what="rate applied")
    count = len(tip.messages)
    # 61: the first message of the new schedule is counted as an old one when its gap happens to
    # be the old period (e.g. steps 210 -> 220, on both grids).
    ros.wait_for(lambda: len(tip.messages) >= count + 61, TIMEOUT, tip.event, "61 tip deflections at 250 Hz")
    stamps = np.array([ns_of(m.header.stamp) for m in tip.messages])
    gaps = np.diff(stamps)
    first_new = int(np.argmax(gaps != 10 * DT_NS))  # first gap that is not the old period
    assert first_new >= 19 and np.all(gaps[:first_new] == 10 * DT_NS)
    assert 0 < gaps[first_new] < 14 * DT_NS  # the switch lands between two old publish steps
    new = stamps[first_new + 1:]
    assert len(new) >= 60
    assert np.all(np.diff(new) == 4 * DT_NS), np.unique(np.diff(new))  # 250 Hz on the simulation clock
    assert np.all(new % (4 * DT_NS) == 0)  # every 4th step of the dt grid


def test_live_switch_to_paper_eq30_publishes_the_eq30_margins(ros):
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray
    probe = ros.probe()
    margins = Collector(probe, Float64MultiArray, "/stability/margins", LATCHED)
    diags = Collector(probe, DiagnosticArray, "/diagnostics", DEEP)
    sim = start_sim(ros, **{"sim.realtime_factor": 5.0, "sim.publish_rate": 100.0})
    ros.wait_for(lambda: margins.messages, TIMEOUT, margins.event, "latched margins")
    expected = eq30_margins(15.0, 0.001)
    # Independent sanity of the oracle: ω_1 = 15.38 rad/s, so mode 1's Eq. 30 margin is ≈ 0.38 − 0.0024.
    assert expected[0] == pytest.approx(0.3764, abs=1e-3)
    assert margins.messages[-1].data[0] < 0  # amplitude criterion: 15 rad/s is inside mode 1's band
    set_params(probe, {"stability.criterion": "paper_eq30"})
    ros.wait_for(lambda: sim.engine.config["stability.criterion"] == "paper_eq30", TIMEOUT, what="applied")
    applied_ns = sim.now_ns
    count = len(margins.messages)
    ros.wait_for(lambda: len(margins.messages) >= count + 2, TIMEOUT, margins.event, "margins after the switch")
    got = np.array(margins.messages[-1].data)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
    ros.wait_for(lambda: diags.messages and ns_of(diags.messages[-1].header.stamp) > applied_ns, TIMEOUT,
                 diags.event, "diagnostics after the switch")
    status = diags.messages[-1].status
    assert len(status) == 6
    for n, st in enumerate(status[:5]):
        values = {kv.key: kv.value for kv in st.values}
        assert values["criterion"] == "paper_eq30"
        assert float(values["margin [rad/s]"]) == pytest.approx(expected[n], rel=1e-5)


def test_resim_of_a_paused_and_resumed_run_is_bit_exact(ros, tmp_path):
    """Pause, change a parameter and send a setpoint while paused, resume: the recording replays to the bit."""
    from trajectory_msgs.msg import JointTrajectoryPoint

    from ftrm_ros.tools.resim import read_run, resimulate
    path = tmp_path / "paused.mcap"
    sim = start_sim(ros, **{"motion.profile": "setpoint", "sim.publish_rate": 200.0, "sim.realtime_factor": 2.0,
                            "record.path": str(path)})
    probe = ros.probe()
    pub = probe.create_publisher(JointTrajectoryPoint, "/stage/setpoint", 10)
    ros.wait_for(lambda: pub.get_subscription_count() and sim.count_publishers("/stage/setpoint"), TIMEOUT,
                 what="setpoint publisher and subscription matched")
    pub.publish(JointTrajectoryPoint(positions=[0.02]))
    ros.wait_for(lambda: sim.accepted_inputs == 1, TIMEOUT, what="first setpoint")
    step = sim.engine.step_index
    ros.wait_for(lambda: sim.engine.step_index > step + 100, TIMEOUT, what="100 steps")
    pause(ros, probe, sim, True)
    paused_ns, paused_step = sim.now_ns, sim.engine.step_index
    set_params(probe, {"disturbance.frequency": 30.0})
    pub.publish(JointTrajectoryPoint(positions=[0.05], velocities=[0.1]))
    ros.wait_for(lambda: sim.engine.config["disturbance.frequency"] == 30.0 and sim.engine.reference is not None
                 and sim.engine.reference.positions[0] == 0.05, TIMEOUT, what="change and setpoint applied while paused")
    assert sim.engine.step_index == paused_step
    pause(ros, probe, sim, False)
    ros.wait_for(lambda: sim.engine.step_index > paused_step + 300, TIMEOUT, what="300 steps after resuming")
    sim.close()

    run = read_run(path)
    assert run.changes.get(paused_ns) == {"disturbance.frequency": 30.0}, sorted(run.changes)
    assert [m.positions[0] for _, m in run.inputs.get(paused_ns, [])] == [0.05], sorted(run.inputs)
    stamps = np.array([ns for ns, _ in run.tip])
    assert np.all(np.diff(stamps) == 5 * DT_NS)  # the pause took no simulated time and lost no step
    assert stamps[0] < paused_ns and stamps[-1] >= paused_ns + 300 * DT_NS
    result = resimulate(path)
    assert result.compared == len(run.tip) >= 80 and not result.truncated
    assert result.identical, f"max difference {result.max_difference}"


def test_fast_blocks_are_shorter_while_someone_takes_the_streams(ros, monkeypatch):
    """As fast as possible a block lasts FAST_BLOCK_S of simulated time while nobody takes the
    high-rate topics, FAST_BLOCK_WATCHED_S once a subscriber on tip/deflection matched (its sends
    then fill the block's wall time, which a parameter change or a service call waits for)."""
    from geometry_msgs.msg import Vector3Stamped

    from ftrm_ros.ros import node as node_module
    blocks = []
    steps_of = node_module.SimNode._fast_block_steps

    def recording(self):
        before = self.pub_deflection.get_subscription_count() > 0
        steps = steps_of(self)
        if before == (self.pub_deflection.get_subscription_count() > 0):  # not matched in between
            blocks.append((steps, before))
        return steps
    monkeypatch.setattr(node_module.SimNode, "_fast_block_steps", recording)
    sim = start_sim(ros, **{"sim.realtime_factor": 0.0, "sim.duration": 200.0})
    ros.wait_for(lambda: len(blocks) >= 3, timeout=TIMEOUT, what="three blocks")
    tip = Collector(ros.probe(), Vector3Stamped, "/tip/deflection", QoSProfile(depth=10))
    ros.wait_for(lambda: sum(watched for _, watched in blocks) >= 3, event=tip.event, timeout=TIMEOUT,
                 what="three blocks with the subscriber matched")
    sim.close()
    alone = {steps for steps, watched in blocks if not watched}
    watched = {steps for steps, watched in blocks if watched}
    assert alone == {int(round(node_module.FAST_BLOCK_S / 1e-3))}
    assert watched == {int(round(node_module.FAST_BLOCK_WATCHED_S / 1e-3))}
