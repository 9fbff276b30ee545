# channel node (lff_channel): delay-injecting relay between master and slave. See docs/channel.md.
# Read-only: *.topics, *.output_topics, *.types, tick_rate_hz, seed. Everything else can be changed live
# (lff-param, or any SetParameters client); a change is validated as a whole and applied atomically.
# Floating-point parameters must be written with a decimal point (0.0, not 0): ROS 2 types them strictly.
channel:
  ros__parameters:
    forward:                      # master -> slave (T_f)
      topics:
        - /lff/master/to_slave/twist          # geometry_msgs/msg/Twist
        - /lff/master/to_slave/wrench         # geometry_msgs/msg/WrenchStamped
        - /lff/master/to_slave/energy         # lff_interfaces/msg/PortEnergy
      output_topics:
        - /lff/slave/from_master/twist
        - /lff/slave/from_master/wrench
        - /lff/slave/from_master/energy
      # types: [...]              # optional, same length as topics; omitted = discovered from the graph
      delay_s: 0.015              # constant one-way delay [s], 0..2
      jitter_s: 0.0               # Gaussian jitter std dev [s], 0..0.5 (clipped to +-3 sigma)
      reorder: false              # false = FIFO (a late message holds back the following ones)
      loss: 0.0                   # drop probability [1], 0..1
      spike_period_s: 0.0         # delay spikes every ... [s]; 0 = no spikes
      spike_duration_s: 0.0       # length of a spike [s], <= spike_period_s
      spike_delay_s: 0.0          # extra delay during a spike [s], 0..2
    backward:                     # slave -> master (T_b)
      topics:
        - /lff/slave/to_master/twist          # geometry_msgs/msg/Twist
        - /lff/slave/to_master/wrench         # geometry_msgs/msg/WrenchStamped (measured F_e)
        - /lff/slave/to_master/coupling_wrench  # geometry_msgs/msg/WrenchStamped (coupling force F_c)
        - /lff/slave/to_master/energy         # lff_interfaces/msg/PortEnergy
      output_topics:
        - /lff/master/from_slave/twist
        - /lff/master/from_slave/wrench
        - /lff/master/from_slave/coupling_wrench
        - /lff/master/from_slave/energy
      delay_s: 0.015
      jitter_s: 0.0
      reorder: false
      loss: 0.0
      spike_period_s: 0.0
      spike_duration_s: 0.0
      spike_delay_s: 0.0
    tick_rate_hz: 1000            # delivery timer [Hz], 100..5000 (delivery error +-0.5 tick)
    stats_period_s: 1.0           # ChannelStats report period on /lff/channel/stats [s]
    seed: 0                       # loss/jitter random seed (backward uses seed + 1)
