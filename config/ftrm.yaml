# Default parameters of the `sim` node (ROS 2 params-file format):
#   ros2 run ftrm_ros sim --ros-args --params-file config/ftrm.yaml
# Values are the paper's (Liu et al. 2015, Section 3) in SI units. See README.md for each one's
# unit, range, and whether it applies live or at the next `reset`.
/**:                         # any node name and namespace (-r __node:=..., -r __ns:=/arm1)
  ros__parameters:
    beam:
      length: 0.575          # L [m]
      width: 0.028           # b [m]
      thickness: 0.001       # h [m]
      youngs_modulus: 1.97e+11 # E [Pa] (YAML 1.1 needs the exponent sign)
      density: 7850.0        # rho [kg/m^3]
      tip_mass: 0.0          # M_t [kg], end-effector (the paper leaves it out)
      damping_ratio: 0.0     # zeta, modal, all modes (the paper has none)
      axis: "+x"             # the arm leaves the clamp along +x (a signed world axis)
      thickness_axis: "+y"   # its flexible (thickness) direction; width plane = axis x thickness_axis
    model:
      num_modes: 5
      forcing: corrected     # corrected | paper (Eq. 16 as printed)
      planes: thickness      # thickness (the paper's) | both (also the stiff width plane)
      gravity: [0.0, 0.0, -9.81] # [m/s^2], world frame; write doubles (YAML lists must not mix ints)
    disturbance:
      amplitude: 0.001       # gamma [m]
      frequency: 15.0        # epsilon [rad/s]
      phase: 0.0             # [rad]
      axis: "+y"             # world axis it shakes the carriage along (along beam.axis: parametric)
    stage:
      joints: ["stage"]      # ["stage"] = the paper's single axis along y, or e.g. ["x", "y", "z"] (quoted)
      mass: 1.0              # m_s, slider mass [kg] (for the drive force)
      servo_bandwidth: 60.0  # [rad/s], stage servo for constant_velocity, hold and setpoint
      max_acceleration: 50.0 # [m/s^2], servo acceleration limit
    motion:
      profile: constant_acceleration  # constant_acceleration | constant_velocity | hold | setpoint
      axis: "+y"             # the joint the constant profiles move (the other joints hold)
      acceleration: 0.1      # a [m/s^2]
      velocity: 0.01         # v [m/s]
    initial:
      tip_deflection: -0.001 # w(L,0) [m], distributed in the first-mode shape
      tip_velocity: 0.001    # dw/dt(L,0) [m/s], likewise
    stability:
      criterion: amplitude   # amplitude | paper_eq30
      tolerance: 0.005       # W*, allowable stationary tip amplitude [m] (~1 % of L)
    sim:
      dt: 0.001              # physics step [s]
      publish_rate: 1000.0   # [Hz]
      realtime_factor: 1.0   # 1 = wall clock, 0 = as fast as possible
      duration: 0.0          # [s] of simulated time, 0 = until stopped
      publish_clock: true    # /clock with the simulation time; consumers: use_sim_time:=true
      clock_rate: 100.0      # [Hz] of /clock, on the simulation clock
      realtime_priority: 0   # SCHED_FIFO priority of the physics thread, 0 = off
      lock_memory: false     # mlockall the process
      spin_before_deadline: 0.0 # [s] busy-wait before each publish deadline, 0 = sleep
    record:
      path: ""               # MCAP file or folder; empty = off
      flush_period: 0.2      # [s] chunks written at least this often (what a SIGKILL can lose)
    replay:
      input: ""              # MCAP file to re-simulate and check bit for bit; empty = off
    viz:
      foxglove_port: 0       # live Foxglove WebSocket server on 127.0.0.1, 0 = off
