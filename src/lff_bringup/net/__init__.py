"""Network emulation for several hosts on one machine: network namespaces and veth links
(:mod:`~lff_bringup.net.netns`) and a user-space delay/jitter relay between taps
(:mod:`~lff_bringup.net.netem`). Used by the multi-host test and scripts/multihost_demo.sh; nothing else
in src/ imports it."""
