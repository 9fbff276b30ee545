"""The deterministic offline simulation: the lockstep of the same core the nodes run
(:mod:`~lff_bringup.offline.lockstep`), the paper's experiments (:mod:`~lff_bringup.offline.experiment`),
the metrics (:mod:`~lff_bringup.offline.metrics`) and the figures (:mod:`~lff_bringup.offline.plots`).
ROS-free: imports the node packages' cores and :mod:`lff_bringup.config`, never rclpy."""
