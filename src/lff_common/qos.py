"""QoS profiles of the lff graph, chosen for a 1 kHz control loop (see README, "QoS").

- Control data (wrenches, twists, energies at 1 kHz): publishers are RELIABLE / KEEP_LAST 5000 (5 s at
  1 kHz), so a RELIABLE reader (the bag recorder) that falls behind by up to 5 s still gets every sample
  (with depth 10 a recorder process on a saturated machine lost ~10 % of a topic; with depth 1000 a DDS
  recorder process lost runs of 2-60 samples, up to 18 % of a 5 s run, whenever the 2 cores were busy
  for a second: 1 of 3 runs with a 3 s two-process CPU hog, 0 of 4 with depth 5000, and the control
  process' resident memory did not change measurably, 230-235 MB); the history costs memory only, the
  writer never blocks on it; the control subscribers are BEST_EFFORT /
  KEEP_LAST, so a lost sample is never retransmitted late (a 1 kHz loop wants the newest value, and
  reliable retransmission over a lossy link turns 1 % loss into 100+ ms latency tails). DDS matches a
  RELIABLE writer with a BEST_EFFORT reader; the reverse would not match.
- Relay/recorder readers: BEST_EFFORT (relay) or RELIABLE (recorder) with deep history, so bursts are
  not overwritten before the callback runs.
- Commands of state (e-stop): RELIABLE + TRANSIENT_LOCAL (latched), depth 1.

Middleware: lff relies on Fast DDS publishing synchronously (the sample goes to shared memory or UDP in
the publishing thread). That is rmw_fastrtps' default since Humble (ros2/rmw_fastrtps#571), and the Jazzy
wheels' too: measured on a 1 kHz RELIABLE publisher with a reader in another process, unset and
``SYNCHRONOUS`` run no writer thread, ``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS`` adds one
(``dds.asyn``, 0.10 core for one topic). With a DDS recorder process on the 15 recorded topics,
``ASYNCHRONOUS`` cost the composed control process 0.51 more of a core (1.27 against 0.76), and the
recorder fell behind its history under a 2.5 s CPU hog in 2 of 2 runs, against 0 of 6 synchronous: do not
set it for lff. KEEP_LAST writers never block on a slow reader in either mode.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = [
    "CONTROL_PUB_QOS",
    "CONTROL_SUB_QOS",
    "RELAY_SUB_QOS",
    "RECORDER_SUB_QOS",
    "LATCHED_QOS",
    "DIAGNOSTICS_QOS",
]

CONTROL_PUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
CONTROL_SUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
RELAY_SUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
RECORDER_SUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
DIAGNOSTICS_QOS = CONTROL_PUB_QOS
