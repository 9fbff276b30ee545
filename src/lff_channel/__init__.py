"""The communication channel: a ROS-free delay line (:mod:`lff_channel.delay_line`: constant, jittered,
lossy, time-varying delay, time-ordered delivery), its parameter specs (:mod:`lff_channel.params`) and the
``channel`` node (:mod:`lff_channel.channel_node`), a type-agnostic relay of serialized messages with one
delay per direction. Imports :mod:`lff_common` and ``lff_interfaces`` only."""
