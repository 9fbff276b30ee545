# lff: the whole graph's parameters in ros__parameters form, one section per node (the single file
# lff-bringup reads; each node also takes it alone: --ros-args --params-file config/lff.yaml).
# Every parameter with its default, unit, range and whether it can be changed live (see docs/nodes.md;
# generated from the ParamSpecs in src/lff_*/params.py). Floating-point values keep a decimal point:
# ROS 2 parameters are statically typed (the lff nodes also accept an integer for a double).
# Live changes (lff-param set NODE NAME VALUE, or any SetParameters client) are validated as a batch,
# cross-checked (e.g. ft.saturation <= ft.max_abs, estop fade <= watchdog fade) and applied at the next
# control tick; read-only ones need a restart.

# master_controller (lff_master): F/T conditioning, alpha(F_e), gain-port passivity, master side of the
# bilateral controller, safety supervisor. Services ~/estop, ~/reset (std_srvs/Trigger).
master_controller:
  ros__parameters:
    n_dof: 1                                 # Degrees of freedom handled (1: the paper's x axis; 6: force and torque); 1..6; read-only
    rate_hz: 1000.0                          # Control tick rate [Hz]; 100..5000; read-only
    ft_frame_id: lff_handle_ft               # Expected header.frame_id of the handle F/T wrench (empty: any); read-only
    command_frame_id: lff_handle             # header.frame_id of the force command; the device twist is expressed in it too; read-only
    frame_id: lff_master                     # header.frame_id of the data sent to the slave and of MasterState; read-only
    gain:
      schedule: logistic                     # Local force feedback gain schedule alpha(F_e) (Fig. 8, eq. 3); one of none | constant | linear | logistic
      alpha_max: 1.4                         # Maximum local force feedback gain alpha_max (constant schedule: alpha) [1]; 0..10
      k: 1.0                                 # Logistic steepness k (eq. 3) [1/N]; 0.001..100
      f_e0: 10.0                             # Logistic midpoint F_e0 (eq. 3) [N]; 0..500
      f_e_max: 30.0                          # Linear schedule: |F_e| at which alpha reaches 0 (Fig. 8 left) [N]; 0.001..1000
      on_norm: false                         # Schedule all axes on the norm of the translational force instead of per axis
      alpha_rate_max: 500.0                  # Bound of |d alpha/dt|: parameter steps become ramps the PC sees [1/s]; 0.001..1e+06
    passivity:
      method: tdpa                           # Gain-port passivity controller (none, full eq. 5, model_based eq. 9, tdpa eq. 10-11); one of none | full | model_based | tdpa
      model_mass: 4.0                        # Device inertia M assumed by the model-based PC (eq. 9) [kg]; 0.001..1000
      model_damping: 2.0                     # Device viscous damping B assumed by the model-based PC (eq. 9) [N s/m]; 0..1000
      v_floor: 0.0001                        # Velocity floor guarding 1/V^2 [m/s]; 1e-06..1
      gamma_max: 100000.0                    # Cap of the injected damping gamma (the PC force gamma V stays bounded by |F_h - F~_m| plus the open debt, and by limits.force) [N s/m]; 0..1e+06
      gamma_release: 0.0                     # Passive force filter: release time constant of gamma (0 = off) [s]; 0..1
    bilateral:
      c2: 1.0                                # Environmental force feedback gain C2 (eq. 2) [1]; 0..10
      architecture: p_fc                     # Bilateral controller: p_fc (F~_m = C2 F_c) or four_channel (paper Fig. 2: F~_m = C2 F_e + K_m (x_m - x_s) + B_m (V_m - V_s), delayed slave data; set slave controller.c3 too); read-only
      k_m: 300.0                             # Four-channel master position coupling K_m [N/m]; 0..100000
      b_m: 40.0                              # Four-channel master velocity coupling B_m [N s/m]; 0..10000
      channel_tdpa: true                     # Master-side channel TDPA passivity controller on
      beta_max: 100000000.0                  # Cap of the channel PC damping beta, a numeric guard (its force beta V never exceeds |F~_m|) [N s/m]; 0..1e+12
    ft:
      lowpass_hz: 0.0                        # F/T first-order low-pass cutoff (0 = off) [Hz]; 0..500
      deadband: 0.0                          # F/T soft deadband [N]; 0..20
      saturation: 100.0                      # F/T saturation per axis [N]; 0.001..1000
      max_abs: 1000.0                        # F/T samples beyond this magnitude are rejected as absurd [N]; 0.001..100000
    limits:
      force: 60.0                            # Bound of the device force command per axis [N]; 0.001..1000
      force_rate: 20000.0                    # Bound of the force command rate [N/s]; 0.001..1e+07
    safety:
      slave_frame_id: lff_slave              # Expected header.frame_id of the data received from the slave (empty: any); read-only
      input_timeout_s: 0.02                  # F/T or device twist silent beyond this: the force command fades out [s]; 0.001..1
      slave_timeout_s: 0.1                   # Slave data silent beyond this: F_e/F_c fade out, fallback (no LFF, extra damping) [s]; 0.001..10
      fade_time_s: 0.05                      # Duration of a watchdog fade-out of the command (1 -> 0) [s]; 0.001..0.05
      estop_fade_time_s: 0.01                # Duration of the e-stop fade-out (<= safety.fade_time_s) [s]; 0.001..0.05
      reengage_time_s: 0.5                   # Duration of the ramp back (0 -> 1) when data is back or after a reset [s]; 0..10
      fallback_damping: 20.0                 # Damping added while the slave link is down (safe fallback) [N s/m]; 0..1000
      max_age_s: 0.05                        # F/T samples stamped older (or newer) than this are rejected (0 = off) [s]; 0..10
      slave_max_age_s: 1.0                   # Slave samples stamped older (or newer) than this are rejected (0 = off) [s]; 0..10
      max_velocity: 5.0                      # Device twist samples beyond this magnitude are rejected [m/s]; 0.001..100
      max_slave_force: 1000.0                # Slave F_e / F_c samples beyond this magnitude are rejected [N]; 0.001..100000
      max_position: 10.0                     # Device position samples beyond this magnitude are rejected [m]; 0.001..1000
    types:                                   # the message types of the device's drivers (docs/hardware.md); read-only
      ft_wrench: WrenchStamped               # /lff/master/ft_wrench: WrenchStamped (frame ft_frame_id, stamp checked) | Wrench (no header: arrival time)
      device_twist: Twist                    # /lff/master/device_twist: Twist (arrival time) | TwistStamped (frame command_frame_id, stamp checked)
      force_command: WrenchStamped           # /lff/master/force_command: WrenchStamped (frame command_frame_id) | Wrench | Float64MultiArray (n_dof values: force x y z, torque x y z)
      device_position: none                  # /lff/master/device_position, the measured x_m: none (integrate V_m) | PoseStamped (frame command_frame_id) | Point; n_dof <= 3

