"""The master side: the ROS-free control core (:mod:`lff_master.core`: F/T conditioning, alpha(F_e), the
gain-port passivity controllers, the master end of the channel TDPA, the haptic device model), its
parameter specs (:mod:`lff_master.params`) and the nodes ``master_controller`` and ``master_device_sim``.
Imports :mod:`lff_common` and ``lff_interfaces`` only, never the slave, the channel or lff_bringup."""
