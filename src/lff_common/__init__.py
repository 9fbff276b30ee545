"""What every lff node shares, master side, slave side and channel alike.

ROS-free (pure Python/numpy/numba, importable where rclpy is not):

- :mod:`lff_common.jit`: the kernel compiler (numba, on-disk cache keyed on every kernel's source);
- :mod:`lff_common.paramspec`: parameter specifications (name, default, unit, range) and their validation;
- :mod:`lff_common.tick_clock`: the 1 kHz tick clock (elapsed periods, late ticks);
- :mod:`lff_common.tdpn`: the TDPN energy bookkeeping of the channel TDPA, used by both ends;
- :mod:`lff_common.safety`: input validation (NaN/Inf, bounds, staleness, sequence windows), the
  fault/e-stop supervisor and the force fade;
- :mod:`lff_common.driver_msgs`: CDR codecs of the message types hardware drivers speak (Wrench, Twist,
  their stamped forms, PoseStamped, Point, Float64MultiArray);
- :mod:`lff_common.realtime`: real-time scheduling of the control thread only (Linux), the RT budget
  checks, :class:`~lff_common.realtime.RtBudgetGuard`.

ROS-facing (import rclpy or lff_interfaces, lazily where they can):

- :mod:`lff_common.ros_params`: declaring the specs as ROS parameters with descriptors, live snapshots;
- :mod:`lff_common.qos`: the QoS profiles of the control, relay, diagnostics and recorder topics;
- :mod:`lff_common.msg_convert`: CDR parse/pack of the control messages on raw bytes;
- :mod:`lff_common.node_support`: the common node setup, callbacks, tick statistics, e-stop, ``main()``.

Import rule (test/test_architecture.py): this package imports no other lff package but ``lff_interfaces``.
"""
