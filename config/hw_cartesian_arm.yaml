# Worked example 2 of docs/hardware.md: a collaborative arm with a Cartesian compliance controller taking
# its target as PoseStamped, as lff's slave.
# lff-bringup --mode hardware --config config/hw_cartesian_arm.yaml --only slave --check-only ...
slave:
  ros__parameters:
    n_dof: 1
    mode: hardware
    command: pose                  # x_ref as PoseStamped to /compliance/target_frame
    robot_base_frame_id: base_link
    robot_wrench_frame_id: tool_ft
    controller:
      kp: 1000.0                   # = the compliance controller's stiffness.trans_x (the passivity argument)
      c3: 0.0
    types:
      robot_twist: Twist
      robot_wrench: WrenchStamped
      robot_position: PoseStamped  # its first pose anchors the command; x_s measured
