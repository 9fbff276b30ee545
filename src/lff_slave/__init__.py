"""The slave side: the ROS-free slave controller with its end of the channel TDPA, the virtual slave and
wall (:mod:`lff_slave.core`), its parameter specs (:mod:`lff_slave.params`) and the ``slave`` node.
Imports :mod:`lff_common` and ``lff_interfaces`` only, never the master, the channel or lff_bringup."""
