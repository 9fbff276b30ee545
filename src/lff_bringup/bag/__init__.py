"""rosbag2 bags of lff runs: writing, reading, checking and recovering them (ROS-free), the recorder node
(:mod:`~lff_bringup.bag.recorder_node`), ``lff-bag`` (:mod:`~lff_bringup.bag.cli`) and ``lff-analyze``
(:mod:`~lff_bringup.bag.analyze`, which uses :mod:`lff_bringup.offline` for the metrics and plots)."""

from lff_bringup.bag.reader import *  # noqa: E402,F401,F403