# master_device_sim (lff_master, sim mode only): haptic device (eq. 6), scripted operator, handle F/T
# sensor. Service ~/start (std_srvs/Trigger) when trajectory.autostart is false.
master_device_sim:
  ros__parameters:
    n_dof: 1                                 # Degrees of freedom handled (1: the paper's x axis; 6: force and torque); 1..6; read-only
    rate_hz: 1000.0                          # Control tick rate [Hz]; 100..5000; read-only
    ft_frame_id: lff_handle_ft               # header.frame_id of the published handle F/T wrench; read-only
    command_frame_id: lff_handle             # Expected header.frame_id of the force command (empty: any); read-only
    command_timeout_s: 0.05                  # Force command silent beyond this: the simulated amplifier applies zero [s]; 0.001..10
    command_max_abs: 10000.0                 # Force commands beyond this magnitude (or non-finite) are rejected [N]; 0.001..1e+06
    device:
      mass: 4.0                              # Simulated device inertia M (eq. 6) [kg]; 0.001..1000
      damping: 2.0                           # Simulated device viscous damping B (eq. 6) [N s/m]; 0..1000
      coulomb: 2.0                           # Simulated device Coulomb friction mu |F_N| (eq. 6) [N]; 0..100
      coulomb_v_smooth: 0.005                # tanh smoothing velocity of the Coulomb friction [m/s]; 1e-06..1
    operator:
      hand_mass: 0.5                         # Operator hand mass on the handle [kg]; 0..10
      kp: 300.0                              # Operator stiffness toward the desired trajectory [N/m]; 0..10000
      kd: 3.0                                # Operator damping toward the desired trajectory [N s/m]; 0..1000
    sensor:
      noise_std: 0.0                         # Handle F/T sensor white noise standard deviation [N]; 0..10
      bias: 0.0                              # Handle F/T sensor bias on x [N]; -50..50
      seed: 1                                # Sensor noise seed; 0..2.14748e+09; read-only
    trajectory:
      free_amplitude: 0.12                   # Stroke of the free-motion cycles [m]; 0..1; read-only
      push_amplitude: 0.3                    # Peak of the slow pushes (past the wall) [m]; 0..1; read-only
      push_frequency: 0.2                    # Frequency of the slow pushes [Hz]; 0.01..5; read-only
      pushes: 2                              # Number of slow pushes; 0..20; read-only
      autostart: true                        # Start the trajectory by itself once force commands arrive (else: ~/start); read-only
      start_delay: 1.0                       # Rest between the first force command (or ~/start) and the trajectory start [s]; 0..60; read-only

