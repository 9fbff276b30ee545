"""QoS profiles of the lff graph, chosen for a 1 kHz control loop (see README, "QoS").

- Control data (wrenches, twists, energies at 1 kHz): publishers are RELIABLE / KEEP_LAST 1000 (1 s at
  1 kHz), so a RELIABLE reader (the bag recorder) that falls behind by up to a second still gets every
  sample (with depth 10 a recorder process on a saturated machine lost ~10 % of a topic); the history
  costs memory only, the writer never blocks on it; the control subscribers are BEST_EFFORT /
  KEEP_LAST, so a lost sample is never retransmitted late (a 1 kHz loop wants the newest value, and
  reliable retransmission over a lossy link turns 1 % loss into 100+ ms latency tails). DDS matches a
  RELIABLE writer with a BEST_EFFORT reader; the reverse would not match.
- Relay/recorder readers: BEST_EFFORT (relay) or RELIABLE (recorder) with deep history, so bursts are
  not overwritten before the callback runs.
- Commands of state (e-stop): RELIABLE + TRANSIENT_LOCAL (latched), depth 1.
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
    history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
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
    history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
DIAGNOSTICS_QOS = CONTROL_PUB_QOS
