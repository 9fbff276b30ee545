# Worked example 1 of docs/hardware.md: a ros2_control haptic device (ForceTorqueSensorBroadcaster,
# ForwardCommandController on effort, PoseBroadcaster, the driver's TwistStamped) as lff's master side.
# lff-bringup --mode hardware --config config/hw_ros2_control_device.yaml --only master,channel --check ...
master_controller:
  ros__parameters:
    n_dof: 1
    ft_frame_id: handle_ft_link
    command_frame_id: handle_base      # the twist and the pose are stamped in it
    types:
      ft_wrench: WrenchStamped
      device_twist: TwistStamped
      force_command: Float64MultiArray # [force x] to /handle_effort/commands
      device_position: PoseStamped     # x_m measured: no drift from late ticks
slave:
  ros__parameters:
    mode: hardware
