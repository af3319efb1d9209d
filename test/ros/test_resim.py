"""Re-simulation reproduces a live, setpoint-driven real-time run from its MCAP file to the bit."""
from conftest import call_service as call
from rclpy.parameter import Parameter

from ftrm_ros.tools.resim import read_run, resimulate


def test_live_run_with_setpoints_parameter_changes_and_reset_is_bit_exact(ros, tmp_path):
    from builtin_interfaces.msg import Duration
    from rcl_interfaces.srv import SetParameters
    from std_srvs.srv import Trigger
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from ftrm_ros.ros.node import SimNode
    path = tmp_path / "live.mcap"
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[
        Parameter("motion.profile", value="setpoint"), Parameter("sim.publish_rate", value=200.0),
        Parameter("record.path", value=str(path))]))
    probe = ros.probe()
    pub = probe.create_publisher(JointTrajectoryPoint, "/stage/setpoint", 10)
    traj = probe.create_publisher(JointTrajectory, "/stage/trajectory", 10)
    # Matched from both sides, so that the first message is not lost to discovery.
    ros.wait_for(lambda: pub.get_subscription_count() and traj.get_subscription_count()
                 and sim.count_publishers("/stage/setpoint") and sim.count_publishers("/stage/trajectory"),
                 timeout=30, what="matched")
    timeout = 30

    def applied(position):
        """The setpoint ``position`` is the engine's reference (the newest input took effect)."""
        return lambda: (sim.engine.reference is not None and sim.engine.reference.times.size == 1
                        and sim.engine.reference.positions[0] == position)

    for k in range(1, 6):  # a stream of setpoints arriving at wall-clock times
        pub.publish(JointTrajectoryPoint(positions=[0.01 * k]))
        ros.wait_for(applied(0.01 * k), timeout=timeout, what=f"setpoint {0.01 * k} applied")
        step = sim.engine.step_index
        ros.wait_for(lambda step=step: sim.engine.step_index > step + 50, timeout=timeout, what="50 steps")
    params = probe.create_client(SetParameters, "/ftrm_sim/set_parameters")
    result = call(params, SetParameters.Request(parameters=[
        Parameter("disturbance.frequency", value=40.0).to_parameter_msg(),
        Parameter("beam.length", value=0.5).to_parameter_msg()]), timeout)
    assert all(r.successful for r in result.results)
    ros.wait_for(lambda: sim.engine.config["disturbance.frequency"] == 40.0, timeout=timeout, what="40 rad/s applied")
    traj.publish(JointTrajectory(joint_names=["stage"], points=[
        JointTrajectoryPoint(positions=[0.05], velocities=[0.0], time_from_start=Duration(sec=0)),
        JointTrajectoryPoint(positions=[0.2], velocities=[0.0], time_from_start=Duration(nanosec=300_000_000))]))
    ros.wait_for(lambda: sim.engine.reference.times.size > 1, timeout=timeout, what="trajectory applied")
    step = sim.engine.step_index
    ros.wait_for(lambda: sim.engine.step_index > step + 200, timeout=timeout, what="200 steps along it")
    assert sim.accepted_inputs == 6
    assert call(probe.create_client(Trigger, "/reset"), Trigger.Request(), timeout).success
    ros.wait_for(lambda: sim.engine.modal.beam.length == 0.5, timeout=timeout, what="reset")
    pub.publish(JointTrajectoryPoint(positions=[-0.02], velocities=[0.1]))
    burst = [-0.02 + 1e-4 * k for k in range(20)]
    for position in burst:  # a burst: several arrive between two step boundaries
        pub.publish(JointTrajectoryPoint(positions=[position]))
    # The executor has handled the whole burst when its newest setpoint took effect: every input
    # before it was taken or (input queue of depth 5) overwritten in the subscription's queue.
    ros.wait_for(applied(burst[-1]), timeout=timeout, what="the burst's last setpoint applied")
    assert 6 + 1 <= sim.accepted_inputs <= 6 + 21  # the newest at least; up to all 21
    accepted = sim.accepted_inputs
    step = sim.engine.step_index
    ros.wait_for(lambda: sim.engine.step_index > step + 200, timeout=timeout, what="200 steps after the burst")
    sim.close()
    assert sim.accepted_inputs == accepted  # nothing arrived after the burst

    run = read_run(path)
    # Every accepted input is in the file, at the boundary it took effect at; the newest of each
    # boundary is the one that took effect (the burst's last one at the last input boundary).
    assert sum(map(len, run.inputs.values())) == accepted, (sorted(run.inputs), accepted)
    last_boundary = run.inputs[max(run.inputs)]
    assert list(last_boundary[-1][1].positions) == [burst[-1]]
    assert len(run.changes) == 1 and len(run.resets) == 1, (run.resets, sorted(run.changes))
    assert list(run.changes.values()) == [{"disturbance.frequency": 40.0, "beam.length": 0.5}]
    result = resimulate(path)
    assert result.compared >= 100 and not result.truncated  # >= 650 steps: >= 130 tip deflections at 200 Hz
    assert result.identical, f"max difference {result.max_difference}"
    # Every message of the other high-rate topics was compared too, through the input burst and the reset.
    assert result.others == {role: len(messages) for role, messages in run.others.items()}
    assert set(result.others) == {"position", "joints", "modes"} and min(result.others.values()) >= result.compared