# slave (lff_slave): P-Fc slave controller with the slave side of the channel TDPA; virtual slave and
# wall in sim mode, a robot driver in hardware mode. Services ~/estop, ~/reset.
slave:
  ros__parameters:
    n_dof: 1                                 # Degrees of freedom handled; 1..6; read-only
    rate_hz: 1000.0                          # Control tick rate [Hz]; 100..5000; read-only
    mode: sim                                # sim: integrate the virtual slave and wall; hardware: command a robot driver; one of sim | hardware; read-only
    command: force                           # force: F_c on /lff/slave/command_wrench | pose: x_ref = x_s + F_c/K_p as PoseStamped in robot_base_frame_id on /lff/slave/command_pose (robot impedance stiffness = controller.kp); read-only
    robot_base_frame_id: lff_slave_base      # Hardware mode: frame of the pose command, expected frame of the robot's PoseStamped position and TwistStamped twist (empty: any); read-only
    frame_id: lff_slave                      # header.frame_id of the data sent to the master and of SlaveState; read-only
    command_frame_id: lff_slave_tool         # Hardware mode: header.frame_id of the coupling force command to the robot driver; read-only
    robot_wrench_frame_id: lff_slave_ft      # Hardware mode: expected header.frame_id of the robot's measured wrench F_e (empty: any); read-only
    controller:
      kp: 2500.0                             # Slave position gain K_p [N/m]; 0..100000
      kd: 40.0                               # Slave velocity gain K_d [N s/m]; 0..10000
      tdpa: true                             # Slave-side channel TDPA passivity controller on
      e0: 0.05                               # Initial energy budget of the slave-side PC [J]; 0..10
      force_limit: 200.0                     # Bound of the slave coupling force [N]; 0.001..10000
      c3: 0.0                                # Force feedforward gain C3 of the delayed operator force F_h (four-channel; 0 = P-Fc) [1]; 0..10
      catchup_velocity: 0.05                 # The applied position reference follows x_cmd at most this much faster than |v_cmd| (a burst or a jump of x_cmd becomes a ramp; drift left by the PC is paid off at this rate) [m/s]; 0.001..100
    plant:
      mass: 2.0                              # Virtual slave mass (sim mode) [kg]; 0.001..1000
      damping: 0.0                           # Virtual slave viscous damping (sim mode) [N s/m]; 0..1000
      impedance_damping: 40.0                # Damping D_r of the simulated robot's impedance controller (sim mode, command pose) [N s/m]; 0..10000
    wall:
      enabled: true                          # Virtual wall present (sim mode)
      position: 0.2                          # Virtual wall position along +x (sim mode) [m]; -10..10
      stiffness: 1200.0                      # Virtual wall stiffness (sim mode) [N/m]; 0..1e+06
      damping: 0.0                           # Virtual wall damping (sim mode) [N s/m]; 0..10000
    safety:
      master_frame_id: lff_master            # Expected header.frame_id of the data received from the master (empty: any); read-only
      master_timeout_s: 0.1                  # Master data silent beyond this: v_cmd fades to 0, x_cmd is held [s]; 0.001..10
      master_max_age_s: 1.0                  # Master samples stamped older (or newer) than this are rejected (0 = off) [s]; 0..10
      input_timeout_s: 0.02                  # Hardware mode: robot twist or wrench silent beyond this: the command fades out [s]; 0.001..1
      max_age_s: 0.05                        # Hardware mode: robot wrench samples stamped older (or newer) than this are rejected (0 = off) [s]; 0..10
      fade_time_s: 0.05                      # Duration of a watchdog fade-out (1 -> 0) [s]; 0.001..0.05
      estop_fade_time_s: 0.01                # Duration of the e-stop fade-out (<= safety.fade_time_s) [s]; 0.001..0.05
      reengage_time_s: 0.5                   # Duration of the ramp back (0 -> 1) when data is back or after a reset [s]; 0..10
      max_velocity: 5.0                      # Twist samples (master or robot) beyond this magnitude are rejected [m/s]; 0.001..100
      max_force: 1000.0                      # Wrench samples (master F_h, robot F_e) beyond this magnitude are rejected [N]; 0.001..100000
      max_position: 10.0                     # Master position samples x_cmd (and robot position samples, hardware mode) beyond this magnitude are rejected [m]; 0.001..1000
    types:                                   # the message types of the robot's drivers (hardware mode, docs/hardware.md); read-only
      command: WrenchStamped                 # /lff/slave/command_wrench (command force): WrenchStamped (frame command_frame_id) | Wrench | Float64MultiArray (n_dof values)
      robot_twist: Twist                     # /lff/slave/robot_twist: Twist (arrival time) | TwistStamped (frame robot_base_frame_id, stamp checked)
      robot_wrench: WrenchStamped            # /lff/slave/robot_wrench: WrenchStamped (frame robot_wrench_frame_id, stamp checked) | Wrench (arrival time)
      robot_position: none                   # /lff/slave/robot_position, the measured x_s: none (integrate V_s) | PoseStamped (frame robot_base_frame_id; needed by command pose) | Point; n_dof <= 3

