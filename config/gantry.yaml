# A vertical arm on a three-axis gantry (pick-and-place, injection-moulding takeout):
#   ros2 run ftrm_ros sim --ros-args --params-file config/ftrm.yaml --params-file config/gantry.yaml
# The paper's steel strip hangs from the carriage (beam.axis -z), its thin side facing x; the
# stage moves x, y and z on setpoints (stage/setpoint: positions [x, y, z]) or trajectories
# (joint names "x", "y", "z"); the drive's harmonic error shakes the carriage vertically, along
# the arm: an axial, parametric excitation (docs/axial.md). Gravity stiffens the hanging arm
# (omega_1 15.38 -> 16.23 rad/s); a vertical shake near 2*omega_1 = 32.45 rad/s makes it grow
# (stability/floquet exponent > 0, /diagnostics ERROR); 20 rad/s, below, is outside every tongue.
# The initial tip deflection and velocity of ftrm.yaml seed the vibration. Names are quoted: a
# bare y is YAML's boolean true.
/**:
  ros__parameters:
    stage:
      joints: ["x", "y", "z"]
    beam:
      axis: "-z"             # hanging from the carriage
      thickness_axis: "+x"   # bends (flexibly) along x, stiffly along y
    model:
      planes: both
    disturbance:
      axis: "+z"
      amplitude: 0.001       # gamma [m]
      frequency: 20.0        # epsilon [rad/s]; try 32.45 (inside the principal tongue)
    motion:
      profile: setpoint
      axis: "+x"