def test_resim_detects_a_different_model(tmp_path):
    """The check can fail: a tampered parameter set gives a different run."""
    import subprocess

    from ftrm_ros.testing import child_env as run_env
    from ftrm_ros.testing import sim_executable
    path = tmp_path / "run.mcap"
    subprocess.run([str(sim_executable()), "--ros-args", "-p", "sim.duration:=0.5", "-p", "sim.realtime_factor:=0.0",
                    "-p", f"record.path:={path}"], env=run_env(), check=True, capture_output=True, timeout=60)
    assert resimulate(path).identical
    import ftrm_ros.tools.resim as resim
    original = resim.read_run

    def tampered(p):
        run = original(p)
        run.initial["beam.thickness"] = 0.00101
        return run
    resim.read_run = tampered
    try:
        result = resimulate(path)
    finally:
        resim.read_run = original
    assert not result.identical and result.max_difference > 1e-6


def test_truncated_and_foreign_files(tmp_path, capsys):
    import subprocess

    from ftrm_ros.testing import child_env as run_env
    from ftrm_ros.testing import sim_executable
    from ftrm_ros.tools.resim import resimulate_and_report
    path = tmp_path / "run.mcap"
    subprocess.run([str(sim_executable()), "--ros-args", "-p", "sim.duration:=3.0", "-p", "sim.realtime_factor:=0.0",
                    "-p", f"record.path:={path}"], env=run_env(), check=True, capture_output=True, timeout=60)
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])  # as if killed mid-run: no summary, a partial chunk
    result = resimulate(cut)
    assert result.truncated and result.identical and 0 < result.compared < 3000
    foreign = tmp_path / "x.mcap"
    foreign.write_bytes(b'{"not": "mcap"}')
    assert resimulate_and_report(foreign) == 2
    assert "not an MCAP file" in capsys.readouterr().err


def test_a_change_and_a_reset_at_the_same_boundary_replay_bit_exact(ros, tmp_path):
    """Both taken at one boundary (a parameter set and /reset called within one block): the change
    must be recorded at that boundary's time, before the reset, as the engine applies them."""
    from ftrm_ros.ros.node import SimNode
    path = tmp_path / "same-boundary.mcap"
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[
        Parameter("sim.publish_rate", value=200.0), Parameter("record.path", value=str(path))]))
    ros.wait_for(lambda: sim.engine.step_index > 300, timeout=30, what="300 steps")
    with sim._queue_lock:  # what the parameter callback and the reset service queue, at once
        sim._queued_params.update({"disturbance.frequency": 40.0})
        sim._queued_reset = True
    ros.wait_for(lambda: sim._time_offset_ns > 0 and sim.engine.step_index > 300, timeout=30,
                 what="the reset applied and 300 steps after it")
    sim.close()
    run = read_run(path)
    (reset_ns,) = run.resets
    assert run.changes.get(reset_ns) == {"disturbance.frequency": 40.0}, run.changes
    result = resimulate(path)
    assert result.identical and result.compared > 100, result
