"""From a new device to a tuned, passive configuration (issue 13): identify the device, tune the gains.

- :mod:`~lff_bringup.tuning.identify`: ROS-free estimation of the device model of eq. 6 (M, B, Coulomb
  friction, F/T sensor bias) from recorded force and velocity (numpy, scipy);
- :mod:`~lff_bringup.tuning.tune`: ROS-free tuning of the gain schedule (alpha_max, k, F_e0, optionally
  gamma_release and C2) with the offline lockstep (:mod:`lff_bringup.offline`) and optuna;
- :mod:`~lff_bringup.tuning.plots`: their figures (matplotlib, imported lazily by the CLIs);
- :mod:`~lff_bringup.tuning.identify_cli` (``lff-identify``) and :mod:`~lff_bringup.tuning.tune_cli`
  (``lff-tune``): the command lines. Only ``identify_cli`` reads bags (through :mod:`lff_bringup.bag`).

Import rules (docs/architecture.md, checked by test/test_architecture.py): ``identify``, ``tune`` and
``plots`` are ROS-free and, like :mod:`lff_bringup.offline`, depend on none of
``lff_bringup.{bringup, bag, params, net}``; they may import ``lff_bringup.config``, ``lff_bringup.offline``
and the node packages' ROS-free cores.
"""
