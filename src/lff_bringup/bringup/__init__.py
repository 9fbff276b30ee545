"""``lff-bringup``: the launch-free bringup of the node graph and its supervision (composed in one process,
isolated, split in groups across processes or hosts), the live monitor and the run summary. May import
:mod:`lff_bringup.config`, :mod:`lff_bringup.offline` (metrics) and :mod:`lff_bringup.bag` (recording)."""