# channel (lff_channel): delay-injecting relay, defaults of src/lff_channel/params.py (see docs/channel.md
# and config/channel.yaml). *.types omitted: the types are discovered from the graph.
channel:
  ros__parameters:
    tick_rate_hz: 1000                       # Delivery timer rate [Hz]; 100..5000; read-only
    stats_period_s: 1.0                      # Period of the ChannelStats report [s]; 0.05..60
    seed: 0                                  # Seed of the jitter and loss random numbers; 0..2.14748e+09; read-only
    forward:
      topics: ["/lff/master/to_slave/twist", "/lff/master/to_slave/wrench", "/lff/master/to_slave/energy"] # Input topics relayed master to slave (T_f); read-only
      output_topics: ["/lff/slave/from_master/twist", "/lff/slave/from_master/wrench", "/lff/slave/from_master/energy"] # Output topics, one per input topic, master to slave (T_f); read-only
      delay_s: 0.015                         # Constant one-way delay master to slave (T_f) [s]; 0..2
      jitter_s: 0.0                          # Gaussian delay jitter (std) master to slave (T_f) [s]; 0..0.5
      reorder: false                         # Let jittered packets overtake each other master to slave (T_f)
      loss: 0.0                              # Packet loss probability master to slave (T_f) [1]; 0..1
      spike_period_s: 0.0                    # Period of delay spikes (0 = none) master to slave (T_f) [s]; 0..60
      spike_duration_s: 0.0                  # Duration of each delay spike master to slave (T_f) [s]; 0..60
      spike_delay_s: 0.0                     # Extra delay during a spike master to slave (T_f) [s]; 0..2
    backward:
      topics: ["/lff/slave/to_master/twist", "/lff/slave/to_master/wrench", "/lff/slave/to_master/coupling_wrench", "/lff/slave/to_master/energy"] # Input topics relayed slave to master (T_b); read-only
      output_topics: ["/lff/master/from_slave/twist", "/lff/master/from_slave/wrench", "/lff/master/from_slave/coupling_wrench", "/lff/master/from_slave/energy"] # Output topics, one per input topic, slave to master (T_b); read-only
      delay_s: 0.015                         # Constant one-way delay slave to master (T_b) [s]; 0..2
      jitter_s: 0.0                          # Gaussian delay jitter (std) slave to master (T_b) [s]; 0..0.5
      reorder: false                         # Let jittered packets overtake each other slave to master (T_b)
      loss: 0.0                              # Packet loss probability slave to master (T_b) [1]; 0..1
      spike_period_s: 0.0                    # Period of delay spikes (0 = none) slave to master (T_b) [s]; 0..60
      spike_duration_s: 0.0                  # Duration of each delay spike slave to master (T_b) [s]; 0..60
      spike_delay_s: 0.0                     # Extra delay during a spike slave to master (T_b) [s]; 0..2
