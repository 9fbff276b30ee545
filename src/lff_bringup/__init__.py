"""Everything around the nodes, one sub-package per concern:

- :mod:`lff_bringup.config`: the graph's configuration (every node's parameter specs, YAML files,
  ``--set`` overrides); ROS-free, shared by the sub-packages below;
- :mod:`lff_bringup.bringup`: ``lff-bringup``, the launch-free bringup and supervision of the node graph
  (composed in one process, isolated, split in groups);
- :mod:`lff_bringup.offline`: the deterministic offline simulation (lockstep of the same core), the
  paper's experiments, metrics and plots; ROS-free;
- :mod:`lff_bringup.bag`: rosbag2 bags: writing, reading, checking and recovering them, the recorder node,
  ``lff-bag`` and ``lff-analyze``;
- :mod:`lff_bringup.params`: ``lff-param``, its parameter client and the README's parameter tables;
- :mod:`lff_bringup.net`: network emulation for several hosts on one machine (namespaces, a user-space
  delay link); used by the multi-host test and demo;
- :mod:`lff_bringup.tuning`: ``lff-identify`` (the device model of eq. 6 from bags) and ``lff-tune`` (the gain
  schedule chosen with the offline lockstep); their cores are ROS-free;
- :mod:`lff_bringup.console`: ``lff-console``, the live browser console (aiohttp + uPlot), bag replay and
  the Foxglove WebSocket bridge.

Import rule (test/test_architecture.py): lff_bringup may import every lff package; no node package
imports lff_bringup; ``offline`` and ``config`` import no ROS.
"""
